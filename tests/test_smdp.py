import numpy as np
import pytest

from warp_sro import eigen, gridworld, smdp

from reference.smdp import QLearning
from reference.tabular import init_rng


def _spec(start, goal, nopt=0, scheme="uniform", ratio=1.0, optset=0):
    L = len(start)
    return smdp.LearnerSpec(np.asarray(start, np.int32), np.asarray(goal, np.int32), np.full(L, optset, np.int32),
                            np.full(L, nopt, np.int32), np.full(L, smdp.SCHEMES[scheme], np.int32),
                            np.full(L, ratio, np.float32))


def test_no_options_is_plain_q_learning_step_by_step(device, rng):
    w = gridworld.load("grid-2")
    L = 6
    start = rng.integers(0, w.nstate, L)
    goal = (start + rng.integers(1, w.nstate, L)) % w.nstate
    cfg = smdp.SMDPConfig(lr=0.5, eps_start=1.0, eps_end=0.1, eps_steps=60, train_horizon=25)
    empty = np.zeros((1, 1, w.nstate), np.int32)
    learners = smdp.SMDPLearners(w, _spec(start, goal), empty, empty, np.ones((1, 1)), cfg, 60, seed=3, device=device)
    ref = QLearning(w.next_state, start, goal, init_rng(3, L), w.nstate, cfg.gamma, cfg.lr, 1.0, 0.1, 60, 10.0, 25)
    rewarded = 0
    for t in range(80):
        learners.train(1)
        ref.step()
        q = learners.q.numpy()[:, :, :5]
        np.testing.assert_allclose(q, ref.q, rtol=1e-5, atol=1e-6, err_msg=f"step {t}")
        np.testing.assert_array_equal(learners.arrays["state"].numpy(), ref.s)
        rewarded = int((ref.q > 0).sum())
    assert rewarded > 0  # some learner reached its goal, so the comparison covers rewarded updates


def _one_step_world():
    # A corridor; state s = 2 moves right to s' = 3 (the goal, reward 10).
    return gridworld.parse_map("#######\n#.....#\n#######")


def test_intra_option_update_changes_exactly_the_agreeing_options(device):
    w = _one_step_world()
    s, right = 2, 2
    K = 4
    policy = np.zeros((1, K, w.nstate), np.int32)
    policy[0, :, s] = [right, 1, right, right]  # options 0, 2, 3 take "right" at s; option 1 goes left
    beta = np.zeros((1, K, w.nstate), np.int32)
    beta[0, 3, s] = 1  # option 3 is not available at s (terminates there)
    cfg = smdp.SMDPConfig(lr=0.5, eps_start=0.0, eps_end=0.0)
    learners = smdp.SMDPLearners(w, _spec([s], [3], nopt=K), policy, beta, np.ones((1, K)), cfg, 10, device=device)
    q0 = np.zeros((1, w.nstate, 5 + K), np.float32)
    q0[0, s, right] = 1.0  # greedy: the primitive action "right"
    q0[0, s, 5:] = [0.2, 0.3, -0.4, 0.5]
    q0[0, s, 5 + 3] = 0.5
    learners.arrays["q"].assign(q0)
    learners.train(1)
    q = learners.q.numpy()
    changed = ~np.isclose(q, q0)
    # The primitive action and the available options that agree with it, nothing else.
    assert sorted(zip(*np.nonzero(changed[0]))) == [(s, right), (s, 5 + 0), (s, 5 + 2)]
    # Each moved by lr * (r + gamma * U - Q), with s' the goal (terminal: U = 0).
    np.testing.assert_allclose(q[0, s, [right, 5, 7]], q0[0, s, [right, 5, 7]] + 0.5 * (10.0 - q0[0, s, [right, 5, 7]]))


def test_smdp_update_at_option_termination(device):
    w = _one_step_world()  # states 0..4 left to right
    K = 1
    policy = np.full((1, K, w.nstate), 2, np.int32)  # always right
    beta = np.zeros((1, K, w.nstate), np.int32)
    beta[0, 0, 3] = 1  # terminates at state 3
    cfg = smdp.SMDPConfig(lr=0.5, gamma=0.9, eps_start=0.0, eps_end=0.0)
    learners = smdp.SMDPLearners(w, _spec([0], [4], nopt=K), policy, beta, np.ones((1, K)), cfg, 10, device=device)
    q0 = np.zeros((1, w.nstate, 6), np.float32)
    q0[0, 0, 5] = 1.0  # greedy: the option from state 0
    q0[0, 3, 1] = 2.0  # max Q at the option's end state
    learners.arrays["q"].assign(q0)
    learners.train(3)  # 0 -> 1 -> 2 -> 3: the option runs 3 steps and terminates
    q = learners.q.numpy()
    # Q(s0, o) += lr * (R + gamma^3 max_c Q(s3, c) - Q(s0, o)), with R = 0
    np.testing.assert_allclose(q[0, 0, 5], 1.0 + 0.5 * (0.9**3 * 2.0 - 1.0), rtol=1e-5)
    assert learners.arrays["option"].numpy()[0] == -1 and learners.arrays["state"].numpy()[0] == 3


