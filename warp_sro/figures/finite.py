"""Figures of Successor Options on a finite gymnasium env (``warp-sro subgoals --gym``): the clusters
and sub-goals drawn on the env's grid (FrozenLake, CliffWalking; MiniGrid with one triangle per
direction of each cell), or over the state indices where the env has no grid (Taxi)."""

from __future__ import annotations

import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.patches import Patch, Polygon
from matplotlib.ticker import MaxNLocator

from warp_sro.base.palette import colour
from warp_sro.figures.common import figure_title, legend_below, plt, save

# The colours of what is not a cluster: walls, deadly tiles (holes, cliff, lava), states reached only
# where an episode ended (terminal), states never reached.
WALL, DEADLY, TERMINAL, UNREACHED, GOAL = (40, 40, 40), (25, 35, 80), (215, 215, 215), (120, 120, 120), (250, 210, 60)
MARKERS = (">", "v", "<", "^")  # direction 0..3: east, south, west, north (MiniGrid's)
# Triangle of direction d in a unit cell centred on (0, 0), pointing that way (x right, y down).
TRIANGLES = {0: [(0, 0), (0.5, -0.5), (0.5, 0.5)], 1: [(0, 0), (0.5, 0.5), (-0.5, 0.5)],
             2: [(0, 0), (-0.5, 0.5), (-0.5, -0.5)], 3: [(0, 0), (-0.5, -0.5), (0.5, -0.5)]}


def _state_rgb(labels, reached) -> np.ndarray:
    lab = np.asarray(labels)
    rgb = np.where(lab[:, None] >= 0, colour(np.maximum(lab, 0)), np.array(TERMINAL))
    return np.where(np.asarray(reached)[:, None], rgb, np.array(UNREACHED)).astype(np.uint8)


def _finish(fig, title, rgb):
    """The title above, one legend below (the colours of ``rgb`` (n, 3) that are not clusters), laid out."""
    shown = [(TERMINAL, "terminal (the episode ends)"), (UNREACHED, "never reached"), (GOAL, "goal"),
             (DEADLY, "hole / cliff / lava")]
    handles = [Patch(color=np.array(c) / 255, label=name) for c, name in shown if (rgb == c).all(axis=-1).any()]
    figure_title(fig, title)
    below = legend_below(fig, handles, [h.get_label() for h in handles]) if handles else 0.0
    fig.tight_layout(rect=(0, below, 1, 1))


def finite_subgoals(layout, labels, subgoals, reached, path, title: str = ""):
    """Sub-goals (stars, or arrows for a state with a direction) over the clusters (colours).

    layout: a ``finite.Layout`` (tiles (rows, cols), cells (nstate, 2), direction (nstate,) or None),
    or None: the states in index order, in rows. labels (nstate,): cluster, -1 where not clustered;
    subgoals (k,) states; reached (nstate,) bool."""
    labels, subgoals, reached = np.asarray(labels), np.asarray(subgoals), np.asarray(reached, dtype=bool)
    rgb = _state_rgb(labels, reached)
    if layout is None:
        return _index_plot(rgb, subgoals, path, title)
    rows, cols = layout.shape
    cell = min(0.55, 7 / max(rows, cols))
    fig, ax = plt.subplots(figsize=(max(cell * cols + 0.6, 5.5), cell * rows + 1.6))
    img = np.full((rows, cols, 3), 255, dtype=np.uint8)
    img[layout.tiles == "#"] = WALL
    img[np.isin(layout.tiles, ("H", "C", "L"))] = DEADLY
    r, c = layout.cells[:, 0], layout.cells[:, 1]
    tile = layout.tiles[r, c]
    plain = labels < 0  # a state not clustered shows its tile: a hole, the cliff, lava or the goal
    rgb[plain & np.isin(tile, ("H", "C", "L"))] = DEADLY
    rgb[plain & (tile == "G") & reached] = GOAL
    if layout.direction is None:
        img[r, c] = rgb
    ax.imshow(img, interpolation="nearest")
    if layout.direction is not None:
        polys = [Polygon(np.array(TRIANGLES[int(d)]) + (x, y), closed=True) for y, x, d in
                 zip(r, c, layout.direction)]
        ax.add_collection(PatchCollection(polys, facecolors=rgb / 255, edgecolors=(1, 1, 1, 0.35), linewidths=0.3))
    for (y, x), t in np.ndenumerate(layout.tiles):
        if t in ("S", "G", "H", "C", "L"):
            ax.text(x, y, t, ha="center", va="center", fontsize=7, color="white" if t in "HCL" else "black",
                    alpha=0.8)
    for s in subgoals:
        y, x = layout.cells[s]
        if layout.direction is None:
            ax.plot(x, y, marker="*", color="white", markersize=16, markeredgecolor="black", markeredgewidth=1.2)
        else:
            d = int(layout.direction[s])
            dx, dy = np.array(TRIANGLES[d][1:]).mean(axis=0) * 0.66
            ax.plot(x + dx, y + dy, marker=MARKERS[d], color="white", markersize=11, markeredgecolor="black",
                    markeredgewidth=1.2)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)
    _finish(fig, title, np.concatenate([rgb, img.reshape(-1, 3)]))
    return save(fig, path, dpi=120)


def _index_plot(rgb, subgoals, path, title):
    """The states in rows of ``width`` (state = row * width + column), coloured by cluster."""
    n = len(rgb)
    # rows of a divisor of n near sqrt(n) where one is (Taxi's 500 states: 25 rows of 20, a row per
    # taxi cell), else of ceil(sqrt(n))
    near = [w for w in range(max(1, int(np.sqrt(n) / 1.5)), int(np.sqrt(n) * 1.5) + 1) if n % w == 0]
    width = min(near, key=lambda w: abs(w - np.sqrt(n))) if near else int(np.ceil(np.sqrt(n)))
    rows = -(-n // width)
    img = np.full((rows * width, 3), 255, dtype=np.uint8)
    img[:n] = rgb
    cell = min(0.3, 10 / max(rows, width))
    fig, ax = plt.subplots(figsize=(max(cell * width + 1.2, 5.5), cell * rows + 2.0))
    ax.imshow(img.reshape(rows, width, 3), interpolation="nearest")
    for s in subgoals:
        ax.plot(s % width, s // width, marker="*", color="white", markersize=14, markeredgecolor="black",
                markeredgewidth=1.2)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(f"state mod {width}")
    ax.set_ylabel(f"state // {width}")
    _finish(fig, title, rgb)
    return save(fig, path, dpi=120)
