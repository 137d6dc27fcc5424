"""PNG figures in the style of the paper's (matplotlib, Agg backend), one module per job that draws
them; every drawing function is re-exported here under its own name (``figures.curve``,
``figures.l1_norms``, ...), module-level so that a painter process receives it by reference.

- ``common``: the Agg backend, shared axes, legend and title helpers, ``save`` (atomic, through
  ``warp_sro.files.save_figure``, and the figure closed);
- ``grid``: sr_of_state, subgoal_panels, curve, curve_panels, visitation (subgoals, evaluate,
  reproduce);
- ``incremental``: l1_norms, final_subgoals;
- ``fetch``: fetch_clusters, fetch_trajectories;
- ``finite``: finite_subgoals (subgoals --gym);
- ``compare``: curve_grid, metric_points, profiles;
- ``study``: study_forest, study_verdict_matrix, study_heatmaps, study_seeds, VERDICT_COLOURS.

Every drawing function takes the output path and returns it as a ``Path``.
"""

from warp_sro.figures.common import save
from warp_sro.figures.compare import curve_grid, metric_points, profiles
from warp_sro.figures.fetch import fetch_clusters, fetch_trajectories
from warp_sro.figures.finite import finite_subgoals
from warp_sro.figures.grid import curve, curve_panels, sr_of_state, subgoal_panels, visitation
from warp_sro.figures.incremental import final_subgoals, l1_norms
from warp_sro.figures.study import VERDICT_COLOURS, study_forest, study_heatmaps, study_seeds, study_verdict_matrix

__all__ = [
    "save",
    "sr_of_state", "subgoal_panels", "curve", "curve_panels", "visitation",
    "l1_norms", "final_subgoals",
    "fetch_clusters", "fetch_trajectories",
    "finite_subgoals",
    "curve_grid", "metric_points", "profiles",
    "study_forest", "study_verdict_matrix", "study_heatmaps", "study_seeds", "VERDICT_COLOURS",
]
