"""``warp-sro evaluate``: the paper's evaluation on one grid, into a run folder.

Files: config.json, status.json, discovery.npz (the option sets, so a resumed run does not
rediscover them), checkpoint.npz (while unfinished), curves.csv, metrics.csv, summary.json,
curves.png, visitation.png, run.rrd (+ run.2.rrd, ... after resumes: one recording, in segments).

Exactness: a checkpoint holds every learner array and the step counter, written at safe points
(every ``checkpoint_every`` evaluations, and when SIGINT/SIGTERM stops the run); training does not
depend on where it was split, so a resumed run ends byte-identical to an uninterrupted one.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import time
import uuid
from pathlib import Path

import numpy as np

from warp_sro import device as _device
from warp_sro import figures, files, gridworld, interrupts, results, runfolder
from warp_sro import recording as rec
from warp_sro.config import to_jsonable
from warp_sro.evaluate import (
    METHODS,
    EvaluateConfig,
    Evaluator,
    OptionSet,
    boundaries,
    curve_point,
    exploration_visits,
    learner_cost,
    option_share,
    shards,
    summarise,
    visitation_metrics,
)
from warp_sro.jobs import RunOptions, progress_flag, say
from warp_sro.painter import Painter
from warp_sro.pipeline import Discovery, discover, eigen_subgoals
from warp_sro.sr import exact_sr, sr_error

Config = EvaluateConfig
OUT = "runs/evaluate"
RESUMABLE = True
SHARDED = True  # --workers N: the learners split over N Ray workers
# Earlier flag names -> today's.
PROTOCOL_ALIASES = {
    "--lr": "--smdp.lr", "--gamma": "--smdp.gamma", "--eps-start": "--smdp.eps-start", "--eps-end": "--smdp.eps-end",
    "--train-horizon": "--smdp.train-horizon",
    "--sr-gamma": "--sr.gamma", "--sr-alpha": "--sr.alpha", "--sr-alpha-final": "--sr.alpha-final",
    "--sr-updates": "--sr.updates", "--sr-walkers": "--sr.walkers",
    "--option-lr": "--options.lr", "--option-gamma": "--options.gamma", "--option-steps": "--options.steps",
    "--option-walkers": "--options.walkers", "--kmeans-restarts": "--kmeans.restarts",
}
ALIASES = PROTOCOL_ALIASES
CHECKPOINT = "checkpoint.npz"
DISCOVERY = "discovery.npz"


@dataclasses.dataclass
class Outcome:
    """What a finished evaluation hands to the outputs: curves (methods, seeds, evals), the share
    of decisions that were options per method, and the number of learners."""

    curves: np.ndarray
    share: np.ndarray
    learners: int


@dataclasses.dataclass
class Prepared:
    cfg: EvaluateConfig  # resolved: no None left
    world: gridworld.GridWorld
    device: str


def prepare(cfg: EvaluateConfig) -> Prepared:
    cfg.validate()
    world = gridworld.load(cfg.env)
    cfg.validate(world)
    dev = _device.get(cfg.device)
    resolved = cfg.resolved(world)
    resolved.validate(world)
    return Prepared(resolved, world, str(dev))


def option_sets(found: Discovery) -> dict[str, OptionSet]:
    """The SR-options (with their cluster sizes, for AE) and the Eigen-options of every seed."""
    return {"sr": OptionSet.from_options(found.options, found.subgoals.sizes),
            "eigen": OptionSet.from_options(found.eigen_options)}


def _discovery_arrays(found: Discovery) -> dict:
    return {"sr_policy": found.options.policy, "sr_beta": found.options.beta, "sizes": found.subgoals.sizes,
            "subgoals": found.subgoals.states, "eigen_policy": found.eigen_options.policy,
            "eigen_beta": found.eigen_options.beta, "eigen_subgoals": eigen_subgoals(found.eigen_options),
            "sr_error": found.sr_error, "seconds": np.array([found.seconds.get(k, 0.0) for k in
                                                             ("sr", "kmeans", "options")])}


def _sets_from_arrays(d: dict) -> dict[str, OptionSet]:
    sizes = d["sizes"].astype(np.float64)
    return {"sr": OptionSet(d["sr_policy"], d["sr_beta"], (sizes / sizes.mean(axis=1, keepdims=True)).astype(np.float32)),
            "eigen": OptionSet(d["eigen_policy"], d["eigen_beta"], np.ones(d["eigen_policy"].shape[:2], np.float32))}


def discover_sets(p: Prepared, progress=None, with_sr: bool = False, stop=None) -> dict:
    """Option discovery for every seed (SR-options and Eigen-options) as the arrays the
    evaluation needs (and the SR itself with ``with_sr``)."""
    c = p.cfg
    found = discover(p.world, c.k, c.sr, c.kmeans, c.options, nworld=c.seeds, seed=c.seed, device=p.device,
                     eigen_options=True, progress=progress, stop=stop)
    return {**_discovery_arrays(found), **({"sr": found.sr} if with_sr else {})}


class Run:
    """One evaluate run in a folder: discovery (cached), the evaluator, checkpoints, outputs."""

    def __init__(self, p: Prepared, folder: runfolder.RunFolder, opts: RunOptions, painter: Painter,
                 label: str = "evaluate"):
        """painter: where the figures are drawn (the caller waits for them)."""
        self.p, self.folder, self.opts, self.label = p, folder, opts, label
        self.out = folder.out
        self.seconds = {}
        self.painter = painter
        self.visited = None  # Figure 4b's exploration (visits, metrics, ratios), from start_figures

    # -- checkpoint
    def _fingerprint(self) -> str:
        return json.dumps(to_jsonable(self.p.cfg), sort_keys=True)

    def save_checkpoint(self, ev: Evaluator, recording_id: str, wait: bool = False, after=None, state=None):
        """Write a checkpoint in the background (off the training's critical path; atomically, so a
        kill mid-write keeps the previous one): the learners' state copied into the host buffers
        they keep (``SMDPLearners.snapshot``: no allocation, page-locked on a GPU), now (a
        consistent point: nothing queued), or ``state``, the one kept for the evaluation just read
        (``Evaluator.checkpoint_after``). ``after``: the Future of the metrics' fsync (``RunLog.flush``), queued before this
        write; the checkpoint is written only if it succeeded."""
        self.wait_writes()  # the previous write still reads the buffers this copy fills
        snap, own = state if state is not None else ev.snapshot()
        d = {**own, "config": np.array(self._fingerprint()), "recording_id": np.array(recording_id)}

        def write():
            if after is not None:
                after.result()  # done (the writer runs in order); a failed fsync fails this write
            arrays = snap.arrays()  # waits for the snapshot's copy (on a GPU), here, not on the training's thread
            files.save_npz(self.out / CHECKPOINT, compressed=False, **arrays, **d)

        self._write = files.in_background(write)
        if wait:
            self.wait_writes()

    def wait_writes(self):
        w, self._write = getattr(self, "_write", None), None
        if w is not None:
            w.result()  # re-raises a failed write (e.g. a full disk)

    def load_checkpoint(self, ev: Evaluator) -> str:
        fix = (f"delete it to restart the training from the beginning (warp-sro evaluate --resume --out "
               f"{self.out}), or start again with --force")
        d = files.load_npz(self.out / CHECKPOINT, "the checkpoint", fix)
        if "config" not in d or str(d["config"]) != self._fingerprint():
            from warp_sro.config import differences

            try:
                then = json.loads(str(d.get("config", "{}")))
                diff = ", ".join(k for k, _, _ in differences(then, to_jsonable(self.p.cfg)))
            except ValueError:
                diff = "unknown"
            raise runfolder.RunFolderError(f"the checkpoint {self.out / CHECKPOINT} was written with other settings than "
                                       f"config.json ({diff}); restore config.json, or {fix}")
        try:
            ev.load_state_dict(d)
        except (KeyError, ValueError) as err:
            raise runfolder.RunFolderError(f"the checkpoint {self.out / CHECKPOINT} does not fit this run ({err}); {fix}") \
                from None
        return str(d["recording_id"])

    # -- the run
    def resume_command(self, flags: str = "") -> str:
        """How to continue this run: its own job's --resume (a reproduce grid's is reproduce's, on
        the reproduce folder)."""
        out = self.folder.out if self.folder.job == "evaluate" else self.out.parent
        return f"warp-sro {self.folder.job} --resume {flags + ' ' if flags else ''}--out {out}"

    def discovery(self) -> dict:
        path = self.out / DISCOVERY
        if path.exists():  # found earlier, or by discover_many (which keeps its time in self.seconds)
            return files.load_npz(path, "the option discovery", "delete it and resume to rediscover the options")
        say(self.opts, f"{self.p.cfg.env}: option discovery for {self.p.cfg.seeds} seeds")
        try:
            d = discover_sets(self.p, progress_flag(self.opts), stop=interrupts.STOP)
        except interrupts.Interrupted as err:
            raise interrupts.Interrupted(f"{err.message} during option discovery: nothing to keep yet; "
                                    f"{self.resume_command()} starts it again") from None
        files.save_npz(path, **d)
        return d

    def execute(self) -> dict:
        if self.opts.workers > 1:
            return self.execute_sharded()
        self.begin()
        return self.end(self.ev.run(self.on_eval, stop=interrupts.STOP))

    def start_figures(self, found: dict):
        """Figure 4b (the exploration visits: option discovery's result, so before the training)
        and its figure, drawn while the training runs."""
        t = time.perf_counter()
        self.visited = visitation(self.p, found)
        self.seconds["visitation"] = time.perf_counter() - t
        visits, _, e_vis = self.visited
        draw_visitation(self.painter, self.out, self.p.world, visits, found["subgoals"][0], e_vis)

    def begin(self):
        """Discovery (or its cache), the evaluator, the checkpoint, the log and the progress bar."""
        c = self.p.cfg
        t = time.perf_counter()
        self.found = self.discovery()
        self.seconds["discovery"] = time.perf_counter() - t
        self.ev = ev = Evaluator(self.p.world, c, _sets_from_arrays(self.found), self.p.device)
        ev.keep_snapshots(c.checkpoint_every, before=self.wait_writes)
        self.start_figures(self.found)
        self.recording_id = str(uuid.uuid4())
        resumed = (self.out / CHECKPOINT).exists()
        if resumed:
            self.recording_id = self.load_checkpoint(ev)
            say(self.opts, f"resuming {self.out} after evaluation {ev.evals_done}/{c.evals}")
        self.log = self._log(self.recording_id, ev.evals_done if resumed else 0)
        self.steps0 = ev.learners.steps_done
        from warp_sro.loops import Progress

        self.bar = Progress(c.evals, f"{c.env} {self.label}", progress_flag(self.opts), unit="evals")
        self.bar.update(ev.evals_done)

    def on_eval(self, i: int):
        c, ev, log = self.p.cfg, self.ev, self.log
        self.bar.update(i + 1)
        log.time(int(boundaries(c)[i]), "train_step")
        for j, m in enumerate(c.methods):
            log.scalar(f"{rec.EVAL_RETURN}/{m}", float(ev.curves[j, :, i].mean()))
        state = ev.checkpoint_after(i)  # kept right after evaluation i (every checkpoint_every)
        if state is not None:
            self.save_checkpoint(ev, self.recording_id, after=log.flush(), state=state)
            self.write_curves(ev.curves, ev.evals_done)

    def end(self, finished: bool) -> dict:
        """After the loop: on a stop, the checkpoint (and Interrupted); else the outputs."""
        c, ev = self.p.cfg, self.ev
        self.bar.close()
        if not finished:
            self.save_checkpoint(ev, self.recording_id, wait=True)
            self.write_curves(ev.curves, ev.evals_done)
            self.log.close()
            raise interrupts.Interrupted(
                f"stopped after evaluation {ev.evals_done}/{c.evals} at training step {ev.learners.steps_done:,}; "
                f"the checkpoint is saved; continue with: {self.resume_command()}")
        self.seconds["training"] = ev.train_seconds
        trained = ev.learners.steps_done - self.steps0
        rate = len(ev.spec) * trained / max(ev.train_seconds, 1e-9)
        self.write_curves(ev.curves, ev.evals_done)
        summary = self.finish(Outcome(ev.curves, ev.option_share(), len(ev.spec)), self.found, self.log, rate)
        self.wait_writes()
        (self.out / CHECKPOINT).unlink(missing_ok=True)
        return summary

    # -- many workers
    def execute_sharded(self) -> dict:
        """The learners split into ``workers`` contiguous shards, each trained and evaluated by a Ray
        task (one CPU core, or a GPU or a share of one); option discovery runs once, here, and
        reaches the tasks through Ray's object store. Each shard checkpoints into this folder
        (``checkpoint.shard-I-of-N.npz``) and stops at a safe point when the run is interrupted;
        merged in learner order, the returns give the bytes of a one-process run."""
        import ray

        c, n = self.p.cfg, self.opts.workers
        t = time.perf_counter()
        found = self.discovery()
        self.seconds.setdefault("discovery", time.perf_counter() - t)
        self.start_figures(found)
        total = len(c.methods) * c.seeds * c.pairs
        parts = shards(total, n, learner_cost(c))
        stale = [f.name for f in self.out.glob("checkpoint.shard-*.npz") if not f.name.endswith(f"-of-{len(parts)}.npz")]
        if stale or (self.out / CHECKPOINT).exists():
            raise runfolder.RunFolderError(f"{self.out} holds checkpoints of another number of workers "
                                       f"({', '.join(stale) or CHECKPOINT}); resume with the --workers it ran with")
        recording_id = str(uuid.uuid4())
        stop_file = self.out / ".stop"
        stop_file.unlink(missing_ok=True)
        started = _ray_init(self.opts.address, len(parts))
        try:
            gpu = self.p.device.startswith("cuda")
            ngpu = int(ray.cluster_resources().get("GPU", 0)) if gpu else 0
            per_task = {"num_cpus": 1, "num_gpus": (1 if ngpu >= len(parts) else 1 / len(parts)) if gpu else 0}
            task = ray.remote(**per_task)(_run_shard)
            found_ref = ray.put(found)
            cfg_d = to_jsonable(c)
            t0 = time.perf_counter()
            refs = [task.remote(cfg_d, found_ref, part, str(self.out / f"checkpoint.shard-{i}-of-{len(parts)}.npz"),
                                str(stop_file), "cuda:0" if gpu else "cpu")
                    for i, part in enumerate(parts)]
            pending = list(refs)
            while pending:
                _, pending = ray.wait(pending, timeout=0.2)
                if interrupts.STOP() and not stop_file.exists():
                    stop_file.touch()  # the shards poll it at their safe points
            results = ray.get(refs)
            wall = time.perf_counter() - t0
        finally:
            stop_file.unlink(missing_ok=True)
            if started:
                ray.shutdown()
        done = min(r["evals_done"] for r in results)
        if any(not r["finished"] for r in results):
            raise interrupts.Interrupted(f"stopped with every shard checkpointed (evaluation {done}/{c.evals} or later); "
                                    f"continue with: {self.resume_command(f'--workers {len(parts)}')}")
        merged = merge_returns([r["returns"] for r in results], c)
        dec = np.concatenate([r["decisions"] for r in results])
        picks = np.concatenate([r["picks"] for r in results])
        self.seconds["training"] = wall
        rate = total * c.steps / max(wall, 1e-9)
        log = self._log(recording_id, 0)
        bounds = boundaries(c)
        for i in range(c.evals):
            log.time(int(bounds[i]), "train_step")
            for j, m in enumerate(c.methods):
                log.scalar(f"{rec.EVAL_RETURN}/{m}", float(merged[j, :, i].mean()))
        self.write_curves(merged, c.evals)
        summary = self.finish(Outcome(merged, option_share(dec, picks, len(c.methods)), total), found, log, rate)
        summary["workers"] = len(parts)
        files.write_json(self.out / "summary.json", summary)
        for f in self.out.glob("checkpoint.shard-*.npz"):
            f.unlink()
        return summary

    def _log(self, recording_id: str, evals_done: int) -> rec.RunLog:
        """The run's log: metrics.csv and the recording (a resumed run's recording is a new
        segment of the same recording; rows after the checkpoint are dropped from metrics.csv)."""
        resumed = evals_done > 0 or (self.out / CHECKPOINT).exists()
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
        log = rec.RunLog(self.out / "metrics.csv", recording)
        if resumed:
            log.truncate_after("train_step", int(boundaries(self.p.cfg)[evals_done - 1]) if evals_done else 0)
        return log

    def curves_csv(self, curves: np.ndarray, evals_done: int) -> str:
        c = self.p.cfg
        bounds = boundaries(c)
        buf = io.StringIO()
        w = csv.writer(buf)  # "\r\n" rows, as earlier versions wrote
        w.writerow(["method", "seed", "eval", "step", "return"])
        for j, m in enumerate(c.methods):
            for s in range(c.seeds):
                for i in range(evals_done):
                    w.writerow([m, s, i, int(bounds[i]), f"{curves[j, s, i]:.6f}"])
        return buf.getvalue()

    def write_curves(self, curves: np.ndarray, evals_done: int):
        files.write_text(self.out / "curves.csv", self.curves_csv(curves, evals_done))

    def finish(self, outcome: Outcome, found: dict, log: rec.RunLog, rate: float) -> dict:
        c, world = self.p.cfg, self.p.world
        visits, vis, e_vis = self.visited
        summary = summary_of(c, world, outcome, found, vis, rate, self.seconds, self.p.device)
        files.write_json(self.out / "summary.json", summary)
        draw_curves(self.painter, self.out, c, outcome.curves, boundaries(c))
        for i, r in enumerate(e_vis):
            log.heatmap(f"{rec.VISITATION}/ratio_{r:g}", world.to_grid(np.log1p(visits[i])), static=True)
        np.save(self.out / ".visits.npy", visits)  # for `warp-sro plot` (redraws without rerunning)
        log.close()
        return summary


def visitation(p: Prepared, found: dict):
    """Figure 4b's exploration visits with seed 0's SR-options at options : actions = 1 : 1, 1 : e
    and 1 : 500: (visits (3, nstate), their metrics, the ratios)."""
    c = p.cfg
    e_vis = [1.0, c.e, 500.0]
    visits = exploration_visits(p.world, _sets_from_arrays(found)["sr"], e_vis, steps=2000, walkers=256,
                                horizon=100, seed=c.seed, device=p.device)
    vis = visitation_metrics(p.world, visits, found["subgoals"][0])
    vis["ratios"] = e_vis
    return visits, vis, e_vis


def _ray_init(address: str | None, workers: int) -> bool:
    """Start (or join) Ray for the shards; True when this call started it."""
    import ray

    if ray.is_initialized():
        return False
    kw = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    if address:
        ray.init(address=address, **kw)
    else:
        import os

        ray.init(num_cpus=max(workers, os.cpu_count() or 1), **kw)
    return True


def _run_shard(cfg_d: dict, found: dict, shard: tuple[int, int], checkpoint: str, stop_file: str, device: str) -> dict:
    """One shard in a Ray worker: train and evaluate learners shard[0]..shard[1]-1, resuming from and
    writing its checkpoint; stops at a safe point once ``stop_file`` exists."""
    from warp_sro.config import from_dict

    cfg = from_dict(EvaluateConfig, cfg_d)
    cfg.device = device
    world = gridworld.load(cfg.env)
    ev = Evaluator(world, cfg, _sets_from_arrays(found), device, shard=shard)
    path, stop = Path(checkpoint), Path(stop_file)
    if path.exists():
        ev.load_state_dict(files.load_npz(path, "the shard checkpoint", "delete it to restart that shard"))

    def checkpoint(state=None):
        snap, own = state if state is not None else ev.snapshot()
        files.save_npz(path, compressed=False, **snap.arrays(), **own)

    ev.keep_snapshots(cfg.checkpoint_every)  # each written (synchronously) before the next is taken

    def on_eval(i):
        state = ev.checkpoint_after(i)
        if state is not None:
            checkpoint(state)

    finished = ev.run(on_eval, stop=stop.exists)
    if not finished:
        checkpoint()
    dec, picks = ev.decision_counts()
    return {"returns": ev.returns, "decisions": dec, "picks": picks, "finished": finished,
            "evals_done": ev.evals_done, "seconds": ev.train_seconds}


def _discover_task(cfg_d: dict, device: str) -> dict:
    """One run's option discovery in a Ray worker (the computation of discover_sets, so its bytes)."""
    from warp_sro.config import from_dict

    cfg = from_dict(EvaluateConfig, cfg_d)
    cfg.device = device
    return discover_sets(Prepared(cfg, gridworld.load(cfg.env), device), with_sr=True)


