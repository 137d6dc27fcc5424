"""NumPy references for the tabular kernels; random draws replay Warp's RNG (rng.py)."""

from collections import deque

import numpy as np

from .rng import Stream, rand_init

NUM_ACTIONS = 5


def init_rng(seed, n):
    return rand_init(seed, np.arange(n))


def random_walk_step(next_state, state, rng_state, nstep=1):
    """nstep uniform-random steps of every walker: returns (s', state before the last step, rng)."""
    st = Stream(rng_state)
    s = state.copy()
    for _ in range(nstep):
        prev = s
        s = next_state[s, st.randi(0, NUM_ACTIONS)]
    return s, prev, st.state


def linear(t, start, end, n):
    return np.float32(start + (end - start) * min(t / max(n, 1), 1.0))


def sr_td_walk(next_state, state, rng_state, sr, t0, nstep, gamma, a0, a1, ntotal, walkers_per_thread):
    """Replays _sr_td_walk: per world, walkers in order (each group's walkers in order; groups
    race on a GPU, so only one group per world is replayed exactly), each taking nstep steps."""
    sr = sr.astype(np.float32).copy()
    state = state.copy()
    rng_state = rng_state.copy()
    nworld, nwalker = state.shape
    n = sr.shape[1]
    eye = np.eye(n, dtype=np.float32)
    for w in range(nworld):
        for i in range(nwalker):
            s = int(state[w, i])
            st = Stream(np.array([rng_state[w, i]]))
            for t in range(nstep):
                alpha = linear(t0 + t, a0, a1, ntotal)
                a = int(st.randi(0, NUM_ACTIONS)[0])
                s2 = int(next_state[s, a])
                # Eq. 1
                delta = np.float32(alpha) * (eye[s] + np.float32(gamma) * sr[w, s2] - sr[w, s])
                sr[w, s] += delta
                s = s2
            state[w, i] = s
            rng_state[w, i] = st.state[0]
    return sr, state, rng_state


def kmeans_assign(x, centres, nrestart):
    nbatch = centres.shape[0]
    xs = x[np.arange(nbatch) // nrestart].astype(np.float64)
    d = ((xs[:, :, None, :] - centres[:, None, :, :].astype(np.float64)) ** 2).sum(-1)
    return d.argmin(-1), d.min(-1)


def kmeans_update(x, labels, centres, nrestart):
    nbatch, k, _ = centres.shape
    out = centres.astype(np.float64).copy()
    for b in range(nbatch):
        xb = x[b // nrestart]
        for c in range(k):
            m = labels[b] == c
            if m.any():
                out[b, c] = xb[m].mean(0)
    return out


def kmeanspp_pick(x, min_dist, nrestart, c, rng_state):
    """Replays _kmeanspp_pick: returns (chosen index per batch, new rng)."""
    st = Stream(rng_state)
    u = st.randf()
    n = x.shape[1]
    picks = []
    for b in range(len(rng_state)):
        if c == 0:
            picks.append(min(int(u[b] * np.float32(n)), n - 1))
        else:
            cum = np.cumsum(min_dist[b].astype(np.float32), dtype=np.float32)
            target = np.float32(u[b]) * cum[-1]
            hit = np.nonzero(cum > target)[0]
            picks.append(int(hit[0]) if len(hit) else n - 1)
    return np.array(picks), st.state


def greedy(qrow):
    return int(np.argmax(qrow)), float(np.max(qrow))


def option_q_learning(next_state, potential, q, state, rng_state, t0, nstep, gamma, lr, e0, e1, ntotal):
    """Replays _option_q_learning: per (world, option), walkers in order, nstep steps each."""
    q = q.astype(np.float32).copy()
    state = state.copy()
    rng_state = rng_state.copy()
    nworld, nopt, nwalker = state.shape
    for w in range(nworld):
        for o in range(nopt):
            for i in range(nwalker):
                s = int(state[w, o, i])
                st = Stream(np.array([rng_state[w, o, i]]))
                for t in range(nstep):
                    eps = linear(t0 + t, e0, e1, ntotal)
                    if st.randf()[0] < eps:
                        a = int(st.randi(0, NUM_ACTIONS)[0])
                    else:
                        a, _ = greedy(q[w, o, s])
                    s2 = int(next_state[s, a])
                    r = np.float32(potential[w, o, s2] - potential[w, o, s])  # Eq. 3
                    _, v2 = greedy(q[w, o, s2])
                    q[w, o, s, a] = q[w, o, s, a] + np.float32(lr) * (r + np.float32(gamma) * np.float32(v2) - q[w, o, s, a])
                    s = s2
                state[w, o, i] = s
                rng_state[w, o, i] = st.state[0]
    return q, state, rng_state


def sr_replay_learner(next_state, state, rng_state, nworld_steps, block, gamma, a0, a1, ntotal, n):
    """Replays SRLearner's "replay" layout: blocks of ``block`` steps of every walker (t-major),
    then TD(0) on the transitions in order, alpha = the schedule at the middle of the block."""
    nworld, nwalker = state.shape
    sr = np.zeros((nworld, n, n), np.float32)
    eye = np.eye(n, dtype=np.float32)
    st = Stream(rng_state.reshape(-1))
    s = state.reshape(-1).copy()
    done = 0
    while done < nworld_steps:
        m = min(block, nworld_steps - done)
        path = [s.copy()]
        for _ in range(m):
            s = next_state[s, st.randi(0, NUM_ACTIONS)]
            path.append(s.copy())
        path = np.stack(path).reshape(m + 1, nworld, nwalker)
        alpha = np.float32(a0 + (a1 - a0) * min((done + m / 2.0) / max(ntotal, 1), 1.0))
        for w in range(nworld):
            for t in range(m):
                for i in range(nwalker):
                    s0, s1 = path[t, w, i], path[t + 1, w, i]
                    sr[w, s0] += alpha * (eye[s0] + np.float32(gamma) * sr[w, s1] - sr[w, s0])  # Eq. 1
        done += m
    return sr, s.reshape(nworld, nwalker)


def distances(next_state):
    """All-pairs shortest paths by one queue-based BFS per source (the textbook loop)."""
    n = len(next_state)
    dist = np.full((n, n), -1, dtype=np.int32)
    for src in range(n):
        dist[src, src] = 0
        queue = deque([src])
        while queue:
            s = queue.popleft()
            for s2 in next_state[s]:
                if dist[src, s2] < 0:
                    dist[src, s2] = dist[src, s] + 1
                    queue.append(s2)
    return dist
