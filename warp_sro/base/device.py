"""Device selection: ``cpu``, ``cuda`` (the first GPU) or ``cuda:N``, with clear errors; and the
device's latency floor (``chase``: chains of dependent loads, for ``tools/bench.py --latency``)."""

from __future__ import annotations

import contextlib
import ctypes.util
import os
import sys
import time

import numpy as np
import warp as wp

from warp_sro.kernels import latency

# Quiet by default: no "Module ... load" lines (set WARP_SRO_VERBOSE=1 to see them).
if not os.environ.get("WARP_SRO_VERBOSE"):
    wp.config.log_level = wp.LOG_WARNING


@contextlib.contextmanager
def _no_stderr():
    """File descriptor 2 to /dev/null for the block (Warp's native library writes there directly)."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


_INITIALISED = False


def init():
    """``wp.init()``, without Warp's "Could not find or load the NVIDIA CUDA driver" line on a
    machine with no NVIDIA driver: the CPU is its only device, and the line leaves nothing to do
    (WARP_SRO_VERBOSE=1 keeps it). Where a driver is installed, Warp's own messages pass."""
    global _INITIALISED
    if _INITIALISED:
        return
    if os.environ.get("WARP_SRO_VERBOSE") or ctypes.util.find_library("cuda") is not None:
        wp.init()
    else:
        with _no_stderr():
            wp.init()
    _INITIALISED = True


def get(device=None) -> wp.Device:
    """The Warp device for a name (None: Warp's default device), checking that it exists."""
    if isinstance(device, wp.Device):
        return device
    init()
    if device is None:
        return wp.get_device()
    name = str(device).strip().lower()
    if name == "cuda":
        name = "cuda:0"
    if name.startswith("cuda"):
        n = wp.get_cuda_device_count()
        if n == 0:
            raise ValueError(f"device {device!r}: no CUDA GPU is visible to Warp here; use --device cpu")
        try:
            idx = int(name.split(":", 1)[1])
        except (IndexError, ValueError):
            raise ValueError(f"device {device!r}: write cpu, cuda or cuda:N") from None
        if not 0 <= idx < n:
            raise ValueError(f"device {device!r}: this machine has {n} CUDA device(s), cuda:0 to cuda:{n - 1}")
    elif name != "cpu":
        raise ValueError(f"device {device!r}: write cpu, cuda or cuda:N")
    return wp.get_device(name)


def available() -> list[str]:
    """Names of the devices present: ``cpu`` and each ``cuda:N``."""
    init()
    return ["cpu"] + [f"cuda:{i}" for i in range(wp.get_cuda_device_count())]


def chase(nxt: np.ndarray, start: np.ndarray, steps: int, device=None, q: np.ndarray | None = None,
          timed: bool = False):
    """Follow ``len(start)`` chains of dependent loads on ``device`` (``kernels/latency.py``) and
    return where each ends (and, with ``timed``, the seconds per step of the chains, the launch
    timed after an untimed one). Without ``q``: s <- nxt[s] (``nxt`` (n,)); with ``q`` (n, 16):
    s <- nxt[s, argmax_c q[s, c]] (``nxt`` (n, 16), ties to the lowest c)."""
    dev = get(device)
    nxt_w = wp.array(np.ascontiguousarray(nxt, dtype=np.int32), dtype=wp.int32, device=dev)
    start_w = wp.array(np.asarray(start, dtype=np.int32), dtype=wp.int32, device=dev)
    out = wp.empty(len(start), dtype=wp.int32, device=dev)
    if q is None:
        kernel, inputs = latency.chase, [nxt_w, start_w, int(steps)]
    else:
        if q.shape[1] != latency.ROW or nxt.shape != q.shape:
            raise ValueError(f"q and nxt must be (n, {latency.ROW}), got {q.shape} and {nxt.shape}")
        q_w = wp.array(np.ascontiguousarray(q, dtype=np.float32), dtype=float, device=dev)
        kernel, inputs = latency.row_chase, [q_w, nxt_w, start_w, int(steps)]
    wp.launch(kernel, dim=len(start), inputs=inputs, outputs=[out], device=dev)
    if not timed:
        return out.numpy()
    wp.synchronize_device(dev)
    t = time.perf_counter()
    wp.launch(kernel, dim=len(start), inputs=inputs, outputs=[out], device=dev)
    wp.synchronize_device(dev)
    return out.numpy(), (time.perf_counter() - t) / max(1, steps)


def never_built(modules) -> list:
    """The Warp modules of which Warp's kernel cache holds no build at all (``wp_NAME_*``): a first
    run compiles them (a build for other code or settings of the same module does not count, so a
    changed kernel is not named: this is the first-run note, not a cache check)."""
    cache = wp.config.kernel_cache_dir
    if not cache or not os.path.isdir(cache):
        return list(modules)
    names = {e.split("_", 1)[1].rsplit("_", 1)[0] for e in os.listdir(cache) if e.startswith("wp_")}
    return [m for m in modules if m.name not in names]


def preload(modules, device=None, workers: int | None = None, note=None):
    """Compile (or load from Warp's kernel cache) the Warp ``modules`` on ``device`` at once, in
    ``workers`` threads (default: one per module, up to the cores): a job that names the modules
    it will launch before its first launch compiles them side by side instead of one after another
    at each first launch (an empty cache's compile then takes about its longest module's time on a
    machine with the cores). Modules already loaded cost a hash check. ``note(text)`` (say, print)
    gets one line where Warp's cache has never built some of them."""
    modules = list(dict.fromkeys(modules))
    if not modules:
        return
    first = never_built(modules) if note is not None else []
    if first:  # one line, the first time: the compile takes tens of seconds on a CPU, then it is cached
        note(f"compiling {len(first)} Warp kernel module(s) for {get(device)} (the first run only: they are cached "
             f"in {wp.config.kernel_cache_dir})")
    n = workers if workers is not None else min(len(modules), os.cpu_count() or 1)
    wp.force_load(device=get(device), modules=modules, max_workers=n)
