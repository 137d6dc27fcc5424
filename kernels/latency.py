"""Latency-floor kernels (``tools/bench.py --latency``): chains of dependent loads, one thread per
chain, to put a device's memory latency beside the SMDP step, which is such a chain too (the Q row
of the state, the choice, the next state).

chase:      s <- nxt[s], ``steps`` times: one dependent 4-byte load a step, the floor.
row_chase:  a <- argmax_c q[s, c] (the lowest index among ties), s <- nxt[s, a]: the ROW loads of a
            row issued together, then the dependent load of the next state, the shape of an
            SMDP step's critical path (one thread a learner, as in kernels/smdp.py).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

ROW = 16  # floats of a row: 5 actions + up to 10 options, padded to 16


@wp.kernel
def chase(nxt: wp.array(dtype=wp.int32), start: wp.array(dtype=wp.int32), steps: int,
          out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    s = start[i]
    for _ in range(steps):
        s = nxt[s]
    out[i] = s


@wp.kernel
def row_chase(q: wp.array2d(dtype=float), nxt: wp.array2d(dtype=wp.int32), start: wp.array(dtype=wp.int32),
              steps: int, out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    s = start[i]
    for _ in range(steps):
        best = q[s, 0]
        a = int(0)
        for c in range(1, wp.static(ROW)):  # unrolled: the row's loads overlap
            v = q[s, c]
            if v > best:
                best = v
                a = c
        s = nxt[s, a]
    out[i] = s
