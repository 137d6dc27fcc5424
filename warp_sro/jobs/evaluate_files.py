"""The result files of an evaluate run (a reproduce run's grid) that are written from its arrays:
curves.csv, returns.npz and (``--save-learners``) learners.npz.

returns.npz (read by ``warp_sro.runs.results.read_returns``): every learner's greedy return at every
evaluation, ``returns`` float32 (evals, methods, seeds, pairs), with ``methods`` (the method names),
``steps`` (int64 (evals,): the training step after which each evaluation ran), ``seeds`` (int64: the
seed indices, as curves.csv's seed column) and ``starts``, ``goals`` (int32 (seeds, pairs): the
pairs' state indices). curves.csv's return is its mean over pairs. The evaluations before a
checkpoint are in the checkpoint (the evaluator's ``returns``), and shards' returns are joined in
learner order, so a resumed or sharded run writes the bytes of one uninterrupted process
(``files.save_arrays``: no time stamps in the file).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from warp_sro.runs import files
from warp_sro.tabular.evaluate import EvaluateConfig, Learners, boundaries

RETURNS = "returns.npz"
LEARNERS = "learners.npz"  # --save-learners


def write_returns(path: Path, c: EvaluateConfig, returns: np.ndarray, starts: np.ndarray, goals: np.ndarray) -> Path:
    """returns.npz (see the module's docstring) from the learners' returns (evals, learners) and the
    (starts, goals) they ran on ((seeds, pairs) each: the evaluator's, not drawn again here)."""
    per = Learners.of(c).split(np.asarray(returns, dtype=np.float32))  # (evals, methods, seeds, pairs)
    return files.save_arrays(path, returns=per, methods=np.array(c.methods), steps=boundaries(c),
                             seeds=np.arange(c.seeds, dtype=np.int64), starts=starts, goals=goals)


def save_learners(path: Path, c: EvaluateConfig, q: np.ndarray, starts: np.ndarray, goals: np.ndarray) -> Path:
    """learners.npz: every learner's final Q table, ``q`` float32 (methods, seeds, pairs, nstate,
    5 + K) in ``Learners``' order (Q over the 5 actions, then the K options; a method without
    options has one unused column), with ``methods``, ``starts`` and ``goals`` (seeds, pairs)."""
    layout = Learners.of(c)
    return files.save_arrays(path, q=np.ascontiguousarray(q.reshape(*layout.shape, *q.shape[1:]), dtype=np.float32),
                             methods=np.array(c.methods), starts=starts, goals=goals)


def as_written(curves: np.ndarray) -> np.ndarray:
    """The returns as curves.csv holds them (6 decimals), so that a figure drawn now and one redrawn
    from the file are the same."""
    return np.vectorize(lambda v: float(f"{v:.6f}"))(curves)


def curves_csv(c: EvaluateConfig, curves: np.ndarray, evals_done: int) -> str:
    """curves.csv: a row per (method, seed, evaluation) with its mean return over pairs."""
    bounds = boundaries(c)
    buf = io.StringIO()
    w = csv.writer(buf)  # csv's default "\r\n" line ends
    w.writerow(["method", "seed", "eval", "step", "return"])
    for j, m in enumerate(c.methods):
        for s in range(c.seeds):
            for i in range(evals_done):
                w.writerow([m, s, i, int(bounds[i]), f"{curves[j, s, i]:.6f}"])
    return buf.getvalue()
