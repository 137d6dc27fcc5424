"""``warp-sro compare`` (a table and a figure comparing runs or sweeps) and ``warp-sro plot``
(redraw a run's figures from its files, without rerunning it).

    warp-sro compare RUN_OR_SWEEP ... [--by FIELD ...] [--out DIR] [--all]
    warp-sro plot RUN ...

compare reads run folders (``config.json`` + ``summary.json``; a reproduce folder gives one entry
per grid) and sweep folders (``sweep.json``: its complete trials), groups them by config fields
(dotted names as on the command line: ``--by e --by sr.gamma``; default: the fields that differ
between the runs of one grid, but ``seed``, which tells replicates apart), and writes to --out
(default ``runs/compare``):

- ``compare.md``: per grid, a row per (group, method): the per-seed values of the group's runs
  pooled, their mean and one standard error over all pooled seeds (AUC, first and last return for
  evaluate and reproduce runs; states reached, sub-goal spread, goal reached for incremental
  runs; the SR error for subgoals runs; the share of roll-outs and options ending in their own
  cluster for fetch runs; with ``--all`` or for a job without a rule: every numeric leaf of
  summary.json), then the runs and their groups;
- ``compare.csv``: the same rows, one column per number (``auc_mean``, ``auc_se``, ...);
- ``compare.png``: evaluate/reproduce: the return curves (mean over the pooled seeds, +-1 s.e.),
  a panel per method and a line per group (a panel per grid and a line per method when there is
  one group); other jobs: the headline numbers with error bars, a panel per number.

plot redraws with the same ``warp_sro.figures`` functions and the same data the job drew them
from: evaluate: curves.png (curves.csv), visitation.png (.visits.npy, summary.json); reproduce:
each grid's and figure4c.png; subgoals: sr_state.png, subgoals.png (sr.npy, subgoals.json);
incremental: l1_norms.png, final_subgoals.png (iteration_NN.npz, final.npz, summary.json). A sweep
folder redraws each complete trial.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import io
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated

import numpy as np
import tyro

from warp_sro import files, results, runfolder
from warp_sro.painter import Painter

OUT = "runs/compare"
# Not grouped by default: seed tells replicates apart; checkpoint_every changes no result; a
# reproduce run's grids list says nothing about one grid's results.
NOT_GROUPED = ("seed", "checkpoint_every", "grids")
_MISSING = object()
# Jobs whose results compare alike: a reproduce run's grids are evaluate runs.
KIND = {"reproduce": "evaluate"}


class CompareError(ValueError):
    """A path or a request compare/plot cannot use; the message names the path and what is missing."""


# ---------------------------------------------------------------- command lines


@dataclasses.dataclass
class CompareArgs:
    """A table (compare.md, compare.csv) and a figure (compare.png) of the AUC, first and last
    return (or the job's headline numbers) of runs or sweep trials, grouped by config fields:
    mean and one standard error over the per-seed values pooled over the runs of a group."""

    paths: Annotated[tuple[str, ...], tyro.conf.Positional, tyro.conf.arg(
        metavar="RUN_OR_SWEEP ...", help="run folders (a reproduce run: each of its grids) and sweep folders (their "
                                         "complete trials)")]
    by: Annotated[tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(
        metavar="FIELD", help="group by this config field (dotted, as the flags: e, sr.gamma, smdp.eps-end); repeat "
                              "for several; default: the fields that differ between the runs, but seed")] = ()
    out: str = OUT  # folder for compare.md, compare.csv and compare.png
    all: bool = False  # every numeric leaf of summary.json instead of the job's headline numbers
    quiet: bool = False  # do not print the table


@dataclasses.dataclass
class PlotArgs:
    """Redraw a run's figures from its files (curves.csv, .visits.npy, sr.npy, iteration_NN.npz,
    ...) with the functions the job drew them with; nothing is rerun. A sweep: each trial."""

    runs: Annotated[tuple[str, ...], tyro.conf.Positional, tyro.conf.arg(
        metavar="RUN ...", help="run folders (evaluate, reproduce, subgoals, incremental) or sweep folders")]
    quiet: bool = False  # do not list the files written


def main(name: str, argv: list[str]) -> int:
    """``warp-sro compare ...`` / ``warp-sro plot ...``: the exit code (0, or 2 with the reason)."""
    try:
        args = tyro.cli(CompareArgs if name == "compare" else PlotArgs, args=list(argv), prog=f"warp-sro {name}")
    except SystemExit as err:  # --help (0) or a bad flag (2)
        return int(err.code or 0)
    try:
        if name == "compare":
            result = compare(args.paths, args.by, args.out, every=args.all)
            if not args.quiet:
                print(result.text)
                for note in result.notes:
                    print(f"note: {note}")
                print(f"wrote {', '.join(str(f) for f in result.files)}")
        else:
            if not args.runs:
                raise CompareError("name a run folder to redraw (warp-sro plot RUN)")
            for run in args.runs:
                files, notes = plot(run)
                if not args.quiet:
                    print(f"{run}: redrew {', '.join(os.path.relpath(f, run) for f in files) or 'nothing'}")
                for note in notes:
                    print(f"note: {note}", file=sys.stderr)
    except (CompareError, OSError) as err:
        print(f"warp-sro {name}: error: {err}", file=sys.stderr)
        return 2
    return 0


# ---------------------------------------------------------------- reading run and sweep folders


@dataclasses.dataclass
class Unit:
    """The results of one run to compare: a run folder, or one grid of a reproduce run."""

    folder: Path  # where its files are (a reproduce run's grid folder)
    run: Path  # the run folder (a sweep trial's folder)
    name: str  # how compare.md names it
    job: str
    config: dict  # the run's config, flat: {"sr.gamma": 0.95, ...} (a grid: the reproduce config's too)
    summary: dict
    section: str  # the grid (the config's env; "" where there is none)


def _read_json(path: Path, what: str) -> dict:
    from warp_sro.files import read_json

    return read_json(path, what, CompareError)


def _is_run(p: Path) -> bool:
    return (p / "config.json").is_file() or (p / "sweep.json").is_file()


def _folder(path) -> Path:
    """``path`` as a run or sweep folder (a config.json/sweep.json named stands for its folder), or
    a CompareError naming the path and what is missing."""
    p = Path(path)
    if not p.exists():
        raise CompareError(f"{p}: no such file or folder")
    if p.is_file():
        if p.name in ("config.json", "sweep.json", "summary.json", "status.json", "subgoals.json"):
            return p.parent if _is_run(p.parent) else _folder(p.parent)
        raise CompareError(f"{p} is a file, not a run folder or a sweep folder")
    if not _is_run(p):
        inside = sorted(q.name for q in p.iterdir() if q.is_dir() and _is_run(q))
        hint = (f"; it holds these: {', '.join(inside[:8])}{', ...' if len(inside) > 8 else ''} "
                f"(name them, e.g. {p}/*)" if inside else "")
        raise CompareError(f"{p} is not a run folder or a sweep folder: it has no config.json (a run of "
                           f"warp-sro JOB) and no sweep.json (a warp-sro sweep){hint}")
    return p


def _flatten(d: dict, prefix: str = "") -> dict:
    from warp_sro.config import flatten

    return flatten(d, prefix)


def _run_units(p: Path, name: str, notes: list) -> list[Unit]:
    """The units of the run folder ``p`` (one; a reproduce run: one per finished grid)."""

    rec = _read_json(p / "config.json", "a run's settings")
    job, cfg = rec.get("job"), rec.get("config")
    if not isinstance(job, str) or not isinstance(cfg, dict):
        raise CompareError(f"{p}/config.json is not a warp-sro run's config.json (it has no \"job\" and \"config\")")
    flat = _flatten(cfg)
    state = (runfolder.read_status(p) or {}).get("state", "unknown")
    unfinished = (f"the run is {state}" + (f"; continue it with warp-sro {job} --resume --out {p}, or leave it out"
                                           if state in ("interrupted", "running") else ""))
    if job == "reproduce":
        grids = [str(g) for g in cfg.get("grids") or []] or sorted(q.name for q in p.iterdir() if
                                                                  (q / "config.json").is_file())
        units, missing = [], []
        for g in grids:
            gdir = p / g
            if not (gdir / "summary.json").is_file() or not (gdir / "config.json").is_file():
                missing.append(g)
                continue
            grec = _read_json(gdir / "config.json", "the grid's settings")
            gflat = {**flat, **_flatten(grec.get("config") or {})}
            units.append(Unit(gdir, p, f"{name}/{g}", job, gflat, _read_json(gdir / "summary.json", "results"),
                              str(gflat.get("env", g))))
        if not units:
            raise CompareError(f"{p}: a reproduce run with no finished grid (no {p / grids[0]}/summary.json)"
                               f" ({unfinished})" if grids else f"{p}: a reproduce run with no grid folder")
        if missing:
            notes.append(f"{p}: grid(s) {', '.join(missing)} not finished, left out")
        return units
    summary_file = "subgoals.json" if job == "subgoals" else "summary.json"
    if not (p / summary_file).is_file():
        raise CompareError(f"{p}: no {summary_file} ({unfinished})")
    env = flat.get("env")
    return [Unit(p, p, name, job, flat, _read_json(p / summary_file, "results"), "" if env is None else str(env))]


def _trial_folder(sweep: Path, trial: dict) -> Path:
    name = str(trial.get("name", ""))
    where = trial.get("folder")
    tries = []
    if where:
        w = Path(where)
        tries += [w] if w.is_absolute() else [sweep / w, w, sweep / "trials" / w.name]
    tries.append(sweep / "trials" / name)
    return next((t for t in tries if (t / "config.json").is_file()), tries[0])


def _sweep_units(p: Path, notes: list) -> list[Unit]:
    sw = _read_json(p / "sweep.json", "a sweep's trials")
    trials = sw.get("trials")
    if not isinstance(trials, list):
        raise CompareError(f"{p}/sweep.json has no \"trials\" list")
    units = []
    for i, t in enumerate(trials):
        t = t if isinstance(t, dict) else {}
        name = str(t.get("name", f"trial {i}"))
        status = t.get("status")
        if status != "complete":
            err = f": {t['error']}" if t.get("error") else ""
            notes.append(f"{p}: trial {name} left out ({status or 'no status'}{err})")
            continue
        folder = _trial_folder(p, t)
        try:
            units += _run_units(folder, f"{p.name}/{name}", notes)
        except CompareError as err:
            notes.append(f"{p}: trial {name} is complete in sweep.json but left out: {err}")
    if sw.get("job") and units and units[0].job != sw["job"]:
        raise CompareError(f"{p}: sweep.json says {sw['job']} but its trials are {units[0].job} runs")
    return units


def collect(paths) -> tuple[list[Unit], list[str]]:
    """The units of every path (runs and sweeps) and notes on what was left out; all of one job."""
    if not paths:
        raise CompareError("name at least one run folder or sweep folder (warp-sro compare RUN_OR_SWEEP ...)")
    units, notes = [], []
    for path in paths:
        p = Path(path)
        if p.is_dir() and (p / "compare.md").is_file() and not _is_run(p):
            notes.append(f"{p}: a comparison's folder (compare.md), left out")
            continue
        p = _folder(p)
        units += _sweep_units(p, notes) if (p / "sweep.json").is_file() else _run_units(p, str(p), notes)
    jobs = {}
    for u in units:
        jobs.setdefault(KIND.get(u.job, u.job), u.run)
    if len(jobs) > 1:
        job_of = {u.run: u.job for u in units}
        raise CompareError("runs of different jobs: " + ", ".join(
            f"{r} is {'an' if job_of[r][0] in 'aeiou' else 'a'} {job_of[r]} run" for r in jobs.values())
                           + "; compare runs of one job at a time")
    if not units:
        raise CompareError(f"nothing to compare in {', '.join(map(str, paths))}: "
                           + ("; ".join(notes) if notes else "no finished run"))
    return units, notes


# ---------------------------------------------------------------- grouping


def _norm(field: str) -> str:
    """A field as on the command line (sr.alpha-final, --e) -> its config name (sr.alpha_final, e)."""
    return ".".join(part.replace("-", "_") for part in field.strip().lstrip("-").split("."))


def _key(v):
    return json.dumps(v, sort_keys=True, default=str)


def _show(v) -> str:
    if v is _MISSING:
        return "-"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return ",".join(_show(x) for x in v)
    return str(v)


def _sort_key(values: tuple):
    return tuple((0, float(v), "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, 0.0, _show(v))
                 for v in values)


def group_fields(units: list[Unit], by=()) -> list[str]:
    """The fields to group by: ``by`` (checked: each must be a setting of some run), or the fields
    that differ between the runs of one grid (but those in NOT_GROUPED)."""
    known = list(dict.fromkeys(k for u in units for k in u.config))
    wanted = [_norm(f) for b in by for f in str(b).split(",") if f.strip()]
    if wanted:
        for f in wanted:
            if f not in known:
                close = difflib.get_close_matches(f, known, n=3, cutoff=0.5)
                raise CompareError(f"--by {f}: no run has that setting; " + (
                    f"did you mean {' or '.join(close)}?" if close else f"the settings are: {', '.join(known)}"))
        return list(dict.fromkeys(wanted))
    differ = set()
    for sec in dict.fromkeys(u.section for u in units):
        same = [u for u in units if u.section == sec]
        differ |= {k for k in known if len({_key(u.config.get(k, None)) for u in same}) > 1}
    return [k for k in known if k in differ and k not in NOT_GROUPED]


def group_label(fields: list[str], values: tuple) -> str:
    return ", ".join(f"{f}={_show(v)}" for f, v in zip(fields, values)) or "all runs"


# ---------------------------------------------------------------- the numbers of each job


def _samples(x) -> list[float]:
    """Per-seed values of a summary entry: {"per_seed": [...]} or a list of numbers (or booleans):
    those; {"mean": m} or a number: [m]."""
    if isinstance(x, dict):
        if isinstance(x.get("per_seed"), list):
            return [float(v) for v in x["per_seed"]]
        return [float(x["mean"])] if isinstance(x.get("mean"), (int, float)) else []
    if isinstance(x, bool) or isinstance(x, (int, float)):
        return [float(x)]
    if isinstance(x, list) and x and all(isinstance(v, (bool, int, float)) for v in x):
        return [float(v) for v in x]
    return []


def _leaves(d, prefix: str = ""):
    """Every numeric leaf of a summary (a {"per_seed": [...]} entry counts as one, per seed)."""
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            if isinstance(v.get("per_seed"), list):
                yield name, _samples(v)
            else:
                yield from _leaves(v, name + ".")
        elif isinstance(v, bool) or isinstance(v, (int, float)):
            if not (isinstance(v, float) and not math.isfinite(v)):
                yield name, [float(v)]


def _evaluate_items(s: dict):
    from warp_sro.evaluate import LABELS

    for m, r in (s.get("methods") or {}).items():
        yield m, r.get("label", LABELS.get(m, m)), {k: _samples(r.get(k)) for k in ("auc", "first", "last")}


def _incremental_items(s: dict):
    eb, ee = s.get("equal_budget") or {}, s.get("equal_exploration_steps") or {}
    for key, label, ms in (("incremental", "Incremental SR-options", eb.get("incremental")),
                           ("plain", "SR-options (equal budget)", eb.get("plain")),
                           ("plain_exploration_only", "SR-options (exploration steps only)", ee.get("plain")),
                           ("incremental_minus_plain", "incremental - plain (paired)",
                            eb.get("incremental_minus_plain"))):
        if ms:
            yield key, label, {k: _samples(ms.get(k)) for k in
                               ("states_reached", "subgoal_spread", "farthest_reached_from_start", "goal_reached")}


def _subgoals_items(s: dict):
    yield "", "", {"sr_error": _samples(s.get("sr_error")), "inertia": _samples(s.get("inertia")),
                   "terminates": _samples(s.get("options_terminate_from_every_state"))}


def _fetch_items(s: dict):
    k = len(s.get("options") or []) or float("nan")

    def share(key):
        v = s.get(key)
        return [float(v) / k] if isinstance(v, (int, float)) and k == k else []

    yield "", "", {"rollouts_own_cluster_psi": _samples(s.get("confusion_diagonal_fraction")),
                   "rollouts_nearest_own_centre_ee": _samples(s.get("confusion_ee_diagonal_fraction")),
                   "options_own_cluster_psi": share("options_mostly_in_own_cluster_psi"),
                   "reward_peak_own_centre": share("options_whose_reward_peaks_nearest_own_centre")}


def _every_leaf(s: dict):
    for name, values in _leaves(s):
        yield name, name, {"value": values}


@dataclasses.dataclass(frozen=True)
class Rule:
    """What compare reports of a job: the items (rows within a group), their numbers, and how."""

    items: object  # summary -> [(item key, label, {metric: per-seed values})]
    metrics: dict  # metric -> column title
    item_title: str = "method"  # "" : one row per group (no item column)
    per_seed: bool = True  # the values are per seed (a count of seeds beside the runs)
    note: str = ""


RULES = {
    "evaluate": Rule(_evaluate_items, {"auc": "AUC", "first": "first", "last": "last"},
                     note="AUC: the mean return over the evaluations; first, last: the return (greedy, mean over "
                          "pairs) at the first and the last evaluation."),
    "incremental": Rule(_incremental_items, {"states_reached": "states reached", "subgoal_spread": "sub-goal spread",
                                             "farthest_reached_from_start": "farthest reached",
                                             "goal_reached": "goal reached"},
                        note="At the equal step budget (SR-options: the plain pipeline given the incremental run's "
                             "steps); states reached: |psi(s)|_1 above the threshold; sub-goal spread: mean pairwise "
                             "distance; farthest reached: moves from the start; goal reached: share of seeds."),
    "subgoals": Rule(_subgoals_items, {"sr_error": "SR error", "inertia": "k-means inertia",
                                       "terminates": "options terminate everywhere"}, item_title="", per_seed=False,
                     note="One value per run (a subgoals run has one seed): SR error: relative error of the learnt "
                          "SR; options terminate everywhere: share of runs."),
    "fetch": Rule(_fetch_items, {"rollouts_own_cluster_psi": "roll-outs in own cluster (psi)",
                                 "rollouts_nearest_own_centre_ee": "roll-outs nearest own centre (position)",
                                 "options_own_cluster_psi": "options mostly in own cluster (psi)",
                                 "reward_peak_own_centre": "reward peaks nearest own centre"}, item_title="",
                  per_seed=False, note="One value per run: shares of the option roll-outs, and of the options."),
}
RULES["reproduce"] = RULES["evaluate"]
EVERY = Rule(_every_leaf, {"value": "value"}, item_title="number", note="Every numeric leaf of summary.json.")


# ---------------------------------------------------------------- the table


def mean_se(values) -> tuple[float, float, int]:
    """Mean, standard error (sample s.d. / sqrt(n); NaN for one value) and n."""
    x = np.asarray(values, dtype=np.float64)
    n = len(x)
    if n == 0:
        return float("nan"), float("nan"), 0
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan"), n


@dataclasses.dataclass
class Row:
    section: str
    group: tuple  # the values of the group fields
    item: str
    label: str
    stats: dict  # metric -> (mean, se, n)
    runs: int
    units: list  # the units pooled


@dataclasses.dataclass
class Comparison:
    job: str
    fields: list[str]
    rows: list[Row]
    units: list[Unit]
    groups: dict  # id(unit) -> group values
    rule: Rule
    notes: list[str]
    text: str = ""  # the tables, as printed
    files: list = dataclasses.field(default_factory=list)


def table(units: list[Unit], fields: list[str], rule: Rule) -> tuple[list[Row], dict]:
    groups = {id(u): tuple(u.config.get(f, _MISSING) for f in fields) for u in units}
    pooled = {}  # (section, group, item) -> [label, {metric: values}, units]
    for u in units:
        for item, label, metrics in rule.items(u.summary):
            entry = pooled.setdefault((u.section, groups[id(u)], item), [label, {}, []])
            entry[2].append(u)
            for m, values in metrics.items():
                entry[1].setdefault(m, []).extend(values)
    sections = list(dict.fromkeys(u.section for u in units))
    items = list(dict.fromkeys(k[2] for k in pooled))
    keys = sorted(pooled, key=lambda k: (sections.index(k[0]), items.index(k[2]), _sort_key(k[1])))
    rows = [Row(k[0], k[1], k[2], pooled[k][0], {m: mean_se(pooled[k][1].get(m, [])) for m in rule.metrics},
                len(pooled[k][2]), pooled[k][2]) for k in keys]
    return rows, groups


def _decimals(se: float, mean: float) -> int:
    if math.isfinite(se) and se > 0:
        return int(min(6, max(0, 1 - math.floor(math.log10(se)))))
    a = abs(mean)
    return 3 if a == 0 or not math.isfinite(a) else int(min(6, max(0, 2 - math.floor(math.log10(a)))))


def fmt(mean: float, se: float, n: int) -> str:
    """``0.812 ± 0.034`` (decimals from the standard error); one value: the value alone."""
    if n == 0:
        return "-"
    if n > 1 and se == 0:  # every value the same
        return f"{mean:.4g} ± 0"
    d = _decimals(se, mean)
    return f"{mean:.{d}f}" + (f" ± {se:.{d}f}" if n > 1 else "")


def _md(header: list[str], body: list[list[str]], right: set[int]) -> str:
    widths = [max([len(h)] + [len(r[i]) for r in body]) for i, h in enumerate(header)]

    def line(cells):
        return "| " + " | ".join(c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in
                                 enumerate(zip(cells, widths))) + " |"

    sep = "|" + "|".join(("-" * (w + 1) + ":") if i in right else "-" * (w + 2) for i, w in enumerate(widths)) + "|"
    return "\n".join([line(header), sep, *(line(r) for r in body)])


def render(c: Comparison) -> str:
    """The tables (one per grid), as markdown that also reads as plain text."""
    rule, out = c.rule, []
    show_item = bool(rule.item_title) and any(r.item for r in c.rows)
    for sec in dict.fromkeys(r.section for r in c.rows):
        rows = [r for r in c.rows if r.section == sec]
        header = [*c.fields, *([rule.item_title] if show_item else []),
                  "runs / seeds" if rule.per_seed else "runs", *rule.metrics.values()]
        body = []
        for r in rows:
            n = max((s[2] for s in r.stats.values()), default=0)
            body.append([*(_show(v) for v in r.group), *([r.label] if show_item else []),
                         f"{r.runs} / {n}" if rule.per_seed else str(r.runs),
                         *(fmt(*r.stats[m]) for m in rule.metrics)])
        first_number = len(c.fields) + show_item
        if sec:
            out.append(f"## {sec}\n")
        out.append(_md(header, body, set(range(first_number, len(header)))) + "\n")
    return "\n".join(out)


def _csv(c: Comparison) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    metrics = list(c.rule.metrics)
    w.writerow(["env", *c.fields, c.rule.item_title or "item", "label", "runs", "n",
                *(f"{m}_{s}" for m in metrics for s in ("mean", "se"))])

    def num(v):
        return "" if not math.isfinite(v) else repr(v)

    for r in c.rows:
        n = max((s[2] for s in r.stats.values()), default=0)
        w.writerow([r.section, *(v if isinstance(v, (str, int, float)) else _show(v) for v in r.group),
                    r.item, r.label, r.runs, n,
                    *(num(r.stats[m][k]) for m in metrics for k in (0, 1))])
    return buf.getvalue()


def _runs_md(c: Comparison) -> str:
    env = any(u.section for u in c.units)
    seed = "seed" not in c.fields and any("seed" in u.config for u in c.units)
    header = ["run", *(["env"] if env else []), *c.fields, *(["seed"] if seed else [])]
    body = [[u.name, *([u.section] if env else []), *(_show(v) for v in c.groups[id(u)]),
             *([_show(u.config.get("seed", _MISSING))] if seed else [])] for u in c.units]
    return _md(header, body, set())


def _mixed(c: Comparison) -> list[str]:
    """Notes on rows that pool runs whose settings differ in more than the seed."""
    notes = []
    for r in c.rows:
        if r.runs < 2:
            continue
        known = dict.fromkeys(k for u in r.units for k in u.config)
        differ = [k for k in known if k not in NOT_GROUPED and len({_key(u.config.get(k)) for u in r.units}) > 1]
        if differ:
            where = f"{r.section}: " if r.section else ""
            notes.append(f"{where}the row of {group_label(c.fields, r.group)} pools runs that also differ in "
                         f"{', '.join(differ)}")
    return list(dict.fromkeys(notes))


def compare(paths, by=(), out=OUT, every: bool = False) -> Comparison:
    """Read the runs, group and pool them, write compare.md, compare.csv and compare.png in ``out``."""

    units, notes = collect(paths)
    job = units[0].job if len({u.job for u in units}) == 1 else KIND.get(units[0].job, units[0].job)
    rule = EVERY if every or job not in RULES else RULES[job]
    fields = group_fields(units, by)
    rows, groups = table(units, fields, rule)
    if not rows:
        raise CompareError(f"no numbers to compare in the summaries of {', '.join(str(u.folder) for u in units)}")
    c = Comparison(job, fields, rows, units, groups, rule, notes)
    c.notes = notes + _mixed(c)
    c.text = render(c)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CompareError(f"--out {out}: cannot create it ({err.strerror})") from None
    figure, why = draw(c, out / "compare.png")
    if not figure:
        c.notes.append(f"no compare.png: {why}")
    n_runs = len({u.run for u in units})
    by_text = f"Grouped by {', '.join(fields)}" if fields else "One group (the runs differ in no setting but the seed)"
    by_text += " (the given --by fields)." if by else (" (the settings that differ between the runs; choose with --by "
                                                       "FIELD)." if fields else ".")
    pooled = ("Each row pools the per-seed values of its group's runs: the mean ± one standard error over all the "
              "pooled seeds (runs / seeds: how many)." if rule.per_seed else
              "Each row: the mean ± one standard error over its group's runs.")
    md = [f"# Comparison of {n_runs} {job} run{'s' * (n_runs != 1)}", "", by_text, pooled, rule.note, "", c.text]
    if figure:
        md += ["![compare](compare.png)", ""]
    md += ["## Runs", "", _runs_md(c), ""]
    if c.notes:
        md += ["## Notes", "", *(f"- {n}" for n in c.notes), ""]
    c.files = [files.write_text(out / "compare.md", "\n".join(md)), files.write_text(out / "compare.csv", _csv(c))]
    if figure:
        c.files.append(out / "compare.png")
    return c


# ---------------------------------------------------------------- the figure


def _pooled_curves(units: list[Unit]) -> dict:
    """{method: [(steps, per-seed values (seeds, n))]} of the units' curves.csv, the seeds of runs
    with the same evaluation steps stacked."""
    out = {}
    for u in units:
        path = u.folder / "curves.csv"
        if not path.is_file():
            continue
        for m, (x, y) in results.read_curves(path).items():
            lines = out.setdefault(m, [])
            same = next((i for i, (x0, _) in enumerate(lines) if np.array_equal(x0, x)), None)
            if same is None:
                lines.append((x, y))
            else:
                lines[same] = (x, np.vstack([lines[same][1], y]))
    return out


def _runs(c: Comparison) -> str:
    n = len({u.run for u in c.units})
    return f"{n} run{'s' * (n != 1)}"


def draw(c: Comparison, path: Path) -> tuple[bool, str]:
    """compare.png; (False, why) where there is nothing to draw."""
    from warp_sro import figures

    if c.rule is EVERY:
        return False, "no figure of every summary number (without --all, the headline numbers are drawn)"
    sections = list(dict.fromkeys(r.section for r in c.rows))
    groups = sorted(dict.fromkeys(r.group for r in c.rows), key=_sort_key)
    glabels = {g: group_label(c.fields, g) for g in groups}
    if c.job in ("evaluate", "reproduce"):
        labels = {r.item: r.label for r in c.rows}
        grid = {}  # section -> {method label: {line label: (x, y)}}
        for r in c.rows:
            for m, lines in _pooled_curves(r.units).items():
                if m != r.item:
                    continue
                for x, y in lines:
                    name = glabels[r.group] + (f" ({int(x[-1]):,} steps)" if len(lines) > 1 else "")
                    grid.setdefault(r.section, {}).setdefault(labels[m], {})[name] = (x, y)
        if not grid:
            return False, "no curves.csv in the runs"
        if len(groups) == 1:  # a panel per grid, a line per method
            rows = [("", {sec or "return": {(m if len(lines) == 1 else f"{m} {name}"): xy
                                            for m, lines in panels.items() for name, xy in lines.items()}
                          for sec, panels in grid.items()})]
        elif len(grid) == 1:  # one grid: a panel per method, three to a row
            sec, panels = next(iter(grid.items()))
            items = list(panels.items())
            rows = [(sec, dict(items[i:i + 3])) for i in range(0, len(items), 3)]
        else:  # a row per grid, a panel per method
            rows = list(grid.items())
        one = f"; {glabels[groups[0]]}" if len(groups) == 1 and c.fields else ""
        figures.curve_grid(rows, path, "training steps", "return (greedy, mean over pairs)",
                           f"{c.job}: {_runs(c)}; mean over the pooled seeds (band: ±1 s.e.){one}")
        return True, ""
    panels = {}
    for m, title in c.rule.metrics.items():
        lines = {}
        for r in c.rows:
            mean, se, n = r.stats[m]
            if n == 0 or "_minus_" in r.item:  # a paired difference: in the table, off the figure's scale
                continue
            g = (f"{r.section}\n" if len(sections) > 1 else "") + glabels[r.group].replace(", ", "\n")
            entry = lines.setdefault(r.label, ([], [], []))
            entry[0].append(g)
            entry[1].append(mean)
            entry[2].append(se)
        if lines:
            panels[title] = lines
    if not panels:
        return False, "no numbers to draw"
    figures.metric_points(panels, path, f"{c.job}: {_runs(c)}; mean ± 1 s.e. "
                                        f"({'over the pooled seeds' if c.rule.per_seed else 'over the runs'})")
    return True, ""


# ---------------------------------------------------------------- plot


def _config(cls, rec: dict, p: Path):
    from warp_sro.config import from_dict

    try:
        return from_dict(cls, rec.get("config") or {})
    except (ValueError, TypeError) as err:
        raise CompareError(f"{p}/config.json: {err} (written by another version of warp-sro?)") from None


def _world(env: str, p: Path):
    from warp_sro import gridworld

    try:
        return gridworld.load(env)
    except (FileNotFoundError, ValueError, OSError) as err:
        raise CompareError(f"{p}: cannot load its map {env!r} ({err})") from None


def _states(world, cells) -> np.ndarray:
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    return world.state_index[cells[:, 0], cells[:, 1]].astype(np.int64)


def _need(p: Path, *names: str):
    for n in names:
        if not (p / n).is_file():
            raise CompareError(f"{p}: no {n}, nothing to redraw from")


def plot(path) -> tuple[list[Path], list[str]]:
    """Redraw the figures of the run (or of each complete trial of the sweep) in ``path``:
    (the files written, notes on what could not be redrawn)."""
    p = _folder(path)
    if (p / "sweep.json").is_file():
        files, notes = [], []
        for u in _sweep_units(p, notes):
            f, n = plot(u.run)
            files += f
            notes += n
        return files, notes
    rec = _read_json(p / "config.json", "a run's settings")
    job = rec.get("job")
    draw_job = {"evaluate": _plot_evaluate, "reproduce": _plot_reproduce, "subgoals": _plot_subgoals,
                "incremental": _plot_incremental}.get(job)
    if job == "fetch":
        raise CompareError(f"{p}: a fetch run's figures are drawn from the sampled end-effector positions and the "
                           "option roll-outs, which the run does not save; rerun it to redraw them")
    if draw_job is None:
        raise CompareError(f"{p}/config.json: job {job!r} has no figures plot can redraw "
                           "(evaluate, reproduce, subgoals, incremental)")
    try:
        return draw_job(p, rec)
    except KeyError as err:
        raise CompareError(f"{p}: its files lack {err} (written by another version of warp-sro?)") from None


def _plot_evaluate(p: Path, rec: dict) -> tuple[list[Path], list[str]]:
    from warp_sro.evaluate import EvaluateConfig
    from warp_sro.jobs import evaluate as ev_job

    c = _config(EvaluateConfig, rec, p)
    _need(p, "curves.csv")
    world = _world(c.env, p)
    data = results.read_curves(p / "curves.csv")
    missing = [m for m in c.methods if m not in data]
    if missing:
        raise CompareError(f"{p}/curves.csv has no rows of {', '.join(missing)} (config.json's methods)")
    steps = data[c.methods[0]][0]
    curves = np.stack([data[m][1] for m in c.methods])  # (methods, seeds, evals), as the evaluator's
    why = None
    if not (p / "summary.json").is_file():
        why = "no summary.json (the run is unfinished)"
    elif not (p / ".visits.npy").is_file():
        why = "no .visits.npy (written by evaluate runs of this version and later)"
    if why is None:
        summary = _read_json(p / "summary.json", "results")
        visits = np.load(p / ".visits.npy")
        subgoals = _states(world, summary["subgoals"][0])
        e_vis = [float(r) for r in summary["visitation"]["ratios"]]
        ev_job.draw(p, world, c, curves, steps, visits, subgoals, e_vis)
        return [p / "curves.png", p / "visitation.png"], []
    # Only the curves: the job's draw into a scratch folder (with a blank visitation), curves.png kept.
    with tempfile.TemporaryDirectory(dir=p, prefix=".plot") as tmp:
        ev_job.draw(Path(tmp), world, c, curves, steps, np.zeros((1, world.nstate)), [], [1.0])
        shutil.copyfile(Path(tmp) / "curves.png", Path(tmp) / "keep.png")
        os.replace(Path(tmp) / "keep.png", p / "curves.png")
    return [p / "curves.png"], [f"{p}: visitation.png not redrawn: {why}"]


def _plot_reproduce(p: Path, rec: dict) -> tuple[list[Path], list[str]]:
    files, notes, done = [], [], []
    for g in (rec.get("config") or {}).get("grids") or []:
        gdir = p / str(g)
        if not (gdir / "curves.csv").is_file() or not (gdir / "config.json").is_file():
            notes.append(f"{gdir}: no curves.csv, left out")
            continue
        f, n = _plot_evaluate(gdir, _read_json(gdir / "config.json", "the grid's settings"))
        files, notes, done = files + f, notes + n, done + [str(g)]
    if not done:
        raise CompareError(f"{p}: no grid folder with curves.csv, nothing to redraw from")
    from warp_sro.jobs import reproduce as rp_job

    with Painter() as painter:
        rp_job.draw_figure4c(painter, p, done)
    return files + [p / "figure4c.png"], notes


def _plot_subgoals(p: Path, rec: dict) -> tuple[list[Path], list[str]]:
    from warp_sro import figures
    from warp_sro.jobs import subgoals as sg_job
    from warp_sro.pipeline import central_state

    c = _config(sg_job.Config, rec, p)
    _need(p, "subgoals.json", "sr.npy")
    world = _world(c.env, p)
    summary = _read_json(p / "subgoals.json", "the sub-goals")
    sr = np.load(p / "sr.npy")
    sr_state = sg_job.parse_cell(world, c.sr_state, "sr_state") if c.sr_state else central_state(world)
    # As warp_sro.jobs.subgoals.write_outputs draws them.
    states = np.asarray(summary["subgoal_states"])
    panels = [("SR-options (clusters, sub-goals)", np.asarray(summary["labels"]), states)]
    if summary.get("eigen_subgoals") is not None:
        panels.append(("Eigen-options (sub-goals)", None, _states(world, summary["eigen_subgoals"])))
    figures.sr_of_state(world, sr[sr_state], sr_state, p / "sr_state.png")
    figures.subgoal_panels(world, panels, p / "subgoals.png", suptitle=f"{world.name}: k = {len(states)}")
    return [p / "sr_state.png", p / "subgoals.png"], []


def _plot_incremental(p: Path, rec: dict) -> tuple[list[Path], list[str]]:
    from warp_sro import figures
    from warp_sro.incremental import parse_start
    from warp_sro.jobs import incremental as inc_job

    c = _config(inc_job.Config, rec, p)
    world = _world(c.env, p)
    start = parse_start(world, c.start)
    names = sorted(p.glob("iteration_[0-9][0-9]*.npz"))
    if not names:
        raise CompareError(f"{p}: no iteration_NN.npz, nothing to redraw from")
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
    summary = _read_json(p / "summary.json", "results")
    thr = float(summary.get("reach_threshold", c.incremental.reach_threshold))

    def result(prefix, **extra):
        l1 = final[f"{prefix}_l1"]
        return SimpleNamespace(l1=l1, reached=(l1 > thr).sum(axis=1),
                               subgoals=SimpleNamespace(states=final[f"{prefix}_subgoals"]), **extra)

    # The job's own draw, given what it drew from (a Prepared and a Comparison), read back.
    cmp = SimpleNamespace(incremental=result("incremental", iterations=its,
                                             total_steps=int(summary["budget"]["incremental_total"])),
                          plain=result("plain"))
    inc_job.draw(p, SimpleNamespace(world=world, start=start, goal=world.top_right()), cmp)
    return [p / "l1_norms.png", p / "final_subgoals.png"], []
