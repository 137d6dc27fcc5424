"""Run folders: one run at a time, nothing lost, nothing overwritten by accident.

A run folder holds ``config.json`` (the resolved config, the command line, versions, git commit),
``status.json`` (running / interrupted / failed / complete) and the job's outputs. The rules:

- A folder is locked while a run uses it (``.lock``, an ``flock``: the kernel releases it when the
  process dies, so a killed run's leftover never blocks); a second run is refused, naming the pid.
- A folder holding a complete or interrupted run is refused without ``--force`` (``--resume``
  continues an interrupted one); a failed run's folder is reused: its files move aside first.
- A folder holding files of no run (no ``config.json``) is refused without ``--force``.
- Moving aside (``--force``, or a failed run) puts every file of the folder (but dot-files) into a
  new numbered folder ``.previous/1``, ``.previous/2``, ...: never one that exists, so every
  earlier run and file survives; the message on stderr says what moved where.
- A refused run leaves the folder as it found it: no ``.lock``, no folder it created, nothing
  moved (a full disk at the start, when config.json cannot be written, is a refusal too).
- A full disk, and an ``--out`` that is a symbolic link to nothing, are errors that name the
  path and what to do.
- Every file is written atomically (``warp_sro.runs.files``); interrupts are ``warp_sro.runs.interrupts``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path

from warp_sro.base.config import to_dict
from warp_sro.base.stop import Interrupted
from warp_sro.runs.files import wait_background, write_json

LOCK = ".lock"
PREVIOUS = ".previous"
STATUS = "status.json"


class RunFolderError(ValueError):
    """A run folder that cannot be used as asked (in use, holds results, not writable)."""


# ---------------------------------------------------------------- the folder


NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


def no_space(err: BaseException) -> bool:
    """Whether an error is a full disk (or an exceeded quota)."""
    return isinstance(err, OSError) and err.errno in NO_SPACE


def no_space_message(out: Path, err: OSError, after: str) -> str:
    """One line for a full disk: the folder, the file being written where known, what to do."""
    what = f"writing {err.filename}" if err.filename else (err.strerror or "No space left on device")
    return (f"--out {out}: no space left on the device that holds it ({what}); {after}free space there "
            f"(df -h {out}), or choose another --out")


def _check_writable(out: Path):
    for parent in [out, *out.parents]:
        if parent.is_symlink() and not parent.exists():
            target = os.readlink(parent)
            raise RunFolderError(f"--out {out}: {parent} is a symbolic link to {target}, which does not exist; "
                                 f"create {target} (or remove the link), or choose another --out")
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


@contextlib.contextmanager
def briefly_locked(folder: Path, seconds: float = 60.0):
    """The run folder's lock held for a short read and write of its files (a sweep's driver and a
    trial both marking the trial stopped take turns); waits up to ``seconds`` for a run that holds
    it, then goes on without it."""
    import fcntl

    fd = None
    with contextlib.suppress(OSError):
        fd = os.open(Path(folder) / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    deadline = time.monotonic() + seconds
    try:
        while fd is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as err:
                if err.errno not in (errno.EAGAIN, errno.EACCES) or time.monotonic() > deadline:
                    break
                time.sleep(0.05)
        yield
    finally:
        if fd is not None:
            os.close(fd)  # closing the descriptor releases its lock


class RunFolder:
    """The folder of one run, locked for its lifetime (a context manager).

    mode: "new" (refuse a folder holding a run), "force" (move the old run aside), "resume"
    (continue an interrupted run: the folder must hold one).
    """

    def __init__(self, out: str | Path, job: str, mode: str = "new", resumable: bool = True):
        self.out = Path(out)
        self.job = job
        self.mode = mode
        self.resumable = resumable  # whether the job can --resume (the refusals say what to do)
        self._lock_fd = None
        self._created: list[Path] = []  # folders this run created, outermost first
        self._created_lock = False  # the .lock file is this run's
        self._moved: tuple[Path, list[str]] | None = None  # (.previous/N, names) moved aside by this run
        self._created_previous = False  # .previous is this run's
        self._notice: str | None = None  # what moved where, said once the run starts
        self._refused = False  # the run was refused after open(): __exit__ leaves no trace
        self.moved_to: Path | None = None  # the .previous/N this run moved the folder's files into

    def __enter__(self) -> "RunFolder":
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb):
        if self._refused:
            self._undo()
            return False
        self._announce()
        try:
            if exc_type is None:
                try:
                    wait_background()  # nothing queued on the writer is outstanding in a complete run
                except BaseException as err:
                    with contextlib.suppress(OSError):
                        self.set_status("failed", reason=f"{type(err).__name__}: {err}")
                    raise
                self.set_status("complete")
            elif issubclass(exc_type, (Interrupted, KeyboardInterrupt)):
                wait_background(errors=False)
                self.set_status("interrupted", reason=str(exc) or exc_type.__name__)
            else:
                wait_background(errors=False)
                with contextlib.suppress(OSError):
                    self.set_status("failed", reason=f"{exc_type.__name__}: {exc}")
        except OSError as err:
            if not no_space(err):
                raise
            exc = err
        finally:
            self.release()
        if no_space(exc):
            state = (read_status(self.out) or {}).get("state")
            after = "the run is marked failed; " if state == "failed" else ""
            raise RunFolderError(no_space_message(self.out, exc, after)) from None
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
        self._lock_fd = fd
        with contextlib.suppress(OSError):  # the holder's name is for messages: a full disk loses only it
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%H:%M:%S')}"
                          .encode(), 0)

    def release(self):
        if self._lock_fd is not None:
            import fcntl

            with contextlib.suppress(OSError):
                os.ftruncate(self._lock_fd, 0)
                fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
                os.close(self._lock_fd)
            self._lock_fd = None

    def _undo(self):
        """Leave the folder as open() found it: files moved aside go back, the lock file and the
        folders this run created go (each only where it is this run's)."""
        if self._moved is not None:
            dest, names = self._moved
            with contextlib.suppress(OSError):
                for name in names:
                    os.replace(dest / name, self.out / name)
                dest.rmdir()
                if self._created_previous:
                    (self.out / PREVIOUS).rmdir()
            self._moved = None
            self.moved_to = None
            self._notice = None
        if self._created_lock:
            with contextlib.suppress(OSError):
                (self.out / LOCK).unlink()
            self._created_lock = False
        self.release()
        for d in reversed(self._created):
            with contextlib.suppress(OSError):
                d.rmdir()
        self._created = []

    # -- opening
    def open(self):
        out = self.out
        _check_writable(out)
        missing = [p for p in [out, *out.parents] if not p.exists() and not p.is_symlink()]
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            for d in missing:
                with contextlib.suppress(OSError):
                    d.rmdir()
            if no_space(err):
                raise RunFolderError(no_space_message(out, err, "")) from None
            raise RunFolderError(f"--out {out}: cannot create it ({err.strerror}); choose another --out") from None
        self._created = list(reversed(missing))
        self._created_lock = not (out / LOCK).exists()
        try:
            self._acquire()
            self._check_contents()
        except BaseException as err:
            self._undo()
            if no_space(err):
                raise RunFolderError(no_space_message(out, err, "")) from None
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
            self.move_aside(run=holds_run)
            return
        if not holds_run:
            raise RunFolderError(f"--out {out}: the folder is not empty and holds no run ({entries[0].name}, ...); "
                                 "choose an empty or new folder, or pass --force to move its files into "
                                 f"{out / PREVIOUS}")
        if state == "failed":
            self.move_aside()  # nothing of a failed run is final; it is kept all the same
            return
        what = {"complete": "a finished run", "interrupted": "an interrupted run", "running": "an interrupted run"}
        hint = ""
        if state in ("interrupted", "running"):
            hint = (f" (continue it with --resume --out {out})" if self.resumable else
                    f" (warp-sro {self.job} cannot resume: it starts again)")
        raise RunFolderError(f"{out} already holds {what.get(state, 'a run')}{hint}; pass --force to move it into "
                             f"{out / PREVIOUS} and start again, or choose another --out")

    def move_aside(self, run: bool = True) -> Path:
        """Move every file of the folder (but dot-files) into a new ``.previous/N``, N one more than
        the largest number there (entries of ``.previous`` that are not numbers stay as they are);
        no existing folder is reused, so nothing earlier is replaced. What moved where (the files'
        names when they are not a run's) is said on stderr once the run starts; returns
        ``.previous/N``."""
        prev = self.out / PREVIOUS
        self._created_previous = not prev.exists()
        prev.mkdir(exist_ok=True)
        n = 1 + max((int(p.name) for p in prev.iterdir() if p.name.isascii() and p.name.isdigit()), default=0)
        while True:
            dest = prev / str(n)
            try:
                dest.mkdir()
                break
            except FileExistsError:
                n += 1
        names = sorted(p.name for p in self._entries())
        self._moved = (dest, [])
        for name in names:
            os.replace(self.out / name, dest / name)  # dest is new: nothing there is replaced
            self._moved[1].append(name)
        self.moved_to = dest
        if run:
            state = (read_status(dest) or {}).get("state") or "of unknown state"
            self._notice = f"{self.out}: the previous run ({state}) moved into {dest}"
        else:
            shown = ", ".join(names[:10]) + (f" and {len(names) - 10} more" if len(names) > 10 else "")
            self._notice = f"{self.out}: --force moved {len(names)} file(s) of no run ({shown}) into {dest}"
        return dest

    def _announce(self):
        if self._notice:
            print(self._notice, file=sys.stderr, flush=True)
            self._notice = None

    # -- status
    def set_status(self, state: str, **extra):
        write_json(self.out / STATUS, {"job": self.job, "state": state, "pid": os.getpid(),
                                       "time": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra})

    def start(self, config: dict):
        """Write config.json and mark the run as running (after validation, before any work).
        Where the disk is full, the run is refused: the folder is left as open() found it."""
        written = []
        try:
            for name, write in (("config.json", lambda: write_json(self.out / "config.json", config)),
                                (STATUS, lambda: self.set_status("running"))):
                existed = (self.out / name).exists()
                write()
                if not existed:
                    written.append(name)
        except OSError as err:
            if not no_space(err):
                raise
            for name in written:
                with contextlib.suppress(OSError):
                    (self.out / name).unlink()
            self._refused = True
            raise RunFolderError(no_space_message(self.out, err, "nothing was written; ")) from None
        self._moved = None  # the run has started: what moved aside stays there
        self._announce()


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
    root = Path(__file__).resolve().parents[2]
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
