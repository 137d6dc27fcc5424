"""NumPy port of Warp's per-thread RNG (warp/native/rand.h: PCG hash of Jarzynski & Olano 2020),
so that references can replay a kernel's random draws exactly."""

import numpy as np

_M = np.uint64(0xFFFFFFFF)


def rand_pcg(state):
    state = np.asarray(state, dtype=np.uint64)
    b = (state * np.uint64(747796405) + np.uint64(2891336453)) & _M
    c = (((b >> ((b >> np.uint64(28)) + np.uint64(4))) ^ b) * np.uint64(277803737)) & _M
    return ((c >> np.uint64(22)) ^ c) & _M


def rand_init(seed, offset):
    return rand_pcg((np.uint64(np.uint32(seed)) + rand_pcg(np.asarray(offset, dtype=np.int64).astype(np.uint32))) & _M)


class Stream:
    """Vectorised RNG states; each call advances every state once, as wp.randi / wp.randf do."""

    def __init__(self, state):
        self.state = np.asarray(state, dtype=np.uint64).copy()

    def randi(self, lo, hi):
        self.state = rand_pcg(self.state)
        return (self.state % np.uint64(hi - lo)).astype(np.int64) + lo

    def randf(self):
        self.state = rand_pcg(self.state)
        return (self.state >> np.uint64(8)).astype(np.float32) * np.float32(1.0 / 16777216.0)
