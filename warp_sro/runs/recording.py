"""Rerun recordings (``run.rrd``) of a run, through an explicit ``rr.RecordingStream``.

``import rerun`` stays inside this module's functions, so GPU machines without rerun-sdk still run
everything else (pass ``record=False`` / ``--no-rrd``). Entity paths are the constants below.
"""

from __future__ import annotations

import contextlib
import os
import weakref
from pathlib import Path

import numpy as np

from warp_sro.base.palette import heat_rgb
from warp_sro.runs.files import in_background, write_text

# Entity paths, all in one place.
MAP = "map"  # the grid's walls as an image
SR_HEATMAP = "sr/heatmap"  # SR row of the example state, drawn on the grid
SR_ERROR = "curves/sr_error"  # relative error of the learnt SR against the exact SR
SUBGOALS = "map/subgoals"  # sub-goal cells (points)
CLUSTERS = "map/clusters"  # cluster label of every free cell (image)
OPTION_RETURN = "curves/option_value"  # per option: mean V of its Q table during learning
OPTION_QUALITY = "options/quality"  # per option set: .../converged_share, .../optimal_action_share (against exact)
EVAL_RETURN = "curves/return"  # per method: mean evaluation return (evaluate)
VISITATION = "visitation"  # state-visitation images (evaluate)
L1_NORM = "incremental/l1_norm"  # SR L1 norm per state, per iteration (incremental)
L1_SUBGOALS = "incremental/l1_norm/subgoals"  # sub-goals of each iteration, over its L1 norm (incremental)
L1_CANDIDATES = "incremental/l1_norm/candidates"  # candidate states of each iteration (incremental)
STATES_REACHED = "curves/states_reached"  # states with SR L1 norm above the threshold, per iteration
FINAL_SUBGOALS = "incremental/final"  # final L1 norm and sub-goals per method: .../plain, .../incremental
CANDIDATES = "curves/incremental/candidates"  # candidate states per iteration (mean over seeds)
OPTION_FRACTION = "curves/incremental/option_step_fraction"  # share of exploration steps inside options
ENV_STEPS = "curves/incremental/env_steps"  # environment steps per seed so far
OPTIONS_REACH = "curves/incremental/options_reach_subgoal"  # share of new options reaching their sub-goal
SUBGOAL_SPREAD = "curves/subgoal_spread"  # final sub-goal spread per method: .../plain, .../incremental
FETCH_LOSS = "fetch/loss"  # successor-feature and PPO losses (fetch)
FETCH_CLUSTERS = "fetch/clusters"  # end-effector positions coloured by cluster (fetch)
FETCH_TRAJECTORIES = "fetch/trajectories"  # option roll-outs (fetch)

OPEN = weakref.WeakSet()  # the recordings not closed yet


def close_open(timeout: float = 5.0):
    """Close every recording still open (a run that failed on its way, e.g. a full disk), each
    within ``timeout`` s, keeping the run's own error: a stream left to its destructor would wait
    forever for a sink that cannot write."""
    for r in list(OPEN):
        with contextlib.suppress(Exception):
            r.close(timeout)


class Recording:
    """A recording saved to ``path`` with a default blueprint (a list of view specs).

    views: [(kind, origin, name)] with kind in {"2d", "3d", "series"}. recording_id: the id shared
    by the segments of one run (a resumed run writes ``run.2.rrd`` with the id of ``run.rrd``;
    the viewer opens them together as one recording: ``rerun run.rrd run.2.rrd``).
    """

    def __init__(self, path: str | Path, app_id: str, views=(), recording_id: str | None = None):
        import rerun as rr
        import rerun.blueprint as rrb

        self.rr = rr
        self.path = Path(path)
        self.stream = rr.RecordingStream(app_id, recording_id=recording_id)
        kinds = {"2d": rrb.Spatial2DView, "3d": rrb.Spatial3DView, "series": rrb.TimeSeriesView}
        blueprint = rrb.Blueprint(rrb.Grid(*[kinds[k](origin=o, name=n) for k, o, n in views])) if views else None
        self.stream.save(str(path), default_blueprint=blueprint)
        OPEN.add(self)

    def time(self, step: int, timeline: str = "step"):
        self.stream.set_time(timeline, sequence=int(step))

    def scalar(self, entity: str, value: float):
        self.stream.log(entity, self.rr.Scalars(float(value)))

    def image(self, entity: str, array: np.ndarray, static: bool = False):
        self.stream.log(entity, self.rr.Image(np.ascontiguousarray(array)), static=static)

    def heatmap(self, entity: str, values: np.ndarray, static: bool = False):
        """A float map (NaN on walls) as an RGB image with the viridis colour map, and its raw
        values as a tensor at ``entity/values``."""
        self.image(entity, heat_rgb(values), static=static)
        self.stream.log(f"{entity}/values", self.rr.Tensor(np.asarray(values, dtype=np.float32)), static=static)

    def points2d(self, entity: str, xy, colors=None, radii=0.4, labels=None, static: bool = False):
        self.stream.log(entity, self.rr.Points2D(np.asarray(xy, dtype=np.float32), colors=colors, radii=radii,
                                                 labels=labels), static=static)

    def points3d(self, entity: str, xyz, colors=None, radii=0.005, static: bool = False):
        self.stream.log(entity, self.rr.Points3D(np.asarray(xyz, dtype=np.float32), colors=colors, radii=radii),
                        static=static)

    def lines3d(self, entity: str, strips, colors=None, static: bool = False):
        self.stream.log(entity, self.rr.LineStrips3D([np.asarray(s, dtype=np.float32) for s in strips], colors=colors),
                        static=static)

    def flush(self, timeout: float = 60.0):
        """Write what was logged to the file (at checkpoints: what a checkpoint holds, the
        recording holds too, so a killed run's recording loses nothing it had saved)."""
        self.stream.flush(timeout_sec=timeout)

    def close(self, timeout: float = 60.0):
        """Flush to the file; a sink that cannot write (a full disk) fails after ``timeout`` s
        instead of waiting forever."""
        import shutil

        OPEN.discard(self)
        self.stream.flush(timeout_sec=timeout)
        self.stream.disconnect()
        free = shutil.disk_usage(self.path.parent).free if self.path.parent.exists() else 1
        if free == 0:
            raise OSError(28, f"no space left on the device: the recording {self.path} is incomplete")


