"""k-means++ on device arrays (paper Section 3.1, step 2), batched over worlds and restarts, and the
sub-goal of each cluster: the state whose SR row is most cosine-similar to the cluster centre."""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.base.config import check_int
from warp_sro.kernels import kmeans as _k
from warp_sro.tabular.gridworld import init_rng


@dataclasses.dataclass
class KMeansConfig:
    """restarts: independent k-means++ runs per world; the lowest inertia wins.
    iterations: Lloyd iterations at most (stops early once no label changes)."""

    restarts: int = 8
    iterations: int = 100

    def validate(self, where: str = "kmeans"):
        """Raise ``ConfigError`` naming the first setting outside its range (``where``: its prefix)."""
        check_int(f"{where}.restarts", self.restarts, 1, 4096)
        check_int(f"{where}.iterations", self.iterations, 1, 100_000)


@dataclasses.dataclass
class KMeansResult:
    """labels (nworld, n) int32; centres (nworld, k, d) float32; inertia (nworld,);
    sizes (nworld, k) int (points per cluster); iterations run."""

    labels: np.ndarray
    centres: np.ndarray
    inertia: np.ndarray
    sizes: np.ndarray
    iterations: int


def check_k(k: int, n: int, what: str = "states"):
    """Raise ``ValueError`` unless k is an integer in [1, n] (n: the number of ``what``)."""
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"k = {k!r}: the number of clusters (options) must be an integer >= 1")
    if k > n:
        raise ValueError(f"k = {k} is larger than the number of {what} ({n}); choose k <= {n}")


def kmeans(x, k: int, config: KMeansConfig | None = None, seed: int = 0, device=None) -> KMeansResult:
    """k-means++ seeding and Lloyd iterations on x (nworld, n, d) (a Warp array or NumPy array).

    All worlds and restarts run in the same launches; per world the restart with the lowest
    inertia sum_i ||x_i - mu_label(i)||^2 is returned.
    """
    config = config or KMeansConfig()
    config.validate()
    device = _device.get(device) if not isinstance(x, wp.array) else x.device
    if not isinstance(x, wp.array):
        x = np.asarray(x, dtype=np.float32)
        if x.ndim == 2:
            x = x[None]
        x = wp.array(x, dtype=float, device=device)
    if x.ndim != 3:
        raise ValueError(f"k-means data must be (nworld, n, d), got shape {x.shape}")
    nworld, n, d = x.shape
    check_k(k, n, "points")
    R = config.restarts
    nbatch = nworld * R
    centres = wp.zeros((nbatch, k, d), dtype=float, device=device)
    chosen = wp.zeros((nbatch, k), dtype=wp.int32, device=device)
    min_dist = wp.zeros((nbatch, n), dtype=float, device=device)
    rng = init_rng(seed, (nbatch,), device)
    # k-means++ seeding (Arthur & Vassilvitskii 2007).
    for c in range(k):
        wp.launch(_k._kmeanspp_pick, dim=nbatch, inputs=[x, min_dist, R, c], outputs=[rng, centres, chosen], device=device)
        wp.launch(_k._kmeanspp_min_dist, dim=(nbatch, n), inputs=[x, centres, R, c], outputs=[min_dist], device=device)
    labels = wp.zeros((nbatch, n), dtype=wp.int32, device=device)
    dist = wp.zeros((nbatch, n), dtype=float, device=device)
    sums = wp.zeros((nbatch, k, d), dtype=float, device=device)
    counts = wp.zeros((nbatch, k), dtype=float, device=device)
    prev = None
    it = 0
    centres_t = wp.zeros((nbatch, d, k), dtype=float, device=device)
    for it in range(1, config.iterations + 1):
        lloyd_step(x, centres, labels, dist, sums, counts, R, centres_t)
        if it % 5 == 0 or it == config.iterations:
            now = labels.numpy().copy()  # .numpy() is a view on the CPU
            if prev is not None and np.array_equal(now, prev):
                break
            prev = now
    assign(x, centres, centres_t, labels, dist, R)
    inertia = dist.numpy().astype(np.float64).sum(axis=1).reshape(nworld, R)
    best = inertia.argmin(axis=1)
    pick = np.arange(nworld) * R + best
    lab = labels.numpy()[pick]
    sizes = np.stack([np.bincount(row, minlength=k) for row in lab])
    return KMeansResult(lab, centres.numpy()[pick], inertia[np.arange(nworld), best], sizes, it)


