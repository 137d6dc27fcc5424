"""``warp-sro evaluate --gym ENV_ID``: the paper's evaluation on a finite gymnasium env
(``warp_sro.tabular.finite_evaluate``) into the files a map's evaluate run writes: curves.csv (the
mean discounted greedy return over starts, per method, seed and evaluation), summary.json (per
method AUC, first and last return, their undiscounted twins, the real env's check, the option sets'
sub-goals, the task: exact or empirical, successors per (s, a), samples per (s, a)), returns.npz
(every learner's return; ``goals`` -1: an env has its own), curves.png, metrics.csv, TensorBoard
and run.rrd. Called by ``warp_sro.jobs.evaluate`` when its config names ``gym``.

``--workers N`` splits the learners over N Ray tasks (the same returns as one process); a stopped
run keeps no checkpoint and is run again whole on --resume (seconds: nothing is lost but that time)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from warp_sro.analysis import stats
from warp_sro.base import device as _device
from warp_sro.base.config import ConfigError
from warp_sro.figures.painter import Painter
from warp_sro.jobs import RunOptions, run_log, say, warn
from warp_sro.jobs.evaluate_files import RETURNS, as_written, curves_csv, write_returns
from warp_sro.jobs.subgoals_gym import Prepared, inspect_env, parse_kwargs, where
from warp_sro.runs import files, interrupts, runfolder, sharding
from warp_sro.runs import recording as rec
from warp_sro.tabular import finite_evaluate as fe
from warp_sro.tabular.evaluate import METHODS, EvaluateConfig, Learners, shards, summarise

# The settings a grid takes from the paper (None in the config), on a gymnasium env.
GYM_DEFAULTS = {"k": 4, "e": 10.0, "steps": 50_000, "eval_horizon": 200}


def prepare(cfg: EvaluateConfig) -> Prepared:
    """Check the settings and the env (its spaces, k) before anything is written."""
    cfg.validate_protocol()
    cfg.finite.validate()
    kwargs = parse_kwargs(cfg.gym_kwargs)
    c = dataclasses.replace(cfg, **{f: GYM_DEFAULTS[f] if getattr(cfg, f) is None else getattr(cfg, f)
                                    for f in GYM_DEFAULTS})
    c.validate()
    nstate, nactions, layout, digest = inspect_env(c.gym, kwargs, c.gym_kwargs)
    if c.k > nstate:
        raise ConfigError("k", c.k, f"must be <= the {nstate} states of {c.gym}")
    return Prepared(c, kwargs, nstate, nactions, digest, layout, str(_device.get(c.device)))


def execute(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions) -> dict:
    c, out = p.cfg, folder.out
    recording = rec.Recording(out / "run.rrd", "warp_sro_evaluate", views=[
        ("series", rec.EVAL_RETURN, "return (mean over starts and seeds)")]) if opts.rrd else None
    log = run_log(out, recording, opts, "evaluate")
    bounds = np.round(np.arange(1, c.evals + 1) * c.steps / c.evals).astype(np.int64)

    def on_eval(i, curves):  # curves (i + 1, methods, seeds)
        log.time(int(bounds[i]), "train_step")
        for j, m in enumerate(c.methods):
            log.scalar(f"{rec.EVAL_RETURN}/{m}", float(curves[i, j].mean()))
        if interrupts.STOP() and i + 1 < c.evals:  # a safe point: nothing is kept (seconds of work)
            log.close()
            raise interrupts.Interrupted(f"stopped after evaluation {i + 1}/{c.evals}; a --gym evaluation keeps no "
                                         f"checkpoint: warp-sro evaluate --resume --out {out} runs it again")

    say(opts, f"{c.gym}: option discovery for {c.seeds} seeds, then {len(Learners.of(c)):,} learners")
    t0 = time.perf_counter()
    if opts.workers > 1:
        run = sharded(p, opts, on_eval)
    else:
        run = fe.evaluate_finite(c.gym, p.kwargs, list(c.methods), k=c.k, e=c.e, steps=c.steps, evals=c.evals,
                                 pairs=c.pairs, seeds=c.seeds, seed=c.seed, eval_horizon=c.eval_horizon, smdp=c.smdp,
                                 sr=c.sr, kmeans=c.kmeans, options=c.options, finite=c.finite, device=p.device,
                                 on_eval=on_eval)
    files.write_text(out / "curves.csv", curves_csv(c, run.curves, c.evals))
    write_returns(out / RETURNS, c, run.returns, run.starts, np.full_like(run.starts, -1))
    summary = summary_of(p, run, time.perf_counter() - t0)
    files.write_json(out / "summary.json", summary)
    with Painter() as painter:
        labels = [METHODS[m].label for m in c.methods]
        lines = {lab: stats.mean_band(as_written(run.curves)[j]) for j, lab in enumerate(labels)}
        kw = ", ".join(f"{k}={v}" for k, v in p.kwargs.items())
        painter.draw("curve", bounds, {lab: m for lab, (m, _) in lines.items()}, out / "curves.png", "training steps",
                     "return (greedy, discounted, mean over starts)",
                     f"{c.gym}{f' ({kw})' if kw else ''}: {c.pairs} starts x {c.seeds} seeds",
                     bands={lab: (m - e, m + e) for lab, (m, e) in lines.items() if e is not None})
    log.close()
    print_summary(summary, opts)
    for line in summary["warnings"]:
        warn(line)
    return summary


def sharded(p: Prepared, opts: RunOptions, on_eval) -> fe.FiniteRun:
    """The learners split over ``--workers`` Ray tasks (contiguous shards with their whole-batch
    random streams: the same returns as one process); the task, starts and options made here once."""
    import ray

    c = p.cfg
    t = time.perf_counter()
    shared = fe.prepare_finite(c.gym, p.kwargs, list(c.methods), k=c.k, pairs=c.pairs, seeds=c.seeds, seed=c.seed,
                               sr=c.sr, kmeans=c.kmeans, options=c.options, finite=c.finite, device=p.device)
    seconds = {"discovery": time.perf_counter() - t}
    layout = Learners.of(c)
    parts = shards(len(layout), opts.workers)
    started = sharding.ray_init(opts.address, len(parts))
    try:
        results, wall = sharding.run_finite_shards(c, shared, parts, p.kwargs, p.device, interrupts.STOP)
    finally:
        if started:
            ray.shutdown()
    if not results:
        raise interrupts.Interrupted(f"stopped while the {len(parts)} shards trained; a --gym evaluation keeps no "
                                     f"checkpoint: warp-sro evaluate --resume --workers {len(parts)} --out "
                                     f"{opts.out} runs it again")
    run = fe.assemble(*shared, list(c.methods), results, c.steps, c.evals, {**seconds, "training": wall})
    returns = run.returns
    for i in range(c.evals):  # the metrics as one process logs them
        on_eval(i, layout.split(returns[: i + 1]).mean(axis=-1))
    return run


def summary_of(p: Prepared, run: fe.FiniteRun, seconds: float) -> dict:
    """summary.json of a gym evaluation."""
    c, task = p.cfg, run.task
    methods = summarise(run.curves, c.methods)
    layout = Learners.of(c)
    totals = summarise(run.totals, c.methods)
    real = None if run.real is None else layout.split(run.real).mean(axis=-1)  # (methods, seeds)
    model = layout.split(run.model_final).mean(axis=-1)
    for j, m in enumerate(c.methods):
        methods[m]["undiscounted"] = {k: totals[m][k] for k in ("auc", "first", "last")}
        methods[m]["final_undiscounted_model"] = stats.mean_se(model[j])
        methods[m]["final_undiscounted_real_env"] = None if real is None else stats.mean_se(real[j])
    notes = []
    if task.samples is not None:
        untried = int((task.samples == 0).sum())
        if untried:
            notes.append(f"warning: {c.gym}: {untried} (state, action) pairs were never tried by the random walk; "
                         "the learners' model keeps them in place (more --finite.transitions)")
    sets = {n: [where(p.layout, heads[s]) for s in range(c.seeds)] for n, heads in run.options.subgoals.items()}
    return {
        "env": c.gym, "env_kwargs": p.kwargs, "nstate": p.nstate, "nactions": p.nactions, "methods": methods,
        "task": {"model": "the env's own table (unwrapped.P)" if task.exact else "empirical (a random walk)",
                 "successors_per_state_action": task.nsucc, "deterministic": task.nsucc == 1,
                 "samples_per_state_action": None if task.samples is None else {
                     "min": int(task.samples.min()), "median": float(np.median(task.samples)),
                     "max": int(task.samples.max())}},
        "real_env_check": ("the final greedy policies rolled out once each in the real env from the same starts: "
                           "final_undiscounted_real_env beside final_undiscounted_model") if run.real is not None
        else "not run: the env cannot be put in a given start state (toy-text and MiniGrid envs can)",
        "learners": len(layout), "steps": c.steps, "evals": c.evals, "eval_horizon": c.eval_horizon, "k": c.k,
        "e": c.e, "sr_error": run.options.sr_error.tolist(), "subgoals": sets, "warnings": notes,
        "seconds": {**run.seconds, "total": seconds}, "device": p.device,
    }


def print_summary(summary: dict, opts: RunOptions):
    if opts.quiet:
        return
    print(f"{summary['env']}: {summary['learners']} learners, {summary['steps']:,} steps; task: "
          f"{summary['task']['model']}, {summary['task']['successors_per_state_action']} successor(s) per (s, a)")
    print(f"{'method':<18} {'AUC':>14} {'last':>14} {'last (env score)':>18} {'real env':>14}")
    for m, r in summary["methods"].items():
        real = r["final_undiscounted_real_env"]
        print(f"{r['label']:<18} {stats.fmt(r['auc']['mean'], r['auc']['se'], digits=3):>14} "
              f"{stats.fmt(r['last']['mean'], r['last']['se'], digits=3):>14} "
              f"{stats.fmt(r['final_undiscounted_model']['mean'], r['final_undiscounted_model']['se'], digits=3):>18} "
              f"{'—' if real is None else stats.fmt(real['mean'], real['se'], digits=3):>14}")
