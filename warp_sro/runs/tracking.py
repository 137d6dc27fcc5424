"""Experiment trackers fed with every scalar of metrics.csv: TensorBoard event files in the run
folder's ``tb/`` (on by default when the package is installed; ``--no-tensorboard`` switches them
off) and Weights & Biases (``--wandb``, the ``wandb`` extra).

The TensorBoard writer is ``tensorboard``'s own ``EventFileWriter`` (the one
``torch.utils.tensorboard`` wraps) with plain ``simple_value`` scalar summaries: it needs only
tensorboard and protobuf, so the tabular jobs stay free of torch (``torch.utils.tensorboard``
would import torch, and tensorboardX is a re-implementation that still needs tensorboard to
view), and the package that writes the files is the one that reads them (``tensorboard --logdir
runs/``, its ``event_file_loader``). ``import tensorboard`` / ``import wandb`` stay inside this
module's functions: without them a run works and writes no events.

Event files hold wall times, so they are not byte-identical between runs; they live in ``tb/``,
apart from the files whose bytes a run reproduces. A resumed run opens a new event file beside
the earlier ones and skips every (tag, step) they already hold, so no step is written twice (a
step logged after the last checkpoint and lost with an unflushed file is written again). Tags are
metrics.csv's names, steps its steps.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import importlib
import importlib.util
import json
import os
import threading
from pathlib import Path

TB_FOLDER = "tb"


def installed(name: str) -> bool:
    """Whether the top-level package ``name`` can be imported (without importing it)."""
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def _tb_logged(logdir: Path) -> set:
    """(tag, step) of every scalar the event files in ``logdir`` hold (a file cut short by a kill
    is read up to its last whole record)."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

    seen = set()
    for path in sorted(logdir.glob("events.out.tfevents.*")):
        with contextlib.suppress(Exception):  # a damaged file: what was read so far
            for event in EventFileLoader(str(path)).Load():
                for v in event.summary.value:
                    seen.add((v.tag, int(event.step)))
    return seen


def preload_tensorboard():
    """Import TensorBoard's writer in a thread now (its import, protobuf's, takes about 0.2 s), so
    that the run's first ``TensorBoard`` finds it loaded; nothing where it is not installed."""
    if installed("tensorboard"):
        threading.Thread(target=_import_writer, name="warp_sro_tb_import", daemon=True).start()


def _import_writer():
    with contextlib.suppress(Exception):  # a broken install shows up where the writer is made
        importlib.import_module("tensorboard.summary.writer.event_file_writer")
        importlib.import_module("tensorboard.compat.proto.event_pb2")


class TensorBoard:
    """Scalars as TensorBoard events in ``folder/tb`` (tag: metrics.csv's name, step: its step)."""

    def __init__(self, folder: str | Path):
        from tensorboard.compat.proto import event_pb2, summary_pb2
        from tensorboard.summary.writer.event_file_writer import EventFileWriter

        self.folder = Path(folder)
        self.logdir = Path(folder) / TB_FOLDER
        self.seen = _tb_logged(self.logdir) if self.logdir.is_dir() else set()
        self._event, self._summary = event_pb2.Event, summary_pb2.Summary
        self.writer = EventFileWriter(str(self.logdir), flush_secs=30)

    def scalar(self, phase: str, step: int, name: str, value: float):
        if (name, step) in self.seen:
            return
        summary = self._summary(value=[self._summary.Value(tag=name, simple_value=float(value))])
        self.writer.add_event(self._event(step=int(step), summary=summary))

    def flush(self):
        self.writer.flush()

    def close(self):
        """Flushed, and kept open for the run's end record (``record_end``; ``close_open`` closes it)."""
        self.writer.flush()
        _keep(self.folder, self)

    def end(self, hparams: dict, metrics: dict, figures: list, folder: Path):
        from tensorboard.plugins.hparams import summary_v2 as hp

        S = self._summary
        self.writer.add_event(self._event(step=0, summary=hp.hparams_pb(hparams, trial_id=str(folder))))
        values = [S.Value(tag=f"final/{k}", simple_value=v) for k, v in metrics.items()]
        for path in figures:
            data = path.read_bytes()
            width, height = _png_size(data)
            values.append(S.Value(tag=f"figures/{path.relative_to(folder).as_posix()}", image=S.Image(
                height=height, width=width, colorspace=4, encoded_image_string=data)))
        self.writer.add_event(self._event(step=0, summary=S(value=values)))

    def release(self):
        self.writer.close()


def _csv_logged(metrics: Path) -> set:
    """(name, step) of every row metrics.csv holds (what an earlier segment of the run logged)."""
    seen = set()
    with contextlib.suppress(OSError):
        for row in list(csv.reader(metrics.open()))[1:]:
            if len(row) == 4 and row[1].lstrip("-").isdigit():
                seen.add((row[2], int(row[1])))
    return seen


