"""Figures of the study job: verdicts over a study's sweeps (a forest plot of paired differences, a
verdict matrix, heat maps of differences over a grid of settings, numbers per seed)."""

from __future__ import annotations

import numpy as np
from matplotlib.colors import to_rgb
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from warp_sro.analysis import stats
from warp_sro.figures.common import each_panel, figure_title, legend_below, line_colour, plt, save

VERDICT_COLOURS = {"holds": "#1f9e4a", "fails": "#d62728", "tie": "#8c8c8c", "n/a": "#cfcfcf"}
PART_MARKERS = ("o", "s", "^", "D", "v", "P")


def wrap_label(text: str, width: int = 30) -> str:
    """A variant's label over lines at its ", " joints (each line at most ~width characters)."""
    lines, cur = [], ""
    for piece in str(text).split(", "):
        cand = f"{cur}, {piece}" if cur else piece
        if cur and len(cand) > width:
            lines.append(cur + ",")
            cur = piece
        else:
            cur = cand
    lines.append(cur)
    return "\n".join(lines)


def verdict_handles(used):
    """Legend handles of the verdicts in ``used``, in VERDICT_COLOURS' order."""
    return [Line2D([], [], color=VERDICT_COLOURS[v], marker="o", ls="-", lw=1.5, ms=6, label=v,
                   mfc="white" if v == "tie" else VERDICT_COLOURS[v]) for v in VERDICT_COLOURS if v in used]


