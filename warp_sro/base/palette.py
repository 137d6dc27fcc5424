"""Colours shared by the figures and the recordings: cluster c has the same colour in both."""

from __future__ import annotations

import numpy as np

# A fixed palette, so that cluster c has the same colour in figures and recordings.
PALETTE = np.array(
    [
        [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
        [140, 86, 75], [227, 119, 194], [0, 0, 128], [188, 189, 34], [23, 190, 207],
        [174, 199, 232], [255, 187, 120], [152, 223, 138], [255, 152, 150], [197, 176, 213],
    ],
    dtype=np.uint8,
)


def colour(i) -> np.ndarray:
    return PALETTE[np.asarray(i) % len(PALETTE)]


def heat_rgb(values: np.ndarray) -> np.ndarray:
    """(H, W) floats with NaN on walls -> (H, W, 3) uint8: viridis on free cells, dark grey walls."""
    from matplotlib import colormaps

    v = np.asarray(values, dtype=np.float64)
    free = np.isfinite(v)
    lo, hi = (np.nanmin(v), np.nanmax(v)) if free.any() else (0.0, 1.0)
    norm = (np.where(free, v, lo) - lo) / max(hi - lo, 1e-12)
    rgb = (colormaps["viridis"](norm)[..., :3] * 255).astype(np.uint8)
    rgb[~free] = 40
    return rgb


def label_rgb(world, labels: np.ndarray) -> np.ndarray:
    """Cluster label per state (-1: none) -> (H, W, 3) uint8 image of the map."""
    img = np.full(world.shape + (3,), 40, dtype=np.uint8)
    lab = np.asarray(labels)
    rgb = np.where(lab[:, None] >= 0, colour(np.maximum(lab, 0)), 200)
    img[world.cells[:, 0], world.cells[:, 1]] = rgb
    return img


def cell_xy(cells: np.ndarray) -> np.ndarray:
    """[row, col] cells -> image (x, y) pixel centres."""
    cells = np.asarray(cells)
    return np.stack([cells[..., 1] + 0.5, cells[..., 0] + 0.5], axis=-1)
