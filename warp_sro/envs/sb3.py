"""Stable-Baselines3 on the batched Warp envs: ``SB3VecEnv`` is SB3's ``VecEnv`` over a gymnasium
vector env that resets by itself at the same step (``GridWorldVectorEnv``, the Fetch vector env):
one kernel launch steps every world, and SB3 gets what its algorithms expect: NumPy observations,
``dones`` = terminated or truncated, ``infos[i]["terminal_observation"]`` (the observation the
episode ended on; the returned one is the next episode's first) and ``infos[i]["TimeLimit.truncated"]``.

    from stable_baselines3 import PPO
    from warp_sro.envs.sb3 import make_sb3
    venv = make_sb3("warp_sro/GridWorld-v0", num_envs=64, map="grid-1")
    PPO("MlpPolicy", venv).learn(100_000)

SB3 is the ``sb3`` extra (``pip install 'warp-sro[sb3]'``); this module imports it, the rest of
``warp_sro.envs`` does not. Hand-written because SB3 takes its own VecEnv, not gymnasium's vector
API (gymnasium.make_vec's envs are refused by PPO), and no library bridges the two.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv


class SB3VecEnv(VecEnv):
    """SB3's VecEnv over ``env``, a gymnasium VectorEnv with ``autoreset_mode`` SAME_STEP (its
    ``info["final_obs"]`` is the terminal observation). infos are one dict per world, kept from step
    to step and emptied where they were written (so a step costs O(worlds that ended), not O(worlds))."""

    def __init__(self, env: gym.vector.VectorEnv):
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"SB3VecEnv needs a vector env that resets at the same step (autoreset_mode=SAME_STEP), "
                             f"got {mode}: make it with autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP "
                             "(or use make_sb3)")
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._infos = [{} for _ in range(env.num_envs)]
        self._dirty = np.zeros(env.num_envs, bool)
        self._actions = None
        self._seeds = None

    def reset(self):
        seed = self._seeds
        self._seeds = None
        obs, _ = self.env.reset(seed=seed)
        self._clear()
        return obs

    def step_async(self, actions):
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        self._clear()
        dones = np.asarray(terminated) | np.asarray(truncated)
        ended = np.flatnonzero(dones)
        if ended.size:
            final = info["final_obs"]
            for i in ended:
                d = self._infos[i]
                d["terminal_observation"] = final[i]
                d["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            self._dirty[ended] = True
        return obs, np.asarray(reward, dtype=np.float32), dones, self._infos

    def _clear(self):
        for i in np.flatnonzero(self._dirty):
            self._infos[i].clear()  # what this or a wrapper (VecMonitor's "episode") wrote last step
        self._dirty[:] = False

    def seed(self, seed: int | None = None):
        """The next reset's seed: world i gets seed + i (SB3's convention)."""
        self._seeds = None if seed is None else [int(seed) + i for i in range(self.num_envs)]
        return self._seeds or [None] * self.num_envs

    def close(self):
        self.env.close()

    def render(self, mode: str | None = None):
        return self.env.render()

    # SB3's attribute access: the worlds share one env object, so every index sees the same value
    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env.unwrapped, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.env.unwrapped, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        result = getattr(self.env.unwrapped, method_name)(*args, **kwargs)
        return [result] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [isinstance(self.env, wrapper_class)] * len(self._indices(indices))

    def _indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)


def make_sb3(env_id: str, num_envs: int, **kwargs) -> SB3VecEnv:
    """``gymnasium.make_vec(env_id, num_envs, autoreset_mode=SAME_STEP, **kwargs)`` as SB3's VecEnv
    (the env's own vector entry point: one kernel launch a step; importing this module imported
    ``warp_sro.envs``, which registers the grid worlds)."""
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    return SB3VecEnv(env)
