"""``warp-sro reproduce``: the whole Figure 4 (four grids, six methods, seeds x pairs) and one
report page comparing the result with the paper's claim, whatever it shows.

The folder holds config.json, status.json, report.md, verdicts.json, figure4c.png and one
evaluate run folder per grid (with its own config.json, checkpoint and outputs). ``--resume``
keeps finished grids, resumes an interrupted one and refuses settings that differ from the run's.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from warp_sro.analysis import stats
from warp_sro.analysis.verdicts import CLAIM, verdicts
from warp_sro.base import device as _device
from warp_sro.base.config import ConfigError, check_float, differences, to_jsonable
from warp_sro.figures.painter import Painter
from warp_sro.jobs import Job, RunOptions, say
from warp_sro.jobs import evaluate as ev_job
from warp_sro.runs import files, interrupts, results, runfolder, sharding, tracking
from warp_sro.runs.found_options import FoundOptions
from warp_sro.tabular.evaluate import METHODS, EvaluateConfig, Learners, ProtocolConfig, learner_cost
from warp_sro.tabular.evaluator import Together, kernel_modules
from warp_sro.tabular.paper import PAPER, protocol
from warp_sro.tabular.sr import exact_sr, sr_error

OUT = "runs/reproduce"


@dataclasses.dataclass
class Config(ProtocolConfig):
    """The evaluation protocol on several grids (the paper's k, e and steps per grid)."""

    grids: tuple[str, ...] = tuple(PAPER)  # grids to run (comma- or space-separated)
    steps_scale: float = 1.0  # scale the paper's training steps (e.g. 0.1 for a quick run)
    k_scale: float = 1.0  # scale the paper's option count per grid (0.5: half, 2: double; rounded, at least 1)
    e: float | None = None  # NU/AE ratio e on every grid (None: the paper's per grid)
    eval_horizon: int | None = None  # primitive steps of a greedy evaluation (None: 2 x each grid's diameter)

    def __post_init__(self):
        super().__post_init__()
        if isinstance(self.grids, str):
            self.grids = (self.grids,)
        self.grids = tuple(g.strip() for part in self.grids for g in str(part).split(",") if g.strip())

    def grid_config(self, grid: str) -> EvaluateConfig:
        """The evaluate config of one grid: this protocol with the grid's steps scaled."""
        shared = {f.name: getattr(self, f.name) for f in dataclasses.fields(ProtocolConfig)}
        proto = protocol(grid)
        return EvaluateConfig(**shared, env=grid, steps=max(int(round(proto.steps * self.steps_scale)), self.evals),
                              k=max(1, int(round(proto.k * self.k_scale))), e=self.e, eval_horizon=self.eval_horizon)


@dataclasses.dataclass
class Prepared:
    cfg: Config
    grids: dict  # grid -> ev_job.Prepared
    device: str

    @property
    def maps(self) -> dict:
        return {m: d for gp in self.grids.values() for m, d in gp.maps.items()}


def prepare(cfg: Config) -> Prepared:
    cfg.validate_protocol()
    if not cfg.grids:
        raise ConfigError("grids", "", "name at least one grid")
    dup = sorted({g for g in cfg.grids if cfg.grids.count(g) > 1})
    if dup:
        raise ConfigError("grids", ",".join(cfg.grids), f"{', '.join(dup)} named twice; name each grid once")
    check_float("steps_scale", cfg.steps_scale, 0.0, 1000.0, lo_open=True)
    check_float("k_scale", cfg.k_scale, 0.0, 100.0, lo_open=True)
    grids = {g: ev_job.prepare(cfg.grid_config(g)) for g in cfg.grids}
    return Prepared(cfg, grids, next(iter(grids.values())).device)


def open_grid(gp: ev_job.Prepared, gdir: Path, opts: RunOptions, stack, painter: Painter) -> ev_job.Run | dict:
    """One grid's evaluate run folder inside the reproduce folder: its finished summary (kept on
    --resume), or an open Run."""
    status = runfolder.read_status(gdir) or {}
    if opts.resume and status.get("state") == "complete" and (gdir / "summary.json").exists():
        say(opts, f"{gp.cfg.env}: finished earlier, kept")
        return json.loads((gdir / "summary.json").read_text())
    mode = "resume" if opts.resume and (gdir / "config.json").exists() else "new"
    folder = stack.enter_context(runfolder.RunFolder(gdir, "reproduce", mode))
    if mode == "new":
        folder.start(runfolder.config_record("evaluate", gp.cfg, gp.device, opts.record()))
    else:
        saved = json.loads((gdir / "config.json").read_text())["config"]
        diff = differences(saved, to_jsonable(gp.cfg))
        if diff:
            raise ValueError(f"{gdir}/config.json differs from this reproduce run ({', '.join(k for k, *_ in diff)}); "
                             f"start again with --force")
        folder.set_status("running")
    return ev_job.Run(gp, folder, opts, painter, label="reproduce")


def execute(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions) -> dict:
    """The grids train together (``_train_together``): the costliest grid's option discovery
    first, its training launched at once; on one GPU each grid's kernels run on a CUDA stream of
    their own with evaluations queued ahead (``Evaluator.window``), so the next grids' discovery,
    the grids' kernels and every finished grid's outputs overlap (on the CPU the grids take turns);
    with --workers N each grid's learners are split over N Ray workers instead (every grid's option
    discovery at once, then the grids' training one after another)."""
    out = folder.out
    if opts.tensorboard:
        tracking.preload_tensorboard()  # imported beside the first grid's option discovery
    # every grid's kernels compiled side by side (or loaded from the cache) before the first launch
    _device.preload([m for g in p.grids.values() for m in kernel_modules(g.cfg)], p.device,
                    note=lambda line: say(opts, line))
    # Every figure (each grid's two, figure4c) is drawn off the training's path (Painter).
    learners = sum(len(Learners.of(g.cfg)) for g in p.grids.values())
    with Painter(Painter.workers_for(p.device, ev_job.FIGURES * len(p.grids) + 1, learners)) as painter:
        results, total = _train(p, folder, opts, painter)
        v = verdicts(results)
        files.write_text(out / "report.md", report(results, v, total))
        files.write_json(out / "verdicts.json", v)
    say(opts, f"wrote {out / 'report.md'}")
    return {"grids": results, "verdicts": v, "seconds": total}


def results_of(gdir: Path) -> dict:
    return results.read_curves(gdir / "curves.csv")


def _train(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions, painter: Painter) -> tuple[dict, float]:
    """Every grid's discovery, training and evaluation, and Figure 4c: (the grids' summaries, seconds)."""
    import contextlib

    out = folder.out
    results = {}
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        runs = {}
        for g, gp in p.grids.items():
            r = open_grid(gp, out / g, opts, stack, painter)
            if isinstance(r, dict):
                results[g] = r
            else:
                runs[g] = r
        if opts.workers > 1:
            if sharding.ray_init(opts.address, opts.workers):  # one Ray for every grid
                import ray

                stack.callback(ray.shutdown)
            discover_many(list(runs.values()))  # every grid's discovery at once, a worker each
            for g, r in runs.items():
                results[g] = r.execute()
                interrupts.STOP.check(f"after {g}")
        elif runs:
            results.update(_train_together(runs, out))
        # Figure 4c from the curves in memory (a grid kept from an earlier run: its curves.csv), drawn
        # while the grids' folders wait for their last files (returns.npz)
        curves = {g: r.curves for g, r in runs.items() if r.curves is not None}
        draw_figure4c(painter, out, {g: curves[g] if g in curves else results_of(out / g) for g in p.grids})
    for g in p.grids:
        if g in runs:
            ev_job.print_summary(results[g], p.grids[g].cfg, out / g, opts)
    return {g: results[g] for g in p.grids}, time.perf_counter() - t0


def _train_together(runs: dict, out: Path) -> dict:
    """The grids' training in one process, each grid joining as soon as its option discovery (and
    evaluator) is ready, the costliest grid first: on a GPU its training runs while the next
    grids' discovery does, and a finished grid's outputs are written while the others train.
    Returns the grids' summaries; on a stop, every started grid is checkpointed at a safe point."""
    together = Together(stop=interrupts.STOP)
    results, stopped = {}, []
    order = sorted(runs, key=lambda g: -float(learner_cost(runs[g].p.cfg).sum()) * runs[g].p.cfg.steps)
    started = []
    for g in order:
        r = runs[g]
        try:
            r.begin()
        except interrupts.Interrupted as err:
            stopped.append(f"{g}: {err.message.split(';')[0]}")
            break
        started.append(g)
        together.add(r.ev, r.on_eval, on_done=lambda g=g, r=r: results.__setitem__(g, r.end(True)))
        together.launch()
    finished = together.run()
    for g in started:
        if g not in results:
            try:
                results[g] = runs[g].end(finished)
            except interrupts.Interrupted as err:
                stopped.append(f"{g}: {err.message.split(';')[0]}")
    if stopped:
        raise interrupts.Interrupted("; ".join(stopped) + f"; the checkpoints are saved; continue with: warp-sro "
                                f"reproduce --resume --out {out}")
    return results


def draw_figure4c(painter: Painter, out: Path, curves: dict):
    """figure4c.png: a panel per grid; curves {grid: {method: (steps, returns (seeds, evals))}}."""
    painter.draw("curve_panels", {g: {METHODS[m].label: xy for m, xy in c.items()} for g, c in curves.items()},
                 out / "figure4c.png")


def quality_sentence(quality: dict) -> str:
    """The option sets against the exact options (value iteration on the same potentials), in one
    sentence: converged options and mean steps to termination, learnt and exact."""
    names = {"sr": "SR-options", "eigen": "Eigen-options"}
    parts = []
    for name, q in quality.items():
        ok, total = int(np.sum(q["converged"])), int(np.size(q["converged"]))
        steps = [x for row in q["mean_steps"] for x in row if x is not None]
        exact = [x for row in q["mean_steps_exact"] for x in row if x is not None]
        parts.append(f"{names.get(name, name)} {ok} of {total} converged (mean steps to termination "
                     f"{np.mean(steps):.1f}, exact {np.mean(exact):.1f})")
    return ("Options against the exact ones (value iteration on the same potentials, over the seeds): "
            + "; ".join(parts) + ".") if parts else ""


def report(results: dict, v: dict, total_seconds: float) -> str:
    """report.md: the claim, the verdict per grid, the tables and the figures."""
    lines = ["# Successor Options, Figure 4: reproduced", "", f"The paper's claim: {CLAIM}", ""]
    held_auc = [g for g in v if v[g]["sr_ae_best_auc"]]
    held_first = [g for g in v if v[g]["sr_ae_best_first"]]
    lines += [f"**Result.** SR-AE has the best area under the curve in {len(held_auc)} of {len(v)} grids"
              f"{' (' + ', '.join(held_auc) + ')' if held_auc else ''}, and the best first evaluation in "
              f"{len(held_first)} of {len(v)}{' (' + ', '.join(held_first) + ')' if held_first else ''}.", ""]
    for g, s in results.items():
        lines += [f"## {g}", "",
                  f"{s['learners']} learners ({len(s['methods'])} methods), {s['steps']:,} training steps each, "
                  f"evaluation horizon {s['eval_horizon']}; device {s['device']}; "
                  f"training + evaluation {s['seconds']['training']:.1f} s "
                  f"({s['learner_steps_per_s']:.3g} learner-steps/s), option discovery {s['seconds']['discovery']:.1f} s.",
                  "",
                  "| method | AUC (mean return over evaluations) | first evaluation | last evaluation |",
                  "|---|---|---|---|"]
        for k, r in sorted(s["methods"].items(), key=lambda kv: -kv[1]["auc"]["mean"]):
            lines.append(f"| {r['label']} | " + " | ".join(stats.fmt(r[key]["mean"], r[key]["se"], digits=3)
                                                           for key in ("auc", "first", "last")) + " |")
        lines += ["", quality_sentence(s.get("option_quality", {}))]
        lines += ["", f"Best AUC: {METHODS[v[g]['best_auc']].label}; best first evaluation: "
                      f"{METHODS[v[g]['best_first']].label}. (± is one standard error over seeds.)"]
        for key, what in (("auc", "AUC"), ("first", "first evaluation")):
            mg = v[g].get(f"sr_ae_margin_{key}")
            if mg:
                lines.append(f"SR-AE minus {METHODS[mg['vs']].label} ({what}, paired over seeds): "
                             f"{stats.fmt(mg['mean'], mg['se'], sign=True, digits=3)}, "
                             f"{margin_words(mg)}.")
        lines += ["", f"![curves]({g}/curves.png)", "", f"![visitation]({g}/visitation.png)", ""]
    lines += [f"Total wall time: {total_seconds:.1f} s.", ""]
    return "\n".join(lines)


def margin_words(mg: dict) -> str:
    """How the report reads a paired margin: its 95 % t interval and whether it excludes 0."""
    if mg.get("ci") is None:
        return "one seed: no interval"
    lo, hi = mg["ci"]
    return (f"95 % interval [{lo:+.3f}, {hi:+.3f}]: "
            + ("a clear difference" if mg["clear"] else "it holds 0, not a clear difference"))


def discover_many(runs: list) -> None:
    """The option discovery of several sharded runs (the grids) at once, a Ray task each (one CPU
    core, or a share of the GPU), largest map first; each result is kept in its run's folder
    (discovery.npz), where ``Run.discovery`` finds it. Ray must be running."""
    import ray

    todo = sorted((r for r in runs if not (r.out / ev_job.DISCOVERY).exists()), key=lambda r: -r.p.world.nstate)
    if len(todo) < 2:
        return
    gpu = todo[0].p.device.startswith("cuda")
    task = ray.remote(num_cpus=1, num_gpus=1 / len(todo) if gpu else 0)(sharding.discover_task)
    t0 = time.perf_counter()
    for r in todo:
        say(r.opts, f"{r.p.cfg.env}: option discovery for {r.p.cfg.seeds} seeds (a Ray task)")
    pending = {task.remote(to_jsonable(r.p.cfg), "cuda:0" if gpu else "cpu"): r for r in todo}
    while pending:
        done, _ = ray.wait(list(pending), timeout=0.2)
        for ref in done:
            r = pending.pop(ref)
            found, sr = ray.get(ref)
            # The SR error again, here: its float64 sums (the inverse, the norms) follow BLAS's thread
            # count, which Ray sets to 1 in a worker; computed here they have a one-process run's bits.
            found = FoundOptions(**{**vars(found), "sr_error": sr_error(sr, exact_sr(r.p.world, r.p.cfg.sr.gamma))})
            found.save(r.out / ev_job.DISCOVERY, r.p.discovery_fingerprint)
            r.seconds["discovery"] = time.perf_counter() - t0  # from the start: the wall time it cost the run
        if pending and interrupts.STOP():
            for ref in pending:
                ray.cancel(ref, force=True)
            raise interrupts.Interrupted(f"stopped during option discovery ({', '.join(r.p.cfg.env for r in pending.values())}"
                                         " not found yet; the rest is kept); continue with --resume")


def redraw(run: results.Run) -> tuple[list[Path], list[str]]:
    """Each grid's figures and figure4c.png again from the grids' files."""
    written, notes, done = [], [], []
    for g in run.config.get("grids") or []:
        gdir = run.folder / str(g)
        if not (gdir / "curves.csv").is_file() or not results.is_run(gdir):
            notes.append(f"{gdir}: no curves.csv, left out")
            continue
        f, n = ev_job.redraw(results.read_run(gdir))
        written, notes, done = written + f, notes + n, done + [str(g)]
    if not done:
        raise results.ResultsError(f"{run.folder}: no grid folder with curves.csv, nothing to redraw from")
    with Painter() as painter:
        draw_figure4c(painter, run.folder, {g: results_of(run.folder / g) for g in done})
    return written + [run.folder / "figure4c.png"], notes


def check_resume(p: Prepared, out: Path):
    """Every grid's kept discovery must have been made with this run's settings and map."""
    for g, gp in p.grids.items():
        ev_job.check_resume(gp, Path(out) / g)


def headline(summary: dict) -> dict:
    """A sweep's results.csv columns of a reproduce run: per grid and method the AUC (and its
    standard error) and the first evaluation."""
    out = {}
    for g, s in summary["grids"].items():
        for m, r in s["methods"].items():
            out[f"{g}.{m}.auc"] = r["auc"]["mean"]
            out[f"{g}.{m}.auc_se"] = r["auc"]["se"]
            out[f"{g}.{m}.first"] = r["first"]["mean"]
    return out


JOB = Job(name="reproduce", compare=ev_job.COMPARE, grids_inside=True, config=Config, prepare=prepare, execute=execute, out=OUT,
          redraw=redraw, outputs=("report.md", "verdicts.json"), resumable=True, sharded=True, aliases=ev_job.PROTOCOL_ALIASES,
          check_resume=check_resume, headline=headline)
