"""``warp-sro evaluate``: the paper's evaluation on one grid, into a run folder.

Files: config.json, status.json, discovery.npz (the option sets, so a resumed run does not
rediscover them), checkpoint.npz (while unfinished), curves.csv, metrics.csv, summary.json,
returns.npz, curves.png, visitation.png, run.rrd (+ run.2.rrd, ... after resumes: one recording, in
segments).

returns.npz: every learner's greedy return at every evaluation (``warp_sro.jobs.evaluate_files``).

Exactness: a checkpoint holds every learner array and the step counter, written at safe points
(after the first evaluation once ``checkpoint_seconds`` of work have passed since the last one, and
every ``checkpoint_every`` evaluations where set; when SIGINT/SIGTERM stops the run), on the
background writer; training does not depend on where it was split, so a resumed run ends
byte-identical to an uninterrupted one. A run shorter than ``checkpoint_seconds`` writes none
unless it is stopped.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from warp_sro.analysis import stats
from warp_sro.base import device as _device
from warp_sro.base.config import to_jsonable
from warp_sro.base.loops import Progress
from warp_sro.base.names import LABELS
from warp_sro.figures.painter import Painter
from warp_sro.jobs import Job, RunOptions, evaluate_gym, launch, progress_flag, resolve_env, run_log, say, warn
from warp_sro.jobs.evaluate_files import LEARNERS, RETURNS, as_written, curves_csv, save_learners, write_returns
from warp_sro.runs import files, interrupts, numbers, results, runfolder, sharding, tracking
from warp_sro.runs import recording as rec
from warp_sro.runs.checkpoint import Checkpointer
from warp_sro.runs.found_options import FoundOptions, discover_options, fingerprint, map_digest, quality_lines
from warp_sro.tabular import gridworld
from warp_sro.tabular.evaluate import (
    METHODS,
    EvaluateConfig,
    Learners,
    boundaries,
    figure4b,
    learner_cost,
    option_share,
    sample_pairs,
    shards,
    summarise,
)
from warp_sro.tabular.evaluator import Evaluator, kernel_modules

OUT = "runs/evaluate"
# Earlier flag names -> today's.
PROTOCOL_ALIASES = {
    "--lr": "--smdp.lr", "--gamma": "--smdp.gamma", "--eps-start": "--smdp.eps-start", "--eps-end": "--smdp.eps-end",
    "--train-horizon": "--smdp.train-horizon",
    "--sr-gamma": "--sr.gamma", "--sr-alpha": "--sr.alpha", "--sr-alpha-final": "--sr.alpha-final",
    "--sr-updates": "--sr.updates", "--sr-walkers": "--sr.walkers",
    "--option-lr": "--options.lr", "--option-gamma": "--options.gamma", "--option-steps": "--options.steps",
    "--option-walkers": "--options.walkers", "--kmeans-restarts": "--kmeans.restarts",
}
CHECKPOINT = "checkpoint.npz"
DISCOVERY = "discovery.npz"
FIGURES = 2  # an evaluate run's figures: visitation.png and curves.png
CURVES_MARGINS = {"left": 0.13, "right": 0.97, "bottom": 0.12, "top": 0.92}  # curves.png's labels and title


@dataclasses.dataclass
class Outcome:
    """What a finished evaluation hands to the outputs: curves (methods, seeds, evals), the share
    of decisions that were options per method, and the number of learners."""

    curves: np.ndarray
    share: np.ndarray
    learners: int
    returns: np.ndarray | None = None  # every learner's greedy return: (evals, methods * seeds * pairs)
    pairs: tuple | None = None  # the (starts, goals) the learners ran on, (seeds, pairs) each


@dataclasses.dataclass
class Prepared:
    cfg: EvaluateConfig  # resolved: no None left
    world: gridworld.GridWorld
    device: str

    @property
    def maps(self) -> dict:
        return {self.cfg.env: map_digest(self.world)}

    @property
    def discovery_fingerprint(self) -> str:
        return fingerprint(self.cfg, map_digest(self.world))


def prepare(cfg: EvaluateConfig) -> Prepared:
    if cfg.gym:
        return evaluate_gym.prepare(cfg)
    cfg.validate()
    world = gridworld.load(cfg.env)
    cfg.validate(world)
    dev = _device.get(cfg.device)
    resolved = cfg.resolved(world)
    resolved.env = resolve_env(resolved.env)
    resolved.validate(world)
    return Prepared(resolved, world, str(dev))


class Run:
    """One evaluate run in a folder: discovery (cached), the evaluator, checkpoints, outputs.

    painter: where the figures are drawn (the caller waits for them); label: the progress bar's."""

    def __init__(self, p: Prepared, folder: runfolder.RunFolder, opts: RunOptions, painter: Painter,
                 label: str = "evaluate"):
        self.p, self.folder, self.opts, self.label, self.painter = p, folder, opts, label, painter
        self.out = folder.out
        self.seconds = {}
        fix = (f"delete it to restart the training from the beginning ({self.resume_command()}), "
               "or start again with --force")
        self.checkpoint = Checkpointer(self.out / CHECKPOINT, json.dumps(to_jsonable(p.cfg), sort_keys=True), fix)
        self.visited = None  # Figure 4b's exploration (visits, metrics, ratios), from start_figures
        self.found = self.ev = self.log = self.bar = None
        self.curves = None  # {method: (steps, returns (seeds, evals))} once finished, as curves.csv holds them
        self.recording_id, self.steps0 = str(uuid.uuid4()), 0

    def resume_command(self, flags: str = "") -> str:
        """How to continue this run: its own job's --resume (a reproduce grid's is reproduce's, on
        the reproduce folder)."""
        out = self.folder.out if self.folder.job == "evaluate" else self.out.parent
        return f"warp-sro {self.folder.job} --resume {flags + ' ' if flags else ''}--out {out}"

    def discovery(self) -> FoundOptions:
        """The option discovery: kept in discovery.npz (found earlier, or by ``discover_many``, which
        keeps its time in ``seconds``), checked against this run's settings."""
        path = self.out / DISCOVERY
        if path.exists():
            return FoundOptions.load(path, self.p.discovery_fingerprint)
        say(self.opts, f"{self.p.cfg.env}: option discovery for {self.p.cfg.seeds} seeds")
        try:
            found, _ = discover_options(self.p.world, self.p.cfg, self.p.device, progress_flag(self.opts),
                                        stop=interrupts.STOP)
        except interrupts.Interrupted as err:
            raise interrupts.Interrupted(f"{err.message} during option discovery: nothing to keep yet; "
                                         f"{self.resume_command()} starts it again") from None
        found.save(path, self.p.discovery_fingerprint)
        for line in quality_lines(self.p.cfg.env, found.quality):
            warn(line)
        return found

    def execute(self) -> dict:
        if self.opts.workers > 1:
            return self.execute_sharded()
        self.begin()
        return self.end(self.ev.run(self.on_eval, stop=interrupts.STOP))

    def start_figures(self, found: FoundOptions):
        """Figure 4b (the exploration visits: option discovery's result, so before the training)
        and its figure, drawn while the training runs."""
        t = time.perf_counter()
        self.visited = visitation(self.p, found)
        self.seconds["visitation"] = time.perf_counter() - t
        visits, _, e_vis = self.visited
        draw_visitation(self.painter, self.out, self.p.world, visits, found.subgoals[0], e_vis)

    def begin(self):
        """Discovery (or its cache), the evaluator, the checkpoint, the log and the progress bar."""
        c = self.p.cfg
        t = time.perf_counter()
        self.found = self.discovery()
        self.seconds["discovery"] = time.perf_counter() - t
        self.ev = ev = Evaluator(self.p.world, c, self.found.sets(), self.p.device)
        ev.keep_snapshots(c.checkpoint_every, before=self.checkpoint.wait, seconds=c.checkpoint_seconds)
        self.start_figures(self.found)
        resumed = self.checkpoint.exists()
        if resumed:
            self.recording_id = str(self.checkpoint.load(ev)["recording_id"])
            say(self.opts, f"resuming {self.out} after evaluation {ev.evals_done}/{c.evals}")
        self.log = self._log(self.recording_id, ev.evals_done if resumed else 0)
        self.steps0 = ev.learners.steps_done
        self.bar = Progress(c.evals, f"{c.env} {self.label}", progress_flag(self.opts), unit="evals")
        self.bar.update(ev.evals_done)

    def on_eval(self, i: int):
        c, ev, log = self.p.cfg, self.ev, self.log
        self.bar.update(i + 1)
        log.time(int(boundaries(c)[i]), "train_step")
        for j, m in enumerate(c.methods):
            log.scalar(f"{rec.EVAL_RETURN}/{m}", float(ev.curves[j, :, i].mean()))
        state = ev.checkpoint_after(i)  # kept right after evaluation i (checkpoint_seconds, checkpoint_every)
        if state is not None:
            self.checkpoint.save(ev, {"recording_id": self.recording_id}, state=state, after=log.flush())
            self.write_curves(ev.curves, ev.evals_done)
        if self.opts.on_eval is not None:  # the numbers so far (a reproduce grid's named after it)
            self.opts.on_eval(eval_metrics(ev.curves, c.methods, i + 1, "" if self.folder.job == "evaluate"
                                           else f"{c.env}."))

    def end(self, finished: bool) -> dict:
        """After the loop: on a stop, the checkpoint (and Interrupted); else the outputs."""
        c, ev = self.p.cfg, self.ev
        self.bar.close()
        if not finished:
            self.checkpoint.save(ev, {"recording_id": self.recording_id}, wait=True)
            self.write_curves(ev.curves, ev.evals_done)
            self.log.close()
            raise interrupts.Interrupted(
                f"stopped after evaluation {ev.evals_done}/{c.evals} at training step {ev.learners.steps_done:,}; "
                f"the checkpoint is saved; continue with: {self.resume_command()}")
        self.seconds["training"] = ev.train_seconds
        trained = ev.learners.steps_done - self.steps0
        rate = len(ev.spec) * trained / max(ev.train_seconds, 1e-9)
        self.write_curves(ev.curves, ev.evals_done)
        if self.opts.save_learners:
            save_learners(self.out / LEARNERS, c, ev.learners.q.numpy(), ev.starts, ev.goals)
        summary = self.finish(Outcome(ev.curves, ev.option_share(), len(ev.spec), ev.returns, (ev.starts, ev.goals)),
                              self.found, self.log,
                              rate)
        self.checkpoint.delete()
        return summary

    def execute_sharded(self) -> dict:
        """The learners split into ``workers`` contiguous shards of equal cost, each trained and
        evaluated by a Ray task (``warp_sro.runs.sharding``); option discovery runs once, here."""
        c, n = self.p.cfg, self.opts.workers
        if self.opts.save_learners:
            raise ValueError("--save-learners keeps the learners of one process; leave --workers out to save them")
        t = time.perf_counter()
        found = self.discovery()
        self.seconds.setdefault("discovery", time.perf_counter() - t)
        self.start_figures(found)
        total = len(Learners.of(c))
        parts = shards(total, n, learner_cost(c))
        stale = [f.name for f in self.out.glob("checkpoint.shard-*.npz") if not f.name.endswith(f"-of-{len(parts)}.npz")]
        if stale or self.checkpoint.exists():
            raise runfolder.RunFolderError(f"{self.out} holds checkpoints of another number of workers "
                                           f"({', '.join(stale) or CHECKPOINT}); resume with the --workers it ran with")
        import ray

        started = sharding.ray_init(self.opts.address, len(parts))
        try:
            shard_results, wall = sharding.run_shards(c, found, parts, self.out, interrupts.STOP, self.p.device)
        finally:
            if started:
                ray.shutdown()
        done = min(r["evals_done"] for r in shard_results)
        if any(not r["finished"] for r in shard_results):
            raise interrupts.Interrupted(f"stopped with every shard checkpointed (evaluation {done}/{c.evals} or "
                                         f"later); continue with: {self.resume_command(f'--workers {len(parts)}')}")
        merged = sharding.merge_returns([r["returns"] for r in shard_results], c)
        dec = np.concatenate([r["decisions"] for r in shard_results])
        picks = np.concatenate([r["picks"] for r in shard_results])
        self.seconds["training"] = wall
        log = self._log(self.recording_id, 0)
        bounds = boundaries(c)
        for i in range(c.evals):
            log.time(int(bounds[i]), "train_step")
            for j, m in enumerate(c.methods):
                log.scalar(f"{rec.EVAL_RETURN}/{m}", float(merged[j, :, i].mean()))
        self.write_curves(merged, c.evals)
        summary = self.finish(Outcome(merged, option_share(dec, picks, Learners.of(c)), total,
                                      np.concatenate([r["returns"] for r in shard_results], axis=1),
                                      sample_pairs(self.p.world, c.pairs, c.seeds, c.seed)), found, log,
                              total * c.steps / max(wall, 1e-9), workers=len(parts))
        for f in self.out.glob("checkpoint.shard-*.npz"):
            f.unlink()
        return summary

    def _log(self, recording_id: str, evals_done: int) -> rec.RunLog:
        """The run's log: metrics.csv and the recording (a resumed run's recording is a new
        segment of the same recording; rows after the checkpoint are dropped from metrics.csv)."""
        resumed = evals_done > 0 or self.checkpoint.exists()
        recording = None
        if self.opts.rrd:
            path = self.out / "run.rrd"
            if resumed and path.exists():
                n = 2
                while (self.out / f"run.{n}.rrd").exists():
                    n += 1
                path = self.out / f"run.{n}.rrd"
            recording = rec.Recording(path, "warp_sro_evaluate", recording_id=recording_id, views=[
                ("series", rec.EVAL_RETURN, "return (mean over pairs and seeds)"),
                ("2d", rec.VISITATION, "exploration visits"),
            ])
        log = run_log(self.out, recording, self.opts, "evaluate")
        log.truncate_after("train_step", int(boundaries(self.p.cfg)[evals_done - 1]) if evals_done else 0)
        return log

    def write_curves(self, curves: np.ndarray, evals_done: int):
        files.write_text(self.out / "curves.csv", curves_csv(self.p.cfg, curves, evals_done))

    def finish(self, outcome: Outcome, found: FoundOptions, log: rec.RunLog, rate: float, **extra) -> dict:
        """summary.json, curves.png, the visitation maps in the recording, .visits.npy."""
        c, world = self.p.cfg, self.p.world
        visits, vis, e_vis = self.visited
        summary = {**summary_of(c, world, outcome, found, vis, rate, self.seconds, self.p.device), **extra}
        files.write_json(self.out / "summary.json", summary)
        if outcome.returns is not None:  # beside the job (the run is complete once it is written); a
            # reproduce run's grids' files at once
            files.beside(write_returns, self.out / RETURNS, c, outcome.returns, *outcome.pairs)
        draw_curves(self.painter, self.out, c, outcome.curves, boundaries(c))
        written = as_written(outcome.curves)
        self.curves = {m: (boundaries(c), written[j]) for j, m in enumerate(c.methods)}
        for i, r in enumerate(e_vis):
            log.heatmap(f"{rec.VISITATION}/ratio_{r:g}", world.to_grid(np.log1p(visits[i])), static=True)
        rec.log_option_quality(log, found.quality)
        files.save_npy(self.out / ".visits.npy", visits)  # for `warp-sro plot` (redraws without rerunning)
        log.close()
        return summary


