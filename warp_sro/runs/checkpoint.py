"""An evaluator's checkpoint: every learner array, the step counter, the evaluator's own arrays and
the caller's extras, in one npz file, tied to the settings that made it.

One ``Checkpointer`` serves a whole run (written on the background writer, off the training's
path) and a Ray shard (written in line). A write is atomic, so a kill mid-write keeps the
previous checkpoint; training does not depend on where it was split, so a run resumed from any
checkpoint ends byte-identical to an uninterrupted one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from warp_sro.base.config import differences
from warp_sro.runs import files


class Checkpointer:
    """path: the checkpoint file; fingerprint: the settings as text (a checkpoint of other settings
    is refused on load, naming the settings that differ); fix: what the user should do with a
    refused or damaged checkpoint; background: write on the background writer."""

    def __init__(self, path: str | Path, fingerprint: str, fix: str, background: bool = True):
        self.path, self.fingerprint, self.fix, self.background = Path(path), fingerprint, fix, background
        self._write = None

    def exists(self) -> bool:
        return self.path.exists()

    def save(self, ev, extra: dict | None = None, state=None, after=None, wait: bool = False):
        """Checkpoint ``ev`` (an ``Evaluator``): the learners' state copied into the host buffers
        they keep (``SMDPLearners.snapshot``: no allocation, page-locked on a GPU) now, or
        ``state``, the one kept for the evaluation just read (``Evaluator.checkpoint_after``).
        ``after``: a Future (the metrics' fsync) that must succeed before the file is written."""
        self.wait()  # the previous write still reads the buffers this copy fills
        snap, own = state if state is not None else ev.snapshot()
        d = {**own, "config": np.array(self.fingerprint),
             **{k: np.array(v) for k, v in (extra or {}).items()}}

        def write():
            if after is not None:
                after.result()  # a failed fsync fails this write
            files.save_npz(self.path, compressed=False, **snap.arrays(), **d)

        if self.background:
            self._write = files.in_background(write)
            if wait:
                self.wait()
        else:
            write()

    def wait(self):
        """Until the last write is done; re-raises its failure (e.g. a full disk)."""
        w, self._write = self._write, None
        if w is not None:
            w.result()

    def load(self, ev) -> dict:
        """Restore ``ev`` from the file; returns the extras saved with it (as NumPy values)."""
        d = files.load_npz(self.path, "the checkpoint", self.fix)
        if "config" not in d or str(d["config"]) != self.fingerprint:
            try:
                then = json.loads(str(d.get("config", "{}")))
                diff = ", ".join(k for k, _, _ in differences(then, json.loads(self.fingerprint)))
            except ValueError:
                diff = "unknown"
            raise files.DamagedFile(f"the checkpoint {self.path} was written with other settings than "
                                    f"config.json ({diff}); restore config.json, or {self.fix}")
        try:
            ev.load_state_dict(d)
        except (KeyError, ValueError) as err:
            raise files.DamagedFile(f"the checkpoint {self.path} does not fit this run ({err}); {self.fix}") from None
        return d

    def delete(self):
        self.wait()
        self.path.unlink(missing_ok=True)
