"""The gymnasium grid worlds (warp_sro.envs.grid): gymnasium's env checker, the vector env against a
NumPy reference and against gymnasium's own SyncVectorEnv (NEXT_STEP and SAME_STEP autoreset),
the standard vector wrappers, fresh outputs, seeding, rendering and the errors."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import warp as wp
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from reference.gridenv import GridEnvReference

import warp_sro.envs
import warp_sro.fetch
from warp_sro.envs import ENV_ID, GridWorldEnv, GridWorldVectorEnv
from warp_sro.envs.grid import COLORS
from warp_sro.tabular import gridworld

TINY = "#######\n#.....#\n#.#.#.#\n#.....#\n#######\n"  # 13 states


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.txt"
    path.write_text(TINY)
    return str(path)


@pytest.mark.parametrize("map_name, obs", [("grid-1", "index"), ("tiny", "rowcol"), ("tiny", "onehot")])
def test_check_env_passes(map_name, obs, tiny):
    env = gym.make(ENV_ID, map=tiny if map_name == "tiny" else map_name, obs=obs, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a checker warning fails the test
        check_env(env.unwrapped)
    obs0, info = env.reset(seed=0)
    assert obs0 in env.observation_space and 0 <= info["goal"] < env.unwrapped.world.nstate


def test_single_env_dynamics_and_time_limit(tiny):
    world = gridworld.load(tiny)
    env = gym.make(ENV_ID, map=tiny, start=(1, 1), goal=(1, 3), max_episode_steps=4)
    s, info = env.reset(seed=0)
    assert s == world.state_of(1, 1) and info["goal"] == world.state_of(1, 3)
    assert env.step(1)[:4] == (s, 0.0, False, False)  # left into the wall: stays put
    assert env.step(2)[1:4] == (0.0, False, False)
    s2, r, term, trunc, _ = env.step(2)  # reaches the goal: +10 (SMDPConfig.goal_reward), terminated
    assert (s2, r, term, trunc) == (world.state_of(1, 3), 10.0, True, False)
    env.reset()
    for _ in range(3):
        assert not env.step(0)[3]
    assert env.step(0)[3]  # truncated after max_episode_steps


def run_pair(venv, ref, steps, seed):
    actions = np.random.default_rng(seed).integers(0, 5, (steps, venv.num_envs))
    obs, info = venv.reset(seed=seed)
    np.testing.assert_array_equal(obs, ref.state)
    np.testing.assert_array_equal(info["goal"], ref.goal)
    counts = np.zeros(3, int)
    for t in range(steps):
        obs, rew, term, trunc, info = venv.step(actions[t])
        s, r, te, tr, fs, fg, _ = ref.step(actions[t])
        np.testing.assert_array_equal(obs, s, err_msg=f"step {t}")
        np.testing.assert_allclose(rew, r)
        np.testing.assert_array_equal(term, te)
        np.testing.assert_array_equal(trunc, tr)
        np.testing.assert_array_equal(info["goal"], ref.goal)
        ended = te | tr
        if venv.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            np.testing.assert_array_equal(info["_final_obs"], ended)
            np.testing.assert_array_equal(info["final_obs"][ended].astype(int), fs[ended])
            np.testing.assert_array_equal(info["final_info"]["goal"][ended], fg[ended])
        else:
            assert "final_obs" not in info
        counts += (te.sum(), tr.sum(), (s == ref.goal).sum())
    return counts


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("start, goal", [(None, None), (0, None), (4, 12)])
def test_vector_env_matches_numpy_reference(device, mode, start, goal, tiny):
    world = gridworld.load(tiny)
    venv = gym.make_vec(ENV_ID, num_envs=16, map=tiny, start=start, goal=goal, max_episode_steps=9, device=device,
                        autoreset_mode=mode)
    assert venv.metadata["autoreset_mode"] == mode
    ref = GridEnvReference(world.next_state, 16, -1 if start is None else start, -1 if goal is None else goal,
                           max_steps=9, same_step=mode == AutoresetMode.SAME_STEP, seed=5)
    terminated, truncated, _ = run_pair(venv, ref, 300, seed=5)
    assert terminated > 20 and truncated > 20  # both endings were exercised


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_matches_sync_vector_env(mode, tiny):
    """gymnasium's own SyncVectorEnv of the single env is the reference for the autoreset semantics."""
    kw = dict(num_envs=4, map=tiny, start=(1, 2), goal=(1, 4), max_episode_steps=8)
    ours = gym.make_vec(ENV_ID, autoreset_mode=mode, **kw)
    sync = gym.make_vec(ENV_ID, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **kw)
    actions = np.random.default_rng(0).choice(5, (200, 4), p=[0.05, 0.1, 0.45, 0.35, 0.05])
    for a, b in zip(ours.reset(seed=1), sync.reset(seed=1)):
        np.testing.assert_equal(a, b)
    ends = 0
    for t in range(200):
        mine, theirs = ours.step(actions[t]), sync.step(actions[t])
        for a, b in zip(mine[:4], theirs[:4]):
            np.testing.assert_array_equal(a, b, err_msg=f"step {t}")
        np.testing.assert_array_equal(mine[4]["goal"], theirs[4]["goal"])
        for key in ("_final_obs", "_final_info"):
            np.testing.assert_array_equal(mine[4].get(key, np.zeros(4, bool)), theirs[4].get(key, np.zeros(4, bool)))
        if "final_obs" in theirs[4]:
            m = theirs[4]["_final_obs"]
            np.testing.assert_array_equal(mine[4]["final_obs"][m].astype(int), theirs[4]["final_obs"][m].astype(int))
        ends += int(mine[2].sum())
    assert ends > 10


