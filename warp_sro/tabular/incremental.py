"""Incremental Successor Options (paper Section 3.2, Algorithm 1, Figures 5 and 6): the algorithm
only. The ``warp-sro incremental`` job (files, figures, recording, report) is
``warp_sro.jobs.incremental``; its figures are ``figures.l1_norms`` and ``figures.final_subgoals``.

In a finite-horizon task (grid-4, 100 steps per episode, every episode starting at the bottom-left
free cell) a uniform random walk never builds the SR of distant states. Algorithm 1 alternates:

    for each iteration:
        UpdateSR          finite-horizon episodes that open with one of the current options, run
                          to termination, then take uniform random primitive actions; the SR is
                          updated by TD(0) on the primitive steps only (the SR of the uniform
                          random policy), never inside an option
        GetCandidateStates  reached states with SR_min < |psi(s)|_1 < SR_max (percentiles of the
                          reached states' L1 norms: neither undeveloped nor fully developed)
        ClusterSR         k-means++ on the candidates' SR rows -> sub-goals
        LearnOption       one option per sub-goal (Q-learning on psi_g[s'] - psi_g[s]); the
                          options of the last iteration are discarded
    finally SR-options with k options on the last SR.

The comparison of the paper: plain SR-options (uniform random walk from the same start, the same
horizon resets, and the same number of environment steps, option learning included) against
incremental SR-options, by the states reached and by the spread of the final sub-goals.

Everything is batched over ``nworld`` worlds: independent replicates (seeds) of the whole run.
The SR TD update, k-means++ and option learning are the kernels of the plain pipeline
(``sr.sr_td_transitions``, ``kmeans.find_subgoals``, ``options.learn_options``); the option
Q-learning settings (its steps included) are the ``OptionConfig`` passed in, the one place they
are set.
"""

from __future__ import annotations

import dataclasses
import time
import typing

import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.base import stop as _stop
from warp_sro.base.config import INT32_MAX, ConfigError, check_choice, check_float, check_int
from warp_sro.kernels import incremental as _k
from warp_sro.tabular.gridworld import GridWorld, init_rng
from warp_sro.tabular.kmeans import KMeansConfig, Subgoals, find_subgoals
from warp_sro.tabular.options import (
    OptionConfig,
    OptionLearner,
    Options,
    rollout,
    subgoal_potential,
)
from warp_sro.tabular.sr import sr_td_transitions

# Q-learning transitions per option of the incremental runs (the job's ``options.steps`` default):
# Algorithm 1 learns k options every iteration, so far fewer than the plain pipeline's 2,000 per state.
OPTION_STEPS = 5_000


@dataclasses.dataclass
class IncrementalConfig:
    """Settings of Algorithm 1 (the paper's values where it gives them; the authors' code ran 9
    iterations of 3 episodes with SR_max 30). The option Q-learning, its steps per option included,
    is set by the options settings (an OptionConfig), not here."""

    horizon: int = 100  # steps per episode (finite horizon; the paper: 100)
    iterations: int = 20  # rounds of Algorithm 1 (the authors' code: 9; the gain over plain grows with them)
    episodes: int = 10  # exploration episodes per iteration and seed (the code: 3; option learning then dominates)
    k: int = 4  # sub-goals (options) per iteration and of the final SR-options (at most the map's states)
    sr_min: float = 5.0  # SR_min: lower percentile (0..100) of the reached states' L1 norms (the paper: 5)
    sr_max: float = 40.0  # SR_max: upper percentile (0..100), above sr_min (the paper: 40; the code: 30)
    reach_threshold: float = 1.0  # a state is reached when its SR L1 norm |psi(s)|_1 exceeds this
    gamma: float = 0.95  # SR discount, in [0, 1)
    alpha: float = 0.1  # SR TD(0) learning rate, constant, in (0, 1] (the code: 0.1)
    option_starts: typing.Literal["reached", "all"] = "reached"  # where option-learning walkers start: reached (states reached so far) or all

    def validate(self, world: GridWorld | None = None, where: str = "incremental"):
        """Every field in its allowed range, named ``incremental.<field>``; with ``world``, also k
        against the map's states."""
        check_int(f"{where}.horizon", self.horizon, 1, 1_000_000, hint=" (the paper uses 100)")
        check_int(f"{where}.iterations", self.iterations, 1, 10_000)
        check_int(f"{where}.episodes", self.episodes, 1, 1_000_000)
        if self.horizon * self.episodes > INT32_MAX:
            raise ConfigError(f"{where}.episodes", self.episodes,
                              f"episodes x horizon ({self.episodes} x {self.horizon}) must be <= {INT32_MAX}")
        if world is None:
            check_int(f"{where}.k", self.k, 1)
        else:
            check_int(f"{where}.k", self.k, 1, world.nstate, hint=f" (the {world.nstate} states of {world.name})")
        check_float(f"{where}.sr_min", self.sr_min, 0.0, 100.0, hint=" (a percentile; the paper uses 5)")
        check_float(f"{where}.sr_max", self.sr_max, 0.0, 100.0, hint=" (a percentile; the paper uses 40)")
        if self.sr_min >= self.sr_max:
            raise ConfigError(f"{where}.sr_min", self.sr_min,
                              f"must be below {where}.sr_max ({self.sr_max}): the candidates lie strictly between "
                              "the two percentiles (the paper uses sr_min 5, sr_max 40)")
        check_float(f"{where}.reach_threshold", self.reach_threshold, 0.0)
        check_float(f"{where}.gamma", self.gamma, 0.0, 1.0, hi_open=True, hint=" (below 1 for a finite SR)")
        check_float(f"{where}.alpha", self.alpha, 0.0, 1.0, lo_open=True)
        check_choice(f"{where}.option_starts", self.option_starts, ("reached", "all"))

    @property
    def exploration_steps(self) -> int:
        """Environment steps of UpdateSR per iteration and world."""
        return self.episodes * self.horizon


