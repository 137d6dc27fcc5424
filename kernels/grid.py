"""Grid-world kernels: RNG seeding, the batched step, the uniform random walk."""

import warp as wp

wp.set_module_options({"enable_backward": False})

NUM_ACTIONS = wp.constant(5)


@wp.kernel
def _init_rng(
    seed: int,
    # out:
    rng_out: wp.array(dtype=wp.uint32),
):
    i = wp.tid()
    rng_out[i] = wp.rand_init(seed, i)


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
    # in/out:
    state: wp.array2d(dtype=wp.int32),  # (nworld, nwalker): s on entry, s' on exit
    # out:
    state_prev_out: wp.array2d(dtype=wp.int32),  # s
    rng: wp.array2d(dtype=wp.uint32),
):
    worldid, i = wp.tid()
    r = rng[worldid, i]
    a = wp.randi(r, 0, NUM_ACTIONS)  # uniform random policy
    s = state[worldid, i]
    state_prev_out[worldid, i] = s
    state[worldid, i] = next_state[s, a]
    rng[worldid, i] = r