def visitation(p: Prepared, found: FoundOptions):
    """Figure 4b (``evaluate.figure4b``) with the run's SR-options: (visits, metrics, ratios)."""
    return figure4b(p.world, found.sr, found.subgoals[0], p.cfg.e, p.cfg.seed, p.device)


def summary_of(c: EvaluateConfig, world, outcome: Outcome, found: FoundOptions, vis: dict, rate: float, seconds: dict,
               device: str) -> dict:
    """The summary: a pure function of the results."""
    methods = summarise(outcome.curves, c.methods)
    for j, m in enumerate(c.methods):
        methods[m]["option_share_of_decisions"] = float(outcome.share[j])
    return {
        "env": c.env, "methods": methods, "visitation": vis,
        "learners": outcome.learners, "learner_steps_per_s": rate,
        "seconds": seconds, "device": device, "eval_horizon": c.eval_horizon, "steps": c.steps,
        "sr_error": np.asarray(found.sr_error).tolist(),
        "option_quality": found.quality,
        "subgoals": [world.cells[g].tolist() for g in found.subgoals],
        "eigen_subgoals": [world.cells[g].tolist() for g in found.eigen_subgoals],
        # each other peer's sub-goals (the states its options head for), where its methods ran
        **{f"{n}_subgoals": [world.cells[g].tolist() for g in heads] for n, heads in found.peer_subgoals.items()
           if n != "eigen"},
    }


