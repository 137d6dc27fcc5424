"""``warp-sro compare RUN_OR_SWEEP ... [--by FIELD ...] [--out DIR] [--all]``: a table and a figure
comparing runs (a reproduce run: each finished grid) and sweeps (their complete trials), read
through ``warp_sro.runs.results`` and grouped by config fields (dotted, as the flags: ``--by e --by
sr.gamma``; default: those that differ between the runs of one grid, but ``seed``). To --out:

- ``compare.md``: per grid, a row per (group, item): the mean ± one standard error (``warp_sro.analysis.stats``;
  one value: "(1 seed)") of the job's headline numbers (its ``Job.compare`` rule, e.g. evaluate's ``COMPARE``; ``--all``:
  every numeric leaf of summary.json) over the per-seed values of the group's runs, pooled; the runs;
- ``compare.csv``: the same rows, a column per number (``auc_mean``, ``auc_se``; no s.e.: empty);
- ``compare.png``: runs with curves (evaluate, reproduce): the return curves (mean over the pooled seeds, ±1 s.e.), a
  panel per method, a line per group (one group: a panel per grid, a line per method); other jobs:
  the headline numbers with error bars, a panel per number;
- ``compare_profile.png`` and compare.md's probability of improvement (``compare_stats``).

``--stat iqm`` and ``--ci t|bootstrap``: 95 % intervals in place of ± 1 s.e., in the tables and the
figures (``warp_sro.jobs.compare_stats``).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Annotated, Literal

import tyro

from warp_sro import figures, jobs
from warp_sro.analysis import stats
from warp_sro.base.config import flatten
from warp_sro.jobs import compare_stats as cs
from warp_sro.runs import files, results
from warp_sro.runs.numbers import EVERY, Rule  # a job's own rule is its Job.compare

OUT = "runs/compare"
# Not grouped by default: seed tells replicates apart; the checkpoint settings change no result; a
# reproduce run's grids list says nothing about one grid's results.
NOT_GROUPED = ("seed", "checkpoint_every", "checkpoint_seconds", "grids")
_MISSING = object()
# Jobs whose results compare alike: a reproduce run's grids are evaluate runs.
KIND = {"reproduce": "evaluate"}
# What compare refuses (a path warp_sro.runs.results cannot read, or a request): the message names it.
CompareError = results.ResultsError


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
    stat: Literal["mean", "iqm"] = "mean"  # the statistic of each row: the mean or the interquartile mean
    ci: Literal["se", "t", "bootstrap"] | None = None  # its error: 1 s.e. or a 95% t or bootstrap interval (None: se for the mean, bootstrap for the IQM)
    quiet: bool = False  # do not print the table


def main(name: str, argv: list[str]) -> int:
    """``warp-sro compare ...``: the exit code (0, or 2 with the reason)."""
    def body(args: CompareArgs):
        result = compare(args.paths, args.by, args.out, every=args.all, stat=args.stat, ci=args.ci)
        if not args.quiet:
            print(result.text)
            for note in result.notes:
                print(f"note: {note}")
            print(f"wrote {', '.join(str(f) for f in result.files)}")

    return jobs.command(name, CompareArgs, argv, body)


# ---------------------------------------------------------------- the runs to compare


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


def _run_units(p: Path, name: str, notes: list) -> list[Unit]:
    """The units of the run folder ``p`` (one; a reproduce run: one per finished grid)."""
    run = results.read_run(p)
    found, missing = results.outcomes(run, *jobs.reads(run.job))
    if missing:
        notes.append(f"{p}: grid(s) {', '.join(missing)} not finished, left out")
    units = []
    for o in found:  # a grid's config: the reproduce run's, then the grid's own
        flat = flatten(run.config) | (flatten(o.config) if o.grid else {})
        units.append(Unit(o.folder, p, f"{name}/{o.grid}" if o.grid else name, run.job, flat, o.summary,
                          str(flat.get("env") or o.grid)))
    return units


def _sweep_units(p: Path, notes: list) -> list[Unit]:
    sw = results.read_sweep(p)
    units = []
    for t in sw.trials:
        if t.status != "complete":
            notes.append(f"{p}: {t.left_out}")
            continue
        try:
            units += _run_units(t.folder, f"{p.name}/{t.name}", notes)
        except CompareError as err:
            notes.append(f"{p}: trial {t.name} is complete in sweep.json but left out: {err}")
    if sw.job and units and units[0].job != sw.job:
        raise CompareError(f"{p}: sweep.json says {sw.job} but its trials are {units[0].job} runs")
    return units


def collect(paths) -> tuple[list[Unit], list[str]]:
    """The units of every path (runs and sweeps) and notes on what was left out; all of one job."""
    if not paths:
        raise CompareError("name at least one run folder or sweep folder (warp-sro compare RUN_OR_SWEEP ...)")
    units, notes, seen = [], [], {}
    for path in paths:
        p = Path(path)
        if p.is_dir() and (p / "compare.md").is_file() and not (results.is_run(p) or results.is_sweep(p)):
            notes.append(f"{p}: a comparison's folder (compare.md), left out")
            continue
        p = results.folder(p)
        for u in _sweep_units(p, notes) if results.is_sweep(p) else _run_units(p, str(p), notes):
            key = Path(u.folder).resolve()
            if key in seen:  # a run named twice (its folder and its config.json, or a sweep and its trial)
                notes.append(f"{path}: {u.folder} is {seen[key]} again, counted once")
                continue
            seen[key] = u.folder
            units.append(u)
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




# ---------------------------------------------------------------- the table


@dataclasses.dataclass
class Row:
    section: str
    group: tuple  # the values of the group fields
    item: str
    label: str
    stats: dict  # metric -> stats.summary's (mean, s.e. (None for one value), n)
    runs: int
    units: list  # the units pooled
    values: dict = dataclasses.field(default_factory=dict)  # metric -> the pooled values
    est: dict = dataclasses.field(default_factory=dict)  # with an interval: metric -> (statistic, (low, high), n)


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
    interval: tuple | None = None  # (stat, ci) with 95 % intervals; None: mean ± 1 s.e.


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
    rows = [Row(k[0], k[1], k[2], pooled[k][0], {m: stats.summary(pooled[k][1].get(m, [])) for m in rule.metrics},
                len(pooled[k][2]), pooled[k][2], {m: pooled[k][1].get(m, []) for m in rule.metrics}) for k in keys]
    return rows, groups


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
                         *(stats.fmt(*r.stats[m]) if c.interval is None else stats.fmt_ci(*r.est[m])
                           for m in rule.metrics)])
        first_number = len(c.fields) + show_item
        if sec:
            out.append(f"## {sec}\n")
        out.append(cs.md_table(header, body, set(range(first_number, len(header)))) + "\n")
    return "\n".join(out)


def _runs_md(c: Comparison) -> str:
    env = any(u.section for u in c.units)
    seed = "seed" not in c.fields and any("seed" in u.config for u in c.units)
    header = ["run", *(["env"] if env else []), *c.fields, *(["seed"] if seed else [])]
    body = [[u.name, *([u.section] if env else []), *(_show(v) for v in c.groups[id(u)]),
             *([_show(u.config.get("seed", _MISSING))] if seed else [])] for u in c.units]
    return cs.md_table(header, body, set())


def _mixed(c: Comparison) -> list[str]:
    """Notes on rows that pool runs whose settings differ in more than the seed."""
    notes = []
    for r in (r for r in c.rows if r.runs > 1):
        known = dict.fromkeys(k for u in r.units for k in u.config)
        differ = [k for k in known if k not in NOT_GROUPED and len({_key(u.config.get(k)) for u in r.units}) > 1]
        if differ:
            where = f"{r.section}: " if r.section else ""
            notes.append(f"{where}the row of {group_label(c.fields, r.group)} pools runs that also differ in "
                         f"{', '.join(differ)}")
    return list(dict.fromkeys(notes))


def compare(paths, by=(), out=OUT, every: bool = False, stat: str = "mean", ci: str | None = None) -> Comparison:
    """Read the runs, group and pool them, write compare.md, compare.csv, compare.png and
    compare_profile.png in ``out`` (``stat``, ``ci``: see ``compare_stats``)."""
    stat, ci = cs.resolve(stat, ci)
    units, notes = collect(paths)
    job = units[0].job if len({u.job for u in units}) == 1 else KIND.get(units[0].job, units[0].job)
    rule = EVERY if every or job not in jobs.JOBS else jobs.get(job).compare or EVERY
    fields = group_fields(units, by)
    rows, groups = table(units, fields, rule)
    if not rows:
        raise CompareError(f"no numbers to compare in the summaries of {', '.join(str(u.folder) for u in units)}")
    c = Comparison(job, fields, rows, units, groups, rule, notes, interval=None if ci == "se" else (stat, ci))
    for r in rows if c.interval else ():
        r.est = {m: cs.estimate(r.values.get(m, []), stat, ci) for m in rule.metrics}
    few = cs.few_seeds([len(v) for r in rows for v in r.values.values()], ci) if c.interval else None
    if few is not None:
        warnings.warn(cs.FewSeedsWarning(few), stacklevel=2)
        notes = [*notes, few]
    c.notes = notes + _mixed(c)
    c.text = render(c)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CompareError(f"--out {out}: cannot create it ({err.strerror})") from None
    # Everything is made in a scratch folder first and moved into --out only once all of it is made:
    # a comparison that fails (a damaged returns.npz) leaves the earlier comparison's files as they were.
    with tempfile.TemporaryDirectory(dir=out, prefix=".compare-") as scratch:
        made = _write(c, Path(scratch), by, stat, ci)
        c.files = []
        for name in made:
            os.replace(Path(scratch) / name, out / name)
            c.files.append(out / name)
    return c


def _write(c: Comparison, tmp: Path, by, stat: str, ci: str | None) -> list[str]:
    """The comparison's files, in ``tmp``; returns the names made."""
    units, fields, rule, job = c.units, c.fields, c.rule, c.job
    figure, why = draw(c, tmp / "compare.png")
    if not figure:
        c.notes.append(f"no compare.png: {why}")
    profile, why = cs.draw_profiles(c, tmp / "compare_profile.png", lambda g: group_label(fields, g), figures)
    if not profile:
        c.notes.append(f"no compare_profile.png: {why}")
    n_runs = len({u.run for u in units})
    by_text = f"Grouped by {', '.join(fields)}" if fields else "One group (the runs differ in no setting but the seed)"
    by_text += " (the given --by fields)." if by else (" (the settings that differ between the runs; choose with --by "
                                                       "FIELD)." if fields else ".")
    pooled = ("Each row pools the per-seed values of its group's runs: the mean ± one standard error over all the "
              "pooled seeds (runs / seeds: how many)." if rule.per_seed else
              "Each row: the mean ± one standard error over its group's runs.")
    if c.interval:
        pooled = pooled.replace("the mean ± one standard error", {"t": "the mean [its 95 % Student-t interval, n − 1 "
                                "d.o.f.]", "bootstrap": f"the {'IQM (interquartile mean)' if stat == 'iqm' else 'mean'} "
                                "[its 95 % bootstrap interval, 2,000 replicates, seed 0]"}[ci])
    md = [f"# Comparison of {n_runs} {job} run{'s' * (n_runs != 1)}", "", by_text, pooled, rule.note, "", c.text]
    if figure:
        md += ["![compare](compare.png)", ""]
    md += cs.improvement_md(c, lambda g: group_label(fields, g))
    if profile:
        md += ["## Performance profiles", "", "![performance profiles](compare_profile.png)", ""]
    md += ["## Runs", "", _runs_md(c), ""]
    if c.notes:
        md += ["## Notes", "", *(f"- {n}" for n in c.notes), ""]
    files.write_text(tmp / "compare.md", "\n".join(md))
    files.write_text(tmp / "compare.csv", cs.csv_text(c, _show))
    return [name for name, made in (("compare.md", True), ("compare.csv", True), ("compare.png", figure),
                                    ("compare_profile.png", profile)) if made]


