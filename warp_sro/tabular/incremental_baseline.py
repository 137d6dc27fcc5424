"""Incremental SR-options against plain SR-options: both at an equal step budget (option learning
included), and plain SR-options given only the incremental run's exploration steps; per method,
the states reached, the sub-goals' spread and distance, and whether the final options reach their
sub-goals, as mean and s.d. over seeds."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from warp_sro.analysis.stats import mean_sd
from warp_sro.base import stop as _stop
from warp_sro.tabular.gridworld import GridWorld
from warp_sro.tabular.incremental import (
    IncrementalConfig,
    Result,
    incremental_sr_options,
    options_reach_subgoals,
    plain_sr_options,
    subgoal_spread,
)
from warp_sro.tabular.kmeans import KMeansConfig
from warp_sro.tabular.options import OptionConfig


@dataclasses.dataclass
class Comparison:
    """Incremental SR-options and plain SR-options at an equal step budget (option learning
    included: ``plain``), and plain SR-options given only the incremental run's exploration steps
    (``plain_explore``, the accounting that leaves option learning out)."""

    incremental: Result
    plain: Result
    plain_explore: Result
    seconds: dict


def compare(world: GridWorld, config: IncrementalConfig | None = None, nworld: int = 5, seed: int = 0, device=None,
            start: int | None = None, kmeans_config: KMeansConfig | None = None,
            option_config: OptionConfig | None = None, on_iteration=None, stop: _stop.Stop = None) -> Comparison:
    """Algorithm 1 and the plain SR-options baselines, ``nworld`` seeds at once; ``stop`` as in
    ``incremental_sr_options``."""
    config = config or IncrementalConfig()
    seconds = {}
    t = time.perf_counter()
    inc = incremental_sr_options(world, config, nworld, seed, device, start, kmeans_config, option_config,
                                 on_iteration=on_iteration, stop=stop)
    seconds["incremental"] = time.perf_counter() - t
    t = time.perf_counter()
    # Same budget: the incremental run's exploration and per-iteration option learning, as
    # random-walk episodes; both methods then learn their k final options alike.
    plain = plain_sr_options(world, inc.steps, config, nworld, seed, device, start, kmeans_config, option_config,
                             stop=stop)
    seconds["plain"] = time.perf_counter() - t
    t = time.perf_counter()
    plain_explore = plain_sr_options(world, config.iterations * config.exploration_steps, config, nworld, seed,
                                     device, start, kmeans_config, option_config, learn_final=False, stop=stop)
    seconds["plain_explore"] = time.perf_counter() - t
    return Comparison(inc, plain, plain_explore, seconds)


def method_summary(world, r: Result, dist: np.ndarray, start: int, goal: int, threshold: float) -> dict:
    reached = r.l1 > threshold
    far = np.array([dist[start][m].max() if m.any() else 0 for m in reached])
    out = {
        "states_reached": mean_sd(reached.sum(axis=1)),
        "states_visited": mean_sd((r.l1 > 0).sum(axis=1)),
        "subgoal_spread": mean_sd(subgoal_spread(world, r.subgoals.states, dist)),
        "subgoal_distance_from_start": mean_sd(dist[start][r.subgoals.states].mean(axis=1)),
        "farthest_reached_from_start": mean_sd(far),
        "goal_reached": reached[:, goal].tolist(),
        "subgoals": [world.cells[g].tolist() for g in r.subgoals.states],
        "sr_steps": int(r.steps),
        "final_option_steps": int(r.final_option_steps),
        "total_steps": int(r.total_steps),
    }
    if r.options is not None:
        out["final_options_reach_subgoal_from_start"] = mean_sd(
            options_reach_subgoals(world, r.options, r.subgoals.states, start))
    return out