def default_option_config() -> OptionConfig:
    """The option Q-learning of incremental runs when none is given: ``OPTION_STEPS`` steps per
    option, step size 0.1 and epsilon 1 -> 0.2 (the authors'; Algorithm 1's options are learnt from
    the states reached so far, where no exact option is defined to converge to)."""
    return OptionConfig(steps=OPTION_STEPS, lr=0.1, eps_end=0.2)


def parse_start(world: GridWorld, text: str | None, field: str = "start") -> int:
    """The start state from ``ROW,COL`` (None: the bottom-left free cell); a ConfigError naming
    ``field`` otherwise."""
    bl = world.cells[world.bottom_left()]
    hint = f"pass --start ROW,COL of a free cell, e.g. --start {bl[0]},{bl[1]} (the bottom-left free cell)"
    if text is None:
        return world.bottom_left()
    try:
        r, c = (int(v) for v in str(text).split(","))
    except ValueError:
        raise ConfigError(field, text, f"write ROW,COL (row 0 is the top line); {hint}") from None
    rows, cols = world.shape
    if not (0 <= r < rows and 0 <= c < cols):
        raise ConfigError(field, text, f"cell (row {r}, col {c}) is outside {world.name} ({rows} x {cols}); {hint}")
    if world.state_index[r, c] < 0:
        raise ConfigError(field, text, f"cell (row {r}, col {c}) of {world.name} is a wall; {hint}")
    return int(world.state_index[r, c])


# ---------------------------------------------------------------- stages


@dataclasses.dataclass
class Episodes:
    """Finite-horizon episodes, as device arrays.

    state, state_next, primitive: (nworld, nepisode, horizon) int32, the transition s_t -> s_{t+1}
    and 1 where it was a primitive action (0: inside an option); option: (nworld, nepisode) the
    option that opened the episode (-1: none); option_steps: (nworld, nepisode) its length.
    """

    state: wp.array
    state_next: wp.array
    primitive: wp.array
    option: wp.array
    option_steps: wp.array


def run_episodes(world: GridWorld, table: wp.array, start: wp.array, rng: wp.array, horizon: int,
                 options: Options | None = None, device=None) -> Episodes:
    """Run one finite-horizon episode per (world, RNG stream); ``rng`` (nworld, nepisode) advances.

    Each episode starts at ``start`` (nworld,), opens with an option drawn uniformly from
    ``options`` and run to termination (if any options are given), then takes uniform random
    primitive actions until ``horizon`` steps are spent."""
    dev = _device.get(device) if device is not None else rng.device
    nworld, nepisode = rng.shape
    if options is None or options.nopt == 0:
        nopt = 0
        policy = wp.zeros((nworld, 1, world.nstate), dtype=wp.int32, device=dev)
        beta = wp.ones((nworld, 1, world.nstate), dtype=wp.int32, device=dev)
    else:
        nopt = options.nopt
        if options.policy.shape[0] != nworld:
            raise ValueError(f"options are for {options.policy.shape[0]} worlds, the RNG for {nworld}")
        policy = wp.array(np.ascontiguousarray(options.policy, dtype=np.int32), dtype=wp.int32, device=dev)
        beta = wp.array(np.ascontiguousarray(options.beta, dtype=np.int32), dtype=wp.int32, device=dev)
    shape = (nworld, nepisode, int(horizon))
    ep = Episodes(*(wp.empty(shape, dtype=wp.int32, device=dev) for _ in range(3)),
                  *(wp.empty((nworld, nepisode), dtype=wp.int32, device=dev) for _ in range(2)))
    wp.launch(_k._explore_episodes, dim=(nworld, nepisode),
              inputs=[table, policy, beta, int(nopt), start, int(horizon)],
              outputs=[rng, ep.state, ep.state_next, ep.primitive, ep.option, ep.option_steps], device=dev)
    return ep


