"""The paper's evaluation (Section 4.4, Figures 4b and 4c), batched: methods x seeds x (start, goal)
pairs as independent SMDP learners in the same kernels.

A method is a row of ``METHODS``: the option set it uses (None: primitive actions only) and its
exploration scheme. To add a method, add a row (e.g. ``"eigen-ae": Method("eigen", "ae",
"Eigen-AE")``); option sets are data too (``OptionSet``), so a user's own options are evaluated by
passing them under a new name. This module is the algorithm only: the ``warp-sro evaluate`` job
(files, checkpoints, figures, recording) is ``warp_sro.jobs.evaluate``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from warp_sro.analysis.stats import mean_se
from warp_sro.base import memory
from warp_sro.base.config import (
    INT32_MAX,
    ConfigError,
    check_choice,
    check_float,
    check_int,
    check_seed,
)
from warp_sro.base.names import LABELS
from warp_sro.tabular import gridworld
from warp_sro.tabular.discovery import PEERS
from warp_sro.tabular.finite_config import FiniteConfig
from warp_sro.tabular.kmeans import KMeansConfig
from warp_sro.tabular.options import OptionConfig, Options
from warp_sro.tabular.paper import protocol
from warp_sro.tabular.smdp import SCHEMES, LearnerSpec, SMDPConfig, SMDPLearners
from warp_sro.tabular.sr import SRConfig, check_memory


@dataclasses.dataclass(frozen=True)
class Method:
    """option_set: the name of the option set (None: Q-learning over actions only); scheme:
    uniform (options : actions = 1 : 1), nu (1 : e) or ae (1 : e * cluster size / mean size)."""

    option_set: str | None
    scheme: str
    label: str


# The one table of methods: the paper's six (Section 4.4), then each peer of
# ``warp_sro.tabular.discovery.PEERS`` with uniform and NU exploration (a row is an option set x an
# exploration scheme).
METHODS = {
    "q": Method(None, "uniform", LABELS["q"]),
    "sr": Method("sr", "uniform", LABELS["sr"]),
    "sr-nu": Method("sr", "nu", LABELS["sr-nu"]),
    "sr-ae": Method("sr", "ae", LABELS["sr-ae"]),
    "eigen": Method("eigen", "uniform", LABELS["eigen"]),
    "eigen-nu": Method("eigen", "nu", LABELS["eigen-nu"]),
    **{f"{peer}{suffix}": Method(peer, scheme, LABELS[f"{peer}{suffix}"])
       for peer in ("covering", "betweenness", "random") for suffix, scheme in (("", "uniform"), ("-nu", "nu"))},
}
PAPER_METHODS = ("q", "sr", "sr-nu", "sr-ae", "eigen", "eigen-nu")  # the paper's six methods: the default


def peers_of(methods, table: dict | None = None) -> tuple[str, ...]:
    """The peers (``discovery.PEERS``) a discovery for ``methods`` finds: Eigen-options always (the
    paper's baseline), then every other peer an option set of the methods names, in PEERS' order."""
    table = table or METHODS
    named = {table[m].option_set for m in methods if m in table}
    return ("eigen",) + tuple(n for n in PEERS if n != "eigen" and n in named)


@dataclasses.dataclass
class ProtocolConfig:
    """What every evaluation shares (evaluate on one grid; reproduce on several)."""

    methods: tuple[str, ...] = PAPER_METHODS  # methods to run (comma- or space-separated): q sr sr-nu sr-ae eigen eigen-nu
    pairs: int = 500  # random (start, goal) pairs per seed
    seeds: int = 5  # seeds: option sets and pairs
    evals: int = 100  # greedy evaluations, evenly spaced along training
    seed: int = 0  # random seed of the run
    device: str = "cpu"  # cpu, cuda or cuda:N
    checkpoint_seconds: float = 60.0  # seconds of work between checkpoints: a kill loses at most about this much (0: none by time)
    checkpoint_every: int = 0  # also a checkpoint every this many evaluations (0: by time only)
    smdp: SMDPConfig = dataclasses.field(default_factory=SMDPConfig)
    sr: SRConfig = dataclasses.field(default_factory=SRConfig)
    kmeans: KMeansConfig = dataclasses.field(default_factory=KMeansConfig)
    options: OptionConfig = dataclasses.field(default_factory=OptionConfig)

    def __post_init__(self):
        # "--methods q,sr" and "--methods q sr" both work; stored as a tuple of names.
        if isinstance(self.methods, str):
            self.methods = (self.methods,)
        self.methods = tuple(m.strip() for part in self.methods for m in str(part).split(",") if m.strip())

    def validate_protocol(self, methods: dict | None = None):
        """Raise ``ConfigError`` for a protocol setting outside its range or a method not in
        ``methods`` (default: ``METHODS``), naming it."""
        table = methods or METHODS
        if not self.methods:
            raise ConfigError("methods", "", f"name at least one of {', '.join(table)}")
        for m in self.methods:
            check_choice("methods", m, tuple(table))
        dup = sorted({m for m in self.methods if self.methods.count(m) > 1})
        if dup:
            raise ConfigError("methods", ",".join(self.methods), f"{', '.join(dup)} named twice; name each method once")
        check_int("pairs", self.pairs, 1, 10**7)
        check_int("seeds", self.seeds, 1, 10**5)
        check_int("evals", self.evals, 1, 10**6)
        check_seed("seed", self.seed)
        check_float("checkpoint_seconds", self.checkpoint_seconds, 0.0, 10.0**7,
                    hint=" (0 and checkpoint_every 0: a checkpoint only when interrupted)")
        check_int("checkpoint_every", self.checkpoint_every, 0, hint=" (0: by checkpoint_seconds only)")
        self.smdp.validate()
        self.sr.validate()
        self.kmeans.validate()
        self.options.validate()


@dataclasses.dataclass
class EvaluateConfig(ProtocolConfig):
    """The evaluation protocol on one grid, or on a finite gymnasium env (``gym``). None means the
    paper's value for the grid (``warp_sro.tabular.paper``): steps, k, e; eval_horizon None is twice
    the grid's diameter (on a gym env: ``warp_sro.jobs.evaluate_gym.GYM_DEFAULTS``)."""

    env: str = "grid-1"  # grid-1..grid-4, open-N / open-RxC, or a map file
    gym: str | None = None  # a gymnasium id with Discrete spaces (FrozenLake-v1, CliffWalking-v1, Taxi-v4, MiniGrid-FourRooms-v0) instead of --env: its own rewards and start states
    gym_kwargs: str = ""  # the gym env's keyword arguments: KEY=VALUE[,KEY=VALUE...], e.g. map_name=8x8,is_slippery=False
    steps: int | None = None  # training steps per learner (None: the paper's)
    k: int | None = None  # options per option set (None: the paper's)
    e: float | None = None  # NU/AE ratio, options : actions = 1 : e (None: the paper's)
    eval_horizon: int | None = None  # primitive steps of a greedy evaluation (None: 2 x the grid's diameter)
    finite: FiniteConfig = dataclasses.field(default_factory=FiniteConfig)  # --gym: the random walk and its SR

    def resolved(self, world: gridworld.GridWorld) -> "EvaluateConfig":
        """A copy with every None replaced by the value it stands for."""
        proto = protocol(self.env)
        c = dataclasses.replace(self)
        c.steps = proto.steps if self.steps is None else self.steps
        c.k = proto.k if self.k is None else self.k
        c.e = proto.e if self.e is None else self.e
        c.eval_horizon = 2 * int(world.distances().max()) if self.eval_horizon is None else self.eval_horizon
        return c

    def validate(self, world: gridworld.GridWorld | None = None, methods: dict | None = None):
        """Raise ``ConfigError`` for any setting outside its range, naming it; with ``world``, also
        the settings that depend on the map."""
        self.validate_protocol(methods)
        check_int("steps", self.steps, 1, INT32_MAX, none_ok=True)
        if self.steps is not None and self.steps < self.evals:
            raise ConfigError("steps", self.steps, f"must be at least evals ({self.evals}): one evaluation per "
                              "block of training steps")
        check_int("k", self.k, 1, none_ok=True)
        check_float("e", self.e, 0.0, lo_open=True, none_ok=True)
        check_int("eval_horizon", self.eval_horizon, 1, INT32_MAX, none_ok=True)
        if world is not None:
            if world.nstate < 2:
                raise ConfigError("env", self.env, "the map needs at least two free cells for start/goal pairs")
            if self.k is not None and self.k > world.nstate:
                raise ConfigError("k", self.k, f"must be <= the {world.nstate} states of {world.name}")
            check_memory(world, self.seeds, self.device)
            table = methods or METHODS
            memory.check_evaluation(self, world.nstate, table, protocol(self.env).k if self.k is None else self.k,
                                    peers_of(self.methods, table))


@dataclasses.dataclass
class OptionSet:
    """One option set per seed: policy, beta (nseed, K, nstate) int32 (beta 1 where an option
    terminates, i.e. outside its initiation set); size_ratio (nseed, K): cluster size / mean size
    (AE's ratio; ones for sets without clusters)."""

    policy: np.ndarray
    beta: np.ndarray
    size_ratio: np.ndarray

    @classmethod
    def from_options(cls, options: Options, sizes: np.ndarray | None = None) -> "OptionSet":
        """The option set of learnt ``Options``; ``sizes`` (nseed, K): the cluster sizes, which give
        AE its size ratio (size / mean size per seed; 1 without them)."""
        ratio = (np.ones(options.policy.shape[:2]) if sizes is None
                 else sizes / np.asarray(sizes, np.float64).mean(axis=1, keepdims=True))
        return cls(options.policy.astype(np.int32), options.beta.astype(np.int32), ratio.astype(np.float32))

    @property
    def nopt(self) -> int:
        return int(self.policy.shape[1])


@dataclasses.dataclass(frozen=True)
class Learners:
    """The one layout of an evaluation's learners: every learner is a (method, seed, pair), and the
    batch orders them method-major, then seed, then pair: learner index = (m * seeds + s) * pairs + p.
    The evaluator builds its spec in this order, and returns.npz, the shards, the curves and the cost
    model read it back through here."""

    methods: tuple[str, ...]
    seeds: int
    pairs: int

    @classmethod
    def of(cls, cfg: ProtocolConfig) -> Learners:
        """The layout of a protocol config's learners (its methods, seeds and pairs)."""
        return cls(tuple(cfg.methods), int(cfg.seeds), int(cfg.pairs))

    def __len__(self) -> int:
        return len(self.methods) * self.seeds * self.pairs

    @property
    def shape(self) -> tuple[int, int, int]:
        """(methods, seeds, pairs)."""
        return len(self.methods), self.seeds, self.pairs

    def split(self, values: np.ndarray) -> np.ndarray:
        """Per-learner values (..., learners) -> (..., methods, seeds, pairs)."""
        values = np.asarray(values)
        return values.reshape(*values.shape[:-1], *self.shape)

    def per_method(self, values) -> np.ndarray:
        """A value per method (methods,) -> the same value for each of its learners (learners,)."""
        return np.repeat(np.asarray(values), self.seeds * self.pairs)


def sample_pairs(world: gridworld.GridWorld, pairs: int, seeds: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random (start, goal) pairs with start != goal, new for each seed: (seeds, pairs) each."""
    if world.nstate < 2:
        raise ValueError("the map needs at least two free cells for start/goal pairs")
    starts, goals = [], []
    for s in range(seeds):
        rng = np.random.default_rng([seed, s, 7])
        a = rng.integers(0, world.nstate, pairs)
        b = (a + rng.integers(1, world.nstate, pairs)) % world.nstate  # uniform over the others
        starts.append(a)
        goals.append(b)
    return np.array(starts, dtype=np.int32), np.array(goals, dtype=np.int32)


def stack_option_sets(sets: dict[str, OptionSet], nseed: int, nstate: int):
    """Stack named option sets into the learners' tables: set index = name index * nseed + seed.
    Sets with fewer options than the largest are padded with options available nowhere.
    Returns (policy, beta, size_ratio, index of each name)."""
    names = list(sets)
    K = max([s.nopt for s in sets.values()] + [1])
    policy = np.zeros((max(len(names), 1) * nseed, K, nstate), np.int32)
    beta = np.ones_like(policy)
    ratio = np.ones((policy.shape[0], K), np.float32)
    for i, name in enumerate(names):
        s = sets[name]
        if s.policy.shape != (nseed, s.nopt, nstate) or s.beta.shape != s.policy.shape:
            raise ValueError(f"option set {name!r}: policy and beta must be ({nseed}, K, {nstate}), "
                             f"got {s.policy.shape} and {s.beta.shape}")
        policy[i * nseed:(i + 1) * nseed, : s.nopt] = s.policy
        beta[i * nseed:(i + 1) * nseed, : s.nopt] = s.beta
        ratio[i * nseed:(i + 1) * nseed, : s.nopt] = np.asarray(s.size_ratio, np.float32).reshape(nseed, s.nopt)
    return policy, beta, ratio, {n: i for i, n in enumerate(names)}


def build_spec(methods: list[str], table: dict, sets: dict[str, OptionSet], index: dict, starts, goals,
               e: float) -> LearnerSpec:
    """The learners' spec in ``Learners``' order (method, seed, pair)."""
    seeds, pairs = starts.shape
    cols = {f: [] for f in ("start", "goal", "optset", "nopt", "scheme", "ratio")}
    for m in methods:
        meth = table[m]
        if meth.option_set is not None and meth.option_set not in sets:
            raise ValueError(f"method {m!r} needs the option set {meth.option_set!r}, which was not given")
        nopt = 0 if meth.option_set is None else sets[meth.option_set].nopt
        base = 0 if meth.option_set is None else index[meth.option_set] * seeds
        for s in range(seeds):
            cols["start"].append(starts[s])
            cols["goal"].append(goals[s])
            cols["optset"].append(np.full(pairs, base + s))
            cols["nopt"].append(np.full(pairs, nopt))
            cols["scheme"].append(np.full(pairs, SCHEMES[meth.scheme]))
            cols["ratio"].append(np.full(pairs, 1.0 if meth.scheme == "uniform" else e))
    cat = {f: np.concatenate(v) for f, v in cols.items()}
    return LearnerSpec(cat["start"].astype(np.int32), cat["goal"].astype(np.int32), cat["optset"].astype(np.int32),
                       cat["nopt"].astype(np.int32), cat["scheme"].astype(np.int32), cat["ratio"].astype(np.float32))


def exploration_visits(world, options: OptionSet, ratios, steps: int, walkers: int, horizon: int, seed: int, device):
    """Figure 4b: state visits of pure exploration (epsilon = 1, no learning) with the options of
    seed 0, picking options : actions = 1 : e for each e in ``ratios``; (len(ratios), nstate)."""
    k = options.nopt
    rng = np.random.default_rng(seed)
    start = rng.integers(0, world.nstate, walkers).astype(np.int32)
    n = len(ratios)
    spec = LearnerSpec(np.tile(start, n), np.full(n * walkers, -1, np.int32), np.zeros(n * walkers, np.int32),
                       np.full(n * walkers, k, np.int32), np.full(n * walkers, SCHEMES["nu"], np.int32),
                       np.repeat(np.asarray(ratios, np.float32), walkers))
    cfg = SMDPConfig(lr=1e-9, eps_start=1.0, eps_end=1.0, train_horizon=horizon)
    learners = SMDPLearners(world, spec, options.policy[:1], options.beta[:1], options.size_ratio[:1], cfg, steps,
                            seed, device)
    learners.train(steps)
    return learners.arrays["visits"].numpy().reshape(n, walkers, world.nstate).sum(axis=1)


def visitation_metrics(world, visits: np.ndarray, subgoals: np.ndarray) -> dict:
    """Share of visits at the sub-goals or next to them, and the normalised entropy of visits."""
    near = np.zeros(world.nstate, dtype=bool)
    for g in subgoals:
        near[g] = True
        near[world.next_state[g]] = True
    p = visits / np.maximum(visits.sum(axis=-1, keepdims=True), 1)
    entropy = -(np.where(p > 0, p * np.log(np.where(p > 0, p, 1)), 0)).sum(-1) / np.log(world.nstate)
    return {"near_subgoal_share": (p[:, near].sum(-1)).tolist(), "entropy": entropy.tolist()}


def summarise(curves: np.ndarray, methods, table: dict | None = None) -> dict:
    """curves (methods, seeds, evals) of mean returns -> per method AUC (mean over evaluations),
    first and last return: mean and standard error over seeds."""
    table = table or METHODS
    return {m: {"label": table[m].label, "auc": mean_se(curves[i].mean(axis=1)), "first": mean_se(curves[i, :, 0]),
                "last": mean_se(curves[i, :, -1])} for i, m in enumerate(methods)}


def boundaries(cfg: EvaluateConfig) -> np.ndarray:
    """Primitive step after which evaluation i runs: evenly spaced along training."""
    return np.round(np.arange(1, cfg.evals + 1) * cfg.steps / cfg.evals).astype(np.int64)


def curve_point(returns: np.ndarray, cfg: EvaluateConfig) -> np.ndarray:
    """(methods, seeds): the mean greedy return over pairs, from every learner's return (L,)."""
    return Learners.of(cfg).split(returns).mean(axis=-1)


def option_share(decisions: np.ndarray, picks: np.ndarray, learners: Learners) -> np.ndarray:
    """Per method: options picked / decisions made, over all its learners."""
    n = len(learners.methods)
    return picks.reshape(n, -1).sum(axis=1) / np.maximum(decisions.reshape(n, -1).sum(axis=1), 1)


def shards(total: int, n: int, weights: np.ndarray | None = None) -> list[tuple[int, int]]:
    """n contiguous learner ranges of (almost) equal work: ``weights`` (total,) is each learner's
    relative cost (None: equal), and the edges cut its running sum in n equal parts."""
    n = min(n, total)
    if weights is None:
        edges = np.linspace(0, total, n + 1).round().astype(int)
    else:
        cum = np.concatenate([[0.0], np.cumsum(np.asarray(weights, dtype=np.float64))])
        edges = np.searchsorted(cum, np.linspace(0, cum[-1], n + 1)).clip(0, total)
        edges[0], edges[-1] = 0, total
        edges = np.maximum.accumulate(edges)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def learner_cost(cfg: EvaluateConfig, table: dict | None = None) -> np.ndarray:
    """Relative cost of each learner (method, seed, pair order): a step scans its 5 + K choices
    (Q-learning's 5, an option method's 5 + k), so shards of equal cost take equal time."""
    table = table or METHODS
    per_method = [5 + (0 if table[m].option_set is None else cfg.k) for m in cfg.methods]
    return Learners.of(cfg).per_method(np.asarray(per_method, dtype=np.float64))


def figure4b(world, options: OptionSet, subgoals: np.ndarray, e: float, seed: int, device):
    """Figure 4b's exploration visits with seed 0's options at options : actions = 1 : 1, 1 : e and
    1 : 500 (2,000 steps of 256 walkers each, episodes of 100 steps): (visits (3, nstate), their
    metrics (``visitation_metrics`` of seed 0's sub-goals, with the ratios), the ratios)."""
    ratios = [1.0, e, 500.0]
    visits = exploration_visits(world, options, ratios, steps=2000, walkers=256, horizon=100, seed=seed, device=device)
    metrics = visitation_metrics(world, visits, subgoals)
    metrics["ratios"] = ratios
    return visits, metrics, ratios