def discover_many(runs: list[Run]) -> None:
    """The option discovery of several sharded runs (reproduce's grids) at once, a Ray task each
    (one CPU core, or a share of the GPU), largest map first; each result is cached in its run's
    folder (discovery.npz), where Run.execute_sharded finds it. Ray must be running."""
    import ray

    todo = sorted((r for r in runs if not (r.out / DISCOVERY).exists()), key=lambda r: -r.p.world.nstate)
    if len(todo) < 2:
        return
    gpu = todo[0].p.device.startswith("cuda")
    task = ray.remote(num_cpus=1, num_gpus=1 / len(todo) if gpu else 0)(_discover_task)
    t0 = time.perf_counter()
    for r in todo:
        say(r.opts, f"{r.p.cfg.env}: option discovery for {r.p.cfg.seeds} seeds (a Ray task)")
    pending = {task.remote(to_jsonable(r.p.cfg), "cuda:0" if gpu else "cpu"): r for r in todo}
    while pending:
        done, _ = ray.wait(list(pending), timeout=0.2)
        for ref in done:
            r = pending.pop(ref)
            d = ray.get(ref)
            # The SR error again, here: its float64 sums (the inverse, the norms) follow BLAS's thread
            # count, which Ray sets to 1 in a worker; computed here they have a one-process run's bits.
            d["sr_error"] = sr_error(d.pop("sr"), exact_sr(r.p.world, r.p.cfg.sr.gamma))
            files.save_npz(r.out / DISCOVERY, **d)
            r.seconds["discovery"] = time.perf_counter() - t0  # from the start: the wall time it cost the run
        if pending and interrupts.STOP():
            for ref in pending:
                ray.cancel(ref, force=True)
            raise interrupts.Interrupted(f"stopped during option discovery ({', '.join(r.p.cfg.env for r in pending.values())}"
                                    " not found yet; the rest is kept); continue with --resume")


