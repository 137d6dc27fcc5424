"""Option kernels: batched tabular Q-learning on the pseudo-reward (Eq. 3), greedy policies and
termination."""

import warp as wp

from .constants import NUM_ACTIONS
from .schedule import linear_schedule

wp.set_module_options({"enable_backward": False})



@wp.func
def greedy(q: wp.array4d(dtype=float), w: int, o: int, s: int):
    # argmax_a Q(s, a), ties to the lowest action index; returns (a, max_a Q(s, a)).
    best_a = int(0)
    best = q[w, o, s, 0]
    for a in range(1, NUM_ACTIONS):
        v = q[w, o, s, a]
        if v > best:
            best = v
            best_a = a
    return best_a, best


@wp.kernel
def _option_q_learning(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    potential: wp.array3d(dtype=float),  # (nworld, nopt, nstate): psi_g (SR row of the sub-goal)
    step: wp.array(dtype=wp.int32),  # (1,) steps taken before this launch
    nstep_launch: int,
    gamma: float,
    lr: float,
    eps_start: float,
    eps_end: float,
    nstep_total: int,  # length of the linear epsilon schedule
    # in/out:
    q: wp.array4d(dtype=float),  # (nworld, nopt, nstate, 5)
    state: wp.array3d(dtype=wp.int32),  # (nworld, nopt, nwalker)
    rng: wp.array3d(dtype=wp.uint32),  # (nworld, nopt, nwalker)
):
    # One thread per (world, option, walker): an epsilon-greedy walk without resets.
    w, o, i = wp.tid()
    s = state[w, o, i]
    r = rng[w, o, i]
    t0 = step[0]
    for t in range(nstep_launch):
        eps = linear_schedule(t0 + t, eps_start, eps_end, nstep_total)
        a = int(0)
        if wp.randf(r) < eps:
            a = wp.randi(r, 0, NUM_ACTIONS)
        else:
            a, _v = greedy(q, w, o, s)
        s_next = next_state[s, a]
        # Eq. 3: r(s, a, s') = psi_g[s'] - psi_g[s]
        reward = potential[w, o, s_next] - potential[w, o, s]
        _a, v_next = greedy(q, w, o, s_next)
        # Q(s, a) += lr * (r + gamma * max_a' Q(s', a') - Q(s, a))
        q[w, o, s, a] = q[w, o, s, a] + lr * (reward + gamma * v_next - q[w, o, s, a])
        s = s_next
    state[w, o, i] = s
    rng[w, o, i] = r


@wp.kernel
def _option_policy(
    # in:
    q: wp.array4d(dtype=float),  # (nworld, nopt, nstate, 5)
    # out:
    policy_out: wp.array3d(dtype=wp.int32),  # (nworld, nopt, nstate) greedy action
    beta_out: wp.array3d(dtype=wp.int32),  # (nworld, nopt, nstate) 1 where the option terminates
):
    w, o, s = wp.tid()
    a, v = greedy(q, w, o, s)
    policy_out[w, o, s] = a
    # Termination: beta(s) = 1 where V(s) = max_a Q(s, a) <= 0 (and where the greedy action is no-op)
    beta_out[w, o, s] = wp.where(v <= 0.0 or a == 0, 1, 0)


@wp.kernel
def _exact_option_sweep(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    potential: wp.array2d(dtype=wp.float64),  # (nrow, nstate): phi, one option per row
    v_in: wp.array2d(dtype=wp.float64),  # (nrow, nstate): V of the last sweep
    gamma: wp.float64,
    # out:
    q_out: wp.array3d(dtype=wp.float64),  # (nrow, nstate, 5)
    v_out: wp.array2d(dtype=wp.float64),  # (nrow, nstate): max_a of q_out
    changed_out: wp.array(dtype=wp.int32),  # (1,): set to 1 where V moved (the caller zeroes it)
):
    # One sweep of value iteration on Eq. 3's reward: Q(s, a) = (phi[s'] - phi[s]) + gamma V(s'),
    # s' = next_state[s, a], in float64 and in NumPy's order of operations (the same bits on the CPU).
    row, s = wp.tid()
    best = wp.float64(0.0)
    for a in range(NUM_ACTIONS):
        sn = next_state[s, a]
        reward = potential[row, sn] - potential[row, s]
        discounted = gamma * v_in[row, sn]
        q = reward + discounted
        q_out[row, s, a] = q
        if a == 0 or q > best:
            best = q
    v_out[row, s] = best
    if best != v_in[row, s]:
        changed_out[0] = 1


@wp.kernel
def _option_lengths(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    policy: wp.array2d(dtype=wp.int32),  # (nrow, nstate): greedy action of each option
    beta: wp.array2d(dtype=wp.int32),  # (nrow, nstate): 1 where the option stops
    max_steps: int,
    # out:
    steps_out: wp.array2d(dtype=wp.int32),  # (nrow, nstate): primitive steps from each start until beta = 1
    ends_out: wp.array2d(dtype=wp.int32),  # (nrow, nstate): 1 where it stopped within max_steps
):
    # Follow option `row` greedily from start state `s` until beta = 1 (at most max_steps moves).
    row, s = wp.tid()
    state = s
    n = int(0)
    while n < max_steps and beta[row, state] == 0:
        state = next_state[state, policy[row, state]]
        n += 1
    steps_out[row, s] = n
    ends_out[row, s] = wp.where(beta[row, state] == 1, 1, 0)
