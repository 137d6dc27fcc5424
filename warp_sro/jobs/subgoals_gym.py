"""``warp-sro subgoals --gym ENV_ID``: Successor Options on a finite gymnasium env
(``warp_sro.tabular.finite``) into the run folder a map's run writes: subgoals.json, sr.npy, options.npz,
sr_options.npz (the options as a file that leaves the project: ``warp_sro.runs.optionfile``),
subgoals.png (on the env's grid where it has one, else over the state indices), metrics.csv and
run.rrd. Called by ``warp_sro.jobs.subgoals`` when its config names ``gym``."""

from __future__ import annotations

import ast
import dataclasses
import time
import types
from pathlib import Path

import numpy as np

from warp_sro import figures
from warp_sro.base import device as _device
from warp_sro.base import memory
from warp_sro.base.config import ConfigError, check_seed
from warp_sro.jobs import RunOptions, progress_flag, run_log, say, warn
from warp_sro.runs import files, interrupts, optionfile, results, runfolder
from warp_sro.runs import recording as rec
from warp_sro.tabular import finite
from warp_sro.tabular.kmeans import check_k
from warp_sro.tabular.sr import check_memory

DEFAULT_K = 4  # sub-goals on a gymnasium env when --k is not given (the paper's k belongs to its grids)


@dataclasses.dataclass
class Prepared:
    """A gym env's job, checked: subgoals --gym and evaluate --gym."""

    cfg: object  # the job's config (subgoals.Config or EvaluateConfig), resolved
    kwargs: dict
    nstate: int
    nactions: int
    digest: str
    layout: finite.Layout | None
    device: str

    @property
    def maps(self) -> dict:
        return {self.cfg.gym: self.digest}


# Words that mean a boolean or None however they are written (YAML's and JSON's spellings too), so
# that is_slippery=false is False, not the (truthy) text "false".
WORDS = {"true": True, "false": False, "none": None, "null": None}


def parse_kwargs(text: str) -> dict:
    """--gym-kwargs "map_name=8x8,is_slippery=False": each value a Python literal (true, false,
    none and null in any case too), else text."""
    out = {}
    for item in filter(None, (s.strip() for s in str(text or "").split(","))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip().isidentifier():
            raise ConfigError("gym_kwargs", text, "write KEY=VALUE[,KEY=VALUE...], e.g. map_name=8x8,is_slippery=False")
        value = value.strip()
        if value.lower() in WORDS:
            out[key.strip()] = WORDS[value.lower()]
            continue
        try:
            out[key.strip()] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key.strip()] = value
    return out


def inspect_env(gym_id: str, kwargs: dict, text: str) -> tuple[int, int, finite.Layout | None, str]:
    """(nstate, nactions, layout, digest) of a gym id made with ``kwargs`` (``text``: --gym-kwargs as
    given), or a ConfigError naming the id or the keyword arguments it refused."""
    try:
        env = finite.make_env(gym_id, **kwargs)
    except ConfigError:
        raise
    except finite.SpaceError as err:
        raise ConfigError("gym", gym_id, str(err).split(": ", 1)[-1]) from None
    except Exception as err:  # a keyword the env does not take, or a value it refuses (map_name=9x9: KeyError)
        if not kwargs:
            raise
        raise ConfigError("gym_kwargs", text, f"{gym_id} refused them ({type(err).__name__}: {err})") from None
    try:
        nstate, nactions, _, _ = finite.check_spaces(env, gym_id)
        return nstate, nactions, finite.grid_layout(env), finite.env_digest(env)
    finally:
        env.close()


# Host memory of discovery on an env's model, per state squared: about eight float64 (n, n)
# arrays at once (the model's P, I - gamma P and its inverse, the TD SR, their differences).
FINITE_BYTES_PER_STATE2 = 64


def prepare(cfg) -> Prepared:
    """Check the settings and the env (its spaces, k) before anything is written."""
    kwargs = parse_kwargs(cfg.gym_kwargs)
    c = dataclasses.replace(cfg, k=cfg.k if cfg.k is not None else DEFAULT_K)
    check_seed("seed", c.seed)
    for stage in (c.sr, c.kmeans, c.options, c.finite):
        stage.validate()
    nstate, nactions, layout, digest = inspect_env(c.gym, kwargs, c.gym_kwargs)
    try:
        check_k(c.k, nstate)
    except ValueError as err:
        raise ConfigError("k", c.k, str(err).split(": ", 1)[-1]) from None
    dev = _device.get(c.device)
    check_memory(types.SimpleNamespace(nstate=nstate, name=c.gym), 1, dev, field="gym")  # the SR: nstate^2
    need, have = FINITE_BYTES_PER_STATE2 * nstate ** 2, memory.host_available()
    if need > have:
        fits = int((have / FINITE_BYTES_PER_STATE2) ** 0.5)
        raise ConfigError("gym", c.gym, f"{nstate:,} states: discovery on its model needs about {memory.size(need)} "
                          f"on the host (about eight float64 {nstate:,} x {nstate:,} arrays), but {memory.size(have)} "
                          f"are free; an env of up to about {fits:,} states fits")
    return Prepared(c, kwargs, nstate, nactions, digest, layout, str(dev))


