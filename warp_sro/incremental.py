"""Incremental Successor Options (paper Section 3.2, Algorithm 1, Figures 5 and 6) and the
``warp-sro incremental`` job.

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
(``sr.sr_td_transitions``, ``kmeans.find_subgoals``, ``options.learn_options``).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import warp as wp

from warp_sro import device as _device
from warp_sro import gridworld, runio
from warp_sro import recording as rec
from warp_sro.gridworld import GridWorld, init_rng
from warp_sro.kernels import incremental as _k
from warp_sro.kmeans import KMeansConfig, Subgoals, find_subgoals
from warp_sro.options import OptionConfig, OptionLearner, Options, rollout, subgoal_potential
from warp_sro.sr import sr_td_transitions


@dataclasses.dataclass
class IncrementalConfig:
    """Settings of Algorithm 1 (paper's values where it gives them).

    horizon: steps per episode (100). iterations: rounds of Algorithm 1 (the authors' code ran 9;
        20 by default here: the gap to plain SR-options grows with the iterations, see docs).
    episodes: exploration episodes per iteration and world (the code: 3; 10 here, since with 3 the
        option learning dominates the step budget).
    k: sub-goals (options) per iteration and of the final SR-options.
    sr_min, sr_max: percentiles (0..100) of the reached states' L1 norms bounding the candidates
        (paper: 5 and 40; the code: 5 and 30).
    reach_threshold: a state is reached when its SR L1 norm |psi(s)|_1 exceeds this.
    gamma, alpha: SR discount and constant TD(0) learning rate (alpha 0.1 as in the code).
    option_steps: Q-learning transitions per option (summed over its walkers).
    option_starts: where the option-learning walkers start: "reached" (uniformly over the states
        the agent has reached, the default) or "all" (every state, as in the plain pipeline).
    """

    horizon: int = 100
    iterations: int = 20
    episodes: int = 10
    k: int = 4
    sr_min: float = 5.0
    sr_max: float = 40.0
    reach_threshold: float = 1.0
    gamma: float = 0.95
    alpha: float = 0.1
    option_steps: int = 5_000
    option_starts: str = "reached"

    def validate(self):
        if not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise ValueError(f"--horizon {self.horizon}: an episode needs at least 1 step; pass --horizon 1 or more "
                             "(the paper uses 100)")
        if self.iterations < 1:
            raise ValueError(f"--iterations {self.iterations}: Algorithm 1 needs at least 1 iteration")
        if self.episodes < 1:
            raise ValueError(f"--episodes {self.episodes}: each iteration needs at least 1 episode")
        if not isinstance(self.k, (int, np.integer)) or self.k < 1:
            raise ValueError(f"--k {self.k}: the number of sub-goals must be an integer >= 1")
        for name, v in (("--sr-min", self.sr_min), ("--sr-max", self.sr_max)):
            if not 0.0 <= v <= 100.0:
                raise ValueError(f"{name} {v}: SR_min and SR_max are percentiles of the reached states' L1 norms "
                                 "and must lie in [0, 100] (the paper uses --sr-min 5 --sr-max 40)")
        if self.sr_min >= self.sr_max:
            raise ValueError(f"--sr-min {self.sr_min} must be below --sr-max {self.sr_max}: the candidates lie "
                             "strictly between the two percentiles (the paper uses --sr-min 5 --sr-max 40)")
        if self.reach_threshold < 0:
            raise ValueError(f"--reach-threshold {self.reach_threshold}: an L1 norm threshold must be >= 0")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"--sr-gamma {self.gamma}: the SR discount must be in [0, 1) for a finite SR")
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"--sr-alpha {self.alpha}: the TD learning rate must be in (0, 1]")
        if self.option_starts not in ("reached", "all"):
            raise ValueError(f"--option-starts {self.option_starts!r}: choose reached or all")
        if self.option_steps < 1:
            raise ValueError(f"--option-steps {self.option_steps}: options need at least 1 Q-learning step")

    @property
    def exploration_steps(self) -> int:
        """Environment steps of UpdateSR per iteration and world."""
        return self.episodes * self.horizon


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


def _option_config(config: IncrementalConfig, base: OptionConfig | None) -> OptionConfig:
    c = dataclasses.replace(base or OptionConfig(), steps=int(config.option_steps))
    c.validate()
    return c


def _learn(world, sr_np, states, opt_cfg, seed, dev, starts: np.ndarray | None = None) -> tuple[Options, int]:
    """LearnOption for every sub-goal (nworld, k) of every world at once (the plain pipeline's
    Q-learning kernels). ``starts`` (nworld, nstate) bool: the states the Q-learning walkers start
    from, drawn uniformly per walker (None: all states, as in the plain pipeline).
    Returns the options and the environment steps spent."""
    learner = OptionLearner(world, subgoal_potential(sr_np, states), opt_cfg, seed, dev)
    if starts is not None:
        rng = np.random.default_rng(seed)
        shape = learner.state.shape
        s0 = np.stack([rng.choice(np.flatnonzero(m), size=shape[1:]) for m in starts]).astype(np.int32)
        learner.state.assign(s0)
    learner.run(progress=False)
    return learner.result(), learner.nstep_total * opt_cfg.walkers * states.shape[1]


def _cluster(sr_np, mask: np.ndarray, k: int, km_cfg, seed) -> np.ndarray | None:
    """Sub-goals from the SR rows of the states in ``mask`` (nworld, nstate); k shrinks to the
    smallest number of such states of any world (None: some world has none)."""
    counts = mask.sum(axis=1)
    kk = int(min(k, counts.min()))
    if kk < 1:
        return None
    rows = [np.flatnonzero(m) for m in mask]
    return find_subgoals(sr_np, kk, km_cfg, seed, rows=rows)


def _final(world, sr, config, km_cfg, opt_cfg, seed, dev, learn_final, steps, iterations) -> Result:
    l1 = sr_l1_norm(sr).numpy()
    sr_np = sr.numpy()
    reached = l1 > config.reach_threshold
    sg = _cluster(sr_np, reached, config.k, km_cfg, seed + 7)
    if sg is None:
        raise ValueError("no state reached the threshold in some world; lower --reach-threshold or raise --episodes")
    starts = reached if config.option_starts == "reached" else None
    opts, n = _learn(world, sr_np, sg.states, opt_cfg, seed + 11, dev, starts) if learn_final else (None, 0)
    return Result(sr_np, l1, reached.sum(axis=1), sg, opts, steps, n, iterations)


def _setup(world: GridWorld, config, option_config, nworld: int, device, start):
    """What Algorithm 1 and the plain baseline both start from: validated settings, the device,
    the start state, the transition table, the start of every world and an empty SR."""
    config = config or IncrementalConfig()
    config.validate()
    dev = _device.get(device)
    opt_cfg = _option_config(config, option_config)
    start = world.bottom_left() if start is None else int(start)
    table = world.device_table(dev)
    start_d = wp.full(nworld, start, dtype=wp.int32, device=dev)
    sr = wp.zeros((nworld, world.nstate, world.nstate), dtype=float, device=dev)
    return config, dev, opt_cfg, start, table, start_d, sr


def incremental_sr_options(world: GridWorld, config: IncrementalConfig | None = None, nworld: int = 5,
                           seed: int = 0, device=None, start: int | None = None,
                           kmeans_config: KMeansConfig | None = None, option_config: OptionConfig | None = None,
                           learn_final: bool = True, on_iteration=None) -> Result:
    """Algorithm 1 for ``nworld`` independent worlds at once; ``on_iteration(i, Iteration)``
    after each round."""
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
        l1 = l1_d.numpy()
        sr_np = sr.numpy()
        sg = _cluster(sr_np, cand, config.k, kmeans_config, seed + 1000 * (i + 1))
        if sg is None:
            options, states = None, np.zeros((nworld, 0), dtype=np.int32)
        else:
            # LearnOption for each sub-goal; the options of the last iteration are discarded.
            states = sg.states
            starts = l1 > config.reach_threshold if config.option_starts == "reached" else None
            options, n = _learn(world, sr_np, states, opt_cfg, seed + 1000 * (i + 1) + 1, dev, starts)
            steps += n
        reach = options_reach_subgoals(world, options, states, start) if options is not None \
            else np.full(nworld, np.nan)
        it = Iteration(l1, cand, lo, hi, states, (l1 > config.reach_threshold).sum(axis=1), option_fraction,
                       steps, time.perf_counter() - t0, reach)
        iterations.append(it)
        if on_iteration is not None:
            on_iteration(i, it)
    return _final(world, sr, config, kmeans_config, opt_cfg, seed, dev, learn_final, steps, iterations)


def plain_sr_options(world: GridWorld, budget: int, config: IncrementalConfig | None = None, nworld: int = 5,
                     seed: int = 0, device=None, start: int | None = None, kmeans_config: KMeansConfig | None = None,
                     option_config: OptionConfig | None = None, learn_final: bool = True,
                     chunk: int = 512) -> Result:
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
    return _final(world, sr, config, kmeans_config, opt_cfg, seed, dev, learn_final, total * config.horizon, [])


# ---------------------------------------------------------------- figures


def _heat_axes(ax, world, values, title, vmax=None):
    import matplotlib.pyplot as plt

    cmap = plt.get_cmap("viridis").with_extremes(bad="0.15")
    im = ax.imshow(np.ma.masked_invalid(world.to_grid(values)), cmap=cmap, interpolation="nearest", vmin=0, vmax=vmax)
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlim(-0.5, world.shape[1] - 0.5)
    ax.set_ylim(world.shape[0] - 0.5, -0.5)
    return im


def _mark(ax, world, start, goal=None):
    r, c = world.cells[start]
    ax.plot(c, r, marker="s", color="white", markersize=7, markeredgecolor="black", linestyle="none")
    if goal is not None:
        r, c = world.cells[goal]
        ax.plot(c, r, marker="D", color="red", markersize=6, markeredgecolor="white", linestyle="none")


def _stars(ax, world, states, colour=(1.0, 0.15, 0.15)):
    for s in np.asarray(states):
        r, c = world.cells[s]
        ax.plot(c, r, marker="*", color=colour, markersize=14, markeredgecolor="black", markeredgewidth=1.0)


def figure_l1_norms(world, iterations: list, path, start: int, w: int = 0):
    """Figure 5: |psi(s)|_1 of every state after UpdateSR of the first four iterations, with the
    candidate states (dots) and the sub-goals found from them (stars)."""
    import warp_sro.figures  # noqa: F401  (selects the Agg backend)
    import matplotlib.pyplot as plt

    its = iterations[:4]
    vmax = max(float(np.nanmax(it.l1[w])) for it in its) or 1.0
    fig, axes = plt.subplots(1, len(its), figsize=(3.6 * len(its) + 0.8, 3.6 * world.shape[0] / world.shape[1] + 0.7),
                             squeeze=False)
    im = None
    for i, (ax, it) in enumerate(zip(axes[0], its)):
        im = _heat_axes(ax, world, it.l1[w], f"iteration {i + 1}: {int(it.reached[w])} reached", vmax=vmax)
        cand = np.flatnonzero(it.candidates[w])
        ax.plot(world.cells[cand, 1], world.cells[cand, 0], ".", color="white", markersize=3, linestyle="none")
        _stars(ax, world, it.subgoals[w])
        _mark(ax, world, start)
    fig.colorbar(im, ax=list(axes[0]), fraction=0.02, pad=0.01, label=r"$\|\psi(s)\|_1$")
    fig.suptitle(f"{world.name}: SR L1 norm per iteration (dots: candidates, stars: sub-goals, square: start)",
                 fontsize=10)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return Path(path)


def figure_final_subgoals(world, plain: Result, inc: Result, path, start: int, goal: int, spread: dict, w: int = 0):
    """Figure 6: the final sub-goals of plain SR-options and of incremental SR-options at the same
    step budget, over the L1 norm of each method's final SR."""
    import warp_sro.figures  # noqa: F401
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8.6, 3.9 * world.shape[0] / world.shape[1] + 0.8))
    im = None
    vmax = max(float(plain.l1[w].max()), float(inc.l1[w].max())) or 1.0
    for ax, (name, r) in zip(axes, (("SR-options", plain), ("Incremental SR-options", inc))):
        key = "plain" if r is plain else "incremental"
        im = _heat_axes(ax, world, r.l1[w], f"{name}: {int(r.reached[w])} reached, spread {spread[key][w]:.1f}",
                        vmax=vmax)
        _stars(ax, world, r.subgoals.states[w])
        _mark(ax, world, start, goal)
    fig.colorbar(im, ax=list(axes), fraction=0.03, pad=0.02, label=r"$\|\psi(s)\|_1$")
    fig.suptitle(f"{world.name}: final sub-goals at about {inc.total_steps:,} env steps each",
                 fontsize=10)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------- the comparison


