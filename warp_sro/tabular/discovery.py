"""The tabular Successor Options pipeline (paper Section 3.1): SR by TD -> k-means++ on SR rows ->
sub-goals -> options by Q-learning (+ Eigen-options beside). The algorithm only; the
``warp-sro subgoals`` job (files, figures, recording) is ``warp_sro.jobs.subgoals``.

Data stays on the run's device from the SR through k-means to the options (the sub-goal
potentials are gathered there); the SR comes to the host once, as an output (``Discovery.sr``)."""

from __future__ import annotations

import dataclasses
import functools
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.kernels import grid as _kg
from warp_sro.kernels import kmeans as _kkm
from warp_sro.kernels import options as _kopt
from warp_sro.kernels import schedule as _ksched
from warp_sro.kernels import sr as _ksr
from warp_sro.tabular import eigen, gridworld
from warp_sro.tabular.kmeans import KMeansConfig, Subgoals, check_k, find_subgoals
from warp_sro.tabular.options import (
    OptionConfig,
    Options,
    exact_options,
    learn_options,
    option_quality,
    subgoal_potential,
)
from warp_sro.tabular.sr import SRConfig, exact_sr, exact_sr_on, learn_sr, sr_error


@dataclasses.dataclass
class Discovery:
    """What the pipeline found, per world (seed).

    sr: (nworld, nstate, nstate) float32; sr_error: (nworld,) relative error to the exact SR;
    subgoals: k-means result; options: SR-options; eigen_options: Eigen-options (or None);
    seconds: wall time of each stage; quality: {"sr", "eigen"}: each option set against the exact
    options of the same potentials (``options.option_quality``)."""

    sr: np.ndarray
    sr_error: np.ndarray
    subgoals: Subgoals
    options: Options
    eigen_options: Options | None
    seconds: dict
    quality: dict = dataclasses.field(default_factory=dict)


