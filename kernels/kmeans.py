"""k-means++ kernels: seeding (D^2 sampling), assignment, centre accumulation and update.

Data are shared by the restarts of a world: batch b = world * nrestart + restart reads
x[b // nrestart]."""

import functools

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def _sq_dist(x: wp.array3d(dtype=float), w: int, i: int, c: wp.array3d(dtype=float), b: int, k: int):
    # ||x_i - mu_k||^2, with four independent partial sums (lets the CPU compiler use SIMD lanes)
    d = x.shape[2]
    s0 = float(0.0)
    s1 = float(0.0)
    s2 = float(0.0)
    s3 = float(0.0)
    d4 = d - d % 4
    for j in range(0, d4, 4):
        e0 = x[w, i, j] - c[b, k, j]
        e1 = x[w, i, j + 1] - c[b, k, j + 1]
        e2 = x[w, i, j + 2] - c[b, k, j + 2]
        e3 = x[w, i, j + 3] - c[b, k, j + 3]
        s0 += e0 * e0
        s1 += e1 * e1
        s2 += e2 * e2
        s3 += e3 * e3
    for j in range(d4, d):
        e = x[w, i, j] - c[b, k, j]
        s0 += e * e
    return (s0 + s1) + (s2 + s3)


@wp.kernel
def _kmeanspp_min_dist(
    # in:
    x: wp.array3d(dtype=float),  # (nworld, n, d)
    centres: wp.array3d(dtype=float),  # (nbatch, k, d)
    nrestart: int,
    c: int,  # the centre just added
    # in/out:
    min_dist: wp.array2d(dtype=float),  # (nbatch, n) D(x)^2 to the nearest chosen centre
):
    b, i = wp.tid()
    d = _sq_dist(x, b // nrestart, i, centres, b, c)
    if c == 0:
        min_dist[b, i] = d
    else:
        min_dist[b, i] = wp.min(min_dist[b, i], d)


@wp.kernel
def _kmeanspp_pick(
    # in:
    x: wp.array3d(dtype=float),  # (nworld, n, d)
    min_dist: wp.array2d(dtype=float),  # (nbatch, n)
    nrestart: int,
    c: int,  # the centre to choose
    # in/out:
    rng: wp.array(dtype=wp.uint32),  # (nbatch,)
    # out:
    centres_out: wp.array3d(dtype=float),  # (nbatch, k, d)
    chosen_out: wp.array2d(dtype=wp.int32),  # (nbatch, k)
):
    # k-means++ seeding: the first centre uniformly, then P(x) proportional to D(x)^2.
    b = wp.tid()
    n = x.shape[1]
    r = rng[b]
    u = wp.randf(r)
    pick = int(0)
    if c == 0:
        pick = wp.min(int(u * float(n)), n - 1)
    else:
        total = float(0.0)
        for i in range(n):
            total += min_dist[b, i]
        target = u * total
        acc = float(0.0)
        pick = n - 1
        found = int(0)
        for i in range(n):
            acc += min_dist[b, i]
            if found == 0 and acc > target:
                pick = i
                found = 1
    rng[b] = r
    chosen_out[b, c] = pick
    w = b // nrestart
    for j in range(x.shape[2]):
        centres_out[b, c, j] = x[w, pick, j]


@wp.kernel
def _kmeans_accumulate(
    # in:
    x: wp.array3d(dtype=float),  # (nworld, n, d)
    labels: wp.array2d(dtype=wp.int32),  # (nbatch, n)
    nrestart: int,
    # in/out (zeroed before):
    sums: wp.array3d(dtype=float),  # (nbatch, k, d)
    counts: wp.array2d(dtype=float),  # (nbatch, k)
):
    # Thread (batch, coordinate j) owns column j of the sums: no atomics, a fixed order, so the
    # result is the same on every device and every run.
    b, j = wp.tid()
    w = b // nrestart
    for i in range(x.shape[1]):
        c = labels[b, i]
        sums[b, c, j] = sums[b, c, j] + x[w, i, j]
        if j == 0:
            counts[b, c] = counts[b, c] + 1.0


@wp.kernel
def _kmeans_finalize(
    # in:
    sums: wp.array3d(dtype=float),  # (nbatch, k, d)
    counts: wp.array2d(dtype=float),  # (nbatch, k)
    # in/out:
    centres: wp.array3d(dtype=float),  # (nbatch, k, d)
):
    # mu_c = sum_{i in c} x_i / |c|; an empty cluster keeps its centre.
    b, c, j = wp.tid()
    n = counts[b, c]
    if n > 0.0:
        centres[b, c, j] = sums[b, c, j] / n


@functools.cache
def assign_kernel(K: int):
    """The assignment kernel, specialised for K centres: the point's K distances accumulate together, so
    each coordinate x_ij is loaded once for all centres and the K sums run in parallel lanes.
    centres_t is the transposed (nbatch, d, K) layout."""

    @wp.kernel(module="unique")
    def _kmeans_assign_k(
        # in:
        x: wp.array3d(dtype=float),  # (nworld, n, d)
        centres_t: wp.array3d(dtype=float),  # (nbatch, d, K)
        nrestart: int,
        # out:
        labels_out: wp.array2d(dtype=wp.int32),  # (nbatch, n)
        dist_out: wp.array2d(dtype=float),  # (nbatch, n)
    ):
        b, i = wp.tid()
        w = b // nrestart
        acc = wp.vector(0.0, length=K, dtype=float)
        for j in range(x.shape[2]):
            xij = x[w, i, j]
            for c in range(wp.static(K)):
                e = xij - centres_t[b, j, c]
                acc[c] = acc[c] + e * e
        # label(x_i) = argmin_c ||x_i - mu_c||^2 (ties: the lowest c)
        best = acc[0]
        best_c = int(0)
        for c in range(1, wp.static(K)):
            if acc[c] < best:
                best = acc[c]
                best_c = c
        labels_out[b, i] = best_c
        dist_out[b, i] = best

    return _kmeans_assign_k


@wp.kernel
def _kmeans_transpose(
    # in:
    centres: wp.array3d(dtype=float),  # (nbatch, k, d)
    # out:
    centres_t_out: wp.array3d(dtype=float),  # (nbatch, d, k)
):
    b, c, j = wp.tid()
    centres_t_out[b, j, c] = centres[b, c, j]


@wp.kernel
def _gather_rows(
    # in:
    x: wp.array3d(dtype=float),  # (nworld, n, d)
    rows: wp.array2d(dtype=wp.int32),  # (nworld, m) row index into x[w]
    # out:
    rows_out: wp.array3d(dtype=float),  # (nworld, m, d)
):
    # rows_out[w, i] = x[w, rows[w, i]]: the SR rows of the candidate states, or psi_g of the sub-goals
    worldid, i, j = wp.tid()
    rows_out[worldid, i, j] = x[worldid, rows[worldid, i], j]


@wp.kernel
def _row_norm(
    # in:
    x: wp.array3d(dtype=float),  # (nworld, n, d)
    # out:
    norm_out: wp.array2d(dtype=wp.float64),  # (nworld, n)
):
    # max(|x_i|, 1e-12) in float64 (the floor keeps a zero row's cosine at 0)
    worldid, i = wp.tid()
    d = x.shape[2]
    d4 = d - d % 4
    s0 = wp.float64(0.0)
    s1 = wp.float64(0.0)
    s2 = wp.float64(0.0)
    s3 = wp.float64(0.0)
    for j in range(0, d4, 4):
        e0 = wp.float64(x[worldid, i, j])
        e1 = wp.float64(x[worldid, i, j + 1])
        e2 = wp.float64(x[worldid, i, j + 2])
        e3 = wp.float64(x[worldid, i, j + 3])
        s0 += e0 * e0
        s1 += e1 * e1
        s2 += e2 * e2
        s3 += e3 * e3
    for j in range(d4, d):
        e = wp.float64(x[worldid, i, j])
        s0 += e * e
    norm_out[worldid, i] = wp.max(wp.sqrt((s0 + s1) + (s2 + s3)), wp.float64(1.0e-12))


@wp.kernel
def _cosine_similarity(
    # in:
    x: wp.array3d(dtype=float),  # (nworld, n, d)
    x_norm: wp.array2d(dtype=wp.float64),  # (nworld, n) from _row_norm
    centres: wp.array3d(dtype=float),  # (nworld, k, d)
    centre_norm: wp.array2d(dtype=wp.float64),  # (nworld, k) from _row_norm
    candidate: wp.array2d(dtype=wp.int32),  # (nworld, n) 1 where row i may be chosen
    # out:
    cos_out: wp.array3d(dtype=wp.float64),  # (nworld, k, n) -inf outside the candidates
):
    # cos(x_i, mu_c) = sum_j (x_ij / |x_i|) (mu_cj / |mu_c|), in float64 and with the same element-wise
    # steps as the NumPy twin (kmeans.cosine_argmax), so that the argmax agrees; four partial sums.
    worldid, c, i = wp.tid()
    if candidate[worldid, i] == 0:
        cos_out[worldid, c, i] = wp.float64(-wp.inf)
        return
    d = x.shape[2]
    d4 = d - d % 4
    nx = x_norm[worldid, i]
    nc = centre_norm[worldid, c]
    s0 = wp.float64(0.0)
    s1 = wp.float64(0.0)
    s2 = wp.float64(0.0)
    s3 = wp.float64(0.0)
    for j in range(0, d4, 4):
        s0 += (wp.float64(x[worldid, i, j]) / nx) * (wp.float64(centres[worldid, c, j]) / nc)
        s1 += (wp.float64(x[worldid, i, j + 1]) / nx) * (wp.float64(centres[worldid, c, j + 1]) / nc)
        s2 += (wp.float64(x[worldid, i, j + 2]) / nx) * (wp.float64(centres[worldid, c, j + 2]) / nc)
        s3 += (wp.float64(x[worldid, i, j + 3]) / nx) * (wp.float64(centres[worldid, c, j + 3]) / nc)
    for j in range(d4, d):
        s0 += (wp.float64(x[worldid, i, j]) / nx) * (wp.float64(centres[worldid, c, j]) / nc)
    cos_out[worldid, c, i] = (s0 + s1) + (s2 + s3)


@wp.kernel
def _cosine_argmax(
    # in:
    cos: wp.array3d(dtype=wp.float64),  # (nworld, k, n)
    candidate: wp.array2d(dtype=wp.int32),  # (nworld, n) 1 where row i may be chosen
    # out:
    index_out: wp.array2d(dtype=wp.int32),  # (nworld, k)
):
    # sub-goal of cluster c = argmax_{i candidate} cos(x_i, mu_c) (ties: the lowest i, as np.argmax;
    # no candidate: 0)
    worldid, c = wp.tid()
    best = wp.float64(0.0)
    best_i = int(0)
    found = int(0)
    for i in range(cos.shape[2]):
        if candidate[worldid, i] != 0:
            v = cos[worldid, c, i]
            if found == 0 or v > best:
                best = v
                best_i = i
                found = 1
    index_out[worldid, c] = best_i