def _fsync_and_close(fd: int):
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class RunLog:
    """Where a run's scalars and images go: every scalar to ``metrics.csv`` (phase, step, name,
    value: a tidy table pandas reads) and, when a recording is open, to run.rrd as well, so that
    ``--no-rrd`` loses no number. ``time(step, phase)`` sets the step and phase of what follows.
    With neither a folder nor a recording, it discards everything (in-memory runs). ``trackers``
    (``warp_sro.runs.tracking``: TensorBoard, W&B) get every scalar too, with its phase and step."""

    FIELDS = ("phase", "step", "name", "value")

    def __init__(self, metrics_path: str | Path | None = None, recording: Recording | None = None, trackers=()):
        self.recording = recording
        self.trackers = list(trackers)
        self.path = Path(metrics_path) if metrics_path is not None else None
        self.phase, self.step = "", 0
        self._file = None
        if self.path is not None:
            new = not self.path.exists() or self.path.stat().st_size == 0
            self._file = self.path.open("a", buffering=1)
            if new:
                self._file.write(",".join(self.FIELDS) + "\n")

    def truncate_after(self, phase: str, step: int):
        """Drop rows of ``phase`` after ``step`` (a resumed run repeats them from its checkpoint)."""
        if self.path is None:
            return
        import csv

        self._file.close()
        rows = list(csv.reader(self.path.open()))
        keep = [rows[0]] + [r for r in rows[1:] if len(r) == 4 and not (r[0] == phase and int(r[1]) > step)]
        write_text(self.path, "".join(",".join(r) + "\n" for r in keep))
        self._file = self.path.open("a", buffering=1)

    def time(self, step: int, phase: str):
        self.phase, self.step = phase, int(step)
        if self.recording is not None:
            self.recording.time(step, phase)

    def scalar(self, name: str, value: float):
        if self._file is not None:
            self._file.write(f"{self.phase},{self.step},{name},{float(value)!r}\n")
        if self.recording is not None:
            self.recording.scalar(name, value)
        for t in self.trackers:
            t.scalar(self.phase, self.step, name, value)

    def flush(self):
        """Write what was logged to the files now (at a checkpoint), and queue the fsync that makes
        metrics.csv durable on the background writer (``files.in_background``, in order, so the
        training does not wait for it). Returns its Future (None without a file): a checkpoint
        written after ``result()`` has its rows on disk before it."""
        synced = None
        if self._file is not None:
            self._file.flush()
            synced = in_background(_fsync_and_close, os.dup(self._file.fileno()))  # its own fd: the file may close first
        if self.recording is not None:
            self.recording.flush()
        for t in self.trackers:
            t.flush()
        return synced

    def __getattr__(self, name):
        # image, heatmap, points2d, points3d, lines3d: recording only (no-ops without one)
        if name in ("image", "heatmap", "points2d", "points3d", "lines3d"):
            return getattr(self.recording, name) if self.recording is not None else (lambda *a, **k: None)
        raise AttributeError(name)

    def close(self):
        if self._file is not None:
            self._file.close()
            self._file = None
        trackers, self.trackers = self.trackers, []
        for t in trackers:
            t.close()
        if self.recording is not None:
            rec, self.recording = self.recording, None
            rec.close()


def log_option_quality(log: RunLog, quality: dict):
    """Each option set's share of converged options and of optimal greedy actions (mean over the
    seeds and options), against the exact options (``options.option_quality``)."""
    log.time(0, "option_quality")
    for name, q in quality.items():
        log.scalar(f"{OPTION_QUALITY}/{name}/converged_share", float(np.mean(q["converged"])))
        log.scalar(f"{OPTION_QUALITY}/{name}/optimal_action_share", float(np.mean(q["optimal_action_share"])))
