"""Fetch-Reach throughput. On the same worlds in the same run: our batched env (physics + mocap,
callback, observation/reward/reset kernels; one CUDA graph per env step on GPUs), bare
``mujoco_warp.step`` on exactly the states the env visits, and bare ``mujoco_warp.step`` with the arm
at rest; the solver iterations behind the difference; the PPO iteration time split; and
gymnasium-robotics FetchReach-v4 (one process, CPU, under ``python -O``) as a peer. Compilation is
kept out of the timings (warm-up first).

    python3 tools/bench_fetch.py --device cuda --worlds 1024 8192 32768 --json $OUT/bench_fetch.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
import torch
import warp as wp

from warp_sro.fetch import ppo
from warp_sro.fetch import sf as sfm
from warp_sro.fetch.env import FetchReachVec

GYM_PEER = """
import time, numpy as np, gymnasium as gym, gymnasium_robotics
gym.register_envs(gymnasium_robotics)
env = gym.make("FetchReach-v4"); env.reset(seed=0); rng = np.random.default_rng(0)
for _ in range(50): env.step(rng.uniform(-1, 1, 4))
n = {n}; t = time.perf_counter()
for i in range(n):
    _, _, te, tr, _ = env.step(rng.uniform(-1, 1, 4))
    if te or tr: env.reset()
