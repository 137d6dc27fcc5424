"""The peers of Successor Options (warp_sro.tabular.covering, betweenness, random_subgoals) against
NumPy references: the path graph's closed-form Fiedler vector, betweenness by its definition over
breadth-first path counts, and random sub-goals' draws; then a peer through discovery."""

import itertools
from collections import deque

import numpy as np
import pytest

from warp_sro.tabular import discovery, eigen, gridworld
from warp_sro.tabular.betweenness import betweenness, betweenness_subgoals
from warp_sro.tabular.covering import covering_potentials, covering_rounds, fiedler
from warp_sro.tabular.random_subgoals import random_subgoals


def test_the_fiedler_vector_of_a_path_is_its_closed_form():
    # A path of n states: L = D - W has lambda_2 = 2 - 2 cos(pi / n), eigenvector cos(pi (2i + 1) / 2n).
    w = gridworld.load("open-1x8")
    n = w.nstate
    order = np.argsort(w.cells[:, 1])  # states along the corridor
    ref = np.cos(np.pi * (2 * np.arange(n) + 1) / (2 * n))
    ref /= np.linalg.norm(ref)
    f = fiedler(eigen.adjacency(w))
    assert abs(abs(f[order] @ ref) - 1) < 1e-10
    W = eigen.adjacency(w)
    L = np.diag(W.sum(1)) - W
    np.testing.assert_allclose(L @ f, (2 - 2 * np.cos(np.pi / n)) * f, atol=1e-10)
    vecs, ends = covering_rounds(w, 1)
    assert sorted(w.cells[ends[0], 1].tolist()) == sorted(w.cells[order[[0, -1]], 1].tolist())  # the two ends


def test_covering_rounds_join_the_extremes_and_raise_the_connectivity():
    w = gridworld.load("grid-1")
    vecs, ends = covering_rounds(w, 3)
    W = eigen.adjacency(w)
    lam = []
    for f, (a, b) in zip(vecs, ends):
        L = np.diag(W.sum(1)) - W
        vals = np.linalg.eigvalsh(L)
        np.testing.assert_allclose(L @ f, vals[1] * f, atol=1e-8)  # the Fiedler vector of this round's graph
        assert (a, b) == (np.argmin(f), np.argmax(f))
        lam.append(vals[1])
        W[a, b] = W[b, a] = 1.0
    assert lam[0] < lam[1] <= lam[2] + 1e-12  # each joined pair raises (or keeps) lambda_2
    pot = covering_potentials(w, 5)
    assert pot.shape == (5, w.nstate) and pot.dtype == np.float32
    np.testing.assert_allclose(pot[1], -pot[0]) and np.testing.assert_allclose(pot[4], vecs[2], atol=1e-6)


def _betweenness_by_definition(W):
    """C_B(v) = sum over ordered s != v != t of sigma_sv sigma_vt / sigma_st where d(s,v) + d(v,t) =
    d(s,t), the path counts sigma from a breadth-first search per source."""
    n = len(W)

    def bfs(s):
        d, sigma, q = {s: 0}, {s: 1}, deque([s])
        while q:
            v = q.popleft()
            for u in np.nonzero(W[v])[0]:
                if u not in d:
                    d[u], sigma[u] = d[v] + 1, 0
                    q.append(u)
                if d[u] == d[v] + 1:
                    sigma[u] += sigma[v]
        return d, sigma

    R = [bfs(s) for s in range(n)]
    c = np.zeros(n)
    for s, t in itertools.permutations(range(n), 2):
        ds, ss = R[s]
        if t not in ds:
            continue
        for v in set(ds) - {s, t}:
            dv, sv = R[v]
            if t in dv and ds[v] + dv[t] == ds[t]:
                c[v] += ss[v] * sv[t] / ss[t]
    return c


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_betweenness_equals_its_definition(seed):
    rng = np.random.default_rng(seed)
    W = (rng.random((12, 12)) < 0.25).astype(float)
    W = np.maximum(W, W.T)
    np.fill_diagonal(W, 0)
    np.testing.assert_allclose(betweenness(W), _betweenness_by_definition(W), rtol=1e-12, atol=1e-12)


def test_betweenness_sub_goals_sit_at_the_doorway():
    w = gridworld.load("grid-1")  # two rooms joined by one doorway
    W = eigen.adjacency(w)
    np.testing.assert_allclose(betweenness(W), _betweenness_by_definition(W), rtol=1e-10)
    door = [s for s in range(w.nstate) if W[s].sum() == 2 and len(set(w.cells[np.nonzero(W[s])[0], 1])) == 1
            and w.cells[s, 0] not in (w.cells[:, 0].min(), w.cells[:, 0].max())]
    g = betweenness_subgoals(w, 2)
    assert all(any(W[s, d] or s == d for d in door) for s in g)  # at the doorway or next to it
    assert not W[g[0], g[1]]  # one bottleneck, one sub-goal: no two taken side by side


def test_random_sub_goals_are_distinct_reproducible_and_new_per_seed():
    w = gridworld.load("grid-2")
    a = random_subgoals(w, 6, 3, seed=4)
    assert a.shape == (3, 6) and a.dtype == np.int32 and a.min() >= 0 and a.max() < w.nstate
    assert all(len(set(row)) == 6 for row in a)
    np.testing.assert_array_equal(a, random_subgoals(w, 6, 3, seed=4))
    ref = [np.random.default_rng([4, i, 11]).choice(w.nstate, 6, replace=False) for i in range(3)]
    np.testing.assert_array_equal(a, ref)
    assert not np.array_equal(a[0], a[1])


def test_a_peer_that_gives_the_wrong_shape_is_refused_naming_it():
    bad = discovery.Peer("toy", "a test", subgoals=lambda world, k, nworld, seed: np.zeros(k, np.int32))
    with pytest.raises(ValueError, match=r"'toy' gave sub-goals of shape \(2,\); it must give \(1, 2\)"):
        bad.find(gridworld.load("grid-1"), 2, 1, 0)
    with pytest.raises(ValueError, match="name exactly one"):
        discovery.Peer("both", "a test")


def test_sub_goal_peers_get_the_sr_options_potential_and_all_are_measured():
    w = gridworld.load("grid-1")
    small = dict(sr_config=discovery.SRConfig(updates=20_000), option_config=discovery.OptionConfig(steps=20_000))
    found = discovery.discover(w, 3, **small, nworld=2, seed=1, device="cpu",
                               peers=("eigen", "covering", "betweenness", "random"))
    assert list(found.peers) == ["eigen", "covering", "betweenness", "random"]
    assert set(found.quality) == {"sr", "eigen", "covering", "betweenness", "random"}
    np.testing.assert_array_equal(found.peer_subgoals["random"], random_subgoals(w, 3, 2, 1))
    psi = np.take_along_axis(found.sr, found.peer_subgoals["random"][:, :, None], axis=1)
    np.testing.assert_allclose(found.peers["random"].potential, psi, atol=1e-6)  # psi_g, as SR-options
    np.testing.assert_allclose(found.peers["covering"].potential[0], covering_potentials(w, 3), atol=1e-6)
    with pytest.raises(ValueError, match="unknown"):
        discovery.discover(w, 3, **small, device="cpu", peers=("nope",))