def assign(x, centres, centres_t, labels, dist, nrestart: int):
    """labels, dist <- nearest centre of every point (the K-specialised kernel on a transposed
    copy of the centres: each coordinate is read once for all K centres)."""
    nbatch, k, d = centres.shape
    wp.launch(_k._kmeans_transpose, dim=(nbatch, k, d), inputs=[centres], outputs=[centres_t], device=x.device)
    wp.launch(_k.assign_kernel(k), dim=(nbatch, x.shape[1]), inputs=[x, centres_t, nrestart],
              outputs=[labels, dist], device=x.device)


def lloyd_step(x, centres, labels, dist, sums, counts, nrestart: int, centres_t=None):
    """One Lloyd iteration in place: assign every point, then move every centre to its mean."""
    nbatch, k, d = centres.shape
    dev = x.device
    if centres_t is None:
        centres_t = wp.empty((nbatch, d, k), dtype=float, device=dev)
    assign(x, centres, centres_t, labels, dist, nrestart)
    sums.zero_()
    counts.zero_()
    wp.launch(_k._kmeans_accumulate, dim=(nbatch, d), inputs=[x, labels, nrestart], outputs=[sums, counts], device=dev)
    wp.launch(_k._kmeans_finalize, dim=(nbatch, k, d), inputs=[sums, counts], outputs=[centres], device=dev)


def cosine_argmax(x: np.ndarray, centres: np.ndarray, candidates: np.ndarray | None = None) -> np.ndarray:
    """Per world and centre, the row of x (nworld, n, d) with the largest cosine similarity to the
    centre (nworld, k, d); restricted to ``candidates`` (nworld, n) bool where given. NumPy (float64)
    twin of ``most_similar_rows``."""
    x = np.asarray(x, dtype=np.float64)
    c = np.asarray(centres, dtype=np.float64)
    xn = x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)
    cn = c / np.maximum(np.linalg.norm(c, axis=-1, keepdims=True), 1e-12)
    cos = np.einsum("wnd,wkd->wkn", xn, cn)
    if candidates is not None:
        cos = np.where(np.asarray(candidates)[:, None, :], cos, -np.inf)
    return cos.argmax(axis=-1).astype(np.int32)


def _on(a, dtype, device) -> wp.array:
    """``a`` as a Warp array on ``device``: a Warp array already there is used as it is (no copy)."""
    if isinstance(a, wp.array):
        if a.device != device:
            raise ValueError(f"array on {a.device}, expected {device}")
        return a
    np_dtype = np.int32 if dtype == wp.int32 else np.float32
    return wp.array(np.ascontiguousarray(a, dtype=np_dtype), dtype=dtype, device=device)


def most_similar_rows(x: wp.array, centres, candidates=None) -> wp.array:
    """Per world and centre, the index of the row of x (nworld, n, d) whose cosine similarity to the
    centre (nworld, k, d) is largest, on x's device: (nworld, k) int32 (ties: the lowest index).
    ``candidates`` (nworld, n) bool/int restricts the choice to those rows (no candidate: 0).
    Dot products and norms are float64, as in the NumPy twin ``cosine_argmax``."""
    dev = x.device
    nworld, n, d = x.shape
    c = _on(centres, float, dev)
    if c.ndim != 3 or c.shape[0] != nworld or c.shape[2] != d:
        raise ValueError(f"centres must be (nworld={nworld}, k, d={d}), got {c.shape}")
    k = c.shape[1]
    if candidates is None:
        mask = wp.ones((nworld, n), dtype=wp.int32, device=dev)
    else:
        mask = _on(candidates if isinstance(candidates, wp.array) else np.asarray(candidates).astype(np.int32),
                   wp.int32, dev)
        if mask.shape != (nworld, n):
            raise ValueError(f"candidates must be (nworld, n) = {(nworld, n)}, got {mask.shape}")
    x_norm = wp.empty((nworld, n), dtype=wp.float64, device=dev)
    c_norm = wp.empty((nworld, k), dtype=wp.float64, device=dev)
    wp.launch(_k._row_norm, dim=(nworld, n), inputs=[x], outputs=[x_norm], device=dev)
    wp.launch(_k._row_norm, dim=(nworld, k), inputs=[c], outputs=[c_norm], device=dev)
    cos = wp.empty((nworld, k, n), dtype=wp.float64, device=dev)
    wp.launch(_k._cosine_similarity, dim=(nworld, k, n), inputs=[x, x_norm, c, c_norm, mask], outputs=[cos],
              device=dev)
    idx = wp.empty((nworld, k), dtype=wp.int32, device=dev)
    wp.launch(_k._cosine_argmax, dim=(nworld, k), inputs=[cos, mask], outputs=[idx], device=dev)
    return idx