def update_sr(sr: wp.array, episodes: Episodes, gamma: float, alpha: float) -> wp.array:
    """UpdateSR: TD(0) over the episodes' primitive steps in order (episode by episode); steps
    taken inside an option leave the SR unchanged."""
    nworld = sr.shape[0]
    flat = [a.reshape((nworld, -1)) for a in (episodes.state, episodes.state_next, episodes.primitive)]
    return sr_td_transitions(sr, *flat, gamma=gamma, alpha=alpha)


def sr_l1_norm(sr: wp.array) -> wp.array:
    """|psi(s)|_1 of every state: (nworld, nstate) float32 from the SR (nworld, nstate, nstate)."""
    out = wp.empty(sr.shape[:2], dtype=float, device=sr.device)
    wp.launch(_k._sr_l1_norm, dim=sr.shape[:2], inputs=[sr], outputs=[out], device=sr.device)
    return out


def percentile_bounds(l1: np.ndarray, sr_min: float, sr_max: float, reach_threshold: float):
    """SR_min and SR_max as L1 values: the given percentiles (linear interpolation) of the L1 norms
    of each world's reached states (|psi|_1 > reach_threshold). (nworld,) each; NaN where a world
    has reached nothing."""
    l1 = np.asarray(l1, dtype=np.float64)
    lo = np.full(l1.shape[0], np.nan)
    hi = np.full(l1.shape[0], np.nan)
    for w in range(l1.shape[0]):
        v = l1[w][l1[w] > reach_threshold]
        if v.size:
            lo[w], hi[w] = np.percentile(v, [sr_min, sr_max])
    return lo, hi


def candidate_states(l1: wp.array, sr_min: float, sr_max: float, reach_threshold: float):
    """GetCandidateStates: reached states s with SR_min < |psi(s)|_1 < SR_max, the bounds being
    percentiles of the reached states' L1 norms.

    Returns (candidates (nworld, nstate) bool, lo (nworld,), hi (nworld,))."""
    lo, hi = percentile_bounds(l1.numpy(), sr_min, sr_max, reach_threshold)
    dev = l1.device
    # A world that reached nothing gets empty bounds (+inf, -inf): no candidate.
    lo_d = wp.array(np.where(np.isnan(lo), np.inf, lo).astype(np.float32), dtype=float, device=dev)
    hi_d = wp.array(np.where(np.isnan(hi), -np.inf, hi).astype(np.float32), dtype=float, device=dev)
    out = wp.empty(l1.shape, dtype=wp.int32, device=dev)
    wp.launch(_k._candidate_mask, dim=l1.shape, inputs=[l1, float(reach_threshold), lo_d, hi_d],
              outputs=[out], device=dev)
    return out.numpy().astype(bool), lo, hi


def subgoal_spread(world: GridWorld, subgoals: np.ndarray, distances: np.ndarray | None = None) -> np.ndarray:
    """Mean pairwise shortest-path distance (moves) between the sub-goals of each world, (nworld,).
    Duplicated sub-goals count as pairs at distance 0; a single sub-goal has spread 0."""
    dist = world.distances() if distances is None else distances
    out = []
    for g in np.atleast_2d(subgoals):
        g = np.asarray(g)
        iu = np.triu_indices(len(g), k=1)
        out.append(float(dist[g[:, None], g[None, :]][iu].mean()) if len(g) > 1 else 0.0)
    return np.array(out)


