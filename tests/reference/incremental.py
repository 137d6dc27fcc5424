"""NumPy references for the Incremental Successor Options kernels and stages; random draws replay
Warp's RNG (rng.py)."""

import math

import numpy as np

from .rng import Stream

NUM_ACTIONS = 5


def explore_episodes(next_state, policy, beta, nopt, start, horizon, rng_state):
    """Replays _explore_episodes: per (world, episode), one option drawn uniformly and followed
    while beta = 0 (within the horizon), then uniform random actions. Returns
    (state, state_next, primitive, option, option_steps, rng)."""
    nworld, nepisode = rng_state.shape
    state = np.zeros((nworld, nepisode, horizon), dtype=np.int32)
    state_next = np.zeros_like(state)
    primitive = np.zeros_like(state)
    option = np.full((nworld, nepisode), -1, dtype=np.int32)
    option_steps = np.zeros((nworld, nepisode), dtype=np.int32)
    rng_out = np.zeros_like(rng_state, dtype=np.uint64)
    for w in range(nworld):
        for e in range(nepisode):
            st = Stream(np.array([rng_state[w, e]]))
            s = int(start[w])
            t = 0
            if nopt > 0:
                o = int(st.randi(0, nopt)[0])
                option[w, e] = o
                while t < horizon and not beta[w, o, s]:
                    s2 = int(next_state[s, policy[w, o, s]])
                    state[w, e, t], state_next[w, e, t], primitive[w, e, t] = s, s2, 0
                    s, t = s2, t + 1
            option_steps[w, e] = t
            while t < horizon:
                s2 = int(next_state[s, int(st.randi(0, NUM_ACTIONS)[0])])
                state[w, e, t], state_next[w, e, t], primitive[w, e, t] = s, s2, 1
                s, t = s2, t + 1
            rng_out[w, e] = st.state[0]
    return state, state_next, primitive, option, option_steps, rng_out


def sr_td_transitions(sr, state, state_next, mask, gamma, alpha):
    """Eq. 1 on each world's transitions in order, whole rows at a time, skipping mask = 0."""
    sr = np.asarray(sr, dtype=np.float32).copy()
    n = sr.shape[1]
    eye = np.eye(n, dtype=np.float32)
    g, a = np.float32(gamma), np.float32(alpha)
    for w in range(sr.shape[0]):
        for s, s2, m in zip(state[w], state_next[w], mask[w]):
            if m:
                sr[w, s] = sr[w, s] + a * (eye[s] + g * sr[w, s2] - sr[w, s])
    return sr


def percentile(values, p):
    """The p-th percentile with linear interpolation between order statistics (rank p/100 (n-1))."""
    v = sorted(float(x) for x in values)
    rank = p / 100.0 * (len(v) - 1)
    lo, hi = math.floor(rank), math.ceil(rank)
    return v[lo] + (rank - lo) * (v[hi] - v[lo])


def candidate_states(l1, sr_min, sr_max, reach_threshold):
    """Reached states (l1 > threshold) strictly between the sr_min-th and sr_max-th percentiles of
    the reached states' L1 norms (bounds compared in float32, as on the device)."""
    l1 = np.asarray(l1, dtype=np.float32)
    out = np.zeros(l1.shape, dtype=bool)
    for w in range(l1.shape[0]):
        reached = [x for x in l1[w] if x > reach_threshold]
        if not reached:
            continue
        lo = np.float32(percentile(reached, sr_min))
        hi = np.float32(percentile(reached, sr_max))
        for s, x in enumerate(l1[w]):
            out[w, s] = x > reach_threshold and lo < x < hi
    return out
