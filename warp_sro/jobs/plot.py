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
import shutil
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated

import numpy as np
import tyro

from warp_sro import figures, files, gridworld, results
from warp_sro.config import from_dict
from warp_sro.evaluate import EvaluateConfig
from warp_sro.incremental import parse_start
from warp_sro.jobs import evaluate as evaluate_job
from warp_sro.jobs import incremental as incremental_job
from warp_sro.jobs import reproduce as reproduce_job
from warp_sro.jobs import subgoals as subgoals_job
from warp_sro.painter import Painter
from warp_sro.pipeline import central_state

# What plot refuses (a path warp_sro.results cannot read, a file missing or damaged): the message names it.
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
    try:
        args = tyro.cli(PlotArgs, args=list(argv), prog=f"warp-sro {name}")
    except SystemExit as err:  # --help (0) or a bad flag (2)
        return int(err.code or 0)
    try:
        if not args.runs:
            raise PlotError("name a run folder to redraw (warp-sro plot RUN)")
        for run in args.runs:
            written, notes = plot(run)
            if not args.quiet:
                print(f"{run}: redrew {', '.join(os.path.relpath(f, run) for f in written) or 'nothing'}")
            for note in notes:
                print(f"note: {note}", file=sys.stderr)
    except (PlotError, files.DamagedFile, OSError) as err:
        print(f"warp-sro {name}: error: {err}", file=sys.stderr)
        return 2
    return 0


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
    if run.job == "fetch":
        raise PlotError(f"{p}: a fetch run's figures are drawn from the sampled end-effector positions and the "
                        "option roll-outs, which the run does not save; rerun it to redraw them")
    redraw = {"evaluate": _evaluate, "reproduce": _reproduce, "subgoals": _subgoals,
              "incremental": _incremental}.get(run.job)
    if redraw is None:
        raise PlotError(f"{p}/config.json: job {run.job!r} has no figures plot can redraw "
                        "(evaluate, reproduce, subgoals, incremental)")
    try:
        return redraw(run)
    except KeyError as err:
        raise PlotError(f"{p}: its files lack {err} (written by another version of warp-sro?)") from None


def _config(cls, run: results.Run):
    try:
        return from_dict(cls, run.config)
    except (ValueError, TypeError) as err:
        raise PlotError(f"{run.folder}/config.json: {err} (written by another version of warp-sro?)") from None


def _world(env: str, p: Path):
    try:
        return gridworld.load(env)
    except (FileNotFoundError, ValueError, OSError) as err:
        raise PlotError(f"{p}: cannot load its map {env!r} ({err})") from None


