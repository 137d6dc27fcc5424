"""Steps per second of the batched gymnasium grid world (warp_sro.envs.GridWorldVectorEnv), timed in
one run on each device: the raw step-kernel launch, the zero-copy API (copy=False, Warp arrays in and
out), gymnasium's VectorEnv API (NumPy actions in, fresh NumPy arrays out), the same under
RecordEpisodeStatistics, the options wrapper (4 Successor Options, exact), SB3's VecEnv adapter
(``warp_sro.envs.sb3``) and SB3 PPO's training steps/s on it beside PPO on SB3's DummyVecEnv of the
single env (with the sb3 extra), and beside them gymnax's
FourRooms (JAX, vmapped and jitted: one call a step, and lax.scan over a block of steps) on the CPU
when gymnax imports. Every path is warmed up (compiled) before it is timed.

    python tools/bench_env.py                    # 4,096 worlds, every device
    python tools/bench_env.py --worlds 256 --devices cpu --min-time 0.3

Prints a table and writes bench_env.json (--out DIR, or $OUT when set).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warp_sro.base import device as _device  # noqa: E402
from warp_sro.envs import ENV_ID, GridWorldVectorEnv, VectorOptionsWrapper, successor_options  # noqa: E402

try:  # the sb3 extra: SB3's VecEnv adapter and PPO beside the raw kernel
    from warp_sro.envs import sb3  # noqa: E402
except ImportError:
    sb3 = None

NACTIONS = 64  # distinct random action arrays, cycled (drawing them is not part of the env's time)


def rate(fn, steps_per_call, min_time, sync=None):
    """Steps per second of fn, called until min_time has passed (after one untimed warm-up call)."""
    fn()
    if sync:
        sync()
    reps, t0 = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        if time.perf_counter() - t0 > min_time:
            if sync:
                sync()
            return reps * steps_per_call / (time.perf_counter() - t0)


def bench_device(name, n, map_name, min_time):
    dev = _device.get(name)
    sync = lambda: wp.synchronize_device(dev)
    rng = np.random.default_rng(0)
    actions = [rng.integers(0, 5, n) for _ in range(NACTIONS)]
    rows = []

    # the raw kernel: the env's step launch recorded once and replayed, the actions already on the device
    raw = GridWorldVectorEnv(num_envs=n, map=map_name, device=dev, copy=False)
    raw.reset(seed=0)
    wp.copy(raw.choice, wp.array(actions[0], dtype=wp.int64, device=dev))
    rows.append(("raw step kernel (recorded launch)", rate(raw.launch, n, min_time, sync)))

    zero = GridWorldVectorEnv(num_envs=n, map=map_name, device=dev, copy=False)
    zero.reset(seed=0)
    wp_actions = [wp.array(a, dtype=wp.int64, device=dev) for a in actions]
    it = iter(range(10**12))
    rows.append(("zero-copy API (copy=False, Warp in/out)",
                 rate(lambda: zero.step(wp_actions[next(it) % NACTIONS]), n, min_time, sync)))

    envs = gym.make_vec(ENV_ID, num_envs=n, map=map_name, device=name)
    envs.reset(seed=0)
    it = iter(range(10**12))
    rows.append(("gymnasium VectorEnv API (NumPy in/out)",
                 rate(lambda: envs.step(actions[next(it) % NACTIONS]), n, min_time)))

    stats = gym.wrappers.vector.RecordEpisodeStatistics(gym.make_vec(ENV_ID, num_envs=n, map=map_name, device=name))
    stats.reset(seed=0)
    it = iter(range(10**12))
    rows.append(("  + RecordEpisodeStatistics", rate(lambda: stats.step(actions[next(it) % NACTIONS]), n, min_time)))

    opts = successor_options(map_name, k=4, seed=0, sr="exact")
    wrapped = VectorOptionsWrapper(gym.make_vec(ENV_ID, num_envs=n, map=map_name, device=name), opts)
    wrapped.reset(seed=0)
    choices = [rng.integers(0, 9, n) for _ in range(NACTIONS)]
    it = iter(range(10**12))
    prim = []

    def option_step():
        prim.append(int(wrapped.step(choices[next(it) % NACTIONS])[4]["option_steps"].sum()))

    decisions = rate(option_step, n, min_time)
    rows.append(("options wrapper, 5 actions + 4 options (decisions)", decisions))
    rows.append(("  the same in primitive steps", decisions * np.mean(prim) / n))

    if sb3 is not None:  # SB3's VecEnv over the same batch (warp_sro.envs.sb3)
        venv = sb3.make_sb3(ENV_ID, n, map=map_name, device=name, max_episode_steps=1000)
        venv.reset()
        it = iter(range(10**12))
        rows.append(("SB3 VecEnv adapter (warp_sro.envs.sb3), random actions",
                     rate(lambda: venv.step(actions[next(it) % NACTIONS]), n, min_time)))
    return [{"device": name, "what": w, "worlds": n, "steps_per_s": r} for w, r in rows]


def bench_ppo(n, map_name, steps, device="cpu"):
    """SB3 PPO's training steps/s (env steps over wall time of ``learn``) on the adapter and, as the
    baseline, on SB3's DummyVecEnv of gymnasium single envs (SB3 refuses gymnasium's SyncVectorEnv,
    so its own equivalent, one env.step per world in a Python loop, stands in for it)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    rows = []
    kw = dict(map=map_name, obs="onehot", max_episode_steps=200)
    for what, make in (("SB3 PPO on the adapter (one launch a step)",
                        lambda: sb3.make_sb3(ENV_ID, n, device=device, **kw)),
                       ("SB3 PPO on DummyVecEnv of the single env (baseline)",
                        lambda: make_vec_env(ENV_ID, n_envs=n, env_kwargs=kw))):
        venv = make()
        model = PPO("MlpPolicy", venv, n_steps=max(2048 // n, 8), batch_size=256, seed=0, verbose=0, device="cpu")
        model.learn(n * model.n_steps)  # warm-up: the first rollout and update
        t0 = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        rows.append({"device": device, "what": what, "worlds": n, "steps_per_s": steps / (time.perf_counter() - t0)})
    return rows


def bench_gymnax(n, min_time, scan_steps=100):
    """gymnax FourRooms-misc (13 x 13, four rooms) on JAX's CPU backend: jit(vmap(step)) with SAME_STEP
    auto-reset, one call per step (a Python loop, like a gymnasium loop) and lax.scan of scan_steps."""
    try:
        os.environ.setdefault("JAX_PLATFORMS", "cpu")
        import gymnax
        import jax
    except Exception as err:  # gymnax or jax missing or broken
        print(f"gymnax skipped: {type(err).__name__}: {err} (pip install gymnax to compare)")
        return []
    env, params = gymnax.make("FourRooms-misc")
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    _, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    acts = [jax.numpy.asarray(a) for a in np.random.default_rng(0).integers(0, 4, (NACTIONS, n))]
    box = {"state": state, "keys": keys, "i": 0}

    def one():
        box["i"] += 1
        box["keys"] = jax.random.split(box["keys"][0], n)
        _, box["state"], r, _, _, _ = step(box["keys"], box["state"], acts[box["i"] % NACTIONS], params)
        r.block_until_ready()

    def rollout(carry, a):
        keys, state = carry
        keys = jax.vmap(lambda k: jax.random.split(k)[0])(keys)
        _, state, r, _, _, _ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(keys, state, a, params)
        return (keys, state), r

    scan = jax.jit(lambda c, a: jax.lax.scan(rollout, c, a))
    block = jax.numpy.asarray(np.random.default_rng(1).integers(0, 4, (scan_steps, n)))

    def many():
        c, r = scan((box["keys"], box["state"]), block)
        box["keys"], box["state"] = c
        r.block_until_ready()

    return [{"device": "cpu", "what": "gymnax FourRooms, jit(vmap(step)) a call", "worlds": n,
             "steps_per_s": rate(one, n, min_time)},
            {"device": "cpu", "what": f"gymnax FourRooms, lax.scan of {scan_steps} steps", "worlds": n,
             "steps_per_s": rate(many, n * scan_steps, min_time)}]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, default=4096)
    p.add_argument("--map", default="grid-1")
    p.add_argument("--devices", nargs="*", default=None, help="default: every available device")
    p.add_argument("--min-time", type=float, default=1.0, help="seconds each measurement runs")
    p.add_argument("--no-gymnax", action="store_true")
    p.add_argument("--ppo-steps", type=int, default=50_000, help="SB3 PPO's timed training steps (0: none)")
    p.add_argument("--ppo-worlds", type=int, default=16, help="worlds of the PPO comparison")
    p.add_argument("--out", default=os.environ.get("OUT", "runs/bench"), help="folder for bench_env.json")
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    devices = args.devices or _device.available()
    rows = [r for name in devices for r in bench_device(name, args.worlds, args.map, args.min_time)]
    if not args.no_gymnax:
        rows += bench_gymnax(args.worlds, args.min_time)
    if sb3 is not None and args.ppo_steps:
        rows += bench_ppo(args.ppo_worlds, args.map, args.ppo_steps)
    raw = {r["device"]: r["steps_per_s"] for r in rows if r["what"].startswith("raw")}
    for r in rows:
        r["of_raw"] = r["steps_per_s"] / raw[r["device"]] if r["device"] in raw else None
    result = {"machine": {"platform": platform.platform(), "processor": platform.processor(),
                          "cpu_count": os.cpu_count()},
              "devices": {name: _device.get(name).name if hasattr(_device.get(name), "name") else name
                          for name in devices},
              "map": args.map, "worlds": args.worlds, "rows": rows}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_env.json").write_text(json.dumps(result, indent=2))
    print(f"\n{args.map}, {args.worlds:,} worlds; {os.cpu_count()} CPU cores")
    print(f"{'device':<8} {'path':<52} {'steps/s':>12} {'of raw':>7}")
    for r in rows:
        share = f"{100 * r['of_raw']:.0f}%" if r["of_raw"] is not None else ""
        print(f"{r['device']:<8} {r['what']:<52} {r['steps_per_s']:>12.3g} {share:>7}")
    print(f"wrote {out / 'bench_env.json'}")


if __name__ == "__main__":
    main()
