"""Rerun recordings (``run.rrd``) of a run, through an explicit ``rr.RecordingStream``.

``import rerun`` stays inside this module's functions, so GPU machines without rerun-sdk still run
everything else (pass ``record=False`` / ``--no-rrd``). Entity paths are the constants below.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# Entity paths, all in one place.
MAP = "map"  # the grid's walls as an image
SR_HEATMAP = "sr/heatmap"  # SR row of the example state, drawn on the grid
SR_ERROR = "curves/sr_error"  # relative error of the learnt SR against the exact SR
SUBGOALS = "map/subgoals"  # sub-goal cells (points)
CLUSTERS = "map/clusters"  # cluster label of every free cell (image)
OPTION_RETURN = "curves/option_value"  # per option: mean V of its Q table during learning
EVAL_RETURN = "curves/return"  # per method: mean evaluation return (evaluate)
VISITATION = "visitation"  # state-visitation images (evaluate)
L1_NORM = "incremental/l1_norm"  # SR L1 norm per state, per iteration (incremental)
L1_SUBGOALS = "incremental/l1_norm/subgoals"  # sub-goals of each iteration, over its L1 norm (incremental)
L1_CANDIDATES = "incremental/l1_norm/candidates"  # candidate states of each iteration (incremental)
STATES_REACHED = "curves/states_reached"  # states with SR L1 norm above the threshold, per iteration
FINAL_SUBGOALS = "incremental/final"  # final L1 norm and sub-goals per method: .../plain, .../incremental
FETCH_LOSS = "fetch/loss"  # successor-feature and PPO losses (fetch)
FETCH_CLUSTERS = "fetch/clusters"  # end-effector positions coloured by cluster (fetch)
FETCH_TRAJECTORIES = "fetch/trajectories"  # option roll-outs (fetch)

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


class Recording:
    """A recording saved to ``path`` with a default blueprint (a list of view specs).

    views: [(kind, origin, name)] with kind in {"2d", "3d", "series"}.
    """

    def __init__(self, path: str | Path, app_id: str, views=()):
        import rerun as rr
        import rerun.blueprint as rrb

        self.rr = rr
        self.stream = rr.RecordingStream(app_id)
        kinds = {"2d": rrb.Spatial2DView, "3d": rrb.Spatial3DView, "series": rrb.TimeSeriesView}
        blueprint = rrb.Blueprint(rrb.Grid(*[kinds[k](origin=o, name=n) for k, o, n in views])) if views else None
        self.stream.save(str(path), default_blueprint=blueprint)

    def time(self, step: int, timeline: str = "step"):
        self.stream.set_time(timeline, sequence=int(step))

    def scalar(self, entity: str, value: float):
        self.stream.log(entity, self.rr.Scalars(float(value)))

    def image(self, entity: str, array: np.ndarray, static: bool = False):
        self.stream.log(entity, self.rr.Image(np.ascontiguousarray(array)), static=static)

    def heatmap(self, entity: str, values: np.ndarray, static: bool = False):
        """A float map (NaN on walls) as an RGB image with the viridis colour map."""
        self.image(entity, heat_rgb(values), static=static)

    def points2d(self, entity: str, xy, colors=None, radii=0.4, labels=None, static: bool = False):
        self.stream.log(entity, self.rr.Points2D(np.asarray(xy, dtype=np.float32), colors=colors, radii=radii,
                                                 labels=labels), static=static)

    def points3d(self, entity: str, xyz, colors=None, radii=0.005, static: bool = False):
        self.stream.log(entity, self.rr.Points3D(np.asarray(xyz, dtype=np.float32), colors=colors, radii=radii),
                        static=static)

    def lines3d(self, entity: str, strips, colors=None, static: bool = False):
        self.stream.log(entity, self.rr.LineStrips3D([np.asarray(s, dtype=np.float32) for s in strips], colors=colors),
                        static=static)

    def close(self):
        self.stream.flush()
        self.stream.disconnect()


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
