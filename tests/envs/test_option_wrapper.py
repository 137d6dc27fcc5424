"""Options as extra actions (warp_sro.envs.options): returns and step counts of hand-computed
episodes on a 5-cell corridor, the vector wrapper against the NumPy reference and against the
project's own option lengths (options.option_lengths) for the Successor Options of grid-1."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from reference.gridenv import GridEnvReference

from warp_sro.envs import (
    ENV_ID,
    GridWorldEnv,
    GridWorldVectorEnv,
    OptionsWrapper,
    VectorOptionsWrapper,
    option_arrays,
    successor_options,
)
from warp_sro.tabular import gridworld
from warp_sro.tabular.options import option_lengths

CORRIDOR = "#######\n#.....#\n#######\n"  # states 0..4, left to right
RIGHT, LEFT = 2, 1
# option 0 runs right and stops at the east end (state 4); option 1 runs left and stops at state 0
POLICY = np.array([[RIGHT] * 5, [LEFT] * 5])
BETA = np.array([[0, 0, 0, 0, 1], [1, 0, 0, 0, 0]])
GAMMA = 0.9


@pytest.fixture
def corridor(tmp_path):
    path = tmp_path / "corridor.txt"
    path.write_text(CORRIDOR)
    return str(path)


def test_single_wrapper_hand_computed_episode(corridor):
    env = OptionsWrapper(gym.make(ENV_ID, map=corridor, start=2, goal=0), POLICY, BETA, gamma=GAMMA)
    assert env.action_space == gym.spaces.Discrete(7)
    s, info = env.reset(seed=0)
    assert s == 2 and info["action_mask"].tolist() == [True] * 5 + [True, True]
    s, r, term, trunc, info = env.step(5)  # option 0: 2 -> 3 -> 4, where beta = 1
    assert (s, r, term, info["option"], info["option_steps"]) == (4, 0.0, False, 0, 2)
    assert info["action_mask"].tolist() == [True] * 5 + [False, True]
    s, r, term, trunc, info = env.step(5)  # option 0 where it terminates: one step of pi (into the wall)
    assert (s, r, info["option_steps"]) == (4, 0.0, 1)
    s, r, term, trunc, info = env.step(6)  # option 1: 4 -> 3 -> 2 -> 1 -> 0, the goal on the 4th step
    assert (s, term, trunc, info["option"], info["option_steps"]) == (0, True, False, 1, 4)
    assert r == pytest.approx(GAMMA**3 * 10.0)  # R = sum_j gamma^j r_{t+j}
    s, r, term, trunc, info = env.step(RIGHT)
    assert (r, info["option"], info["option_steps"]) == (0.0, -1, 1)


def test_single_wrapper_cap_and_time_limit(corridor):
    env = OptionsWrapper(gym.make(ENV_ID, map=corridor, start=4, goal=0), POLICY, BETA, gamma=GAMMA,
                         max_option_steps=2)
    env.reset(seed=0)
    assert env.step(6)[0] == 2 and env.step(6)[1:3] == (10.0 * GAMMA, True)  # cut at 2 steps, then 2 -> 1 -> 0
    env = OptionsWrapper(gym.make(ENV_ID, map=corridor, start=4, goal=0, max_episode_steps=3), POLICY, BETA)
    env.reset(seed=0)
    s, r, term, trunc, info = env.step(6)  # the time limit ends the option: 4 -> 3 -> 2 -> 1
    assert (s, r, term, trunc, info["option_steps"]) == (1, 0.0, False, True, 3)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_wrapper_hand_computed(device, mode, corridor):
    venv = VectorOptionsWrapper(GridWorldVectorEnv(num_envs=3, map=corridor, start=2, goal=0, device=device,
                                                   autoreset_mode=mode), POLICY, BETA, gamma=GAMMA)
    assert venv.single_action_space == gym.spaces.Discrete(7)
    venv.reset(seed=0)
    obs, r, term, trunc, info = venv.step(np.array([5, RIGHT, 6]))
    same = mode == AutoresetMode.SAME_STEP
    np.testing.assert_array_equal(obs, [4, 3, 2 if same else 0])  # world 2 reached the goal (reset there in SAME_STEP)
    np.testing.assert_allclose(r, [0.0, 0.0, GAMMA * 10.0], rtol=1e-6)
    np.testing.assert_array_equal(term, [False, False, True])
    np.testing.assert_array_equal(info["option_steps"], [2, 1, 2])
    np.testing.assert_array_equal(info["option"], [0, -1, 1])
    if same:
        assert info["final_obs"][2] == 0 and info["_final_obs"].tolist() == [False, False, True]
    # where each option may start: world 0 at 4, world 1 at 3, world 2 at 2 (SAME_STEP) or the goal 0
    np.testing.assert_array_equal(venv.action_mask()[:, 5:], [[False, True], [True, True], [True, same]])
    obs, r, term, trunc, info = venv.step(np.array([6, 6, 0 if same else 5]))
    if same:  # world 2 starts again at 2 and steps a no-op
        np.testing.assert_array_equal(info["option_steps"], [4, 3, 1])
    else:  # the NEXT_STEP reset of world 2 takes no step
        np.testing.assert_array_equal(info["option_steps"], [4, 3, 0])
        np.testing.assert_array_equal(info["option"], [1, 1, -1])
    np.testing.assert_allclose(r, [GAMMA**3 * 10.0, GAMMA**2 * 10.0, 0.0], rtol=1e-6)
    np.testing.assert_array_equal(term, [True, True, False])


def test_vector_wrapper_matches_reference(device):
    world = gridworld.load("grid-1")
    rng = np.random.default_rng(1)
    K = 3
    policy = rng.integers(0, 5, (K, world.nstate))
    beta = (rng.random((K, world.nstate)) < 0.15).astype(np.int32)
    venv = VectorOptionsWrapper(GridWorldVectorEnv(num_envs=32, map=world, max_episode_steps=40, device=device,
                                                   autoreset_mode="SameStep"), policy, beta, gamma=GAMMA,
                                max_option_steps=12)
    ref = GridEnvReference(world.next_state, 32, -1, -1, 40, True, seed=11, policy=policy, beta=beta, gamma=GAMMA,
                           max_option_steps=12)
    np.testing.assert_array_equal(venv.reset(seed=11)[0], ref.state)
    choices = rng.integers(0, 5 + K, (150, 32))
    for t in range(150):
        obs, r, term, trunc, info = venv.step(choices[t])
        s, rr, te, tr, fs, _, steps = ref.step(choices[t])
        np.testing.assert_array_equal(obs, s, err_msg=f"step {t}")
        np.testing.assert_allclose(r, rr, rtol=1e-5)
        np.testing.assert_array_equal(term, te)
        np.testing.assert_array_equal(trunc, tr)
        np.testing.assert_array_equal(info["option_steps"], steps)


def test_successor_options_run_as_long_as_the_project_says(device):
    """Every Successor Option of grid-1 from every state where it may start takes as many steps as
    options.option_lengths counts (its greedy path to beta = 1), unless the episode ends first."""
    opts = successor_options("grid-1", k=4, seed=0, sr="exact")
    policy, beta = option_arrays(opts)
    world = gridworld.load("grid-1")
    lengths, ends = option_lengths(world, policy, beta)
    assert ends.all()
    venv = VectorOptionsWrapper(GridWorldVectorEnv(num_envs=2048, map=world, max_episode_steps=0, device=device,
                                                   autoreset_mode="SameStep"), opts)
    checked = 0
    obs, _ = venv.reset(seed=0)
    for k in range(4):
        s0 = obs
        obs, _, term, _, info = venv.step(np.full(2048, 5 + k))
        ok = (beta[k, s0] == 0) & ~term
        np.testing.assert_array_equal(info["option_steps"][ok], lengths[k, s0[ok]])
        assert (beta[k, obs[ok]] == 1).all()
        checked += ok.sum()
    assert checked > 2048


def test_option_errors(corridor):
    with pytest.raises(ValueError, match="over 5 states but the env has 121"):
        OptionsWrapper(GridWorldEnv(map="grid-1"), POLICY, BETA)
    with pytest.raises(TypeError, match="obs='index'"):
        OptionsWrapper(GridWorldEnv(map=corridor, obs="onehot"), POLICY, BETA)
    with pytest.raises(ValueError, match="actions 0..4"):
        option_arrays(POLICY + 3, BETA)
    with pytest.raises(ValueError, match="0 .* or 1"):
        option_arrays(POLICY, BETA * 2)
    with pytest.raises(TypeError, match=".policy and .beta"):
        option_arrays(POLICY)
    venv = gym.wrappers.vector.RecordEpisodeStatistics(GridWorldVectorEnv(num_envs=2, map=corridor))
    with pytest.raises(TypeError, match="wrap the env"):
        VectorOptionsWrapper(venv, POLICY, BETA)
    env = OptionsWrapper(GridWorldEnv(map=corridor), POLICY, BETA)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="the 2 options"):
        env.step(7)


class _Shifted(gym.Wrapper):
    """The corridor with its observations and actions numbered from 5 and 3 (Discrete(n, start))."""

    def __init__(self, env):
        super().__init__(env)
        self.observation_space = gym.spaces.Discrete(env.observation_space.n, start=5)
        self.action_space = gym.spaces.Discrete(env.action_space.n, start=3)

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        return int(obs) + 5, info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(int(action) - 3)
        return int(obs) + 5, r, term, trunc, info


def test_spaces_that_start_above_zero_are_offset(corridor):
    plain = OptionsWrapper(GridWorldEnv(corridor, start=(1, 1), goal=(1, 5)), POLICY, BETA, gamma=GAMMA)
    shifted = OptionsWrapper(_Shifted(GridWorldEnv(corridor, start=(1, 1), goal=(1, 5))), POLICY, BETA, gamma=GAMMA)
    assert shifted.action_space == gym.spaces.Discrete(5 + 2, start=3)
    o1, i1 = plain.reset(seed=0)
    o2, i2 = shifted.reset(seed=0)
    assert o2 == o1 + 5 and np.array_equal(i1["action_mask"], i2["action_mask"])
    a, b = plain.step(5), shifted.step(5 + 3)  # option 0 (RIGHT to the end)
    assert b[0] == a[0] + 5 and b[1:4] == a[1:4] and b[4]["option_steps"] == a[4]["option_steps"] == 4
    with pytest.raises(ValueError, match=r"3..7 are the env's actions"):
        shifted.step(2)


@pytest.mark.parametrize("bad", [2.5, "5", float("nan"), None, True])
def test_actions_that_are_not_integers_are_refused(corridor, bad):
    env = OptionsWrapper(GridWorldEnv(corridor, start=(1, 1), goal=(1, 5)), POLICY, BETA)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="an integer"):
        env.step(bad)
    assert env.step(np.int64(1))[4]["option"] == -1 and env.step(np.array(5))[4]["option"] == 0


def test_max_option_steps_zero_is_refused_as_the_vector_wrapper_does(corridor):
    with pytest.raises(ValueError, match="max_option_steps=0: at least 1 step"):
        OptionsWrapper(GridWorldEnv(corridor), POLICY, BETA, max_option_steps=0)


def test_an_observation_outside_the_space_is_named(corridor):
    class Outside(gym.Wrapper):
        def reset(self, **kw):
            return 99, {}

    env = OptionsWrapper(Outside(GridWorldEnv(corridor)), POLICY, BETA)
    with pytest.raises(ValueError, match=r"observation 99 is not in the env's observation space Discrete\(5\)"):
        env.reset()


def test_episode_statistics_inside_the_wrapper_are_the_envs_own(corridor):
    """RecordEpisodeStatistics inside OptionsWrapper reports what the env paid and its primitive steps;
    outside it sees the discounted returns of decisions (the order docs/envs.md gives)."""
    inner = OptionsWrapper(gym.wrappers.RecordEpisodeStatistics(gym.make(ENV_ID, map=corridor, start=4, goal=0)),
                           POLICY, BETA, gamma=GAMMA)
    outer = gym.wrappers.RecordEpisodeStatistics(OptionsWrapper(gym.make(ENV_ID, map=corridor, start=4, goal=0),
                                                                POLICY, BETA, gamma=GAMMA))
    stats = {}
    for name, env in (("inside", inner), ("outside", outer)):
        env.reset(seed=0)
        _, r, term, _, info = env.step(5 + 1)  # option 1: four steps left to the goal
        assert term and info["option_steps"] == 4 and info["env_reward"] == 10.0
        assert r == pytest.approx(10.0 * GAMMA ** 3)  # the option's discounted return R
        stats[name] = info["episode"]
    assert (stats["inside"]["r"], stats["inside"]["l"]) == (10.0, 4)  # the env's return and primitive steps
    assert stats["outside"]["r"] == pytest.approx(10.0 * GAMMA ** 3) and stats["outside"]["l"] == 1  # one decision


def test_the_vector_wrapper_reports_what_the_env_paid(corridor):
    venv = VectorOptionsWrapper(gym.make_vec(ENV_ID, num_envs=3, map=corridor, start=4, goal=0, step_reward=-1.0),
                                POLICY, BETA, gamma=GAMMA)
    venv.reset(seed=0)
    _, r, term, _, info = venv.step(np.array([5 + 1, 1, 5 + 0]))  # option 1 to the goal; left; option 0 (stops at once)
    np.testing.assert_array_equal(info["option_steps"], [4, 1, 1])
    np.testing.assert_array_equal(term, [True, False, False])
    np.testing.assert_allclose(info["env_reward"], [-3.0 + 10.0, -1.0, -1.0])
    np.testing.assert_allclose(r[0], -1.0 - GAMMA - GAMMA ** 2 + 10.0 * GAMMA ** 3, rtol=1e-6)
