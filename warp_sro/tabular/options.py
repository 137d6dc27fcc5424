"""Options (paper Section 3.1, step 3): for each sub-goal g the pseudo-reward
r(s, a, s') = psi_g[s'] - psi_g[s] (Eq. 3), a policy learnt by batched tabular Q-learning, and
termination where max_a Q_g(s, a) <= 0. Exact value iteration on the same reward is the reference.

The same machinery serves Eigen-options: their potential is an eigenvector e, r = e[s'] - e[s].
"""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.base.config import check_choice, check_float, check_int
from warp_sro.base.loops import Progress, Repeater
from warp_sro.kernels import options as _k
from warp_sro.kernels import schedule as _ks
from warp_sro.tabular.gridworld import NUM_ACTIONS, GridWorld, init_rng
from warp_sro.tabular.kmeans import gather_rows

SOLVERS = ("q-learning", "exact")
Solver = typing.Literal["q-learning", "exact"]  # SOLVERS as a type: the command line lists them


@dataclasses.dataclass
class OptionConfig:
    """How the option policies are found.

    solver: "q-learning" (batched tabular Q-learning by walkers, the paper's) or "exact" (value
    iteration on the known grid model: the options Q-learning converges to, so that a study can
    separate how good the discovery is from how well the options were learnt).

    Q-learning: lr: step size; gamma: discount (0.9999, the authors'); eps_start, eps_end: epsilon,
    linear over the run; steps: transitions per option, summed over its walkers (None: 2,000 per
    state); walkers: parallel walkers per option, sharing its Q table (no resets).

    The defaults learn the exact options on every shipped map (``option_quality`` measures it in
    every run): the grid is deterministic, so a step size of 1 makes each update the exact Bellman
    backup Q(s, a) = r + gamma max Q(s', .) of the transition it samples, and uniformly random
    behaviour (epsilon 1; Q-learning is off-policy) backs up every state-action pair at the rate of
    the random walk, so Q-learning is asynchronous value iteration and 2,000 transitions per state
    suffice. The authors' lr 0.1 and epsilon 1 -> 0.2 leave the Eigen-options of grid-3 and grid-4
    stopping half-way even at their 5e7 transitions per option: an eigenvector's differences are
    small and, once the walkers turn greedy, the states far from the option's sub-goal are rarely
    backed up again.
    """

    lr: float = 1.0
    gamma: float = 0.9999
    eps_start: float = 1.0
    eps_end: float = 1.0
    steps: int | None = None
    walkers: int = 32
    solver: Solver = "q-learning"  # q-learning or exact

    def validate(self, where: str = "options"):
        """Raise ConfigError naming the first setting out of range (``where`` prefixes its name)."""
        check_float(f"{where}.lr", self.lr, 0.0, 1.0, lo_open=True)
        check_float(f"{where}.gamma", self.gamma, 0.0, 1.0, hi_open=True)
        check_float(f"{where}.eps_start", self.eps_start, 0.0, 1.0)
        check_float(f"{where}.eps_end", self.eps_end, 0.0, 1.0)
        check_int(f"{where}.steps", self.steps, 1, 2**40, none_ok=True)
        check_int(f"{where}.walkers", self.walkers, 1, 2**20)
        check_choice(f"{where}.solver", self.solver, SOLVERS)

    def steps_for(self, nstate: int) -> int:
        """Transitions per option: ``steps``, or 2,000 per state of the map where it is None."""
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
        (``warp_sro.base.stop``) is polled between chunks and raises ``Interrupted``."""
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
        """The options learnt so far: greedy policy and termination (max_a Q <= 0) of the current Q."""
        shape = self.q.shape[:3]
        policy = wp.empty(shape, dtype=wp.int32, device=self.device)
        beta = wp.empty(shape, dtype=wp.int32, device=self.device)
        wp.launch(_k._option_policy, dim=shape, inputs=[self.q], outputs=[policy, beta], device=self.device)
        return Options(self.q.numpy(), policy.numpy(), beta.numpy(), self.potential.numpy())


def learn_options(world: GridWorld, potential, config: OptionConfig | None = None, seed: int = 0, device=None,
                  progress: bool | None = None, on_log=None, log_every: int = 0, stop=None) -> Options:
    """One option per potential row (nworld, nopt, nstate), for the reward of Eq. 3: by Q-learning
    (the potential a NumPy array or a Warp array, used on its device without a host round trip),
    or with ``config.solver == "exact"`` by value iteration (``exact_options``)."""
    config = config or OptionConfig()
    config.validate()
    if config.solver == "exact":
        return exact_options(world, potential.numpy() if isinstance(potential, wp.array) else potential, config.gamma,
                             device=device)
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


def model_option_q(next_state: np.ndarray, potential: np.ndarray, gamma: float, prob: np.ndarray | None = None,
                   stop: bool = False, iterations: int | None = None, tol: float = 1e-12) -> tuple[np.ndarray, int]:
    """Value iteration on r(s, a, s') = phi[s'] - phi[s] (Eq. 3) for any finite model; returns
    (Q* (..., nstate, nactions) float64, sweeps run).

    Deterministic: next_state (nstate, nactions) and prob None, Q(s, a) = r + gamma V(s'), as
    ``exact_option_q`` (the same sweeps, so the same bits), at most nstate + 1 sweeps. Stochastic:
    successor lists next_state, prob (nstate, nactions, M) (probabilities summing to 1 per (s, a)),
    Q(s, a) = sum_m p_m (phi[s'_m] - phi[s] + gamma V(s'_m)), swept until no Q moves by more than
    ``tol`` x max |Q| (at most ``iterations``, default 100,000).

    stop: the option may stop in any state, worth 0: V(s') = max(0, max_a' Q(s', a')) in the backup.
    The grid world's no-op gives the same (Q(s, noop) = gamma V(s), so V >= 0); an env without a
    no-op needs it, or an option at a peak it cannot stay on would circle it forever (a value that
    converges at gamma^2 a sweep: 10^5 sweeps at gamma = 0.9999)."""
    phi = np.asarray(potential, dtype=np.float64)
    ns = np.asarray(next_state)
    if prob is None:
        if ns.ndim != 2:
            raise ValueError(f"a deterministic model is next_state (nstate, nactions), got {ns.shape}")
        reward = phi[..., ns] - phi[..., :, None]
        cap = iterations or ns.shape[0] + 1
    else:
        p = np.asarray(prob, dtype=np.float64)
        if ns.ndim != 3 or p.shape != ns.shape:
            raise ValueError(f"a stochastic model is next_state and prob (nstate, nactions, M), got {ns.shape}, {p.shape}")
        reward = (phi[..., ns] * p).sum(axis=-1) - phi[..., :, None]
        cap = iterations or 100_000
    q = np.zeros_like(reward)
    for sweep in range(1, cap + 1):
        v = np.maximum(q.max(axis=-1), 0.0) if stop else q.max(axis=-1)
        new = reward + gamma * (v[..., ns] if prob is None else (v[..., ns] * p).sum(axis=-1))
        delta = np.abs(new - q).max(initial=0.0)
        q = new
        if delta <= (0.0 if prob is None else tol * max(np.abs(q).max(initial=0.0), 1.0)):
            break
    return q, sweep


def policy_and_termination(q: np.ndarray, noop: int | None = 0) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of the policy kernel: greedy action (ties lowest) and beta = V <= 0 or the no-op
    (action ``noop``; None for an env without one)."""
    a = np.argmax(q, axis=-1).astype(np.int32)
    v = q.max(axis=-1)
    stop = (v <= 0) if noop is None else ((v <= 0) | (a == noop))
    return a, stop.astype(np.int32)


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


def exact_option_q_on(world: GridWorld, potential, gamma: float, device=None,
                      iterations: int | None = None) -> np.ndarray:
    """``exact_option_q`` by Warp kernels on ``device`` (a sweep a launch, float64, in NumPy's order
    of operations: on the CPU the same bits); returns Q* (..., nstate, 5) float64 on the host.

    Once a sweep leaves every V bit for bit as it was, every later sweep does too (Q is a function
    of V), so the sweeps stop there (checked every ``CHECK_EVERY``): the bits of all
    ``nstate + 1`` sweeps in about the map's diameter."""
    dev = _device.get(device)
    phi = np.asarray(potential.numpy() if isinstance(potential, wp.array) else potential, dtype=np.float64)
    lead, n = phi.shape[:-1], world.nstate
    rows = int(np.prod(lead, dtype=np.int64))
    table = world.device_table(dev)
    pot = wp.array(np.ascontiguousarray(phi.reshape(rows, n)), dtype=wp.float64, device=dev)
    v = [wp.zeros((rows, n), dtype=wp.float64, device=dev), wp.empty((rows, n), dtype=wp.float64, device=dev)]
    q = wp.zeros((rows, n, NUM_ACTIONS), dtype=wp.float64, device=dev)
    changed = wp.zeros(1, dtype=wp.int32, device=dev)
    for k in range(iterations or n + 1):
        check = (k + 1) % CHECK_EVERY == 0 and iterations is None
        if check:
            changed.zero_()
        wp.launch(_k._exact_option_sweep, dim=(rows, n), inputs=[table, pot, v[k % 2], wp.float64(gamma)],
                  outputs=[q, v[(k + 1) % 2], changed], device=dev)
        if check and not int(changed.numpy()[0]):
            break
    return q.numpy().reshape(*lead, n, NUM_ACTIONS)


CHECK_EVERY = 8  # value-iteration sweeps between tests for the fixed point (a host read each)


def exact_options(world: GridWorld, potential: np.ndarray, gamma: float, device=None) -> Options:
    """The options value iteration gives for the potentials (nworld, nopt, nstate): Q* of
    r = phi[s'] - phi[s] (float64; kept as float32), its greedy policy and the termination
    beta = V* <= 0 or the no-op, as the policy kernel reads a learnt Q. ``device`` None: NumPy on
    the host (``exact_option_q``); a device: Warp kernels there (``exact_option_q_on``)."""
    phi = np.asarray(potential, dtype=np.float64)
    q = exact_option_q(world, phi, gamma) if device is None else exact_option_q_on(world, phi, gamma, device)
    policy, beta = policy_and_termination(q)
    return Options(q.astype(np.float32), policy, beta, phi.astype(np.float32))


def option_lengths(world: GridWorld, policy: np.ndarray, beta: np.ndarray, device=None) -> tuple[np.ndarray, np.ndarray]:
    """From every state, the primitive steps each option takes until beta = 1, following its greedy
    policy (..., nstate) int32; and whether it terminates at all (a deterministic loop does not):
    (steps, terminates), both (..., nstate). All starts are followed at once (nstate + 1 steps), in
    NumPy (``device`` None) or by a Warp kernel on ``device``, a thread per (option, start)."""
    if device is not None:
        return _option_lengths_on(world, policy, beta, device)
    policy, beta = np.asarray(policy), np.asarray(beta)
    lead = policy.shape[:-1]
    n = world.nstate
    flat_pi, flat_beta = policy.reshape(-1, n), beta.reshape(-1, n)
    rows = np.arange(flat_pi.shape[0])[:, None]
    s = np.broadcast_to(np.arange(n), flat_pi.shape).copy()
    steps = np.zeros(flat_pi.shape, dtype=np.int64)
    for _ in range(n + 1):
        going = flat_beta[rows, s] == 0
        if not going.any():
            break
        s = np.where(going, world.next_state[s, flat_pi[rows, s]], s)
        steps += going
    done = flat_beta[rows, s] == 1
    return steps.reshape(*lead, n), done.reshape(*lead, n)


def _option_lengths_on(world: GridWorld, policy, beta, device) -> tuple[np.ndarray, np.ndarray]:
    dev = _device.get(device)
    policy, beta = np.asarray(policy, dtype=np.int32), np.asarray(beta, dtype=np.int32)
    lead, n = policy.shape[:-1], world.nstate
    rows = int(np.prod(lead, dtype=np.int64))
    steps = wp.empty((rows, n), dtype=wp.int32, device=dev)
    ends = wp.empty((rows, n), dtype=wp.int32, device=dev)
    wp.launch(_k._option_lengths, dim=(rows, n),
              inputs=[world.device_table(dev), wp.array(policy.reshape(rows, n), dtype=wp.int32, device=dev),
                      wp.array(beta.reshape(rows, n), dtype=wp.int32, device=dev), n + 1],
              outputs=[steps, ends], device=dev)
    return steps.numpy().astype(np.int64).reshape(*lead, n), (ends.numpy() == 1).reshape(*lead, n)


def set_distance(dist: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Hausdorff distance in moves between two sets of states (bool masks over nstate): the farthest
    any state of one set is from the other set; 0 for equal sets, inf when exactly one is empty."""
    if not a.any() and not b.any():
        return 0.0
    if not a.any() or not b.any():
        return float("inf")
    d = dist[np.ix_(a, b)].astype(np.float64)
    d[d < 0] = np.inf
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


# An option set is converged when, for every option, its terminating states lie within
# TERMINATION_TOLERANCE moves of the exact ones and its mean length is within LENGTH_TOLERANCE of exact.
TERMINATION_TOLERANCE = 2
LENGTH_TOLERANCE = 0.10


def option_quality(world: GridWorld, learnt: Options, exact: Options, device=None) -> dict:
    """The learnt options against the exact ones (value iteration on the same potentials), per
    world and option (nworld, nopt) lists: the number of terminating states (learnt, exact), the
    distance between the two terminating sets (``set_distance``), the mean steps to termination
    from every state (learnt, exact; a start whose option never terminates is left out and counted
    in ``never_terminates``; None where no start terminates, as the distance is None where one set is
    empty), the share of the states where the exact option acts at which the
    learnt greedy action is optimal (Q*(s, a) = V*(s) up to rounding), and ``converged``. The
    lengths are followed on ``device`` (``option_lengths``; None: NumPy on the host)."""
    dist = world.distances()
    steps_l, ends_l = option_lengths(world, learnt.policy, learnt.beta, device)
    steps_e, ends_e = option_lengths(world, exact.policy, exact.beta, device)
    q = exact.q.astype(np.float64)
    v = q.max(axis=-1)
    qa = np.take_along_axis(q, learnt.policy[..., None].astype(np.int64), axis=-1)[..., 0]
    scale = np.maximum(np.abs(q).max(axis=(-1, -2), keepdims=True)[..., 0], 1e-30)
    optimal = np.isclose(qa, v, rtol=1e-6, atol=0) | (np.abs(qa - v) <= 1e-7 * scale)
    acts = exact.beta == 0
    out = {k: [] for k in ("terminal_states", "terminal_states_exact", "terminal_distance", "mean_steps",
                           "mean_steps_exact", "never_terminates", "optimal_action_share", "converged")}
    nworld, nopt = learnt.policy.shape[:2]
    for w in range(nworld):
        row = {k: [] for k in out}
        for o in range(nopt):
            tl, te = learnt.beta[w, o] == 1, exact.beta[w, o] == 1
            ml = float(steps_l[w, o][ends_l[w, o]].mean()) if ends_l[w, o].any() else None
            me = float(steps_e[w, o][ends_e[w, o]].mean()) if ends_e[w, o].any() else None
            d = set_distance(dist, tl, te)
            d = d if np.isfinite(d) else None
            share = float(optimal[w, o][acts[w, o]].mean()) if acts[w, o].any() else 1.0
            row["terminal_states"].append(int(tl.sum()))
            row["terminal_states_exact"].append(int(te.sum()))
            row["terminal_distance"].append(d)
            row["mean_steps"].append(ml)
            row["mean_steps_exact"].append(me)
            row["never_terminates"].append(int((~ends_l[w, o]).sum()))
            row["optimal_action_share"].append(share)
            row["converged"].append(bool(d is not None and d <= TERMINATION_TOLERANCE and ml is not None
                                         and me is not None and not (~ends_l[w, o]).any()
                                         and abs(ml - me) <= LENGTH_TOLERANCE * max(me, 1.0)))
        for k in out:
            out[k].append(row[k])
    out["all_converged"] = bool(np.all(out["converged"]))
    return out
