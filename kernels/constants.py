"""Constants shared by the kernels and the host code: defined here once.

The host reads them as plain ints (``int(NUM_ACTIONS)``); ``warp_sro.tabular.gridworld.NUM_ACTIONS`` and
``warp_sro.tabular.smdp.SCHEMES`` are built from these."""

import warp as wp

# Actions (paper Section 4.1): no-op, left, right, up, down.
NUM_ACTIONS = wp.constant(5)

# Exploration schemes of the SMDP learner (paper Section 4.4): options : actions = 1 : 1, 1 : e,
# 1 : e * size(cluster of the last option) / mean size.
SCHEME_UNIFORM = wp.constant(0)
SCHEME_NU = wp.constant(1)
SCHEME_AE = wp.constant(2)
