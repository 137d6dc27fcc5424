"""Fetch-Reach kernels: mocap action, finger hold, observation / reward / success, per-world reset.

The physics between them is mujoco_warp's ``step`` and ``forward``; these kernels only touch the
fields of ``mujoco_warp.Data`` that the gymnasium-robotics FetchReach-v4 logic touches.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

@wp.struct
class FetchSpec:
    """Model indices and task constants (one value for all worlds)."""

    grip_site: int  # site robot0:grip (observation, achieved goal)
    site_body: int  # body of the grip site
    site_root: int  # its root body (cvel[body] is about subtree_com[root])
    welded_body: int  # robot0:gripper_link, welded to the mocap body
    mocap: int  # mocap index of robot0:mocap
    finger_qpos: wp.vec2i  # qpos addresses of the finger joints, in model order (r, l) as robot_get_obs
    finger_dof: wp.vec2i  # dof addresses of the finger joints (r, l)
    mocap_quat: wp.quat  # fixed end-effector orientation [1, 0, 1, 0] normalised (MuJoCo order w, x, y, z)
    action_scale: float  # 0.05 m per unit action
    dt: float  # n_substeps * timestep (the observation's velocity scale)
    distance_threshold: float  # success when ||achieved - desired|| < threshold
    dense: int  # 1: reward -d; 0: reward -(d > threshold)
    max_steps: int  # episode length (truncation)


@wp.struct
class FetchStart:
    """Start states. The reference initial state (qpos0, qvel0, time0 and what forward gives for it:
    obs0, welded0) plus an optional bank of start states (nbank >= 0) drawn with probability
    bank_prob at each reset. goal_centre is the gripper start the goals are sampled around."""

    qpos0: wp.array(dtype=float)  # (nq,)
    qvel0: wp.array(dtype=float)  # (nv,)
    time0: float
    obs0: wp.array(dtype=float)  # (10,)
    welded0: wp.vec3  # welded body position in the initial state
    mocap_pos0: wp.vec3  # model default mocap pose (what mj_resetData restores)
    mocap_quat0: wp.quat
    goal_centre: wp.vec3
    target_range: float
    bank_qpos: wp.array2d(dtype=float)  # (nbank, nq)
    bank_qvel: wp.array2d(dtype=float)  # (nbank, nv)
    bank_obs: wp.array2d(dtype=float)  # (nbank, 10)
    bank_welded: wp.array(dtype=wp.vec3)  # (nbank,)
    bank_prob: float


@wp.kernel
def _fetch_set_mocap(
    spec: FetchSpec,
    # in:
    action: wp.array2d(dtype=float),  # (nworld, 4)
    welded_pos: wp.array(dtype=wp.vec3),  # (nworld,) current welded-body position
    # out:
    mocap_pos_out: wp.array2d(dtype=wp.vec3),
    mocap_quat_out: wp.array2d(dtype=wp.quat),
):
    worldid = wp.tid()
    a = wp.vec3(
        wp.clamp(action[worldid, 0], -1.0, 1.0),
        wp.clamp(action[worldid, 1], -1.0, 1.0),
        wp.clamp(action[worldid, 2], -1.0, 1.0),
    )
    # mocap = welded body position + 0.05 * clip(a[:3]); orientation fixed; a[3] ignored (gripper blocked)
    mocap_pos_out[worldid, spec.mocap] = welded_pos[worldid] + spec.action_scale * a
    mocap_quat_out[worldid, spec.mocap] = spec.mocap_quat


@wp.kernel
def _fetch_hold_fingers(
    spec: FetchSpec,
    # out:
    qpos_out: wp.array2d(dtype=float),
):
    worldid = wp.tid()
    qpos_out[worldid, spec.finger_qpos[0]] = 0.0
    qpos_out[worldid, spec.finger_qpos[1]] = 0.0


@wp.func
def _site_linear_velocity(p: wp.vec3, com: wp.vec3, cvel: wp.spatial_vector) -> wp.vec3:
    # v(p) = v_com + w x (p - com), with cvel = (w, v_com) about subtree_com[root]
    w = wp.vec3(cvel[0], cvel[1], cvel[2])
    v = wp.vec3(cvel[3], cvel[4], cvel[5])
    return v + wp.cross(w, p - com)


@wp.func
def _write_obs(obs_out: wp.array2d(dtype=float), worldid: int, p: wp.vec3, fq: wp.vec2, v: wp.vec3, fv: wp.vec2):
    for i in range(3):
        obs_out[worldid, i] = p[i]
        obs_out[worldid, 5 + i] = v[i]
    for i in range(2):
        obs_out[worldid, 3 + i] = fq[i]
        obs_out[worldid, 8 + i] = fv[i]


@wp.kernel
def _fetch_observe(
    spec: FetchSpec,
    # in (mujoco_warp data after forward):
    site_xpos: wp.array2d(dtype=wp.vec3),
    xpos: wp.array2d(dtype=wp.vec3),
    subtree_com: wp.array2d(dtype=wp.vec3),
    cvel: wp.array2d(dtype=wp.spatial_vector),
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    goal: wp.array(dtype=wp.vec3),
    count_step: int,  # 1: a step was taken (advance the episode clock); 0: just observe
    # in/out:
    elapsed: wp.array(dtype=wp.int32),
    # out:
    obs_out: wp.array2d(dtype=float),  # (nworld, 10)
    achieved_out: wp.array(dtype=wp.vec3),
    final_obs_out: wp.array2d(dtype=float),  # (nworld, 10): the observation before any auto reset
    final_achieved_out: wp.array(dtype=wp.vec3),
    final_goal_out: wp.array(dtype=wp.vec3),
    welded_out: wp.array(dtype=wp.vec3),
    reward_out: wp.array(dtype=float),
    success_out: wp.array(dtype=wp.bool),
    truncated_out: wp.array(dtype=wp.bool),
):
    worldid = wp.tid()
    p = site_xpos[worldid, spec.grip_site]
    v = _site_linear_velocity(p, subtree_com[worldid, spec.site_root], cvel[worldid, spec.site_body]) * spec.dt
    # 10-d observation: grip pos (3), finger qpos (2), grip velocity * dt (3), finger qvel * dt (2)
    fq = wp.vec2(qpos[worldid, spec.finger_qpos[0]], qpos[worldid, spec.finger_qpos[1]])
    fv = wp.vec2(qvel[worldid, spec.finger_dof[0]], qvel[worldid, spec.finger_dof[1]]) * spec.dt
    _write_obs(obs_out, worldid, p, fq, v, fv)
    _write_obs(final_obs_out, worldid, p, fq, v, fv)
    achieved_out[worldid] = p
    final_achieved_out[worldid] = p
    final_goal_out[worldid] = goal[worldid]
    welded_out[worldid] = xpos[worldid, spec.welded_body]
    d = wp.length(p - goal[worldid])
    success_out[worldid] = d < spec.distance_threshold
    if spec.dense:
        reward_out[worldid] = -d
    else:
        reward_out[worldid] = wp.where(d > spec.distance_threshold, -1.0, 0.0)
    t = elapsed[worldid] + count_step
    elapsed[worldid] = t
    truncated_out[worldid] = count_step != 0 and t >= spec.max_steps


@wp.kernel
def _fetch_reset(
    spec: FetchSpec,
    start: FetchStart,
    # in:
    reset: wp.array(dtype=wp.bool),  # (nworld,) worlds to reset
    # in/out:
    rng: wp.array(dtype=wp.uint32),
    # out (mujoco_warp data):
    qpos_out: wp.array2d(dtype=float),
    qvel_out: wp.array2d(dtype=float),
    qacc_warmstart_out: wp.array2d(dtype=float),
    time_out: wp.array(dtype=float),
    mocap_pos_out: wp.array2d(dtype=wp.vec3),
    mocap_quat_out: wp.array2d(dtype=wp.quat),
    # out (task):
    elapsed_out: wp.array(dtype=wp.int32),
    goal_out: wp.array(dtype=wp.vec3),
    obs_out: wp.array2d(dtype=float),
    achieved_out: wp.array(dtype=wp.vec3),
    welded_out: wp.array(dtype=wp.vec3),
):
    worldid = wp.tid()
    if not reset[worldid]:
        return
    r = rng[worldid]
    # goal = gripper start + U(-range, range)^3
    gx = wp.randf(r, -start.target_range, start.target_range)
    gy = wp.randf(r, -start.target_range, start.target_range)
    gz = wp.randf(r, -start.target_range, start.target_range)
    goal_out[worldid] = start.goal_centre + wp.vec3(gx, gy, gz)
    nbank = start.bank_qpos.shape[0]
    b = int(-1)
    if nbank > 0 and start.bank_prob > 0.0:
        if wp.randf(r) < start.bank_prob:
            b = wp.randi(r, 0, nbank)
    rng[worldid] = r
    # mj_resetData, then the initial (or a bank) qpos / qvel / time; forward's results are stored
    nq = qpos_out.shape[1]
    nv = qvel_out.shape[1]
    for i in range(nq):
        if b >= 0:
            qpos_out[worldid, i] = start.bank_qpos[b, i]
        else:
            qpos_out[worldid, i] = start.qpos0[i]
    for i in range(nv):
        if b >= 0:
            qvel_out[worldid, i] = start.bank_qvel[b, i]
        else:
            qvel_out[worldid, i] = start.qvel0[i]
        qacc_warmstart_out[worldid, i] = 0.0
    time_out[worldid] = start.time0
    mocap_pos_out[worldid, spec.mocap] = start.mocap_pos0
    mocap_quat_out[worldid, spec.mocap] = start.mocap_quat0
    elapsed_out[worldid] = 0
    for i in range(10):
        if b >= 0:
            obs_out[worldid, i] = start.bank_obs[b, i]
        else:
            obs_out[worldid, i] = start.obs0[i]
    achieved_out[worldid] = wp.vec3(obs_out[worldid, 0], obs_out[worldid, 1], obs_out[worldid, 2])
    if b >= 0:
        welded_out[worldid] = start.bank_welded[b]
    else:
        welded_out[worldid] = start.welded0
