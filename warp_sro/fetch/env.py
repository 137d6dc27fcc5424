"""Batched Fetch-Reach on mujoco_warp: gymnasium-robotics' FetchReach-v4 logic in ``nworld`` worlds.

Per env step (one CUDA graph on GPUs): the mocap kernel sets every world's mocap target to its
welded gripper body + 0.05 * clip(a[:3]) with a fixed orientation; ``mujoco_warp.step`` runs 20
times; the finger joints are put back to 0 and the kinematics are recomputed (FetchReach-v4's
``_step_callback``, which calls ``mj_forward``: see :meth:`FetchReachVec._callback`); the observe
kernel writes observation, reward, success and the episode clock; worlds at 50 steps are reset in
place (same-step auto reset: ``info["final_obs"]`` holds the last observation of the finished
episode).

This class is the engine, for code that owns the buffers (the project's successor-feature
collection and PPO, ``warp_sro.fetch.sf`` / ``ppo``): every returned tensor is a torch view of a
Warp array (``wp.to_torch``, no copy) and is overwritten by the next ``step`` (the reset
observation included); clone what you keep. Its auto reset is gymnasium's SAME_STEP.

gymnasium users get NumPy copies and NEXT_STEP auto reset from ``warp_sro.fetch.gym`` instead:
``import warp_sro.fetch`` registers ``warp_sro/FetchReach-v4``, and
``gymnasium.make_vec(id, num_envs=N, device=...)`` builds a ``FetchReachVectorEnv`` around one of
these; ``gymnasium.make_vec(id, num_envs=N, device=..., torch_views=True)`` builds this class
itself (the zero-copy opt-in). Here ``env.spec`` is the EnvSpec make_vec set (the Warp task
constants are ``env.fetch_spec``), ``reset(seed=)`` takes per-world seeds,
``info["is_success"]`` is float32 as in FetchReach-v4 and ``render()`` returns one RGB frame per world
with render_mode="rgb_array".

The model, its task constants and start states come from ``warp_sro.fetch.model``, the frames from
``warp_sro.fetch.render``; this module holds the worlds' device arrays and the launches of a step.
"""

from __future__ import annotations

import contextlib
import dataclasses

import numpy as np
import torch
import warp as wp

from warp_sro.base import device as devices
from warp_sro.fetch.model import (
    OBS_DIM,
    FetchConfig,
    initial_state,
    load_model,
    set_determinism,
    start_states,
    task_spec,
)
from warp_sro.fetch.render import WorldRenderer
from warp_sro.kernels import fetch as kernels
from warp_sro.kernels import grid as grid_kernels
from warp_sro.tabular.gridworld import check_stream_seed, init_rng

__all__ = ["FetchReachVec", "FetchConfig"]


def _config(config: FetchConfig | None, fields: dict) -> FetchConfig:
    """``config`` (default FetchConfig()) with keyword ``fields`` applied. Given both, they must agree:
    gymnasium.make_vec passes the registered max_episode_steps=50 by itself, which must not
    silently replace a config's own episode length."""
    names = {f.name for f in dataclasses.fields(FetchConfig)}
    unknown = sorted(set(fields) - names)
    if unknown:
        raise TypeError(f"FetchReachVec got unexpected keyword arguments {unknown} "
                        f"(FetchConfig fields: {sorted(names)})")
    if config is None:
        return FetchConfig(**fields)
    clash = {k: (v, getattr(config, k)) for k, v in fields.items() if getattr(config, k) != v}
    if clash:
        raise ValueError("keyword arguments disagree with config: " + ", ".join(
            f"{k}={v!r} but config.{k}={c!r}" for k, (v, c) in clash.items()))
    return config


def _spaces(nworld: int):
    from gymnasium import spaces
    from gymnasium.vector.utils import batch_space

    obs = spaces.Dict({
        "observation": spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
        "achieved_goal": spaces.Box(-np.inf, np.inf, (3,), np.float32),
        "desired_goal": spaces.Box(-np.inf, np.inf, (3,), np.float32),
    })
    act = spaces.Box(-1.0, 1.0, (4,), np.float32)
    return obs, act, batch_space(obs, nworld), batch_space(act, nworld)


try:  # a gymnasium VectorEnv when gymnasium is present (it comes with gymnasium-robotics)
    from gymnasium.vector import AutoresetMode
    from gymnasium.vector import VectorEnv as _Base

    _AUTORESET = AutoresetMode.SAME_STEP
except ImportError:  # pragma: no cover
    _Base, _AUTORESET = object, "SameStep"


