"""Reading what runs and sweeps wrote: one place for the files' layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np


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