def draw(out: Path, world, c: EvaluateConfig, curves: np.ndarray, bounds, visits, subgoals, e_vis):
    """Both figures of an evaluate run, in this process (``warp-sro plot``)."""
    with Painter() as painter:
        draw_visitation(painter, out, world, visits, subgoals, e_vis)
        draw_curves(painter, out, c, curves, bounds)


def draw_visitation(painter: Painter, out: Path, world, visits, subgoals, e_vis):
    painter.draw("visitation", world, visits, subgoals, [f"options : actions = 1 : {r:g}" for r in e_vis],
                 out / "visitation.png")


def draw_curves(painter: Painter, out: Path, c: EvaluateConfig, curves: np.ndarray, bounds):
    """curves.png: each method's mean return over seeds with a +-1 s.e. band (no band with one seed)."""
    labels = [METHODS[m].label for m in c.methods]
    written = as_written(curves)  # plot redraws this figure from curves.csv
    lines = {lab: stats.mean_band(written[j]) for j, lab in enumerate(labels)}
    painter.draw("curve", bounds, {lab: m for lab, (m, _) in lines.items()}, out / "curves.png",
                 "training steps", "return (greedy, mean over pairs)",
                 f"{c.env}: {c.pairs} pairs x {c.seeds} seeds" + (" (band: +-1 s.e. over seeds)" if c.seeds > 1 else ""),
                 bands={lab: (m - e, m + e) for lab, (m, e) in lines.items() if e is not None}, margins=CURVES_MARGINS)


