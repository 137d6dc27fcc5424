"""Successor-representation kernels."""

import warp as wp

from .constants import NUM_ACTIONS
from .schedule import linear_schedule

wp.set_module_options({"enable_backward": False})



@wp.kernel
def _sr_td_walk(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    state_in: wp.array2d(dtype=wp.int32),  # (nworld, nwalker) walker states s
    rng_in: wp.array2d(dtype=wp.uint32),  # (nworld, nwalker) walker RNG states
    step: wp.array(dtype=wp.int32),  # (1,) walker steps taken before this launch
    nstep_launch: int,  # steps each walker takes in this launch
    walkers_per_thread: int,
    gamma: float,
    alpha_start: float,
    alpha_end: float,
    nstep_total: int,  # length of the linear alpha schedule
    # in/out:
    sr: wp.array3d(dtype=float),  # psi (nworld, nstate, nstate)
    # out:
    state_out: wp.array2d(dtype=wp.int32),
    rng_out: wp.array2d(dtype=wp.uint32),
):
    # Thread (world, walker group, column j): parallel over the row being updated. Every thread of
    # a group replays the same walks (same RNG), so column j of psi is owned by one thread per
    # group; with one group per world (walkers_per_thread = nwalker) the update has no races.
    worldid, group, j = wp.tid()
    nwalker = state_in.shape[1]
    t0 = step[0]
    for k in range(walkers_per_thread):
        i = group * walkers_per_thread + k
        if i < nwalker:
            s = state_in[worldid, i]
            r = rng_in[worldid, i]
            for t in range(nstep_launch):
                alpha = linear_schedule(t0 + t, alpha_start, alpha_end, nstep_total)
                a = wp.randi(r, 0, NUM_ACTIONS)  # uniform random policy
                s_next = next_state[s, a]
                onehot = wp.where(j == s, 1.0, 0.0)
                # Eq. 1: psi[s, j] += alpha * (1[s == j] + gamma * psi[s', j] - psi[s, j])
                delta = alpha * (onehot + gamma * sr[worldid, s_next, j] - sr[worldid, s, j])
                wp.atomic_add(sr, worldid, s, j, delta)
                s = s_next
            if j == 0:
                state_out[worldid, i] = s
                rng_out[worldid, i] = r


@wp.kernel
def _sr_td_transitions(
    # in:
    state: wp.array2d(dtype=wp.int32),  # (nworld, ntrans) s of each recorded transition, in order
    state_next: wp.array2d(dtype=wp.int32),  # (nworld, ntrans) s'
    mask: wp.array2d(dtype=wp.int32),  # (nworld, ntrans) 1: update on this transition, 0: skip it
    gamma: float,
    alpha: float,
    columns_per_thread: int,
    # in/out:
    sr: wp.array3d(dtype=float),  # psi (nworld, nstate, nstate)
):
    # Thread (world, block of columns) replays the world's transitions in order and updates only
    # its own columns j of psi, so the update is race-free and deterministic on every device
    # (one column per thread on a GPU; one block of all columns per world on the CPU, for locality).
    worldid, block = wp.tid()
    nstate = sr.shape[2]
    j0 = block * columns_per_thread
    j1 = wp.min(j0 + columns_per_thread, nstate)
    for t in range(state.shape[1]):
        if mask[worldid, t] != 0:
            s = state[worldid, t]
            s_next = state_next[worldid, t]
            for j in range(j0, j1):
                onehot = wp.where(j == s, 1.0, 0.0)
                # Eq. 1: psi[s, j] += alpha * (1[s == j] + gamma * psi[s', j] - psi[s, j])
                sr[worldid, s, j] = sr[worldid, s, j] + alpha * (onehot + gamma * sr[worldid, s_next, j] - sr[worldid, s, j])


@wp.kernel
def _exact_sr_sweep(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    sr_in: wp.array2d(dtype=wp.float64),  # (nstate, nstate): psi_k
    gamma: wp.float64,
    # out:
    sr_out: wp.array2d(dtype=wp.float64),  # (nstate, nstate): psi_{k+1}
):
    # One Jacobi sweep of psi = I + gamma P psi for the uniform random walk over the 5 actions:
    # psi_{k+1}[s, j] = [s == j] + gamma / 5 sum_a psi_k[next_state[s, a], j].
    s, j = wp.tid()
    total = wp.float64(0.0)
    for a in range(NUM_ACTIONS):
        total += sr_in[next_state[s, a], j]
    eye = wp.float64(0.0)
    if s == j:
        eye = wp.float64(1.0)
    sr_out[s, j] = eye + gamma * total / wp.float64(NUM_ACTIONS)
