import numpy as np
import pytest
import warp as wp
from conftest import poison
from reference import tabular as ref

from warp_sro.kernels import options as ko
from warp_sro.tabular import discovery, gridworld, kmeans, options, sr
from warp_sro.tabular.paper import protocol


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


# ---------------------------------------------------------------- learnt against exact options


def _exact_grid1():
    w = gridworld.load("grid-1")
    pot = options.subgoal_potential(sr.exact_sr(w, 0.95), np.array([[10, 90, 40]]))
    return w, options.exact_options(w, pot, 0.9999)


def test_the_exact_solver_gives_value_iterations_options():
    w, ex = _exact_grid1()
    a, b = options.policy_and_termination(options.exact_option_q(w, ex.potential, 0.9999))
    np.testing.assert_array_equal(ex.policy, a)
    np.testing.assert_array_equal(ex.beta, b)
    got = options.learn_options(w, ex.potential, options.OptionConfig(solver="exact"))
    for f in ("q", "policy", "beta", "potential"):
        np.testing.assert_array_equal(getattr(got, f), getattr(ex, f))
    with pytest.raises(ValueError, match="solver"):
        options.OptionConfig(solver="sarsa").validate()


def test_option_lengths_follow_every_start_as_a_rollout_does(rng):
    w = gridworld.load("grid-2")
    policy = rng.integers(0, 5, (2, 3, w.nstate)).astype(np.int32)
    beta = (rng.random((2, 3, w.nstate)) < 0.1).astype(np.int32)
    steps, ends = options.option_lengths(w, policy, beta)
    for i in range(2):
        for o in range(3):
            for s in range(w.nstate):
                path, ok = options.rollout(w, policy[i, o], beta[i, o], s)
                assert bool(ends[i, o, s]) == ok, (i, o, s)
                if ok:
                    assert steps[i, o, s] == len(path) - 1


def test_the_exact_options_are_converged_against_themselves():
    w, ex = _exact_grid1()
    q = options.option_quality(w, ex, ex)
    assert q["all_converged"] and q["terminal_distance"] == [[0.0, 0.0, 0.0]]
    assert q["optimal_action_share"] == [[1.0, 1.0, 1.0]] and q["never_terminates"] == [[0, 0, 0]]
    assert q["terminal_states"] == q["terminal_states_exact"] == [[1, 1, 1]]


def test_an_option_that_stops_early_is_flagged():
    w, ex = _exact_grid1()
    dist = w.distances()
    early = options.Options(ex.q.copy(), ex.policy.copy(), ex.beta.copy(), ex.potential)
    far = int(np.argmax(dist[10]))  # the state farthest from option 0's sub-goal: it stops there now
    early.beta[0, 0, far] = 1
    on_path = [s for s in range(w.nstate) if dist[10, s] == dist[10, far] // 2][0]
    early.beta[0, 0, on_path] = 1  # and half-way
    q = options.option_quality(w, early, ex)
    assert q["converged"] == [[False, True, True]] and not q["all_converged"]
    assert q["terminal_states"][0][0] == 3 and q["terminal_distance"][0][0] == dist[10, far]
    assert q["mean_steps"][0][0] < q["mean_steps_exact"][0][0]


def test_an_option_that_loops_is_flagged():
    w, ex = _exact_grid1()
    loop = options.Options(ex.q.copy(), ex.policy.copy(), ex.beta.copy(), ex.potential)
    loop.beta[0, 1] = 0  # never stops: it stands still at its sub-goal (the no-op), or walks into a wall
    q = options.option_quality(w, loop, ex)
    assert not q["converged"][0][1] and q["never_terminates"][0][1] == w.nstate
    assert q["terminal_distance"][0][1] is None and q["mean_steps"][0][1] is None


@pytest.mark.slow
@pytest.mark.parametrize("env", ["grid-1", "grid-2", "grid-3", "grid-4", "open-20"])
def test_the_default_options_converge_on_every_shipped_map(env):
    """SR-options and Eigen-options learnt with the default settings: every option's terminating
    states within 2 moves of the exact ones and its mean length within 10% of exact."""
    w = gridworld.load(env)
    k = protocol(env).k
    found = discovery.discover(w, k, sr.SRConfig(updates=1_000_000), nworld=1, seed=0, device="cpu", progress=False)
    for name in ("sr", "eigen"):
        q = found.quality[name]
        assert q["all_converged"], (name, q["terminal_distance"], q["mean_steps"], q["mean_steps_exact"])
        assert all(d <= options.TERMINATION_TOLERANCE for d in q["terminal_distance"][0])
        for got, want in zip(q["mean_steps"][0], q["mean_steps_exact"][0]):
            assert abs(got - want) <= 0.1 * want


def test_value_iteration_kernel_gives_numpys_options(device, rng):
    """The run's value iteration (Warp kernels on its device) against NumPy's: the same bits on the
    CPU (float64 in the same order of operations; stopping at the fixed point keeps them), within
    rounding on a GPU; the same options (policy, termination) from both."""
    w = gridworld.load("grid-2")
    psi = sr.exact_sr(w, 0.95)
    pot = np.concatenate([options.subgoal_potential(psi, rng.choice(w.nstate, (2, 3), replace=False)),
                          rng.standard_normal((2, 2, w.nstate))], axis=1).astype(np.float32)  # + eigenvector-like
    want = options.exact_option_q(w, pot, 0.9999)
    got = options.exact_option_q_on(w, pot, 0.9999, device)
    if device == "cpu":
        np.testing.assert_array_equal(got, want)
    else:
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    if device == "cpu":  # a fixed number of sweeps (no stop at the fixed point): NumPy's sweeps, bit for bit
        np.testing.assert_array_equal(options.exact_option_q_on(w, pot, 0.9999, device, iterations=3),
                                      options.exact_option_q(w, pot, 0.9999, iterations=3))
    host, dev = options.exact_options(w, pot, 0.9999), options.exact_options(w, pot, 0.9999, device=device)
    np.testing.assert_array_equal(dev.policy, host.policy)
    np.testing.assert_array_equal(dev.beta, host.beta)


def test_option_lengths_kernel_is_numpys(device, rng):
    w = gridworld.load("grid-2")
    policy = rng.integers(0, 5, (2, 3, w.nstate)).astype(np.int32)
    beta = (rng.random((2, 3, w.nstate)) < 0.1).astype(np.int32)
    beta[1, 2] = 0  # an option that never stops: every start loops or wanders to the cap
    want_steps, want_ends = options.option_lengths(w, policy, beta)
    steps, ends = options.option_lengths(w, policy, beta, device)
    np.testing.assert_array_equal(steps, want_steps)
    np.testing.assert_array_equal(ends, want_ends)
    assert not ends[1, 2].any() and ends.any()
