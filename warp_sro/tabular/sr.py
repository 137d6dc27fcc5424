"""Successor representation (paper Section 3.1, Eq. 1), learnt by batched TD(0) under the uniform
random policy, and the exact SR (I - gamma P)^-1 as a reference."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.base import memory
from warp_sro.base.config import ConfigError, check_float, check_int
from warp_sro.base.loops import Progress, Repeater
from warp_sro.kernels import grid as _kg
from warp_sro.kernels import schedule as _ks
from warp_sro.kernels import sr as _k
from warp_sro.tabular.gridworld import GridWorld, RandomWalkers


@dataclasses.dataclass
class SRConfig:
    """TD(0) settings for the successor representation of the uniform random policy."""

    gamma: float = 0.95  # discount (the authors' code used 1, which has no finite SR)
    alpha: float = 0.1  # learning rate at the start, linear to alpha_final (equal: the authors' constant 0.1)
    alpha_final: float = 0.001  # learning rate at the end of the run
    updates: int = 4_000_000  # TD updates per world, summed over walkers (the authors' code: 1e7 from one walk)
    walkers: int = 64  # random walkers per world (uniform random starts, no resets), all updating its one SR

    def validate(self, where: str = "sr"):
        """Raise ``ConfigError`` naming the first setting outside its range (``where``: its prefix)."""
        check_float(f"{where}.gamma", self.gamma, 0.0, 1.0, hi_open=True, hint=" (gamma = 1 has no finite SR)")
        check_float(f"{where}.alpha", self.alpha, 0.0, 1.0, lo_open=True)
        check_float(f"{where}.alpha_final", self.alpha_final, 0.0, 1.0, lo_open=True)
        check_int(f"{where}.updates", self.updates, 1, 2**40)
        check_int(f"{where}.walkers", self.walkers, 1, 2**20)

    @property
    def steps(self) -> int:
        return -(-int(self.updates) // int(self.walkers))


def check_memory(world: GridWorld, nworld: int, device, field: str = "env"):
    """Refuse, before allocating, a map whose SR does not fit: the learnt SR needs nworld x
    nstate^2 float32 on the device, and the exact SR (the error reference) nstate^2 float64 twice
    on the host (the matrix and its inverse)."""
    n = world.nstate
    need_dev = nworld * n * n * 4
    need_host = 2 * n * n * 8
    dev = _device.get(device)
    have_host = memory.host_available()
    if not dev.is_cuda:  # one memory holds both
        have_dev, fits = have_host, int(np.sqrt(have_host / (4 * nworld + 16)))
    elif need_dev < memory.DEVICE_QUERY_ABOVE:
        have_dev, fits = None, int(np.sqrt(have_host / 16))
    else:
        have_dev = memory.device_available(dev)
        fits = min(int(np.sqrt(have_dev / (4 * nworld))), int(np.sqrt(have_host / 16)))
    if n > fits:
        free = f"{have_dev / 2**30:.1f} GiB are free on {dev}" if have_dev is not None else \
            f"{have_host / 2**30:.1f} GiB are free on the host"
        raise ConfigError(field, world.name, f"{n:,} states: the SR needs {need_dev / 2**30:.1f} GiB on {dev} "
                          f"({nworld} x {n}^2 float32) and the exact SR {need_host / 2**30:.1f} GiB on the host, but "
                          f"{free}; the largest map that fits has about {fits:,} free cells (fewer seeds also help)")


def exact_sr(world: GridWorld, gamma: float, device=None) -> np.ndarray:
    """The SR of the uniform random walk, (I - gamma P)^-1, (nstate, nstate) float64: by LAPACK on
    the host (``device`` None), or by Warp kernels on ``device`` (``exact_sr_on``)."""
    if device is not None:
        return exact_sr_on(world, gamma, device).numpy()
    P = world.transition_matrix()
    return np.linalg.inv(np.eye(world.nstate) - gamma * P)


EXACT_SR_TOLERANCE = 1e-12  # relative error of exact_sr_on: gamma^sweeps <= this


def exact_sr_on(world: GridWorld, gamma: float, device=None) -> wp.array:
    """(I - gamma P)^-1 on ``device`` as a (nstate, nstate) float64 Warp array, by Jacobi sweeps of
    psi = I + gamma P psi from psi = I (launched, not waited for): after k sweeps every entry is
    within gamma^(k+1) / (1 - gamma) of the SR, whose rows sum to 1 / (1 - gamma), so
    ceil(log(EXACT_SR_TOLERANCE) / log(gamma)) sweeps give it to that relative error (539 at
    gamma = 0.95). The run's device computes it beside the SR it learns (on a GPU, milliseconds;
    on the CPU LAPACK's inverse is faster, and the pipeline uses that)."""
    dev = _device.get(device)
    n = world.nstate
    sweeps = max(1, math.ceil(math.log(EXACT_SR_TOLERANCE) / math.log(gamma))) if gamma > 0 else 1
    table = world.device_table(dev)
    psi = [wp.array(np.eye(n), dtype=wp.float64, device=dev), wp.empty((n, n), dtype=wp.float64, device=dev)]
    for k in range(sweeps):
        wp.launch(_k._exact_sr_sweep, dim=(n, n), inputs=[table, psi[k % 2], wp.float64(gamma)],
                  outputs=[psi[(k + 1) % 2]], device=dev)
    return psi[sweeps % 2]


