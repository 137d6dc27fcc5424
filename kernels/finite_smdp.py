"""SMDP Q-learning with intra-option updates on a finite environment's own model (any number of
states and actions, the environment's rewards and terminations, deterministic or stochastic
transitions), batched over independent learners.

A learner l is one (method, seed, start). Its choices are the A primitive actions (c < A) and the
options of its option set (c = A + o, o < nopt[l]), option o choosable at s where beta_o(s) = 0. The
model gives for each (s, a) M successors: next state, cumulative probability, reward and whether
the episode ends there; with M = 1 (a deterministic env) no draw is made, with M > 1 one uniform draw
picks the successor, u < cum[s, a, m] for the first m. Ties of the greedy choice go to the lowest
index. Every target uses Q as it was before the step's updates.
"""

import warp as wp

from .schedule import linear_schedule
from .smdp import Learners  # the same per-learner state as the grids' SMDP learners

wp.set_module_options({"enable_backward": False})

SCHEME_UNIFORM = wp.constant(0)
SCHEME_NU = wp.constant(1)
SCHEME_AE = wp.constant(2)
# Offset of the evaluation's own RNG stream: rand_init(rng state of the learner, EVAL_STREAM).
EVAL_STREAM = wp.constant(0x6576616C)


@wp.struct
class Model:
    succ: wp.array3d(dtype=wp.int32)  # (S, A, M) next states
    cum: wp.array3d(dtype=float)  # (S, A, M) cumulative probabilities (the last of each (s, a) is 1)
    reward: wp.array3d(dtype=float)  # (S, A, M) reward of the transition
    ends: wp.array3d(dtype=wp.int32)  # (S, A, M) 1: the episode terminates on this transition


@wp.struct
class Tasks:
    start: wp.array(dtype=wp.int32)  # (L,) start state of each episode
    optset: wp.array(dtype=wp.int32)  # (L,) option set of the learner (ignored when nopt = 0)
    nopt: wp.array(dtype=wp.int32)  # (L,) number of options
    scheme: wp.array(dtype=wp.int32)  # (L,) exploration scheme: uniform, NU or AE
    ratio: wp.array(dtype=float)  # (L,) e of options : actions = 1 : e (NU, AE)


@wp.struct
class Options:
    policy: wp.array3d(dtype=wp.int32)  # (nset, K, S) pi_o(s)
    beta: wp.array3d(dtype=wp.int32)  # (nset, K, S) 1 where option o terminates
    size_ratio: wp.array2d(dtype=float)  # (nset, K) cluster size / mean cluster size (AE)


@wp.struct
class Params:
    gamma: float
    lr: float
    eps_start: float
    eps_end: float
    eps_steps: int  # length of the linear epsilon schedule
    train_horizon: int  # an episode is cut (and restarted) after this many steps
    max_option_steps: int  # an option is cut after this many steps
    nactions: int  # A
    nsucc: int  # M: successors per (s, a); 1 draws nothing


@wp.func
def successor(model: Model, s: int, a: int, nsucc: int, r: wp.uint32):
    # The successor m of (s, a): with M > 1 one draw u, the first m with u < cum[s, a, m]; with M = 1,
    # m = 0 and no draw. Returns (m, the RNG state after).
    m = int(0)
    if nsucc > 1:
        u = wp.randf(r)
        m = nsucc - 1
        found = int(0)
        for j in range(nsucc):
            if found == 0 and u < model.cum[s, a, j]:
                m = j
                found = 1
    return m, r


@wp.func
def best_value(q: wp.array3d(dtype=float), l: int, opts: Options, set_id: int, nopt: int, nactions: int, s: int):
    # max_c Q(s, c) over the actions and the options choosable at s
    v = q[l, s, 0]
    for c in range(1, nactions):
        v = wp.max(v, q[l, s, c])
    for o in range(nopt):
        if opts.beta[set_id, o, s] == 0:
            v = wp.max(v, q[l, s, nactions + o])
    return v


