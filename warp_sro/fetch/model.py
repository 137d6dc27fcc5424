"""The Fetch-Reach model and its task, on the host: gymnasium-robotics' reach.xml loaded with its
mocap welds reset, FetchReach-v4's task constants (:class:`FetchConfig`), the reference initial
state computed once with MuJoCo C (:func:`initial_state`), and the two Warp structs the kernels of
``warp_sro.kernels.fetch`` read: the model indices and constants (:func:`task_spec`) and the start
states (:func:`start_states`). Nothing here steps worlds; ``warp_sro.fetch.env`` does.
"""

from __future__ import annotations

import dataclasses
import os

import mujoco
import numpy as np
import warp as wp

from warp_sro.kernels import fetch as kernels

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
    # mujoco_warp's run-to-run determinism on a GPU (opt.deterministic: contacts sorted, constraint
    # rows in canonical order, float atomics in a fixed order), so that the same seed and actions
    # give the same observations; False is faster and differs in the last bits between runs.
    deterministic: bool = True

    def validate(self):
        if self.reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type {self.reward_type!r}: choose 'sparse' or 'dense'")
        if self.max_episode_steps < 1 or self.n_substeps < 1:
            raise ValueError("max_episode_steps and n_substeps must be >= 1")


def set_determinism(m, on: bool) -> bool:
    """Turn mujoco_warp's run-to-run determinism (``opt.deterministic``: every DeterminismType
    flag) on or off on the device model ``m``; returns whether this mujoco_warp has the option
    (earlier versions run without it, and a GPU's float atomics and contact order then vary from
    run to run in the last bits)."""
    if not hasattr(m.opt, "deterministic"):
        return False
    m.opt.deterministic = bool(on)
    return True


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


def task_spec(mjm: mujoco.MjModel, config: FetchConfig) -> kernels.FetchSpec:
    """The model indices (grip site, welded gripper body, mocap, finger joints in model order as
    ``robot_get_obs`` reads them) and the task constants of ``config``, with dt = n_substeps *
    timestep."""
    grip = mjm.site("robot0:grip")
    fl, fr = mjm.joint("robot0:l_gripper_finger_joint"), mjm.joint("robot0:r_gripper_finger_joint")
    spec = kernels.FetchSpec()
    spec.grip_site = grip.id
    spec.site_body = int(grip.bodyid[0])
    spec.site_root = int(mjm.body_rootid[grip.bodyid[0]])
    spec.welded_body = mjm.body("robot0:gripper_link").id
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
    return spec


def start_states(mjm: mujoco.MjModel, init: InitialState, obs0: np.ndarray, welded0: np.ndarray, target_range: float,
                 device) -> kernels.FetchStart:
    """The reset kernel's start states: the reference initial state ``init`` with the observation
    ``obs0`` (10,) and welded-body position ``welded0`` (3,) that forward gives for it, the model's
    default mocap pose (what mj_resetData restores), the goal centre (``init.grip_start``) and
    range. Its bank of start states is empty here (``FetchReachVec.set_start_bank`` fills it)."""
    start = kernels.FetchStart()
    start.qpos0 = wp.array(init.qpos, dtype=float, device=device)
    start.qvel0 = wp.array(init.qvel, dtype=float, device=device)
    start.time0 = init.time
    start.obs0 = wp.array(np.asarray(obs0), dtype=float, device=device)
    start.welded0 = wp.vec3(*np.asarray(welded0))
    mocap_body = mjm.body("robot0:mocap").id
    start.mocap_pos0 = wp.vec3(*mjm.body_pos[mocap_body])
    start.mocap_quat0 = wp.quat(*mjm.body_quat[mocap_body])
    start.goal_centre = wp.vec3(*init.grip_start)
    start.target_range = target_range
    return start
