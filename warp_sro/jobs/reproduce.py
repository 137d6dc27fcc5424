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

from warp_sro import figures, files, interrupts, results, runfolder
from warp_sro.config import to_jsonable
from warp_sro.evaluate import METHODS, EvaluateConfig, ProtocolConfig
from warp_sro.jobs import RunOptions, say
from warp_sro.jobs import evaluate as ev_job
from warp_sro.painter import Painter
from warp_sro.paper import PAPER
from warp_sro.reproduce import CLAIM, verdicts

OUT = "runs/reproduce"
RESUMABLE = True
SHARDED = True  # --workers N: each grid's learners split over N Ray workers
ALIASES = ev_job.PROTOCOL_ALIASES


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
        from warp_sro.paper import protocol

        proto = protocol(grid)
        return EvaluateConfig(**shared, env=grid, steps=max(int(round(proto.steps * self.steps_scale)), self.evals),
                              k=max(1, int(round(proto.k * self.k_scale))), e=self.e, eval_horizon=self.eval_horizon)


@dataclasses.dataclass
class Prepared:
    cfg: Config
    grids: dict  # grid -> ev_job.Prepared
    device: str


def prepare(cfg: Config) -> Prepared:
    from warp_sro.config import ConfigError, check_float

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
    from warp_sro.config import differences

    status = runfolder.read_status(gdir) or {}
    if opts.resume and status.get("state") == "complete" and (gdir / "summary.json").exists():
        say(opts, f"{gp.cfg.env}: finished earlier, kept")
        return json.loads((gdir / "summary.json").read_text())
    mode = "resume" if opts.resume and (gdir / "config.json").exists() else "new"
    folder = stack.enter_context(runfolder.RunFolder(gdir, "reproduce", mode))
    if mode == "new":
        folder.start(runfolder.config_record("evaluate", gp.cfg, gp.device, dataclasses.asdict(opts)))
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
    # Every figure (each grid's two, figure4c) is drawn off the training's path (Painter).
    with Painter(Painter.workers_for(p.device, ev_job.FIGURES * len(p.grids) + 1)) as painter:
        results, total = _train(p, folder, opts, painter)
        v = verdicts(results)
        files.write_text(out / "report.md", report(results, v, total))
        files.write_json(out / "verdicts.json", v)
        draw_figure4c(painter, out, list(results))
    say(opts, f"wrote {out / 'report.md'}")
    return {"grids": results, "verdicts": v, "seconds": total}


def _train(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions, painter: Painter) -> tuple[dict, float]:
    """Every grid's discovery, training and evaluation: (the grids' summaries, seconds)."""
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
            if ev_job._ray_init(opts.address, opts.workers):  # one Ray for every grid
                import ray

                stack.callback(ray.shutdown)
            ev_job.discover_many(list(runs.values()))  # every grid's discovery at once, a worker each
            for g, r in runs.items():
                results[g] = r.execute()
                interrupts.STOP.check(f"after {g}")
        elif runs:
            results.update(_train_together(runs, out))
    for g in p.grids:
        if g in runs:
            ev_job.print_summary(results[g], p.grids[g].cfg, out / g, opts)
    return {g: results[g] for g in p.grids}, time.perf_counter() - t0


def _train_together(runs: dict, out: Path) -> dict:
    """The grids' training in one process, each grid joining as soon as its option discovery (and
    evaluator) is ready, the costliest grid first: on a GPU its training runs while the next
    grids' discovery does, and a finished grid's outputs are written while the others train.
    Returns the grids' summaries; on a stop, every started grid is checkpointed at a safe point."""
    from warp_sro.evaluate import Together, learner_cost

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


def draw_figure4c(painter: Painter, out: Path, grids: list[str]):
    """figure4c.png: a panel per grid, from the grids' curves.csv."""
    painter.draw(figures.curve_panels, {g: {METHODS[m].label: xy for m, xy in results.read_curves(out / g / "curves.csv").items()}
                                  for g in grids}, out / "figure4c.png")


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
            lines.append(f"| {r['label']} | {r['auc']['mean']:.3f} ± {r['auc']['se']:.3f} | "
                         f"{r['first']['mean']:.3f} ± {r['first']['se']:.3f} | "
                         f"{r['last']['mean']:.3f} ± {r['last']['se']:.3f} |")
        lines += ["", f"Best AUC: {METHODS[v[g]['best_auc']].label}; best first evaluation: "
                      f"{METHODS[v[g]['best_first']].label}. (± is one standard error over seeds.)"]
        for key, what in (("auc", "AUC"), ("first", "first evaluation")):
            mg = v[g].get(f"sr_ae_margin_{key}")
            if mg:
                lines.append(f"SR-AE minus {METHODS[mg['vs']].label} ({what}, paired over seeds): {mg['mean']:+.3f} ± "
                             f"{mg['se']:.3f}, {'a clear difference' if mg['clear'] else 'within 2 standard errors'}.")
        lines += ["", f"![curves]({g}/curves.png)", "", f"![visitation]({g}/visitation.png)", ""]
    lines += [f"Total wall time: {total_seconds:.1f} s.", ""]
    return "\n".join(lines)
