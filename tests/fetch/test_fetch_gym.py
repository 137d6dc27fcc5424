"""Fetch-Reach for gymnasium users (warp_sro.fetch.gym): the single env, the NumPy vector env with
NEXT_STEP auto reset against the zero-copy engine's SAME_STEP stream, the vector wrappers, copies
and seeding."""

import warnings

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp")

import warp_sro.fetch  # noqa: E402  (registers ENV_ID: each test finds it whatever ran before it)

ENV_ID = warp_sro.fetch.ENV_ID


# ---- gymnasium users' contract: the single env, the NumPy vector env, NEXT_STEP, the wrappers -------


def _known_warning(w):
    """Warnings given here by design: unbounded observation boxes (FetchReach-v4's too), and no
    OpenGL on a machine without a display (GLFW's, then the sketch fallback's)."""
    return w.category.__name__ == "GLFWError" or any(s in str(w.message) for s in ("infinity", "mujoco.Renderer"))


def test_single_env_passes_check_env_and_time_limit(device):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from warp_sro.fetch.gym import FetchReachEnv

    env = gym.make(ENV_ID, device=device)
    assert isinstance(env, gym.wrappers.TimeLimit) and env.spec.max_episode_steps == 50
    assert type(env.unwrapped) is FetchReachEnv and env.unwrapped.worlds.nworld == 1
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # also makes two more from the spec: render_mode="rgb_array", and one closed twice
    assert not [str(w.message) for w in seen if not _known_warning(w)]
    # TimeLimit ends the episodes (the env never truncates by itself, as FetchReach-v4); NumPy in and out
    short = gym.make(ENV_ID, device=device, max_episode_steps=3, n_substeps=1)
    obs, info = short.reset(seed=1)
    assert obs in short.observation_space and isinstance(info["is_success"], np.float32)
    assert [short.step(np.zeros(4))[3] for _ in range(3)] == [False, False, True]
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        short.step(np.zeros((1, 4)))
    with pytest.raises(TypeError, match="TimeLimit"):
        FetchReachEnv(device=device, max_episode_steps=10)


def _host_step(obs, reward, terminated, truncated, success):
    """One step of a stream as NumPy: obs flattened in a fixed key order."""
    obs = np.concatenate([np.asarray(obs[k]) for k in ("observation", "achieved_goal", "desired_goal")], axis=-1)
    return obs, np.asarray(reward, np.float64), np.asarray(terminated), np.asarray(truncated), np.asarray(success)


def _t(x):
    return x.detach().cpu().numpy().copy()


