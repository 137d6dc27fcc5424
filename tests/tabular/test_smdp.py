import numpy as np
import pytest
from reference.smdp import QLearning
from reference.tabular import init_rng

from warp_sro.tabular import gridworld, smdp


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


def test_learner_errors():
    w = gridworld.load("grid-1")
    empty = np.zeros((1, 1, w.nstate), np.int32)
    with pytest.raises(ValueError, match="start != goal"):
        smdp.SMDPLearners(w, _spec([3], [3]), empty, empty, np.ones((1, 1)), smdp.SMDPConfig(), 10)
    with pytest.raises(ValueError, match="more options"):
        smdp.SMDPLearners(w, _spec([3], [4], nopt=2), empty, empty, np.ones((1, 1)), smdp.SMDPConfig(), 10)
    with pytest.raises(ValueError, match="actions 0..4"):
        smdp.SMDPLearners(w, _spec([3], [4]), empty + 5, empty, np.ones((1, 1)), smdp.SMDPConfig(), 10)
    with pytest.raises(ValueError, match="terminations must be 0"):
        smdp.SMDPLearners(w, _spec([3], [4]), empty, empty + 2, np.ones((1, 1)), smdp.SMDPConfig(), 10)


@pytest.mark.parametrize("K", [1, 9, 33])
def test_option_sets_pack_into_words_as_documented(rng, K):
    from warp_sro.kernels.smdp import option_words

    policy = rng.integers(0, 5, (2, K, 7))
    beta, choosable = rng.integers(0, 2, (2, 2, K, 7))
    beta[:, min(K, 32) - 1] = choosable[:, min(K, 32) - 1] = 1  # K = 33: bit 31 of the word, the int32's sign
    words = smdp.pack_options(policy, beta, choosable)
    pw, bw, W = option_words(K)
    assert words.shape == (2, 7, W) and words.dtype == np.int32 and pw == -(-K // 8) and bw == -(-K // 32)
    u = words.view(np.uint32)
    for k in range(K):
        np.testing.assert_array_equal((u[:, :, k // 8] >> (4 * (k % 8))) & 15, policy[:, k])
        np.testing.assert_array_equal((u[:, :, pw + k // 32] >> (k % 32)) & 1, beta[:, k])
        np.testing.assert_array_equal((u[:, :, pw + bw + k // 32] >> (k % 32)) & 1, choosable[:, k])


# ---------------------------------------------------------------- choices the paper leaves open

from conftest import poison  # noqa: E402
from reference.smdp import SMDP  # noqa: E402

from warp_sro.base.config import ConfigError  # noqa: E402


def _random_learners(rng, w, L, nset, K):
    start = rng.integers(0, w.nstate, L)
    goal = (start + rng.integers(1, w.nstate, L)) % w.nstate
    spec = smdp.LearnerSpec(start.astype(np.int32), goal.astype(np.int32),
                            rng.integers(0, nset, L).astype(np.int32),
                            np.array([0, 2, K] * L, np.int32)[:L],
                            (np.arange(L) % 3).astype(np.int32),  # uniform, NU, AE
                            rng.choice([1.0, 2.0, 4.0], L).astype(np.float32))
    # Random option policies (no-ops and moves into walls included) and terminations.
    policy = rng.integers(0, 5, (nset, K, w.nstate)).astype(np.int32)
    beta = (rng.random((nset, K, w.nstate)) < 0.3).astype(np.int32)
    size_ratio = rng.choice([0.5, 1.0, 2.0], (nset, K)).astype(np.float32)
    return spec, policy, beta, size_ratio


@pytest.mark.parametrize("tie_rule, option_choice, K",
                         [(r, c, 3) for r in ("lowest", "random", "lowest-move") for c in ("initiation", "no-immediate")]
                         + [("lowest", "initiation", 9), ("random", "no-immediate", 9)])  # K = 9: two words of policies
def test_smdp_with_options_matches_the_reference(device, rng, tie_rule, option_choice, K):
    w = gridworld.load("grid-2")
    L, nset, seed, total = 12, 2, 5, 300
    spec, policy, beta, size_ratio = _random_learners(rng, w, L, nset, K)
    # gamma and lr powers of 2: products are exact, so fused multiply-adds (CUDA) round as NumPy does.
    cfg = smdp.SMDPConfig(lr=0.5, gamma=0.5, eps_start=1.0, eps_end=0.25, eps_steps=200, train_horizon=40,
                          max_option_steps=6, tie_rule_train=tie_rule, tie_rule_eval=tie_rule,
                          option_choice=option_choice)
    learners = smdp.SMDPLearners(w, spec, policy, beta, size_ratio, cfg, total, seed=seed, device=device)
    ref = SMDP(w.next_state, spec.start, spec.goal, spec.optset, spec.nopt, spec.scheme, spec.ratio, policy, beta,
               size_ratio, init_rng(seed, L), cfg, total)
    for block in range(total // 25):
        learners.train(25, per_launch=10)
        for _ in range(25):
            ref.step()
        a = learners.arrays
        for name in ("state", "option", "opt_start", "opt_steps", "episode_steps", "last_option", "rng", "visits",
                     "decisions", "option_picks"):
            np.testing.assert_array_equal(a[name].numpy(), getattr(ref, name), err_msg=f"{name}, block {block}")
        np.testing.assert_allclose(a["q"].numpy(), ref.q, rtol=1e-6, atol=1e-7, err_msg=f"block {block}")
        np.testing.assert_allclose(a["opt_return"].numpy(), ref.opt_return, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(a["opt_discount"].numpy(), ref.opt_discount, rtol=1e-6)
        poison(learners._returns), poison(learners._steps)
        ret, steps = learners.evaluate(30)
        ref_ret, ref_steps = ref.evaluate(30)
        np.testing.assert_array_equal(steps, ref_steps, err_msg=f"evaluation steps, block {block}")
        np.testing.assert_allclose(ret, ref_ret, rtol=1e-6)
    assert (ref.q > 0).sum() > 0 and ref.option_picks.sum() > 0  # rewarded updates and options were covered
    assert ref.ties > 0  # and greedy ties


def _still_learners(L, seed, rule, device, start=None, goal=None, eval_rule="lowest"):
    # Greedy (epsilon 0) learners without options on an open 5 x 5 room; all Q start at 0.
    w = gridworld.load("open-5")
    start = np.full(L, 12) if start is None else start
    goal = np.full(L, -1) if goal is None else goal  # -1: never reached
    cfg = smdp.SMDPConfig(eps_start=0.0, eps_end=0.0, tie_rule_train=rule, tie_rule_eval=eval_rule)
    empty = np.zeros((1, 1, w.nstate), np.int32)
    return w, smdp.SMDPLearners(w, _spec(start, goal), empty, empty, np.ones((1, 1)), cfg, 100, seed=seed,
                                device=device)


def test_random_tie_rule_is_deterministic_per_seed_and_moves_where_lowest_stands_still(device):
    L, n = 16, 50
    runs = {}
    for name, seed, rule in [("lowest", 1, "lowest"), ("a", 1, "random"), ("b", 1, "random"), ("c", 2, "random")]:
        w, learners = _still_learners(L, seed, rule, device)
        learners.train(n)
        runs[name] = learners.state_dict()
    for k in runs["a"]:
        assert runs["a"][k].tobytes() == runs["b"][k].tobytes(), k  # same seed, same bytes
    assert not np.array_equal(runs["a"]["visits"], runs["c"]["visits"])  # another seed, other walks
    # With all Q at 0 every choice ties: lowest stands still on the no-op, random walks.
    assert (runs["lowest"]["visits"][:, 12] == n).all()
    assert ((runs["a"]["visits"] > 0).sum(axis=1) > 1).all()
    assert not (runs["a"]["q"] != 0).any()  # no reward, nothing learnt: every decision was a tie


def test_random_tie_rule_in_evaluation_has_its_own_stream(device):
    # Starts next to the goal, all Q 0: the lowest rule never gets there, random walks often do.
    L = 64
    start, goal = np.full(L, 12), np.full(L, 13)
    _, lowest = _still_learners(L, 3, "lowest", device, start, goal)
    ret, steps = lowest.evaluate(20)
    assert (ret == 0).all() and (steps == 20).all()
    _, a = _still_learners(L, 3, "lowest", device, start, goal, eval_rule="random")
    _, b = _still_learners(L, 3, "lowest", device, start, goal, eval_rule="random")
    rng0 = a.arrays["rng"].numpy().copy()
    ret_a, steps_a = a.evaluate(20)
    assert (ret_a > 0).sum() > L // 4 and (steps_a <= 20).all()
    np.testing.assert_array_equal(a.arrays["rng"].numpy(), rng0)  # the training stream is not advanced
    ret_again, steps_again = a.evaluate(20)  # evaluation is a function of the learners' state
    ret_b, steps_b = b.evaluate(20)
    for x, y in [(ret_a, ret_again), (steps_a, steps_again), (ret_a, ret_b), (steps_a, steps_b)]:
        assert x.tobytes() == y.tobytes()
    # Training after an evaluation is training without one.
    a.train(30)
    _, c = _still_learners(L, 3, "lowest", device, start, goal, eval_rule="random")
    c.train(30)
    for k, v in a.state_dict().items():
        assert v.tobytes() == c.state_dict()[k].tobytes(), k


@pytest.mark.parametrize("rule", ["lowest", "lowest-move"])
def test_greedy_tie_rules_pick_the_defined_choice(device, rng, rule):
    # Interior states of an open room (every move changes the state), Q in {0, 1}: many ties,
    # among actions and options; one greedy step shows the choice.
    w = gridworld.load("open-5")
    interior = np.array([w.state_index[r, c] for r in (2, 3, 4) for c in (2, 3, 4)])
    L, K = 200, 2
    start = rng.choice(interior, L)
    policy = rng.integers(1, 5, (1, K, w.nstate)).astype(np.int32)  # moves
    beta = np.zeros((1, K, w.nstate), np.int32)
    cfg = smdp.SMDPConfig(lr=1e-9, eps_start=0.0, eps_end=0.0, tie_rule_train=rule)
    learners = smdp.SMDPLearners(w, _spec(start, np.full(L, -1), nopt=K), policy, beta, np.ones((1, K)), cfg, 10,
                                 device=device)
    q0 = np.zeros((L, w.nstate, 5 + K), np.float32)
    q0[np.arange(L), start] = rng.integers(0, 2, (L, 5 + K))
    learners.arrays["q"].assign(q0)
    learners.train(1)
    qs = q0[np.arange(L), start]
    tied = [np.flatnonzero(row == row.max()) for row in qs]
    want = np.array([t[1] if rule == "lowest-move" and len(t) > 1 and t[0] == 0 else t[0] for t in tied])
    got_option = learners.arrays["option"].numpy()
    got_state = learners.arrays["state"].numpy()
    chose_option = got_option >= 0
    np.testing.assert_array_equal(chose_option, want >= 5)
    np.testing.assert_array_equal(got_option[chose_option], want[chose_option] - 5)
    action = np.where(want >= 5, policy[0, np.maximum(want - 5, 0), start], want)
    moved = w.next_state[start, action]
    np.testing.assert_array_equal(got_state, moved)
    noop_tied = np.array([len(t) > 1 and t[0] == 0 for t in tied])
    assert noop_tied.sum() > 20  # the no-op tied with some move often
    if rule == "lowest-move":
        assert (got_state[noop_tied] != start[noop_tied]).all()  # never the no-op where a move ties
    else:
        assert (got_state[noop_tied] == start[noop_tied]).all()


def _corridor(n):
    return gridworld.parse_map("#" * (n + 2) + "\n#" + "." * n + "#\n" + "#" * (n + 2))  # states 0..n-1


def test_evaluation_never_exceeds_its_cap_even_inside_an_option(device):
    # From 0 the greedy choice is an option going right to the goal 6 in 6 steps; a cap below 6
    # cuts the option and the episode there.
    w = _corridor(7)
    policy = np.full((1, 1, w.nstate), 2, np.int32)
    beta = np.zeros((1, 1, w.nstate), np.int32)
    cfg = smdp.SMDPConfig(gamma=0.9)
    learners = smdp.SMDPLearners(w, _spec([0], [6], nopt=1), policy, beta, np.ones((1, 1)), cfg, 10, device=device)
    q0 = np.zeros((1, w.nstate, 6), np.float32)
    q0[0, 0, 5] = 1.0
    learners.arrays["q"].assign(q0)
    for horizon in range(1, 9):
        poison(learners._returns), poison(learners._steps)
        ret, steps = learners.evaluate(horizon)
        assert steps[0] == min(horizon, 6)
        np.testing.assert_allclose(ret[0], 10.0 * 0.9**5 if horizon >= 6 else 0.0, rtol=1e-6)


@pytest.mark.parametrize("m,steps", [(1, 6), (3, 6), (4, 7), (5, 8), (None, 10)])
def test_max_option_steps_cuts_options_in_evaluation(device, m, steps):
    # The option from 0 goes right to 3 and stands there; cut after m steps, the greedy action
    # (right, Q 0.5) walks on to the goal 6: max(m, 3) + 3 steps (None: the 7 states).
    w = _corridor(7)
    policy = np.zeros((1, 1, w.nstate), np.int32)
    policy[0, 0, :3] = 2
    beta = np.zeros((1, 1, w.nstate), np.int32)
    cfg = smdp.SMDPConfig(gamma=0.9, max_option_steps=m)
    learners = smdp.SMDPLearners(w, _spec([0], [6], nopt=1), policy, beta, np.ones((1, 1)), cfg, 10, device=device)
    q0 = np.zeros((1, w.nstate, 6), np.float32)
    q0[0, :, 2] = 0.5
    q0[0, 0, 5] = 1.0
    learners.arrays["q"].assign(q0)
    ret, got = learners.evaluate(50)
    assert got[0] == steps
    np.testing.assert_allclose(ret[0], 10.0 * 0.9 ** (steps - 1), rtol=1e-6)


@pytest.mark.parametrize("m", [2, 4])
def test_max_option_steps_cuts_options_in_training(device, m):
    w = _corridor(7)
    policy = np.zeros((1, 1, w.nstate), np.int32)
    policy[0, 0, :3] = 2
    beta = np.zeros((1, 1, w.nstate), np.int32)
    cfg = smdp.SMDPConfig(lr=1e-9, eps_start=0.0, eps_end=0.0, max_option_steps=m)
    learners = smdp.SMDPLearners(w, _spec([0], [6], nopt=1), policy, beta, np.ones((1, 1)), cfg, 100, device=device)
    q0 = np.zeros((1, w.nstate, 6), np.float32)
    q0[0, :, 2] = 0.5
    q0[0, 0, 5] = 1.0
    learners.arrays["q"].assign(q0)
    taus = []
    for _ in range(60):
        learners.train(1)
        tau, o = learners.arrays["opt_steps"].numpy()[0], learners.arrays["option"].numpy()[0]
        assert tau <= m and (tau < m or o == -1)
        taus.append(tau)
    assert taus.count(m) >= 5  # options ran up to the cut, many times
    assert learners.arrays["option_picks"].numpy()[0] >= 5


@pytest.mark.parametrize("option_choice,want", [("initiation", 0), ("no-immediate", 3)])
def test_no_immediate_excludes_single_step_and_standing_options(device, option_choice, want):
    # At state 0 of a corridor: option 0 moves right onto its termination (one step), option 1
    # moves into the wall, option 2 is a no-op; option 3 moves right and goes on from there.
    w = _corridor(5)
    K = 4
    policy = np.full((1, K, w.nstate), 2, np.int32)
    policy[0, 1, 0], policy[0, 2, 0] = 1, 0
    beta = np.zeros((1, K, w.nstate), np.int32)
    beta[0, 0, 1] = 1
    cfg = smdp.SMDPConfig(lr=1e-9, eps_start=0.0, eps_end=0.0, option_choice=option_choice)
    learners = smdp.SMDPLearners(w, _spec([0], [4], nopt=K), policy, beta, np.ones((1, K)), cfg, 10, device=device)
    q0 = np.zeros((1, w.nstate, 5 + K), np.float32)
    q0[0, 0, 5:] = [4.0, 3.0, 2.0, 1.0]
    learners.arrays["q"].assign(q0)
    learners.train(1)
    assert learners.arrays["last_option"].numpy()[0] == want
    # Pure exploration offers each choosable option: all four, or option 3 alone.
    cfg = smdp.SMDPConfig(lr=1e-9, eps_start=1.0, eps_end=1.0, train_horizon=1, option_choice=option_choice)
    L = 256
    explorers = smdp.SMDPLearners(w, _spec(np.zeros(L), np.full(L, 4), nopt=K), policy, beta, np.ones((1, K)), cfg,
                                  10, device=device)
    explorers.train(1)
    picked = set(explorers.arrays["last_option"].numpy()[explorers.arrays["option_picks"].numpy() > 0].tolist())
    assert picked == ({0, 1, 2, 3} if option_choice == "initiation" else {3})


def test_new_choices_are_validated():
    for field in ("tie_rule_train", "tie_rule_eval", "option_choice"):
        with pytest.raises(ConfigError, match=f"smdp.{field}"):
            smdp.SMDPConfig(**{field: "first"}).validate()
    from warp_sro.tabular.evaluate import EvaluateConfig

    with pytest.raises(ConfigError, match="smdp.option_choice"):
        EvaluateConfig(smdp=smdp.SMDPConfig(option_choice="always")).validate_protocol()
    defaults = smdp.SMDPConfig()
    assert (defaults.tie_rule_train, defaults.tie_rule_eval, defaults.option_choice) == ("lowest", "lowest",
                                                                                       "initiation")


def test_the_choice_types_are_the_kernels_choices():
    """SMDPConfig's Literal types (what the command line lists) name exactly the kernels' rules."""
    import typing

    from warp_sro.kernels import smdp as smdp_kernels
    from warp_sro.tabular import smdp as smdp_mod

    assert typing.get_args(smdp_mod.TieRule) == smdp_kernels.TIE_RULES
    assert typing.get_args(smdp_mod.OptionChoice) == smdp_kernels.OPTION_CHOICES
