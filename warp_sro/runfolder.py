"""Run folders: one run at a time, nothing lost, nothing overwritten by accident.

A run folder holds ``config.json`` (the resolved config, the command line, versions, git commit),
``status.json`` (running / interrupted / failed / complete) and the job's outputs. The rules:

- A folder is locked while a run uses it (``.lock``, an ``flock``: the kernel releases it when the
  process dies, so a killed run's leftover never blocks); a second run is refused, naming the pid.
- A folder holding a complete or interrupted run is refused without ``--force`` (``--resume``
  continues an interrupted one); a failed run's folder is reused, since nothing in it is final.
- ``--force`` moves the previous run's files into ``.previous/`` before anything is written, so
  no file of the old run is left beside the new ones, and none is destroyed.
- Every file is written atomically (``warp_sro.files``); interrupts are ``warp_sro.interrupts``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

from warp_sro.config import to_dict
from warp_sro.files import wait_background, write_json
from warp_sro.stop import Interrupted

LOCK = ".lock"
PREVIOUS = ".previous"
STATUS = "status.json"


class RunFolderError(ValueError):
    """A run folder that cannot be used as asked (in use, holds results, not writable)."""


# ---------------------------------------------------------------- the folder


def _check_writable(out: Path):
    for parent in [out, *out.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise RunFolderError(f"--out {out}: {parent} is a file, not a folder; choose another --out")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise RunFolderError(f"--out {out}: {parent} is not writable; choose another --out")
            return


def read_status(out: Path) -> dict | None:
    try:
        return json.loads((Path(out) / STATUS).read_text())
    except (FileNotFoundError, ValueError):
        return None


class RunFolder:
    """The folder of one run, locked for its lifetime (a context manager).

    mode: "new" (refuse a folder holding a run), "force" (move the old run aside), "resume"
    (continue an interrupted run: the folder must hold one).
    """

    def __init__(self, out: str | Path, job: str, mode: str = "new"):
        self.out = Path(out)
        self.job = job
        self.mode = mode
        self._lock_fd = None

    def __enter__(self) -> "RunFolder":
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            wait_background()  # nothing queued on the writer is outstanding in a complete run
            self.set_status("complete")
        elif issubclass(exc_type, (Interrupted, KeyboardInterrupt)):
            self.set_status("interrupted", reason=str(exc) or exc_type.__name__)
        else:
            with contextlib.suppress(OSError):
                self.set_status("failed", reason=f"{exc_type.__name__}: {exc}")
        self.release()
        return False

    # -- lock
    def _acquire(self):
        import fcntl

        path = self.out / LOCK
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno not in (errno.EAGAIN, errno.EACCES):
                os.close(fd)
                raise
            holder = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise RunFolderError(f"{self.out} is in use by another run ({holder}); wait for it to finish, "
                                 "stop it, or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%H:%M:%S')}"
                      .encode(), 0)
        self._lock_fd = fd

    def release(self):
        if self._lock_fd is not None:
            import fcntl

            with contextlib.suppress(OSError):
                os.ftruncate(self._lock_fd, 0)
                fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
                os.close(self._lock_fd)
            self._lock_fd = None

    # -- opening
    def open(self):
        out = self.out
        _check_writable(out)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise RunFolderError(f"--out {out}: cannot create it ({err.strerror}); choose another --out") from None
        self._acquire()
        try:
            self._check_contents()
        except BaseException:
            self.release()
            raise

    def _entries(self) -> list[Path]:
        # Dot-files are ours (the lock, .previous, temporary files a killed write left behind).
        return [p for p in self.out.iterdir() if not p.name.startswith(".")]

    def _check_contents(self):
        out = self.out
        status = read_status(out)
        state = status.get("state") if status else None
        holds_run = (out / "config.json").exists()
        entries = self._entries()
        if self.mode == "resume":
            if not holds_run:
                raise RunFolderError(f"--resume {out}: no run there (no config.json); start one with --out {out}")
            if status and status.get("job") not in (None, self.job):
                raise RunFolderError(f"--resume {out}: that folder holds a {status.get('job')} run, not {self.job}; "
                                     f"continue it with: warp-sro {status.get('job')} --resume --out {out}")
            return
        if not entries:
            return
        if self.mode == "force":
            self.move_aside()
            return
        if not holds_run:
            raise RunFolderError(f"--out {out}: the folder is not empty and holds no run ({entries[0].name}, ...); "
                                 "choose an empty or new folder, or pass --force to move its files into "
                                 f"{out / PREVIOUS}")
        if state == "failed":
            self.move_aside()  # nothing of a failed run is final
            return
        what = {"complete": "a finished run", "interrupted": "an interrupted run", "running": "an interrupted run"}
        hint = f" (continue it with --resume --out {out})" if state in ("interrupted", "running") else ""
        raise RunFolderError(f"{out} already holds {what.get(state, 'a run')}{hint}; pass --force to move it into "
                             f"{out / PREVIOUS} and start again, or choose another --out")

    def move_aside(self):
        """Move every file of the folder (but the lock) into ``.previous/`` (replacing an older one)."""
        prev = self.out / PREVIOUS
        if prev.exists():
            shutil.rmtree(prev)
        prev.mkdir()
        for p in self._entries():
            os.replace(p, prev / p.name)

    # -- status
    def set_status(self, state: str, **extra):
        write_json(self.out / STATUS, {"job": self.job, "state": state, "pid": os.getpid(),
                                       "time": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra})

    def start(self, config: dict):
        """Write config.json and mark the run as running (after validation, before any work)."""
        write_json(self.out / "config.json", config)
        self.set_status("running")


def config_record(job: str, cfg, device: str, run: dict | None = None) -> dict:
    """The layout of every job's config.json."""
    return {"job": job, "config": to_dict(cfg), "device": str(device), "command_line": command_line(),
            "run": run or {}, "versions": versions(), "git_commit": git_commit()}



# ---------------------------------------------------------------- provenance


VERSIONED = ("warp-sro", "warp-lang", "mujoco", "mujoco-warp", "torch", "numpy", "rerun-sdk", "ray", "tyro")


def versions() -> dict:
    """Installed versions of the packages a run depends on (None where absent) and Python's;
    read from package metadata, so nothing heavy is imported."""
    from importlib import metadata

    out = {}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    out["python"] = platform.python_version()
    return out


def git_commit() -> str | None:
    """The checkout's commit when the package runs from a git checkout (with "+dirty" if it has
    uncommitted changes), else None."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (head + ("+dirty" if dirty else "")) or None


COMMAND_LINE: str | None = None  # set where sys.argv is not the run's own (a sweep's trial in a Ray worker)


def command_line() -> str:
    return COMMAND_LINE or " ".join(["warp-sro"] + sys.argv[1:])
