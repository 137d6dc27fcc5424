"""Running a block of identical launches many times: a CUDA graph on GPUs, a loop on the CPU."""

from __future__ import annotations

import sys
import time

import warp as wp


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

    def run(self, n: int, on_chunk=None, progress: "Progress | None" = None):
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
            if progress is not None:
                progress.update(done)
            if on_chunk is not None:
                on_chunk(done)
        if progress is not None:
            progress.close()


class Progress:
    """A minimal progress bar on stderr (only when stderr is a terminal, or when forced)."""

    def __init__(self, total: int, label: str, enabled: bool | None = None):
        self.total = max(1, int(total))
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.t0 = time.perf_counter()
        self._last = 0.0

    def update(self, done: int):
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and done < self.total:
            return
        self._last = now
        frac = min(done / self.total, 1.0)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        rate = done / max(now - self.t0, 1e-9)
        sys.stderr.write(f"\r{self.label:<22} [{bar}] {100 * frac:5.1f}% {rate:9.3g}/s")
        sys.stderr.flush()

    def close(self):
        if self.enabled:
            self.update(self.total)
            sys.stderr.write("\n")
            sys.stderr.flush()
