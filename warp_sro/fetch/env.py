"""Batched Fetch-Reach on mujoco_warp: gymnasium-robotics' FetchReach-v4 logic in ``nworld`` worlds.

Per env step (one CUDA graph on GPUs): the mocap kernel sets every world's mocap target to its
welded gripper body + 0.05 * clip(a[:3]) with a fixed orientation; ``mujoco_warp.step`` runs 20
times; the finger joints are put back to 0 and the kinematics are recomputed (FetchReach-v4's
``_step_callback``, which calls ``mj_forward``: see :meth:`FetchReachVec._callback`); the observe
kernel writes observation, reward, success and the episode clock; worlds at 50 steps are reset in
place (same-step auto reset: ``info["final_obs"]`` holds the last observation of the finished
episode).

Every returned tensor is a torch view of a Warp array (``wp.to_torch``, no copy) and is overwritten
by the next ``step``; clone what you keep.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os

import mujoco
import numpy as np
import torch
import warp as wp

from warp_sro import device as _device
from warp_sro.kernels import fetch as _k

INITIAL_QPOS = {"robot0:slide0": 0.4049, "robot0:slide1": 0.48, "robot0:slide2": 0.0}
GRIPPER_EXTRA_HEIGHT = 0.2
MOCAP_QUAT = np.array([1.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)  # (w, x, y, z)
OBS_DIM = 10


def model_path() -> str:
    """gymnasium-robotics' reach.xml (with shared.xml, robot.xml and the meshes beside it)."""
    import importlib.util

    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise FileNotFoundError("gymnasium-robotics is not installed: pip install gymnasium-robotics")
    return os.path.join(os.path.dirname(spec.origin), "envs", "assets", "fetch", "reach.xml")


@dataclasses.dataclass
class FetchConfig:
    """Task constants of FetchReach-v4 and mujoco_warp buffer sizes (per world)."""

    reward_type: str = "sparse"  # "sparse": -(d > 0.05); "dense": -d
    max_episode_steps: int = 50
    n_substeps: int = 20
    action_scale: float = 0.05
    target_range: float = 0.15
    distance_threshold: float = 0.05
    nconmax: int = 32  # contacts: 4 at rest, 12 seen against joint limits / the table
    njmax: int = 160  # constraint rows: 23 at rest, 71 seen (64 overflows)

    def validate(self):
        if self.reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type {self.reward_type!r}: choose 'sparse' or 'dense'")
        if self.max_episode_steps < 1 or self.n_substeps < 1:
            raise ValueError("max_episode_steps and n_substeps must be >= 1")