def _stats(x) -> dict:
    x = np.asarray(x, dtype=np.float64)
    return {"per_seed": x.tolist(), "mean": float(x.mean()), "sd": float(x.std(ddof=1)) if x.size > 1 else 0.0}


@dataclasses.dataclass
class Comparison:
    """Incremental SR-options and plain SR-options at an equal step budget (option learning
    included: ``plain``), and plain SR-options given only the incremental run's exploration steps
    (``plain_explore``, the accounting that leaves option learning out)."""

    incremental: Result
    plain: Result
    plain_explore: Result
    seconds: dict


def compare(world: GridWorld, config: IncrementalConfig | None = None, nworld: int = 5, seed: int = 0, device=None,
            start: int | None = None, kmeans_config: KMeansConfig | None = None,
            option_config: OptionConfig | None = None, on_iteration=None) -> Comparison:
    """Algorithm 1 and the plain SR-options baselines, ``nworld`` seeds at once."""
    config = config or IncrementalConfig()
    seconds = {}
    t = time.perf_counter()
    inc = incremental_sr_options(world, config, nworld, seed, device, start, kmeans_config, option_config,
                                 on_iteration=on_iteration)
    seconds["incremental"] = time.perf_counter() - t
    t = time.perf_counter()
    # Same budget: the incremental run's exploration and per-iteration option learning, as
    # random-walk episodes; both methods then learn their k final options alike.
    plain = plain_sr_options(world, inc.steps, config, nworld, seed, device, start, kmeans_config, option_config)
    seconds["plain"] = time.perf_counter() - t
    t = time.perf_counter()
    plain_explore = plain_sr_options(world, config.iterations * config.exploration_steps, config, nworld, seed,
                                     device, start, kmeans_config, option_config, learn_final=False)
    seconds["plain_explore"] = time.perf_counter() - t
    return Comparison(inc, plain, plain_explore, seconds)


