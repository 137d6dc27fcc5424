"""Single-world Fetch-Reach on MuJoCo C (``mujoco.mj_step``), written from gymnasium-robotics'
FetchReach-v4 logic (``_env_setup``, ``_set_action`` / ``mocap_set_action``, ``_step_callback``,
``_get_obs``) without its utils (whose asserts fail under mujoco 4.x), and NumPy references for the
learning code: the SF TD target, GAE and PPO's clipped loss."""

from __future__ import annotations

import os

import mujoco
import numpy as np


def _xml():
    import gymnasium_robotics

    return os.path.join(os.path.dirname(gymnasium_robotics.__file__), "envs/assets/fetch/reach.xml")


class FetchReachReference:
    """One world; same mocap logic as FetchReach-v4 with the orientation fixed to [1,0,1,0]/sqrt(2)."""

    n_substeps = 20

    def __init__(self):
        m = mujoco.MjModel.from_xml_path(_xml())
        weld = [i for i in range(m.neq) if m.eq_type[i] == mujoco.mjtEq.mjEQ_WELD]
        m.eq_data[weld, :7] = np.array([0, 0, 0, 0, 0, 0, 1.0])
        self.m, self.d = m, mujoco.MjData(m)
        obj1, obj2 = m.eq_obj1id[weld[0]], m.eq_obj2id[weld[0]]
        self.mocap_id, self.welded = (m.body_mocapid[obj1], obj2) if m.body_mocapid[obj1] >= 0 else (m.body_mocapid[obj2], obj1)
        self.grip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "robot0:grip")
        self.robot_joints = [j for j in range(m.njnt) if m.joint(j).name.startswith("robot")]
        fingers = ["robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint"]
        self.finger_qpos = [m.jnt_qposadr[m.joint(n).id] for n in fingers]
        d = self.d
        for name, v in {"robot0:slide0": 0.4049, "robot0:slide1": 0.48, "robot0:slide2": 0.0}.items():
            d.qpos[m.jnt_qposadr[m.joint(name).id]] = v
        mujoco.mj_forward(m, d)
        d.mocap_pos[self.mocap_id] = d.site_xpos[self.grip] + np.array([-0.498, 0.005, -0.431 + 0.2])
        d.mocap_quat[self.mocap_id] = [1.0, 0.0, 1.0, 0.0]
        for _ in range(10 * self.n_substeps):
            mujoco.mj_step(m, d)
        self.initial_gripper_xpos = d.site_xpos[self.grip].copy()
        self.initial_time, self.initial_qpos, self.initial_qvel = d.time, d.qpos.copy(), d.qvel.copy()

    def reset(self):
        m, d = self.m, self.d
        mujoco.mj_resetData(m, d)
        d.time, d.qpos[:], d.qvel[:] = self.initial_time, self.initial_qpos, self.initial_qvel
        mujoco.mj_forward(m, d)
        return self.obs()

    def step(self, action):
        m, d = self.m, self.d
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        d.mocap_pos[self.mocap_id] = d.xpos[self.welded] + 0.05 * a[:3]
        d.mocap_quat[self.mocap_id] = np.array([1.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)
        mujoco.mj_step(m, d, nstep=self.n_substeps)
        for adr in self.finger_qpos:
            d.qpos[adr] = 0.0
        mujoco.mj_forward(m, d)
        return self.obs()

    def obs(self):
        m, d = self.m, self.d
        dt = self.n_substeps * m.opt.timestep
        jacp = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, None, self.grip)
        qpos = np.array([d.qpos[m.jnt_qposadr[j]] for j in self.robot_joints])
        qvel = np.array([d.qvel[m.jnt_dofadr[j]] for j in self.robot_joints])
        grip = d.site_xpos[self.grip].copy()
        return np.concatenate([grip, qpos[-2:], jacp @ d.qvel * dt, qvel[-2:] * dt])


def sf_td_target(phi, psi_next_target, gamma):
    """psi(s_t) <- phi(s_t) + gamma * psi_target(s_{t+1}) (no termination in Fetch-Reach)."""
    return np.asarray(phi, np.float64) + gamma * np.asarray(psi_next_target, np.float64)


def gae(rewards, values, next_values, dones, gamma, lam):
    """Generalised advantage estimation over (T, N) arrays with loops; dones cut the trace
    (and the bootstrap where ``next_values`` already holds 0 for terminal states)."""
    T, N = rewards.shape
    adv = np.zeros((T, N))
    for n in range(N):
        running = 0.0
        for t in reversed(range(T)):
            delta = rewards[t, n] + gamma * next_values[t, n] - values[t, n]
            running = delta + gamma * lam * (1.0 - dones[t, n]) * running
            adv[t, n] = running
    return adv, adv + values


def ppo_clip_loss(logp_new, logp_old, adv, clip):
    """-E[min(r A, clip(r, 1-eps, 1+eps) A)], r = exp(logp_new - logp_old)."""
    r = np.exp(np.asarray(logp_new, np.float64) - np.asarray(logp_old, np.float64))
    return -np.mean(np.minimum(r * adv, np.clip(r, 1 - clip, 1 + clip) * adv))