def load_model() -> mujoco.MjModel:
    """The FetchReach model with its mocap welds reset (``reset_mocap_welds``: zero relative pose)."""
    mjm = mujoco.MjModel.from_xml_path(model_path())
    for i in range(mjm.neq):
        if mjm.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
            mjm.eq_data[i, :7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    return mjm


@dataclasses.dataclass
class InitialState:
    """The state FetchReach-v4 resets to, computed once with MuJoCo C exactly as its ``_env_setup``
    does (initial slides, mocap target, 10 env steps). ``grip_start`` is the goal centre."""

    qpos: np.ndarray
    qvel: np.ndarray
    time: float
    grip_start: np.ndarray
    data: mujoco.MjData  # the reset data (mj_resetData + qpos/qvel/time + mj_forward)


def initial_state(mjm: mujoco.MjModel, n_substeps: int = 20) -> InitialState:
    d = mujoco.MjData(mjm)
    for name, value in INITIAL_QPOS.items():
        d.qpos[mjm.jnt_qposadr[mjm.joint(name).id]] = value
    mujoco.mj_forward(mjm, d)
    grip = d.site("robot0:grip").xpos.copy()
    mocap = mjm.body("robot0:mocap").mocapid[0]
    d.mocap_pos[mocap] = np.array([-0.498, 0.005, -0.431 + GRIPPER_EXTRA_HEIGHT]) + grip
    d.mocap_quat[mocap] = [1.0, 0.0, 1.0, 0.0]
    for _ in range(10):
        mujoco.mj_step(mjm, d, nstep=n_substeps)
    grip_start = d.site("robot0:grip").xpos.copy()
    qpos, qvel, t = d.qpos.copy(), d.qvel.copy(), float(d.time)
    mujoco.mj_resetData(mjm, d)
    d.time, d.qpos[:], d.qvel[:] = t, qpos, qvel
    mujoco.mj_forward(mjm, d)
    return InitialState(qpos, qvel, t, grip_start, d)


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
    from gymnasium.vector import AutoresetMode, VectorEnv as _Base

    _AUTORESET = AutoresetMode.SAME_STEP
except ImportError:  # pragma: no cover
    _Base, _AUTORESET = object, "SameStep"


class FetchReachVec(_Base):
    """``nworld`` Fetch-Reach worlds on one Warp device, driven like a ``gymnasium.vector.VectorEnv``.

    reset(seed) -> (obs, info); step(actions (nworld, 4)) -> (obs, reward (nworld,), terminated,
    truncated, info) with obs = {"observation": (nworld, 10), "achieved_goal": (nworld, 3),
    "desired_goal": (nworld, 3)} float32 torch tensors on the device (views of Warp arrays) and
    info = {"is_success", "final_obs", "_final_obs", "elapsed"}.
    """

    metadata = {"autoreset_mode": _AUTORESET}

    def __init__(self, nworld: int = 64, device=None, config: FetchConfig | None = None, seed: int = 0):
        import mujoco_warp as mjw

        if nworld < 1:
            raise ValueError(f"nworld = {nworld}: need at least one world")
        self.config = config = config or FetchConfig()
        config.validate()
        self.device = _device.get(device)
        self.num_envs = self.nworld = int(nworld)
        self._mjw = mjw
        (self.single_observation_space, self.single_action_space,
         self.observation_space, self.action_space) = _spaces(nworld)
        self.mjm = mjm = load_model()
        self.initial = init = initial_state(mjm, config.n_substeps)
        dev = self.device
        with wp.ScopedDevice(dev):
            self.m = mjw.put_model(mjm)
            self.d = mjw.put_data(mjm, init.data, nworld=nworld, nconmax=config.nconmax, njmax=config.njmax)
        grip = mjm.site("robot0:grip")
        welded = mjm.body("robot0:gripper_link").id
        fl, fr = mjm.joint("robot0:l_gripper_finger_joint"), mjm.joint("robot0:r_gripper_finger_joint")
        spec = _k.FetchSpec()
        spec.grip_site = grip.id
        spec.site_body = int(grip.bodyid[0])
        spec.site_root = int(mjm.body_rootid[grip.bodyid[0]])
        spec.welded_body = welded
        spec.mocap = int(mjm.body("robot0:mocap").mocapid[0])
        fr, fl = sorted((fl, fr), key=lambda j: j.id)  # robot_get_obs order: model joint order
        spec.finger_qpos = wp.vec2i(int(fr.qposadr[0]), int(fl.qposadr[0]))
        spec.finger_dof = wp.vec2i(int(fr.dofadr[0]), int(fl.dofadr[0]))
        spec.mocap_quat = wp.quat(*MOCAP_QUAT)
        spec.action_scale = config.action_scale
        spec.dt = config.n_substeps * float(mjm.opt.timestep)
        spec.distance_threshold = config.distance_threshold
        spec.dense = int(config.reward_type == "dense")
        spec.max_steps = config.max_episode_steps
        self.spec = spec
        self.dt = spec.dt

        def z(shape, dtype=float):
            return wp.zeros(shape, dtype=dtype, device=dev)

        n = nworld
        self._action = z((n, 4))
        self._obs, self._final_obs = z((n, OBS_DIM)), z((n, OBS_DIM))
        self._achieved, self._final_achieved = z(n, wp.vec3), z(n, wp.vec3)
        self._goal, self._final_goal, self._welded = z(n, wp.vec3), z(n, wp.vec3), z(n, wp.vec3)
        self._reward = z(n)
        self._success, self._truncated, self._terminated = z(n, wp.bool), z(n, wp.bool), z(n, wp.bool)
        self._all = wp.full(n, True, dtype=wp.bool, device=dev)
        self._elapsed = z(n, wp.int32)
        self._rng = z(n, wp.uint32)

        # The reference initial observation, from mujoco_warp's forward on the initial state.
        with wp.ScopedDevice(dev):
            mjw.forward(self.m, self.d)
        self._observe(count_step=0)
        start = _k.FetchStart()
        start.qpos0 = wp.array(init.qpos, dtype=float, device=dev)
        start.qvel0 = wp.array(init.qvel, dtype=float, device=dev)
        start.time0 = init.time
        start.obs0 = wp.array(self._obs.numpy()[0], dtype=float, device=dev)
        start.welded0 = wp.vec3(*self._welded.numpy()[0])
        mocap_body = mjm.body("robot0:mocap").id
        start.mocap_pos0 = wp.vec3(*mjm.body_pos[mocap_body])
        start.mocap_quat0 = wp.quat(*mjm.body_quat[mocap_body])
        start.goal_centre = wp.vec3(*init.grip_start)
        start.target_range = config.target_range
        self._start = start
        self.set_start_bank(None)

        o, c = wp.to_torch, self._final_obs
        self.obs = {"observation": o(self._obs), "achieved_goal": o(self._achieved), "desired_goal": o(self._goal)}
        self.final_obs = {"observation": o(c), "achieved_goal": o(self._final_achieved),
                          "desired_goal": o(self._final_goal)}
        self.reward = o(self._reward)
        self.terminated, self.truncated, self.success = o(self._terminated), o(self._truncated), o(self._success)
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
        self.spec.max_steps = int(steps)
        self._graph = None

    def snapshot(self) -> dict:
        """Copies of every world's current state, usable as a start bank."""
        return {"qpos": wp.to_torch(self.d.qpos).clone(), "qvel": wp.to_torch(self.d.qvel).clone(),
                "observation": self.obs["observation"].clone(), "welded": self.welded_pos.clone()}

    # ---- gymnasium interface --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every world; ``seed`` re-seeds the per-world goal streams."""
        if seed is not None:
            from warp_sro.gridworld import init_rng

            self._rng = init_rng(int(seed), (self.nworld,), self.device)
            self._graph = None
        with self._stream():
            self._reset(self._all)
        self._truncated.zero_()
        return self.obs, {"is_success": self.success, "elapsed": self.elapsed}

    def step(self, actions):
        """Apply actions (nworld, 4) (torch tensor or array; clipped to [-1, 1]) to every world."""
        a = torch.as_tensor(actions, dtype=torch.float32, device=self.action.device)
        if a.shape != (self.nworld, 4):
            raise ValueError(f"actions must have shape ({self.nworld}, 4), got {tuple(a.shape)}")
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
        self._steps += 1
        info = {"is_success": self.success, "final_obs": self.final_obs, "_final_obs": self.truncated,
                "elapsed": self.elapsed}
        return self.obs, self.reward, self.terminated, self.truncated, info

    def close(self, **kwargs):
        self._graph = None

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
        wp.launch(_k._fetch_set_mocap, dim=self.nworld, inputs=[self.spec, self._action, self._welded],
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
        MuJoCo C in tests/test_fetch_env.py)."""
        m, d, mjw = self.m, self.d, self._mjw
        wp.launch(_k._fetch_hold_fingers, dim=self.nworld, inputs=[self.spec], outputs=[d.qpos], device=self.device)
        mjw.kinematics(m, d)  # xpos, xquat, xipos, site_xpos
        mjw.com_pos(m, d)  # subtree_com, cdof
        mjw.com_vel(m, d)  # cvel

    def physics_step(self):
        """Only the physics of one env step (20 ``mujoco_warp.step``), for benchmarks."""
        for _ in range(self.config.n_substeps):
            self._mjw.step(self.m, self.d)

    def _observe(self, count_step: int):
        d = self.d
        wp.launch(_k._fetch_observe, dim=self.nworld,
                  inputs=[self.spec, d.site_xpos, d.xpos, d.subtree_com, d.cvel, d.qpos, d.qvel, self._goal,
                          int(count_step), self._elapsed],
                  outputs=[self._obs, self._achieved, self._final_obs, self._final_achieved, self._final_goal, self._welded,
                           self._reward, self._success, self._truncated],
                  device=self.device)

    def _reset(self, mask):
        d = self.d
        wp.launch(_k._fetch_reset, dim=self.nworld, inputs=[self.spec, self._start, mask, self._rng],
                  outputs=[d.qpos, d.qvel, d.qacc_warmstart, d.time, d.mocap_pos, d.mocap_quat,
                           self._elapsed, self._goal, self._obs, self._achieved, self._welded],
                  device=self.device)