def test_vector_wrappers(device, tiny):
    venv = gym.make_vec(ENV_ID, num_envs=8, map=tiny, obs="rowcol", max_episode_steps=5, device=device)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(venv)
    scale = np.array(venv.unwrapped.world.shape, np.float32)
    envs = gym.wrappers.vector.TransformObservation(envs, lambda o: (o / scale).astype(np.float32),
                                                    observation_space=gym.spaces.Box(0, 1, (8, 2), np.float32),
                                                    single_observation_space=gym.spaces.Box(0, 1, (2,), np.float32))
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (8, 2) and obs.dtype == np.float32 and (obs < 1).all()
    lengths = []
    for _ in range(30):
        obs, rew, term, trunc, info = envs.step(np.zeros(8, int))  # the no-op: truncated at 5, reset on the 6th
        if "episode" in info:
            lengths += list(info["episode"]["l"][info["_episode"]])
            assert (info["episode"]["r"][info["_episode"]] == 0).all()
    assert len(lengths) == 5 * 8 and set(lengths) == {5}
    # FlattenObservation of the index observation is the one-hot observation of the same worlds
    flat = gym.wrappers.vector.FlattenObservation(gym.make_vec(ENV_ID, num_envs=4, map=tiny, device=device))
    onehot = gym.wrappers.vector.NormalizeObservation(gym.make_vec(ENV_ID, num_envs=4, map=tiny, obs="onehot",
                                                                    device=device))
    np.testing.assert_array_equal(flat.reset(seed=3)[0], onehot.env.reset(seed=3)[0])
    for a in (1, 2, 3, 4, 4):
        np.testing.assert_array_equal(flat.step(np.full(4, a))[0], onehot.env.step(np.full(4, a))[0])
    assert onehot.step(np.ones(4, int))[0].shape == (4, 13)


def test_outputs_are_not_overwritten(device, tiny):
    for obs_mode in ("index", "rowcol", "onehot"):
        venv = GridWorldVectorEnv(num_envs=6, map=tiny, obs=obs_mode, device=device)
        first = venv.reset(seed=2)
        kept = [np.array(x, copy=True) for x in first[:1]] + [first[1]["goal"].copy()]
        out = venv.step(np.full(6, 2))
        saved = [np.array(x, copy=True) for x in out[:4]]
        venv.step(np.full(6, 4))
        venv.reset(seed=99)
        np.testing.assert_array_equal(first[0], kept[0])
        np.testing.assert_array_equal(first[1]["goal"], kept[1])
        for a, b in zip(out[:4], saved):
            np.testing.assert_array_equal(a, b)