print(n / (time.perf_counter() - t))
"""


def _sync(env):
    wp.synchronize_device(env.device)
    if env.device.is_cuda:
        torch.cuda.synchronize()


def _graph(env, fn):
    """``fn`` captured once as a CUDA graph (a plain call on the CPU)."""
    if not env.device.is_cuda:
        return fn
    with wp.ScopedDevice(env.device), wp.ScopedCapture() as cap:
        fn()
    return lambda: wp.capture_launch(cap.graph)


def _solver_stats(env, advance, steps=10):
    """Solver iterations of the last substep of each env step, the mean over worlds and the maximum
    (on CUDA the solver loops until every world has converged, so the maximum sets the cost), and
    the mean constraint rows per world."""
    niter, nefc = [], []
    for _ in range(steps):
        advance()
        niter.append(env.d.solver_niter.numpy())
        nefc.append(env.d.nefc.numpy())
    niter = np.stack(niter)
    return {"mean": float(niter.mean()), "max_mean_over_steps": float(niter.max(axis=1).mean())}, float(np.mean(nefc))


def bench_env(n, device, steps):
    """Three measures on the same worlds:
    - ours: ``env.step`` (torch action copy + one graph of mocap, 20 physics steps, callback,
      observe, reset), wall clock;
    - bare, same states: the same env loop split into three graphs (mocap | 20 x mujoco_warp.step |
      callback + observe + reset), the physics graph timed alone by device events (CUDA) or the
      clock (CPU): bare ``mujoco_warp.step`` throughput on exactly the states the env visits;
    - bare, at rest: 20 x mujoco_warp.step with the mocap left where it is (the arm settles, and the
      solver converges in fewer iterations: a lighter workload, reported for comparison).
    """
    env = FetchReachVec(n, device, seed=0)
    dev, cuda = env.action.device, env.device.is_cuda
    g = torch.Generator(device=dev).manual_seed(0)
    acts = [torch.rand((n, 4), generator=g, device=dev) * 2 - 1 for _ in range(8)]
    wacts = [wp.from_torch(a.contiguous()) for a in acts]
    for i in range(3):  # warm-up: eager step (compiles), then the env's graph capture on CUDA
        env.step(acts[i % 8])
    stages = [_graph(env, f) for f in (env._set_mocap, env.physics_step, env._after_physics)]
    bare = _graph(env, env.physics_step)
    for f in stages + [bare]:
        f()
    # Both timed loops start from the reset state and apply the same actions: the same trajectory.
    # (reset() without a seed keeps the captured graph; goals do not affect the physics.)
    env.reset()
    _sync(env)
    t = time.perf_counter()
    for i in range(steps):
        env.step(acts[i % 8])
    _sync(env)
    ours = steps * n / (time.perf_counter() - t)

    env.reset()
    clock = np.zeros(3)
    with wp.ScopedDevice(env.device):
        ev = [[wp.Event(enable_timing=True) for _ in range(4)] for _ in range(steps)] if cuda else None
        for i in range(steps):
            wp.copy(env._action, wacts[i % 8])
            for j, f in enumerate(stages):
                if cuda:
                    wp.record_event(ev[i][j])
                else:
                    t0 = time.perf_counter()
                f()
                if not cuda:
                    clock[j] += time.perf_counter() - t0
            if cuda:
                wp.record_event(ev[i][3])
        _sync(env)
        if cuda:
            clock = np.array([[wp.get_event_elapsed_time(e[j], e[j + 1]) for j in range(3)] for e in ev]).sum(0) / 1e3
    bare_same = steps * n / clock[1]
    env.reset()
    niter_env, nefc_env = _solver_stats(env, lambda: env.step(acts[0]))

    # bare mujoco_warp.step at rest: from the reset state, mocap left at its initial target
    env.reset()
    _sync(env)
    t = time.perf_counter()
    for _ in range(steps):
        bare()
    _sync(env)
    bare_rest = steps * n / (time.perf_counter() - t)
    niter_rest, nefc_rest = _solver_stats(env, bare)
    return env, {"worlds": n, "env_steps_per_s": ours,
                 "bare_env_steps_per_s": bare_same, "bare_physics_steps_per_s": bare_same * env.config.n_substeps,
                 "ratio": ours / bare_same,
                 "split_s_per_step": {"mocap": clock[0] / steps, "physics": clock[1] / steps, "callback_observe_reset": clock[2] / steps},
                 "physics_share_of_split": clock[1] / clock.sum(),
                 "solver_iterations": {"env": niter_env, "at_rest": niter_rest},
                 "constraint_rows": {"env": nefc_env, "at_rest": nefc_rest},
                 "bare_at_rest_env_steps_per_s": bare_rest, "ratio_to_at_rest": ours / bare_rest}


def bench_ppo(env, iterations, rollout):
    dev = env.action.device
    torch.manual_seed(0)
    k = 5
    sf = sfm.SuccessorFeatures().to(dev)
    sf.set_normaliser(torch.randn(256, 10, device=dev) * 0.1 + 1.0)
    reward = ppo.OptionReward(sf, np.random.default_rng(0).normal(size=(k, 10)))
    policy = ppo.OptionPolicy(sf.obs_mean, sf.obs_std, k).to(dev)
    cfg = ppo.PPOConfig(horizon=rollout, rollout=rollout)
    env.set_episode_length(rollout)
    ppo.train_options(env, policy, reward, cfg, 1, seed=0)  # warm-up
    h = ppo.train_options(env, policy, reward, cfg, iterations, seed=1)
    split = {key: v / iterations for key, v in h["timing"].items()}
    return {"worlds": env.nworld, "rollout_steps": rollout, "iterations": iterations,
            "per_iteration_s": split, "iteration_s": sum(split.values()),
            "simulation_fraction": split["simulation"] / sum(split.values())}


def bench_gym(n):
    res = subprocess.run([sys.executable, "-O", "-c", GYM_PEER.format(n=n)], capture_output=True, text=True, timeout=600)
    if res.returncode != 0:
        return {"error": res.stderr[-500:]}
    return {"env_steps_per_s": float(res.stdout.strip().splitlines()[-1]), "how": "FetchReach-v4 under python -O, 1 process, CPU"}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda" if wp.get_cuda_device_count() else "cpu")
    p.add_argument("--worlds", type=int, nargs="+", default=None, help="world counts (GPU default 1024 8192 32768)")
    p.add_argument("--steps", type=int, default=None, help="timed env steps per world count")
    p.add_argument("--ppo-iterations", type=int, default=3)
    p.add_argument("--ppo-rollout", type=int, default=25)
    p.add_argument("--gym-steps", type=int, default=2000)
    p.add_argument("--json", default=None, help="output JSON (default: $OUT/bench_fetch.json or bench_fetch.json)")
    a = p.parse_args(argv)
    wp.config.quiet = True
    gpu = a.device.startswith("cuda")
    worlds = a.worlds or ([1024, 8192, 32768] if gpu else [64, 256])
    steps = a.steps or (200 if gpu else 5)
    rows, env = [], None
    for n in worlds:
        env, row = bench_env(n, a.device, steps)
        rows.append(row)
        print(f"worlds {n}: env {row['env_steps_per_s']:.4g} /s, bare {row['bare_env_steps_per_s']:.4g} /s, "
              f"at rest {row['bare_at_rest_env_steps_per_s']:.4g} /s", file=sys.stderr, flush=True)
    ppo_row = bench_ppo(env, a.ppo_iterations, a.ppo_rollout)
    gym_row = bench_gym(a.gym_steps)
    out = {"device": a.device, "device_name": str(wp.get_device(a.device).name), "env": rows, "ppo": ppo_row,
           "gymnasium_robotics": gym_row, "versions": {"warp": wp.__version__, "torch": torch.__version__}}
    path = a.json or os.path.join(os.environ.get("OUT", "."), "bench_fetch.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
    print(f"\nFetch-Reach env steps/s on {a.device} ({out['device_name']}); JSON: {path}")
    print("bare = 20 x mujoco_warp.step on the states the env visits; at rest = with the mocap left in place;\n"
          "max iters = solver iterations of the slowest world, last substep, mean over 10 env steps")
    print(f"{'worlds':>8} {'ours':>11} {'bare':>11} {'ours/bare':>9} {'at rest':>11} {'ours/rest':>9} {'max iters env/rest':>19}")
    for r in rows:
        it = r["solver_iterations"]
        print(f"{r['worlds']:>8} {r['env_steps_per_s']:>11.4g} {r['bare_env_steps_per_s']:>11.4g} {r['ratio']:>9.1%} "
              f"{r['bare_at_rest_env_steps_per_s']:>11.4g} {r['ratio_to_at_rest']:>9.1%} {it['env']['max_mean_over_steps']:>7.1f}/{it['at_rest']['max_mean_over_steps']:<7.1f}")
    s = ppo_row["per_iteration_s"]
    print(f"PPO iteration ({ppo_row['worlds']} worlds x {ppo_row['rollout_steps']} steps): {ppo_row['iteration_s']:.3f} s = "
          f"simulation {s['simulation']:.3f} + networks {s['networks']:.3f} + host copies {s['host']:.4f}")
    g = gym_row.get("env_steps_per_s")
    print(f"gymnasium-robotics FetchReach-v4 (1 process, CPU, python -O): {g:.4g} steps/s" if g else f"gym peer failed: {gym_row}")


if __name__ == "__main__":
    main()
