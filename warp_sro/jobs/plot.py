"""``warp-sro plot RUN_OR_SWEEP ...``: redraw a run's figures from its files, without rerunning it.

The same drawing functions and the same data the job drew them from:

- evaluate: curves.png (curves.csv), visitation.png (.visits.npy, summary.json);
- reproduce: each grid's, as evaluate, and figure4c.png (the grids' curves.csv);
- subgoals: sr_state.png, subgoals.png (sr.npy, subgoals.json);
- incremental: l1_norms.png (iteration_NN.npz), final_subgoals.png (final.npz, summary.json).

A sweep folder: each complete trial. A file that is missing or damaged (a curves.csv cut short)
ends the command with exit code 2 and one line, ``warp-sro plot: error: ...``, that names the file
and what to do.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path
from typing import Annotated

import tyro

from warp_sro import jobs
from warp_sro.runs import results

# What plot refuses (a path warp_sro.runs.results cannot read, a file missing or damaged): the message names it.
PlotError = results.ResultsError


@dataclasses.dataclass
class PlotArgs:
    """Redraw a run's figures from its files (curves.csv, .visits.npy, sr.npy, iteration_NN.npz,
    ...) with the functions the job drew them with; nothing is rerun. A sweep: each trial."""

    runs: Annotated[tuple[str, ...], tyro.conf.Positional, tyro.conf.arg(
        metavar="RUN ...", help="run folders (evaluate, reproduce, subgoals, incremental) or sweep folders")]
    quiet: bool = False  # do not list the files written


def main(name: str, argv: list[str]) -> int:
    """``warp-sro plot ...``: the exit code (0, or 2 with the reason on one line)."""
    def body(args: PlotArgs):
        if not args.runs:
            raise PlotError("name a run folder to redraw (warp-sro plot RUN)")
        for run in args.runs:
            written, notes = plot(run)
            if not args.quiet:
                print(f"{run}: redrew {', '.join(os.path.relpath(f, run) for f in written) or 'nothing'}")
            for note in notes:
                print(f"note: {note}", file=sys.stderr)

    return jobs.command(name, PlotArgs, argv, body)


def plot(path) -> tuple[list[Path], list[str]]:
    """Redraw the figures of the run (or of each complete trial of the sweep) in ``path``:
    (the files written, notes on what could not be redrawn)."""
    p = results.folder(path)
    if results.is_sweep(p):
        written, notes = [], []
        for t in results.read_sweep(p).trials:
            if t.status != "complete":
                notes.append(f"{p}: {t.left_out}")
                continue
            f, n = plot(t.folder)
            written, notes = written + f, notes + n
        return written, notes
    run = results.read_run(p)
    job = jobs.get(run.job) if run.job in jobs.JOBS else None
    if job is not None and job.cannot_redraw:
        raise PlotError(f"{p}: {job.cannot_redraw}")
    if job is None or job.redraw is None:
        raise PlotError(f"{p}/config.json: job {run.job!r} has no figures plot can redraw "
                        "(evaluate, reproduce, subgoals, incremental)")
    redraw = job.redraw
    try:
        return redraw(run)
    except KeyError as err:
        raise PlotError(f"{p}: its files lack {err} (written by another version of warp-sro?)") from None