def test_zero_copy_mode_returns_the_device_buffers(device, tiny):
    venv = GridWorldVectorEnv(num_envs=4, map=tiny, device=device, copy=False, start=0, goal=12)
    obs, info = venv.reset(seed=0)
    assert isinstance(obs, wp.array) and obs.device == wp.get_device(device)
    actions = wp.array(np.full(4, 2), dtype=wp.int64, device=device)
    obs2, rew, term, trunc, _ = venv.step(actions)
    assert obs2.ptr == obs.ptr  # the same buffer, overwritten in place
    np.testing.assert_array_equal(obs2.numpy(), [1, 1, 1, 1])
    assert rew.dtype == wp.float32 and term.dtype == wp.bool


def test_seeding_reproduces(device, tiny):
    def episode(seed):
        venv = GridWorldVectorEnv(num_envs=32, map=tiny, max_episode_steps=4, device=device)
        obs, info = venv.reset(seed=seed)
        out = [obs, info["goal"]]
        for _ in range(12):
            obs, _, _, _, info = venv.step(np.full(32, 3))
            out += [obs, info["goal"]]
        return np.stack(out)

    np.testing.assert_array_equal(episode(7), episode(7))
    assert not np.array_equal(episode(7), episode(8))
    env = GridWorldEnv(map=tiny)
    draws = [env.reset(seed=3)[0] for _ in range(2)] + [env.reset(seed=4)[0] for _ in range(2)]
    assert draws[0] == draws[1] and draws[2] == draws[3]


def test_drawn_tasks_are_uniform_with_start_not_goal(tiny):
    venv = GridWorldVectorEnv(num_envs=4096, map=tiny)
    obs, info = venv.reset(seed=0)
    assert (obs != info["goal"]).all()
    for x in (obs, info["goal"]):
        counts = np.bincount(x, minlength=13)
        assert counts.min() > 4096 / 13 * 0.75 and counts.max() < 4096 / 13 * 1.25
    mask = np.zeros(4096, bool)
    mask[:10] = True
    obs2, _ = venv.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(obs2[10:], obs[10:])  # only the masked worlds were reset


def test_render(tiny):
    env = gym.make(ENV_ID, map=tiny, start=0, goal=12, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (5 * 8, 7 * 8, 3) and frame.dtype == np.uint8
    world = env.unwrapped.world
    (ar, ac), (gr, gc) = world.cells[0], world.cells[12]
    assert tuple(frame[ar * 8 + 4, ac * 8 + 4]) == COLORS["agent"]
    assert tuple(frame[gr * 8 + 4, gc * 8 + 4]) == COLORS["goal"]
    assert tuple(frame[0, 0]) == COLORS["wall"]
    venv = GridWorldVectorEnv(num_envs=3, map=tiny, render_mode="rgb_array", cell_pixels=4)
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 3 and frames[0].shape == (20, 28, 3)


def test_clear_errors(tiny):
    with pytest.raises(FileNotFoundError, match="no map named"):
        GridWorldEnv(map="grid-9")
    with pytest.raises(ValueError, match=r"start=\(0, 0\).*not a free cell"):
        GridWorldEnv(map=tiny, start=(0, 0))
    with pytest.raises(ValueError, match="not a state of"):
        GridWorldVectorEnv(map=tiny, goal=13)
    with pytest.raises(ValueError, match="the same state"):
        GridWorldEnv(map=tiny, start=3, goal=(1, 4))
    with pytest.raises(ValueError, match="obs='pixels'"):
        GridWorldEnv(map=tiny, obs="pixels")
    venv = GridWorldVectorEnv(num_envs=2, map=tiny, start=0, goal=12)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action 5 of world 1 is out of range"):
        venv.step(np.array([2, 5]))
    np.testing.assert_array_equal(venv.step(np.array([0, 0]))[0], [1, 0])  # world 1 stayed where it was
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        venv.step(np.zeros(3, int))


def test_registration_and_module_prefixed_id():
    spec = gym.spec(ENV_ID)
    assert spec.entry_point.endswith(":GridWorldEnv") and spec.vector_entry_point.endswith(":GridWorldVectorEnv")
    assert spec.max_episode_steps == 1000
    assert isinstance(gym.make("warp_sro.envs:warp_sro/GridWorld-v0").unwrapped, GridWorldEnv)
    assert warp_sro.envs.ENV_ID in gym.registry
    assert warp_sro.fetch.ENV_ID in gym.registry  # the Fetch env keeps its own registration


def test_seeds_the_streams_cannot_take_are_refused():
    """rand_init has 31 bits of seed: 2**31 would repeat seed 0's episodes, so it is refused."""
    venv = GridWorldVectorEnv(4, "grid-1")
    venv.reset(seed=2**31 - 1)
    with pytest.raises(ValueError, match=r"seeds 0..2,147,483,647"):
        venv.reset(seed=2**31)


def test_episode_limits_beyond_int32_and_too_many_worlds_are_refused(monkeypatch):
    with pytest.raises(ValueError, match="max_episode_steps=2147483648: .* up to 2,147,483,647"):
        GridWorldVectorEnv(2, "grid-1", max_episode_steps=2**31)
    GridWorldVectorEnv(2, "grid-1", max_episode_steps=2**31 - 1)
    with pytest.raises(ValueError, match=r"num_envs=2,147,483,648: .* at most about [\d,]+ worlds fit"):
        gym.make_vec("warp_sro/GridWorld-v0", num_envs=2**31)


def test_a_list_of_seeds_seeds_each_world_alone():
    """gymnasium's per-env seeds: reset(seed=[...]) (it raised "Seed must be a python integer")."""
    venv = gym.make_vec(ENV_ID, num_envs=4, map="grid-2")
    same, info = venv.reset(seed=[7, 7, 7, 7])
    assert (same == same[0]).all() and (info["goal"] == info["goal"][0]).all()  # one seed, one episode
    a, ia = venv.reset(seed=[1, 2, 3, 4])
    b, ib = venv.reset(seed=[2, 1, 4, 3])  # world i depends on its own seed only
    np.testing.assert_array_equal(a[[1, 0, 3, 2]], b)
    np.testing.assert_array_equal(ia["goal"][[1, 0, 3, 2]], ib["goal"])
    steps = [venv.step(np.full(4, 2))[0] for _ in range(3)]
    venv.reset(seed=[2, 1, 4, 3])
    np.testing.assert_array_equal([venv.step(np.full(4, 2))[0] for _ in range(3)], steps)
    mixed, _ = venv.reset(seed=[1, None, 3, None])
    assert mixed[0] == a[0] and mixed[2] == a[2]
    with pytest.raises(ValueError, match="needs 4 entries"):
        venv.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="entries are ints"):
        venv.reset(seed=[1, 2, "x", 4])


