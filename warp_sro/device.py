"""Device selection: ``cpu``, ``cuda`` (the first GPU) or ``cuda:N``, with clear errors."""

from __future__ import annotations

import os

import warp as wp

# Quiet by default: no "Module ... load" lines (set WARP_SRO_VERBOSE=1 to see them).
if not os.environ.get("WARP_SRO_VERBOSE"):
    wp.config.log_level = wp.LOG_WARNING


def get(device=None) -> wp.Device:
    """The Warp device for a name (None: Warp's default device), checking that it exists."""
    if isinstance(device, wp.Device):
        return device
    wp.init()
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
    wp.init()
    return ["cpu"] + [f"cuda:{i}" for i in range(wp.get_cuda_device_count())]