@pytest.mark.parametrize("scheme,ratio,size", [("uniform", 1.0, 1.0), ("nu", 15.0, 1.0), ("ae", 15.0, 3.0)])
def test_exploration_picks_options_at_the_stated_ratio(device, scheme, ratio, size):
    w = gridworld.load("grid-2")
    K, L = 4, 64
    policy = np.zeros((1, K, w.nstate), np.int32)  # no-op: every option ends after max_option_steps = 1
    beta = np.zeros((1, K, w.nstate), np.int32)
    cfg = smdp.SMDPConfig(lr=1e-9, eps_start=1.0, eps_end=1.0, max_option_steps=1)
    start = np.arange(L) % w.nstate
    learners = smdp.SMDPLearners(w, _spec(start, np.full(L, -1), K, scheme, ratio), policy, beta,
                                 np.full((1, K), size), cfg, 1000, seed=11, device=device)
    learners.train(500)
    n = learners.arrays["decisions"].numpy().sum()
    k = learners.arrays["option_picks"].numpy().sum()
    # Each option has weight 1 and each action weight e (AE: e * size / mean size, after an option).
    p = K / (K + 5 * ratio * size)
    assert n == 500 * L
    assert abs(k / n - p) < 4 * np.sqrt(p * (1 - p) / n), (k / n, p)


def test_eigenvectors_match_eigh_on_the_laplacian():
    w = gridworld.load("grid-1")
    # The normalised Laplacian built independently from the map's 4-neighbourhood.
    n = w.nstate
    W = np.zeros((n, n))
    for i, (r, c) in enumerate(w.cells):
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            j = w.state_index[r + dr, c + dc]
            if j >= 0:
                W[i, j] = 1
    d = W.sum(1)
    L = np.eye(n) - W / np.sqrt(np.outer(d, d))
    np.testing.assert_allclose(eigen.laplacian(w), L, atol=1e-12)
    vals, vecs = np.linalg.eigh(L)
    got_vals, got_vecs = eigen.eigenvectors(w, 3)
    np.testing.assert_allclose(got_vals, vals[1:4], atol=1e-10)
    for lam, v, ref in zip(got_vals, got_vecs, vecs[:, 1:4].T):
        assert abs(abs(v @ ref) - 1) < 1e-8  # same eigenvector up to sign
        np.testing.assert_allclose(L @ v, lam * v, atol=1e-8)  # L v = lambda v
    assert vals[0] < 1e-10  # the skipped one: eigenvalue 0, eigenvector D^1/2 1
    pot = eigen.eigen_potentials(w, 4)
    np.testing.assert_allclose(pot[1], -pot[0], atol=1e-7)
    np.testing.assert_allclose(pot[2], got_vecs[1], atol=1e-6)


def test_learner_errors():
    w = gridworld.load("grid-1")
    empty = np.zeros((1, 1, w.nstate), np.int32)
    with pytest.raises(ValueError, match="start != goal"):
        smdp.SMDPLearners(w, _spec([3], [3]), empty, empty, np.ones((1, 1)), smdp.SMDPConfig(), 10)
    with pytest.raises(ValueError, match="more options"):
        smdp.SMDPLearners(w, _spec([3], [4], nopt=2), empty, empty, np.ones((1, 1)), smdp.SMDPConfig(), 10)


@pytest.mark.parametrize("env", ["grid-1", "grid-2"])
def test_every_method_improves_with_training(env):
    from warp_sro.evaluate import EvaluateConfig, Evaluation
    from warp_sro.options import OptionConfig
    from warp_sro.sr import SRConfig

    import tempfile

    cfg = EvaluateConfig(env=env, pairs=40, seeds=2, steps=12_000, evals=6, checkpoint_every=0,
                         sr=SRConfig(updates=300_000), options=OptionConfig(steps=200_000))
    with tempfile.TemporaryDirectory() as out:
        ev = Evaluation(cfg, out, "cpu", record=False, progress=False)
        summary = ev.run()
    curves = ev.curves.mean(axis=1)  # (methods, evals)
    for j, m in enumerate(ev.cfg.methods):
        assert curves[j, -2:].mean() > curves[j, :2].mean(), (m, curves[j])
    # Exploration with more primitive actions (1 : e, 1 : 500) spreads visits away from the sub-goals.
    vis = summary["visitation"]
    assert vis["near_subgoal_share"][0] > vis["near_subgoal_share"][1] > vis["near_subgoal_share"][2]
    assert vis["entropy"][0] < vis["entropy"][2]
