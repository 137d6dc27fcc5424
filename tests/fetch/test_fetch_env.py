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


def _smooth_actions(n, steps=50, period=25):
    """a_i(t) = A_i sin(2 pi t / period) per world and axis: every axis goes out and comes back (the
    position follows 1 - cos), with z amplitudes > 0 so the gripper only rises above its start and
    stays clear of the table."""
    amp = np.array([[0.6, -0.4, 0.5], [-0.5, 0.6, 0.3], [0.3, 0.5, 0.6]])[np.arange(n) % 3]
    s = np.sin(2 * np.pi * np.arange(steps) / period)[:, None, None]
    a = np.zeros((steps, n, 4), dtype=np.float32)
    a[..., :3] = s * amp[None]
    return a


@pytest.mark.slow
def test_trajectories_and_auto_reset_match_reference(device, ref, rng):
    """One batch of 2 x NWORLD worlds for 50 steps (a step costs the same for 3 worlds or 8 on the
    CPU): the first NWORLD take aggressive random actions, the others a smooth, contact-free
    sequence. Every step's rewards, success, truncation and final observation follow FetchReach-v4;
    the gripper trajectories follow MuJoCo C (the smooth ones within the issue's 1e-4 m); after
    step 50 every world is reset in place."""
    n = 2 * NWORLD
    env = FetchReachVec(n, device, seed=0)
    obs, _ = env.reset(seed=3)
    actions = np.concatenate([rng.uniform(-1.3, 1.3, size=(50, NWORLD, 4)).astype(np.float32),  # some outside [-1, 1]
                              _smooth_actions(NWORLD)], axis=1)
    ref_obs = np.zeros((50, n, 10))
    for w in range(n):
        ref.reset()
        for t in range(50):
            ref_obs[t, w] = ref.step(actions[t, w])
            if w >= NWORLD:
                assert ref.d.ncon == 4  # only the resting base contacts: the smooth sequence never touches the table
    ref_grip = ref_obs[..., :3]
    goal = obs["desired_goal"].clone().cpu().numpy()
    grip = np.zeros((50, n, 3))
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
    # The smooth sequence: the parity criterion, mujoco_warp (float32) and MuJoCo C (float64)
    # within 1e-4 m over 50 steps (measured: 2.3e-5 m, the gripper moving up to 0.16 m).
    smooth, rough = slice(NWORLD, n), slice(0, NWORLD)
    assert np.abs(ref_grip[:, smooth] - ref_grip[0, smooth]).max() > 0.05  # the arm moved
    np.testing.assert_allclose(grip[:, smooth], ref_grip[:, smooth], atol=1e-4)
    # Aggressive random actions (|a| up to 1.3, clipped) drive the fingers onto the table. The
    # smooth, contact-free sequence keeps the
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
    np.testing.assert_allclose(grip[:20, rough], ref_grip[:20, rough], atol=1e-4)
    np.testing.assert_allclose(grip[:, rough], ref_grip[:, rough], atol=2.5e-4)
    np.testing.assert_allclose(final["observation"].cpu().numpy()[:, 5:8], ref_obs[-1][:, 5:8], atol=1e-4)  # velocity * dt
    assert np.abs(grip[-1, rough] - grip[0, rough]).max() > 0.05  # the arm moved
    # after step 50 every world was reset in place to the reference initial state, with a new goal
    ref_init = ref.reset()
    np.testing.assert_allclose(obs["observation"].cpu().numpy(), np.tile(ref_init, (n, 1)), atol=2e-6)
    np.testing.assert_allclose(env.d.qpos.numpy(), np.tile(ref.initial_qpos, (n, 1)), atol=1e-6)
    np.testing.assert_allclose(env.d.qvel.numpy(), np.tile(ref.initial_qvel, (n, 1)), atol=1e-6)
    assert not np.allclose(obs["desired_goal"].cpu().numpy(), goal)
    assert not info["elapsed"].any()


@pytest.mark.slow
def test_kinematic_callback_equals_full_forward(device, rng):
    """The step callback recomputes only kinematics, com_pos and com_vel where FetchReach-v4 calls
    mj_forward: trajectory and observations must equal those with mujoco_warp.forward, through
    aggressive actions and an auto-reset (episodes of 6 steps)."""
    from warp_sro.kernels import fetch as _k

    class FullForward(FetchReachVec):
        def _callback(self):
            wp.launch(_k._fetch_hold_fingers, dim=self.nworld, inputs=[self.fetch_spec], outputs=[self.d.qpos],
                      device=self.device)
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


