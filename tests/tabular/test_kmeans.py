import numpy as np
import pytest
import warp as wp
from conftest import poison
from reference import subgoals as sref
from reference import tabular as ref

from warp_sro.kernels import kmeans as kk
from warp_sro.tabular import gridworld, kmeans, sr


def _arr(a, d, dtype=float):
    return wp.array(np.ascontiguousarray(a), dtype=dtype, device=d)


def test_accumulate_and_finalize_kernels(device, rng):
    x = rng.normal(size=(2, 50, 5)).astype(np.float32)
    labels = rng.integers(0, 3, size=(4, 50)).astype(np.int32)
    labels[0, :] = np.where(labels[0] == 2, 0, labels[0])  # cluster 2 of batch 0 is empty: keeps its centre
    centres0 = rng.normal(size=(4, 3, 5)).astype(np.float32)
    sums = wp.zeros((4, 3, 5), dtype=float, device=device)
    counts = wp.zeros((4, 3), dtype=float, device=device)
    wp.launch(kk._kmeans_accumulate, dim=(4, 5), inputs=[_arr(x, device), _arr(labels, device, wp.int32), 2],
              outputs=[sums, counts], device=device)
    centres = _arr(centres0, device)
    wp.launch(kk._kmeans_finalize, dim=(4, 3, 5), inputs=[sums, counts], outputs=[centres], device=device)
    np.testing.assert_allclose(centres.numpy(), ref.kmeans_update(x, labels, centres0, 2), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(counts.numpy(), np.stack([np.bincount(l, minlength=3) for l in labels]))


def test_seeding_kernels(device, rng):
    x = rng.random(size=(1, 30, 4)).astype(np.float32)
    nb = 3
    seeds = ref.init_rng(11, nb)
    min_dist = rng.random((nb, 30)).astype(np.float32)
    for c in (0, 2):
        r = _arr(seeds.astype(np.uint32), device, wp.uint32)
        centres = poison(wp.empty((nb, 3, 4), dtype=float, device=device))
        chosen = poison(wp.empty((nb, 3), dtype=wp.int32, device=device))
        wp.launch(kk._kmeanspp_pick, dim=nb, inputs=[_arr(x, device), _arr(min_dist, device), nb, c],
                  outputs=[r, centres, chosen], device=device)
        want, want_rng = ref.kmeanspp_pick(x, min_dist, nb, c, seeds)
        np.testing.assert_array_equal(chosen.numpy()[:, c], want)
        np.testing.assert_array_equal(centres.numpy()[:, c], x[0, want])
        np.testing.assert_array_equal(r.numpy(), want_rng)
    # D^2 update: the minimum over the chosen centres.
    centres_np = rng.random((nb, 3, 4)).astype(np.float32)
    md = poison(wp.empty((nb, 30), dtype=float, device=device))
    for c in range(3):
        wp.launch(kk._kmeanspp_min_dist, dim=(nb, 30), inputs=[_arr(x, device), _arr(centres_np, device), nb, c],
                  outputs=[md], device=device)
    want = ((x[0][None, :, None, :] - centres_np[:, None]) ** 2).sum(-1).min(-1)
    np.testing.assert_allclose(md.numpy(), want, rtol=1e-5)


@pytest.mark.slow
def test_kmeans_matches_sklearn_on_separable_data(device, rng):
    from sklearn.cluster import KMeans
    from sklearn.metrics import adjusted_rand_score

    centres = rng.normal(scale=10, size=(5, 6))
    x = np.concatenate([c + rng.normal(scale=0.3, size=(40, 6)) for c in centres]).astype(np.float32)
    res = kmeans.kmeans(x[None], 5, kmeans.KMeansConfig(restarts=4), seed=3, device=device)
    sk = KMeans(5, n_init=4, random_state=0).fit(x)
    assert adjusted_rand_score(sk.labels_, res.labels[0]) == 1.0
    np.testing.assert_allclose(res.inertia[0], sk.inertia_, rtol=1e-3)
    assert sorted(res.sizes[0].tolist()) == [40] * 5


@pytest.mark.parametrize("k", [0, -1, 122])
def test_k_out_of_range_is_a_clear_error(k):
    psi = sr.exact_sr(gridworld.load("grid-1"), 0.9)
    with pytest.raises(ValueError, match="k = "):
        kmeans.find_subgoals(psi, k)


def _learnt_sr(name, device, updates):
    return sr.learn_sr(gridworld.load(name), sr.SRConfig(updates=updates), seed=2, device=device, progress=False)


def test_grid1_two_rooms_two_subgoals(device):
    w = gridworld.load("grid-1")  # rooms above and below the door in row 7
    sg = kmeans.find_subgoals(_learnt_sr("grid-1", device, 300_000), 2, seed=1)
    rows = w.cells[sg.states[0], 0]
    assert sorted(np.sign(rows - 7).tolist()) == [-1, 1], w.cells[sg.states[0]]
    assert sg.sizes.sum() == w.nstate


def test_grid2_four_rooms_one_subgoal_each(device):
    w = gridworld.load("grid-2")  # walls: row 6 and column 5
    sg = kmeans.find_subgoals(_learnt_sr("grid-2", device, 300_000), 4, seed=1)
    r, c = w.cells[sg.states[0]].T
    assert ((r != 6) & (c != 5)).all(), "a sub-goal sits in a doorway"
    rooms = {(int(a < 6), int(b < 5)) for a, b in zip(r, c)}
    assert len(rooms) == 4, w.cells[sg.states[0]]


def test_subgoal_is_most_cosine_similar_row(rng):
    x = rng.random((1, 20, 8))
    cen = rng.random((1, 3, 8))
    idx = kmeans.cosine_argmax(x, cen)
    cos = (x[0] / np.linalg.norm(x[0], axis=1, keepdims=True)) @ (cen[0] / np.linalg.norm(cen[0], axis=1, keepdims=True)).T
    np.testing.assert_array_equal(idx[0], cos.argmax(0))


@pytest.mark.parametrize("k", [1, 4, 10])
def test_specialised_assign_and_transpose_kernels(device, rng, k):
    x = rng.normal(size=(2, 33, 9)).astype(np.float32)
    centres = rng.normal(size=(4, k, 9)).astype(np.float32)  # 2 worlds x 2 restarts
    ct = poison(wp.empty((4, 9, k), dtype=float, device=device))
    wp.launch(kk._kmeans_transpose, dim=(4, k, 9), inputs=[_arr(centres, device)], outputs=[ct], device=device)
    np.testing.assert_array_equal(ct.numpy(), centres.transpose(0, 2, 1))
    labels = poison(wp.empty((4, 33), dtype=wp.int32, device=device))
    dist = poison(wp.empty((4, 33), dtype=float, device=device))
    wp.launch(kk.assign_kernel(k), dim=(4, 33), inputs=[_arr(x, device), ct, 2], outputs=[labels, dist], device=device)
    want_l, want_d = ref.kmeans_assign(x, centres, 2)
    np.testing.assert_array_equal(labels.numpy(), want_l)
    np.testing.assert_allclose(dist.numpy(), want_d, rtol=1e-5, atol=1e-6)


def test_gather_rows_kernel(device, rng):
    x = rng.normal(size=(2, 13, 6)).astype(np.float32)
    rows = rng.integers(0, 13, size=(2, 5)).astype(np.int32)
    rows[1, :2] = [12, 12]  # repeats and the last row
    out = poison(wp.empty((2, 5, 6), dtype=float, device=device))
    wp.launch(kk._gather_rows, dim=(2, 5, 6), inputs=[_arr(x, device), _arr(rows, device, wp.int32)], outputs=[out],
              device=device)
    np.testing.assert_array_equal(out.numpy(), sref.gather_rows(x, rows))
    # The public function: into a view of a larger array too.
    big = poison(wp.empty((2, 7, 6), dtype=float, device=device))
    got = kmeans.gather_rows(_arr(x, device), rows, out=big[:, 2:])
    np.testing.assert_array_equal(got.numpy(), sref.gather_rows(x, rows))
    assert np.isnan(big.numpy()[:, :2]).all()
    with pytest.raises(ValueError, match="row indices"):
        kmeans.gather_rows(_arr(x, device), np.full((2, 1), 13))


def test_cosine_kernels_match_reference(device, rng):
    nworld, k, n, d = 3, 4, 40, 11  # d % 4 != 0: the tail of the partial sums
    x = rng.random((nworld, n, d)).astype(np.float32)
    centres = rng.random((nworld, k, d)).astype(np.float32)
    x[0, 7] = 0.0  # a zero row: its norm is floored, cos = 0
    x[1, 5] = x[1, 12] = 2.0 * centres[1, 0]  # an exact tie at the top: the lowest index wins
    cand = (rng.random((nworld, n)) < 0.6).astype(np.int32)
    cand[1, [5, 12]] = 1
    cand[2] = 0  # no candidate: 0, as np.argmax over -inf
    norms = []
    for a in (x, centres):
        nrm = poison(wp.empty(a.shape[:2], dtype=wp.float64, device=device))
        wp.launch(kk._row_norm, dim=a.shape[:2], inputs=[_arr(a, device)], outputs=[nrm], device=device)
        np.testing.assert_allclose(nrm.numpy(), sref.row_norm(a), rtol=1e-14)
        norms.append(nrm)
    assert nrm.numpy().dtype == np.float64 and norms[0].numpy()[0, 7] == 1e-12
    for mask in (cand, np.ones_like(cand)):
        cos = poison(wp.empty((nworld, k, n), dtype=wp.float64, device=device))
        wp.launch(kk._cosine_similarity, dim=(nworld, k, n),
                  inputs=[_arr(x, device), norms[0], _arr(centres, device), norms[1], _arr(mask, device, wp.int32)],
                  outputs=[cos], device=device)
        want_cos = np.where(mask[:, None, :] != 0, sref.cosine_similarity(x, centres), -np.inf)
        np.testing.assert_allclose(cos.numpy(), want_cos, rtol=1e-13, atol=1e-15)
        idx = poison(wp.empty((nworld, k), dtype=wp.int32, device=device))
        wp.launch(kk._cosine_argmax, dim=(nworld, k), inputs=[cos, _arr(mask, device, wp.int32)], outputs=[idx],
                  device=device)
        np.testing.assert_array_equal(idx.numpy(), sref.masked_argmax(cos.numpy(), mask))
        np.testing.assert_array_equal(idx.numpy(), kmeans.cosine_argmax(x, centres, mask.astype(bool)))
    assert idx.numpy()[1, 0] == 5
    got = kmeans.most_similar_rows(_arr(x, device), centres, cand.astype(bool))
    np.testing.assert_array_equal(got.numpy(), kmeans.cosine_argmax(x, centres, cand.astype(bool)))
    assert (got.numpy()[2] == 0).all()


@pytest.mark.parametrize("name,k", [("grid-1", 2), ("grid-2", 4)])
def test_device_subgoals_equal_the_host_float64_ones_on_learnt_srs(device, name, k):
    psi = _learnt_sr(name, device, 200_000)
    psi_np = psi.numpy().copy()
    nworld, nstate, _ = psi.shape
    cfg = kmeans.KMeansConfig(restarts=4)
    # All states: the kernel's choice is NumPy's, for k-means centres and for every SR row as a centre.
    res = kmeans.kmeans(psi, k, cfg, seed=1)
    np.testing.assert_array_equal(kmeans.most_similar_rows(psi, res.centres).numpy(),
                                  kmeans.cosine_argmax(psi_np, res.centres))
    rows_as_centres = psi_np[:, ::3]
    np.testing.assert_array_equal(kmeans.most_similar_rows(psi, rows_as_centres).numpy(),
                                  kmeans.cosine_argmax(psi_np, rows_as_centres))
    sg = kmeans.find_subgoals(psi, k, cfg, seed=1)
    np.testing.assert_array_equal(sg.states, kmeans.cosine_argmax(psi_np, sg.centres))
    # Candidates (as Incremental Successor Options clusters them): the host path of old, gathering the
    # rows with NumPy and clustering host-built arrays, gives the same clusters and sub-goals.
    l1 = np.abs(psi_np).sum(-1)
    mask = (l1 > np.percentile(l1, 20, axis=1, keepdims=True)) & (l1 < np.percentile(l1, 70, axis=1, keepdims=True))
    rows = [np.flatnonzero(m) for m in mask]
    sg = kmeans.find_subgoals(psi, k, cfg, seed=5, rows=rows)
    for w in range(nworld):
        x = psi_np[w][rows[w]][None]
        r = kmeans.kmeans(x, k, cfg, seed=5 + w, device=device)
        np.testing.assert_array_equal(sg.centres[w], r.centres[0])
        np.testing.assert_array_equal(sg.labels[w, :len(rows[w])], r.labels[0])
        assert sg.states[w].tolist() == rows[w][kmeans.cosine_argmax(x, r.centres)[0]].tolist()
    np.testing.assert_array_equal(sg.states, kmeans.cosine_argmax(psi_np, sg.centres, mask))


def _no_host_copy_of(monkeypatch, sr):
    """Make any .numpy() of (a view of) the SR's memory fail."""
    lo, hi = sr.ptr, sr.ptr + sr.capacity
    real = wp.array.numpy

    def numpy(self):
        if self.ptr is not None and lo <= self.ptr < hi:
            raise AssertionError(f"host copy of the SR (shape {self.shape})")
        return real(self)

    monkeypatch.setattr(wp.array, "numpy", numpy)


def test_find_subgoals_keeps_the_sr_on_the_device(device, monkeypatch):
    psi = _learnt_sr("grid-1", device, 100_000)
    want_all = kmeans.find_subgoals(psi.numpy().copy(), 2, seed=1, device=device)
    rows = [np.arange(0, psi.shape[1], 2)]
    want_rows = kmeans.find_subgoals(psi.numpy().copy(), 2, seed=1, rows=rows, device=device)
    _no_host_copy_of(monkeypatch, psi)
    for want, got in ((want_all, kmeans.find_subgoals(psi, 2, seed=1)),
                      (want_rows, kmeans.find_subgoals(psi, 2, seed=1, rows=rows))):
        for f in ("states", "labels", "sizes", "centres", "inertia", "points"):
            np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f)
