"""Settings as data: checks that name the field, and configs to and from dicts and files.

Each setting is defined once, as a field of its stage's config dataclass (``SRConfig``,
``KMeansConfig``, ``OptionConfig``, ``SMDPConfig``, ``IncrementalConfig``, the SF/PPO configs);
a job's config composes them (``warp_sro.jobs``). The command line is generated from the job
config by tyro; ``config.json`` is ``to_dict`` of it and ``from_dict`` reads it back exactly.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path

import numpy as np

SEED_MAX = 2**31 - 1  # Warp's per-thread RNG takes a 32-bit signed seed: larger seeds are refused, not cut
INT32_MAX = 2**31 - 1


class ConfigError(ValueError):
    """A setting outside its allowed range: names the field, the value and what is allowed."""

    def __init__(self, field: str, value, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"{field} = {value!r}: {allowed}")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_int(field: str, value, lo: int | None = None, hi: int | None = None, none_ok: bool = False,
              hint: str = ""):
    """An integer in [lo, hi] (None allowed where ``none_ok``: "use the paper's value")."""
    if value is None and none_ok:
        return
    lo_s = "" if lo is None else f" >= {lo}"
    hi_s = "" if hi is None else (f" and <= {hi}" if lo is not None else f" <= {hi}")
    allowed = f"must be an integer{lo_s}{hi_s}" + (" (or None for the paper's value)" if none_ok else "")
    if isinstance(value, bool) or not isinstance(value, int) and not (hasattr(value, "__index__")):
        raise ConfigError(field, value, allowed + hint)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(field, value, allowed + hint)


FLOAT32_MAX = float(np.finfo(np.float32).max)  # 3.4028235e38: the largest finite float32


def check_float(field: str, value, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
                hi_open: bool = False, none_ok: bool = False, hint: str = ""):
    """A finite number in the interval (open or closed at each end), checked in float32, the
    precision of the kernels: |value| <= FLOAT32_MAX (a larger one is inf there), and at an open
    end float32(value) is still inside (a value > 0 that rounds to 0 in float32, or a gamma < 1
    that rounds to 1, is refused)."""
    if value is None and none_ok:
        return
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    lo_s = f"-{FLOAT32_MAX:.8g}" if lo is None else lo
    hi_s = f"{FLOAT32_MAX:.8g}" if hi is None else hi
    allowed = (f"must be a finite number in {left}{lo_s}, {hi_s}{right} in float32, the kernels' precision"
               + (" (or None for the paper's value)" if none_ok else ""))
    if not _is_number(value) or not math.isfinite(value) or abs(value) > FLOAT32_MAX:
        raise ConfigError(field, value, allowed + hint)
    v32 = float(np.float32(value))  # |value| <= FLOAT32_MAX: no overflow
    if lo is not None and (value < lo or (lo_open and (value == lo or v32 <= float(np.float32(lo))))):
        raise ConfigError(field, value, allowed + hint)
    if hi is not None and (value > hi or (hi_open and (value == hi or v32 >= float(np.float32(hi))))):
        raise ConfigError(field, value, allowed + hint)


def check_choice(field: str, value, choices):
    if value not in choices:
        raise ConfigError(field, value, f"choose one of {', '.join(map(str, choices))}")


def check_seed(field: str, value):
    check_int(field, value, 0, SEED_MAX, hint=" (Warp's RNG takes 31-bit seeds)")


# ---------------------------------------------------------------- dicts and files


def to_jsonable(obj):
    """Dataclasses, dicts, sequences, NumPy values and paths as plain JSON types."""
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


def to_dict(cfg) -> dict:
    """A config dataclass as plain JSON types (tuples become lists)."""
    return to_jsonable(cfg)


def _unwrap(tp):
    """Strip Annotated[...] and return (base type, allows None)."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _unwrap(typing.get_args(tp)[0])
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        base, _ = _unwrap(args[0]) if len(args) == 1 else (tp, False)
        return base, type(None) in typing.get_args(tp)
    return tp, False


def from_dict(cls, data: dict, where: str = ""):
    """The config ``cls`` from a dict, strictly: an unknown key is an error naming it (with the
    known ones), nested dataclasses are built recursively, lists become tuples where the field
    is a tuple. Missing keys take the field's default."""
    if not isinstance(data, dict):
        raise ConfigError(where or cls.__name__, data, f"expected a table of {cls.__name__} settings")
    hints = typing.get_type_hints(cls, include_extras=True)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        name = f"{where}.{unknown[0]}" if where else unknown[0]
        raise ConfigError(name, data[unknown[0]], f"unknown setting; {cls.__name__} has: {', '.join(fields)}")
    kwargs = {}
    for key, value in data.items():
        base, optional = _unwrap(hints[key])
        name = f"{where}.{key}" if where else key
        if optional and value == "None":  # TOML has no null: "None" stands for it, as on the command line
            kwargs[key] = None
        elif dataclasses.is_dataclass(base) and isinstance(base, type):
            kwargs[key] = from_dict(base, value, name) if value is not None else None
        elif typing.get_origin(base) is tuple and isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    return cls(**kwargs)


def load_file(path: str | Path, run_config: bool = True) -> dict:
    """A config file as a dict: TOML (.toml), YAML (.yaml/.yml) or JSON (.json). A run's own
    config.json holds the config under "config"; that part is returned."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--config {path}: no such file")
    text = path.read_text()
    suffix = path.suffix.lower()
    try:
        if suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        elif suffix in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text) or {}
        elif suffix == ".json":
            data = json.loads(text)
        else:
            raise ValueError(f"--config {path}: write a .toml, .yaml/.yml or .json file")
    except (ValueError, ImportError) as err:  # tomllib/json/yaml decode errors are ValueErrors or YAMLError
        raise ValueError(f"--config {path}: cannot read it: {err}") from None
    except Exception as err:  # yaml.YAMLError
        raise ValueError(f"--config {path}: cannot read it: {err}") from None
    if run_config and isinstance(data, dict) and "config" in data and "job" in data and "versions" in data:
        data = data["config"]
    return data


def flatten(d: dict, prefix: str = "") -> dict:
    """{"sr": {"gamma": 0.9}} -> {"sr.gamma": 0.9}."""
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def differences(a, b) -> list[tuple[str, object, object]]:
    """Fields where two configs (dataclasses or dicts) differ: [(field, a value, b value)]."""
    fa = flatten(to_dict(a) if not isinstance(a, dict) else a)
    fb = flatten(to_dict(b) if not isinstance(b, dict) else b)
    return [(k, fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]


def with_overrides(cfg, overrides: dict):
    """A copy of ``cfg`` with dotted-name overrides ({"sr.gamma": 0.9}); unknown names are errors."""
    d = to_dict(cfg)
    for name, value in overrides.items():
        node = d
        parts = name.split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                raise ConfigError(name, value, f"unknown setting of {type(cfg).__name__}")
            node = node[p]
        if parts[-1] not in node:
            raise ConfigError(name, value, f"unknown setting of {type(cfg).__name__}")
        node[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return from_dict(type(cfg), d)
