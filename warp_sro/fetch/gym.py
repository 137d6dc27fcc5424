"""Fetch-Reach for gymnasium users: a single env and a NumPy vector env over the Warp worlds.

``import warp_sro.fetch`` registers ``warp_sro/FetchReach-v4`` with both entry points:

- ``gymnasium.make("warp_sro/FetchReach-v4", device=...)``: :class:`FetchReachEnv`, one world,
  NumPy in and out, passing ``gymnasium.utils.env_checker.check_env``. As FetchReach-v4 itself,
  it never truncates by itself: ``gymnasium.make`` wraps it in ``TimeLimit`` (the registered 50
  steps, or ``max_episode_steps=``).
- ``gymnasium.make_vec("warp_sro/FetchReach-v4", num_envs=N, device=...)``:
  :class:`FetchReachVectorEnv`, N worlds on one device with what gymnasium's vector API promises
  by default: NumPy observations, rewards (float64) and flags, fresh copies that the next step does
  not overwrite, and ``AutoresetMode.NEXT_STEP`` (the step after a truncated one returns the reset
  observation with reward 0, terminated and truncated False, and ignores that step's actions).
  ``autoreset_mode=AutoresetMode.SAME_STEP`` gives SyncVectorEnv's same-step layout instead
  (``info["final_obs"]``: an object array of each finished world's last observation). Episodes
  are ``max_episode_steps`` long (the registered 50; ``make_vec(..., max_episode_steps=N)``).
  The standard vector wrappers apply (``RecordEpisodeStatistics``, ``FlattenObservation`` and the
  other observation wrappers).
- ``gymnasium.make_vec(..., torch_views=True)``: the zero-copy opt-in for code that owns the
  buffers, :class:`warp_sro.fetch.env.FetchReachVec` itself: torch tensors on the device that
  are views of the Warp arrays (the next step overwrites them) and SAME_STEP auto reset. The
  project's own successor-feature collection and PPO run on it.

Seeds follow SyncVectorEnv: ``reset(seed=s)`` seeds world w with s + w, so world w of the vector
env follows the single env reset with seed s + w; ``reset()`` continues every world's goal stream;
unseeded, the streams start from the constructor's ``seed`` (0).

FetchReach never terminates and every world's episode lasts ``max_episode_steps`` from the same
reset, so the worlds end their episodes together: NEXT_STEP runs no physics on a reset step (the
engine reset the worlds in place on the step before). ``reset(options={"reset_mask": ...})`` is
refused for the same reason.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import Env, logger
from gymnasium.vector import AutoresetMode, VectorEnv

from warp_sro.fetch.env import FetchConfig, FetchReachVec

__all__ = ["FetchReachEnv", "FetchReachVectorEnv", "vector_env"]

NO_TRUNCATION = 2**31 - 1  # the single env's engine episode length: TimeLimit truncates instead


def _host(t: torch.Tensor) -> np.ndarray:
    """A host copy that nothing writes again (on the CPU a plain .numpy() would alias the Warp array)."""
    return t.detach().to("cpu", copy=True).numpy()


def _host_obs(obs: dict) -> dict:
    return {key: _host(value) for key, value in obs.items()}


def _refuse_options(options, where: str):
    if not options:
        return
    if "reset_mask" in options:
        raise ValueError(f"{where}.reset(options={{'reset_mask': ...}}): FetchReach resets every world together "
                         "(every episode lasts max_episode_steps from the same reset); call reset() without it")
    raise ValueError(f"{where}.reset takes no options, got keys {sorted(options)}")


def _autoreset_mode(mode) -> AutoresetMode:
    try:
        mode = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
    except ValueError:
        raise ValueError(f"autoreset_mode {mode!r}: choose AutoresetMode.NEXT_STEP (the default) or "
                         "AutoresetMode.SAME_STEP") from None
    if mode is AutoresetMode.DISABLED:
        raise ValueError("autoreset_mode DISABLED: FetchReach worlds reset themselves after max_episode_steps; "
                         "choose AutoresetMode.NEXT_STEP (the default) or AutoresetMode.SAME_STEP")
    return mode


def _actions(actions) -> torch.Tensor:
    if isinstance(actions, torch.Tensor):
        return actions
    return torch.from_numpy(np.array(actions, dtype=np.float32))


class FetchReachVectorEnv(VectorEnv):
    """``num_envs`` Fetch-Reach worlds on one Warp device as a gymnasium vector env with NumPy
    outputs (see the module docstring for the contract).

    reset(seed, options) -> (obs, info); step(actions (num_envs, 4)) -> (obs, reward (num_envs,)
    float64, terminated, truncated (num_envs,) bool, info) with obs = {"observation" (num_envs, 10),
    "achieved_goal" (num_envs, 3), "desired_goal" (num_envs, 3)} float32 and info = {"is_success"
    (num_envs,) float32 (FetchReach-v4's; on a reset step: of the reset state), "_is_success"}.

    Keyword arguments are those of :class:`FetchReachVec` (``device``, ``config`` or FetchConfig
    fields, ``seed``, ``render_mode``, ``width``, ``height``); ``worlds`` is that engine (start
    banks, snapshots, the task constants ``worlds.fetch_spec``).
    """

    def __init__(self, num_envs: int | None = None, device=None, config: FetchConfig | None = None, seed: int = 0, *,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, render_mode: str | None = None,
                 width: int = 480, height: int = 480, **config_fields):
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.worlds = worlds = FetchReachVec(num_envs=num_envs, device=device, config=config, seed=seed,
                                             render_mode=render_mode, width=width, height=height, **config_fields)
        self.num_envs, self.config, self.device, self.render_mode = worlds.num_envs, worlds.config, worlds.device, render_mode
        self.single_observation_space, self.single_action_space = worlds.single_observation_space, worlds.single_action_space
        self.observation_space, self.action_space = worlds.observation_space, worlds.action_space
        self.metadata = {**worlds.metadata, "autoreset_mode": self.autoreset_mode}
        self._all = np.ones(self.num_envs, dtype=bool)
        self._pending = None  # NEXT_STEP: (obs, info) of the reset states that the next step returns

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Reset every world. ``seed``: None continues each world's goal stream; an int s seeds world w
        with s + w (as SyncVectorEnv seeds its sub-envs); a list gives each world its seed or None."""
        _refuse_options(options, type(self).__name__)
        if isinstance(seed, (int, np.integer)):
            seed = [int(seed) + w for w in range(self.num_envs)]
        obs, info = self.worlds.reset(seed=seed)
        self._pending = None
        return _host_obs(obs), {"is_success": _host(info["is_success"]), "_is_success": self._all.copy()}

    def step(self, actions):
        n = self.num_envs
        if self._pending is not None:  # NEXT_STEP: the worlds were reset on the step before
            (obs, info), self._pending = self._pending, None
            return obs, np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), info
        w = self.worlds
        obs, reward, terminated, truncated, info = w.step(_actions(actions))
        term, trunc = _host(terminated), _host(truncated)
        done = term | trunc
        success = _host(info["is_success"])
        out_info = {"is_success": success, "_is_success": self._all.copy()}
        if not done.any():
            return _host_obs(obs), _host(reward).astype(np.float64), term, trunc, out_info
        # the engine reset the finished worlds in place (SAME_STEP): obs holds their reset states
        reset_obs, final = _host_obs(obs), _host_obs(info["final_obs"])
        reset_success = _host(w.goal_reached(obs).to(torch.float32))
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            if not done.all():
                raise RuntimeError(f"worlds {np.flatnonzero(done).tolist()} of {n} ended their episodes alone: "
                                   "NEXT_STEP auto reset needs the worlds' episodes in step (one reset for all)")
            self._pending = (reset_obs, {"is_success": reset_success, "_is_success": self._all.copy()})
            return final, _host(reward).astype(np.float64), term, trunc, out_info
        final_obs = np.full(n, None, dtype=object)
        for i in np.flatnonzero(done):
            final_obs[i] = {key: value[i] for key, value in final.items()}
        out_info.update({
            "is_success": np.where(done, reset_success, success),  # a finished world's info is its reset's
            "final_obs": final_obs, "_final_obs": done,
            "final_info": {"is_success": np.where(done, success, np.float32(0)), "_is_success": done},
            "_final_info": done})
        return reset_obs, _host(reward).astype(np.float64), term, trunc, out_info

    def render(self):
        """One (height, width, 3) uint8 frame per world (render_mode="rgb_array"; see
        :meth:`FetchReachVec.render`). Under NEXT_STEP, after a truncated step the frames show the
        worlds' reset states, which the next step returns."""
        return self.worlds.render()

    def close_extras(self, **kwargs):
        self.worlds.close()


class FetchReachEnv(Env):
    """One Fetch-Reach world as a gymnasium ``Env`` (``gymnasium.make("warp_sro/FetchReach-v4")``).

    reset(seed, options) -> (obs, {"is_success": float32}); step(action (4,)) -> (obs, reward float,
    terminated False, truncated False, {"is_success": float32}) with obs = {"observation" (10,),
    "achieved_goal" (3,), "desired_goal" (3,)} float32 NumPy copies. Episodes end by gymnasium's
    ``TimeLimit`` (``gymnasium.make`` adds it), as FetchReach-v4's do, so ``max_episode_steps`` is
    not an argument here. ``reset(seed=s)`` draws the goals of world w of a vector env reset with
    seed s - w. Keyword arguments: ``device``, ``config`` or FetchConfig fields,
    ``render_mode`` (None or "rgb_array"), ``width``, ``height``; ``worlds`` is the one-world engine.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, render_mode: str | None = None, device=None, config: FetchConfig | None = None, *,
                 width: int = 480, height: int = 480, **config_fields):
        if "max_episode_steps" in config_fields or (
                config is not None and config.max_episode_steps != FetchConfig.max_episode_steps):
            raise TypeError("FetchReachEnv has no episode length of its own: episodes end by gymnasium's TimeLimit, "
                            "as FetchReach-v4's do; use gymnasium.make('warp_sro/FetchReach-v4', max_episode_steps=N) "
                            "or gymnasium.wrappers.TimeLimit(env, N)")
        vector_only = sorted({"torch_views", "autoreset_mode"} & set(config_fields))
        if vector_only:
            raise TypeError(f"{vector_only} are options of the vector env: gymnasium.make_vec('warp_sro/FetchReach-v4', "
                            "num_envs=N, ...) without vectorization_mode (SyncVectorEnv takes autoreset_mode in "
                            "vector_kwargs)")
        self.worlds = worlds = FetchReachVec(1, device, config, render_mode=render_mode, width=width, height=height,
                                             **config_fields)
        worlds.set_episode_length(NO_TRUNCATION)
        self.config, self.device, self.render_mode = worlds.config, worlds.device, render_mode
        self.observation_space, self.action_space = worlds.single_observation_space, worlds.single_action_space
        self.metadata = {**type(self).metadata, "render_fps": worlds.metadata["render_fps"]}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        _refuse_options(options, type(self).__name__)
        obs, info = self.worlds.reset(seed=None if seed is None else int(seed))
        return self._obs(obs), {"is_success": _host(info["is_success"])[0]}

    def step(self, action):
        a = np.array(action, dtype=np.float32)
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,) (gripper dx, dy, dz, fingers), got {a.shape}")
        obs, reward, terminated, truncated, info = self.worlds.step(torch.from_numpy(a[None]))
        return (self._obs(obs), float(reward[0]), bool(terminated[0]), bool(truncated[0]),
                {"is_success": _host(info["is_success"])[0]})

    @staticmethod
    def _obs(obs: dict) -> dict:
        return {key: value[0] for key, value in _host_obs(obs).items()}

    def render(self):
        """render_mode "rgb_array": the world's (height, width, 3) uint8 frame; None: warns, returns None."""
        if self.render_mode is None:
            logger.warn("render() without a render_mode returns None: make the env with render_mode='rgb_array'")
            return None
        return self.worlds.render()[0]

    def close(self):
        self.worlds.close()


def vector_env(num_envs: int | None = None, *, torch_views: bool = False, autoreset_mode=None, **kwargs):
    """The registered vector entry point: a :class:`FetchReachVectorEnv` (NumPy; NEXT_STEP unless
    ``autoreset_mode`` says SAME_STEP), or with ``torch_views=True`` the zero-copy engine
    :class:`FetchReachVec` (torch views, SAME_STEP only)."""
    if not torch_views:
        return FetchReachVectorEnv(num_envs, autoreset_mode=AutoresetMode.NEXT_STEP if autoreset_mode is None
                                   else autoreset_mode, **kwargs)
    if autoreset_mode is not None and _autoreset_mode(autoreset_mode) is not AutoresetMode.SAME_STEP:
        raise ValueError(f"torch_views=True is the zero-copy engine, whose auto reset is SAME_STEP (got autoreset_mode="
                         f"{autoreset_mode!r}): leave autoreset_mode out, or drop torch_views for NumPy NEXT_STEP")
    return FetchReachVec(num_envs=num_envs, **kwargs)
