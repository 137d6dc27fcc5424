"""The statistics of ``warp-sro compare`` beyond the mean ± one standard error, and its tables'
text: every number from ``warp_sro.analysis.stats`` and ``warp_sro.analysis.bootstrap``.

- ``--stat mean|iqm --ci se|t|bootstrap``: each row's mean (± 1 s.e.: ``se``, the default for the
  mean), or its mean with the 95 % Student-t interval at n - 1 d.o.f. (``t``), or its mean or IQM
  with the 95 % bootstrap interval over its pooled seeds (``bootstrap``, the default for the IQM);
  the curves' bands are the same intervals;
- the probability of improvement P(X > Y) of the first number (AUC for evaluate runs) between the
  items of a group and between the groups of an item, over the pooled seeds, with strata the grids
  (rliable's stratified bootstrap: seeds resampled within each grid);
- performance profiles: per grid, the fraction of runs whose first number exceeds tau, a line per
  row (evaluate runs with returns.npz: each learner's AUC, one per (seed, pair); otherwise the
  per-seed values), with 95 % bootstrap bands.
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np

from warp_sro.analysis import bootstrap, stats
from warp_sro.runs import results

STATS = ("mean", "iqm")
CIS = ("se", "t", "bootstrap")
# The fewest values whose 95 % interval says something: a percentile bootstrap of n values never
# reaches past their range, and with fewer than 5 its 2.5 % and 97.5 % quantiles are about the
# smallest and the largest value (3 seeds: [min, max]); a t interval needs 2.
FEWEST = {"bootstrap": 5, "t": 2}


class FewSeedsWarning(UserWarning):
    """A 95 % interval asked of too few values (seeds) to mean what it says."""


def few_seeds(ns, ci: str) -> str | None:
    """The warning's text where the fewest values of a row (``ns``: each row's n) are too few for
    the interval ``ci``, else None."""
    need = FEWEST.get(ci)
    low = min((n for n in ns if n > 0), default=None)
    if need is None or low is None or low >= need:
        return None
    what = ("a percentile bootstrap interval of so few values is about their smallest to their largest, not a "
            "95 % interval" if ci == "bootstrap" else "no interval can be given")
    return (f"warning: some rows pool only {low} value(s) (seeds) and --ci {ci} needs at least {need}: {what}; "
            f"run more seeds (at least {need}), or read the rows as ranges")


def resolve(stat: str, ci: str | None) -> tuple[str, str]:
    """(stat, ci) with the default interval (the mean: ± 1 s.e.; the IQM: bootstrap); a t interval or
    a standard error of the IQM is refused (they are intervals of a mean)."""
    if stat not in STATS:
        raise results.ResultsError(f"--stat {stat}: choose one of {', '.join(STATS)}")
    ci = ci or ("se" if stat == "mean" else "bootstrap")
    if ci not in CIS:
        raise results.ResultsError(f"--ci {ci}: choose one of {', '.join(CIS)}")
    if stat == "iqm" and ci != "bootstrap":
        raise results.ResultsError(f"--stat iqm --ci {ci}: a {'t interval' if ci == 't' else 'standard error'} is "
                                   "one of a mean; the IQM's interval is the bootstrap's (--ci bootstrap)")
    return stat, ci


def estimate(values, stat: str, ci: str) -> tuple[float, tuple[float, float] | None, int]:
    """(the statistic, its 95 % interval (None with one value), n) of a row's pooled values."""
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    if ci == "t":
        return (stats.mean(x) if x.size else float("nan")), stats.t_interval(x), int(x.size)
    e = bootstrap.estimate(x, stat)
    return e.point, e.ci, e.n


def md_table(header: list[str], body: list[list[str]], right: set[int]) -> str:
    """A markdown table that also reads as plain text (columns in ``right`` right-aligned)."""
    widths = [max([len(h)] + [len(r[i]) for r in body]) for i, h in enumerate(header)]

    def line(cells):
        return "| " + " | ".join(c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in
                                 enumerate(zip(cells, widths))) + " |"

    sep = "|" + "|".join(("-" * (w + 1) + ":") if i in right else "-" * (w + 2) for i, w in enumerate(widths)) + "|"
    return "\n".join([line(header), sep, *(line(r) for r in body)])


