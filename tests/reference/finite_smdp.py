"""NumPy reference of kernels/finite_smdp.py: SMDP Q-learning with intra-option updates on a finite
model, one learner at a time, replaying the kernel's RNG draws (per decision randf for epsilon, then
randf to explore; per step a randf for the successor when M > 1), in float32 as the kernel computes."""

import numpy as np

from reference.rng import Stream, rand_init
from reference.smdp import linear32

F = np.float32
EVAL_STREAM = 0x6576616C
NU, AE = 1, 2


def successor(cum, s, a, nsucc, u):
    if nsucc == 1:
        return 0
    for j in range(nsucc):
        if u < cum[s, a, j]:
            return j
    return nsucc - 1


def best_value(q, beta, nopt, A, s):
    v = q[s, 0]
    for c in range(1, A):
        v = max(v, q[s, c])
    for o in range(nopt):
        if beta[o, s] == 0:
            v = max(v, q[s, A + o])
    return F(v)


def greedy(q, beta, nopt, A, s):
    best, v = 0, q[s, 0]
    for c in range(1, A):
        if q[s, c] > v:
            best, v = c, q[s, c]
    for o in range(nopt):
        if beta[o, s] == 0 and q[s, A + o] > v:
            best, v = A + o, q[s, A + o]
    return best


def explore(u, weight, beta, nopt, A, s):
    total = F(A) * F(weight)
    for o in range(nopt):
        if beta[o, s] == 0:
            total = F(total + F(1.0))
    target = F(u * total)
    acc = F(0.0)
    for c in range(A + nopt):
        w = F(weight) if c < A else (F(1.0) if beta[c - A, s] == 0 else F(0.0))
        acc = F(acc + w)
        if w > 0 and acc > target:
            return c
    return A - 1


def train(model, start, policy, beta, size_ratio, nopt, scheme, ratio, p, rng_state, q, nstep, t0=0):
    """One learner's ``nstep`` steps from a fresh state at ``start`` (q (S, A + K) float32, updated in
    place); returns the RNG state after."""
    succ, cum, reward, ends = model
    A, M = p["nactions"], p["nsucc"]
    g, lr = F(p["gamma"]), F(p["lr"])
    r = Stream([rng_state])
    s, o, s0, ret, disc, tau, ep, last = start, -1, 0, F(0), F(1), 0, 0, -1
    for t in range(nstep):
        a, first = 0, False
        if o < 0:
            eps = linear32(t0 + t, p["eps_start"], p["eps_end"], p["eps_steps"])
            if r.randf()[0] < eps:
                weight = F(1.0)
                if scheme == NU:
                    weight = F(ratio)
                elif scheme == AE:
                    weight = F(ratio) if last < 0 else F(F(ratio) * size_ratio[last])
                c = explore(r.randf()[0], weight, beta, nopt, A, s)
            else:
                c = greedy(q, beta, nopt, A, s)
            if c >= A:
                o, first, s0, ret, disc, tau, last = c - A, True, s, F(0), F(1), 0, c - A
            else:
                a = c
        if o >= 0:
            a = int(policy[o, s])
        u = r.randf()[0] if M > 1 else F(0)
        m = successor(cum, s, a, M, u)
        s2, rew, end = int(succ[s, a, m]), F(reward[s, a, m]), bool(ends[s, a, m])
        v = F(0) if end else best_value(q, beta, nopt, A, s2)
        for k in range(nopt):
            if beta[k, s] == 0 and policy[k, s] == a and not (first and k == o):
                uk = v if (end or beta[k, s2] != 0) else q[s2, A + k]
                q[s, A + k] = F(q[s, A + k] + lr * F(rew + g * uk - q[s, A + k]))
        q[s, a] = F(q[s, a] + lr * F(rew + g * v - q[s, a]))
        ep += 1
        cut = ep >= p["train_horizon"]
        if o >= 0:
            ret = F(ret + disc * rew)
            disc = F(disc * g)
            tau += 1
            if end or cut or beta[o, s2] == 1 or tau >= p["max_option_steps"]:
                q[s0, A + o] = F(q[s0, A + o] + lr * F(ret + disc * v - q[s0, A + o]))
                o = -1
        s = s2
        if end or cut:
            s, ep, o = start, 0, -1
    return int(r.state[0])


def evaluate(model, start, policy, beta, nopt, p, q, rng_state, horizon):
    """(discounted return, undiscounted return, steps) of the greedy policy from ``start``."""
    succ, cum, reward, ends = model
    A, M = p["nactions"], p["nsucc"]
    r = Stream(rand_init(np.int32(np.uint32(rng_state).astype(np.int32)), EVAL_STREAM)[None])
    s, o, tau, gsum, total, disc = start, -1, 0, F(0), F(0), F(1)
    for t in range(horizon):
        a = 0
        if o < 0:
            c = greedy(q, beta, nopt, A, s)
            if c >= A:
                o, tau = c - A, 0
            else:
                a = c
        if o >= 0:
            a = int(policy[o, s])
        u = r.randf()[0] if M > 1 else F(0)
        m = successor(cum, s, a, M, u)
        gsum = F(gsum + disc * F(reward[s, a, m]))
        total = F(total + F(reward[s, a, m]))
        disc = F(disc * F(p["gamma"]))
        tau += 1
        if ends[s, a, m]:
            return gsum, total, t + 1
        s = int(succ[s, a, m])
        if o >= 0 and (beta[o, s] == 1 or tau >= p["max_option_steps"]):
            o = -1
    return gsum, total, horizon