def method_summary(world, r: Result, dist: np.ndarray, start: int, goal: int, threshold: float) -> dict:
    reached = r.l1 > threshold
    far = np.array([dist[start][m].max() if m.any() else 0 for m in reached])
    out = {
        "states_reached": _stats(reached.sum(axis=1)),
        "states_visited": _stats((r.l1 > 0).sum(axis=1)),
        "subgoal_spread": _stats(subgoal_spread(world, r.subgoals.states, dist)),
        "subgoal_distance_from_start": _stats(dist[start][r.subgoals.states].mean(axis=1)),
        "farthest_reached_from_start": _stats(far),
        "goal_reached": reached[:, goal].tolist(),
        "subgoals": [world.cells[g].tolist() for g in r.subgoals.states],
        "sr_steps": int(r.steps),
        "final_option_steps": int(r.final_option_steps),
        "total_steps": int(r.total_steps),
    }
    if r.options is not None:
        out["final_options_reach_subgoal_from_start"] = _stats(
            options_reach_subgoals(world, r.options, r.subgoals.states, start))
    return out


# ---------------------------------------------------------------- command line


def add_arguments(p):
    from warp_sro.cli import add_common

    d = IncrementalConfig()
    o = OptionConfig()
    p.add_argument("--env", default="grid-4", help="grid-1..grid-4, open-N, or a map file")
    p.add_argument("--horizon", type=int, default=d.horizon, help="steps per episode (finite horizon)")
    p.add_argument("--iterations", type=int, default=d.iterations, help="iterations of Algorithm 1")
    p.add_argument("--episodes", type=int, default=d.episodes, help="exploration episodes per iteration and seed")
    p.add_argument("--k", type=int, default=d.k, help="sub-goals (options) per iteration and of the final SR-options")
    p.add_argument("--sr-min", type=float, default=d.sr_min, help="SR_min: lower percentile of reached L1 norms")
    p.add_argument("--sr-max", type=float, default=d.sr_max, help="SR_max: upper percentile of reached L1 norms")
    p.add_argument("--reach-threshold", type=float, default=d.reach_threshold,
                   help="a state is reached when its SR L1 norm exceeds this")
    p.add_argument("--seeds", type=int, default=5, help="independent seeds, batched as worlds")
    p.add_argument("--start", default=None, help="ROW,COL of the start cell (default: the bottom-left free cell)")
    p.add_argument("--sr-gamma", type=float, default=d.gamma, help="SR discount")
    p.add_argument("--sr-alpha", type=float, default=d.alpha, help="SR TD(0) learning rate (constant)")
    p.add_argument("--option-steps", type=int, default=d.option_steps, help="Q-learning transitions per option")
    p.add_argument("--option-walkers", type=int, default=o.walkers, help="epsilon-greedy walkers per option")
    p.add_argument("--option-lr", type=float, default=o.lr, help="option Q-learning rate")
    p.add_argument("--option-gamma", type=float, default=o.gamma, help="option discount")
    p.add_argument("--option-starts", choices=("reached", "all"), default=d.option_starts,
                   help="where option-learning walkers start: reached states, or all states")
    p.add_argument("--kmeans-restarts", type=int, default=KMeansConfig().restarts, help="k-means++ restarts")
    add_common(p, "runs/incremental")


