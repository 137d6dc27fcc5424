"""Run folders: one run at a time, nothing lost, nothing overwritten by accident.

A run folder holds ``config.json`` (the resolved config, the command line, versions, git commit),
``status.json`` (running / interrupted / failed / complete) and the job's outputs. The rules:

- A folder is locked while a run uses it (``.lock``, an ``flock``: the kernel releases it when the
  process dies, so a killed run's leftover never blocks); a second run is refused, naming the pid.
- A folder holding a complete or interrupted run is refused without ``--force`` (``--resume``
  continues an interrupted one); a failed run's folder is reused, since nothing in it is final.
- ``--force`` moves the previous run's files into ``.previous/`` before anything is written, so
  no file of the old run is left beside the new ones, and none is destroyed.
- Interrupts (SIGINT, SIGTERM) set a flag; jobs poll it at safe points, where the checkpoint and
  the step counter agree, save, and stop (``Interrupted``). A second Ctrl-C stops at once.
- Every file is written atomically (temporary file, then rename).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import shutil
import signal
import socket
import sys
import time
from pathlib import Path

import numpy as np

LOCK = ".lock"
PREVIOUS = ".previous"
STATUS = "status.json"


class RunFolderError(ValueError):
    """A run folder that cannot be used as asked (in use, holds results, not writable)."""


class Interrupted(Exception):
    """The run stopped at a safe point after SIGINT/SIGTERM; ``message`` says what was kept."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


# ---------------------------------------------------------------- interrupts

_stop = {"requested": False, "signal": None}


def stop_requested() -> bool:
    return _stop["requested"]


def check_stop(where: str = ""):
    """Raise ``Interrupted`` if a stop was requested (for safe points with nothing to save)."""
    if _stop["requested"]:
        raise Interrupted(f"stopped by {_stop['signal']} {where}".strip())


@contextlib.contextmanager
def interrupts():
    """SIGINT/SIGTERM set the stop flag instead of raising inside a kernel loop; a second SIGINT
    raises KeyboardInterrupt at once. Outside the main thread (e.g. a Ray worker) nothing changes."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _stop["requested"], _stop["signal"] = False, None

    def handler(signum, frame):
        if _stop["requested"] and signum == signal.SIGINT:
            raise KeyboardInterrupt
        _stop["requested"] = True
        _stop["signal"] = signal.Signals(signum).name
        print(f"\n{_stop['signal']}: stopping at the next safe point (Ctrl-C again to stop at once)",
              file=sys.stderr, flush=True)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _stop["requested"], _stop["signal"] = False, None


# ---------------------------------------------------------------- the folder


def _check_writable(out: Path):
    for parent in [out, *out.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise RunFolderError(f"--out {out}: {parent} is a file, not a folder; choose another --out")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise RunFolderError(f"--out {out}: {parent} is not writable; choose another --out")
            return


def read_json(path: Path, what: str, error=ValueError) -> dict:
    """A JSON object from a run's file; a missing, damaged or non-object file raises ``error``
    with a message that names the file and what it should have been."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path.parent}: no {path.name} ({what})") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise error(f"{path} is damaged ({err})") from None
    if not isinstance(d, dict):
        raise error(f"{path} is not a JSON object ({what})")
    return d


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
    from warp_sro.config import git_commit, to_dict, versions

    return {"job": job, "config": to_dict(cfg), "device": str(device), "command_line": command_line(),
            "run": run or {}, "versions": versions(), "git_commit": git_commit()}


# ---------------------------------------------------------------- atomic writes


