"""Covering options (Jinnai, Park, Abel & Konidaris, ICML 2019): options that connect the two ends
of the state graph's Fiedler vector, added iteratively.

The Fiedler vector f is the eigenvector of the graph Laplacian L = D - W with the second-smallest
eigenvalue (the algebraic connectivity lambda_2). Its two extremes are the states farthest apart in
the graph's slowest-mixing direction; an option between them raises lambda_2 the most (to first
order), which bounds the cover time. After each round the two extremes are joined by an edge
(the option, as the paper adds it to the graph) and the Fiedler vector of the new graph gives the
next pair. Here each round's f gives two potentials, f and -f (the pseudo-reward f[s'] - f[s]
heads for argmax f, and -f for argmin f), so k options are ceil(k / 2) rounds, like Eigen-options'
e, -e."""

from __future__ import annotations

import numpy as np

from warp_sro.tabular.eigen import adjacency
from warp_sro.tabular.gridworld import GridWorld


def fiedler(W: np.ndarray) -> np.ndarray:
    """The Fiedler vector (nstate,) of the graph with adjacency W: the eigenvector of L = D - W with
    the second-smallest eigenvalue, of unit norm and with its largest entry positive (a fixed sign,
    so that the same graph gives the same vector)."""
    L = np.diag(W.sum(axis=1)) - W
    _, vecs = np.linalg.eigh(L)
    f = vecs[:, 1]
    return f if f[np.argmax(np.abs(f))] > 0 else -f


def covering_rounds(world: GridWorld, rounds: int) -> tuple[np.ndarray, np.ndarray]:
    """``rounds`` rounds of covering options: (Fiedler vectors (rounds, nstate), the joined extremes
    (rounds, 2): argmin f, argmax f), each round on the graph with the earlier rounds' edges added."""
    if rounds < 1:
        raise ValueError(f"covering options need at least one round, got {rounds}")
    if world.nstate < 2:
        raise ValueError("covering options need a map with at least two free cells")
    W = adjacency(world)
    vecs, ends = [], []
    for _ in range(rounds):
        f = fiedler(W)
        a, b = int(np.argmin(f)), int(np.argmax(f))
        vecs.append(f)
        ends.append((a, b))
        W[a, b] = W[b, a] = 1.0  # the option joins the two ends: the next round's graph
    return np.array(vecs), np.array(ends, dtype=np.int32)


def covering_potentials(world: GridWorld, nopt: int) -> np.ndarray:
    """Potentials (nopt, nstate) of ``nopt`` covering options: f_1, -f_1, f_2, -f_2, ..."""
    if nopt < 1:
        raise ValueError(f"the number of covering options must be >= 1, got {nopt}")
    vecs, _ = covering_rounds(world, -(-nopt // 2))
    both = np.stack([vecs, -vecs], axis=1).reshape(-1, world.nstate)
    return both[:nopt].astype(np.float32)
