"""``warp-sro incremental``: Incremental Successor Options (Algorithm 1, Figures 5 and 6) against
plain SR-options at an equal step budget, into a run folder.

Files: config.json, status.json, iteration_NN.npz (each round of Algorithm 1, written as it
ends), metrics.csv (every scalar: states reached per iteration, ...), summary.json, final.npz,
l1_norms.png (Figure 5), final_subgoals.png (Figure 6), run.rrd (unless --no-rrd).

Not resumable: a run is short (a default run takes under 20 s on a CPU). SIGINT/SIGTERM stop it
between iterations (or inside the option learning); the iterations done are kept on disk.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from warp_sro import figures
from warp_sro.analysis import stats
from warp_sro.analysis.stats import mean_sd
from warp_sro.base import device as _device
from warp_sro.base import palette
from warp_sro.base.config import ConfigError, check_int, check_seed
from warp_sro.jobs import Job, RunOptions, resolve_env, run_log
from warp_sro.runs import files, interrupts, numbers, results, runfolder
from warp_sro.runs import recording as rec
from warp_sro.runs.found_options import map_digest
from warp_sro.runs.recording import (
    CANDIDATES,
    ENV_STEPS,
    OPTION_FRACTION,
    OPTIONS_REACH,
    SUBGOAL_SPREAD,
)
from warp_sro.tabular import gridworld
from warp_sro.tabular.incremental import (
    IncrementalConfig,
    Iteration,
    default_option_config,
    parse_start,
    subgoal_spread,
)
from warp_sro.tabular.incremental_baseline import Comparison, compare, method_summary
from warp_sro.tabular.kmeans import KMeansConfig
from warp_sro.tabular.options import OptionConfig
from warp_sro.tabular.sr import check_memory

OUT = "runs/incremental"




@dataclasses.dataclass
class Config:
    """Incremental SR-options (Algorithm 1) and plain SR-options on one grid, several seeds at once."""

    env: str = "grid-4"  # grid-1..grid-4, open-N / open-RxC, or a map file
    seeds: int = 5  # independent seeds, batched as worlds
    start: str | None = None  # ROW,COL of the start cell (None: the bottom-left free cell)
    seed: int = 0  # random seed of the run
    device: str = "cpu"  # cpu, cuda or cuda:N
    incremental: IncrementalConfig = dataclasses.field(default_factory=IncrementalConfig)
    options: OptionConfig = dataclasses.field(default_factory=default_option_config)
    kmeans: KMeansConfig = dataclasses.field(default_factory=KMeansConfig)


# Earlier flag names -> today's.
ALIASES = {
    **{f"--{old}": f"--incremental.{new}" for old, new in (
        ("horizon", "horizon"), ("iterations", "iterations"), ("episodes", "episodes"), ("k", "k"),
        ("sr-min", "sr-min"), ("sr-max", "sr-max"), ("reach-threshold", "reach-threshold"),
        ("sr-gamma", "gamma"), ("sr-alpha", "alpha"), ("option-starts", "option-starts"))},
    "--option-steps": "--options.steps", "--option-walkers": "--options.walkers", "--option-lr": "--options.lr",
    "--option-gamma": "--options.gamma", "--kmeans-restarts": "--kmeans.restarts",
}


@dataclasses.dataclass
class Prepared:
    cfg: Config  # resolved: start is the ROW,COL of the start cell, options.steps a number
    world: gridworld.GridWorld
    device: str
    start: int  # state index
    goal: int  # state index (the top-right free cell)

    @property
    def maps(self) -> dict:
        return {self.cfg.env: map_digest(self.world)}


def prepare(cfg: Config) -> Prepared:
    """Check every setting (naming the field) and resolve the defaults, before anything is written."""
    check_int("seeds", cfg.seeds, 1, 10**5, hint=" (5 or more for a mean and spread)")
    check_seed("seed", cfg.seed)
    cfg.incremental.validate()
    cfg.options.validate()
    cfg.kmeans.validate()
    try:
        world = gridworld.load(cfg.env)
    except (FileNotFoundError, ValueError) as err:
        raise ConfigError("env", cfg.env, str(err)) from None
    if world.nstate < 1:
        raise ConfigError("env", cfg.env, "the map has no free cell")
    cfg.incremental.validate(world)
    start = parse_start(world, cfg.start)
    dev = _device.get(cfg.device)
    check_memory(world, cfg.seeds, dev)
    r, c = world.cells[start]
    resolved = dataclasses.replace(cfg, env=resolve_env(cfg.env), start=f"{r},{c}", incremental=dataclasses.replace(cfg.incremental),
                                   options=dataclasses.replace(cfg.options, steps=cfg.options.steps_for(world.nstate)),
                                   kmeans=dataclasses.replace(cfg.kmeans))
    return Prepared(resolved, world, str(dev), start, world.top_right())


def _recording(folder: runfolder.RunFolder, opts: RunOptions) -> rec.Recording | None:
    if not opts.rrd:
        return None
    return rec.Recording(folder.out / "run.rrd", "warp_sro_incremental", views=[
        ("2d", rec.L1_NORM, "SR L1 norm, candidates and sub-goals per iteration"),
        ("series", rec.STATES_REACHED, "states reached"),
        ("2d", f"{rec.FINAL_SUBGOALS}/plain", "SR-options: final sub-goals"),
        ("2d", f"{rec.FINAL_SUBGOALS}/incremental", "incremental SR-options: final sub-goals"),
    ])


def log_iteration(log: rec.RunLog, world, i: int, it: Iteration):
    """One round's scalars (metrics.csv and run.rrd) and maps (run.rrd), at step i + 1 of phase
    "iteration". The maps and sub-goals are of seed 0."""
    log.time(i + 1, "iteration")
    log.heatmap(rec.L1_NORM, world.to_grid(it.l1[0]))
    log.points2d(rec.L1_CANDIDATES, palette.cell_xy(world.cells[np.flatnonzero(it.candidates[0])]),
                 colors=[255, 255, 255], radii=0.15)
    log.points2d(rec.L1_SUBGOALS, palette.cell_xy(world.cells[it.subgoals[0]]), colors=[230, 30, 30],
                 radii=0.45, labels=[f"g{j}" for j in range(it.subgoals.shape[1])])
    log.scalar(f"{rec.STATES_REACHED}/incremental", float(it.reached.mean()))
    for s, v in enumerate(it.reached):
        log.scalar(f"{rec.STATES_REACHED}/incremental/seed_{s}", float(v))
    log.scalar(CANDIDATES, float(it.candidates.sum(axis=1).mean()))
    log.scalar(OPTION_FRACTION, float(it.option_fraction.mean()))
    log.scalar(ENV_STEPS, float(it.steps))
    if np.isfinite(it.options_reach).all():
        log.scalar(OPTIONS_REACH, float(it.options_reach.mean()))


def summary_of(p: Prepared, cmp: Comparison, total: float) -> dict:
    """The summary: a pure function of the results (and the run's wall time)."""
    c, world, start, goal = p.cfg.incremental, p.world, p.start, p.goal
    dist = world.distances()
    inc, plain = cmp.incremental, cmp.plain
    thr = c.reach_threshold
    per_iter = []
    for i, it in enumerate(inc.iterations):
        per_iter.append({
            "iteration": i + 1, "steps": int(it.steps), "states_reached": mean_sd(it.reached),
            "candidates": it.candidates.sum(axis=1).tolist(), "sr_min_l1": it.lo.tolist(), "sr_max_l1": it.hi.tolist(),
            "subgoals": [world.cells[g].tolist() for g in it.subgoals],
            "option_step_fraction": mean_sd(it.option_fraction),
            "options_reach_subgoal_from_start": it.options_reach.tolist(), "seconds": it.seconds,
        })
    ms = {name: method_summary(world, r, dist, start, goal, thr) for name, r in
          (("incremental", inc), ("plain", plain), ("plain_exploration_only", cmp.plain_explore))}

    def diff(key, other):
        return mean_sd(np.array(ms["incremental"][key]["per_seed"]) - np.array(ms[other][key]["per_seed"]))

    explore = c.iterations * c.exploration_steps
    return {
        "env": world.name, "seeds": p.cfg.seeds, "horizon": c.horizon, "reach_threshold": thr,
        "start": world.cells[start].tolist(), "goal": world.cells[goal].tolist(),
        "iterations": per_iter,
        "budget": {
            "exploration_steps": explore,
            "incremental_option_learning_steps": int(inc.steps - explore),
            "final_option_steps": int(inc.final_option_steps),
            "incremental_total": int(inc.total_steps), "plain_total": int(plain.total_steps),
            "note": "plain SR-options get ceil(incremental SR steps / horizon) random-walk episodes; both learn "
                    "their k final options alike",
        },
        "equal_budget": {"incremental": ms["incremental"], "plain": ms["plain"],
                         "incremental_minus_plain": {k: diff(k, "plain") for k in
                                                     ("states_reached", "subgoal_spread")}},
        "equal_exploration_steps": {"plain": ms["plain_exploration_only"],
                                    "incremental_minus_plain": {k: diff(k, "plain_exploration_only") for k in
                                                                ("states_reached", "subgoal_spread")}},
        "seconds": {**cmp.seconds, "total": total},
    }


def _interrupted(err: interrupts.Interrupted, folder: runfolder.RunFolder, done: int, iterations: int) -> interrupts.Interrupted:
    kept = (f"iteration_01.npz .. iteration_{done:02d}.npz are kept" if done else "no iteration had finished")
    phase = "" if "iteration" in err.message or "baseline" in err.message else (
        f" during iteration {done + 1} of {iterations}" if done < iterations
        else " after the last iteration (final options or the plain baselines)")
    return interrupts.Interrupted(f"{err.message}{phase}; {kept} in {folder.out}; incremental runs do not resume: "
                             f"start again with --force --out {folder.out}")


def execute(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions) -> dict:
    cfg, world, out = p.cfg, p.world, folder.out
    c = cfg.incremental
    log = run_log(out, _recording(folder, opts), opts, "incremental")
    done = [0]

    def on_iteration(i, it: Iteration):
        files.save_npz(out / f"iteration_{i + 1:02d}.npz", l1=it.l1, candidates=it.candidates, subgoals=it.subgoals,
                       subgoal_cells=world.cells[it.subgoals], sr_min=it.lo, sr_max=it.hi, reached=it.reached,
                       option_fraction=it.option_fraction, options_reach=it.options_reach, steps=it.steps,
                       cells=world.cells)
        done[0] = i + 1
        log_iteration(log, world, i, it)
        if not opts.quiet:
            print(f"iteration {i + 1}/{c.iterations}: states reached {it.reached.tolist()} "
                  f"(mean {it.reached.mean():.1f}), candidates {it.candidates.sum(axis=1).tolist()}, "
                  f"{it.steps:,} steps, {it.seconds:.1f} s", flush=True)

    t0 = time.perf_counter()
    try:
        cmp = compare(world, c, cfg.seeds, cfg.seed, p.device, p.start, cfg.kmeans, cfg.options,
                      on_iteration=on_iteration, stop=interrupts.STOP)
    except interrupts.Interrupted as err:
        log.close()
        raise _interrupted(err, folder, done[0], c.iterations) from None
    except BaseException:
        log.close()
        raise
    total = time.perf_counter() - t0
    summary = summary_of(p, cmp, total)
    files.write_json(out / "summary.json", summary)
    inc, plain = cmp.incremental, cmp.plain
    files.save_npz(out / "final.npz", incremental_l1=inc.l1, plain_l1=plain.l1, plain_explore_l1=cmp.plain_explore.l1,
                   incremental_subgoals=inc.subgoals.states, plain_subgoals=plain.subgoals.states,
                   incremental_policy=inc.options.policy, incremental_beta=inc.options.beta,
                   incremental_potential=inc.options.potential, plain_policy=plain.options.policy,
                   plain_beta=plain.options.beta, plain_potential=plain.options.potential, cells=world.cells)
    draw(out, p, cmp)
    log_final(log, p, cmp, summary)
    log.close()
    if not opts.quiet:
        print_report(summary, p, out)
    return summary


def draw(out, p: Prepared, cmp: Comparison, w: int = 0):
    """l1_norms.png (Figure 5) and final_subgoals.png (Figure 6), of seed ``w``."""
    world = p.world
    its = cmp.incremental.iterations
    figures.l1_norms(world, [it.l1[w] for it in its], [it.reached[w] for it in its], [it.candidates[w] for it in its],
                     [it.subgoals[w] for it in its], out / "l1_norms.png", p.start)
    dist = world.distances()
    panels = []
    for name, r in (("SR-options", cmp.plain), ("Incremental SR-options", cmp.incremental)):
        spread = subgoal_spread(world, r.subgoals.states, dist)[w]
        panels.append((f"{name}: {int(r.reached[w])} reached, spread {spread:.1f}", r.l1[w], r.subgoals.states[w]))
    figures.final_subgoals(world, panels, out / "final_subgoals.png", p.start, p.goal, cmp.incremental.total_steps)


def log_final(log: rec.RunLog, p: Prepared, cmp: Comparison, summary: dict):
    """The final maps (run.rrd) and, per method, the states reached and the sub-goal spread (mean
    over seeds) at step ``iterations`` of phase "final"."""
    world = p.world
    for name, r in (("plain", cmp.plain), ("incremental", cmp.incremental)):
        log.heatmap(f"{rec.FINAL_SUBGOALS}/{name}", world.to_grid(r.l1[0]), static=True)
        log.points2d(f"{rec.FINAL_SUBGOALS}/{name}/subgoals", palette.cell_xy(world.cells[r.subgoals.states[0]]),
                     colors=[230, 30, 30], radii=0.45, static=True)
    log.time(p.cfg.incremental.iterations, "final")
    methods = {"incremental": summary["equal_budget"]["incremental"], "plain": summary["equal_budget"]["plain"],
               "plain_exploration_only": summary["equal_exploration_steps"]["plain"]}
    for name, m in methods.items():
        log.scalar(f"{rec.STATES_REACHED}/final/{name}", m["states_reached"]["mean"])
        log.scalar(f"{SUBGOAL_SPREAD}/{name}", m["subgoal_spread"]["mean"])


def print_report(summary: dict, p: Prepared, out):
    c = p.cfg.incremental
    ms = summary["equal_budget"]
    e, pl = ms["incremental"], ms["plain"]
    pe = summary["equal_exploration_steps"]["plain"]
    thr = c.reach_threshold
    explore = summary["budget"]["exploration_steps"]
    print(f"{p.world.name}: horizon {c.horizon}, {c.iterations} iterations, k = {c.k}, {p.cfg.seeds} seeds, "
          f"device {p.device}")
    print(f"states reached (|psi|_1 > {thr:g}), mean ± sd over seeds, at {summary['budget']['incremental_total']:,} "
          "env steps each:")
    def sd(d):  # mean ± s.d. over seeds, one decimal
        return stats.fmt(d["mean"], d["sd"], digits=1)

    print(f"  incremental {sd(e['states_reached'])}   plain {sd(pl['states_reached'])}   "
          f"(plain with the {explore:,} exploration steps only: {sd(pe['states_reached'])})")
    print(f"sub-goal spread (mean pairwise distance): incremental {sd(e['subgoal_spread'])}   "
          f"plain {sd(pl['subgoal_spread'])}")
    print(f"time {summary['seconds']['total']:.1f} s; wrote {out}/")


def redraw(run: results.Run) -> tuple[list[Path], list[str]]:
    """l1_norms.png and final_subgoals.png again from iteration_NN.npz, final.npz and summary.json."""
    p = run.folder
    c = results.config_of(Config, run)
    world = results.world_of(c.env, p)
    start = parse_start(world, c.start)
    names = sorted(p.glob("iteration_[0-9][0-9]*.npz"))
    if not names:
        raise results.ResultsError(f"{p}: no iteration_NN.npz, nothing to redraw from")
    its = []
    for f in names:
        d = files.load_npz(f, "the iteration", "rerun the job")
        its.append(SimpleNamespace(l1=d["l1"], reached=d["reached"], candidates=d["candidates"],
                                   subgoals=d["subgoals"]))
    if not (p / "final.npz").is_file() or not (p / "summary.json").is_file():
        w = 0  # as draw draws Figure 5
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
    draw(p, SimpleNamespace(world=world, start=start, goal=world.top_right()), drawn)
    return [p / "l1_norms.png", p / "final_subgoals.png"], []


def headline(summary: dict) -> dict:
    """A sweep's results.csv columns of an incremental run: states reached and sub-goal spread of
    both methods at the equal step budget."""
    out = {}
    for name in ("incremental", "plain"):
        r = summary["equal_budget"][name]
        out[f"{name}.states_reached"] = r["states_reached"]["mean"]
        out[f"{name}.subgoal_spread"] = r["subgoal_spread"]["mean"]
    return out


# ---------------------------------------------------------------- what warp-sro compare reports of a run


def numbers_of(s: dict):
    """Per pipeline (and their paired difference): states reached, sub-goal spread, farthest reached,
    goal reached."""
    eb, ee = s.get("equal_budget") or {}, s.get("equal_exploration_steps") or {}
    for key, label, ms in (("incremental", "Incremental SR-options", eb.get("incremental")),
                           ("plain", "SR-options (equal budget)", eb.get("plain")),
                           ("plain_exploration_only", "SR-options (exploration steps only)", ee.get("plain")),
                           ("incremental_minus_plain", "incremental - plain (paired)",
                            eb.get("incremental_minus_plain"))):
        if ms:
            yield key, label, {k: numbers.per_seed(ms.get(k)) for k in
                               ("states_reached", "subgoal_spread", "farthest_reached_from_start", "goal_reached")}


COMPARE = numbers.Rule(numbers_of, {
    "states_reached": "states reached", "subgoal_spread": "sub-goal spread",
    "farthest_reached_from_start": "farthest reached", "goal_reached": "goal reached"},
    note="At the equal step budget (SR-options: the plain pipeline given the incremental run's steps); states "
         "reached: |psi(s)|_1 above the threshold; sub-goal spread: mean pairwise distance; farthest reached: "
         "moves from the start; goal reached: share of seeds.")


JOB = Job(name="incremental", compare=COMPARE, config=Config, prepare=prepare, execute=execute, out=OUT,
          redraw=redraw, outputs=("summary.json", "final.npz"), aliases=ALIASES, headline=headline)
