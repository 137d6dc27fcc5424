"""NumPy references for the sub-goal kernels: row gathers and the cosine argmax (kernels/kmeans.py)."""

import numpy as np


def gather_rows(x, rows):
    """out[w, i] = x[w, rows[w, i]]."""
    x = np.asarray(x)
    return np.stack([x[w][np.asarray(rows[w])] for w in range(x.shape[0])])


def row_norm(x):
    """max(|x_i|, 1e-12) in float64, (nworld, n)."""
    x = np.asarray(x, dtype=np.float64)
    return np.maximum(np.sqrt((x * x).sum(-1)), 1e-12)


def cosine_similarity(x, centres):
    """cos[w, c, i] between row x[w, i] and centre centres[w, c], in float64, norms floored at 1e-12."""
    x = np.asarray(x, dtype=np.float64)
    c = np.asarray(centres, dtype=np.float64)
    return np.einsum("wnd,wkd->wkn", x / row_norm(x)[..., None], c / row_norm(c)[..., None])


def masked_argmax(cos, candidate):
    """Per (w, c): the first i with candidate[w, i] whose cos[w, c, i] is largest (0 when none)."""
    nworld, k, n = cos.shape
    out = np.zeros((nworld, k), dtype=np.int32)
    for w in range(nworld):
        for c in range(k):
            best = None
            for i in range(n):
                if candidate[w, i] and (best is None or cos[w, c, i] > best):
                    best, out[w, c] = cos[w, c, i], i
    return out