def execute(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions) -> dict:
    c, out = p.cfg, folder.out
    recording = rec.Recording(out / "run.rrd", "warp_sro_subgoals", views=[
        ("series", rec.SR_ERROR, "SR error (TD against exact)")]) if opts.rrd else None
    log = run_log(out, recording, opts, "subgoals")

    def on_sr(step, psi, err):
        log.time(step, "sr_step")
        log.scalar(rec.SR_ERROR, err)

    t0 = time.perf_counter()
    try:
        found = finite.discover_finite(c.gym, c.k, c.seed, device=p.device, config=c.finite, sr_config=c.sr,
                                       kmeans_config=c.kmeans, option_config=c.options, env_kwargs=p.kwargs,
                                       on_sr=on_sr, progress=progress_flag(opts), stop=interrupts.STOP)
    except interrupts.Interrupted as err:
        log.close()
        raise interrupts.Interrupted(f"{err.message}: a subgoals run has no checkpoint; rerun it with --force") from None
    summary = summary_of(p, found)
    summary["seconds"] = {**found.seconds, "total": time.perf_counter() - t0}
    write_outputs(out, p, found, summary)
    log.close()
    say(opts, f"{c.gym}: {p.nstate} states ({len(found.clustered)} where the walk acted, {len(found.terminal)} "
              f"terminal, {len(found.unreached)} never reached), {p.nactions} actions, k = {c.k}, device {p.device}")
    say(opts, f"SR ({c.finite.sr_source}) from {c.finite.transitions:,} transitions; TD's relative error to the "
              f"exact SR {found.sr_error:.4f}")
    say(opts, "sub-goals:", summary["subgoals"])
    say(opts, "cluster sizes:", summary["cluster_sizes"])
    say(opts, f"options terminate from every state: {summary['options_terminate_from_every_state']}")
    for line in found.warnings:
        warn(line)
    say(opts, f"wrote {out}/")
    return summary


def where(layout, states) -> list:
    """Sub-goals as the user sees them: [row, col] (and the direction) on a grid, else state indices."""
    if layout is None:
        return [int(s) for s in states]
    cells = layout.cells[np.asarray(states)]
    if layout.direction is None:
        return cells.tolist()
    return np.concatenate([cells, layout.direction[np.asarray(states)][:, None]], axis=1).tolist()


def summary_of(p: Prepared, found: finite.FiniteDiscovery) -> dict:
    """subgoals.json: what discovery found, a pure function of it."""
    states = found.subgoals.states[0]
    go = found.clustered
    return {
        "env": p.cfg.gym, "env_kwargs": p.kwargs, "nstate": p.nstate, "nactions": p.nactions,
        "transitions": len(found.walk.state), "k": int(p.cfg.k),
        "subgoals": where(p.layout, states), "subgoal_states": states.tolist(),
        "subgoal_form": "state" if p.layout is None else ("[row, col]" if p.layout.direction is None
                                                          else "[row, col, direction (0 east, 1 south, 2 west, 3 north)]"),
        "labels": found.labels.tolist(), "cluster_sizes": found.subgoals.sizes[0].tolist(),
        "inertia": float(found.subgoals.inertia[0]), "sr_source": p.cfg.finite.sr_source, "sr_error": found.sr_error,
        "clustered_states": len(go), "terminal_states": found.terminal, "unreached_states": found.unreached,
        "options_terminate_from_every_state": bool(found.terminates[:, go].all()),
        "option_mean_steps": [float(found.steps[o, go].mean()) for o in range(len(states))],
        "value_iteration_sweeps": int(found.vi_sweeps), "warnings": found.warnings,
    }


def write_outputs(out: Path, p: Prepared, found: finite.FiniteDiscovery, summary: dict):
    o = found.options
    files.write_json(out / "subgoals.json", summary)
    files.save_npy(out / "sr.npy", found.sr)
    files.save_npz(out / "options.npz", q=o.q[0], policy=o.policy[0], beta=o.beta[0], potential=o.potential[0],
                   subgoal_states=found.subgoals.states[0])
    optionfile.save_options(out / "sr_options.npz", o.policy[0], o.beta[0], found.subgoals.states[0], name="sr",
                            env=p.cfg.gym, digest=p.digest, nactions=p.nactions, arrays={"potential": o.potential[0]},
                            env_kwargs=p.kwargs, states="the env's observations (Discrete), from 0")
    draw(p.cfg, p.layout, summary, out / "subgoals.png")


def draw(cfg, layout, summary: dict, path: Path) -> Path:
    n = summary["nstate"]
    reached = np.ones(n, dtype=bool)
    reached[np.asarray(summary["unreached_states"], dtype=np.int64)] = False
    kw = ", ".join(f"{k}={v}" for k, v in summary["env_kwargs"].items())
    title = f"{cfg.gym}{f' ({kw})' if kw else ''}: k = {summary['k']}, {summary['transitions']:,} transitions"
    return figures.finite_subgoals(layout, summary["labels"], summary["subgoal_states"], reached, path, title)


def redraw(c, run: results.Run) -> tuple[list[Path], list[str]]:
    """subgoals.png again from subgoals.json (the env is made again for its grid)."""
    p = run.folder
    results.need(p, "subgoals.json")
    summary = results.read_json(p / "subgoals.json", "the sub-goals")
    env = finite.make_env(c.gym, **parse_kwargs(c.gym_kwargs))
    try:
        layout = finite.grid_layout(env)
    finally:
        env.close()
    return [draw(c, layout, summary, p / "subgoals.png")], []
