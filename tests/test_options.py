import numpy as np
import pytest
import warp as wp
from conftest import poison
from reference import tabular as ref

from warp_sro import gridworld, kmeans, options, sr
from warp_sro.kernels import options as ko


def test_q_learning_kernel_matches_reference(device, rng):
    w = gridworld.load("grid-2")
    nworld, nopt, nwalker = 2, 3, 4
    pot = rng.random((nworld, nopt, w.nstate)).astype(np.float32)
    q0 = rng.normal(scale=0.1, size=(nworld, nopt, w.nstate, 5)).astype(np.float32)
    s0 = rng.integers(0, w.nstate, (nworld, nopt, nwalker)).astype(np.int32)
    r0 = ref.init_rng(9, nworld * nopt * nwalker).reshape(nworld, nopt, nwalker)
    q = wp.array(q0, dtype=float, device=device)
    state = wp.array(s0, dtype=wp.int32, device=device)
    rngs = wp.array(r0.astype(np.uint32), dtype=wp.uint32, device=device)
    args = (5, 0.99, 0.3, 0.9, 0.2, 20)
    if device != "cpu":
        # Walkers of one option share its Q table and race on a GPU: replay one walker per option.
        nwalker = 1
        s0, r0 = s0[..., :1].copy(), r0[..., :1].copy()
        state = wp.array(s0, dtype=wp.int32, device=device)
        rngs = wp.array(r0.astype(np.uint32), dtype=wp.uint32, device=device)
    wp.launch(ko._option_q_learning, dim=(nworld, nopt, nwalker),
              inputs=[w.device_table(device), wp.array(pot, dtype=float, device=device),
                      wp.array([4], dtype=wp.int32, device=device), *args],
              outputs=[q, state, rngs], device=device)
    want_q, want_s, want_r = ref.option_q_learning(w.next_state, pot, q0, s0, r0, 4, *args)
    np.testing.assert_allclose(q.numpy(), want_q, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(state.numpy(), want_s)
    np.testing.assert_array_equal(rngs.numpy(), want_r)


def test_policy_kernel(device, rng):
    q0 = rng.normal(size=(2, 3, 30, 5)).astype(np.float32)
    q0[0, 0, :5] = -1.0  # V <= 0: terminates
    q0[0, 1, :5, 0] = 5.0  # greedy no-op: terminates
    policy = poison(wp.empty((2, 3, 30), dtype=wp.int32, device=device))
    beta = poison(wp.empty((2, 3, 30), dtype=wp.int32, device=device))
    wp.launch(ko._option_policy, dim=(2, 3, 30), inputs=[wp.array(q0, dtype=float, device=device)],
              outputs=[policy, beta], device=device)
    want_a, want_b = options.policy_and_termination(q0)
    np.testing.assert_array_equal(policy.numpy(), want_a)
    np.testing.assert_array_equal(beta.numpy(), want_b)
    assert beta.numpy()[0, :2, :5].all()


def test_value_iteration_reaches_the_subgoal():
    w = gridworld.load("grid-1")
    psi = sr.exact_sr(w, 0.95)
    goals = np.array([[10, 90]])
    pot = options.subgoal_potential(psi, goals)
    q = options.exact_option_q(w, pot, 0.9999)
    # Bellman optimality: Q = r + gamma max Q(s')
    r = pot[..., w.next_state] - pot[..., :, None]
    np.testing.assert_allclose(q, r + 0.9999 * q.max(-1)[..., w.next_state], atol=1e-9)
    a, b = options.policy_and_termination(q)
    for o, g in enumerate(goals[0]):
        assert np.flatnonzero(b[0, o]).tolist() == [g]  # the only terminal state is the sub-goal
        for s in range(w.nstate):
            path, ok = options.rollout(w, a[0, o], b[0, o], s)
            assert ok and path[-1] == g


@pytest.mark.parametrize("name,k", [("grid-1", 2), ("grid-2", 4)])
def test_learnt_options_terminate_from_every_state(device, name, k):
    w = gridworld.load(name)
    psi = sr.learn_sr(w, sr.SRConfig(updates=300_000), seed=0, device=device, progress=False)
    sg = kmeans.find_subgoals(psi, k, seed=0)
    pot = options.subgoal_potential(psi, sg.states)
    opts = options.learn_options(w, pot, options.OptionConfig(steps=300_000), seed=0, device=device, progress=False)
    rep = options.termination_report(w, opts)
    assert rep["terminates"].all()
    assert rep["ends_at_local_max"].all()  # no move from the end state improves psi_g
    # Most roll-outs end at the option's own sub-goal.
    ends = np.array([[options.rollout(w, opts.policy[0, o], opts.beta[0, o], s)[0][-1] for s in range(w.nstate)]
                     for o in range(k)])
    assert ((ends == sg.states[0][:, None]).mean(1) > 0.9).all()


def test_option_config_errors():
    with pytest.raises(ValueError, match="lr"):
        options.OptionConfig(lr=0).validate()
    with pytest.raises(ValueError, match="potential"):
        options.OptionLearner(gridworld.load("grid-1"), np.zeros((1, 2, 5)))


def test_subgoal_potential_is_gathered_on_the_device(device, rng):
    psi = rng.random((2, 30, 30)).astype(np.float32)
    goals = rng.integers(0, 30, (2, 3)).astype(np.int32)
    got = options.subgoal_potential(wp.array(psi, dtype=float, device=device), goals)
    assert isinstance(got, wp.array) and got.device == wp.get_device(device) and got.shape == (2, 3, 30)
    want = options.subgoal_potential(psi, goals)
    np.testing.assert_array_equal(got.numpy(), want)
    np.testing.assert_array_equal(want, np.stack([psi[w][goals[w]] for w in range(2)]))
    # One world given as (nstate, nstate)
    one = options.subgoal_potential(wp.array(psi[0], dtype=float, device=device), goals[:1])
    np.testing.assert_array_equal(one.numpy(), want[:1])


def test_a_device_potential_learns_the_same_options_without_the_host(device, monkeypatch):
    from test_kmeans import _no_host_copy_of

    w = gridworld.load("grid-1")
    psi = sr.learn_sr(w, sr.SRConfig(updates=50_000), seed=0, device=device, progress=False)
    goals = np.array([[10, 90]], dtype=np.int32)
    cfg = options.OptionConfig(steps=4000, walkers=1)  # one walker per option: no races on a GPU
    want = options.learn_options(w, options.subgoal_potential(psi.numpy().copy(), goals), cfg, seed=3,
                                 device=device, progress=False)
    _no_host_copy_of(monkeypatch, psi)
    pot = options.subgoal_potential(psi, goals)
    learner = options.OptionLearner(w, pot, cfg, seed=3)  # the device is the potential's
    assert learner.device == psi.device
    got = learner.run(progress=False).result()
    for f in ("q", "policy", "beta", "potential"):
        np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f)
    with pytest.raises(ValueError, match="potential"):
        options.OptionLearner(w, wp.zeros((1, 2, 5), dtype=float, device=device))