def csv_text(c, show) -> str:
    """compare.csv: a row per table row; ``{metric}_mean``, ``{metric}_se`` (with an interval:
    ``{metric}_{stat}``, ``{metric}_low``, ``{metric}_high``); an empty cell where there is none."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    metrics = list(c.rule.metrics)
    cols = ("mean", "se") if c.interval is None else (c.interval[0], "low", "high")
    w.writerow(["env", *c.fields, c.rule.item_title or "item", "label", "runs", "n",
                *(f"{m}_{s}" for m in metrics for s in cols)])

    def num(v):
        return "" if v is None or not math.isfinite(v) else repr(v)

    def cells(r, m):
        if c.interval is None:
            return [num(r.stats[m][0]), num(r.stats[m][1])]
        point, ci, _ = r.est[m]
        return [num(point), *((num(ci[0]), num(ci[1])) if ci else ("", ""))]

    for r in c.rows:
        n = max((s[2] for s in r.stats.values()), default=0)
        w.writerow([r.section, *(v if isinstance(v, (str, int, float)) else show(v) for v in r.group),
                    r.item, r.label, r.runs, n, *(x for m in metrics for x in cells(r, m))])
    return buf.getvalue()


# ---------------------------------------------------------------- probability of improvement


def _strata(c, pick) -> dict:
    """{key: {section: values}} of the first metric, for the rows that ``pick(row)`` keys."""
    metric = next(iter(c.rule.metrics))
    out = {}
    for r in c.rows:
        out.setdefault(pick(r), {})[r.section] = r.values.get(metric, [])
    return out


def improvement(c, label) -> list[dict]:
    """P(X > Y) of the first number for every pair of items within a group, and (several groups)
    every pair of groups for an item; strata: the grids both have. [{"within", "x", "y", "p",
    "low", "high", "grids"}]."""
    out = []
    labels = {r.item: r.label for r in c.rows}

    def pairs(within: str, keyed: dict, name):
        keys = list(keyed)
        for i, a in enumerate(keys):
            for b in keys[i + 1:]:
                secs = [s for s in keyed[a] if s in keyed[b] and np.isfinite(keyed[a][s]).any()
                        and np.isfinite(keyed[b][s]).any()]
                if not secs:
                    continue
                e = bootstrap.improvement([keyed[a][s] for s in secs], [keyed[b][s] for s in secs])
                out.append({"within": within, "x": name(a), "y": name(b), "p": e.point, "low": e.low,
                            "high": e.high, "grids": [s for s in secs if s]})

    by_group = _strata(c, lambda r: (r.group, r.item))
    for g in dict.fromkeys(k[0] for k in by_group):
        pairs(label(g), {k[1]: v for k, v in by_group.items() if k[0] == g}, lambda m: labels[m])
    if len({r.group for r in c.rows}) > 1:
        by_item = _strata(c, lambda r: (r.item, r.group))
        for m in dict.fromkeys(k[0] for k in by_item):
            pairs(labels[m] or "all", {k[1]: v for k, v in by_item.items() if k[0] == m}, label)
    return out


def improvement_md(c, label) -> list[str]:
    """The probability-of-improvement section of compare.md ([] where there is no pair)."""
    if not c.rule.per_seed:
        return []
    rows = improvement(c, label)
    if not rows:
        return []
    title = next(iter(c.rule.metrics.values()))
    body = [[r["within"], r["x"], r["y"], stats.fmt_ci(r["p"], None if r["low"] is None else (r["low"], r["high"]),
                                                          digits=2), ", ".join(r["grids"]) or "-"] for r in rows]
    return ["## Probability of improvement", "",
            f"P(X > Y) of the {title}: the chance that a seed of X beats a seed of Y (ties count a half; "
            "Mann-Whitney U / (n m)), averaged over the grids both have, with its 95 % stratified bootstrap "
            "interval (seeds resampled within each grid; 2,000 replicates, seed 0). 0.5: no difference.", "",
            md_table(["within", "X", "Y", "P(X > Y) [95 % CI]", "grids"], body, {3}), ""]


# ---------------------------------------------------------------- performance profiles


def profile_scores(row, metric: str) -> tuple[np.ndarray, str]:
    """The runs of a row for its profile: each learner's AUC where every unit has returns.npz and
    the metric is the AUC, else the pooled per-seed values; and what they are."""
    if metric == "auc" and row.item:
        read = [results.read_returns(u.folder) for u in row.units]
        if read and all(r is not None and row.item in r.methods for r in read):
            return np.concatenate([r.auc(row.item).ravel() for r in read]), "learners (seed × pair)"
    return np.asarray(row.values.get(metric, []), dtype=np.float64), "seeds"


def draw_profiles(c, path, label, figures) -> tuple[bool, str]:
    """compare_profile.png: per grid, a line per row; with several groups, a panel per grid and
    method with a line per group (as compare.png); (False, why) where there is nothing to draw."""
    if not c.rule.per_seed:
        return False, "no profile of one value per run"
    metric, title = next(iter(c.rule.metrics.items()))
    several = len({r.group for r in c.rows}) > 1
    panels, what = {}, set()
    for sec in dict.fromkeys(r.section for r in c.rows):
        scores = {}  # panel -> {line: values}
        for r in (r for r in c.rows if r.section == sec):
            x, kind = profile_scores(r, metric)
            x = x[np.isfinite(x)]
            if x.size:
                what.add(kind)
                panel = " · ".join(s for s in (sec, r.label if several else "") if s) or title
                line = (label(r.group) if several else r.label) or "runs"
                scores.setdefault(panel, {})[line] = x
        if not scores:
            continue
        every = [x for lines in scores.values() for x in lines.values()]
        lo, hi = min(float(x.min()) for x in every), max(float(x.max()) for x in every)
        taus = np.linspace(lo - 0.02 * (hi - lo + 1e-9), hi + 0.02 * (hi - lo + 1e-9), 201)
        for panel, lines in scores.items():
            panels[panel] = {n: bootstrap.profile(x, taus) for n, x in lines.items()}
    if not panels:
        return False, "no values to draw a profile of"
    figures.profiles(panels, path, xlabel=f"tau ({title})", suptitle=f"{c.job}: performance profiles of the {title} "
                     f"over {' and '.join(sorted(what))} (band: 95 % bootstrap)")
    return True, ""
