"""Incremental Successor Options kernels (paper Section 3.2, Algorithm 1): finite-horizon
exploration episodes that mix the current options with primitive actions, the SR L1 norm of each
state, and the candidate-state mask."""

import warp as wp

from .constants import NUM_ACTIONS

wp.set_module_options({"enable_backward": False})



@wp.kernel
def _explore_episodes(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    option_policy: wp.array3d(dtype=wp.int32),  # (nworld, nopt, nstate) greedy action of each option
    option_beta: wp.array3d(dtype=wp.int32),  # (nworld, nopt, nstate) 1 where the option terminates
    nopt: int,  # options in use (0: primitive actions only; the arrays then hold a dummy option)
    start: wp.array(dtype=wp.int32),  # (nworld,) start state of every episode
    horizon: int,
    # in/out:
    rng: wp.array2d(dtype=wp.uint32),  # (nworld, nepisode)
    # out:
    state_out: wp.array3d(dtype=wp.int32),  # (nworld, nepisode, horizon) s_t
    state_next_out: wp.array3d(dtype=wp.int32),  # (nworld, nepisode, horizon) s_{t+1}
    primitive_out: wp.array3d(dtype=wp.int32),  # (nworld, nepisode, horizon) 1 on primitive steps
    option_out: wp.array2d(dtype=wp.int32),  # (nworld, nepisode) option run first (-1: none)
    option_steps_out: wp.array2d(dtype=wp.int32),  # (nworld, nepisode) steps spent inside it
):
    # One thread per (world, episode). As in the authors' code, an episode opens with one option
    # drawn uniformly and run until beta = 1 (or the horizon), then takes uniform random primitive
    # actions until the horizon. Option steps use up the horizon like any other step.
    w, e = wp.tid()
    r = rng[w, e]
    s = start[w]
    t = int(0)
    o = int(-1)
    if nopt > 0:
        o = wp.randi(r, 0, nopt)
        while t < horizon and option_beta[w, o, s] == 0:
            s_next = next_state[s, option_policy[w, o, s]]
            state_out[w, e, t] = s
            state_next_out[w, e, t] = s_next
            primitive_out[w, e, t] = 0
            s = s_next
            t += 1
    option_out[w, e] = o
    option_steps_out[w, e] = t
    while t < horizon:
        a = wp.randi(r, 0, NUM_ACTIONS)  # uniform random policy
        s_next = next_state[s, a]
        state_out[w, e, t] = s
        state_next_out[w, e, t] = s_next
        primitive_out[w, e, t] = 1
        s = s_next
        t += 1
    rng[w, e] = r


@wp.kernel
def _sr_l1_norm(
    # in:
    sr: wp.array3d(dtype=float),  # (nworld, nstate, nstate)
    # out:
    l1_out: wp.array2d(dtype=float),  # (nworld, nstate)
):
    # |psi(s)|_1 = sum_j |psi[s, j]|
    w, s = wp.tid()
    total = float(0.0)
    for j in range(sr.shape[2]):
        total += wp.abs(sr[w, s, j])
    l1_out[w, s] = total


@wp.kernel
def _candidate_mask(
    # in:
    l1: wp.array2d(dtype=float),  # (nworld, nstate)
    reach_threshold: float,
    sr_min: wp.array(dtype=float),  # (nworld,) SR_min as an L1 value (the percentile, per world)
    sr_max: wp.array(dtype=float),  # (nworld,)
    # out:
    candidate_out: wp.array2d(dtype=wp.int32),  # (nworld, nstate)
):
    # GetCandidateStates: reached states with SR_min < |psi(s)|_1 < SR_max
    w, s = wp.tid()
    v = l1[w, s]
    candidate_out[w, s] = wp.where(v > reach_threshold and v > sr_min[w] and v < sr_max[w], 1, 0)
