"""Options (paper Section 3.1, step 3): for each sub-goal g the pseudo-reward
r(s, a, s') = psi_g[s'] - psi_g[s] (Eq. 3), a policy learnt by batched tabular Q-learning, and
termination where max_a Q_g(s, a) <= 0. Exact value iteration on the same reward is the reference.

The same machinery serves Eigen-options: their potential is an eigenvector e, r = e[s'] - e[s].
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from warp_sro import device as _device
from warp_sro.config import check_float, check_int
from warp_sro.gridworld import NUM_ACTIONS, GridWorld, init_rng
from warp_sro.kernels import options as _k
from warp_sro.kernels import schedule as _ks
from warp_sro.kmeans import gather_rows
from warp_sro.loops import Progress, Repeater


@dataclasses.dataclass
class OptionConfig:
    """Q-learning of the option policies (defaults from the authors' code where it had one).

    lr: Q-learning rate (0.1). gamma: discount (0.9999). eps_start, eps_end: epsilon, linear over
    the run (1 -> 0.2). steps: transitions per option, summed over its walkers (None: 2,000 per
    state; the code used 1e6, 2e6, 5e7, 5e7 for grid-1..4 from one walker). walkers: parallel
    epsilon-greedy walkers per option, sharing its Q table (no resets).
    """

    lr: float = 0.1
    gamma: float = 0.9999
    eps_start: float = 1.0
    eps_end: float = 0.2
    steps: int | None = None
    walkers: int = 32

    def validate(self, where: str = "options"):
        check_float(f"{where}.lr", self.lr, 0.0, 1.0, lo_open=True)
        check_float(f"{where}.gamma", self.gamma, 0.0, 1.0, hi_open=True)
        check_float(f"{where}.eps_start", self.eps_start, 0.0, 1.0)
        check_float(f"{where}.eps_end", self.eps_end, 0.0, 1.0)
        check_int(f"{where}.steps", self.steps, 1, 2**40, none_ok=True)
        check_int(f"{where}.walkers", self.walkers, 1, 2**20)

    def steps_for(self, nstate: int) -> int:
        return int(self.steps) if self.steps is not None else 2000 * nstate


@dataclasses.dataclass
class Options:
    """A set of options per world.

    q: (nworld, nopt, nstate, 5) float32; policy: (nworld, nopt, nstate) int32 greedy action;
    beta: (nworld, nopt, nstate) int32, 1 where the option terminates; potential: the
    (nworld, nopt, nstate) function whose differences are the reward (psi_g, or an eigenvector).
    """

    q: np.ndarray
    policy: np.ndarray
    beta: np.ndarray
    potential: np.ndarray

    @property
    def nopt(self) -> int:
        return int(self.policy.shape[1])


def subgoal_potential(sr, subgoals: np.ndarray):
    """psi_g for each sub-goal: SR rows (nworld, nopt, nstate) of the sub-goal states (nworld, nopt).

    A Warp SR gives a Warp array on its device (the rows are gathered there; the SR never comes to
    the host); a NumPy SR gives a NumPy float32 array."""
    if isinstance(sr, wp.array):
        if sr.ndim == 2:
            sr = sr.reshape((1, *sr.shape))
        return gather_rows(sr, subgoals)
    sr = np.asarray(sr)
    if sr.ndim == 2:
        sr = sr[None]
    subgoals = np.asarray(subgoals)
    return np.take_along_axis(sr, subgoals[:, :, None], axis=1).astype(np.float32)


class OptionLearner:
    """All options of all worlds learnt in one launch per block of steps. ``potential`` (nworld, nopt,
    nstate): NumPy, or a Warp float32 array (then ``device`` defaults to its device)."""

    def __init__(self, world: GridWorld, potential, config: OptionConfig | None = None, seed: int = 0, device=None):
        self.config = config or OptionConfig()
        self.config.validate()
        self.world = world
        if isinstance(potential, wp.array):
            # A device potential stays on the device: copied there (device to device), never via the host.
            self.device = _device.get(device) if device is not None else potential.device
            if potential.dtype != wp.float32 or potential.ndim != 3 or potential.shape[2] != world.nstate:
                raise ValueError(f"potential must be float32 (nworld, nopt, {world.nstate}), "
                                 f"got {potential.dtype.__name__} {potential.shape}")
            self.potential = wp.clone(potential, device=self.device)
        else:
            self.device = _device.get(device)
            pot = np.asarray(potential, dtype=np.float32)
            if pot.ndim != 3 or pot.shape[2] != world.nstate:
                raise ValueError(f"potential must be (nworld, nopt, {world.nstate}), got {pot.shape}")
            self.potential = wp.array(pot, dtype=float, device=self.device)
        nworld, nopt, _ = self.potential.shape
        self.table = world.device_table(self.device)
        rng0 = np.random.default_rng(seed)
        s0 = rng0.integers(0, world.nstate, size=(nworld, nopt, self.config.walkers), dtype=np.int32)
        self.state = wp.array(s0, dtype=wp.int32, device=self.device)
        self.rng = init_rng(seed + 1, s0.shape, self.device)
        self.q = wp.zeros((nworld, nopt, world.nstate, NUM_ACTIONS), dtype=float, device=self.device)
        self.step = wp.zeros(1, dtype=wp.int32, device=self.device)
        self.steps_per_launch = 16 if self.device.is_cuda else 256
        self.nstep_total = -(-self.config.steps_for(world.nstate) // self.config.walkers)
        self._repeat = Repeater(self._body, self.device, chunk=16 if self.device.is_cuda else 1)

    def _body(self, nstep=None):
        c = self.config
        nstep = int(nstep or self.steps_per_launch)
        wp.launch(
            _k._option_q_learning,
            dim=self.state.shape,
            inputs=[self.table, self.potential, self.step, nstep, float(c.gamma), float(c.lr),
                    float(c.eps_start), float(c.eps_end), int(self.nstep_total)],
            outputs=[self.q, self.state, self.rng],
            device=self.device,
        )
        wp.launch(_ks.advance_counter, dim=1, inputs=[nstep], outputs=[self.step], device=self.device)

    def run(self, nsteps: int | None = None, on_chunk=None, progress: bool | None = None, log_every: int = 0,
            stop=None):
        """Run ``nsteps`` steps of every walker (default: the configured budget); ``stop``
        (``warp_sro.stop``) is polled between chunks and raises ``Interrupted``."""
        nsteps = self.nstep_total if nsteps is None else int(nsteps)
        nbody, rest = divmod(nsteps, self.steps_per_launch)
        if log_every > 0:
            self._repeat.chunk = max(1, min(log_every // self.steps_per_launch, 1024))
        bar = (Progress(nsteps, "options", progress, unit="Q updates", scale=self.state.size)
               if progress is not False else None)

        def hook(done):
            if bar is not None:
                bar.update(done * self.steps_per_launch)
            if on_chunk is not None:
                on_chunk(done * self.steps_per_launch)

        self._repeat.run(nbody, on_chunk=hook, stop=stop)
        if rest:
            self._body(rest)
        if bar is not None:
            bar.close()
        return self

    def result(self) -> Options:
        shape = self.q.shape[:3]
        policy = wp.empty(shape, dtype=wp.int32, device=self.device)
        beta = wp.empty(shape, dtype=wp.int32, device=self.device)
        wp.launch(_k._option_policy, dim=shape, inputs=[self.q], outputs=[policy, beta], device=self.device)
        return Options(self.q.numpy(), policy.numpy(), beta.numpy(), self.potential.numpy())


def learn_options(world: GridWorld, potential, config: OptionConfig | None = None, seed: int = 0, device=None,
                  progress: bool | None = None, on_log=None, log_every: int = 0, stop=None) -> Options:
    """Learn one option per potential row (nworld, nopt, nstate) by Q-learning on Eq. 3. The potential
    is a NumPy array or a Warp array (used on its device without a host round trip)."""
    learner = OptionLearner(world, potential, config, seed, device)
    hook = (lambda step: on_log(step, learner)) if on_log is not None else None
    learner.run(on_chunk=hook, progress=progress, log_every=log_every, stop=stop)
    return learner.result()


def exact_option_q(world: GridWorld, potential: np.ndarray, gamma: float, iterations: int | None = None) -> np.ndarray:
    """Value iteration on r(s, a, s') = phi[s'] - phi[s]; returns Q* (..., nstate, 5) float64.

    Transitions are deterministic and an optimal policy follows a shortest path to a best state
    and stays there, so ``nstate + 1`` sweeps give Q* to rounding (the default)."""
    phi = np.asarray(potential, dtype=np.float64)
    ns = world.next_state
    reward = phi[..., ns] - phi[..., :, None]  # (..., nstate, 5)
    q = np.zeros_like(reward)
    for _ in range(iterations or world.nstate + 1):
        v = q.max(axis=-1)
        q = reward + gamma * v[..., ns]
    return q


def policy_and_termination(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of the policy kernel: greedy action (ties lowest) and beta = V <= 0 or no-op."""
    a = np.argmax(q, axis=-1).astype(np.int32)
    v = q.max(axis=-1)
    return a, ((v <= 0) | (a == 0)).astype(np.int32)


def rollout(world: GridWorld, policy: np.ndarray, beta: np.ndarray, start: int, max_steps: int | None = None):
    """Follow one option's greedy policy (nstate,) from ``start`` until beta = 1.

    Returns (path of states, terminated). A revisited state means an endless loop (deterministic
    dynamics), reported as terminated = False."""
    path = [int(start)]
    seen = {int(start)}
    s = int(start)
    for _ in range(max_steps or world.nstate + 1):
        if beta[s]:
            return path, True
        s = int(world.next_state[s, policy[s]])
        if s in seen:
            path.append(s)
            return path, False
        seen.add(s)
        path.append(s)
    return path, bool(beta[s])


def termination_report(world: GridWorld, options: Options, world_index: int = 0) -> dict:
    """From every state, run every option greedily: how many terminate, and whether each end state
    is a local maximum of the potential (no move improves it)."""
    pot = options.potential[world_index]
    nopt = options.nopt
    ok = np.zeros((nopt, world.nstate), dtype=bool)
    local_max = np.zeros((nopt, world.nstate), dtype=bool)
    length = np.zeros((nopt, world.nstate), dtype=np.int32)
    for o in range(nopt):
        for s in range(world.nstate):
            path, term = rollout(world, options.policy[world_index, o], options.beta[world_index, o], s)
            ok[o, s] = term
            end = path[-1]
            local_max[o, s] = bool(np.all(pot[o, world.next_state[end]] <= pot[o, end] + 1e-6))
            length[o, s] = len(path) - 1
    return {"terminates": ok, "ends_at_local_max": local_max, "length": length}
