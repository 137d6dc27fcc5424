"""The tabular Successor Options pipeline (paper Section 3.1): SR by TD -> k-means++ on SR rows ->
sub-goals -> options by Q-learning, with the peers' options beside (``PEERS``: Eigen-options,
covering options, betweenness and random sub-goals, or a method of your own). The algorithm only;
the ``warp-sro subgoals`` job (files, figures, recording) is ``warp_sro.jobs.subgoals``.

A peer is one ``Peer`` in ``PEERS``: from the map (and a seed, where it draws) it gives either
potentials phi (nworld, k, nstate), whose options follow the pseudo-reward phi[s'] - phi[s] as
Eigen-options do, or sub-goal states (nworld, k), whose options follow the learnt SR's rows psi_g
exactly as SR-options do (so a comparison isolates where the sub-goals are). Its options are learnt
in the same batch as the SR-options and measured against the exact ones the same way.

Data stays on the run's device from the SR through k-means to the options (the sub-goal
potentials are gathered there); the SR comes to the host once, as an output (``Discovery.sr``)."""

from __future__ import annotations

import dataclasses
import functools
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.kernels import grid as _kg
from warp_sro.kernels import kmeans as _kkm
from warp_sro.kernels import options as _kopt
from warp_sro.kernels import schedule as _ksched
from warp_sro.kernels import sr as _ksr
from warp_sro.tabular import eigen, gridworld
from warp_sro.tabular.betweenness import betweenness_subgoals
from warp_sro.tabular.covering import covering_potentials
from warp_sro.tabular.kmeans import KMeansConfig, Subgoals, check_k, find_subgoals
from warp_sro.tabular.options import (
    OptionConfig,
    Options,
    exact_options,
    learn_options,
    option_quality,
    subgoal_potential,
)
from warp_sro.tabular.random_subgoals import random_subgoals
from warp_sro.tabular.sr import SRConfig, exact_sr, exact_sr_on, learn_sr, sr_error


@dataclasses.dataclass(frozen=True)
class Peer:
    """A way of finding options beside SR-options. Exactly one of: potentials(world, k, nworld,
    seed) -> (nworld, k, nstate) float32; subgoals(world, k, nworld, seed) -> (nworld, k) int32
    states. ``label``: its name in tables and figures; ``cite``: where it comes from."""

    label: str
    cite: str
    potentials: Callable[[gridworld.GridWorld, int, int, int], np.ndarray] | None = None
    subgoals: Callable[[gridworld.GridWorld, int, int, int], np.ndarray] | None = None

    def __post_init__(self):
        if (self.potentials is None) == (self.subgoals is None):
            raise ValueError(f"the peer {self.label!r} gives potentials or sub-goals: name exactly one")

    def find(self, world: gridworld.GridWorld, k: int, nworld: int, seed: int) -> np.ndarray:
        """Its potentials or sub-goals for ``nworld`` worlds, checked for shape."""
        fn, shape = ((self.potentials, (nworld, k, world.nstate)) if self.potentials is not None
                     else (self.subgoals, (nworld, k)))
        out = np.asarray(fn(world, k, nworld, seed))
        if out.shape != shape:
            raise ValueError(f"the peer {self.label!r} gave {'potentials' if self.potentials else 'sub-goals'} of "
                             f"shape {out.shape}; it must give {shape} (nworld, k{', nstate' * bool(self.potentials)})")
        if self.subgoals is not None and (out.min() < 0 or out.max() >= world.nstate):
            raise ValueError(f"the peer {self.label!r} gave sub-goals outside the states 0..{world.nstate - 1}")
        return out


def _same_for_every_world(fn):
    """A map-only method (no randomness): its result for one world, repeated for each."""
    def per_world(world, k, nworld, seed):
        one = fn(world, k)
        return np.ascontiguousarray(np.broadcast_to(one, (nworld, *one.shape)))
    return per_world


# The option-discovery methods beside SR-options, by the name of their option set (the methods of
# ``warp_sro.tabular.evaluate.METHODS`` name them). A new one is a module and a row here.
PEERS = {
    "eigen": Peer("Eigen-options", "Machado et al. 2017", potentials=_same_for_every_world(eigen.eigen_potentials)),
    "covering": Peer("covering options", "Jinnai et al. 2019", potentials=_same_for_every_world(covering_potentials)),
    "betweenness": Peer("betweenness sub-goals", "Şimşek & Barto 2008",
                        subgoals=_same_for_every_world(betweenness_subgoals)),
    "random": Peer("random sub-goals", "the sanity baseline", subgoals=random_subgoals),
}


