"""Eigen-options baseline (Machado et al. 2017): eigenvectors of the state graph's Laplacian,
smallest eigenvalues first with the constant one skipped; each eigenvector e gives the potential
of the pseudo-reward e[s'] - e[s], and both signs make two options."""

from __future__ import annotations

import numpy as np

from warp_sro.tabular.gridworld import GridWorld


def adjacency(world: GridWorld) -> np.ndarray:
    """Symmetric 0/1 adjacency W (nstate, nstate) of the grid graph (self-loops excluded)."""
    n = world.nstate
    W = np.zeros((n, n))
    src = np.repeat(np.arange(n), world.next_state.shape[1])
    dst = world.next_state.ravel()
    keep = src != dst
    W[src[keep], dst[keep]] = 1.0
    return np.maximum(W, W.T)


def laplacian(world: GridWorld) -> np.ndarray:
    """The normalised Laplacian L = D^-1/2 (D - W) D^-1/2 (Machado et al. 2017); a state with no
    neighbour (an env's state never left) has D^-1/2 = 0 there."""
    W = adjacency(world)
    d = W.sum(axis=1)
    dinv = np.where(d > 0, 1.0 / np.sqrt(np.where(d > 0, d, 1.0)), 0.0)
    return np.eye(world.nstate) - dinv[:, None] * W * dinv[None, :]


def eigenvectors(world: GridWorld, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` eigenvectors of L with the smallest eigenvalues after the first (constant)
    one: (eigenvalues (count,), vectors (count, nstate)), each vector of unit norm."""
    if count < 1 or count > world.nstate - 1:
        raise ValueError(f"eigen-options need 1 <= eigenvectors <= nstate - 1 = {world.nstate - 1}, got {count}")
    vals, vecs = np.linalg.eigh(laplacian(world))
    return vals[1 : count + 1], vecs[:, 1 : count + 1].T


def eigen_potentials(world: GridWorld, nopt: int) -> np.ndarray:
    """Potentials (nopt, nstate) of ``nopt`` eigen-options: e_1, -e_1, e_2, -e_2, ..."""
    if nopt < 1:
        raise ValueError(f"the number of eigen-options must be >= 1, got {nopt}")
    _, vecs = eigenvectors(world, -(-nopt // 2))
    both = np.stack([vecs, -vecs], axis=1).reshape(-1, world.nstate)
    return both[:nopt].astype(np.float32)