def parse_start(world: GridWorld, text: str | None) -> int:
    """The start state from ``--start ROW,COL`` (None: the bottom-left free cell)."""
    bl = world.cells[world.bottom_left()]
    hint = f"pass --start ROW,COL of a free cell, e.g. --start {bl[0]},{bl[1]} (the bottom-left free cell)"
    if text is None:
        return world.bottom_left()
    try:
        r, c = (int(v) for v in str(text).split(","))
    except ValueError:
        raise ValueError(f"--start {text!r}: write ROW,COL (row 0 is the top line); {hint}") from None
    rows, cols = world.shape
    if not (0 <= r < rows and 0 <= c < cols):
        raise ValueError(f"--start {text}: cell (row {r}, col {c}) is outside {world.name} ({rows} x {cols}); {hint}")
    if world.state_index[r, c] < 0:
        raise ValueError(f"--start {text}: cell (row {r}, col {c}) of {world.name} is a wall; {hint}")
    return int(world.state_index[r, c])


def config_from(args) -> tuple[IncrementalConfig, OptionConfig, KMeansConfig]:
    cfg = IncrementalConfig(horizon=args.horizon, iterations=args.iterations, episodes=args.episodes, k=args.k,
                            sr_min=args.sr_min, sr_max=args.sr_max, reach_threshold=args.reach_threshold,
                            gamma=args.sr_gamma, alpha=args.sr_alpha, option_steps=args.option_steps,
                            option_starts=args.option_starts)
    cfg.validate()
    opt = OptionConfig(lr=args.option_lr, gamma=args.option_gamma, steps=args.option_steps,
                       walkers=args.option_walkers)
    opt.validate()
    km = KMeansConfig(restarts=args.kmeans_restarts)
    km.validate()
    if args.seeds < 1:
        raise ValueError(f"--seeds {args.seeds}: run at least 1 seed (5 or more for a mean and spread)")
    return cfg, opt, km