def test_next_step_stream_is_the_same_step_stream_with_reset_steps_inserted(device, rng):
    """Episodes of 3 steps in 2 worlds, one physics substep (the contract, not the physics). The
    engine (torch views, SAME_STEP) gives the stream; NEXT_STEP must return each episode's final
    observation on its last step, then a reset step (the reset observation, reward 0, terminated and
    truncated False; that step's actions ignored) before the engine's next step. The default
    make_vec env and gymnasium's own SyncVectorEnv of single envs both give exactly that stream, and
    the NumPy SAME_STEP mode gives the engine's."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    from warp_sro.fetch.gym import FetchReachVectorEnv

    kw = dict(num_envs=2, device=device, max_episode_steps=3, n_substeps=1)
    views = gym.make_vec(ENV_ID, torch_views=True, **kw)
    actions = rng.uniform(-1, 1, (6, 2, 4)).astype(np.float32)
    obs, info = views.reset(seed=[5, 6])  # what the NumPy envs' seed=5 gives world w: 5 + w
    same = [_host_step({k: _t(v) for k, v in obs.items()}, 0.0, False, False, _t(info["is_success"]))]
    final_obs = []
    nxt, next_actions = [same[0]], []
    for a in actions:
        obs, reward, terminated, truncated, info = views.step(torch.as_tensor(a))
        o = {k: _t(v) for k, v in obs.items()}
        f = {k: _t(v) for k, v in info["final_obs"].items()}
        r, te, tr, s = _t(reward), _t(terminated), _t(truncated), _t(info["is_success"])
        reset_s = (np.linalg.norm(o["achieved_goal"] - o["desired_goal"], axis=1) < 0.05).astype(np.float32)
        same.append(_host_step(o, r, te, tr, np.where(tr, reset_s, s)))
        final_obs.append(_host_step(f, r, te, tr, s)[0])
        nxt.append(_host_step(f, r, te, tr, s))
        next_actions.append(a)
        if tr.any():
            assert tr.all()
            nxt.append(_host_step(o, np.zeros(2), np.zeros(2, bool), np.zeros(2, bool), reset_s))
            next_actions.append(np.ones((2, 4), np.float32))  # ignored: the reset step runs no physics
    assert len(nxt) == 1 + 6 + 2

    def run(env, acts):
        obs, info = env.reset(seed=5)
        out = [_host_step(obs, 0.0, False, False, info["is_success"])]
        for a in acts:
            obs, reward, terminated, truncated, info = env.step(a)
            out.append(_host_step(obs, reward, terminated, truncated, info["is_success"]))
        return out, info

    vec = gym.make_vec(ENV_ID, **kw)
    sync = gym.make_vec(ENV_ID, vectorization_mode="sync", **kw)  # gymnasium's NEXT_STEP over make()'s envs
    same_np = gym.make_vec(ENV_ID, autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    assert type(vec) is FetchReachVectorEnv and vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert sync.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    for env, acts, want in ((vec, next_actions, nxt), (sync, next_actions, nxt), (same_np, actions, same)):
        got, info = run(env, acts)
        assert len(got) == len(want)
        for t, (g, w) in enumerate(zip(got, want)):
            for x, y in zip(g, w):
                np.testing.assert_array_equal(x, y, err_msg=f"{env} step {t}")
    # SAME_STEP's last step ended the second episodes: final_obs as SyncVectorEnv lays it out
    assert info["_final_obs"].all() and info["final_obs"].dtype == object
    np.testing.assert_array_equal(_host_step(info["final_obs"][1], 0, 0, 0, 0)[0], final_obs[-1][1])
    np.testing.assert_array_equal(info["final_info"]["is_success"], nxt[-2][4])


def test_vector_wrappers_on_the_numpy_vector_env(device, rng):
    """RecordEpisodeStatistics (NumPy + torch was a TypeError) over FlattenObservation (refused a
    SAME_STEP env) counts 50-step episodes whose returns are the summed rewards, and not the reset
    step. One physics substep keeps the 54 steps cheap."""
    import gymnasium as gym
    from gymnasium.wrappers.vector import FlattenObservation, RecordEpisodeStatistics

    vec = gym.make_vec(ENV_ID, num_envs=2, device=device, n_substeps=1, reward_type="dense")
    env = RecordEpisodeStatistics(FlattenObservation(vec))
    obs, _ = env.reset(seed=3)
    assert obs.shape == (2, 16) and obs.dtype == np.float32 and obs in env.observation_space
    total = np.zeros(2)
    for t in range(50):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, (2, 4)))
        total += reward
        assert ("episode" in info) == (t == 49) and truncated.all() == (t == 49)
    assert reward.dtype == np.float64 and (total < 0).all()
    np.testing.assert_array_equal(info["episode"]["l"], [50, 50])
    np.testing.assert_allclose(info["episode"]["r"], total)
    # sorted keys: achieved_goal (the gripper), desired_goal, observation (gripper first)
    np.testing.assert_array_equal(obs[:, :3], obs[:, 6:9])
    _, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, (2, 4)))  # the reset step
    assert not reward.any() and not terminated.any() and not truncated.any() and "episode" not in info
    for _ in range(3):
        env.step(rng.uniform(-1, 1, (2, 4)))
    assert env.episode_count == 2 and env.episode_lengths.tolist() == [3, 3]


def test_numpy_vector_env_returns_copies_and_reproduces_seeds(device, rng):
    import copy

    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    from warp_sro.fetch.gym import FetchReachVectorEnv, vector_env

    env = gym.make_vec(ENV_ID, num_envs=2, device=device, n_substeps=1)
    actions = rng.uniform(-1, 1, (2, 2, 4)).astype(np.float32)
    obs0, _ = env.reset(seed=11)
    kept = copy.deepcopy(obs0)
    obs1 = env.step(actions[0])[0]
    for key in obs0:  # the reset observation survives the next step: no buffer is shared
        np.testing.assert_array_equal(obs0[key], kept[key])
        assert type(obs1[key]) is np.ndarray and obs1[key].dtype == np.float32 and not np.shares_memory(obs0[key], obs1[key])
        if device == "cpu":
            assert not np.shares_memory(obs1[key], env.worlds.obs[key].numpy())
    assert not np.array_equal(obs0["observation"], obs1["observation"])
    assert not np.array_equal(obs0["desired_goal"][0], obs0["desired_goal"][1])  # worlds seeded 11 and 12
    # the same seed and actions reproduce the stream; reset() goes on to new goals
    again = env.reset(seed=11)[0]
    for key in obs0:
        np.testing.assert_array_equal(again[key], obs0[key])
    np.testing.assert_array_equal(env.step(actions[0])[0]["observation"], obs1["observation"])
    assert not np.array_equal(env.reset()[0]["desired_goal"], obs0["desired_goal"])
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(ValueError, match="DISABLED"):
        FetchReachVectorEnv(2, device, autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="SAME_STEP"):
        vector_env(2, device=device, torch_views=True, autoreset_mode="NextStep")


def test_non_finite_actions_and_seeds_beyond_31_bits_are_refused():
    from warp_sro.fetch.env import FetchReachVec

    env = FetchReachVec(2, "cpu", seed=0)
    env.reset(seed=2**31 - 1)
    for bad in (2**31, [0, 2**31]):
        with pytest.raises(ValueError, match=r"seeds 0..2,147,483,647"):
            env.reset(seed=bad)
    for value in (float("nan"), float("inf"), -float("inf")):
        actions = np.zeros((2, 4), np.float32)
        actions[1, 2] = value
        with pytest.raises(ValueError, match=f"world 1's action 2 is {value}"):
            env.step(actions)
    env.step(np.full((2, 4), 5.0, np.float32))  # finite numbers beyond [-1, 1] are clipped, as documented
