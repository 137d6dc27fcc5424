"""Scale benchmarks: the paper's protocol with --workers N beside one worker, and the overhead
of a sweep against the same jobs run directly. Prints a table and writes bench_scale_WHAT.json.

    python tools/bench_scale.py workers [--protocol full|reduced] [--workers 2] [--device cpu]
    python tools/bench_scale.py sweep [--trials 8] [--workers 2]
    python tools/bench_scale.py together [--protocol full] [--device cuda]

workers: `warp-sro reproduce` (compiled kernels cached first by a tiny run) once with one worker
and once with N, same seed, in one run of this tool; the curves must be byte-identical (CPU).
sweep: 8 trials of an evaluate job of about 10 s (JOB), (a) as a `warp-sro sweep` on a local Ray with
N CPUs, (b) as the same 8 `warp-sro evaluate` commands run N at a time by `xargs -P N` (the
baseline; not part of the project), (c) as the same sweep joining a Ray already running here
(`ray start --head`, outside the timing; `--address auto`); overhead = (a) / (b) - 1 and (c) / (b) - 1.
together: `warp-sro reproduce` with its grids training together (a CUDA stream each on a GPU)
beside the same grids run one after another (`reproduce --grids G`, one process each, so the
sequential wall includes a process start per grid; the job-internal seconds are given too).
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

PROTOCOL = {"full": [], "reduced": ["--seeds", "2", "--pairs", "100", "--steps-scale", "0.1"],
            # a smoke run (the tools' test): a few learners, short discovery
            "tiny": ["--seeds", "1", "--pairs", "4", "--steps-scale", "0.001", "--evals", "2", "--methods", "q,sr",
                     "--sr.updates", "20000", "--options.steps", "20000"]}
CLI = [sys.executable, "-m", "warp_sro.cli"]


def _run(args, cwd) -> float:
    t = time.perf_counter()
    subprocess.run(CLI + args, cwd=cwd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


GRIDS = ("grid-1", "grid-2", "grid-3", "grid-4")


def _warm(a, tmp: Path) -> list[str]:
    """Compile every kernel the run uses (all four grids' K) outside the timings; returns the
    timed runs' reproduce command (the protocol on the device, no recording)."""
    _run(["reproduce", "--seeds", "1", "--pairs", "4", "--evals", "2", "--steps-scale", "0.001", "--device",
          a.device, "--sr.updates", "10000", "--options.steps", "10000", "--no-rrd", "--quiet", "--out",
          str(tmp / "warm")], tmp)
    return ["reproduce", *PROTOCOL[a.protocol], "--device", a.device, "--no-rrd", "--quiet"]


def _job_seconds(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())["seconds"]  # discovery, visitation, training


def bench_workers(a, tmp: Path) -> dict:
    base = _warm(a, tmp)
    rows = {}
    for n in (1, a.workers):
        out = tmp / f"w{n}"
        rows[n] = {"seconds": _run(base + ["--workers", str(n), "--out", str(out)], tmp)}
        print(f"workers {n}: {rows[n]['seconds']:.1f} s", flush=True)
    same = all((tmp / "w1" / g / "curves.csv").read_bytes() == (tmp / f"w{a.workers}" / g / "curves.csv").read_bytes()
               for g in GRIDS)
    grids = {g: {n: _job_seconds(tmp / f"w{n}" / g) for n in rows} for g in GRIDS}
    return {"protocol": a.protocol, "device": a.device, "runs": rows, "speedup": rows[1]["seconds"] /
            rows[a.workers]["seconds"], "curves_identical": same, "grids": grids}


def bench_together(a, tmp: Path) -> dict:
    base = _warm(a, tmp)
    together = _run(base + ["--out", str(tmp / "together")], tmp)
    print(f"grids together: {together:.1f} s", flush=True)
    alone = {g: _run(base + ["--grids", g, "--out", str(tmp / "alone" / g)], tmp) for g in GRIDS}
    print(f"one after another: {sum(alone.values()):.1f} s ({', '.join(f'{v:.1f}' for v in alone.values())})")
    return {"protocol": a.protocol, "device": a.device, "together_seconds": together,
            "sequential_seconds": sum(alone.values()), "sequential_per_grid_wall": alone,
            "together_grids": {g: _job_seconds(tmp / "together" / g) for g in GRIDS},
            "alone_grids": {g: _job_seconds(tmp / "alone" / g / g) for g in GRIDS},
            "speedup": sum(alone.values()) / together}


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
    # (c) the same sweep on a Ray already running on this machine (`ray start --head`, outside the
    # timing; what `--address auto` joins on a cluster): the sweep without Ray's own start and stop.
    ray = [str(Path(sys.executable).with_name("ray"))]
    subprocess.run(ray + ["start", "--head", "--num-cpus", str(a.workers), "--include-dashboard=false",
                          "--disable-usage-stats"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t = time.perf_counter()
        subprocess.run(CLI + ["sweep", str(spec), "--out", str(tmp / "joined"), "--address", "auto", "--quiet",
                              "--no-rrd"], cwd=tmp, check=True, stdout=subprocess.DEVNULL)
        joined = time.perf_counter() - t
    finally:
        subprocess.run(ray + ["stop"], check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    per_trial = [json.loads((tmp / "direct" / str(s) / "summary.json").read_text())["seconds"] for s in seeds]
    same = all((tmp / "direct" / str(s) / "curves.csv").read_bytes() ==
               (tmp / sw / "trials" / f"seed={s}" / "curves.csv").read_bytes() for s in seeds for sw in ("sweep", "joined"))
    return {"trials": a.trials, "workers": a.workers, "direct_seconds": direct, "sweep_seconds": swept,
            "overhead": swept / direct - 1, "joined_sweep_seconds": joined, "joined_overhead": joined / direct - 1,
            "trial_work_seconds": per_trial, "curves_identical": same}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=("workers", "sweep", "together"))
    p.add_argument("--protocol", choices=tuple(PROTOCOL), default="full")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default="runs/bench")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.resolve()) as tmp:
        res = {"workers": bench_workers, "sweep": bench_sweep, "together": bench_together}[a.what](a, Path(tmp))
    res["cpus"] = os.cpu_count()
    path = out / f"bench_scale_{a.what}.json"
    path.write_text(json.dumps(res, indent=2) + "\n")
    if a.what == "workers":
        print(f"| protocol | device | 1 worker | {a.workers} workers | speed-up | curves identical |")
        print("|---|---|---|---|---|---|")
        print(f"| {a.protocol} | {a.device} | {res['runs'][1]['seconds']:.1f} s | "
              f"{res['runs'][a.workers]['seconds']:.1f} s | {res['speedup']:.2f}x | {res['curves_identical']} |")
    elif a.what == "together":
        print("| protocol | device | grids one after another | grids together | speed-up |")
        print("|---|---|---|---|---|")
        print(f"| {a.protocol} | {a.device} | {res['sequential_seconds']:.1f} s | {res['together_seconds']:.1f} s | "
              f"{res['speedup']:.2f}x |")
    else:
        print("| trials | workers | jobs run directly (xargs -P) | sweep, Ray started by it | overhead | "
              "sweep, Ray already running (--address auto) | overhead | curves identical |")
        print("|---|---|---|---|---|---|---|---|")
        print(f"| {a.trials} | {a.workers} | {res['direct_seconds']:.1f} s | {res['sweep_seconds']:.1f} s | "
              f"{100 * res['overhead']:+.1f}% | {res['joined_sweep_seconds']:.1f} s | {100 * res['joined_overhead']:+.1f}% | "
              f"{res['curves_identical']} |")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
