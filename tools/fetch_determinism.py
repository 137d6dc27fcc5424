"""Does batched Fetch-Reach give the same observations for the same seed and actions? For each
setting of ``FetchConfig.deterministic`` (mujoco_warp's ``opt.deterministic``), rolls out
``--steps`` steps of fixed random actions after ``reset(seed=1)`` three times: twice in one env
(state left behind by the first rollout would show in the second) and once in a fresh env, and
prints the largest difference of the observations and whether they are bit for bit equal.

    python tools/fetch_determinism.py --device cuda [--worlds 64] [--steps 20] [--out runs/fetch_determinism]

On the CPU Warp runs kernels in order, so every rollout is equal; on a GPU, mujoco_warp's float
atomics and contact order vary between runs unless ``deterministic`` is on. Writes
fetch_determinism.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def rollout(env, actions) -> np.ndarray:
    obs, _ = env.reset(seed=1)
    seen = [np.concatenate([obs[k].cpu().numpy() for k in ("observation", "achieved_goal", "desired_goal")], axis=1)]
    for a in actions:
        obs, *_ = env.step(a)
        seen.append(np.concatenate([obs[k].cpu().numpy() for k in ("observation", "achieved_goal", "desired_goal")],
                                   axis=1))
    return np.stack(seen)


def compare(a: np.ndarray, b: np.ndarray) -> dict:
    return {"equal": bool(np.array_equal(a, b)), "max_abs_difference": float(np.abs(a - b).max()),
            "first_step_differing": next((i for i in range(len(a)) if not np.array_equal(a[i], b[i])), None)}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--worlds", type=int, default=64)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--out", default="runs/fetch_determinism")
    a = p.parse_args()
    import torch

    from warp_sro.fetch.env import FetchReachVec
    from warp_sro.fetch.model import FetchConfig

    rng = np.random.default_rng(0)
    actions = [torch.as_tensor(rng.uniform(-1, 1, (a.worlds, 4)), dtype=torch.float32) for _ in range(a.steps)]
    table = {}
    for det in (False, True):
        t = time.perf_counter()
        env = FetchReachVec(a.worlds, a.device, config=FetchConfig(deterministic=det), seed=0)
        first, again = rollout(env, actions), rollout(env, actions)
        fresh = rollout(FetchReachVec(a.worlds, a.device, config=FetchConfig(deterministic=det), seed=0), actions)
        table[f"deterministic={det}"] = {"option_present": env.deterministic or not env.device.is_cuda,
                                         "same env": compare(first, again), "fresh env": compare(first, fresh),
                                         "seconds": time.perf_counter() - t}
    print(f"Fetch-Reach on {a.device}: {a.worlds} worlds, {a.steps} steps after reset(seed=1), fixed actions")
    print(f"{'setting':<22} {'rollout':<10} {'equal':>6} {'max |diff|':>12} {'first step':>11}")
    for name, r in table.items():
        for which in ("same env", "fresh env"):
            c = r[which]
            print(f"{name:<22} {which:<10} {str(c['equal']):>6} {c['max_abs_difference']:12.3g} "
                  f"{str(c['first_step_differing']):>11}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fetch_determinism.json").write_text(json.dumps({"device": a.device, "worlds": a.worlds, "steps": a.steps,
                                                            "results": table}, indent=1) + "\n")
    print(f"wrote {out / 'fetch_determinism.json'}")


if __name__ == "__main__":
    main()
