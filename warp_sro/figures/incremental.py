"""Figures of the incremental job: the SR's L1 norm per iteration (Figure 5) and the final sub-goals
of plain and incremental SR-options (Figure 6)."""

from __future__ import annotations

import numpy as np

from warp_sro.figures.common import map_axes, plt, save


def heat_axes(ax, world, values, title, vmax=None):
    """Per-state values (an SR L1 norm) as a viridis map from 0, walls dark grey."""
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.15")
    im = ax.imshow(np.ma.masked_invalid(world.to_grid(values)), cmap=cmap, interpolation="nearest", vmin=0, vmax=vmax)
    map_axes(ax, world, title, fontsize=9)
    return im


def mark(ax, world, start, goal=None):
    """The start state (white square) and the goal (red diamond)."""
    r, c = world.cells[start]
    ax.plot(c, r, marker="s", color="white", markersize=7, markeredgecolor="black", linestyle="none")
    if goal is not None:
        r, c = world.cells[goal]
        ax.plot(c, r, marker="D", color="red", markersize=6, markeredgecolor="white", linestyle="none")


def stars(ax, world, states, colour=(1.0, 0.15, 0.15)):
    """Sub-goal states as stars."""
    for s in np.asarray(states):
        r, c = world.cells[s]
        ax.plot(c, r, marker="*", color=colour, markersize=14, markeredgecolor="black", markeredgewidth=1.0)


def l1_norms(world, l1, reached, candidates, subgoals, path, start: int):
    """Figure 5: |psi(s)|_1 of every state after UpdateSR of the first four iterations of one seed,
    with the candidate states (dots) and the sub-goals found from them (stars).

    Per iteration: l1 (nstate,), reached (states above the threshold), candidates (nstate,) bool,
    subgoals (the sub-goal states; may be empty). Iterations past the fourth are not drawn."""
    n = min(4, len(l1))
    vmax = max(float(np.nanmax(l1[i])) for i in range(n)) or 1.0
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n + 0.8, 3.6 * world.shape[0] / world.shape[1] + 0.7),
                             squeeze=False)
    im = None
    for i, ax in enumerate(axes[0]):
        im = heat_axes(ax, world, l1[i], f"iteration {i + 1}: {int(reached[i])} reached", vmax=vmax)
        cand = np.flatnonzero(candidates[i])
        ax.plot(world.cells[cand, 1], world.cells[cand, 0], ".", color="white", markersize=3, linestyle="none")
        stars(ax, world, subgoals[i])
        mark(ax, world, start)
    fig.colorbar(im, ax=list(axes[0]), fraction=0.02, pad=0.01, label=r"$\|\psi(s)\|_1$")
    fig.suptitle(f"{world.name}: SR L1 norm per iteration (dots: candidates, stars: sub-goals, square: start)",
                 fontsize=10)
    return save(fig, path, dpi=120, bbox_inches="tight")


def final_subgoals(world, panels, path, start: int, goal: int, total_steps: int):
    """Figure 6: the final sub-goals of plain and of incremental SR-options at the same step budget,
    over the L1 norm of each method's final SR (one seed).

    panels: [(title, l1 (nstate,), sub-goal states)], drawn side by side on one colour scale."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.3 * len(panels), 3.9 * world.shape[0] / world.shape[1] + 0.8),
                             squeeze=False)
    im = None
    vmax = max(float(np.max(l1)) for _, l1, _ in panels) or 1.0
    for ax, (title, l1, subgoals) in zip(axes[0], panels):
        im = heat_axes(ax, world, l1, title, vmax=vmax)
        stars(ax, world, subgoals)
        mark(ax, world, start, goal)
    fig.colorbar(im, ax=list(axes[0]), fraction=0.03, pad=0.02, label=r"$\|\psi(s)\|_1$")
    fig.suptitle(f"{world.name}: final sub-goals at about {total_steps:,} env steps each", fontsize=10)
    return save(fig, path, dpi=120, bbox_inches="tight")