@wp.func
def greedy(q: wp.array3d(dtype=float), l: int, opts: Options, set_id: int, nopt: int, nactions: int, s: int):
    # argmax_c Q(s, c) over the choosable choices, the lowest index on ties
    best = int(0)
    v = q[l, s, 0]
    for c in range(1, nactions):
        if q[l, s, c] > v:
            v = q[l, s, c]
            best = c
    for o in range(nopt):
        if opts.beta[set_id, o, s] == 0 and q[l, s, nactions + o] > v:
            v = q[l, s, nactions + o]
            best = nactions + o
    return best


@wp.func
def explore(u: float, weight: float, opts: Options, set_id: int, nopt: int, nactions: int, s: int):
    # A choice with weight e per action and 1 per choosable option (options : actions = 1 : e): the
    # first whose cumulative weight exceeds u * total.
    total = float(nactions) * weight
    for o in range(nopt):
        if opts.beta[set_id, o, s] == 0:
            total += 1.0
    target = u * total
    acc = float(0.0)
    pick = int(nactions - 1)
    found = int(0)
    for c in range(nactions + nopt):
        w = weight
        if c >= nactions:
            w = wp.where(opts.beta[set_id, c - nactions, s] == 0, 1.0, 0.0)
        acc += w
        if found == 0 and w > 0.0 and acc > target:
            pick = c
            found = 1
    return pick


@wp.kernel
def finite_train(
    # in:
    model: Model,
    tasks: Tasks,
    opts: Options,
    params: Params,
    t0: int,  # primitive steps taken before this launch (the epsilon schedule's clock)
    nstep: int,  # primitive steps of every learner in this launch
    # in/out:
    ln: Learners,
):
    l = wp.tid()
    A = params.nactions
    nopt = tasks.nopt[l]
    set_id = tasks.optset[l]
    r = ln.rng[l]
    s = ln.state[l]
    o = ln.option[l]
    s0 = ln.opt_start[l]
    ret = ln.opt_return[l]
    disc = ln.opt_discount[l]
    tau = ln.opt_steps[l]
    ep = ln.episode_steps[l]
    last = ln.last_option[l]
    decisions = ln.decisions[l]
    picks = ln.option_picks[l]
    gamma = params.gamma
    lr = params.lr
    for t in range(nstep):
        # --- choose, when no option is executing: epsilon-greedy over actions + choosable options
        a = int(0)
        first_step = False
        if o < 0:
            eps = linear_schedule(t0 + t, params.eps_start, params.eps_end, params.eps_steps)
            c = int(0)
            if wp.randf(r) < eps:
                weight = float(1.0)
                scheme = tasks.scheme[l]
                if scheme == SCHEME_NU:
                    weight = tasks.ratio[l]
                elif scheme == SCHEME_AE:
                    weight = tasks.ratio[l]
                    if last >= 0:
                        weight = tasks.ratio[l] * opts.size_ratio[set_id, last]
                c = explore(wp.randf(r), weight, opts, set_id, nopt, A, s)
            else:
                c = greedy(ln.q, l, opts, set_id, nopt, A, s)
            decisions += 1
            if c >= A:
                o = c - A
                first_step = True
                picks += 1
                s0 = s
                ret = 0.0
                disc = 1.0
                tau = 0
                last = o
            else:
                a = c
        if o >= 0:
            a = opts.policy[set_id, o, s]
        # --- one primitive step of the model
        m, r = successor(model, s, a, params.nsucc, r)
        s_next = model.succ[s, a, m]
        reward = model.reward[s, a, m]
        end = model.ends[s, a, m] == 1
        wp.atomic_add(ln.visits, l, s_next, 1)
        # targets from Q as before this step's updates
        v_next = float(0.0)
        if not end:
            v_next = best_value(ln.q, l, opts, set_id, nopt, A, s_next)
        # Intra-option updates first read U(s', k) = (1 - beta_k(s')) Q(s', k) + beta_k(s') max_c Q(s', c)
        # for every option k executing at s (beta_k(s) = 0) whose policy takes a, then write
        # Q(s, k) += lr * (r + gamma * U(s', k) - Q(s, k)); the executing option's first step is left
        # to its SMDP update. Q(s, a) += lr * (r + gamma * max_c Q(s', c) - Q(s, a)).
        for k in range(nopt):
            if opts.beta[set_id, k, s] == 0 and opts.policy[set_id, k, s] == a and not (first_step and k == o):
                uk = v_next
                if not end and opts.beta[set_id, k, s_next] == 0:
                    uk = ln.q[l, s_next, A + k]
                ln.q[l, s, A + k] = ln.q[l, s, A + k] + lr * (reward + gamma * uk - ln.q[l, s, A + k])
        ln.q[l, s, a] = ln.q[l, s, a] + lr * (reward + gamma * v_next - ln.q[l, s, a])
        ep += 1
        cut = ep >= params.train_horizon
        # --- the executing option: accumulate, and at termination the SMDP update
        if o >= 0:
            ret = ret + disc * reward
            disc = disc * gamma
            tau += 1
            if end or cut or opts.beta[set_id, o, s_next] == 1 or tau >= params.max_option_steps:
                # Q(s0, o) += lr * (R + gamma^tau max_c Q(s', c) - Q(s0, o))
                ln.q[l, s0, A + o] = ln.q[l, s0, A + o] + lr * (ret + disc * v_next - ln.q[l, s0, A + o])
                o = -1
        s = s_next
        if end or cut:
            s = tasks.start[l]
            ep = 0
            o = -1
    ln.state[l] = s
    ln.option[l] = o
    ln.rng[l] = r
    ln.opt_start[l] = s0
    ln.opt_return[l] = ret
    ln.opt_discount[l] = disc
    ln.opt_steps[l] = tau
    ln.episode_steps[l] = ep
    ln.last_option[l] = last
    ln.decisions[l] = decisions
    ln.option_picks[l] = picks


