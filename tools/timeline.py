"""Where a job's wall time goes: runs one ``warp-sro`` command in this process with timers around
the stages of a run (start-up, validation, discovery and its parts, the evaluator, Figure 4b's
exploration, training, outputs, the figures' wait) and prints them as a timeline, seconds since
the process started. Writes timeline.json beside. No profiler: the timers cost microseconds, so
the times are the job's own (unlike cProfile's, which slow Python-heavy stages several times).

    python tools/timeline.py [--out runs/timeline] -- reproduce --device cuda --no-rrd --quiet --force

Spans are host time: a stage that launches GPU work and does not wait for it looks short, and
the next stage that waits for the device carries the rest.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import json
import os
import sys
import threading
import time
from pathlib import Path

# module:attribute (a function, or Class.method) wrapped where it is looked up at call time
PROBES = [
    "warp_sro.jobs:launch",
    "warp_sro.jobs.reproduce:prepare", "warp_sro.jobs.evaluate:prepare",
    "warp_sro.jobs.evaluate:Run.begin", "warp_sro.jobs.evaluate:Run.discovery", "warp_sro.jobs.evaluate:discover",
    "warp_sro.pipeline:learn_sr", "warp_sro.pipeline:find_subgoals", "warp_sro.pipeline:learn_options",
    "warp_sro.jobs.evaluate:Evaluator.__init__", "warp_sro.jobs.evaluate:Run.start_figures",
    "warp_sro.jobs.evaluate:visitation", "warp_sro.jobs.evaluate:Run._log",
    "warp_sro.evaluate:Together.add", "warp_sro.evaluate:Together.run", "warp_sro.evaluate:Evaluator.run",
    "warp_sro.jobs.evaluate:Run.save_checkpoint", "warp_sro.evaluate:Evaluator.snapshot",
    "warp_sro.jobs.evaluate:Run.end", "warp_sro.jobs.evaluate:Run.finish", "warp_sro.jobs.evaluate:summary_of",
    "warp_sro.jobs.evaluate:Run.wait_writes", "warp_sro.jobs.evaluate:print_summary",
    "warp_sro.jobs.reproduce:verdicts", "warp_sro.jobs.reproduce:report", "warp_sro.jobs.reproduce:draw_figure4c",
    "warp_sro.figures.painter:Painter.__enter__", "warp_sro.figures.painter:Painter.__exit__", "warp_sro.runfolder:RunFolder.__exit__",
]

SPANS: list[dict] = []
_depth = threading.local()


def process_age() -> float:
    """Seconds since this process started (Linux: /proc; elsewhere 0, i.e. from the tool's start)."""
    try:
        start_ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


T0 = time.perf_counter() - process_age()  # perf_counter at the process's start


@contextlib.contextmanager
def span(name: str):
    """Times ``name`` (nested spans are indented by their depth)."""
    depth = getattr(_depth, "n", 0)
    _depth.n, t = depth + 1, time.perf_counter()
    try:
        yield
    finally:
        _depth.n = depth
        SPANS.append({"name": name, "start": t - T0, "seconds": time.perf_counter() - t, "depth": depth,
                      "thread": threading.current_thread().name})


def wrap(probe: str):
    mod_name, attr = probe.split(":")
    owner = importlib.import_module(mod_name)
    *path, leaf = attr.split(".")
    for p in path:
        owner = getattr(owner, p)
    fn = getattr(owner, leaf)

    @functools.wraps(fn)
    def timed(*args, **kwargs):
        with span(f"{mod_name.rsplit('.', 1)[-1]}.{attr}"):
            return fn(*args, **kwargs)

    setattr(owner, leaf, timed)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="runs/timeline")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- then the warp-sro command and its flags")
    a = p.parse_args()
    argv = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not argv:
        p.error("name the warp-sro command after --, e.g. -- reproduce --device cuda")
    with span("import warp"):
        import warp as wp
    with span("warp.init"):
        wp.init()
    with span("import warp_sro (the job's modules)"):
        from warp_sro import cli

        for probe in PROBES:
            wrap(probe)
    with span(f"warp-sro {argv[0]}"):
        rc = cli.main(argv)
    end = time.perf_counter() - T0
    print(f"{'start':>7} {'seconds':>8}  stage")
    for s in sorted(SPANS, key=lambda s: s["start"]):
        where = "" if s["thread"] == "MainThread" else f"  [{s['thread']}]"
        print(f"{s['start']:7.2f} {s['seconds']:8.3f}  {'  ' * s['depth']}{s['name']}{where}")
    print(f"{end:7.2f}           end of the command (the interpreter's exit follows)")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "timeline.json").write_text(json.dumps({"argv": argv, "end": end, "spans": SPANS}, indent=1) + "\n")
    sys.exit(rc)


if __name__ == "__main__":
    main()
