"""``warp-sro subgoals``: SR -> k-means++ sub-goals -> options (and Eigen-options beside), into a
run folder: subgoals.json, sr.npy, options.npz, sr_options.npz and eigen_options.npz (the option
sets as files that leave the project: ``warp_sro.runs.optionfile``), sr_state.png (Figure 2), subgoals.png
(Figure 4a), metrics.csv and run.rrd."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from warp_sro import figures
from warp_sro.base import device as _device
from warp_sro.base import palette
from warp_sro.base.config import ConfigError, check_choice, check_seed
from warp_sro.jobs import Job, RunOptions, progress_flag, resolve_env, run_log, say, subgoals_gym, warn
from warp_sro.runs import files, interrupts, numbers, optionfile, results, runfolder
from warp_sro.runs import recording as rec
from warp_sro.runs.found_options import map_digest, quality_lines
from warp_sro.tabular import gridworld
from warp_sro.tabular.discovery import PEERS, Discovery, central_state, discover
from warp_sro.tabular.finite import FiniteConfig
from warp_sro.tabular.kmeans import KMeansConfig, check_k
from warp_sro.tabular.options import OptionConfig, termination_report
from warp_sro.tabular.paper import protocol
from warp_sro.tabular.sr import SRConfig, check_memory

OUT = "runs/subgoals"
ALIASES = {
    "--sr-gamma": "--sr.gamma", "--sr-alpha": "--sr.alpha", "--sr-alpha-final": "--sr.alpha-final",
    "--sr-updates": "--sr.updates", "--sr-walkers": "--sr.walkers",
    "--option-lr": "--options.lr", "--option-gamma": "--options.gamma", "--option-steps": "--options.steps",
    "--option-walkers": "--options.walkers", "--kmeans-restarts": "--kmeans.restarts",
}


@dataclasses.dataclass
class Config:
    """Sub-goal discovery on one map, or on a finite gymnasium env (--gym)."""

    env: str = "grid-3"  # grid-1..grid-4, open-N / open-RxC, or a map file
    gym: str | None = None  # a gymnasium id with Discrete spaces (FrozenLake-v1, Taxi-v4, MiniGrid-FourRooms-v0), instead of --env
    gym_kwargs: str = ""  # the gym env's keyword arguments: KEY=VALUE[,KEY=VALUE...], e.g. map_name=8x8,is_slippery=False
    k: int | None = None  # sub-goals (options); None: the paper's for the grid (4 on a gym env)
    sr_state: str | None = None  # ROW,COL of the state whose SR is drawn (None: the central cell)
    eigen: bool = True  # learn Eigen-options beside (--no-eigen skips them)
    peers: tuple[str, ...] = ()  # other option sets found beside, by name: covering betweenness random (warp_sro.tabular.discovery.PEERS)
    seed: int = 0  # random seed
    device: str = "cpu"  # cpu, cuda or cuda:N
    sr: SRConfig = dataclasses.field(default_factory=SRConfig)
    kmeans: KMeansConfig = dataclasses.field(default_factory=KMeansConfig)
    options: OptionConfig = dataclasses.field(default_factory=OptionConfig)
    finite: FiniteConfig = dataclasses.field(default_factory=FiniteConfig)  # --gym: the random walk and its SR


@dataclasses.dataclass
class Prepared:
    cfg: Config
    world: gridworld.GridWorld
    sr_state: int
    device: str

    @property
    def maps(self) -> dict:
        return {self.cfg.env: map_digest(self.world)}


def found_beside(c: Config) -> tuple[str, ...]:
    """The peers' option sets this run finds beside the SR-options: Eigen-options (unless
    --no-eigen), then --peers."""
    return ("eigen",) * bool(c.eigen) + tuple(n for n in c.peers if n != "eigen")


def parse_cell(world: gridworld.GridWorld, text: str, field: str) -> int:
    try:
        r, c = (int(v) for v in str(text).split(","))
    except ValueError:
        raise ConfigError(field, text, "write ROW,COL, e.g. 5,7 (row 0 is the top line)") from None
    rows, cols = world.shape
    if not (0 <= r < rows and 0 <= c < cols) or world.state_index[r, c] < 0:
        raise ConfigError(field, text, f"must be a free cell of {world.name} ({rows} x {cols})")
    return int(world.state_index[r, c])


def prepare(cfg: Config):
    if isinstance(cfg.peers, str):  # "--peers covering,random" as "--peers covering random"
        cfg = dataclasses.replace(cfg, peers=tuple(cfg.peers.split(",")))
    cfg = dataclasses.replace(cfg, peers=tuple(n.strip() for part in cfg.peers for n in str(part).split(",")
                                               if n.strip()))
    for n in cfg.peers:
        check_choice("peers", n, tuple(PEERS))
    if cfg.gym:
        if cfg.peers:
            raise ConfigError("peers", ",".join(cfg.peers), "the peers' options are found on maps (--env) only; "
                              "leave --peers out with --gym")
        return subgoals_gym.prepare(cfg)
    world = gridworld.load(cfg.env)
    c = dataclasses.replace(cfg, env=resolve_env(cfg.env), k=cfg.k if cfg.k is not None else protocol(cfg.env).k)
    try:
        check_k(c.k, world.nstate)
    except ValueError as err:
        raise ConfigError("k", c.k, str(err).split(": ", 1)[-1]) from None
    check_seed("seed", c.seed)
    c.sr.validate()
    c.kmeans.validate()
    c.options.validate()
    dev = _device.get(c.device)
    check_memory(world, 1, dev)
    sr_state = parse_cell(world, c.sr_state, "sr_state") if c.sr_state else central_state(world)
    c.sr_state = ",".join(map(str, world.cells[sr_state].tolist()))
    return Prepared(c, world, sr_state, str(dev))


def execute(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions) -> dict:
    if isinstance(p, subgoals_gym.Prepared):
        return subgoals_gym.execute(p, folder, opts)
    c, world, out = p.cfg, p.world, folder.out
    recording = None
    if opts.rrd:
        recording = rec.Recording(out / "run.rrd", "warp_sro_subgoals", views=[
            ("2d", rec.MAP, "sub-goals and clusters"), ("2d", rec.SR_HEATMAP, "SR of one state"),
            ("series", rec.SR_ERROR, "SR error"), ("series", rec.OPTION_RETURN, "option values"),
        ])
        recording.image(rec.MAP, palette.label_rgb(world, np.full(world.nstate, -1)), static=True)
    log = run_log(out, recording, opts, "subgoals")
    t0 = time.perf_counter()
    try:
        found = discover(world, c.k, c.sr, c.kmeans, c.options, 1, c.seed, p.device,
                         peers=found_beside(c),
                         on_sr=lambda step, sr, err: log_sr(log, world, step, sr[0, p.sr_state], err),
                         on_options=lambda step, v: log_options(log, c.k, step, v),
                         progress=progress_flag(opts), stop=interrupts.STOP)
    except interrupts.Interrupted as err:
        log.close()
        raise interrupts.Interrupted(f"{err.message}: a subgoals run has no checkpoint; rerun it with --force") from None
    total = time.perf_counter() - t0
    summary = summary_of(world, found)
    terminates = summary.pop("options_terminate_from_every_state")
    summary["seconds"] = {**found.seconds, "total": total}
    summary["options_terminate_from_every_state"] = terminates
    write_outputs(out, world, found, p.sr_state, summary, log)
    log.close()
    say(opts, f"{world.name}: {world.nstate} states, k = {c.k}, device {p.device}")
    say(opts, f"SR relative error {found.sr_error[0]:.4f} after {c.sr.updates:,} TD updates")
    say(opts, "sub-goals [row, col]:", summary["subgoals"])
    say(opts, "cluster sizes:", summary["cluster_sizes"])
    say(opts, f"options terminate from every state: {summary['options_terminate_from_every_state']}")
    for line in quality_lines(world.name, found.quality):
        warn(line)
    say(opts, f"time: SR {found.seconds['sr']:.1f} s, k-means {found.seconds['kmeans']:.1f} s, "
              f"options {found.seconds['options']:.1f} s, total {total:.1f} s")
    say(opts, f"wrote {out}/")
    return summary


def log_sr(log: rec.RunLog, world, step: int, sr_row, error: float):
    """The SR's error and the SR row of the drawn state, while the SR is learnt."""
    log.time(step, "sr_step")
    log.scalar(rec.SR_ERROR, error)
    log.heatmap(rec.SR_HEATMAP, world.to_grid(sr_row))


