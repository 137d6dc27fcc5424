"""The numbers of a run's summary: each job's headline numbers, summary -> [(item key, label, {number:
per-seed values})], an item per method (evaluate), per pipeline (incremental), or one ("", "") for
the run; read by compare."""

from __future__ import annotations

import math

from warp_sro.base.names import LABELS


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


def evaluate_numbers(s: dict):
    """Per method: AUC, first and last return."""
    for m, r in (s.get("methods") or {}).items():
        yield m, r.get("label", LABELS.get(m, m)), {k: per_seed(r.get(k)) for k in ("auc", "first", "last")}


def incremental_numbers(s: dict):
    """Per pipeline (and their paired difference): states reached, sub-goal spread, farthest reached,
    goal reached."""
    eb, ee = s.get("equal_budget") or {}, s.get("equal_exploration_steps") or {}
    for key, label, ms in (("incremental", "Incremental SR-options", eb.get("incremental")),
                           ("plain", "SR-options (equal budget)", eb.get("plain")),
                           ("plain_exploration_only", "SR-options (exploration steps only)", ee.get("plain")),
                           ("incremental_minus_plain", "incremental - plain (paired)",
                            eb.get("incremental_minus_plain"))):
        if ms:
            yield key, label, {k: per_seed(ms.get(k)) for k in
                               ("states_reached", "subgoal_spread", "farthest_reached_from_start", "goal_reached")}


def subgoals_numbers(s: dict):
    """The SR error, the k-means inertia, whether the options terminate from every state."""
    yield "", "", {"sr_error": per_seed(s.get("sr_error")), "inertia": per_seed(s.get("inertia")),
                   "terminates": per_seed(s.get("options_terminate_from_every_state"))}


def fetch_numbers(s: dict):
    """The shares of roll-outs and of options ending in their own cluster (of the k options)."""
    k = len(s.get("options") or []) or float("nan")

    def share(key):
        v = s.get(key)
        return [float(v) / k] if isinstance(v, (int, float)) and k == k else []

    yield "", "", {"rollouts_own_cluster_psi": per_seed(s.get("confusion_diagonal_fraction")),
                   "rollouts_nearest_own_centre_ee": per_seed(s.get("confusion_ee_diagonal_fraction")),
                   "options_own_cluster_psi": share("options_mostly_in_own_cluster_psi"),
                   "reward_peak_own_centre": share("options_whose_reward_peaks_nearest_own_centre")}


def every_number(s: dict):
    """Every numeric leaf, an item of its own."""
    for name, values in leaves(s):
        yield name, name, {"value": values}