# ---------------------------------------------------------------- the figure


def draw(c: Comparison, path: Path) -> tuple[bool, str]:
    """compare.png; (False, why) where there is nothing to draw."""
    n_runs = len({u.run for u in c.units})
    runs = f"{n_runs} run{'s' * (n_runs != 1)}"
    if c.rule is EVERY:
        return False, "no figure of every summary number (without --all, the headline numbers are drawn)"
    sections = list(dict.fromkeys(r.section for r in c.rows))
    groups = sorted(dict.fromkeys(r.group for r in c.rows), key=_sort_key)
    glabels = {g: group_label(c.fields, g) for g in groups}
    if c.rule.curves:
        labels = {r.item: r.label for r in c.rows}
        grid = {}  # section -> {method label: {line label: (x, y)}}
        for r in c.rows:
            for m, lines in results.pooled_curves([u.folder for u in r.units]).items():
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
        band = "mean (band: ±1 s.e.)" if c.interval is None else (
            f"{c.interval[0]} (band: 95 % {c.interval[1]}{' interval' if c.interval[1] == 't' else ''})")
        figures.curve_grid(rows, path, "training steps", "return (greedy, mean over pairs)",
                           f"{c.job}: {runs}; {band} over the pooled seeds{one}", interval=c.interval)
        return True, ""
    panels = {}
    for m, title in c.rule.metrics.items():
        lines = {}
        for r in c.rows:
            mean, se, n = r.stats[m]
            if n == 0 or "_minus_" in r.item:  # a paired difference: in the table, off the figure's scale
                continue
            g = (f"{r.section}\n" if len(sections) > 1 else "") + glabels[r.group].replace(", ", "\n")
            if c.interval:
                mean, se, _ = r.est[m]
            for column, v in zip(lines.setdefault(r.label, ([], [], [])), (g, mean, se)):  # se None: no bar
                column.append(v)
        if lines:
            panels[title] = lines
    if not panels:
        return False, "no numbers to draw"
    figures.metric_points(panels, path, f"{c.job}: {runs}; " + ("mean ± 1 s.e. " if c.interval is None else
                                        f"{c.interval[0]} [95 % {c.interval[1]} interval] ") +
                                        f"({'over the pooled seeds' if c.rule.per_seed else 'over the runs'})")
    return True, ""