def log_options(log: rec.RunLog, k: int, step: int, v):
    """Each option's mean value while the options are learnt: SR-options, then Eigen-options."""
    log.time(step, "option_step")
    for o in range(k):
        log.scalar(f"{rec.OPTION_RETURN}/sr_{o}", float(v[o]))
    for o in range(k, len(v)):
        log.scalar(f"{rec.OPTION_RETURN}/eigen_{o - k}", float(v[o]))


def summary_of(world, found: Discovery, w: int = 0) -> dict:
    """subgoals.json: a pure function of what discovery found (world ``w``)."""
    sg = found.subgoals
    summary = {
        "env": world.name,
        "subgoals": world.cells[sg.states[w]].tolist(),
        "subgoal_states": sg.states[w].tolist(),
        "labels": sg.labels[w].tolist(),
        "cluster_sizes": sg.sizes[w].tolist(),
        "inertia": float(sg.inertia[w]),
        "sr_error": float(found.sr_error[w]),
    }
    for n, heads in found.peer_subgoals.items():  # eigen_subgoals, covering_subgoals, ...
        summary[f"{n}_subgoals"] = world.cells[heads[w]].tolist()
    summary["options_terminate_from_every_state"] = bool(termination_report(world, found.options, w)["terminates"].all())
    summary["option_quality"] = {name: {k: (v[w] if isinstance(v, list) else v) for k, v in q.items()}
                                 for name, q in found.quality.items()}
    return summary


