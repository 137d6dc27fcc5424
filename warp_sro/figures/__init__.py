"""PNG figures in the style of the paper's (matplotlib, Agg backend), one module per job that draws
them; every drawing function is re-exported here under its own name (``figures.curve``,
``figures.l1_norms``, ...), module-level so that a painter process receives it by reference.

- ``common``: the Agg backend, shared axes, legend and title helpers, ``save`` (atomic, through
  ``warp_sro.runs.files.save_figure``, and the figure closed);
- ``grid``: sr_of_state, subgoal_panels, curve, curve_panels, visitation (subgoals, evaluate,
  reproduce);
- ``incremental``: l1_norms, final_subgoals;
- ``fetch``: fetch_clusters, fetch_trajectories;
- ``finite``: finite_subgoals (subgoals --gym);
- ``compare``: curve_grid, metric_points, profiles;
- ``study``: study_forest, study_verdict_matrix, study_heatmaps, study_seeds, VERDICT_COLOURS.

Every drawing function takes the output path and returns it as a ``Path``.
"""

import importlib

# Each drawing function's module, imported on first use (PEP 562): a job that draws in a painter
# process does not import matplotlib in its own (about 0.5 s of every start).
_MODULE = {
    "save": "common",
    "curve_grid": "compare", "metric_points": "compare", "profiles": "compare",
    "fetch_clusters": "fetch", "fetch_trajectories": "fetch",
    "finite_subgoals": "finite",
    "curve": "grid", "curve_panels": "grid", "sr_of_state": "grid", "subgoal_panels": "grid", "visitation": "grid",
    "final_subgoals": "incremental", "l1_norms": "incremental",
    "VERDICT_COLOURS": "study", "study_forest": "study", "study_heatmaps": "study", "study_seeds": "study",
    "study_verdict_matrix": "study",
}


def __getattr__(name: str):
    if name not in _MODULE:
        raise AttributeError(f"module 'warp_sro.figures' has no attribute {name!r}")
    return getattr(importlib.import_module(f"warp_sro.figures.{_MODULE[name]}"), name)


__all__ = [
    "save",
    "sr_of_state", "subgoal_panels", "curve", "curve_panels", "visitation",
    "l1_norms", "final_subgoals",
    "fetch_clusters", "fetch_trajectories",
    "finite_subgoals",
    "curve_grid", "metric_points", "profiles",
    "study_forest", "study_verdict_matrix", "study_heatmaps", "study_seeds", "VERDICT_COLOURS",
]