# ---- gymnasium interface: registration, spec / repr, render, per-world seeds, is_success -------------

ENV_ID = "warp_sro/FetchReach-v4"


@pytest.mark.slow
def test_import_registers_with_gymnasium_without_torch():
    """A fresh interpreter: `import gymnasium` alone does not know the id; `import warp_sro.fetch`
    registers it (both entry points as strings) without importing torch, mujoco or Warp."""
    code = textwrap.dedent(f"""
        import sys, gymnasium
        assert {ENV_ID!r} not in gymnasium.registry
        import warp_sro.fetch
        spec = gymnasium.spec({ENV_ID!r})
        print(spec.vector_entry_point, spec.entry_point, spec.max_episode_steps)
        print(sorted(m for m in ("torch", "mujoco", "mujoco_warp", "warp") if m in sys.modules))
        from gymnasium.envs.registration import load_env_creator
        from warp_sro.fetch import gym
        print(load_env_creator(spec.vector_entry_point) is gym.vector_env, load_env_creator(spec.entry_point) is gym.FetchReachEnv)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split("\n")[:3] == ["warp_sro.fetch.gym:vector_env warp_sro.fetch.gym:FetchReachEnv 50", "[]",
                                          "True True"]


def test_make_vec_spec_and_repr(device):
    import gymnasium as gym

    from warp_sro.fetch.env import FetchConfig

    env = gym.make_vec(ENV_ID, num_envs=2, device=device, reward_type="dense", torch_views=True)
    assert type(env) is FetchReachVec and env.num_envs == env.nworld == 2
    assert env.spec.id == ENV_ID and env.spec.max_episode_steps == 50
    assert env.spec.kwargs["device"] == device and env.spec.kwargs["num_envs"] == 2
    assert repr(env) == f"FetchReachVec({ENV_ID}, num_envs=2)"
    assert env.config.reward_type == "dense" and env.config.max_episode_steps == env.fetch_spec.max_steps == 50
    assert env.metadata["render_fps"] == 25 and env.observation_space["observation"].shape == (2, 10)
    # the same worlds as the constructor's: same goals for a seed, dense reward -d
    obs, _ = env.reset(seed=4)
    direct = FetchReachVec(2, device, seed=0)
    assert repr(direct) == "FetchReachVec(num_envs=2)" and direct.spec is None
    direct_goal = direct.reset(seed=4)[0]["desired_goal"]
    np.testing.assert_array_equal(obs["desired_goal"].cpu().numpy(), direct_goal.cpu().numpy())
    _, reward, _, _, info = env.step(torch.zeros(2, 4))
    f = info["final_obs"]
    dist = torch.linalg.vector_norm(f["achieved_goal"] - f["desired_goal"], dim=1)
    np.testing.assert_allclose(reward.cpu().numpy(), -dist.cpu().numpy(), rtol=1e-6)
    # make_vec passes the registered max_episode_steps=50: a config's own length must be given too
    with pytest.raises(ValueError, match="max_episode_steps=50 but config.max_episode_steps=10"):
        gym.make_vec(ENV_ID, num_envs=2, device=device, config=FetchConfig(max_episode_steps=10), torch_views=True)
    short = gym.make_vec(ENV_ID, num_envs=2, device=device, max_episode_steps=10, torch_views=True)
    assert short.fetch_spec.max_steps == 10
    with pytest.raises(ValueError, match="num_envs"):
        FetchReachVec(2, device, num_envs=3)
    with pytest.raises(TypeError, match="reward"):
        FetchReachVec(2, device, rewards="dense")
    assert FetchReachVec(num_envs=3, device=device).nworld == 3


def _goals_of(seeds, offsets, centre, draws=1, r=0.15):
    """The goal of the draws-th reset of streams rand_init(seeds, offsets) (no start bank)."""
    s = Stream(rand_init(np.asarray(seeds), np.asarray(offsets)))
    for _ in range(draws):
        g = np.stack([np.float32(-r) + np.float32(2 * r) * s.randf() for _ in range(3)], axis=1)
    return centre.astype(np.float32) + g


def test_reset_with_per_world_seeds(device):
    env = FetchReachVec(NWORLD, device, seed=0)
    centre = env.initial.grip_start
    env.reset(seed=3)
    obs, _ = env.reset(seed=[5, np.int64(9), None])
    goal = obs["desired_goal"].cpu().numpy().copy()  # on the CPU a view: the next reset overwrites it
    # seeded worlds: stream rand_init(seed[w], 0); world 2 (None) keeps its stream rand_init(3, 2), on its 2nd goal
    np.testing.assert_allclose(goal[:2], _goals_of([5, 9], [0, 0], centre), atol=1e-6)
    np.testing.assert_allclose(goal[2], _goals_of([3], [2], centre, draws=2)[0], atol=1e-6)
    assert not np.allclose(goal[2], _goals_of([3], [2], centre)[0])
    # a seeded world gets what world 0 gets from the int seed
    np.testing.assert_array_equal(env.reset(seed=9)[0]["desired_goal"].cpu().numpy()[0], goal[1])
    # repeatable, and the seeded streams go on as streams: a second unseeded reset draws the next goals
    np.testing.assert_array_equal(env.reset(seed=[5, 9, 9])[0]["desired_goal"].cpu().numpy()[:2], goal[:2])
    np.testing.assert_allclose(env.reset()[0]["desired_goal"].cpu().numpy(),
                               _goals_of([5, 9, 9], [0, 0, 0], centre, draws=2), atol=1e-6)
    for bad in ([1, 2], [1, 2, 3.5], "abc"):
        with pytest.raises(ValueError, match="sequence of 3"):
            env.reset(seed=bad)


def test_is_success_float_from_reset_and_step(device):
    from warp_sro.fetch.env import FetchConfig

    # target_range 0: every goal is the gripper start, where every reset begins: success at reset
    env = FetchReachVec(2, device, config=FetchConfig(target_range=0.0), seed=0)
    obs, info = env.reset(seed=1)
    assert info["is_success"].dtype == torch.float32 and info["is_success"].shape == (2,)
    np.testing.assert_array_equal(info["is_success"].cpu().numpy(), [1.0, 1.0])
    assert info["_is_success"].all()
    a = torch.tensor([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])  # world 0 leaves the goal, world 1 stays
    for _ in range(4):
        _, _, _, truncated, info = env.step(a)
    f = info["final_obs"]
    dist = torch.linalg.vector_norm(f["achieved_goal"] - f["desired_goal"], dim=1).cpu().numpy()
    assert dist[0] > 0.05 > dist[1]
    np.testing.assert_array_equal(info["is_success"].cpu().numpy(), [0.0, 1.0])
    assert info["is_success"].dtype == torch.float32 and info["_is_success"].all()
    assert info["final_info"]["is_success"] is info["is_success"]
    assert info["final_info"]["_is_success"] is truncated and info["_final_info"] is truncated
    # reset recomputes success for the reset states (not the last step's 0 for world 0)
    _, info = env.reset()
    np.testing.assert_array_equal(info["is_success"].cpu().numpy(), [1.0, 1.0])
    # random goals: FetchReach-v4's d < 0.05, here mostly failures
    env = FetchReachVec(4, device, seed=0)
    obs, info = env.reset(seed=2)
    d = torch.linalg.vector_norm(obs["achieved_goal"] - obs["desired_goal"], dim=1).cpu().numpy()
    np.testing.assert_array_equal(info["is_success"].cpu().numpy(), (d < 0.05).astype(np.float32))
    assert env.success.dtype == torch.bool  # the Warp-aliased bool stays as it was



def _centroid(mask):
    v, u = np.nonzero(mask)
    return np.array([u.mean() + 0.5, v.mean() + 0.5])


def test_sketch_places_goal_and_gripper():
    from warp_sro.fetch.render import SKETCH_HALF_WIDTH, sketch

    centre = np.array([1.3, 0.75, 0.5])
    goal, grip = centre + [0.1, -0.05, 0.08], centre + [-0.12, 0.1, -0.02]
    h, w = 120, 200
    img = sketch(grip, goal, centre, 0.05, h, w)
    assert img.shape == (h, w, 3) and img.dtype == np.uint8
    half, s = w // 2, min(w // 2, h) / (2 * SKETCH_HALF_WIDTH)
    for panel, ax in ((0, 1), (1, 2)):
        view = img[:, panel * half:(panel + 1) * half]
        red = np.all(view == [255, 0, 0], axis=-1)
        blue = np.all(view == [0, 0, 255], axis=-1)
        for mask, p, r in ((red, goal, 0.05), (blue, grip, 0.01)):
            want = [half / 2 + (p[0] - centre[0]) * s, h / 2 - (p[ax] - centre[ax]) * s]
            np.testing.assert_allclose(_centroid(mask), want, atol=0.5)
            assert abs(mask.sum() - np.pi * (r * s) ** 2) < 0.2 * np.pi * (r * s) ** 2 + 3
    assert (img == 255).all(axis=-1).mean() > 0.8


def test_render_modes_and_fallback(device, monkeypatch):
    import mujoco

    from warp_sro.fetch.render import sketch

    env = FetchReachVec(2, device, seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        FetchReachVec(2, device, render_mode="human")

    def no_gl(*args, **kwargs):
        raise mujoco.FatalError("no OpenGL here")

    monkeypatch.setattr(mujoco, "Renderer", no_gl)  # as without a display and MUJOCO_GL
    env = FetchReachVec(2, device, seed=0, render_mode="rgb_array", width=160, height=100)
    env.step(torch.tensor([[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 1.0, 0.0]]))
    with pytest.warns(RuntimeWarning, match="no OpenGL here"):
        frames = env.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    grip, goal = env.obs["achieved_goal"].cpu().numpy(), env.obs["desired_goal"].cpu().numpy()
    for w in range(2):
        assert frames[w].shape == (100, 160, 3) and frames[w].dtype == np.uint8
        np.testing.assert_array_equal(frames[w], sketch(grip[w], goal[w], env.initial.grip_start, 0.05, 100, 160))
    assert not np.array_equal(frames[0], frames[1])
    env.close()
    assert env.closed


@pytest.mark.slow
def test_render_mujoco_headless():
    """MuJoCo images through EGL (MUJOCO_GL=egl, a fresh interpreter): one frame per world, the red
    goal sphere where each world's goal is (frames differ between worlds, the sphere stays while the
    arm moves)."""
    code = textwrap.dedent("""
        import json, numpy as np, torch, warnings
        from warp_sro.fetch.env import FetchReachVec
        env = FetchReachVec(2, "cpu", seed=0, render_mode="rgb_array", width=320, height=240)
        env.reset(seed=5)
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            try:
                a = env.render()
            except RuntimeWarning as e:
                print(json.dumps({"skip": str(e)})); raise SystemExit
        b = env.render()
        for _ in range(3):
            env.step(torch.tensor([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0]]))
        c = env.render()
        def red(f):
            v, u = np.nonzero((f[..., 0] > 150) & (f[..., 1] < 60) & (f[..., 2] < 60))
            return [float(u.mean()), float(v.mean()), int(len(u))]
        print(json.dumps({"shape": list(a[0].shape), "dtype": str(a[0].dtype), "n": len(a),
                          "same": bool(all(np.array_equal(x, y) for x, y in zip(a, b))),
                          "worlds_differ": bool(not np.array_equal(a[0], a[1])),
                          "moved": float(np.abs(a[0].astype(int) - c[0]).mean()),
                          "red": [red(f) for f in a], "red_after": [red(f) for f in c]}))
    """)
    import json
    import os

    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if "skip" in out:
        pytest.skip(f"no EGL renderer: {out['skip']}")
    assert out["shape"] == [240, 320, 3] and out["dtype"] == "uint8" and out["n"] == 2
    assert out["same"] and out["worlds_differ"] and out["moved"] > 0.5
    (u0, v0, n0), (u1, v1, n1) = out["red"]
    assert n0 > 3 and n1 > 3 and np.hypot(u0 - u1, v0 - v1) > 2  # the goals are apart on screen
    np.testing.assert_allclose(np.array(out["red_after"])[:, :2], np.array(out["red"])[:, :2], atol=1.0)
