"""Grid-world kernels: RNG seeding, the batched step, the uniform random walk."""

import warp as wp

from .constants import NUM_ACTIONS

wp.set_module_options({"enable_backward": False})


@wp.kernel
def init_rng_streams(
    seed: int,
    offset: int,  # index of the first element in the whole batch (a shard of learners starts at its offset)
    # out:
    rng_out: wp.array(dtype=wp.uint32),
):
    i = wp.tid()
    rng_out[i] = wp.rand_init(seed, offset + i)


@wp.kernel
def _step(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    state: wp.array2d(dtype=wp.int32),  # (nworld, nwalker)
    action: wp.array2d(dtype=wp.int32),  # (nworld, nwalker)
    # out:
    state_out: wp.array2d(dtype=wp.int32),
):
    worldid, i = wp.tid()
    state_out[worldid, i] = next_state[state[worldid, i], action[worldid, i]]


@wp.kernel
def _random_walk_step(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    nstep: int,  # steps per walker in this launch
    # in/out:
    state: wp.array2d(dtype=wp.int32),  # (nworld, nwalker): s on entry, s' on exit
    # out:
    state_prev_out: wp.array2d(dtype=wp.int32),  # the state before the last step
    rng: wp.array2d(dtype=wp.uint32),
):
    worldid, i = wp.tid()
    r = rng[worldid, i]
    s = state[worldid, i]
    s_prev = s
    for _t in range(nstep):
        a = wp.randi(r, 0, NUM_ACTIONS)  # uniform random policy
        s_prev = s
        s = next_state[s, a]
    state_prev_out[worldid, i] = s_prev
    state[worldid, i] = s
    rng[worldid, i] = r


@wp.kernel
def random_walk_record(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    nstep: int,
    # in/out:
    state: wp.array2d(dtype=wp.int32),  # (nworld, nwalker): s_0 on entry, s_nstep on exit
    rng: wp.array2d(dtype=wp.uint32),
    # out:
    path_out: wp.array2d(dtype=wp.int32),  # (nworld, (nstep + 1) * nwalker): s_t of walker i at t * nwalker + i
):
    worldid, i = wp.tid()
    nwalker = state.shape[1]
    r = rng[worldid, i]
    s = state[worldid, i]
    path_out[worldid, i] = s
    for t in range(nstep):
        a = wp.randi(r, 0, NUM_ACTIONS)  # uniform random policy
        s = next_state[s, a]
        path_out[worldid, (t + 1) * nwalker + i] = s
    state[worldid, i] = s
    rng[worldid, i] = r


# A module of its own: the jobs need the distances while they validate their config, before the
# other kernels are compiled side by side (warp_sro.base.device.preload), so this compile stays short.
@wp.kernel(module="unique")
def _distances(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    # out:
    dist_out: wp.array2d(dtype=wp.int32),  # (nstate, nstate): moves from source to state, -1 unreachable
    queue: wp.array2d(dtype=wp.int32),  # (nstate, nstate) scratch: each source's breadth-first queue
):
    # Breadth-first search from one source: d(src, s') = d(src, s) + 1 for s' = next_state[s, a]
    # first reached from s.
    src = wp.tid()
    n = next_state.shape[0]
    for s in range(n):
        dist_out[src, s] = -1
    dist_out[src, src] = 0
    queue[src, 0] = src
    head = int(0)
    tail = int(1)
    while head < tail:
        s = queue[src, head]
        head += 1
        d = dist_out[src, s] + 1
        for a in range(NUM_ACTIONS):
            t = next_state[s, a]
            if dist_out[src, t] < 0:
                dist_out[src, t] = d
                queue[src, tail] = t
                tail += 1