def sr_error(sr: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """Relative Frobenius error ||psi - SR|| / ||SR|| per world; sr is (nworld, n, n) or (n, n)."""
    sr = np.asarray(sr, dtype=np.float64)
    diff = (sr - exact).reshape(sr.shape[:-2] + (-1,))
    return np.linalg.norm(diff, axis=-1) / np.linalg.norm(exact)


class SRLearner:
    """Batched TD(0) learner: ``nworld`` SR matrices, each updated by ``config.walkers`` walkers.

    ``sr`` is a (nworld, nstate, nstate) float32 Warp array; ``run(nsteps)`` advances every walker
    ``nsteps`` times and applies one TD update per transition (Eq. 1).

    Two launch layouts, the same TD(0) update:

    - ``"walk"`` (CUDA default): thread (world, walker group, column j) walks its walkers for
      ``steps_per_launch`` steps and updates column j, so the launch is parallel over walkers and
      columns (atomic adds where walkers of a world meet in a state); alpha follows the linear
      schedule step by step, read from a device counter, so the loop is captured as a CUDA graph.
    - ``"replay"`` (CPU default): one launch records ``steps_per_launch`` steps of every walker,
      then one thread per world replays the transitions in order over whole rows of psi
      (``sr_td_transitions``: contiguous, SIMD-friendly and race-free, so deterministic); alpha is
      the schedule's value at the middle of each block of steps.
    """

    def __init__(
        self,
        world: GridWorld,
        config: SRConfig,
        nworld: int = 1,
        seed: int = 0,
        device=None,
        walkers_per_thread: int | None = None,
        steps_per_launch: int | None = None,
        layout: str | None = None,
    ):
        config.validate()
        self.world, self.config = world, config
        self.device = _device.get(device)
        self.nworld = int(nworld)
        walkers = RandomWalkers(world, nworld, config.walkers, seed, self.device)
        self.table = walkers.table
        self._state = [walkers.state, wp.empty_like(walkers.state)]
        self._rng = [walkers.rng, wp.empty_like(walkers.rng)]
        cuda = self.device.is_cuda
        self.layout = layout or ("walk" if cuda else "replay")
        if self.layout not in ("walk", "replay"):
            raise ValueError(f"layout must be 'walk' or 'replay', got {layout!r}")
        self.walkers_per_thread = int(walkers_per_thread or (1 if cuda else config.walkers))
        self.steps_per_launch = int(steps_per_launch or (8 if cuda else 128))
        self._paths = {}
        self._host_step = 0
        self.sr = wp.zeros((nworld, world.nstate, world.nstate), dtype=float, device=self.device)
        self.step = wp.zeros(1, dtype=wp.int32, device=self.device)
        self._repeat = Repeater(self._body, self.device, chunk=16 if cuda else 1)
        self.steps_done = 0

    @property
    def state(self) -> wp.array:
        """Current walker states (nworld, nwalker) int32."""
        return self._state[0]

    def _launch(self, nstep: int, src: int):
        if self.layout == "replay":
            return self._replay(nstep)
        c = self.config
        groups = -(-c.walkers // self.walkers_per_thread)
        wp.launch(
            _k._sr_td_walk,
            dim=(self.nworld, groups, self.world.nstate),
            inputs=[
                self.table, self._state[src], self._rng[src], self.step, int(nstep), self.walkers_per_thread,
                float(c.gamma), float(c.alpha), float(c.alpha_final), int(c.steps),
            ],
            outputs=[self.sr, self._state[1 - src], self._rng[1 - src]],
            device=self.device,
        )
        wp.launch(_ks.advance_counter, dim=1, inputs=[int(nstep)], outputs=[self.step], device=self.device)

    def _replay(self, nstep: int):
        c = self.config
        nwalker = c.walkers
        if nstep not in self._paths:
            path = wp.empty((self.nworld, (nstep + 1) * nwalker), dtype=wp.int32, device=self.device)
            ones = wp.ones((self.nworld, nstep * nwalker), dtype=wp.int32, device=self.device)
            self._paths[nstep] = (path, path[:, : nstep * nwalker], path[:, nwalker:], ones)
        path, s, s_next, ones = self._paths[nstep]
        wp.launch(_kg.random_walk_record, dim=(self.nworld, nwalker), inputs=[self.table, int(nstep)],
                  outputs=[self._state[0], self._rng[0], path], device=self.device)
        mid = self._host_step + nstep / 2.0
        alpha = c.alpha + (c.alpha_final - c.alpha) * min(mid / max(c.steps, 1), 1.0)
        sr_td_transitions(self.sr, s, s_next, ones, c.gamma, alpha)
        wp.launch(_ks.advance_counter, dim=1, inputs=[int(nstep)], outputs=[self.step], device=self.device)
        self._host_step += nstep

    def _body(self):
        # Two launches (buffers A -> B -> A), so that a captured graph can be replayed.
        self._launch(self.steps_per_launch, 0)
        self._launch(self.steps_per_launch, 1)

    def run(self, nsteps: int, on_chunk=None, progress: bool | None = None, log_every: int = 0, stop=None):
        """Advance ``nsteps`` walker steps; ``on_chunk(steps_done)`` every ~``log_every`` steps;
        ``stop`` (``warp_sro.base.stop``) is polled between chunks and raises ``Interrupted``."""
        per_body = 2 * self.steps_per_launch
        nbody, rest = divmod(int(nsteps), per_body)
        if log_every > 0:
            self._repeat.chunk = max(1, min(log_every // per_body, 1024))
        bar = (Progress(nsteps, "SR", progress, unit="TD updates", scale=self.config.walkers * self.nworld)
               if progress is not False else None)
        base = self.steps_done

        def hook(done):
            self.steps_done = base + done * per_body
            if bar is not None:
                bar.update(self.steps_done - base)
            if on_chunk is not None:
                on_chunk(self.steps_done)

        self._repeat.run(nbody, on_chunk=hook, stop=stop)
        if rest:
            self._launch(rest, 0)
            if self.layout == "walk":
                wp.copy(self._state[0], self._state[1])
                wp.copy(self._rng[0], self._rng[1])
            self.steps_done += rest
            if on_chunk is not None:
                on_chunk(self.steps_done)
        if bar is not None:
            bar.close()
        return self.sr


def learn_sr(
    world: GridWorld,
    config: SRConfig | None = None,
    nworld: int = 1,
    seed: int = 0,
    device=None,
    log_every: int = 0,
    on_log=None,
    progress: bool | None = None,
    stop=None,
) -> wp.array:
    """Learn the SR of the uniform random policy by TD(0) (Eq. 1).

    Returns the (nworld, nstate, nstate) float32 Warp array psi. If ``log_every`` > 0,
    ``on_log(step, sr)`` is called every ``log_every`` walker steps (this copies to the host).
    ``stop``: a ``warp_sro.base.stop.StopToken`` (or callable) that ends the loop with ``Interrupted``.
    """
    config = config or SRConfig()
    learner = SRLearner(world, config, nworld, seed, device)
    hook = (lambda step: on_log(step, learner.sr)) if (log_every > 0 and on_log is not None) else None
    learner.run(config.steps, on_chunk=hook, progress=progress, log_every=log_every, stop=stop)
    return learner.sr


def sr_td_transitions(sr: wp.array, state, state_next, mask, gamma: float, alpha: float,
                      columns_per_thread: int | None = None) -> wp.array:
    """TD(0) on recorded transitions (Eq. 1), in order, skipping those where ``mask`` is 0.

    sr: (nworld, nstate, nstate) float32 Warp array, updated in place and returned.
    state, state_next, mask: (nworld, ntrans) int32 Warp arrays on the SR's device (s, s', and
    1 where the transition is to update the SR). Deterministic on every device: each thread owns
    ``columns_per_thread`` columns of one world's psi (default: 1 on CUDA, all of them on the CPU)
    and replays the transitions in order.
    """
    if sr.ndim != 3 or sr.shape[1] != sr.shape[2]:
        raise ValueError(f"sr must be (nworld, nstate, nstate), got {sr.shape}")
    for name, a in (("state", state), ("state_next", state_next), ("mask", mask)):
        if a.ndim != 2 or a.shape[0] != sr.shape[0]:
            raise ValueError(f"{name} must be (nworld={sr.shape[0]}, ntrans), got {a.shape}")
    if not (state.shape == state_next.shape == mask.shape):
        raise ValueError(f"state {state.shape}, state_next {state_next.shape} and mask {mask.shape} must match")
    if not 0.0 <= gamma < 1.0 or not 0.0 < alpha <= 1.0:
        raise ValueError(f"SR gamma must be in [0, 1) and alpha in (0, 1], got {gamma}, {alpha}")
    if state.shape[1] == 0:
        return sr
    nstate = sr.shape[2]
    cpt = int(columns_per_thread or (1 if sr.device.is_cuda else nstate))
    if cpt < 1:
        raise ValueError(f"columns_per_thread must be >= 1, got {cpt}")
    wp.launch(_k._sr_td_transitions, dim=(sr.shape[0], -(-nstate // cpt)),
              inputs=[state, state_next, mask, float(gamma), float(alpha), cpt], outputs=[sr], device=sr.device)
    return sr