def _states(world, cells) -> np.ndarray:
    """Grid cells [(row, col)] -> state indices."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    return world.state_index[cells[:, 0], cells[:, 1]].astype(np.int64)


def _need(p: Path, *names: str):
    for n in names:
        if not (p / n).is_file():
            raise PlotError(f"{p}: no {n}, nothing to redraw from")


def _evaluate(run: results.Run) -> tuple[list[Path], list[str]]:
    p = run.folder
    c = _config(EvaluateConfig, run)
    _need(p, "curves.csv")
    world = _world(c.env, p)
    data = results.read_curves(p / "curves.csv", methods=c.methods)
    steps = data[c.methods[0]][0]
    curves = np.stack([data[m][1] for m in c.methods])  # (methods, seeds, evals), as the evaluator's
    why = None
    if not (p / "summary.json").is_file():
        why = "no summary.json (the run is unfinished)"
    elif not (p / ".visits.npy").is_file():
        why = "no .visits.npy (written by evaluate runs of this version and later)"
    if why is None:
        summary = results.read_json(p / "summary.json", "results")
        visits = np.load(p / ".visits.npy")
        subgoals = _states(world, summary["subgoals"][0])
        e_vis = [float(r) for r in summary["visitation"]["ratios"]]
        evaluate_job.draw(p, world, c, curves, steps, visits, subgoals, e_vis)
        return [p / "curves.png", p / "visitation.png"], []
    # Only the curves: the job's draw into a scratch folder (with a blank visitation), curves.png kept.
    with tempfile.TemporaryDirectory(dir=p, prefix=".plot") as tmp:
        evaluate_job.draw(Path(tmp), world, c, curves, steps, np.zeros((1, world.nstate)), [], [1.0])
        shutil.copyfile(Path(tmp) / "curves.png", Path(tmp) / "keep.png")
        os.replace(Path(tmp) / "keep.png", p / "curves.png")
    return [p / "curves.png"], [f"{p}: visitation.png not redrawn: {why}"]


def _reproduce(run: results.Run) -> tuple[list[Path], list[str]]:
    written, notes, done = [], [], []
    for g in run.config.get("grids") or []:
        gdir = run.folder / str(g)
        if not (gdir / "curves.csv").is_file() or not results.is_run(gdir):
            notes.append(f"{gdir}: no curves.csv, left out")
            continue
        f, n = _evaluate(results.read_run(gdir))
        written, notes, done = written + f, notes + n, done + [str(g)]
    if not done:
        raise PlotError(f"{run.folder}: no grid folder with curves.csv, nothing to redraw from")
    with Painter() as painter:
        reproduce_job.draw_figure4c(painter, run.folder, done)
    return written + [run.folder / "figure4c.png"], notes


def _subgoals(run: results.Run) -> tuple[list[Path], list[str]]:
    p = run.folder
    c = _config(subgoals_job.Config, run)
    _need(p, "subgoals.json", "sr.npy")
    world = _world(c.env, p)
    summary = results.read_json(p / "subgoals.json", "the sub-goals")
    sr = np.load(p / "sr.npy")
    sr_state = subgoals_job.parse_cell(world, c.sr_state, "sr_state") if c.sr_state else central_state(world)
    # As warp_sro.jobs.subgoals.write_outputs draws them.
    states = np.asarray(summary["subgoal_states"])
    panels = [("SR-options (clusters, sub-goals)", np.asarray(summary["labels"]), states)]
    if summary.get("eigen_subgoals") is not None:
        panels.append(("Eigen-options (sub-goals)", None, _states(world, summary["eigen_subgoals"])))
    figures.sr_of_state(world, sr[sr_state], sr_state, p / "sr_state.png")
    figures.subgoal_panels(world, panels, p / "subgoals.png", suptitle=f"{world.name}: k = {len(states)}")
    return [p / "sr_state.png", p / "subgoals.png"], []


def _incremental(run: results.Run) -> tuple[list[Path], list[str]]:
    p = run.folder
    c = _config(incremental_job.Config, run)
    world = _world(c.env, p)
    start = parse_start(world, c.start)
    names = sorted(p.glob("iteration_[0-9][0-9]*.npz"))
    if not names:
        raise PlotError(f"{p}: no iteration_NN.npz, nothing to redraw from")
    its = []
    for f in names:
        d = files.load_npz(f, "the iteration", "rerun the job")
        its.append(SimpleNamespace(l1=d["l1"], reached=d["reached"], candidates=d["candidates"],
                                   subgoals=d["subgoals"]))
    if not (p / "final.npz").is_file() or not (p / "summary.json").is_file():
        w = 0  # as warp_sro.jobs.incremental.draw draws Figure 5
        figures.l1_norms(world, [it.l1[w] for it in its], [it.reached[w] for it in its],
                         [it.candidates[w] for it in its], [it.subgoals[w] for it in its], p / "l1_norms.png", start)
        return [p / "l1_norms.png"], [f"{p}: final_subgoals.png not redrawn: no final.npz or summary.json "
                                      "(the run is unfinished)"]
    final = files.load_npz(p / "final.npz", "the final SR-options", "rerun the job")
    summary = results.read_json(p / "summary.json", "results")
    thr = float(summary.get("reach_threshold", c.incremental.reach_threshold))

    def result(prefix, **extra):
        l1 = final[f"{prefix}_l1"]
        return SimpleNamespace(l1=l1, reached=(l1 > thr).sum(axis=1),
                               subgoals=SimpleNamespace(states=final[f"{prefix}_subgoals"]), **extra)

    # The job's own draw, given what it drew from (a Prepared and a Comparison), read back.
    drawn = SimpleNamespace(incremental=result("incremental", iterations=its,
                                               total_steps=int(summary["budget"]["incremental_total"])),
                            plain=result("plain"))
    incremental_job.draw(p, SimpleNamespace(world=world, start=start, goal=world.top_right()), drawn)
    return [p / "l1_norms.png", p / "final_subgoals.png"], []
