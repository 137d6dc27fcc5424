"""Run folders: config.json, results, and the rule that finished results are not overwritten
without ``--force``."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np


def prepare(out: str | Path, force: bool, resume: bool = False, marker: str = "config.json") -> Path:
    """Create the run folder; refuse one that already holds a run unless force or resume."""
    out = Path(out)
    if out.exists() and (out / marker).exists() and not (force or resume):
        raise FileExistsError(
            f"{out} already holds a run ({marker} exists); pass --force to overwrite it, "
            "--resume to continue it (where the command supports it), or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    return out


def to_jsonable(obj):
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {k: to_jsonable(v) for k, v in dataclasses.asdict(obj).items()}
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


def write_json(path: str | Path, obj) -> Path:
    """Write JSON atomically (a temporary file renamed into place), so an interrupted run never
    leaves a half-written file."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(to_jsonable(obj), indent=2) + "\n")
    os.replace(tmp, path)
    return path


def save_npz(path: str | Path, **arrays) -> Path:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    return path


def save_npy(path: str | Path, array) -> Path:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npy")
    np.save(tmp, array)
    os.replace(tmp, path)
    return path


def command_line() -> str:
    return " ".join(["warp-sro"] + sys.argv[1:])
