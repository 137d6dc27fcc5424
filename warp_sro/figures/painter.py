"""Figures drawn off a job's critical path: a pool of processes that run drawing functions."""

from __future__ import annotations

import ctypes
import importlib
import os
import signal
import sys

CPU_LEARNERS = 10_000  # on the CPU, a run of this many learners draws in painter processes


class Painter:
    """Figures drawn off the critical path: in ``workers`` processes of their own (started at once,
    so that their imports of matplotlib overlap the job's work; they ignore SIGINT, which the job
    handles), or here, one after another, with ``workers`` 0. ``draw(fn, *args)`` queues the
    figure ``fn(*args)``: a module-level drawing function (``warp_sro.figures``), whose arguments
    must pickle (arrays, a GridWorld); ``close()``, or leaving a ``with Painter(n) as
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
    def workers_for(device: str, figures: int, learners: int = 0) -> int:
        """Processes for a job's ``figures`` on ``device``: on a GPU, where the host's cores are
        otherwise idle and the figures would be a large share of a short job, one per figure (as
        many as the cores allow); on the CPU, for a run of ``CPU_LEARNERS`` learners or more, as
        many as the cores where there are two or more (Warp runs a CPU kernel on one thread, so the
        other cores are free for matplotlib, and all of them while the job waits for its last
        figures), and none for a smaller run (a process's start and its import of matplotlib,
        about 0.6 s of a core, cost more than its figures); none in a process where Ray runs (a
        sweep's trial: its threads make a fork unsafe, and the trials beside it keep the cores
        busy)."""
        ray = sys.modules.get("ray")
        if ray is not None and ray.is_initialized():
            return 0
        cores = os.cpu_count() or 1
        if not str(device).startswith("cuda"):
            return min(figures, cores) if cores >= 2 and learners >= CPU_LEARNERS else 0
        return max(0, min(figures, cores - 1))

    def draw(self, fn, *args, **kwargs):
        """Queue ``fn(*args, **kwargs)``; ``fn`` a drawing function or the name of one of
        ``warp_sro.figures`` (then only the painter process imports its module and matplotlib)."""
        if self._pool is None:
            _draw(fn, *args, **kwargs)
        else:
            self._pending.append(self._pool.submit(_draw, fn, *args, **kwargs))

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


def _draw(fn, *args, **kwargs):
    if isinstance(fn, str):
        fn = getattr(importlib.import_module("warp_sro.figures"), fn)
    return fn(*args, **kwargs)


def _die_with_parent():
    """Linux: this process gets SIGKILL when the job's process dies (a job killed by SIGKILL would
    otherwise leave its painters waiting on their queue for ever, holding its pipes open)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the job died before the call: go now
        os._exit(0)


PR_SET_PDEATHSIG = 1  # prctl(2)


def _painter_start():
    """A painter process's start: it dies with the job, SIGINT is the job's (its stop request),
    matplotlib imported."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401