def gather_rows(x: wp.array, rows, out: wp.array | None = None) -> wp.array:
    """x[w, rows[w, i]] for x (nworld, n, d) and rows (nworld, m) (a Warp or NumPy array of row
    indices), on x's device: (nworld, m, d), written to ``out`` where given (a view will do)."""
    dev = x.device
    if not isinstance(rows, wp.array):
        rows = np.asarray(rows, dtype=np.int64)
        if rows.ndim != 2 or rows.shape[0] != x.shape[0]:
            raise ValueError(f"rows must be (nworld={x.shape[0]}, m), got {rows.shape}")
        if rows.size and (rows.min() < 0 or rows.max() >= x.shape[1]):
            raise ValueError(f"row indices must lie in [0, {x.shape[1]}), got {rows.min()}..{rows.max()}")
    rows = _on(rows, wp.int32, dev)
    shape = (x.shape[0], rows.shape[1], x.shape[2])
    if out is None:
        out = wp.empty(shape, dtype=float, device=dev)
    elif tuple(out.shape) != shape:
        raise ValueError(f"out must be {shape}, got {out.shape}")
    wp.launch(_k._gather_rows, dim=shape, inputs=[x, rows], outputs=[out], device=dev)
    return out


@dataclasses.dataclass
class Subgoals:
    """Sub-goals found from SR rows.

    states: (nworld, k) int32 state index of each sub-goal; labels: (nworld, n) cluster of every
    point; sizes: (nworld, k) cluster sizes; centres: (nworld, k, d); inertia: (nworld,).
    ``points`` (nworld, n) int32 maps a clustered row to its state (all states unless candidates).
    """

    states: np.ndarray
    labels: np.ndarray
    sizes: np.ndarray
    centres: np.ndarray
    inertia: np.ndarray
    points: np.ndarray


def find_subgoals(sr, k: int, config: KMeansConfig | None = None, seed: int = 0, rows=None, device=None) -> Subgoals:
    """Cluster the SR rows (nworld, nstate, nstate) into k clusters and take, for each, the state
    whose SR row is most cosine-similar to the centre (paper Section 3.1).

    ``rows`` (optional, a list per world of state indices) restricts clustering to those states
    (Incremental Successor Options clusters only the candidate states): their SR rows are gathered on
    the device and k-means runs one world at a time. Everything runs on the SR's device when it is a
    Warp array (the SR never comes to the host), else on ``device`` (never on Warp's default device by
    accident); only the results (small) come back."""
    if isinstance(sr, wp.array):
        sr_d = sr
        if sr_d.dtype != wp.float32:
            raise ValueError(f"the SR must be float32, got {sr_d.dtype}")
    else:
        dev = _device.get(device if device is not None else "cpu")
        sr_d = wp.array(np.ascontiguousarray(sr, dtype=np.float32), dtype=float, device=dev)
    if sr_d.ndim == 2:
        sr_d = sr_d.reshape((1, *sr_d.shape))
    if sr_d.ndim != 3:
        raise ValueError(f"the SR must be (nworld, nstate, nstate), got shape {sr_d.shape}")
    dev = sr_d.device
    nworld, nstate, _ = sr_d.shape
    if rows is None:
        check_k(k, nstate)
        points = np.tile(np.arange(nstate, dtype=np.int32), (nworld, 1))
        res = kmeans(sr_d, k, config, seed, dev)
        idx = most_similar_rows(sr_d, res.centres).numpy()
    else:
        results = []
        points = []
        mask = np.zeros((nworld, nstate), dtype=np.int32)
        for w in range(nworld):
            p = np.asarray(rows[w], dtype=np.int32)
            check_k(k, len(p), "candidate states")
            x = gather_rows(sr_d[w:w + 1], p[None])  # (1, m, nstate) on the device
            results.append(kmeans(x, k, config, seed + w, dev))
            points.append(p)
            mask[w, p] = 1
        # Per world, the candidate whose SR row is most cosine-similar to each centre (ties: the lowest state).
        idx = most_similar_rows(sr_d, np.concatenate([r.centres for r in results]), mask).numpy()
        res = KMeansResult(
            labels=np.array(
                [np.pad(r.labels[0], (0, nstate - len(r.labels[0])), constant_values=-1) for r in results], dtype=np.int32
            ),
            centres=np.concatenate([r.centres for r in results]),
            inertia=np.concatenate([r.inertia for r in results]),
            sizes=np.concatenate([r.sizes for r in results]),
            iterations=max(r.iterations for r in results),
        )
        points = np.array([np.pad(p, (0, nstate - len(p)), constant_values=-1) for p in points], dtype=np.int32)
    return Subgoals(idx.astype(np.int32), res.labels, res.sizes, res.centres, res.inertia, points)
