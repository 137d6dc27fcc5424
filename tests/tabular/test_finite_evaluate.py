"""The paper's evaluation on finite gymnasium envs (warp_sro.tabular.finite_evaluate): the kernels
against their NumPy reference on deterministic and stochastic models with options, the env's own
model and its empirical twin, and learners that learn FrozenLake, checked in the real env."""

import numpy as np
import pytest
from reference import finite_smdp as ref
from reference.tabular import init_rng

from warp_sro.tabular import finite_evaluate as fe
from warp_sro.tabular.evaluate import Learners
from warp_sro.tabular.finite import FiniteConfig, make_env, random_walk
from warp_sro.tabular.kmeans import KMeansConfig
from warp_sro.tabular.options import OptionConfig
from warp_sro.tabular.smdp import SMDPConfig
from warp_sro.tabular.sr import SRConfig


def _random_task(rng, S, A, M):
    succ = rng.integers(0, S, (S, A, M)).astype(np.int32)
    prob = rng.random((S, A, M)) + 0.1
    prob /= prob.sum(-1, keepdims=True)
    reward = rng.normal(0, 1, (S, A, M)).astype(np.float32)
    ends = rng.random((S, A, M)) < 0.05
    return fe.Task("random", succ, prob, reward, ends, True)


def _random_options(rng, seeds, k, S, A):
    policy = rng.integers(0, A, (seeds, k, S)).astype(np.int32)
    beta = (rng.random((seeds, k, S)) < 0.3).astype(np.int32)
    ratio = (rng.random((seeds, k)) + 0.5).astype(np.float32)
    return fe.FiniteOptionSets({"sr": policy}, {"sr": beta}, {"sr": ratio}, {"sr": np.zeros((seeds, k), np.int32)},
                               np.zeros(seeds), 0.0)


@pytest.mark.parametrize("M", [1, 3])
def test_the_kernels_replay_their_numpy_reference(device, M):
    rng = np.random.default_rng(M)
    S, A, k, seeds, pairs = 9, 3, 2, 2, 3
    task = _random_task(rng, S, A, M)
    opts = _random_options(rng, seeds, k, S, A)
    layout = Learners(("q", "sr", "sr-nu", "sr-ae"), seeds, pairs)
    starts = rng.integers(0, S, (seeds, pairs)).astype(np.int32)
    cfg = SMDPConfig(lr=0.3, gamma=0.9, eps_start=1.0, eps_end=0.2, train_horizon=15)
    total = 120
    ln = fe.FiniteLearners(task, layout, starts, opts, 4.0, cfg, total, seed=5, device=device)
    ln.train(70)
    ln.train(50)  # two launches: the state carries over
    ret, tot = ln.evaluate(30)
    q = ln.ln.q.numpy()
    p = {"gamma": cfg.gamma, "lr": cfg.lr, "eps_start": cfg.eps_start, "eps_end": cfg.eps_end, "eps_steps": total,
         "train_horizon": cfg.train_horizon, "max_option_steps": S, "nactions": A, "nsucc": M}
    cum = ln.model.cum.numpy()
    model = (task.succ, cum, task.reward, task.ends)
    rng0 = init_rng(5, len(layout))
    tasks = {f: getattr(ln.tasks, f).numpy() for f in ("start", "optset", "nopt", "scheme", "ratio")}
    pol, bet, sizes = ln.opts.policy.numpy(), ln.opts.beta.numpy(), ln.opts.size_ratio.numpy()
    for l in range(len(layout)):
        qr = np.zeros((S, A + k), np.float32)
        st = rng0[l]
        # the reference runs both launches as one: its clock t0 + t is the same
        o = tasks["optset"][l]
        st = ref.train(model, int(tasks["start"][l]), pol[o], bet[o], sizes[o], int(tasks["nopt"][l]),
                       int(tasks["scheme"][l]), tasks["ratio"][l], p, st, qr, 120)
        np.testing.assert_allclose(q[l], qr, rtol=1e-5, atol=1e-5, err_msg=f"learner {l}")
        g, t, _ = ref.evaluate(model, int(tasks["start"][l]), pol[o], bet[o], int(tasks["nopt"][l]), p, q[l], st, 30)
        np.testing.assert_allclose([ret[l], tot[l]], [g, t], rtol=1e-5, atol=1e-5, err_msg=f"learner {l}")
    assert (q != 0).any() and (ln.ln.option_picks.numpy() > 0).any()  # options were taken and learnt from


def test_the_exact_task_is_the_envs_table_and_the_walk_gives_its_twin():
    env = make_env("FrozenLake-v1", is_slippery=False)
    task = fe.exact_task("FrozenLake-v1", env)
    P = env.unwrapped.P
    assert task.exact and task.nsucc == 1 and task.succ.shape == (16, 4, 1)
    for s in range(16):
        for a in range(4):
            p, s2, r, done = P[s][a][0]
            assert (task.succ[s, a, 0], task.reward[s, a, 0], task.ends[s, a, 0]) == (s2, r, done)
    walk = random_walk("FrozenLake-v1", 20_000, seed=1, envs=4, env_kwargs={"is_slippery": False})
    twin = fe.empirical_task("FrozenLake-v1", walk)
    tried = twin.samples > 0
    assert not twin.exact and tried[~task.ends.any(-1) | tried].all()
    np.testing.assert_array_equal(twin.succ[tried][:, 0], task.succ[tried][:, 0])
    np.testing.assert_array_equal(twin.ends[tried][:, 0], task.ends[tried][:, 0])
    np.testing.assert_allclose(twin.reward[tried][:, 0], task.reward[tried][:, 0])
    slippery = fe.exact_task("FrozenLake-v1", make_env("FrozenLake-v1"))
    np.testing.assert_allclose(slippery.prob.sum(-1), 1.0)
    assert slippery.nsucc == 3


SMALL = dict(k=4, e=5.0, evals=6, pairs=12, seeds=2, seed=0, eval_horizon=100, smdp=SMDPConfig(lr=0.1),
             sr=SRConfig(), kmeans=KMeansConfig(), options=OptionConfig(), finite=FiniteConfig(transitions=8000),
             device="cpu")


def test_every_method_learns_frozenlake_and_the_real_env_agrees():
    run = fe.evaluate_finite("FrozenLake-v1", {"is_slippery": False}, ["q", "sr", "eigen", "random"], steps=12_000,
                             **SMALL)
    assert run.curves.shape == (4, 2, 6) and run.returns.shape == (6, 4 * 2 * 12)
    assert run.totals[:, :, -1].mean() >= 0.9  # the greedy policies reach the goal (reward 1) at the end
    first, last = run.curves[:, :, 0], run.curves[:, :, -1]
    assert (last >= first).all() and last.mean() > first.mean()  # learning: no curve ends below its start
    np.testing.assert_array_equal(run.real, run.model_final)  # deterministic: the real env agrees exactly
    slip = fe.evaluate_finite("FrozenLake-v1", {}, ["q", "sr"], steps=12_000, **SMALL)
    assert slip.task.nsucc == 3 and slip.real is not None
    # stochastic: one roll-out each, so the two means agree within their sampling error
    se = np.sqrt(slip.real.var() / len(slip.real) + slip.model_final.var() / len(slip.real))
    assert abs(slip.real.mean() - slip.model_final.mean()) < 4 * se + 1e-9
