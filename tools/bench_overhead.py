"""The job's own cost beside its kernels, on this machine: ``warp-sro reproduce`` at the full
protocol's sizes (four grids x six methods x 5 seeds x 500 pairs = 60,000 learners, 100
evaluations, the paper's k) with the work of the kernels cut short (a step per evaluation block, an
evaluation horizon of 1, short SR and option learning), run under ``tools/timeline.py``, which
times every launch. On the CPU a launch returns when its kernel is done, so the process's wall
time less the main thread's time inside launches is what the job costs around its kernels: imports,
option discovery's host work, the evaluator's set-up, checkpoints, logs, results, figures and the
exit. That cost does not shrink on a GPU, where the kernels are 50-100x faster; it is the gap
between ``tools/bench.py --protocol full`` (kernels in memory) and the job on the H100.

The baseline (``--baseline REF``, default the commit the H100 profile of 2026-12-23 was taken at)
is checked out into a temporary git worktree and timed in the same run, with the same command,
after the same warm-up (kernels compiled and cached first), so the table compares like with like.

    python tools/bench_overhead.py [--baseline 0167907] [--repeat 1] [--out runs/bench_overhead]

Prints a table (stage, seconds, for the baseline and this tree) and writes bench_overhead.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMELINE = ROOT / "tools" / "timeline.py"
BASELINE = "0167907"  # main when the H100 profile of ../shared/data/h100-2026-12-23 was taken
# The full protocol's sizes (every array the job writes or reads is full-size), the kernels' work cut short.
SIZES = ["--pairs", "500", "--seeds", "5", "--evals", "100"]
SHORT = ["--steps-scale", "0.000001", "--eval-horizon", "1", "--sr.updates", "20000", "--options.steps", "20000"]
# --small (the tools' test): the same stages on grid-1 and grid-2 at a few learners.
SMALL_SIZES = ["--grids", "grid-1,grid-2", "--pairs", "4", "--seeds", "2", "--evals", "4", "--methods", "q,sr"]
WARM = ["--pairs", "2", "--seeds", "1", "--evals", "2", "--steps-scale", "0.000001", "--sr.updates", "1000",
        "--options.steps", "1000"]
COMMON = ["reproduce", "--device", "cpu", "--no-rrd", "--quiet", "--force"]

# Rows of the table: a probe of tools/timeline.py and its label; a row's time is its spans' own time
# on the main thread (less the kernels in them and less the rows nested in them).
ROWS = [
    ("evaluate.Run.discovery", "option discovery (host work)"),
    ("discovery.exact_options", "  exact options (value iteration)"),
    ("discovery.option_quality", "  option quality against them"),
    ("evaluate.Evaluator.__init__", "evaluator set-up"),
    ("evaluate.Run.start_figures", "Figure 4b (visits, figure)"),
    ("evaluator.Together.run", "training loop (host work)"),
    ("checkpoint.Checkpointer.save", "  checkpoints (main thread)"),
    ("checkpoint.Checkpointer.wait", "  checkpoints (main thread)"),
    ("evaluate.Run.end", "  a grid's outputs (summary, returns, figures, logs)"),
    ("jobs.launch", "the rest of the job (folders, report, figure 4c, figures' wait)"),
]


def own_times(spans: list[dict]) -> dict[str, float]:
    """Each row's exclusive host time on the main thread: its spans' seconds less their kernels,
    less the spans of other rows nested in them."""
    probes = {p for p, _ in ROWS}
    main = [s for s in spans if s["thread"] == "MainThread" and s["name"] in probes]
    for s in main:
        s["end"] = s["start"] + s["seconds"]
    out: dict[str, float] = {}
    for s in main:
        inner = [c for c in main if c is not s and c["start"] >= s["start"] and c["end"] <= s["end"]
                 and c["depth"] > s["depth"]]
        direct = [c for c in inner if not any(o is not c and o["start"] <= c["start"] and c["end"] <= o["end"]
                                              and s["depth"] < o["depth"] < c["depth"] for o in inner)]
        own = s["seconds"] - s["kernels"] - sum(c["seconds"] - c["kernels"] for c in direct)
        label = dict(ROWS)[s["name"]]
        out[label] = out.get(label, 0.0) + own
    return out


def run_once(tree: Path, args: list[str], out: Path, lenient: bool) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, str(TIMELINE), "--out", str(out)] + (["--lenient"] if lenient else []) + ["--", *args]
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed in {tree} (rc {r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    tl = json.loads((out / "timeline.json").read_text())
    kernels = tl["kernel_seconds"].get("MainThread", 0.0)
    job = next(s for s in tl["spans"] if s["name"].startswith("warp-sro "))
    rows = {"start-up (interpreter, imports)": job["start"], **own_times(tl["spans"]),
            "exit (after the command)": wall - tl["end"]}
    background = {k: v for k, v in tl["kernel_seconds"].items() if k != "MainThread"}
    writes = sum(s["seconds"] for s in tl["spans"] if s["thread"] != "MainThread" and s["name"].startswith("files."))
    return {"wall": wall, "kernels_main_thread": kernels, "own_cost": wall - kernels, "rows": rows,
            "kernels_other_threads": background, "background_file_writes": writes}


def measure(tree: Path, out: Path, repeat: int, lenient: bool, sizes: list[str]) -> dict:
    run_once(tree, [*COMMON, *WARM, "--out", str(out / "warm")], out / "warm_tl", lenient)  # compile, cache
    runs = [run_once(tree, [*COMMON, *sizes, *SHORT, "--out", str(out / f"run{i}")], out / f"tl{i}", lenient)
            for i in range(repeat)]
    best = min(runs, key=lambda r: r["own_cost"])
    return {**best, "own_cost_runs": [r["own_cost"] for r in runs],
            "own_cost_median": statistics.median(r["own_cost"] for r in runs)}


def worktree(ref: str, where: Path) -> Path:
    tree = where / "baseline"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--force", str(tree), ref],
                   check=True, capture_output=True, text=True)
    (tree / "warp_sro" / "kernels").symlink_to("../kernels")  # the package maps warp_sro.kernels to kernels/
    return tree


def table(results: dict) -> str:
    names = list(results)
    labels: list[str] = []
    for r in results.values():
        labels += [k for k in r["rows"] if k not in labels]
    w = max(len(s) for s in labels + ["the job's own cost (wall - kernels)"]) + 2
    lines = [f"{'stage (seconds)':<{w}}" + "".join(f"{n:>12}" for n in names)]
    for k in labels:
        lines.append(f"{k:<{w}}" + "".join(f"{results[n]['rows'].get(k, 0.0):12.2f}" for n in names))
    for key, label in (("own_cost", "the job's own cost (wall - kernels)"), ("kernels_main_thread", "kernels (main thread)"),
                       ("wall", "process wall time"), ("background_file_writes", "file writes off the main thread")):
        lines.append(f"{label:<{w}}" + "".join(f"{results[n][key]:12.2f}" for n in names))
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", default=BASELINE, help="git ref timed beside this tree ('none': this tree only)")
    p.add_argument("--repeat", type=int, default=1, help="timed runs per tree (the best is shown)")
    p.add_argument("--out", default="runs/bench_overhead")
    p.add_argument("--small", action="store_true", help="two small grids, a few learners (a smoke run)")
    a = p.parse_args()
    sizes = SMALL_SIZES if a.small else SIZES
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench_overhead") as tmp:
        tmp = Path(tmp)
        try:
            if a.baseline != "none":
                results[a.baseline] = measure(worktree(a.baseline, tmp), tmp / "b", a.repeat, True, sizes)
            results["this tree"] = measure(ROOT, tmp / "t", a.repeat, False, sizes)
        finally:
            if a.baseline != "none":
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tmp / "baseline")],
                               capture_output=True)
    print(f"warp-sro reproduce at {'small' if a.small else 'the full protocol'}'s sizes ({' '.join(sizes)}), kernels cut short "
          f"({' '.join(SHORT)}), device cpu, {os.cpu_count()} cores")
    print(table(results))
    if len(results) == 2:
        b, t = (r["own_cost"] for r in results.values())
        print(f"the job's own cost: {b:.2f} s -> {t:.2f} s ({b / max(t, 1e-9):.1f}x less)")
    (out / "bench_overhead.json").write_text(json.dumps({"command": [*COMMON, *sizes, *SHORT], "results": results},
                                                        indent=1) + "\n")
    print(f"wrote {out / 'bench_overhead.json'}")


if __name__ == "__main__":
    main()