def execute(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions) -> dict:
    if isinstance(p, evaluate_gym.Prepared):
        return evaluate_gym.execute(p, folder, opts)
    if opts.tensorboard:
        tracking.preload_tensorboard()  # imported beside the option discovery
    # compiled side by side, before the first launch (a first run says so, once)
    _device.preload(kernel_modules(p.cfg), p.device, note=lambda line: say(opts, line))
    learners = len(Learners.of(p.cfg))
    with Painter(Painter.workers_for(p.device, FIGURES, learners)) as painter:
        summary = Run(p, folder, opts, painter).execute()
    print_summary(summary, p.cfg, folder.out, opts)
    return summary


def eval_metrics(curves, methods, done: int, prefix: str = "") -> dict:
    """The numbers a trial reports after evaluation ``done`` - 1: per method the AUC, first and
    last mean return so far (``{prefix}{method}.auc``, as results.csv names the final ones) and
    ``{prefix}evals``; curves (methods, seeds, evals)."""
    out = {f"{prefix}evals": int(done)}
    for m, r in summarise(np.asarray(curves)[:, :, :done], methods).items():
        out.update({f"{prefix}{m}.{key}": float(r[key]["mean"]) for key in ("auc", "first", "last")})
    return out


def print_summary(summary: dict, c: EvaluateConfig, out, opts: RunOptions):
    if opts.quiet:
        return
    print(f"{c.env}: {len(c.methods)} methods x {c.seeds} seeds x {c.pairs} pairs = {summary['learners']} learners, "
          f"{c.steps:,} steps, {c.evals} evaluations (horizon {c.eval_horizon}), device {summary['device']}")
    print(f"{'method':<14} {'AUC':>14} {'first':>14} {'last':>14}")
    for m, r in summary["methods"].items():
        print(f"{r['label']:<14} " + " ".join(f"{stats.fmt(r[k]['mean'], r[k]['se'], digits=3):>14}"
                                             for k in ("auc", "first", "last")))
    s = summary["seconds"]
    print(f"time: discovery {s['discovery']:.1f} s, training+evaluation {s['training']:.1f} s "
          f"({summary['learner_steps_per_s']:.3g} learner-steps/s), visitation {s['visitation']:.1f} s")
    print(f"wrote {out}/")


