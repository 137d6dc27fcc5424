"""Scale benchmarks: the paper's protocol with --workers N beside one worker, and the overhead
of a sweep against the same jobs run directly. Prints a table and writes bench_scale.json.

    python tools/bench_scale.py workers [--protocol full|reduced] [--workers 2] [--device cpu]
    python tools/bench_scale.py sweep [--trials 8] [--workers 2]

workers: `warp-sro reproduce` (compiled kernels cached first by a tiny run) once with one worker
and once with N, same seed, in one run of this tool; the curves must be byte-identical (CPU).
sweep: 8 trials of an evaluate job of about 10 s (JOB), (a) as a `warp-sro sweep` on a local Ray with
N CPUs, (b) as the same 8 `warp-sro evaluate` commands run N at a time by `xargs -P N` (the
baseline; not part of the project); overhead = (a) / (b) - 1.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROTOCOL = {"full": [], "reduced": ["--seeds", "2", "--pairs", "100", "--steps-scale", "0.1"]}
CLI = [sys.executable, "-m", "warp_sro.cli"]


def _run(args, cwd) -> float:
    t = time.perf_counter()
    subprocess.run(CLI + args, cwd=cwd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


def bench_workers(a, tmp: Path) -> dict:
    base = ["reproduce", *PROTOCOL[a.protocol], "--device", a.device, "--no-rrd", "--quiet"]
    # Compile every kernel the run uses (all four grids' K) outside the timings.
    _run(["reproduce", "--seeds", "1", "--pairs", "4", "--evals", "2", "--steps-scale", "0.001", "--device",
          a.device, "--sr.updates", "10000", "--options.steps", "10000", "--no-rrd", "--quiet", "--out",
          str(tmp / "warm")], tmp)
    rows = {}
    for n in (1, a.workers):
        out = tmp / f"w{n}"
        rows[n] = {"seconds": _run(base + ["--workers", str(n), "--out", str(out)], tmp)}
        print(f"workers {n}: {rows[n]['seconds']:.1f} s", flush=True)
    same = all((tmp / "w1" / g / "curves.csv").read_bytes() == (tmp / f"w{a.workers}" / g / "curves.csv").read_bytes()
               for g in ("grid-1", "grid-2", "grid-3", "grid-4"))
    grids = {}
    for n in rows:
        for g in ("grid-1", "grid-2", "grid-3", "grid-4"):
            s = json.loads((tmp / f"w{n}" / g / "summary.json").read_text())
            grids.setdefault(g, {})[n] = {"training": s["seconds"]["training"], "discovery": s["seconds"]["discovery"]}
    return {"protocol": a.protocol, "device": a.device, "runs": rows, "speedup": rows[1]["seconds"] /
            rows[a.workers]["seconds"], "curves_identical": same, "grids": grids}


JOB = {"env": "grid-2", "pairs": 100, "seeds": 2, "steps": 400000, "evals": 20, "methods": ["q", "sr-nu", "sr-ae"],
       "sr": {"updates": 400000}, "options": {"steps": 200000}}  # the sweep benchmark's job: about 10 s


def _flags(cfg: dict, prefix: str = "") -> list[str]:
    """A config as evaluate's flags (nested tables as dotted names, lists comma-joined)."""
    out = []
    for k, v in cfg.items():
        if isinstance(v, dict):
            out += _flags(v, f"{prefix}{k}.")
        else:
            out += [f"--{prefix}{k}", ",".join(map(str, v)) if isinstance(v, list) else str(v)]
    return out


def bench_sweep(a, tmp: Path) -> dict:
    job = ["evaluate", *_flags(JOB), "--quiet", "--no-rrd"]
    seeds = list(range(a.trials))
    _run(job + ["--out", str(tmp / "warm"), "--steps", "100"], tmp)  # compile outside the timings
    cmds = "\n".join(" ".join(CLI + job + ["--seed", str(s), "--out", str(tmp / "direct" / str(s))]) for s in seeds)
    t = time.perf_counter()
    subprocess.run(["xargs", "-P", str(a.workers), "-I", "{}", "sh", "-c", "{}"], input=cmds, text=True, check=True,
                   cwd=tmp, stdout=subprocess.DEVNULL)
    direct = time.perf_counter() - t
    spec = tmp / "spec.yaml"  # YAML reads JSON: the same settings as the direct commands
    spec.write_text(json.dumps({"job": "evaluate", "config": JOB, "grid": {"seed": seeds}}))
    t = time.perf_counter()
    subprocess.run(CLI + ["sweep", str(spec), "--out", str(tmp / "sweep"), "--cpus", str(a.workers), "--quiet",
                          "--no-rrd"], cwd=tmp, check=True, stdout=subprocess.DEVNULL)
    swept = time.perf_counter() - t
    per_trial = [json.loads((tmp / "direct" / str(s) / "summary.json").read_text())["seconds"] for s in seeds]
    same = all((tmp / "direct" / str(s) / "curves.csv").read_bytes() ==
               (tmp / "sweep" / "trials" / f"seed={s}" / "curves.csv").read_bytes() for s in seeds)
    return {"trials": a.trials, "workers": a.workers, "direct_seconds": direct, "sweep_seconds": swept,
            "overhead": swept / direct - 1, "trial_work_seconds": per_trial, "curves_identical": same}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=("workers", "sweep"))
    p.add_argument("--protocol", choices=tuple(PROTOCOL), default="full")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default="runs/bench")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.resolve()) as tmp:
        res = bench_workers(a, Path(tmp)) if a.what == "workers" else bench_sweep(a, Path(tmp))
    res["cpus"] = os.cpu_count()
    path = out / f"bench_scale_{a.what}.json"
    path.write_text(json.dumps(res, indent=2) + "\n")
    if a.what == "workers":
        print(f"| protocol | device | 1 worker | {a.workers} workers | speed-up | curves identical |")
        print("|---|---|---|---|---|---|")
        print(f"| {a.protocol} | {a.device} | {res['runs'][1]['seconds']:.1f} s | "
              f"{res['runs'][a.workers]['seconds']:.1f} s | {res['speedup']:.2f}x | {res['curves_identical']} |")
    else:
        print("| trials | workers | jobs run directly (xargs -P) | as a sweep on Ray | overhead | curves identical |")
        print("|---|---|---|---|---|---|")
        print(f"| {a.trials} | {a.workers} | {res['direct_seconds']:.1f} s | {res['sweep_seconds']:.1f} s | "
              f"{100 * res['overhead']:+.1f}% | {res['curves_identical']} |")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