def merge_returns(returns: list[np.ndarray], cfg: EvaluateConfig) -> np.ndarray:
    """Shards' returns (evals, learners of the shard), in learner order -> curves (methods, seeds,
    evals), computed exactly as one process computes them."""
    full = np.concatenate(returns, axis=1)
    curves = np.full((len(cfg.methods), cfg.seeds, cfg.evals), np.nan)
    for i in range(cfg.evals):
        curves[:, :, i] = curve_point(full[i], cfg)
    return curves


def summary_of(c: EvaluateConfig, world, outcome: Outcome, found: dict, vis: dict, rate: float, seconds: dict,
               device: str) -> dict:
    """The summary: a pure function of the results."""
    methods = summarise(outcome.curves, c.methods)
    for j, m in enumerate(c.methods):
        methods[m]["option_share_of_decisions"] = float(outcome.share[j])
    return {
        "env": c.env, "methods": methods, "visitation": vis,
        "learners": outcome.learners, "learner_steps_per_s": rate,
        "seconds": seconds, "device": device, "eval_horizon": c.eval_horizon, "steps": c.steps,
        "sr_error": np.asarray(found["sr_error"]).tolist(),
        "subgoals": [world.cells[g].tolist() for g in found["subgoals"]],
        "eigen_subgoals": [world.cells[g].tolist() for g in found["eigen_subgoals"]],
    }


