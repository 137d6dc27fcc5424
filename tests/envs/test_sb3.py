"""Stable-Baselines3 on the batched Warp envs (warp_sro.envs.sb3): SB3's own checks, the adapter's
dones, terminal observations and truncation flags against gymnasium's SAME_STEP vector env, and
PPO and DQN training on it (SB3 is the sb3 extra; skipped without it)."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gymnasium.vector import AutoresetMode  # noqa: E402
from stable_baselines3 import DQN, PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor  # noqa: E402

from warp_sro.envs import ENV_ID, GOALS_ID  # noqa: E402
from warp_sro.envs.sb3 import SB3VecEnv, make_sb3  # noqa: E402


def test_sb3s_own_env_checker_passes_on_both_tasks():
    for env_id in (ENV_ID, GOALS_ID):
        check_env(gym.make(env_id, map="grid-1").unwrapped, warn=True)


def test_the_adapter_gives_sb3_the_episode_ends_gymnasium_gives(device):
    kw = dict(num_envs=6, map="open-4", max_episode_steps=7, device=device)
    ours = VecCheckNan(VecMonitor(make_sb3(ENV_ID, **kw)), raise_exception=True)
    ref = gym.make_vec(ENV_ID, autoreset_mode=AutoresetMode.SAME_STEP, vectorization_mode="vector_entry_point", **kw)
    ours.seed(3)
    obs = ours.reset()
    ref_obs, _ = ref.reset(seed=[3 + i for i in range(6)])
    np.testing.assert_array_equal(obs, ref_obs)
    rng = np.random.default_rng(0)
    episodes, truncations, terminations = 0, 0, 0
    for t in range(80):
        a = rng.integers(0, 5, 6)
        obs, rew, dones, infos = ours.step(a)
        r_obs, r_rew, r_term, r_trunc, r_info = ref.step(a)
        np.testing.assert_array_equal(obs, r_obs)
        np.testing.assert_array_equal(rew, r_rew)
        np.testing.assert_array_equal(dones, r_term | r_trunc)
        for i in range(6):
            if dones[i]:
                assert infos[i]["terminal_observation"] == r_info["final_obs"][i]
                assert infos[i]["TimeLimit.truncated"] == bool(r_trunc[i] and not r_term[i])
                assert "episode" in infos[i]  # VecMonitor's record of the episode
                episodes += 1
                truncations += int(r_trunc[i])
                terminations += int(r_term[i])
            else:
                assert "terminal_observation" not in infos[i] and "episode" not in infos[i]
    assert episodes > 20 and truncations > 0 and terminations > 0
    with pytest.raises(ValueError, match="SAME_STEP"):
        SB3VecEnv(gym.make_vec(ENV_ID, num_envs=2, map="open-4", vectorization_mode="vector_entry_point"))


def test_ppo_learns_a_small_map_on_the_adapter():
    venv = make_sb3(ENV_ID, 16, map="open-3", obs="onehot", max_episode_steps=30)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=128, seed=0, verbose=0)
    start = evaluate(model, venv)
    model.learn(6_000)
    assert model.num_timesteps >= 6_000
    assert evaluate(model, venv) > max(start, 0.5)  # most greedy episodes reach the goal


def test_dqn_trains_on_the_adapter():
    venv = make_sb3(ENV_ID, 4, map="open-3", obs="onehot", max_episode_steps=30)
    model = DQN("MlpPolicy", venv, learning_starts=100, train_freq=4, seed=0, verbose=0)
    model.learn(2_000)
    assert model.num_timesteps >= 2_000 and model.replay_buffer.size() > 0


def evaluate(model, venv, steps: int = 60) -> float:
    """The share of greedy episodes that reach the goal within ``steps`` decisions."""
    obs = venv.reset()
    reached = np.zeros(venv.num_envs, bool)
    ended = np.zeros(venv.num_envs, bool)
    for _ in range(steps):
        a, _ = model.predict(obs, deterministic=True)
        obs, rew, dones, infos = venv.step(a)
        reached |= (rew > 0) & ~ended
        ended |= dones
    return float(reached.mean())


def test_the_adapter_takes_the_fetch_vector_env():
    pytest.importorskip("mujoco_warp")
    import warp_sro.fetch  # noqa: F401  (registers FetchReach)

    env = gym.make_vec("warp_sro/FetchReach-v4", num_envs=2, device="cpu", autoreset_mode=AutoresetMode.SAME_STEP,
                       max_episode_steps=3)
    venv = VecCheckNan(SB3VecEnv(env), raise_exception=True)
    obs = venv.reset()
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"} and obs["observation"].shape == (2, 10)
    for t in range(3):
        obs, rew, dones, infos = venv.step(np.zeros((2, 4), np.float32))
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)
    assert infos[0]["terminal_observation"]["observation"].shape == (10,)