def test_the_default_task_is_learnable_from_its_observations():
    """GridWorld-v0 drew a new goal every episode that only info held; now its goal is the paper's
    (fixed), and the drawn-goal task has an id of its own with the goal in the observation."""
    env = gym.make(ENV_ID, map="grid-1")
    w = gridworld.load("grid-1")
    goals = {int(env.reset(seed=i)[1]["goal"]) for i in range(20)}
    assert goals == {w.top_right()} and env.observation_space == gym.spaces.Discrete(w.nstate)
    g = gym.make(warp_sro.envs.GOALS_ID, map="grid-1")
    assert g.observation_space == gym.spaces.MultiDiscrete([w.nstate, w.nstate])
    seen = set()
    for i in range(20):
        obs, info = g.reset(seed=i)
        assert obs[1] == info["goal"] and obs[0] != obs[1]
        seen.add(int(obs[1]))
    assert len(seen) > 10  # drawn per episode, and observed
    obs, *_, info = g.step(2)
    assert obs[1] == info["goal"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(g.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_the_vector_goal_task_observes_each_worlds_goal(mode, tiny):
    venv = gym.make_vec(warp_sro.envs.GOALS_ID, num_envs=6, map=tiny, autoreset_mode=mode, max_episode_steps=4)
    obs, info = venv.reset(seed=0)
    assert obs.shape == (6, 2) and (obs[:, 1] == info["goal"]).all()
    for _ in range(9):
        obs, _, term, trunc, info = venv.step(np.full(6, 2))
        assert (obs[:, 1] == info["goal"]).all()
        if mode == AutoresetMode.SAME_STEP and "final_obs" in info:
            for i in np.flatnonzero(info["_final_obs"]):
                assert info["final_obs"][i][1] == info["final_info"]["goal"][i]
    with pytest.raises(ValueError, match="needs copy=True"):
        GridWorldVectorEnv(num_envs=2, map=tiny, obs="index+goal", copy=False)
    with pytest.raises(ValueError, match="name one of bottom-left, top-right"):
        GridWorldEnv(map=tiny, goal="middle")