@wp.kernel
def finite_evaluate(
    # in:
    model: Model,
    tasks: Tasks,
    opts: Options,
    params: Params,
    q: wp.array3d(dtype=float),  # (L, S, A + K)
    rng: wp.array(dtype=wp.uint32),  # (L,) the learners' training RNG states (read only)
    horizon: int,  # primitive steps at most
    # out:
    return_out: wp.array(dtype=float),  # (L,) discounted return of the greedy policy, sum gamma^t r_t
    total_out: wp.array(dtype=float),  # (L,) its undiscounted return, sum r_t (the env's own score)
    steps_out: wp.array(dtype=wp.int32),  # (L,) primitive steps taken (horizon if the episode did not end)
):
    # The greedy policy from the start; options run to termination or to the cap. Stochastic
    # successors draw from the evaluation's own stream, rand_init(rng[l], EVAL_STREAM): the training
    # stream is not advanced.
    l = wp.tid()
    A = params.nactions
    nopt = tasks.nopt[l]
    set_id = tasks.optset[l]
    s = tasks.start[l]
    r = wp.rand_init(wp.int32(rng[l]), EVAL_STREAM)
    o = int(-1)
    tau = int(0)
    g = float(0.0)
    total = float(0.0)
    discount = float(1.0)
    taken = horizon
    for t in range(horizon):
        a = int(0)
        if o < 0:
            c = greedy(q, l, opts, set_id, nopt, A, s)
            if c >= A:
                o = c - A
                tau = 0
            else:
                a = c
        if o >= 0:
            a = opts.policy[set_id, o, s]
        m, r = successor(model, s, a, params.nsucc, r)
        g += discount * model.reward[s, a, m]
        total += model.reward[s, a, m]
        discount *= params.gamma
        tau += 1
        if model.ends[s, a, m] == 1:
            taken = t + 1
            break
        s = model.succ[s, a, m]
        if o >= 0:
            if opts.beta[set_id, o, s] == 1 or tau >= params.max_option_steps:
                o = -1
    return_out[l] = g
    total_out[l] = total
    steps_out[l] = taken