class Evaluation:
    """The evaluate job from Python (notebooks): ``Evaluation(cfg).run()`` returns the summary.

    ``out`` is a run folder, created (parents too), locked and filled as by ``warp-sro evaluate
    --out``; out None: the same job into a temporary folder, removed once ``curves`` and ``summary``
    (attributes) are read back. Option sets and methods of your own go through
    ``warp_sro.tabular.evaluator.run_evaluation``."""

    def __init__(self, cfg: EvaluateConfig, out=None, device=None, record: bool = True, progress: bool | None = None):
        self.cfg = dataclasses.replace(cfg, device=str(device)) if device is not None else cfg
        self.out = None if out is None else Path(out)
        self.record, self.progress = record, progress
        self.curves = self.summary = None

    def run(self, force: bool = False) -> dict:
        if self.out is None:  # one path: the job itself, into a folder that is gone afterwards
            with tempfile.TemporaryDirectory(prefix="warp-sro-evaluate-") as tmp:
                return self._run(Path(tmp) / "run", force=False, tensorboard=False)
        return self._run(self.out, force)

    def _run(self, out: Path, force: bool, tensorboard: bool = True) -> dict:
        opts = RunOptions(out=str(out), force=force, rrd=self.record, quiet=self.progress is False,
                          tensorboard=tensorboard)
        self.summary = launch(JOB, self.cfg, opts)
        methods = list(self.summary["methods"])
        data = results.read_curves(out / "curves.csv", methods=methods)
        self.curves = np.stack([data[m][1] for m in methods])  # (methods, seeds, evals), as the evaluator's
        return self.summary