def study_forest(panels: dict, path, suptitle: str = "", xlabel: str = "paired difference (95 % t interval)"):
    """A forest plot: a panel per entry of ``panels`` (a grid), a row per variant (the same rows in
    every panel, top to bottom), a point per part of the claim (marker by part) with its 95 %
    interval (``ci``; without one: ± 2 s.e.), coloured by its verdict; a zero line; an optional note
    beside a point (the rival).

    panels: {panel title: [(row label, [{"name", "mean", "se", "ci"?, "verdict", "note"?}])]}; a point
    whose mean is None (not measured) is left out."""
    titles = list(panels)
    rows = [lab for lab, _ in panels[titles[0]]] if titles else []
    nparts = max((len(pts) for p in panels.values() for _, pts in p) if panels else [1], default=1)
    part_names = next((
        [pt["name"] for pt in pts] for p in panels.values() for _, pts in p if len(pts) == nparts), [])
    ncol = len(titles)
    labels = [wrap_label(r) for r in rows]
    label_lines = max((lab.count("\n") + 1 for lab in labels), default=1)
    row_h = max(0.26 * nparts + 0.12, 0.16 * label_lines + 0.1)
    height = row_h * len(rows) + 1.6 + (0.25 if nparts > 1 else 0)
    fig, axes = plt.subplots(1, ncol, figsize=(3.2 * ncol + 2.2, max(height, 2.8)), squeeze=False, sharey=True)
    used = set()
    span = 0.7
    for c, title in enumerate(titles):
        ax = axes[0, c]
        for r, (_, pts) in enumerate(panels[title]):
            y0 = len(rows) - 1 - r
            for j, pt in enumerate(pts):
                if pt.get("mean") is None:
                    continue
                y = y0 + (span / 2 - span * (j + 0.5) / len(pts)) if len(pts) > 1 else y0
                col = VERDICT_COLOURS.get(pt["verdict"], "k")
                used.add(pt["verdict"])
                ci = pt.get("ci")
                err = ([[pt["mean"] - ci[0]], [ci[1] - pt["mean"]]] if ci is not None else
                       None if pt.get("se") is None else 2 * pt["se"])  # one seed: no bar
                ax.errorbar(pt["mean"], y, xerr=err, fmt=PART_MARKERS[j % len(PART_MARKERS)], color=col,
                            ecolor=col, capsize=2.5, ms=5, lw=1.4, mfc=col if pt["verdict"] != "tie" else "white")
                if pt.get("note"):
                    ax.annotate(pt["note"], (pt["mean"], y), xytext=(0, 4.5), textcoords="offset points",
                                ha="center", va="bottom", fontsize=6.5, color="0.25")
        ax.axvline(0.0, color="k", lw=0.9, ls="--", zorder=0)
        for r in range(len(rows) - 1):
            ax.axhline(r + 0.5, color="0.85", lw=0.6, zorder=0)
        ax.set_ylim(-0.6, len(rows) - 0.4)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, axis="x")
        ax.tick_params(axis="x", labelsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
        ax.set_xlabel(xlabel, fontsize=8)
        lo, hi = ax.get_xlim()
        m = max(abs(lo), abs(hi))
        ax.set_xlim(min(lo, -0.05 * m), max(hi, 0.05 * m))  # the zero line is always in view
    axes[0, 0].set_yticks(range(len(rows)), labels[::-1], fontsize=8)
    handles = verdict_handles(used)
    if nparts > 1:
        handles += [Line2D([], [], color="0.3", marker=PART_MARKERS[j % len(PART_MARKERS)], ls="", ms=6,
                           label=str(n)) for j, n in enumerate(part_names)]
    bottom = legend_below(fig, handles, [h.get_label() for h in handles]) if handles else 0.0
    figure_title(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return save(fig, path, dpi=110)


def study_verdict_matrix(rows: list, cols: list, cells: dict, path, suptitle: str = ""):
    """Verdicts at a glance: a cell per (row, column), coloured by verdict, with its word.

    rows: row labels (variants); cols: column labels (claim/grid); cells: {(row, col): verdict}."""
    labels = [wrap_label(r, 36) for r in rows]
    lines = max((lab.count("\n") + 1 for lab in labels), default=1)
    fig, ax = plt.subplots(figsize=(0.75 * len(cols) + 3.2, (0.18 * lines + 0.22) * len(rows) + 1.6))
    img = np.ones((len(rows), len(cols), 3))
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            v = cells.get((r, c))
            if v is not None:
                img[i, j] = to_rgb(VERDICT_COLOURS.get(v, "#ffffff"))
                ax.text(j, i, v, ha="center", va="center", fontsize=7, color="white" if v in ("holds", "fails")
                        else "black")
    ax.imshow(img, aspect="auto", interpolation="nearest")
    ax.set_xticks(range(len(cols)), cols, fontsize=7, rotation=45, ha="right")
    ax.set_yticks(range(len(rows)), labels, fontsize=7.5)
    ax.set_xticks(np.arange(len(cols) + 1) - 0.5, minor=True)
    ax.set_yticks(np.arange(len(rows) + 1) - 0.5, minor=True)
    ax.grid(which="minor", color="white", lw=1.5)
    ax.tick_params(which="minor", length=0)
    for j in range(1, len(cols)):  # a dark line where the column's group (the text before a space) changes
        if str(cols[j]).split(" ")[0] != str(cols[j - 1]).split(" ")[0]:
            ax.axvline(j - 0.5, color="k", lw=2.0)
    figure_title(fig, suptitle)
    fig.tight_layout()
    return save(fig, path, dpi=110)


def study_heatmaps(panels: dict, path, suptitle: str = ""):
    """Differences on a grid of settings: a panel per entry (e.g. an env and a metric), rows x
    columns of settings (e.g. horizon x episodes), each cell coloured by its verdict and showing
    the mean ± s.e.

    panels: {title: {"rows": [..], "cols": [..], "row_name", "col_name", "cells": {(row, col):
    (mean, se, verdict)}}}."""
    n = len(panels)
    ncol = min(n, 2)
    nrow = -(-n // ncol)
    first = next(iter(panels.values()))
    w = max(len(first["cols"]) * 1.25 + 1.6, 3.4)
    h = max(len(first["rows"]) * 0.62 + 1.3, 2.4)
    fig, axes = plt.subplots(nrow, ncol, figsize=(w * ncol, h * nrow + 0.5), squeeze=False)
    for ax, (title, p) in each_panel(axes, panels):
        img = np.ones((len(p["rows"]), len(p["cols"]), 3))
        for a, r in enumerate(p["rows"]):
            for b, c in enumerate(p["cols"]):
                cell = p["cells"].get((r, c))
                if cell is None:
                    ax.text(b, a, "—", ha="center", va="center", fontsize=8)
                    continue
                mean, se, v = cell
                img[a, b] = 0.45 * np.array(to_rgb(VERDICT_COLOURS.get(v, "#ffffff"))) + 0.55
                text = stats.fmt(mean, se, sign=True).replace(" ± ", "\n± ").replace(" (1 seed)", "\n(1 seed)")
                ax.text(b, a, f"{text}\n{v}", ha="center", va="center", fontsize=7.5)
        ax.imshow(img, aspect="auto", interpolation="nearest")
        ax.set_xticks(range(len(p["cols"])), [str(c) for c in p["cols"]], fontsize=8)
        ax.set_yticks(range(len(p["rows"])), [str(r) for r in p["rows"]], fontsize=8)
        ax.set_xlabel(p.get("col_name", ""), fontsize=8)
        ax.set_ylabel(p.get("row_name", ""), fontsize=8)
        ax.set_title(title, fontsize=9)
    handles = verdict_handles({v for p in panels.values() for (_, _, v) in p["cells"].values()})
    bottom = legend_below(fig, handles, [hd.get_label() for hd in handles]) if handles else 0.0
    figure_title(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return save(fig, path, dpi=110)


def study_seeds(panels: list, path, suptitle: str = ""):
    """Numbers per seed: panels of kind "hist" (a count's distribution over seeds: bars over
    0..top) and "dots" (a value per seed, coloured by group, with a reference line).

    panels: [{"kind": "hist", "title", "values": [...], "top": k}] or [{"kind": "dots", "title",
    "seeds": [labels], "values": [...], "groups": [group per seed], "ref": value or None, "top": k or
    None (a count: the y axis 0..k)}]."""
    n = len(panels)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    seeds = max((len(p.get("seeds", [])) for p in panels), default=1)
    w = max(3.4, 0.45 * seeds + 1.6)
    fig, axes = plt.subplots(nrow, ncol, figsize=(w * ncol, 2.9 * nrow + 0.8), squeeze=False)
    groups = list(dict.fromkeys(g for p in panels for g in p.get("groups", [])))
    colours = {"good": VERDICT_COLOURS["holds"], "bad": VERDICT_COLOURS["fails"]}
    handles = {}
    for ax, p in each_panel(axes, panels):
        if p["kind"] == "hist":
            top = int(p["top"])
            vals = [int(v) for v in p["values"]]
            counts = [vals.count(v) for v in range(top + 1)]
            ax.bar(range(top + 1), counts, color=[colours["good"] if v == top else colours["bad"]
                                                  for v in range(top + 1)], width=0.7)
            ax.set_xticks(range(top + 1))
            ax.set_xlabel("of k = %d" % top, fontsize=8)
            ax.set_ylabel("seeds", fontsize=8)
            ax.yaxis.get_major_locator().set_params(integer=True)
        else:
            xs = np.arange(len(p["values"]))
            for x, v, g in zip(xs, p["values"], p.get("groups", ["good"] * len(xs))):
                if v is None:  # not in this seed's summary
                    continue
                col = colours.get(g, line_colour(groups.index(g)) if g in groups else "k")
                h = ax.plot(x, v, "o", color=col, ms=7)[0]
                handles.setdefault(g, h)
            if p.get("ref") is not None:
                ax.axhline(p["ref"], color="k", lw=0.8, ls="--")
            if p.get("top") is not None:  # a count of options: 0..top, whole numbers
                ax.set_ylim(-0.3, p["top"] + 0.3)
                ax.yaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_xticks(xs, [str(s) for s in p["seeds"]], fontsize=8, rotation=30 if len(xs) > 6 else 0)
            ax.set_xlim(-0.6, len(xs) - 0.4)
            ax.set_xlabel("seed", fontsize=8)
        ax.set_title(p["title"], fontsize=9)
        ax.grid(alpha=0.3, axis="y")
        ax.tick_params(axis="y", labelsize=8)
    order = [g for g in ("good", "bad") if g in handles] + [g for g in handles if g not in ("good", "bad")]
    names = {"good": "all k options in own cluster", "bad": "fewer"}
    bottom = legend_below(fig, [handles[g] for g in order], [names.get(g, g) for g in order]) if order else 0.0
    figure_title(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return save(fig, path, dpi=110)
