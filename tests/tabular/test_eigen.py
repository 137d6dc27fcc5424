"""Eigen-options' potentials: the eigenvectors of the normalised graph Laplacian."""

import numpy as np

from warp_sro.tabular import eigen, gridworld


def test_eigenvectors_match_eigh_on_the_laplacian():
    w = gridworld.load("grid-1")
    # The normalised Laplacian built independently from the map's 4-neighbourhood.
    n = w.nstate
    W = np.zeros((n, n))
    for i, (r, c) in enumerate(w.cells):
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            j = w.state_index[r + dr, c + dc]
            if j >= 0:
                W[i, j] = 1
    d = W.sum(1)
    L = np.eye(n) - W / np.sqrt(np.outer(d, d))
    np.testing.assert_allclose(eigen.laplacian(w), L, atol=1e-12)
    vals, vecs = np.linalg.eigh(L)
    got_vals, got_vecs = eigen.eigenvectors(w, 3)
    np.testing.assert_allclose(got_vals, vals[1:4], atol=1e-10)
    for lam, v, ref in zip(got_vals, got_vecs, vecs[:, 1:4].T):
        assert abs(abs(v @ ref) - 1) < 1e-8  # same eigenvector up to sign
        np.testing.assert_allclose(L @ v, lam * v, atol=1e-8)  # L v = lambda v
    assert vals[0] < 1e-10  # the skipped one: eigenvalue 0, eigenvector D^1/2 1
    pot = eigen.eigen_potentials(w, 4)
    np.testing.assert_allclose(pot[1], -pot[0], atol=1e-7)
    np.testing.assert_allclose(pot[2], got_vecs[1], atol=1e-6)