FIGURES = 2  # an evaluate run's figures: visitation.png and curves.png


def draw(out: Path, world, c: EvaluateConfig, curves: np.ndarray, bounds, visits, subgoals, e_vis):
    """Both figures of an evaluate run, here (``warp-sro plot``)."""
    with Painter() as painter:
        draw_visitation(painter, out, world, visits, subgoals, e_vis)
        draw_curves(painter, out, c, curves, bounds)


def draw_visitation(painter: Painter, out: Path, world, visits, subgoals, e_vis):
    painter.draw(figures.visitation, world, visits, subgoals, [f"options : actions = 1 : {r:g}" for r in e_vis],
                 out / "visitation.png")


def draw_curves(painter: Painter, out: Path, c: EvaluateConfig, curves: np.ndarray, bounds):
    labels = [METHODS[m].label for m in c.methods]
    mean = curves.mean(axis=1)
    se = curves.std(axis=1, ddof=1) / np.sqrt(c.seeds) if c.seeds > 1 else np.zeros_like(mean)
    painter.draw(figures.curve, bounds, {lab: mean[j] for j, lab in enumerate(labels)}, out / "curves.png",
                 "training steps", "return (greedy, mean over pairs)",
                 f"{c.env}: {c.pairs} pairs x {c.seeds} seeds (band: +-1 s.e. over seeds)",
                 bands={lab: (mean[j] - se[j], mean[j] + se[j]) for j, lab in enumerate(labels)})