def redraw(run: results.Run) -> tuple[list[Path], list[str]]:
    """curves.png and visitation.png again from curves.csv, summary.json and .visits.npy."""
    p = run.folder
    c = results.config_of(EvaluateConfig, run)
    results.need(p, "curves.csv")
    world = results.world_of(c.env, p)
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
        subgoals = results.states_of(world, summary["subgoals"][0])
        e_vis = [float(r) for r in summary["visitation"]["ratios"]]
        draw(p, world, c, curves, steps, visits, subgoals, e_vis)
        return [p / "curves.png", p / "visitation.png"], []
    # Only the curves: the job's draw into a scratch folder (with a blank visitation), curves.png kept.
    with tempfile.TemporaryDirectory(dir=p, prefix=".plot") as tmp:
        draw(Path(tmp), world, c, curves, steps, np.zeros((1, world.nstate)), [], [1.0])
        shutil.copyfile(Path(tmp) / "curves.png", Path(tmp) / "keep.png")
        os.replace(Path(tmp) / "keep.png", p / "curves.png")
    return [p / "curves.png"], [f"{p}: visitation.png not redrawn: {why}"]


def check_resume(p: Prepared, out: Path):
    """A kept discovery must have been made with this run's settings and map (read, not used)."""
    if not isinstance(p, evaluate_gym.Prepared) and (Path(out) / DISCOVERY).exists():
        FoundOptions.load(Path(out) / DISCOVERY, p.discovery_fingerprint)


def headline(summary: dict) -> dict:
    """A sweep's results.csv columns of an evaluate run: each method's AUC, first and last mean
    return and their standard errors."""
    out = {}
    for m, r in summary["methods"].items():
        for key in ("auc", "first", "last"):
            out[f"{m}.{key}"] = r[key]["mean"]
            out[f"{m}.{key}_se"] = r[key]["se"]
    return out


# ---------------------------------------------------------------- what warp-sro compare reports of a run


def numbers_of(s: dict):
    """Per method: AUC, first and last return."""
    for m, r in (s.get("methods") or {}).items():
        yield m, r.get("label", LABELS.get(m, m)), {k: numbers.per_seed(r.get(k)) for k in ("auc", "first", "last")}


COMPARE = numbers.Rule(numbers_of, {"auc": "AUC", "first": "first", "last": "last"}, curves=True,
                       note="AUC: the mean return over the evaluations; first, last: the return (greedy, mean over "
                            "pairs) at the first and the last evaluation.")


JOB = Job(name="evaluate", compare=COMPARE, config=EvaluateConfig,
          prepare=prepare, execute=execute, out=OUT, redraw=redraw, outputs=("curves.csv", "summary.json"), resumable=True,
          sharded=True, aliases=PROTOCOL_ALIASES, check_resume=check_resume, headline=headline)
