"""Betweenness sub-goals (Şimşek & Barto, NeurIPS 2008): the states of highest betweenness
centrality on the state graph, the bottlenecks that many shortest paths pass through.

The betweenness of v is C_B(v) = sum over ordered pairs s != v != t of sigma_st(v) / sigma_st, where
sigma_st counts the shortest paths from s to t and sigma_st(v) those through v. It is computed by
Brandes' accumulation (2001) for every source at once, as dense matrix products over the breadth-
first levels: sigma[s, w] = sum of sigma[s, v] over the neighbours v of w one level nearer s, and
the dependency delta[s, v] = sum over the neighbours w one level farther of
sigma[s, v] / sigma[s, w] * (1 + delta[s, w]); C_B(v) = sum_s delta[s, v]."""

from __future__ import annotations

import numpy as np

from warp_sro.tabular.eigen import adjacency
from warp_sro.tabular.gridworld import GridWorld


def betweenness(W: np.ndarray) -> np.ndarray:
    """C_B (nstate,) of the graph with 0/1 adjacency W (nstate, nstate; W[v, w] = 1: an edge v -> w),
    over ordered pairs (an undirected graph counts each pair twice)."""
    n = W.shape[0]
    A = (np.asarray(W) > 0).astype(np.float64)
    np.fill_diagonal(A, 0.0)
    level = np.full((n, n), -1, dtype=np.int64)  # level[s, v]: the distance from s (-1: not reached)
    sigma = np.zeros((n, n))
    np.fill_diagonal(level, 0)
    np.fill_diagonal(sigma, 1.0)
    frontier = np.eye(n, dtype=bool)
    depth = 0
    while frontier.any():
        paths = (sigma * frontier) @ A  # paths into each state from the current level
        new = (paths > 0) & (level < 0)
        depth += 1
        level[new] = depth
        sigma[new] = paths[new]
        frontier = new
    delta = np.zeros((n, n))
    for d in range(depth - 1, 0, -1):  # from the farthest level back to the sources' neighbours
        farther = level == d + 1
        coef = np.where(farther, (1.0 + delta) / np.where(farther, sigma, 1.0), 0.0)
        at = level == d
        delta[at] += (sigma * (coef @ A.T))[at]
    return delta.sum(axis=0)


def betweenness_subgoals(world: GridWorld, k: int) -> np.ndarray:
    """``k`` sub-goals of highest betweenness on the map's state graph, (k,) int32: states taken in
    order of C_B (ties: the lower state index first), passing over a state next to one already
    taken, so that one bottleneck gives one sub-goal (Şimşek & Barto take the local maxima); where
    fewer than k remain so, the passed-over states follow in the same order."""
    if not 1 <= k <= world.nstate:
        raise ValueError(f"betweenness sub-goals need 1 <= k <= nstate = {world.nstate}, got {k}")
    W = adjacency(world)
    order = np.lexsort((np.arange(world.nstate), -betweenness(W)))
    taken, passed = [], []
    for s in order:
        (passed if any(W[s, t] for t in taken) else taken).append(int(s))
        if len(taken) == k:
            break
    return np.array((taken + passed)[:k], dtype=np.int32)