def options_reach_subgoals(world: GridWorld, options: Options, subgoals: np.ndarray, start: int) -> np.ndarray:
    """Per world, the share of options whose greedy run from ``start`` ends at its sub-goal."""
    out = np.zeros(options.policy.shape[0])
    for w in range(options.policy.shape[0]):
        ends = [rollout(world, options.policy[w, o], options.beta[w, o], start)[0][-1] for o in range(options.nopt)]
        out[w] = float(np.mean(np.asarray(ends) == np.asarray(subgoals[w])))
    return out


# ---------------------------------------------------------------- Algorithm 1 and the baseline


@dataclasses.dataclass
class Iteration:
    """One round of Algorithm 1, per world: l1 (nworld, nstate) after UpdateSR; candidates
    (nworld, nstate) bool; bounds lo, hi (nworld,); subgoals (nworld, k_i) state indices (k_i may be
    below k when a world has fewer candidates; 0 when there were none); reached (nworld,) states
    with |psi|_1 > threshold; option_fraction (nworld,) share of the exploration steps spent inside
    options; steps: environment steps per world so far (exploration + option learning);
    options_reach (nworld,): share of the new options whose greedy run from the start ends at
    their sub-goal (NaN where no options were learnt)."""

    l1: np.ndarray
    candidates: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    subgoals: np.ndarray
    reached: np.ndarray
    option_fraction: np.ndarray
    steps: int
    seconds: float
    options_reach: np.ndarray


@dataclasses.dataclass
class Result:
    """Final SR-options of one method: sr (nworld, nstate, nstate); l1 (nworld, nstate);
    subgoals (k-means result on the reached states); options; steps: environment steps spent on the
    SR (exploration, and for incremental also its per-iteration option learning); final_option_steps:
    steps of learning the final options (the same for both methods)."""

    sr: np.ndarray
    l1: np.ndarray
    reached: np.ndarray
    subgoals: Subgoals
    options: Options | None
    steps: int
    final_option_steps: int
    iterations: list

    @property
    def total_steps(self) -> int:
        return self.steps + self.final_option_steps


def _learn(world, sr: wp.array, states, opt_cfg, seed, dev, starts: np.ndarray | None = None) -> tuple[Options, int]:
    """LearnOption for every sub-goal (nworld, k) of every world at once (the plain pipeline's
    Q-learning kernels), psi_g gathered from the SR on the device. ``starts`` (nworld, nstate) bool:
    the states the Q-learning walkers start from, drawn uniformly per walker (None: all states, as in
    the plain pipeline). Returns the options and the environment steps spent."""
    learner = OptionLearner(world, subgoal_potential(sr, states), opt_cfg, seed, dev)
    if starts is not None:
        rng = np.random.default_rng(seed)
        shape = learner.state.shape
        s0 = np.stack([rng.choice(np.flatnonzero(m), size=shape[1:]) for m in starts]).astype(np.int32)
        learner.state.assign(s0)
    learner.run(progress=False)
    return learner.result(), learner.nstep_total * opt_cfg.walkers * states.shape[1]


def _cluster(sr: wp.array, mask: np.ndarray, k: int, km_cfg, seed, dev) -> Subgoals | None:
    """Sub-goals from the SR rows (on the device) of the states in ``mask`` (nworld, nstate); k shrinks
    to the smallest number of such states of any world (None: some world has none)."""
    counts = mask.sum(axis=1)
    kk = int(min(k, counts.min()))
    if kk < 1:
        return None
    rows = [np.flatnonzero(m) for m in mask]
    return find_subgoals(sr, kk, km_cfg, seed, rows=rows, device=dev)


def _final(world, sr, config, km_cfg, opt_cfg, seed, dev, learn_final, steps, iterations) -> Result:
    l1 = sr_l1_norm(sr).numpy()
    reached = l1 > config.reach_threshold
    sg = _cluster(sr, reached, config.k, km_cfg, seed + 7, dev)
    if sg is None:
        raise ValueError("no state reached the threshold in some world; lower --incremental.reach-threshold or "
                         "raise --incremental.episodes")
    starts = reached if config.option_starts == "reached" else None
    opts, n = _learn(world, sr, sg.states, opt_cfg, seed + 11, dev, starts) if learn_final else (None, 0)
    # The SR's one trip to the host: the output Result.sr.
    return Result(sr.numpy(), l1, reached.sum(axis=1), sg, opts, steps, n, iterations)