def execute(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions) -> dict:
    with Painter(Painter.workers_for(p.device, FIGURES)) as painter:
        summary = Run(p, folder, opts, painter).execute()
    print_summary(summary, p.cfg, folder.out, opts)
    return summary


def print_summary(summary: dict, c: EvaluateConfig, out, opts: RunOptions):
    if opts.quiet:
        return
    print(f"{c.env}: {len(c.methods)} methods x {c.seeds} seeds x {c.pairs} pairs = {summary['learners']} learners, "
          f"{c.steps:,} steps, {c.evals} evaluations (horizon {c.eval_horizon}), device {summary['device']}")
    print(f"{'method':<14} {'AUC':>14} {'first':>14} {'last':>14}")
    for m, r in summary["methods"].items():
        print(f"{r['label']:<14} {r['auc']['mean']:>8.3f}+-{r['auc']['se']:<5.3f} {r['first']['mean']:>8.3f}+-"
              f"{r['first']['se']:<5.3f} {r['last']['mean']:>8.3f}+-{r['last']['se']:<5.3f}")
    s = summary["seconds"]
    print(f"time: discovery {s['discovery']:.1f} s, training+evaluation {s['training']:.1f} s "
          f"({summary['learner_steps_per_s']:.3g} learner-steps/s), visitation {s['visitation']:.1f} s")
    print(f"wrote {out}/")


