"""k-means++ on device arrays (paper Section 3.1, step 2), batched over worlds and restarts, and the
sub-goal of each cluster: the state whose SR row is most cosine-similar to the cluster centre."""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from warp_sro import device as _device
from warp_sro.config import check_int
from warp_sro.kernels import kmeans as _k


@dataclasses.dataclass
class KMeansConfig:
    """restarts: independent k-means++ runs per world; the lowest inertia wins.
    iterations: Lloyd iterations at most (stops early once no label changes)."""

    restarts: int = 8
    iterations: int = 100

    def validate(self, where: str = "kmeans"):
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
    from warp_sro.gridworld import init_rng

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
    n = x.shape[1]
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
    centre (nworld, k, d); restricted to ``candidates`` (nworld, n) bool where given."""
    x = np.asarray(x, dtype=np.float64)
    c = np.asarray(centres, dtype=np.float64)
    xn = x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)
    cn = c / np.maximum(np.linalg.norm(c, axis=-1, keepdims=True), 1e-12)
    cos = np.einsum("wnd,wkd->wkn", xn, cn)
    if candidates is not None:
        cos = np.where(np.asarray(candidates)[:, None, :], cos, -np.inf)
    return cos.argmax(axis=-1).astype(np.int32)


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
    (Incremental Successor Options clusters only the candidate states). k-means runs on the SR's
    device when it is a Warp array, else on ``device`` (never on Warp's default device by accident)."""
    sr_np = sr.numpy() if isinstance(sr, wp.array) else np.asarray(sr, dtype=np.float32)
    if sr_np.ndim == 2:
        sr_np = sr_np[None]
    nworld, nstate, _ = sr_np.shape
    device = sr.device if isinstance(sr, wp.array) else _device.get(device if device is not None else "cpu")
    if rows is None:
        check_k(k, nstate)
        data = sr if isinstance(sr, wp.array) and sr.ndim == 3 else sr_np
        points = np.tile(np.arange(nstate, dtype=np.int32), (nworld, 1))
        res = kmeans(data, k, config, seed, device)
        idx = cosine_argmax(sr_np, res.centres)
    else:
        results = []
        points = []
        for w in range(nworld):
            p = np.asarray(rows[w], dtype=np.int32)
            check_k(k, len(p), "candidate states")
            r = kmeans(sr_np[w][p][None], k, config, seed + w, device)
            results.append(r)
            points.append(p)
        idx = np.stack([points[w][cosine_argmax(sr_np[w][points[w]][None], results[w].centres)[0]] for w in range(nworld)])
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