def _setup(world: GridWorld, config, option_config, nworld: int, device, start):
    """What Algorithm 1 and the plain baseline both start from: validated settings (the option
    Q-learning: ``option_config``, default ``default_option_config()``), the device, the start
    state, the transition table, the start of every world and an empty SR."""
    config = config or IncrementalConfig()
    config.validate(world)
    dev = _device.get(device)
    opt_cfg = option_config or default_option_config()
    opt_cfg.validate()
    start = world.bottom_left() if start is None else int(start)
    table = world.device_table(dev)
    start_d = wp.full(nworld, start, dtype=wp.int32, device=dev)
    sr = wp.zeros((nworld, world.nstate, world.nstate), dtype=float, device=dev)
    return config, dev, opt_cfg, start, table, start_d, sr


def incremental_sr_options(world: GridWorld, config: IncrementalConfig | None = None, nworld: int = 5,
                           seed: int = 0, device=None, start: int | None = None,
                           kmeans_config: KMeansConfig | None = None, option_config: OptionConfig | None = None,
                           learn_final: bool = True, on_iteration=None, stop: _stop.Stop = None) -> Result:
    """Algorithm 1 for ``nworld`` independent worlds at once; ``on_iteration(i, Iteration)``
    after each round. Between rounds (a safe point) ``stop`` (``warp_sro.base.stop``) is polled and
    raises ``Interrupted``."""
    config, dev, opt_cfg, start, table, start_d, sr = _setup(world, config, option_config, nworld, device, start)
    rng = init_rng(seed, (nworld, config.episodes), dev)
    options = None
    steps = 0
    iterations = []
    for i in range(config.iterations):
        t0 = time.perf_counter()
        ep = run_episodes(world, table, start_d, rng, config.horizon, options, dev)
        update_sr(sr, ep, config.gamma, config.alpha)
        steps += config.exploration_steps
        option_fraction = ep.option_steps.numpy().sum(axis=1) / config.exploration_steps
        l1_d = sr_l1_norm(sr)
        cand, lo, hi = candidate_states(l1_d, config.sr_min, config.sr_max, config.reach_threshold)
        l1 = l1_d.numpy()  # (nworld, nstate), an output; the SR itself stays on the device
        sg = _cluster(sr, cand, config.k, kmeans_config, seed + 1000 * (i + 1), dev)
        if sg is None:
            options, states = None, np.zeros((nworld, 0), dtype=np.int32)
        else:
            # LearnOption for each sub-goal; the options of the last iteration are discarded.
            states = sg.states
            starts = l1 > config.reach_threshold if config.option_starts == "reached" else None
            options, n = _learn(world, sr, states, opt_cfg, seed + 1000 * (i + 1) + 1, dev, starts)
            steps += n
        reach = options_reach_subgoals(world, options, states, start) if options is not None \
            else np.full(nworld, np.nan)
        it = Iteration(l1, cand, lo, hi, states, (l1 > config.reach_threshold).sum(axis=1), option_fraction,
                       steps, time.perf_counter() - t0, reach)
        iterations.append(it)
        if on_iteration is not None:
            on_iteration(i, it)
        _stop.check(stop, f"after iteration {i + 1} of {config.iterations}")
    return _final(world, sr, config, kmeans_config, opt_cfg, seed, dev, learn_final, steps, iterations)


def plain_sr_options(world: GridWorld, budget: int, config: IncrementalConfig | None = None, nworld: int = 5,
                     seed: int = 0, device=None, start: int | None = None, kmeans_config: KMeansConfig | None = None,
                     option_config: OptionConfig | None = None, learn_final: bool = True,
                     chunk: int = 512, stop: _stop.Stop = None) -> Result:
    """Plain SR-options in the finite-horizon task: the uniform random walk from ``start`` in
    episodes of ``config.horizon`` steps, ceil(budget / horizon) episodes per world, the SR by TD(0)
    on every step; then k-means++ on the reached states and k options."""
    config, dev, opt_cfg, start, table, start_d, sr = _setup(world, config, option_config, nworld, device, start)
    total = -(-int(budget) // config.horizon)
    done = 0
    c = 0
    while done < total:
        m = min(chunk, total - done)
        # A fresh RNG stream per chunk, distinct from the incremental run's (seed offset).
        rng = init_rng((seed * 7919 + 104729 * (c + 1)) & 0x7FFFFFFF, (nworld, m), dev)
        update_sr(sr, run_episodes(world, table, start_d, rng, config.horizon, None, dev), config.gamma, config.alpha)
        done += m
        c += 1
        _stop.check(stop, f"during the plain SR-options baseline ({done:,} of {total:,} episodes)")
    return _final(world, sr, config, kmeans_config, opt_cfg, seed, dev, learn_final, total * config.horizon, [])


