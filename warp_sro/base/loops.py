"""Long loops: a block of identical launches run many times (a CUDA graph on GPUs, a loop on the
CPU), polling a stop token at its safe points, and the progress bar they show."""

from __future__ import annotations

import warp as wp

from warp_sro.base import stop as _stop


class Repeater:
    """Calls ``body()`` (which only launches kernels) ``n`` times.

    On CUDA the launches of ``chunk`` calls are captured once into a graph and replayed; on the CPU
    they run as a plain loop. ``on_chunk(done)`` runs on the host between chunks (for logging).
    """

    def __init__(self, body, device, chunk: int = 64):
        self.body = body
        self.device = device
        self.chunk = max(1, int(chunk))
        self._graph = None

    def _capture(self):
        with wp.ScopedCapture(device=self.device) as capture:
            for _ in range(self.chunk):
                self.body()
        self._graph = capture.graph

    def run(self, n: int, on_chunk=None, progress: "Progress | None" = None, stop: _stop.Stop = None):
        """``n`` calls of ``body``; ``stop`` (a ``StopToken`` or callable) is polled after each chunk,
        where every launch so far has completed its state updates, and raises ``Interrupted``."""
        done = 0
        use_graph = self.device.is_cuda
        while done < n:
            m = min(self.chunk, n - done)
            if use_graph and m == self.chunk:
                if self._graph is None:
                    self._capture()
                wp.capture_launch(self._graph)
            else:
                with wp.ScopedDevice(self.device):
                    for _ in range(m):
                        self.body()
            done += m
            _stop.check(stop)
            if progress is not None:
                progress.update(done)
            if on_chunk is not None:
                on_chunk(done)
        if progress is not None:
            progress.close()


class Progress:
    """A tqdm bar (terminal or Jupyter: ``tqdm.auto``) with elapsed time, ETA and a unit.

    ``update(done)`` takes the absolute count. enabled: True / False, or None for tqdm's rule
    (shown when stderr is a terminal or in a notebook). ``scale`` converts the caller's count to
    the unit shown (e.g. walker steps -> TD updates)."""

    def __init__(self, total: int, label: str, enabled: bool | None = None, unit: str = "it", scale: float = 1.0):
        from tqdm.auto import tqdm

        self.scale = float(scale)
        self.bar = tqdm(total=int(max(1, total) * self.scale), desc=label, unit=unit, unit_scale=True,
                        disable=(not enabled) if enabled is not None else None, leave=True, dynamic_ncols=True,
                        mininterval=0.2)
        self._n = 0

    def update(self, done: int):
        n = int(done * self.scale)
        if n > self._n:
            self.bar.update(n - self._n)
            self._n = n

    def close(self):
        self.bar.close()