@dataclasses.dataclass
class Discovery:
    """What the pipeline found, per world (seed).

    sr: (nworld, nstate, nstate) float32; sr_error: (nworld,) relative error to the exact SR;
    subgoals: k-means result; options: SR-options; peers: {name: Options} of each peer asked for
    (``PEERS``), peer_subgoals: {name: (nworld, k)} the state each of its options heads for;
    seconds: wall time of each stage; quality: {"sr", name, ...}: each option set against the exact
    options of the same potentials (``options.option_quality``)."""

    sr: np.ndarray
    sr_error: np.ndarray
    subgoals: Subgoals
    options: Options
    seconds: dict
    quality: dict = dataclasses.field(default_factory=dict)
    peers: dict = dataclasses.field(default_factory=dict)
    peer_subgoals: dict = dataclasses.field(default_factory=dict)

    @property
    def eigen_options(self) -> Options | None:
        """The Eigen-options (None where they were not asked for)."""
        return self.peers.get("eigen")


def discover(
    world: gridworld.GridWorld,
    k: int,
    sr_config: SRConfig | None = None,
    kmeans_config: KMeansConfig | None = None,
    option_config: OptionConfig | None = None,
    nworld: int = 1,
    seed: int = 0,
    device=None,
    peers: tuple[str, ...] = ("eigen",),
    on_sr=None,
    on_options=None,
    progress: bool | None = None,
    stop=None,
) -> Discovery:
    """Run the pipeline for ``nworld`` independent worlds (seeds) at once, on ``device``.

    on_sr(step, sr, error) (optional), about 50 times while the SR is learnt: the SR (nworld,
    nstate, nstate) on the host and world 0's relative error to the exact SR. on_options(step, v),
    as often while the options are learnt: world 0's mean V of every option (SR-options, then each
    peer's in the order of ``peers``, names of ``PEERS``). stop: a ``warp_sro.base.stop.StopToken`` (or callable) polled by the SR and option
    loops, which raise ``Interrupted``."""
    sr_config = sr_config or SRConfig()
    option_config = option_config or OptionConfig()
    dev = _device.get(device)
    check_k(k, world.nstate)
    unknown = [n for n in peers if n not in PEERS]
    if unknown or len(set(peers)) != len(peers):
        raise ValueError(f"peers {list(peers)}: each once, of {', '.join(PEERS)}" +
                         (f" ({', '.join(unknown)} unknown)" if unknown else ""))
    # Work that needs only the map runs beside the SR's learning: the exact SR (I - gamma P)^-1, for
    # the SR's error, on a GPU by Warp kernels queued before the SR's (milliseconds there), on the
    # CPU by LAPACK in a thread (faster than a kernel there; LAPACK releases the GIL); and the
    # peers' potentials or sub-goals (the Laplacian's eigenvectors, ...), each in a thread. The same
    # calls in the same process, so the same bits.
    host = ThreadPoolExecutor(max_workers=1 + max(len(peers), 1), thread_name_prefix="warp_sro_host")
    if dev.is_cuda:
        exact_d = exact_sr_on(world, sr_config.gamma, dev)
        exact_sr_of = functools.cache(exact_d.numpy)  # read to the host once, when first needed
    else:
        exact_sr_of = host.submit(exact_sr, world, sr_config.gamma).result
    found_by = {n: host.submit(PEERS[n].find, world, k, nworld, seed) for n in peers}
    host.shutdown(wait=False)  # they run to their end; nothing else is queued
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

    # The potentials (nworld, k [+ k per peer], nstate) on the device: psi_g gathered from the SR,
    # then each peer's: its potentials (computed on the host) or the SR's rows at its sub-goals.
    psi_g = subgoal_potential(sr_d, subgoals.states)
    heads = {}  # peer -> the states its options head for (nworld, k)
    if peers:
        potential = wp.empty((nworld, k * (1 + len(peers)), world.nstate), dtype=float, device=dev)
        wp.copy(potential[:, :k], psi_g)
        for i, n in enumerate(peers, start=1):
            out = found_by[n].result()
            if PEERS[n].potentials is not None:
                phi = wp.array(np.ascontiguousarray(out, dtype=np.float32), dtype=float, device=dev)
                heads[n] = out.argmax(axis=-1).astype(np.int32)
            else:
                heads[n] = out.astype(np.int32)
                phi = subgoal_potential(sr_d, heads[n])
            wp.copy(potential[:, i * k:(i + 1) * k], phi)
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
    peer_opts = {n: _slice(opts, i * k, (i + 1) * k) for i, n in enumerate(peers, start=1)}
    # The learnt options against the exact ones (value iteration on the same potentials).
    t = time.perf_counter()
    # On the run's device: value iteration and the options' lengths are Warp kernels there.
    exact = opts if option_config.solver == "exact" else exact_options(world, opts.potential, option_config.gamma,
                                                                       device=dev)
    quality = {"sr": option_quality(world, sr_opts, _slice(exact, 0, k), dev)}
    for i, n in enumerate(peers, start=1):
        quality[n] = option_quality(world, peer_opts[n], _slice(exact, i * k, (i + 1) * k), dev)
    seconds["option_quality"] = time.perf_counter() - t
    return Discovery(sr, err, subgoals, sr_opts, seconds, quality, peer_opts, heads)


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
