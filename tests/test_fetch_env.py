"""Batched Fetch-Reach (mujoco_warp) against a MuJoCo C reference with FetchReach-v4's logic."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch
import warp as wp

from reference.fetch_reference import FetchReachReference
from reference.rng import Stream, rand_init

pytest.importorskip("mujoco_warp")
from warp_sro.fetch.env import FetchReachVec  # noqa: E402

NWORLD = 3


@pytest.fixture(scope="module")
def ref():
    return FetchReachReference()


def _goals(seed, n, centre, r=0.15):
    s = Stream(rand_init(seed, np.arange(n)))
    g = np.stack([np.float32(-r) + np.float32(2 * r) * s.randf() for _ in range(3)], axis=1)
    return centre.astype(np.float32) + g


def test_reset_matches_reference_initial_state(device, ref):
    env = FetchReachVec(NWORLD, device, seed=0)
    obs, info = env.reset(seed=7)
    d = env.d
    for w in range(NWORLD):
        np.testing.assert_allclose(d.qpos.numpy()[w], ref.initial_qpos, atol=1e-6)
        np.testing.assert_allclose(d.qvel.numpy()[w], ref.initial_qvel, atol=1e-6)
        np.testing.assert_allclose(d.qacc_warmstart.numpy()[w], 0.0)
    np.testing.assert_allclose(d.time.numpy(), ref.initial_time, rtol=1e-6)
    ref_obs = ref.reset()
    o = obs["observation"].cpu().numpy()
    np.testing.assert_allclose(o, np.tile(ref_obs, (NWORLD, 1)), atol=2e-6)
    np.testing.assert_allclose(obs["achieved_goal"].cpu().numpy(), np.tile(ref_obs[:3], (NWORLD, 1)), atol=2e-6)
    # initial gripper position (the goal centre), and goals drawn from each world's RNG stream
    np.testing.assert_allclose(env.initial.grip_start, ref.initial_gripper_xpos, atol=1e-9)
    goal = obs["desired_goal"].cpu().numpy()
    np.testing.assert_allclose(goal, _goals(7, NWORLD, ref.initial_gripper_xpos), atol=1e-6)
    assert np.all(np.abs(goal - ref.initial_gripper_xpos) <= 0.15 + 1e-6)
    assert not info["elapsed"].any()


def test_trajectory_and_auto_reset_match_reference(device, ref, rng):
    env = FetchReachVec(NWORLD, device, seed=0)
    obs, _ = env.reset(seed=3)
    actions = rng.uniform(-1.3, 1.3, size=(50, NWORLD, 4)).astype(np.float32)  # some outside [-1, 1]
    ref_grip = np.zeros((50, NWORLD, 3))
    ref_obs = np.zeros((50, NWORLD, 10))
    for w in range(NWORLD):
        ref.reset()
        for t in range(50):
            ref_obs[t, w] = ref.step(actions[t, w])
            ref_grip[t, w] = ref_obs[t, w, :3]
    goal = obs["desired_goal"].clone().cpu().numpy()
    grip = np.zeros((50, NWORLD, 3))
    for t in range(50):
        obs, reward, terminated, truncated, info = env.step(torch.as_tensor(actions[t]))
        final = info["final_obs"]
        grip[t] = final["achieved_goal"].cpu().numpy()
        np.testing.assert_allclose(final["observation"].cpu().numpy()[:, :3], grip[t])
        np.testing.assert_allclose(final["desired_goal"].cpu().numpy(), goal)
        dist = np.linalg.norm(grip[t] - goal, axis=1)
        np.testing.assert_array_equal(info["is_success"].cpu().numpy(), dist < 0.05)
        np.testing.assert_allclose(reward.cpu().numpy(), -(dist > 0.05).astype(np.float32))
        assert not terminated.any()
        assert bool(truncated.all()) == (t == 49) and bool(truncated.any()) == (t == 49)
    # Aggressive random actions (|a| up to 1.3, clipped) drive the fingers onto the table. The
    # smooth, contact-free sequence of test_smooth_trajectory_matches_reference_within_1e-4 keeps the
    # issue's 1e-4 m over 50 steps; here the two engines drift further apart, because (measured):
    # - the model options match (Newton, 100 iterations, 50 line-search iterations, tolerance 1e-8,
    #   pyramidal cone, Euler, margin 0.001), and rounding MuJoCo C's qpos, qvel and warm start to
    #   float32 after every substep moves its trajectory by under 1e-6 m: storage precision is not it;
    # - MuJoCo C itself at tolerance 1e-4 instead of 1e-8 moves by up to 1.5e-4 m over 50 steps: the
    #   trajectory is sensitive to how far the constraint solver converges, and float32 mujoco_warp
    #   converges less far (its arithmetic, not a setting);
    # - the largest jumps come when a finger box touches the table box within the 0.001 m margin:
    #   a contact at dist 0.00099 m in MuJoCo C is absent in mujoco_warp one step (the gripper heights
    #   differ by 1e-5 m), and that step alone adds 1-2e-4 m.
    # The mocap target is relative to the current gripper, so nothing pulls the two back together.
    # Measured on this sequence: 8.7e-5 m over the first 20 steps, 2.0e-4 m over 50 steps.
    np.testing.assert_allclose(grip[:20], ref_grip[:20], atol=1e-4)
    np.testing.assert_allclose(grip, ref_grip, atol=2.5e-4)
    np.testing.assert_allclose(final["observation"].cpu().numpy()[:, 5:8], ref_obs[-1][:, 5:8], atol=1e-4)  # velocity * dt
    assert np.abs(grip[-1] - grip[0]).max() > 0.05  # the arm moved
    # after step 50 every world was reset in place to the reference initial state, with a new goal
    ref_init = ref.reset()
    np.testing.assert_allclose(obs["observation"].cpu().numpy(), np.tile(ref_init, (NWORLD, 1)), atol=2e-6)
    np.testing.assert_allclose(env.d.qpos.numpy(), np.tile(ref.initial_qpos, (NWORLD, 1)), atol=1e-6)
    np.testing.assert_allclose(env.d.qvel.numpy(), np.tile(ref.initial_qvel, (NWORLD, 1)), atol=1e-6)
    assert not np.allclose(obs["desired_goal"].cpu().numpy(), goal)
    assert not info["elapsed"].any()


def _smooth_actions(n, steps=50, period=25):
    """a_i(t) = A_i sin(2 pi t / period) per world and axis: every axis goes out and comes back (the
    position follows 1 - cos), with z amplitudes > 0 so the gripper only rises above its start and
    stays clear of the table."""
    amp = np.array([[0.6, -0.4, 0.5], [-0.5, 0.6, 0.3], [0.3, 0.5, 0.6]])[np.arange(n) % 3]
    s = np.sin(2 * np.pi * np.arange(steps) / period)[:, None, None]
    a = np.zeros((steps, n, 4), dtype=np.float32)
    a[..., :3] = s * amp[None]
    return a


def test_smooth_trajectory_matches_reference_within_1e4(device, ref):
    """The issue's parity criterion on a smooth, contact-free action sequence: the gripper trajectory
    of mujoco_warp (float32) and MuJoCo C (float64) agree within 1e-4 m over 50 steps."""
    env = FetchReachVec(NWORLD, device, seed=0)
    env.reset(seed=0)
    actions = _smooth_actions(NWORLD)
    grip, ref_grip = np.zeros((2, 50, NWORLD, 3))
    for w in range(NWORLD):
        ref.reset()
        for t in range(50):
            ref_grip[t, w] = ref.step(actions[t, w])[:3]
            assert ref.d.ncon == 4  # only the resting base contacts: the sequence never touches the table
    for t in range(50):
        _, _, _, _, info = env.step(torch.as_tensor(actions[t]))
        grip[t] = info["final_obs"]["achieved_goal"].cpu().numpy()
    assert np.abs(ref_grip - ref_grip[0]).max() > 0.05  # the arm moved
    # measured: 2.3e-5 m over the 50 steps (gripper moved up to 0.16 m)
    np.testing.assert_allclose(grip, ref_grip, atol=1e-4)


def test_kinematic_callback_equals_full_forward(device, rng):
    """The step callback recomputes only kinematics, com_pos and com_vel where FetchReach-v4 calls
    mj_forward: trajectory and observations must equal those with mujoco_warp.forward, through
    aggressive actions and an auto-reset (episodes of 6 steps)."""
    from warp_sro.kernels import fetch as _k

    class FullForward(FetchReachVec):
        def _callback(self):
            wp.launch(_k._fetch_hold_fingers, dim=self.nworld, inputs=[self.spec], outputs=[self.d.qpos], device=self.device)
            self._mjw.forward(self.m, self.d)

    actions = rng.uniform(-1, 1, (8, NWORLD, 4)).astype(np.float32)
    runs = []
    for cls in (FetchReachVec, FullForward):
        env = cls(NWORLD, device, seed=0)
        env.set_episode_length(6)
        out = []
        for a in actions:
            obs, reward, _, truncated, info = env.step(torch.as_tensor(a))
            out.append(np.concatenate([info["final_obs"]["observation"].cpu().numpy(), obs["observation"].cpu().numpy(),
                                       env.d.qpos.numpy(), env.d.qvel.numpy()], axis=1))
        assert truncated.cpu().numpy().sum() == 0 and env.elapsed.cpu().numpy()[0] == 2  # reset at step 6
        runs.append(np.array(out))
    assert np.abs(runs[0][1:] - runs[0][:-1]).max() > 1e-3  # the arm moved
    np.testing.assert_allclose(runs[0], runs[1], atol=1e-6)


def test_tensors_alias_warp_arrays_and_start_bank(device, rng):
    env = FetchReachVec(NWORLD, device, seed=0)
    obs, _ = env.reset(seed=1)
    ptr = obs["observation"].data_ptr()
    assert ptr == env._obs.ptr and obs["achieved_goal"].data_ptr() == env._achieved.ptr
    assert obs["desired_goal"].data_ptr() == env._goal.ptr
    obs2, reward, _, truncated, info = env.step(torch.as_tensor(rng.uniform(-1, 1, (NWORLD, 4)), dtype=torch.float32))
    assert obs2["observation"].data_ptr() == ptr and reward.data_ptr() == env._reward.ptr
    assert truncated.data_ptr() == env._truncated.ptr
    # a write through Warp is seen by the tensor (no copy in between)
    env._reward.fill_(3.5)
    assert float(reward[0]) == 3.5
    # start bank: every reset world takes one bank state (qpos, qvel, observation) exactly
    bank = env.snapshot()
    env.set_start_bank(bank, prob=1.0)
    obs, _ = env.reset(seed=2)
    q = env.d.qpos.numpy()
    bq = bank["qpos"].cpu().numpy()
    for w in range(NWORLD):
        b = int(np.argmin(np.abs(bq - q[w]).sum(axis=1)))
        np.testing.assert_array_equal(q[w], bq[b])
        np.testing.assert_array_equal(env.d.qvel.numpy()[w], bank["qvel"].cpu().numpy()[b])
        np.testing.assert_array_equal(obs["observation"].cpu().numpy()[w], bank["observation"].cpu().numpy()[b])


def test_reference_matches_gymnasium_robotics(ref, rng):
    """The MuJoCo C reference equals FetchReach-v4 itself (run under python -O: its utils assert
    an enum/int comparison that fails with mujoco 4.x)."""
    actions = rng.uniform(-1, 1, size=(10, 4))
    code = textwrap.dedent(f"""
        import numpy as np, gymnasium as gym, gymnasium_robotics
        gym.register_envs(gymnasium_robotics)
        env = gym.make("FetchReach-v4")
        o, _ = env.reset(seed=0)
        out = [o["observation"]]
        for a in np.array({actions.tolist()!r}):
            out.append(env.step(a)[0]["observation"])
        print(repr(np.array(out).tolist()))
    """)
    res = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    gym_obs = np.array(eval(res.stdout.strip().splitlines()[-1]))
    mine = np.array([ref.reset()] + [ref.step(a) for a in actions])
    np.testing.assert_allclose(mine[0], gym_obs[0], atol=1e-9)  # the initial observation, exactly
    # FetchReach-v4 sets mocap_quat = xquat(gripper) + [1, 0, 1, 0] (normalised by MuJoCo), the
    # reference the fixed [1, 0, 1, 0] / sqrt(2): a few 1e-5 m per step apart
    np.testing.assert_allclose(mine[:, :5], gym_obs[:, :5], atol=5e-4)
    np.testing.assert_allclose(mine[:3, :5], gym_obs[:3, :5], atol=5e-5)