def to_jsonable(obj):
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _atomic(path: Path, write):
    """write(tmp_path), then rename into place; the temporary file is removed on failure
    (a full disk leaves the old file, never a half-written one)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


_writer = None


def in_background(fn, *args, **kwargs):
    """Run a file write on the one background writer thread (in order); returns its Future."""
    global _writer
    if _writer is None:
        from concurrent.futures import ThreadPoolExecutor

        _writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="warp_sro_writer")
    return _writer.submit(fn, *args, **kwargs)


def wait_background():
    """Wait until every write queued so far on the background writer has run (each write's own
    Future reports its failure)."""
    if _writer is not None:
        _writer.submit(lambda: None).result()


class Painter:
    """Figures drawn off the critical path: in ``workers`` processes of their own (started at once,
    so that their imports of matplotlib overlap the job's work; they ignore SIGINT, which the job
    handles), or here, one after another, with ``workers`` 0. ``draw(name, *args)`` queues the
    figure ``warp_sro.figures.<name>(*args)`` (its arguments must pickle: arrays, a GridWorld; the
    job's own process need not import matplotlib); ``close()``, or leaving a ``with Painter(n) as
    painter:`` block, waits for every figure and re-raises the first that failed.

    The processes are forked, as PyTorch's DataLoader forks its workers from a process that uses
    CUDA: they draw with NumPy and matplotlib only, never touching the GPU. Spawned processes would
    re-run the caller's script (a script without ``if __name__ == "__main__":`` would run twice)."""

    def __init__(self, workers: int = 0):
        self._pool, self._pending = None, []
        if workers > 0:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                                             initializer=_painter_start)
            self._pending = [self._pool.submit(_painter_start) for _ in range(workers)]

    @staticmethod
    def workers_for(device: str, figures: int) -> int:
        """Processes for a job's ``figures`` on ``device``: on a GPU, where the host's cores are
        otherwise idle and the figures would be a large share of a short job, one per figure (as
        many as the cores allow); on the CPU none (the kernels use the cores; a process's start
        would cost about what it saves), and none in a process where Ray runs (a sweep's trial: its
        threads make a fork unsafe, and the trials beside it keep the GPU busy)."""
        ray = sys.modules.get("ray")
        if not str(device).startswith("cuda") or (ray is not None and ray.is_initialized()):
            return 0
        return max(0, min(figures, (os.cpu_count() or 1) - 1))

    def draw(self, name: str, *args, **kwargs):
        if self._pool is None:
            _paint(name, *args, **kwargs)
        else:
            self._pending.append(self._pool.submit(_paint, name, *args, **kwargs))

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(errors=exc_type is None)  # a failing or stopping job keeps its own error

    def close(self, errors: bool = True):
        """Wait for the figures; ``errors`` False (a job that is failing or stopping anyway) drops
        a figure's failure instead of raising it over the job's own."""
        try:
            for f in self._pending:
                if errors:
                    f.result()
                else:
                    f.exception()
        finally:
            self._pending = []
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None


def _paint(name: str, *args, **kwargs):
    from warp_sro import figures

    getattr(figures, name)(*args, **kwargs)


def _painter_start():
    """A painter process's start: SIGINT is the job's (its stop request), matplotlib imported."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import warp_sro.figures  # noqa: F401


def write_json(path: str | Path, obj) -> Path:
    text = json.dumps(to_jsonable(obj), indent=2) + "\n"
    return _atomic(Path(path), lambda tmp: tmp.write_text(text))


def write_text(path: str | Path, text: str) -> Path:
    return _atomic(Path(path), lambda tmp: tmp.write_text(text))


def save_npz(path: str | Path, compressed: bool = True, **arrays) -> Path:
    save = np.savez_compressed if compressed else np.savez
    return _atomic(Path(path), lambda tmp: save(tmp, **arrays))


def save_npy(path: str | Path, array) -> Path:
    return _atomic(Path(path), lambda tmp: np.save(tmp, array))


def read_curves(path) -> dict:
    """curves.csv -> {method: (steps (n,), returns (seeds, n))}."""
    import csv

    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    out = {}
    for m in dict.fromkeys(r["method"] for r in rows):
        sel = [r for r in rows if r["method"] == m]
        seeds = sorted({int(r["seed"]) for r in sel})
        evals = sorted({int(r["eval"]) for r in sel})
        y = np.full((len(seeds), len(evals)), np.nan)
        steps = np.zeros(len(evals), dtype=np.int64)
        for r in sel:
            y[seeds.index(int(r["seed"])), evals.index(int(r["eval"]))] = float(r["return"])
            steps[evals.index(int(r["eval"]))] = int(r["step"])
        out[m] = (steps, y)
    return out


def load_npz(path: str | Path, what: str, fix: str) -> dict:
    """An npz file as a dict, with a message saying what to do when it is damaged."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except Exception as err:  # BadZipFile, EOFError, ValueError (pickled or random bytes), OSError
        raise RunFolderError(f"{what} {path} is damaged ({type(err).__name__}: {err}); {fix}") from None


COMMAND_LINE: str | None = None  # set where sys.argv is not the run's own (a sweep's trial in a Ray worker)


def command_line() -> str:
    return COMMAND_LINE or " ".join(["warp-sro"] + sys.argv[1:])