def discover(
    world: gridworld.GridWorld,
    k: int,
    sr_config: SRConfig | None = None,
    kmeans_config: KMeansConfig | None = None,
    option_config: OptionConfig | None = None,
    nworld: int = 1,
    seed: int = 0,
    device=None,
    eigen_options: bool = True,
    on_sr=None,
    on_options=None,
    progress: bool | None = None,
    stop=None,
) -> Discovery:
    """Run the pipeline for ``nworld`` independent worlds (seeds) at once, on ``device``.

    on_sr(step, sr, error) (optional), about 50 times while the SR is learnt: the SR (nworld,
    nstate, nstate) on the host and world 0's relative error to the exact SR. on_options(step, v),
    as often while the options are learnt: world 0's mean V of every option (SR-options, then
    Eigen-options). stop: a ``warp_sro.base.stop.StopToken`` (or callable) polled by the SR and option
    loops, which raise ``Interrupted``."""
    sr_config = sr_config or SRConfig()
    option_config = option_config or OptionConfig()
    dev = _device.get(device)
    check_k(k, world.nstate)
    # Work that needs only the map runs beside the SR's learning: the exact SR (I - gamma P)^-1, for
    # the SR's error, on a GPU by Warp kernels queued before the SR's (milliseconds there), on the
    # CPU by LAPACK in a thread (faster than a kernel there; LAPACK releases the GIL); and the
    # Laplacian's eigenvectors, for Eigen-options, in a thread. The same calls in the same process,
    # so the same bits.
    host = ThreadPoolExecutor(max_workers=2, thread_name_prefix="warp_sro_host")
    if dev.is_cuda:
        exact_d = exact_sr_on(world, sr_config.gamma, dev)
        exact_sr_of = functools.cache(exact_d.numpy)  # read to the host once, when first needed
    else:
        exact_sr_of = host.submit(exact_sr, world, sr_config.gamma).result
    eigen_potential = host.submit(eigen.eigen_potentials, world, k) if eigen_options else None
    host.shutdown(wait=False)  # the two run to their end; nothing else is queued
    seconds = {}

    def log_sr(step, sr):
        psi = sr.numpy()
        on_sr(step, psi, float(sr_error(psi[0], exact_sr_of())))

    t = time.perf_counter()
    log_every = max(sr_config.steps // 50, 1) if on_sr is not None else 0
    sr_d = learn_sr(world, sr_config, nworld, seed, dev, log_every=log_every,
                    on_log=log_sr if on_sr is not None else None, progress=progress, stop=stop)
    seconds["sr"] = time.perf_counter() - t
    sr = sr_d.numpy().copy()  # an output (sr.npy, the error): the SR's one trip to the host
    err = sr_error(sr, exact_sr_of())

    t = time.perf_counter()
    subgoals = find_subgoals(sr_d, k, kmeans_config, seed)  # k-means and the sub-goals on the SR's device
    seconds["kmeans"] = time.perf_counter() - t

    # The potentials (nworld, k [+ k], nstate) on the device: psi_g gathered from the SR, then the
    # eigenvectors (computed on the host from the map) beside them.
    psi_g = subgoal_potential(sr_d, subgoals.states)
    if eigen_options:
        eig = np.ascontiguousarray(np.broadcast_to(eigen_potential.result(), (nworld, k, world.nstate)),
                                   dtype=np.float32)
        potential = wp.empty((nworld, k + eig.shape[1], world.nstate), dtype=float, device=dev)
        wp.copy(potential[:, :k], psi_g)
        wp.copy(potential[:, k:], wp.array(eig, dtype=float, device=dev))
    else:
        potential = psi_g

    def log_opt(step, learner):
        on_options(step, learner.q.numpy().max(axis=-1).mean(axis=-1)[0])  # V(s) = max_a Q(s, a), mean over s

    t = time.perf_counter()
    nsteps = -(-option_config.steps_for(world.nstate) // option_config.walkers)
    opts = learn_options(world, potential, option_config, seed, dev, progress=progress,
                         on_log=log_opt if on_options is not None else None,
                         log_every=max(nsteps // 50, 1) if on_options is not None else 0, stop=stop)
    seconds["options"] = time.perf_counter() - t
    sr_opts = _slice(opts, 0, k)
    eig_opts = _slice(opts, k, potential.shape[1]) if eigen_options else None
    # The learnt options against the exact ones (value iteration on the same potentials).
    t = time.perf_counter()
    # On the run's device: value iteration and the options' lengths are Warp kernels there.
    exact = opts if option_config.solver == "exact" else exact_options(world, opts.potential, option_config.gamma,
                                                                       device=dev)
    quality = {"sr": option_quality(world, sr_opts, _slice(exact, 0, k), dev)}
    if eigen_options:
        quality["eigen"] = option_quality(world, eig_opts, _slice(exact, k, potential.shape[1]), dev)
    seconds["option_quality"] = time.perf_counter() - t
    return Discovery(sr, err, subgoals, sr_opts, eig_opts, seconds, quality)


def _slice(o: Options, a: int, b: int) -> Options:
    return Options(o.q[:, a:b], o.policy[:, a:b], o.beta[:, a:b], o.potential[:, a:b])


def eigen_subgoals(options: Options) -> np.ndarray:
    """Where each eigen-option heads: the state maximising its potential, (nworld, nopt)."""
    return options.potential.argmax(axis=-1).astype(np.int32)


def central_state(world: gridworld.GridWorld) -> int:
    """The free cell nearest the middle of the map (the default state of the SR figure)."""
    mid = (np.array(world.shape) - 1) / 2.0
    return int(np.argmin(((world.cells - mid) ** 2).sum(axis=1)))




def kernel_modules(k: int) -> list:
    """The Warp modules ``discover`` launches for option sets of ``k`` options (the walk, the SR,
    k-means++ and its assignment specialised for k centres, option learning and value iteration),
    for ``device.preload``."""
    return [wp.get_module(m.__name__) for m in (_kg, _ksr, _kkm, _kopt, _ksched)] + [_kkm.assign_kernel(k).module]
