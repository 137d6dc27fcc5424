"""Step counters and linear schedules kept on the device, so that a captured CUDA graph of many
identical launches still sees the step-dependent learning rate or epsilon."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def linear_schedule(t: int, start: float, end: float, nstep: int):
    # value_t = start + (end - start) * min(t / nstep, 1)
    frac = wp.min(float(t) / float(wp.max(nstep, 1)), 1.0)
    return start + (end - start) * frac


@wp.kernel
def advance_counter(
    n: int,
    # in/out:
    step: wp.array(dtype=wp.int32),  # (1,)
):
    step[0] = step[0] + n