def write_outputs(out, world, found: Discovery, sr_state: int, summary: dict, log: rec.RunLog, w: int = 0):
    sg = found.subgoals
    cells = world.cells[sg.states[w]]
    files.write_json(out / "subgoals.json", summary)
    files.save_npy(out / "sr.npy", found.sr[w])
    arrays = dict(q=found.options.q[w], policy=found.options.policy[w], beta=found.options.beta[w],
                  potential=found.options.potential[w], subgoal_states=sg.states[w], cells=world.cells)
    panels = [("SR-options (clusters, sub-goals)", sg.labels[w], sg.states[w])]
    for n, e in found.peers.items():
        arrays.update({f"{n}_q": e.q[w], f"{n}_policy": e.policy[w], f"{n}_beta": e.beta[w],
                       f"{n}_potential": e.potential[w]})
        panels.append((peer_title(n), None, found.peer_subgoals[n][w]))
    files.save_npz(out / "options.npz", **arrays)
    export_map_options(out / "sr_options.npz", world, "sr", found.options, sg.states[w], w)
    for n, e in found.peers.items():
        export_map_options(out / f"{n}_options.npz", world, n, e, found.peer_subgoals[n][w], w)
    figures.sr_of_state(world, found.sr[w, sr_state], sr_state, out / "sr_state.png")
    figures.subgoal_panels(world, panels, out / "subgoals.png", suptitle=f"{world.name}: k = {len(cells)}")
    log.image(rec.CLUSTERS, palette.label_rgb(world, sg.labels[w]), static=True)
    log.points2d(rec.SUBGOALS, palette.cell_xy(cells), colors=palette.colour(np.arange(len(cells))), radii=0.45,
                 labels=[f"g{i}" for i in range(len(cells))], static=True)


def peer_title(name: str) -> str:
    """A peer's panel title: its label, capitalised, and "(sub-goals)" where the label does not say
    so: "Eigen-options (sub-goals)", "Random sub-goals"."""
    label = PEERS[name].label if name in PEERS else name
    label = label[:1].upper() + label[1:]
    return label if "sub-goals" in label else f"{label} (sub-goals)"


def export_map_options(path: Path, world, name: str, options, subgoals, w: int = 0) -> Path:
    """An option set of a map as an options file (``warp_sro.runs.optionfile``) that leaves the project."""
    return optionfile.save_options(
        path, options.policy[w], options.beta[w], subgoals, name=name, env=world.name, digest=map_digest(world),
        nactions=gridworld.NUM_ACTIONS, arrays={"potential": options.potential[w], "cells": world.cells},
        actions=list(gridworld.ACTIONS), states="the free cells of the map in row-major order ([row, col]: cells)")


def redraw(run: results.Run) -> tuple[list[Path], list[str]]:
    """sr_state.png and subgoals.png again from subgoals.json and sr.npy."""
    p = run.folder
    c = results.config_of(Config, run)
    if c.gym:
        return subgoals_gym.redraw(c, run)
    results.need(p, "subgoals.json", "sr.npy")
    world = results.world_of(c.env, p)
    summary = results.read_json(p / "subgoals.json", "the sub-goals")
    sr = np.load(p / "sr.npy")
    sr_state = parse_cell(world, c.sr_state, "sr_state") if c.sr_state else central_state(world)
    # As write_outputs draws them.
    states = np.asarray(summary["subgoal_states"])
    panels = [("SR-options (clusters, sub-goals)", np.asarray(summary["labels"]), states)]
    for n in found_beside(c):
        if summary.get(f"{n}_subgoals") is not None:
            panels.append((peer_title(n), None, results.states_of(world, summary[f"{n}_subgoals"])))
    figures.sr_of_state(world, sr[sr_state], sr_state, p / "sr_state.png")
    figures.subgoal_panels(world, panels, p / "subgoals.png", suptitle=f"{world.name}: k = {len(states)}")
    return [p / "sr_state.png", p / "subgoals.png"], []


def headline(summary: dict) -> dict:
    """A sweep's results.csv columns of a subgoals run: the SR's error and whether the options
    terminate from every state."""
    return {"sr_error": summary["sr_error"], "terminates": summary["options_terminate_from_every_state"]}


# ---------------------------------------------------------------- what warp-sro compare reports of a run


def numbers_of(s: dict):
    """The SR error, the k-means inertia, whether the options terminate from every state."""
    yield "", "", {"sr_error": numbers.per_seed(s.get("sr_error")), "inertia": numbers.per_seed(s.get("inertia")),
                   "terminates": numbers.per_seed(s.get("options_terminate_from_every_state"))}


COMPARE = numbers.Rule(numbers_of, {
    "sr_error": "SR error", "inertia": "k-means inertia", "terminates": "options terminate everywhere"},
    item_title="", per_seed=False, note="One value per run (a subgoals run has one seed): SR error: relative "
                                        "error of the learnt SR; options terminate everywhere: share of runs.")


JOB = Job(name="subgoals", compare=COMPARE, results="subgoals.json", config=Config, prepare=prepare, execute=execute, out=OUT,
          redraw=redraw, outputs=("subgoals.json", "options.npz", "sr.npy"), aliases=ALIASES, headline=headline)