class FetchReachVec(_Base):
    """``nworld`` Fetch-Reach worlds on one Warp device, driven like a ``gymnasium.vector.VectorEnv``.

    reset(seed) -> (obs, info); step(actions (nworld, 4)) -> (obs, reward (nworld,), terminated,
    truncated, info) with obs = {"observation": (nworld, 10), "achieved_goal": (nworld, 3),
    "desired_goal": (nworld, 3)} float32 torch tensors on the device (views of Warp arrays) and
    info = {"is_success" (nworld,) float32, "_is_success", "final_obs", "_final_obs", "final_info",
    "_final_info", "elapsed" (nworld,) int32} (see :meth:`step`).

    Registered with gymnasium by ``import warp_sro.fetch``:
    ``gymnasium.make_vec("warp_sro/FetchReach-v4", num_envs=N, device=..., torch_views=True)``
    constructs it (``num_envs`` is ``nworld``; ``env.spec`` is then the registered EnvSpec, None when
    constructed directly); without ``torch_views`` make_vec wraps it in the NumPy, NEXT_STEP
    ``warp_sro.fetch.gym.FetchReachVectorEnv``. Keyword arguments named as :class:`FetchConfig`
    fields (``reward_type``, ``max_episode_steps``, ...) set that field; with ``config`` given they
    must agree with it.
    ``render_mode``: None or "rgb_array" (see :meth:`render`); ``width``, ``height``: frame size.
    """

    metadata = {"autoreset_mode": _AUTORESET, "render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, nworld: int | None = None, device=None, config: FetchConfig | None = None, seed: int = 0,
                 *, num_envs: int | None = None, render_mode: str | None = None, width: int = 480,
                 height: int = 480, **config_fields):
        import mujoco_warp as mjw

        if nworld is not None and num_envs is not None and int(nworld) != int(num_envs):
            raise ValueError(f"nworld = {nworld} and num_envs = {num_envs}: give one (num_envs is gymnasium's name)")
        nworld = int(next((n for n in (nworld, num_envs) if n is not None), 64))
        if nworld < 1:
            raise ValueError(f"nworld = {nworld}: need at least one world")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: choose None or 'rgb_array'")
        self.config = config = _config(config, config_fields)
        config.validate()
        self.device = devices.get(device)
        self.num_envs = self.nworld = nworld
        self.render_mode, self.render_size = render_mode, (int(height), int(width))
        self._renderer = None  # a WorldRenderer once the model is loaded
        self._mjw = mjw
        (self.single_observation_space, self.single_action_space,
         self.observation_space, self.action_space) = _spaces(nworld)
        self.mjm = mjm = load_model()
        self.initial = init = initial_state(mjm, config.n_substeps)
        self._renderer = WorldRenderer(mjm, height, width, init.grip_start, config.distance_threshold)
        # an instance copy: render_fps follows n_substeps (FetchReach-v4: 1 / (20 * 0.002 s) = 25)
        self.metadata = {**type(self).metadata, "render_fps": int(round(1.0 / (config.n_substeps * mjm.opt.timestep)))}
        dev = self.device
        with wp.ScopedDevice(dev):
            self.m = mjw.put_model(mjm)
            # a GPU's runs vary in the last bits without it; Warp runs CPU kernels in order anyway
            self.deterministic = set_determinism(self.m, config.deterministic and dev.is_cuda)
            self.d = mjw.put_data(mjm, init.data, nworld=nworld, nconmax=config.nconmax, njmax=config.njmax)
        spec = task_spec(mjm, config)
        # not ``self.spec``: gymnasium keeps the registered EnvSpec there (make_vec sets it; repr reads it)
        self.fetch_spec = spec
        self.dt = spec.dt

        def z(shape, dtype=float):
            return wp.zeros(shape, dtype=dtype, device=dev)

        n = nworld
        self._action = z((n, 4))
        self._obs, self._final_obs = z((n, OBS_DIM)), z((n, OBS_DIM))
        self._achieved, self._final_achieved = z(n, wp.vec3), z(n, wp.vec3)
        self._goal, self._final_goal, self._welded = z(n, wp.vec3), z(n, wp.vec3), z(n, wp.vec3)
        self._reward, self._is_success = z(n), z(n)
        self._success, self._truncated, self._terminated = z(n, wp.bool), z(n, wp.bool), z(n, wp.bool)
        self._all = wp.full(n, True, dtype=wp.bool, device=dev)
        self._elapsed = z(n, wp.int32)
        self._rng = z(n, wp.uint32)

        # The reference initial observation, from mujoco_warp's forward on the initial state.
        with wp.ScopedDevice(dev):
            mjw.forward(self.m, self.d)
        self._observe(count_step=0)
        self._start = start_states(mjm, init, self._obs.numpy()[0], self._welded.numpy()[0], config.target_range, dev)
        self.set_start_bank(None)

        o, c = wp.to_torch, self._final_obs
        self.obs = {"observation": o(self._obs), "achieved_goal": o(self._achieved), "desired_goal": o(self._goal)}
        self.final_obs = {"observation": o(c), "achieved_goal": o(self._final_achieved),
                          "desired_goal": o(self._final_goal)}
        self.reward = o(self._reward)
        self.terminated, self.truncated, self.success = o(self._terminated), o(self._truncated), o(self._success)
        # info["is_success"]: FetchReach-v4 reports a float (``_is_success``: (d < threshold) as float32)
        # its own all-True array: self._all is the reset mask, which a write through info must not change
        self.is_success, self._all_worlds = o(self._is_success), o(wp.full(n, True, dtype=wp.bool, device=dev))
        self.elapsed = o(self._elapsed)
        self.welded_pos = o(self._welded)
        self.action = o(self._action)
        self._graph = None
        self._steps = 0
        self.reset(seed=seed)

    # ---- start states -------------------------------------------------------------------------
    def set_start_bank(self, bank: dict | None, prob: float = 1.0):
        """Reset worlds to a start state drawn uniformly from ``bank`` with probability ``prob``,
        else to the reference initial state. bank: {"qpos" (n, nq), "qvel" (n, nv), "observation"
        (n, 10), "welded" (n, 3)}, as returned by :meth:`snapshot`. None: reference state only."""
        dev, mjm = self.device, self.mjm
        if bank is None:
            nb, prob = 0, 0.0
            bank = {"qpos": np.zeros((0, mjm.nq)), "qvel": np.zeros((0, mjm.nv)),
                    "observation": np.zeros((0, OBS_DIM)), "welded": np.zeros((0, 3))}
        if not 0.0 <= prob <= 1.0:
            raise ValueError(f"start-bank probability {prob} must be in [0, 1]")

        def arr(x, dtype=float):
            x = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
            return wp.array(x.astype(np.float32), dtype=dtype, device=dev)

        nb = len(bank["qpos"])
        for key, width in (("qvel", mjm.nv), ("observation", OBS_DIM), ("welded", 3), ("qpos", mjm.nq)):
            if tuple(np.shape(bank[key])) != (nb, width):
                raise ValueError(f"start bank {key!r} has shape {tuple(np.shape(bank[key]))}, expected ({nb}, {width})")
        s = self._start
        s.bank_qpos, s.bank_qvel = arr(bank["qpos"]), arr(bank["qvel"])
        s.bank_obs, s.bank_welded = arr(bank["observation"]), arr(bank["welded"], wp.vec3)
        s.bank_prob = float(prob) if nb else 0.0
        self._graph = None  # struct values are baked into a captured graph

    def set_episode_length(self, steps: int):
        """Truncate episodes after ``steps`` env steps from now on (FetchReach-v4: 50)."""
        if steps < 1:
            raise ValueError(f"episode length {steps} must be >= 1")
        self.fetch_spec.max_steps = int(steps)
        self._graph = None

    def snapshot(self) -> dict:
        """Copies of every world's current state, usable as a start bank."""
        return {"qpos": wp.to_torch(self.d.qpos).clone(), "qvel": wp.to_torch(self.d.qvel).clone(),
                "observation": self.obs["observation"].clone(), "welded": self.welded_pos.clone()}

    # ---- gymnasium interface --------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Reset every world. ``seed``: None keeps the per-world goal streams; an int s re-seeds world
        w's stream as rand_init(s, w); a sequence of nworld ints or None (gymnasium's vector API)
        re-seeds world w as rand_init(seed[w], 0), the stream world 0 gets from the int seed[w], and
        leaves the worlds given None on their current stream (as SyncVectorEnv leaves a sub-env that
        it resets with seed=None). Returns (obs, info), info = {"is_success" (nworld,) float32 of the
        reset states, "_is_success" (nworld,) bool all True, "elapsed" (nworld,) int32}."""
        self._seed(seed)
        with self._stream():
            self._reset(self._all)
            # the reset kernel writes observations and goals but not success
            self.success.copy_(self.goal_reached(self.obs))
            self.is_success.copy_(self.success)
        self._truncated.zero_()
        return self.obs, {"is_success": self.is_success, "_is_success": self._all_worlds, "elapsed": self.elapsed}

    def goal_reached(self, obs: dict):
        """FetchReach-v4's ``_is_success`` of observations {"achieved_goal" (n, 3), "desired_goal"
        (n, 3)}: d < distance_threshold as a bool tensor (n,), in float32 as the observe kernel
        computes it (for states the observe kernel did not see: reset ones)."""
        d = torch.linalg.vector_norm(obs["achieved_goal"] - obs["desired_goal"], dim=1)
        return d < self.config.distance_threshold

    def _seed(self, seed):
        if seed is None:
            return
        if isinstance(seed, (int, np.integer)):
            self._rng = init_rng(check_stream_seed(seed), (self.nworld,), self.device)
            self._graph = None  # a new array: the captured graph holds the old one
            return
        seeds = list(seed)
        if len(seeds) != self.nworld or not all(s is None or isinstance(s, (int, np.integer)) for s in seeds):
            raise ValueError(f"seed must be None, an int or a sequence of {self.nworld} ints or None, got {seed!r}")
        for s in seeds:
            if s is not None:
                check_stream_seed(s)
        # one launch per seeded world, writing in place (the captured step graph keeps its array):
        # init_rng_streams on a one-element view writes rand_init(seed, 0) there
        with self._stream():
            for w, s in enumerate(seeds):
                if s is not None:
                    wp.launch(grid_kernels.init_rng_streams, dim=1, inputs=[int(s), 0], outputs=[self._rng[w:w + 1]],
                              device=self.device)

    def step(self, actions):
        """Apply actions (nworld, 4) (torch tensor or array; clipped to [-1, 1]) to every world.

        Same-step auto reset (gymnasium's AutoresetMode.SAME_STEP): worlds whose episode ended
        (``truncated``) return their new episode's first observation; ``info["final_obs"]`` holds the
        observation the step reached, and ``info["is_success"]`` (nworld,) float32 is the success of
        that observation in every world (for the worlds just reset too, where a SyncVectorEnv of
        FetchReach-v4 masks it out: FetchReach-v4's reset info is empty). ``info["final_info"] =
        {"is_success", "_is_success": truncated}`` and ``info["_final_info"] = truncated`` as in
        SyncVectorEnv; ``info["_is_success"]`` is all True."""
        # Host actions (NumPy, a CPU tensor: gymnasium's users) are checked to be finite here, where
        # it costs nothing: clipping would run NaN as -1 and inf as +1 without a word. A tensor on the
        # GPU (the zero-copy path of the project's own PPO) is not: reading the check back would make
        # every step wait for the device.
        host = not (isinstance(actions, torch.Tensor) and actions.is_cuda)
        a = torch.as_tensor(actions, dtype=torch.float32, device=self.action.device)
        if a.shape != (self.nworld, 4):
            raise ValueError(f"actions must have shape ({self.nworld}, 4), got {tuple(a.shape)}")
        if host and not bool(torch.isfinite(a).all()):
            bad = torch.nonzero(~torch.isfinite(a))[0].tolist()
            raise ValueError(f"actions must be finite numbers (clipped to [-1, 1]); world {bad[0]}'s action "
                             f"{bad[1]} is {a[bad[0], bad[1]].item()}")
        with self._stream():
            self.action.copy_(a)
            if self.device.is_cuda:
                if self._graph is None and self._steps > 0:  # first step eager: kernels compile outside capture
                    with wp.ScopedCapture(device=self.device) as cap:
                        self._step_body()
                    self._graph = cap.graph
                if self._graph is not None:
                    wp.capture_launch(self._graph)
                else:
                    self._step_body()
            else:
                self._step_body()
            self.is_success.copy_(self.success)  # outside the graph: a torch copy, on the step's stream
        self._steps += 1
        info = {"is_success": self.is_success, "_is_success": self._all_worlds,
                "final_obs": self.final_obs, "_final_obs": self.truncated,
                "final_info": {"is_success": self.is_success, "_is_success": self.truncated},
                "_final_info": self.truncated, "elapsed": self.elapsed}
        return self.obs, self.reward, self.terminated, self.truncated, info

    def close_extras(self, **kwargs):
        """gymnasium's VectorEnv.close calls this once (and sets ``closed``)."""
        self._graph = None
        renderer = getattr(self, "_renderer", None)  # absent where __init__ failed before it
        if renderer is not None:
            renderer.close()

    # ---- rendering ------------------------------------------------------------------------------
    def render(self):
        """gymnasium's VectorEnv.render. render_mode None: warns and returns None. "rgb_array": a
        tuple of nworld frames, frame w an (height, width, 3) uint8 image of world w's current state
        (after an auto reset: the new episode). Where mujoco.Renderer starts (an OpenGL context:
        a display, or headless MUJOCO_GL=egl set before mujoco is imported), frames are MuJoCo
        images from FetchReach-v4's default camera with its red goal sphere (site target0) at the
        world's desired goal; elsewhere (warned once) ``warp_sro.fetch.render.sketch`` of gripper
        and goal."""
        if self.render_mode is None:
            from gymnasium import logger

            logger.warn("render() without a render_mode returns None: construct with render_mode='rgb_array'")
            return None
        return self.render_worlds(range(self.nworld))

    def render_worlds(self, worlds) -> tuple:
        """Frames (height, width, 3) uint8 of the given world indices, as :meth:`render` draws them."""
        worlds = [int(w) for w in worlds]
        wp.synchronize_device(self.device)  # the step ran on torch's stream; .numpy() reads on Warp's
        d = self.d
        return self._renderer.frames(worlds, d.qpos.numpy(), d.mocap_pos.numpy(), d.mocap_quat.numpy(),
                                     self._achieved.numpy(), self._goal.numpy())

    # ---- launches -------------------------------------------------------------------------------
    @contextlib.contextmanager
    def _stream(self):
        """Launch on torch's current stream, so that torch reads the results in order. torch's
        default (legacy) stream cannot be captured into a CUDA graph: there, run the step (torch
        copies included) on Warp's stream, ordered against torch's stream by events."""
        if not self.device.is_cuda:
            with wp.ScopedDevice(self.device):
                yield
            return
        ts = torch.cuda.current_stream(self.action.device)
        if ts.cuda_stream != 0:
            with wp.ScopedStream(wp.stream_from_torch(ts)):
                yield
            return
        ws = wp.get_stream(self.device)
        tws = wp.stream_to_torch(ws)
        tws.wait_stream(ts)  # Warp's stream waits for torch's pending work (the actions)
        with torch.cuda.stream(tws), wp.ScopedStream(ws):
            yield
        ts.wait_stream(tws)  # torch's stream waits for the step before reading its outputs

    def _step_body(self):
        self._set_mocap()
        self.physics_step()
        self._after_physics()

    def _set_mocap(self):
        d = self.d
        wp.launch(kernels._fetch_set_mocap, dim=self.nworld, inputs=[self.fetch_spec, self._action, self._welded],
                  outputs=[d.mocap_pos, d.mocap_quat], device=self.device)

    def _after_physics(self):
        self._callback()
        self._observe(count_step=1)
        self._reset(self._truncated)

    def _callback(self):
        """FetchReach-v4's ``_step_callback``: finger joints back to 0, then ``mj_forward``. The
        observation reads only positions and velocities (site_xpos, xpos, subtree_com, cvel), and
        the next ``mujoco_warp.step`` recomputes everything else from qpos/qvel/qacc_warmstart (which
        forward does not write), so the kinematic stages of forward give the same trajectory and
        observation as the whole of it (collision, constraints and solver skipped: tested against
        MuJoCo C in tests/fetch/test_fetch_env.py)."""
        m, d, mjw = self.m, self.d, self._mjw
        wp.launch(kernels._fetch_hold_fingers, dim=self.nworld, inputs=[self.fetch_spec], outputs=[d.qpos],
                  device=self.device)
        mjw.kinematics(m, d)  # xpos, xquat, xipos, site_xpos
        mjw.com_pos(m, d)  # subtree_com, cdof
        mjw.com_vel(m, d)  # cvel

    def physics_step(self):
        """Only the physics of one env step (20 ``mujoco_warp.step``), for benchmarks."""
        for _ in range(self.config.n_substeps):
            self._mjw.step(self.m, self.d)

    def _observe(self, count_step: int):
        d = self.d
        wp.launch(kernels._fetch_observe, dim=self.nworld,
                  inputs=[self.fetch_spec, d.site_xpos, d.xpos, d.subtree_com, d.cvel, d.qpos, d.qvel, self._goal,
                          int(count_step), self._elapsed],
                  outputs=[self._obs, self._achieved, self._final_obs, self._final_achieved, self._final_goal, self._welded,
                           self._reward, self._success, self._truncated],
                  device=self.device)

    def _reset(self, mask):
        d = self.d
        wp.launch(kernels._fetch_reset, dim=self.nworld, inputs=[self.fetch_spec, self._start, mask, self._rng],
                  outputs=[d.qpos, d.qvel, d.qacc_warmstart, d.time, d.mocap_pos, d.mocap_quat,
                           self._elapsed, self._goal, self._obs, self._achieved, self._welded],
                  device=self.device)
