"""Where a job's wall time goes: runs one ``warp-sro`` command in this process with timers around
the stages of a run (start-up, validation, discovery and its parts, the evaluator, Figure 4b's
exploration, training, outputs, the figures' wait) and prints them as a timeline, seconds since
the process started. Writes timeline.json beside. No profiler: the timers cost microseconds, so
the times are the job's own (unlike cProfile's, which slow Python-heavy stages several times).

    python tools/timeline.py [--out runs/timeline] -- reproduce --device cuda --no-rrd --quiet --force

Spans are host time: a stage that launches GPU work and does not wait for it looks short, and
the next stage that waits for the device carries the rest. Every ``wp.launch``,
``wp.capture_launch`` and fill of an array (``zero_``, ``fill_``: device memory) is timed too: on
the CPU a launch returns when its kernel is done, so a span's ``kernels`` are the seconds its
kernels (and fills) took and the rest is the job's own work around them
(``tools/bench_overhead.py`` reads that split). ``--lenient`` skips probes that name nothing (an
older version of the package).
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

# module:attribute (a function, or Class.method) wrapped where it is looked up at call time; "new|old:"
# names the module where an earlier layout had it (a baseline's tree), the span named after the first
PROBES = [
    "warp_sro.jobs:launch",
    "warp_sro.jobs.reproduce:prepare", "warp_sro.jobs.evaluate:prepare",
    "warp_sro.jobs.evaluate:Run.begin", "warp_sro.jobs.evaluate:Run.discovery",
    "warp_sro.jobs.evaluate:discover_options", "warp_sro.tabular.discovery|warp_sro.pipeline:learn_sr", "warp_sro.tabular.discovery|warp_sro.pipeline:exact_sr",
    "warp_sro.tabular.discovery|warp_sro.pipeline:find_subgoals", "warp_sro.tabular.discovery|warp_sro.pipeline:learn_options", "warp_sro.tabular.discovery|warp_sro.pipeline:exact_options",
    "warp_sro.tabular.discovery|warp_sro.pipeline:option_quality", "warp_sro.runs.found_options|warp_sro.discovery:FoundOptions.save",
    "warp_sro.jobs.evaluate:Evaluator.__init__", "warp_sro.jobs.evaluate:Run.start_figures",
    "warp_sro.jobs.evaluate:visitation", "warp_sro.jobs.evaluate:Run._log",
    "warp_sro.tabular.evaluator|warp_sro.evaluator:Together.add", "warp_sro.tabular.evaluator|warp_sro.evaluator:Together.run", "warp_sro.tabular.evaluator|warp_sro.evaluator:Evaluator.run",
    "warp_sro.runs.checkpoint|warp_sro.checkpoint:Checkpointer.save", "warp_sro.runs.checkpoint|warp_sro.checkpoint:Checkpointer.wait",
    "warp_sro.tabular.evaluator|warp_sro.evaluator:Evaluator.snapshot", "warp_sro.runs.files|warp_sro.files:save_npz", "warp_sro.runs.files|warp_sro.files:save_arrays",
    "warp_sro.jobs.evaluate:Run.end", "warp_sro.jobs.evaluate:Run.finish", "warp_sro.jobs.evaluate:summary_of",
    "warp_sro.jobs.evaluate:write_returns", "warp_sro.runs.tracking|warp_sro.tracking:TensorBoard.close",
    "warp_sro.jobs.evaluate:print_summary",
    "warp_sro.jobs.reproduce:verdicts", "warp_sro.jobs.reproduce:report", "warp_sro.jobs.reproduce:draw_figure4c",
    "warp_sro.figures.painter:Painter.__enter__", "warp_sro.figures.painter:Painter.__exit__",
    "warp_sro.runs.runfolder|warp_sro.runfolder:RunFolder.__exit__",
]

SPANS: list[dict] = []
_depth = threading.local()
_kernels = threading.local()  # .seconds: this thread's time inside launches so far
KERNEL_SECONDS: dict[str, float] = {}  # thread name -> seconds inside launches


def kernel_seconds() -> float:
    return getattr(_kernels, "seconds", 0.0)


def time_launches(wp):
    """Time every launch (on the CPU: the kernel's run) and every fill of device memory, by the
    thread that made it."""
    for name in ("launch", "capture_launch"):
        fn = getattr(wp, name)

        def timed(*args, _fn=fn, **kwargs):
            t = time.perf_counter()
            try:
                return _fn(*args, **kwargs)
            finally:
                dt = time.perf_counter() - t
                _kernels.seconds = kernel_seconds() + dt
                who = threading.current_thread().name
                KERNEL_SECONDS[who] = KERNEL_SECONDS.get(who, 0.0) + dt

        setattr(wp, name, functools.wraps(fn)(timed))
    # Filling device memory (wp.zeros, a Q table's zero_) is device work too: on the CPU it is page
    # faults and memset, seconds for a GB; on a GPU a fraction of a millisecond.
    for name in ("zero_", "fill_"):
        fn = getattr(wp.array, name)

        def filled(self, *args, _fn=fn, **kwargs):
            t = time.perf_counter()
            try:
                return _fn(self, *args, **kwargs)
            finally:
                dt = time.perf_counter() - t
                _kernels.seconds = kernel_seconds() + dt
                who = threading.current_thread().name
                KERNEL_SECONDS[who] = KERNEL_SECONDS.get(who, 0.0) + dt

        setattr(wp.array, name, functools.wraps(fn)(filled))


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
    _depth.n, t, k = depth + 1, time.perf_counter(), kernel_seconds()
    try:
        yield
    finally:
        _depth.n = depth
        SPANS.append({"name": name, "start": t - T0, "seconds": time.perf_counter() - t, "depth": depth,
                      "thread": threading.current_thread().name, "kernels": kernel_seconds() - k})


def wrap(probe: str, lenient: bool = False):
    mods, attr = probe.split(":")
    mod_name = mods.split("|")[0]  # the span's name, whichever module has it
    owner = None
    for name in mods.split("|"):
        try:
            owner = importlib.import_module(name)
            break
        except ModuleNotFoundError:
            continue
    if owner is None:
        if lenient:
            return
        raise SystemExit(f"tools/timeline.py: the probe {probe} names no module (renamed or moved?); update PROBES")
    *path, leaf = attr.split(".")
    try:
        for p in path:
            owner = getattr(owner, p)
        fn = getattr(owner, leaf)
    except AttributeError:
        if lenient:
            return
        raise SystemExit(f"tools/timeline.py: the probe {probe} names nothing in {mod_name} (renamed or moved?); "
                         "update PROBES") from None

    @functools.wraps(fn)
    def timed(*args, **kwargs):
        with span(f"{mod_name.rsplit('.', 1)[-1]}.{attr}"):
            return fn(*args, **kwargs)

    setattr(owner, leaf, timed)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="runs/timeline")
    p.add_argument("--lenient", action="store_true", help="skip probes that name nothing (an older package)")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- then the warp-sro command and its flags")
    a = p.parse_args()
    argv = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not argv:
        p.error("name the warp-sro command after --, e.g. -- reproduce --device cuda")
    with span("import warp"):
        import warp as wp
    with span("warp.init"):
        wp.init()
    time_launches(wp)
    with span("import warp_sro (the job's modules)"):
        from warp_sro import cli

        for probe in PROBES:
            wrap(probe, a.lenient)
    with span(f"warp-sro {argv[0]}"):
        rc = cli.main(argv)
    end = time.perf_counter() - T0
    print(f"{'start':>7} {'seconds':>8} {'kernels':>8}  stage")
    for s in sorted(SPANS, key=lambda s: s["start"]):
        where = "" if s["thread"] == "MainThread" else f"  [{s['thread']}]"
        print(f"{s['start']:7.2f} {s['seconds']:8.3f} {s['kernels']:8.3f}  {'  ' * s['depth']}{s['name']}{where}")
    print(f"{end:7.2f}           end of the command (the interpreter's exit follows)")
    print("kernels (seconds inside launches): " + ", ".join(f"{t} {v:.2f} s" for t, v in KERNEL_SECONDS.items()))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "timeline.json").write_text(json.dumps({"argv": argv, "end": end, "spans": SPANS,
                                                      "kernel_seconds": KERNEL_SECONDS}, indent=1) + "\n")
    sys.exit(rc)


if __name__ == "__main__":
    main()
