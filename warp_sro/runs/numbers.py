"""The numbers of a run's summary as ``warp-sro compare`` reads them: a job's ``Rule`` (its
``Job.compare``) turns a summary into [(item key, label, {number: per-seed values})], an item per
method (evaluate), per pipeline (incremental), or one ("", "") for the run; ``EVERY`` takes every
numeric leaf."""

from __future__ import annotations

import dataclasses
import math
from typing import Callable


def per_seed(x) -> list[float]:
    """Per-seed values of a summary entry: {"per_seed": [...]} or a list of numbers (or booleans):
    those; {"mean": m} or a number: [m]."""
    if isinstance(x, dict):
        if isinstance(x.get("per_seed"), list):
            return [float(v) for v in x["per_seed"]]
        return [float(x["mean"])] if isinstance(x.get("mean"), (int, float)) else []
    if isinstance(x, bool) or isinstance(x, (int, float)):
        return [float(x)]
    if isinstance(x, list) and x and all(isinstance(v, (bool, int, float)) for v in x):
        return [float(v) for v in x]
    return []


def leaves(d, prefix: str = ""):
    """Every numeric leaf of a summary (a {"per_seed": [...]} entry counts as one, per seed)."""
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            if isinstance(v.get("per_seed"), list):
                yield name, per_seed(v)
            else:
                yield from leaves(v, name + ".")
        elif isinstance(v, bool) or isinstance(v, (int, float)):
            if not (isinstance(v, float) and not math.isfinite(v)):
                yield name, [float(v)]


def every_number(s: dict):
    """Every numeric leaf, an item of its own."""
    for name, values in leaves(s):
        yield name, name, {"value": values}


@dataclasses.dataclass(frozen=True)
class Rule:
    """What compare reports of a job: the items (rows within a group), their numbers, and how."""

    items: Callable[[dict], object]  # summary -> [(item key, label, {metric: per-seed values})]
    metrics: dict  # metric -> column title
    item_title: str = "method"  # "" : one row per group (no item column)
    per_seed: bool = True  # the values are per seed (a count of seeds beside the runs)
    note: str = ""
    curves: bool = False  # the runs have curves.csv: compare.png draws the return curves


EVERY = Rule(every_number, {"value": "value"}, item_title="number", note="Every numeric leaf of summary.json.")