class WandB:
    """Scalars as a Weights & Biases run: each metric on its own x axis, its phase's step
    (``define_metric(name, step_metric=phase)``), so phases with steps of their own do not clash.
    The run's id follows from the folder and its config.json, so a resumed run continues the same
    W&B run and skips the steps metrics.csv already held; ``WANDB_MODE=offline`` keeps it local
    (``WANDB_DIR``, else ``folder/wandb``)."""

    def __init__(self, folder: str | Path, job: str = ""):
        import wandb

        folder = Path(folder).resolve()
        record = {}
        with contextlib.suppress(OSError, ValueError):
            record = json.loads((folder / "config.json").read_text())
        ident = hashlib.sha1(f"{folder}\n{record.get('command_line', '')}\n{record.get('git_commit', '')}"
                             f"\n{json.dumps(record.get('config', {}), sort_keys=True)}".encode()).hexdigest()[:16]
        self.seen = _csv_logged(folder / "metrics.csv")
        kw = {} if os.environ.get("WANDB_DIR") else {"dir": str(folder)}
        if "dir" in kw:
            (folder / "wandb").mkdir(exist_ok=True)
        self.run = wandb.init(project=os.environ.get("WANDB_PROJECT", "warp-sro"), id=ident, resume="allow",
                              name=f"{folder.parent.name}/{folder.name}", group=job or record.get("job"),
                              job_type=job or record.get("job"), config=record.get("config", {}), reinit=True,
                              **kw)
        self._axes = set()
        self._pending, self._at = {}, None
        self.folder, self.job = folder, job or record.get("job", "")

    def scalar(self, phase: str, step: int, name: str, value: float):
        if (name, step) in self.seen:
            return
        axis = phase or "step"
        if (phase, step) != self._at:
            self._commit()
            self._at = (phase, step)
        if name not in self._axes:
            if axis not in self._axes:
                self.run.define_metric(axis, hidden=True)
                self._axes.add(axis)
            self.run.define_metric(name, step_metric=axis)
            self._axes.add(name)
        self._pending[name] = float(value)

    def _commit(self):
        if self._pending:
            phase, step = self._at
            self.run.log({**self._pending, phase or "step": step})
            self._pending = {}

    def flush(self):
        self._commit()

    def close(self):
        """The scalars committed, the run kept open for its end record (``record_end``;
        ``close_open`` finishes it)."""
        self._commit()
        _keep(self.folder, self)

    def end(self, hparams: dict, metrics: dict, figures: list, folder: Path):
        import wandb as wb

        self.run.log({f"figures/{p.relative_to(folder).as_posix()}": wb.Image(str(p)) for p in figures})
        self.run.summary.update({f"final/{k}": v for k, v in metrics.items()})
        art = wb.Artifact(f"{self.job or 'run'}-{self.run.id}", type="run")
        for p in sorted(folder.rglob("*")):
            rel = p.relative_to(folder)
            if p.is_file() and rel.parts[0] not in ("wandb", TB_FOLDER) and not rel.parts[0].startswith("."):
                art.add_file(str(p), name=rel.as_posix())
        self.run.log_artifact(art)

    def release(self):
        self.run.finish()


def open_trackers(folder: str | Path, tensorboard: bool = True, wandb: bool = False, job: str = "") -> list:
    """The trackers of a run in ``folder``: TensorBoard where asked and installed (silently none
    without the package), W&B where asked (the caller checks that the extra is installed)."""
    out = []
    if tensorboard and installed("tensorboard"):
        out.append(TensorBoard(folder))
    if wandb:
        out.append(WandB(folder, job))
    return out


# ---------------------------------------------------------------- the end of a run


def run_figures(folder: str | Path) -> list[Path]:
    """The figures a finished run wrote: its own PNGs and those of the runs inside it (a reproduce
    run's grids), not those of earlier runs moved aside."""
    folder = Path(folder)
    return sorted(folder.glob("*.png")) + sorted(p for p in folder.glob("*/*.png") if not p.parent.name.startswith("."))


def _png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk."""
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _hparam(v):
    """A config value as TensorBoard's hparams take it: bool, number or text."""
    return v if isinstance(v, (bool, int, float, str)) else json.dumps(v)


_KEPT: dict[str, list] = {}  # run folder -> the trackers its log closed, open until the run's end record


def _keep(folder: Path, tracker):
    _KEPT.setdefault(str(Path(folder).resolve()), []).append(tracker)


def close_open(folder: str | Path):
    """Close the trackers of the run in ``folder`` and of the runs inside it (a reproduce run's
    grids) that still wait for an end record (a run that stopped or failed gets none)."""
    root = Path(folder).resolve()
    for key in [k for k in _KEPT if Path(k) == root or root in Path(k).parents]:
        for tracker in _KEPT.pop(key):
            with contextlib.suppress(Exception):
                tracker.release()


def record_end(folder: str | Path, hparams: dict | None = None, metrics: dict | None = None):
    """What a finished run hands the trackers its log opened, beside the scalars, in the same event
    file and W&B run: its settings as hyperparameters with its headline numbers (TensorBoard's
    HParams dashboard compares a sweep's trials by them), and its figures (TensorBoard images under
    "figures/NAME"; W&B images, and the run folder as a W&B artifact of type "run": config.json,
    the results, the figures, the arrays). Then every tracker of the run is closed."""
    folder = Path(folder)
    try:
        figures = run_figures(folder)
        hparams = {k: _hparam(v) for k, v in (hparams or {}).items() if v is not None}
        metrics = {k: float(v) for k, v in (metrics or {}).items()
                   if isinstance(v, (int, float)) and not isinstance(v, bool)}
        for tracker in _KEPT.get(str(folder.resolve()), []):
            tracker.end(hparams, metrics, figures, folder)
    finally:
        close_open(folder)

