"""PNG figures in the style of the paper's (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from warp_sro.recording import PALETTE, label_rgb  # noqa: E402


def _map_axes(ax, world, title):
    ax.set_title(title, fontsize=10)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlim(-0.5, world.shape[1] - 0.5)
    ax.set_ylim(world.shape[0] - 0.5, -0.5)


def sr_of_state(world, sr_row: np.ndarray, state: int, path, title: str | None = None):
    """Figure 2: the SR of one state, psi(s, .), drawn on the grid."""
    fig, ax = plt.subplots(figsize=(4.5, 4.5 * world.shape[0] / world.shape[1] + 0.5))
    grid = np.ma.masked_invalid(world.to_grid(sr_row))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.15")
    im = ax.imshow(grid, cmap=cmap, interpolation="nearest")
    r, c = world.cells[state]
    ax.plot(c, r, marker="*", color="red", markersize=14, markeredgecolor="white")
    _map_axes(ax, world, title or f"SR of state ({r}, {c})")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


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
            colour = PALETTE[i % len(PALETTE)] / 255 if labels is not None else (1, 0.1, 0.1)
            ax.plot(c, r, marker="*", color=colour, markersize=16, markeredgecolor="black", markeredgewidth=1.2)
        _map_axes(ax, world, title)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def curve(x, ys: dict, path, xlabel: str, ylabel: str, title: str = "", logy: bool = False, bands: dict | None = None):
    """Line plot of named series (with optional shaded bands (lo, hi) per name)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (name, y) in enumerate(ys.items()):
        col = PALETTE[i % len(PALETTE)] / 255
        ax.plot(x if not isinstance(x, dict) else x[name], y, label=name, color=col)
        if bands and name in bands:
            lo, hi = bands[name]
            ax.fill_between(x if not isinstance(x, dict) else x[name], lo, hi, color=col, alpha=0.2)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def visitation(world, visits: np.ndarray, subgoals, titles, path):
    """Figure 4b: state visitation (log scale) of exploration under each options : actions ratio,
    with the sub-goals as stars."""
    n = len(titles)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.2 * world.shape[0] / world.shape[1] + 0.6))
    axes = np.atleast_1d(axes)
    cmap = plt.get_cmap("magma").with_extremes(bad="0.15")
    for ax, v, title in zip(axes, visits, titles):
        share = v / max(v.sum(), 1)
        im = ax.imshow(np.ma.masked_invalid(world.to_grid(np.log10(share + 1e-6))), cmap=cmap, interpolation="nearest")
        for s in np.asarray(subgoals):
            r, c = world.cells[s]
            ax.plot(c, r, marker="*", color="cyan", markersize=12, markeredgecolor="black")
        _map_axes(ax, world, title)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="log10 share of visits")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
