"""Random sub-goals: k distinct states drawn uniformly, new for each seed; the sanity baseline
every option-discovery method is measured against (the same k, the same option learning)."""

from __future__ import annotations

import numpy as np

from warp_sro.tabular.gridworld import GridWorld


def random_subgoals(world: GridWorld, k: int, nworld: int, seed: int) -> np.ndarray:
    """(nworld, k) int32: for each world (seed index w) k distinct states, drawn with
    ``default_rng([seed, w, 11])``."""
    if not 1 <= k <= world.nstate:
        raise ValueError(f"random sub-goals need 1 <= k <= nstate = {world.nstate}, got {k}")
    return np.array([np.random.default_rng([seed, w, 11]).choice(world.nstate, k, replace=False)
                     for w in range(nworld)], dtype=np.int32)
