"""Figures of the compare job: learning curves in a grid of panels, and numbers with error bars."""

from __future__ import annotations

import numpy as np

from warp_sro.figures.common import band, each_panel, figure_title, legend_below, line_colour, plt, save


def curve_grid(rows: dict, path, xlabel: str = "training steps", ylabel: str = "return", suptitle: str = "",
               interval: tuple[str, str] | None = None):
    """Curves in a grid of panels: a row per entry of ``rows``, a panel per entry of each row, a line
    per label (mean over the stacked seeds, +-1 s.e. band, as ``curve_panels``; ``interval`` (stat,
    ci): the mean or IQM with its 95 % t or bootstrap band, ``common.interval_band``). A label keeps its
    colour in every panel; one legend under the panels; panels of a row share the y axis.

    rows: {row title: {panel title: {label: (steps (n,), per-seed values (seeds, n))}}}, or a list of
    (row title, panels) pairs (row titles may repeat)."""
    rows = list(rows.items()) if isinstance(rows, dict) else list(rows)
    nrow = len(rows)
    ncol = max(len(p) for _, p in rows)
    order = list(dict.fromkeys(lab for _, panels in rows for lines in panels.values() for lab in lines))
    fig, axes = plt.subplots(nrow, ncol, figsize=(max(3.7 * ncol + 0.6, 6.0), 3.0 * nrow + 1.0), squeeze=False,
                             sharey="row")
    handles = {}
    for r, (row, panels) in enumerate(rows):
        for c in range(ncol):
            ax = axes[r, c]
            if c >= len(panels):
                ax.set_visible(False)
                continue
            title, lines = list(panels.items())[c]
            for label, (x, y) in lines.items():
                j = order.index(label)
                # a line style per label too, so that equal lines stay seen
                h = band(ax, x, y, line_colour(j), interval, lw=1.6, ls=("-", "--", "-.", ":")[j % 4])
                handles.setdefault(label, h)
            ax.set_title(title, fontsize=10)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=8)
            if r == nrow - 1 or c >= len(rows[r + 1][1]):
                ax.set_xlabel(xlabel, fontsize=9)
            if c == 0:
                ax.set_ylabel(f"{row}\n{ylabel}" if row else ylabel, fontsize=9)
            ax.yaxis.set_tick_params(labelleft=True)
    bottom = legend_below(fig, [handles[lab] for lab in order], order)
    figure_title(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return save(fig, path, dpi=110)


def metric_points(panels: dict, path, suptitle: str = ""):
    """Numbers with error bars: a panel per metric, the groups along x, a marker per item (method),
    offset side by side; a missing (None or NaN) error bar (one seed) draws the marker alone.

    panels: {metric title: {item: (group labels [g], means [g], errors [g])}}; an error is a half
    width or a (low, high) interval."""
    n = len(panels)
    order = list(dict.fromkeys(item for lines in panels.values() for item in lines))
    groups = list(dict.fromkeys(g for lines in panels.values() for gl, _, _ in lines.values() for g in gl))
    ncol = 2 if n == 4 else min(n, 3)
    nrow = -(-n // ncol)
    width = max(3.6, 0.9 * len(groups) + 1.2)
    fig, axes = plt.subplots(nrow, ncol, figsize=(width * ncol + 0.4, 3.2 * nrow + 0.9), squeeze=False)
    handles = {}
    for ax, (title, lines) in each_panel(axes, panels):
        for item, (gl, mean, err) in lines.items():
            j = order.index(item)
            off = (j - (len(order) - 1) / 2) * min(0.6 / max(len(order), 1), 0.15)
            xs = np.array([groups.index(g) for g in gl]) + off
            err = np.array([(np.nan, np.nan) if e is None else (m - e[0], e[1] - m) if isinstance(e, tuple) else (e, e)
                            for m, e in zip(mean, err)], dtype=np.float64).reshape(-1, 2).T
            h = ax.errorbar(xs, mean, yerr=np.nan_to_num(err, nan=0.0), fmt="o", color=line_colour(j), capsize=3, ms=5)
            handles.setdefault(item, h)
        ax.set_xticks(range(len(groups)), groups, fontsize=8, rotation=20 if len(groups) > 3 else 0)
        ax.set_xlim(-0.6, len(groups) - 0.4)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, axis="y")
        ax.tick_params(axis="y", labelsize=8)
    bottom = legend_below(fig, [handles[k] for k in order], order) if len(order) > 1 or order[0] else 0.0
    figure_title(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return save(fig, path, dpi=110)


def profiles(panels: dict, path, xlabel: str = "tau", suptitle: str = ""):
    """Performance profiles: a panel per entry, a line per label: the fraction of runs with a score
    above tau, with its 95 % bootstrap band (none with one run per stratum).

    panels: {panel title: {label: {"tau", "fraction", "low", "high"}}} (``bootstrap.profile``'s)."""
    n = len(panels)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    order = list(dict.fromkeys(lab for lines in panels.values() for lab in lines))
    fig, axes = plt.subplots(nrow, ncol, figsize=(max(3.7 * ncol + 0.6, 6.0), 3.0 * nrow + 1.0), squeeze=False)
    handles = {}
    for ax, (title, lines) in each_panel(axes, panels):
        for label, p in lines.items():
            j = order.index(label)
            (h,) = ax.step(p["tau"], p["fraction"], where="post", color=line_colour(j), lw=1.5,
                           ls=("-", "--", "-.", ":")[j % 4])
            if p["low"] is not None:
                ax.fill_between(p["tau"], p["low"], p["high"], step="post", color=line_colour(j), alpha=0.2, lw=0)
            handles.setdefault(label, h)
        ax.set_title(title, fontsize=10)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
        ax.set_xlabel(xlabel, fontsize=9)
        ax.set_ylabel("fraction of runs > tau", fontsize=9)
    bottom = legend_below(fig, [handles[lab] for lab in order], order)
    figure_title(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return save(fig, path, dpi=110)