def run(args):
    from warp_sro.pipeline import versions

    world = gridworld.load(args.env)
    cfg, opt_cfg, km_cfg = config_from(args)
    start = parse_start(world, args.start)
    goal = world.top_right()
    dev = _device.get(args.device)
    out = runio.prepare(args.out, args.force)
    nworld = int(args.seeds)
    config = {
        "command": "incremental", "command_line": runio.command_line(), "env": args.env, "device": str(dev),
        "seed": args.seed, "seeds": nworld, "start": world.cells[start].tolist(), "goal": world.cells[goal].tolist(),
        "incremental": cfg, "options": opt_cfg, "kmeans": km_cfg, "versions": versions(),
    }
    runio.write_json(out / "config.json", config)
    recording = None
    if args.rrd:
        recording = rec.Recording(out / "run.rrd", "warp_sro_incremental", views=[
            ("2d", rec.L1_NORM, "SR L1 norm, candidates and sub-goals per iteration"),
            ("series", rec.STATES_REACHED, "states reached"),
            ("2d", f"{rec.FINAL_SUBGOALS}/plain", "SR-options: final sub-goals"),
            ("2d", f"{rec.FINAL_SUBGOALS}/incremental", "incremental SR-options: final sub-goals"),
        ])
    quiet = args.quiet

    def on_iteration(i, it: Iteration):
        runio.save_npz(out / f"iteration_{i + 1:02d}.npz", l1=it.l1, candidates=it.candidates, subgoals=it.subgoals,
                       subgoal_cells=world.cells[it.subgoals], sr_min=it.lo, sr_max=it.hi, reached=it.reached,
                       option_fraction=it.option_fraction, options_reach=it.options_reach, steps=it.steps,
                       cells=world.cells)
        if recording is not None:
            recording.time(i + 1, "iteration")
            recording.heatmap(rec.L1_NORM, world.to_grid(it.l1[0]))
            recording.points2d(rec.L1_CANDIDATES, rec.cell_xy(world.cells[np.flatnonzero(it.candidates[0])]),
                               colors=[255, 255, 255], radii=0.15)
            recording.points2d(rec.L1_SUBGOALS, rec.cell_xy(world.cells[it.subgoals[0]]), colors=[230, 30, 30],
                               radii=0.45, labels=[f"g{j}" for j in range(it.subgoals.shape[1])])
            recording.scalar(f"{rec.STATES_REACHED}/incremental", float(it.reached.mean()))
        if not quiet:
            print(f"iteration {i + 1}/{cfg.iterations}: states reached {it.reached.tolist()} "
                  f"(mean {it.reached.mean():.1f}), candidates {it.candidates.sum(axis=1).tolist()}, "
                  f"{it.steps:,} steps, {it.seconds:.1f} s", flush=True)

    t0 = time.perf_counter()
    cmp = compare(world, cfg, nworld, args.seed, dev, start, km_cfg, opt_cfg, on_iteration=on_iteration)
    total = time.perf_counter() - t0
    dist = world.distances()
    inc, plain = cmp.incremental, cmp.plain
    spread = {"plain": subgoal_spread(world, plain.subgoals.states, dist),
              "incremental": subgoal_spread(world, inc.subgoals.states, dist)}
    thr = cfg.reach_threshold
    per_iter = []
    for i, it in enumerate(inc.iterations):
        per_iter.append({
            "iteration": i + 1, "steps": int(it.steps), "states_reached": _stats(it.reached),
            "candidates": it.candidates.sum(axis=1).tolist(), "sr_min_l1": it.lo.tolist(), "sr_max_l1": it.hi.tolist(),
            "subgoals": [world.cells[g].tolist() for g in it.subgoals],
            "option_step_fraction": _stats(it.option_fraction),
            "options_reach_subgoal_from_start": it.options_reach.tolist(), "seconds": it.seconds,
        })
    ms = {name: method_summary(world, r, dist, start, goal, thr) for name, r in
          (("incremental", inc), ("plain", plain), ("plain_exploration_only", cmp.plain_explore))}
    diff = lambda key, other: _stats(np.array(ms["incremental"][key]["per_seed"]) - np.array(ms[other][key]["per_seed"]))  # noqa: E731
    summary = {
        "env": world.name, "seeds": nworld, "horizon": cfg.horizon, "reach_threshold": thr,
        "start": world.cells[start].tolist(), "goal": world.cells[goal].tolist(),
        "iterations": per_iter,
        "budget": {
            "exploration_steps": cfg.iterations * cfg.exploration_steps,
            "incremental_option_learning_steps": int(inc.steps - cfg.iterations * cfg.exploration_steps),
            "final_option_steps": int(inc.final_option_steps),
            "incremental_total": int(inc.total_steps), "plain_total": int(plain.total_steps),
            "note": "plain SR-options get ceil(incremental SR steps / horizon) random-walk episodes; both learn "
                    "their k final options alike",
        },
        "equal_budget": {"incremental": ms["incremental"], "plain": ms["plain"],
                         "incremental_minus_plain": {k: diff(k, "plain") for k in
                                                     ("states_reached", "subgoal_spread")}},
        "equal_exploration_steps": {"plain": ms["plain_exploration_only"],
                                    "incremental_minus_plain": {k: diff(k, "plain_exploration_only") for k in
                                                                ("states_reached", "subgoal_spread")}},
        "seconds": {**cmp.seconds, "total": total},
    }
    runio.write_json(out / "summary.json", summary)
    runio.save_npz(out / "final.npz", incremental_l1=inc.l1, plain_l1=plain.l1, plain_explore_l1=cmp.plain_explore.l1,
                   incremental_subgoals=inc.subgoals.states, plain_subgoals=plain.subgoals.states,
                   incremental_policy=inc.options.policy, incremental_beta=inc.options.beta,
                   incremental_potential=inc.options.potential, plain_policy=plain.options.policy,
                   plain_beta=plain.options.beta, plain_potential=plain.options.potential, cells=world.cells)
    figure_l1_norms(world, inc.iterations, out / "l1_norms.png", start)
    figure_final_subgoals(world, plain, inc, out / "final_subgoals.png", start, goal, spread)
    if recording is not None:
        for name, r in (("plain", plain), ("incremental", inc)):
            recording.heatmap(f"{rec.FINAL_SUBGOALS}/{name}", world.to_grid(r.l1[0]), static=True)
            recording.points2d(f"{rec.FINAL_SUBGOALS}/{name}/subgoals", rec.cell_xy(world.cells[r.subgoals.states[0]]),
                               colors=[230, 30, 30], radii=0.45, static=True)
        recording.close()
    e, p = ms["incremental"], ms["plain"]
    pe = ms["plain_exploration_only"]
    print(f"{world.name}: horizon {cfg.horizon}, {cfg.iterations} iterations, k = {cfg.k}, {nworld} seeds, device {dev}")
    print(f"states reached (|psi|_1 > {thr:g}), mean ± sd over seeds, at {inc.total_steps:,} env steps each:")
    print(f"  incremental {e['states_reached']['mean']:.1f} ± {e['states_reached']['sd']:.1f}   "
          f"plain {p['states_reached']['mean']:.1f} ± {p['states_reached']['sd']:.1f}   "
          f"(plain with the {cfg.iterations * cfg.exploration_steps:,} exploration steps only: "
          f"{pe['states_reached']['mean']:.1f} ± {pe['states_reached']['sd']:.1f})")
    print(f"sub-goal spread (mean pairwise distance): incremental {e['subgoal_spread']['mean']:.1f} ± "
          f"{e['subgoal_spread']['sd']:.1f}   plain {p['subgoal_spread']['mean']:.1f} ± {p['subgoal_spread']['sd']:.1f}")
    print(f"time {total:.1f} s; wrote {out}/")
