"""Figures of the grid-world jobs (subgoals, evaluate, reproduce): the SR of a state (Figure 2),
sub-goals over clusters (Figure 4a), state visitation (Figure 4b) and learning curves (Figure 4c)."""

from __future__ import annotations

import numpy as np

from warp_sro.base.palette import label_rgb
from warp_sro.figures.common import band, line_colour, map_axes, plt, save


def sr_of_state(world, sr_row: np.ndarray, state: int, path, title: str | None = None):
    """Figure 2: the SR of one state, psi(s, .), drawn on the grid."""
    fig, ax = plt.subplots(figsize=(4.5, 4.5 * world.shape[0] / world.shape[1] + 0.5))
    grid = np.ma.masked_invalid(world.to_grid(sr_row))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.15")
    im = ax.imshow(grid, cmap=cmap, interpolation="nearest")
    r, c = world.cells[state]
    ax.plot(c, r, marker="*", color="red", markersize=14, markeredgecolor="white")
    map_axes(ax, world, title or f"SR of state ({r}, {c})")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    return save(fig, path, dpi=120)


def subgoal_panels(world, panels, path, suptitle: str | None = None):
    """Figure 4a: sub-goals (stars) over clusters (colours) on the map, one panel per method.

    panels: [(title, labels (nstate,) or None, subgoal states (k,))]."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.2 * world.shape[0] / world.shape[1] + 0.6))
    axes = np.atleast_1d(axes)
    for ax, (title, labels, subgoals) in zip(axes, panels):
        lab = np.full(world.nstate, -1) if labels is None else np.asarray(labels)
        ax.imshow(label_rgb(world, lab), interpolation="nearest")
        for i, s in enumerate(np.asarray(subgoals)):
            r, c = world.cells[s]
            colour = line_colour(i) if labels is not None else (1, 0.1, 0.1)
            ax.plot(c, r, marker="*", color=colour, markersize=16, markeredgecolor="black", markeredgewidth=1.2)
        map_axes(ax, world, title)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    return save(fig, path, dpi=120)


def curve(x, ys: dict, path, xlabel: str, ylabel: str, title: str = "", logy: bool = False, bands: dict | None = None,
          margins: dict | None = None):
    """Line plot of named series ``ys`` over ``x`` (or a dict of x per name), with optional shaded
    bands {name: (lo, hi)}; ``margins`` (``subplots_adjust``'s) instead of measuring the labels
    (``tight_layout``, a third of the figure's time) where the caller knows them."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (name, y) in enumerate(ys.items()):
        col = line_colour(i)
        xs = x[name] if isinstance(x, dict) else x
        ax.plot(xs, y, label=name, color=col)
        if bands and name in bands:
            lo, hi = bands[name]
            ax.fill_between(xs, lo, hi, color=col, alpha=0.2)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if margins:
        fig.subplots_adjust(**margins)
    else:
        fig.tight_layout()
    return save(fig, path, dpi=120)


def curve_panels(panels: dict, path, xlabel: str = "training steps", ylabel: str = "return"):
    """Figure 4c: one panel per grid, a line per method (mean over seeds) with a +-1 s.e. band
    (no band with one seed).

    panels: {title: {label: (steps (n,), per-seed values (seeds, n))}}."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 3.8), squeeze=False)
    for ax, (title, lines) in zip(axes[0], panels.items()):
        for i, (label, (x, y)) in enumerate(lines.items()):
            band(ax, x, y, line_colour(i), label=label)
        ax.set_title(title)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(ylabel)
    axes[0, -1].legend(fontsize=8)
    # fixed margins for this fixed shape (tight_layout measured every label: a third of the figure's time)
    fig.subplots_adjust(left=0.18 / len(panels), right=0.99, bottom=0.15, top=0.92, wspace=0.2)
    return save(fig, path, dpi=110)


def visitation(world, visits: np.ndarray, subgoals, titles, path):
    """Figure 4b: state visitation (log10 of the share of visits) of exploration under each
    options : actions ratio, with the sub-goals as stars. visits: (len(titles), nstate). The panels
    are compared, so they share one colour scale (the range over all of them) and one colour bar."""
    n = len(titles)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n + 0.6, 4.2 * world.shape[0] / world.shape[1] + 0.6))
    axes = np.atleast_1d(axes)
    cmap = plt.get_cmap("magma").with_extremes(bad="0.15")
    logs = [np.log10(v / max(v.sum(), 1) + 1e-6) for v in np.asarray(visits, dtype=np.float64)]
    lo, hi = min(float(x.min()) for x in logs), max(float(x.max()) for x in logs)
    for ax, x, title in zip(axes, logs, titles):
        im = ax.imshow(np.ma.masked_invalid(world.to_grid(x)), cmap=cmap, interpolation="nearest", vmin=lo, vmax=hi)
        for s in np.asarray(subgoals):
            r, c = world.cells[s]
            ax.plot(c, r, marker="*", color="cyan", markersize=12, markeredgecolor="black")
        map_axes(ax, world, title)
    fig.tight_layout(rect=(0, 0, 1 - 0.9 / fig.get_figwidth(), 1))  # room on the right for the one colour bar
    bar = fig.add_axes((1 - 0.75 / fig.get_figwidth(), 0.15, 0.12 / fig.get_figwidth(), 0.7))
    fig.colorbar(im, cax=bar, label="log10 share of visits (one scale)")
    return save(fig, path, dpi=120)