class Evaluation:
    """The evaluate job from Python (notebooks): ``Evaluation(cfg).run()`` returns the summary.

    out None: in memory, no file is written (``curves`` and ``summary`` are attributes);
    otherwise ``out`` is a run folder, created (parents too), locked and filled as by
    ``warp-sro evaluate --out``. ``sets`` and ``methods`` add option sets and methods of your own
    (see ``warp_sro.evaluate.run_evaluation``)."""

    def __init__(self, cfg: EvaluateConfig, out=None, device=None, record: bool = True, progress: bool | None = None):
        self.cfg = dataclasses.replace(cfg, device=str(device)) if device is not None else cfg
        self.out = None if out is None else Path(out)
        self.record, self.progress = record, progress
        self.curves = self.summary = None

    def run(self, force: bool = False) -> dict:
        from warp_sro import jobs

        if self.out is not None:
            opts = RunOptions(out=str(self.out), force=force, rrd=self.record, quiet=self.progress is False)
            self.summary = jobs.launch("evaluate", self.cfg, opts)
            self.curves = results.read_curves(self.out / "curves.csv")
            return self.summary
        p = prepare(self.cfg)
        found = discover_sets(p, self.progress)
        ev = Evaluator(p.world, p.cfg, _sets_from_arrays(found), p.device)
        ev.run()
        _, vis, _ = visitation(p, found)
        rate = len(ev.spec) * ev.learners.steps_done / max(ev.train_seconds, 1e-9)
        self.curves = ev.curves
        self.summary = summary_of(p.cfg, p.world, Outcome(ev.curves, ev.option_share(), len(ev.spec)), found, vis,
                                  rate, {"training": ev.train_seconds}, p.device)
        return self.summary
