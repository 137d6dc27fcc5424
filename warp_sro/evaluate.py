"""The paper's evaluation (Section 4.4, Figures 4b and 4c), batched: methods x seeds x (start, goal)
pairs as independent SMDP learners in the same kernels.

A method is a row of ``METHODS``: the option set it uses (None: primitive actions only) and its
exploration scheme. To add a method, add a row (e.g. ``"eigen-ae": Method("eigen", "ae",
"Eigen-AE")``); option sets are data too (``OptionSet``), so a user's own options are evaluated by
passing them under a new name. This module is the algorithm only: the ``warp-sro evaluate`` job
(files, checkpoints, figures, recording) is ``warp_sro.jobs.evaluate``.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import time
from typing import Callable

import numpy as np
import warp as wp

from warp_sro import gridworld
from warp_sro.config import (
    INT32_MAX,
    ConfigError,
    check_choice,
    check_float,
    check_int,
    check_seed,
)
from warp_sro.kmeans import KMeansConfig
from warp_sro.options import OptionConfig, Options
from warp_sro.paper import protocol
from warp_sro.smdp import SCHEMES, LearnerSpec, SMDPConfig, SMDPLearners
from warp_sro.sr import SRConfig
from warp_sro.stats import mean_se


@dataclasses.dataclass(frozen=True)
class Method:
    """option_set: the name of the option set (None: Q-learning over actions only); scheme:
    uniform (options : actions = 1 : 1), nu (1 : e) or ae (1 : e * cluster size / mean size)."""

    option_set: str | None
    scheme: str
    label: str


# The one table of methods (paper Section 4.4).
METHODS = {
    "q": Method(None, "uniform", "Q-learning"),
    "sr": Method("sr", "uniform", "SR-options"),
    "sr-nu": Method("sr", "nu", "SR-NU"),
    "sr-ae": Method("sr", "ae", "SR-AE"),
    "eigen": Method("eigen", "uniform", "Eigen-options"),
    "eigen-nu": Method("eigen", "nu", "Eigen-NU"),
}
LABELS = {name: m.label for name, m in METHODS.items()}


@dataclasses.dataclass
class ProtocolConfig:
    """What every evaluation shares (evaluate on one grid; reproduce on several)."""

    methods: tuple[str, ...] = tuple(METHODS)  # methods to run (comma- or space-separated): q sr sr-nu sr-ae eigen eigen-nu
    pairs: int = 500  # random (start, goal) pairs per seed
    seeds: int = 5  # seeds: option sets and pairs
    evals: int = 100  # greedy evaluations, evenly spaced along training
    seed: int = 0  # random seed of the run
    device: str = "cpu"  # cpu, cuda or cuda:N
    checkpoint_every: int = 25  # evaluations between checkpoints (a kill loses at most this many)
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
        check_int("checkpoint_every", self.checkpoint_every, 0, hint=" (0: checkpoint only when interrupted)")
        self.smdp.validate()
        self.sr.validate()
        self.kmeans.validate()
        self.options.validate()


@dataclasses.dataclass
class EvaluateConfig(ProtocolConfig):
    """The evaluation protocol on one grid. None means the paper's value for the grid
    (``warp_sro.paper``): steps, k, e; eval_horizon None is twice the grid's diameter."""

    env: str = "grid-1"  # grid-1..grid-4, open-N / open-RxC, or a map file
    steps: int | None = None  # training steps per learner (None: the paper's)
    k: int | None = None  # options per option set (None: the paper's)
    e: float | None = None  # NU/AE ratio, options : actions = 1 : e (None: the paper's)
    eval_horizon: int | None = None  # primitive steps of a greedy evaluation (None: 2 x the grid's diameter)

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
            from warp_sro.sr import check_memory

            check_memory(world, self.seeds, self.device)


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
        ratio = (np.ones(options.policy.shape[:2]) if sizes is None
                 else sizes / np.asarray(sizes, np.float64).mean(axis=1, keepdims=True))
        return cls(options.policy.astype(np.int32), options.beta.astype(np.int32), ratio.astype(np.float32))

    @property
    def nopt(self) -> int:
        return int(self.policy.shape[1])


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
    """Learners ordered (method, seed, pair)."""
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


class Evaluator:
    """The training/evaluation loop of one protocol, in memory: learners for every (method, seed,
    pair), trained in blocks and evaluated greedily after each (``curves`` (methods, seeds, evals)).

    cfg: a resolved EvaluateConfig; sets: named OptionSets (one per seed); table: the methods.
    ``run(on_eval, stop)`` may stop at a safe point and be continued after ``load_state_dict``.

    shard (a, b): only learners a..b-1 of the (method, seed, pair) order, with the random streams
    they have in the whole batch, so that shards run anywhere and merged (``merge_returns``) give
    the bytes of one process. ``returns`` (evals, b - a) holds every learner's greedy return;
    ``curves`` is filled only when the shard is the whole batch.

    window: evaluations launched ahead of the host's reading them (default ``WINDOW`` on a GPU,
    1 on the CPU, where launches are synchronous): ``advance`` queues the training up to the next
    evaluation, the evaluation and the copy of its returns into host memory, ``collect`` waits for
    the oldest queued one only, so the GPU never waits for the host between evaluations.
    """

    def __init__(self, world: gridworld.GridWorld, cfg: EvaluateConfig, sets: dict[str, OptionSet], device,
                 table: dict | None = None, shard: tuple[int, int] | None = None, window: int | None = None):
        self.world, self.cfg, self.table = world, cfg, table or METHODS
        self.starts, self.goals = sample_pairs(world, cfg.pairs, cfg.seeds, cfg.seed)
        used = {self.table[m].option_set for m in cfg.methods} - {None}
        sets = {n: s for n, s in sets.items() if n in used}
        policy, beta, ratio, index = stack_option_sets(sets, cfg.seeds, world.nstate)
        spec = build_spec(list(cfg.methods), self.table, sets, index, self.starts, self.goals, cfg.e)
        self.total = len(spec)
        a, b = shard if shard is not None else (0, self.total)
        if not 0 <= a < b <= self.total:
            raise ValueError(f"shard {a}..{b} is outside the {self.total} learners")
        self.shard = (a, b)
        self.spec = LearnerSpec(*(getattr(spec, f.name)[a:b] for f in dataclasses.fields(LearnerSpec)))
        self.learners = SMDPLearners(world, self.spec, policy, beta, ratio, cfg.smdp, cfg.steps, cfg.seed, device)
        if a:  # the streams these learners have in the whole batch: rand_init(seed, a + i)
            self.learners.arrays["rng"].assign(gridworld.init_rng(cfg.seed, (b - a,), self.learners.device, a))
        self.returns = np.full((cfg.evals, b - a), np.nan, dtype=np.float32)
        self.curves = np.full((len(cfg.methods), cfg.seeds, cfg.evals), np.nan)
        self.evals_done = 0
        self.train_seconds = 0.0
        cuda = self.learners.device.is_cuda
        self.window = max(1, int(window if window is not None else (WINDOW if cuda else 1)))
        self._queued = collections.deque()  # evaluations launched, not read yet: (index, host returns, event)
        self._spare = []  # host buffers of read evaluations, for the next ones
        self._snapshot_every, self._before_snapshot = 0, None
        self.snapshots = {}  # evaluation index -> the learners' Snapshot right after it (keep_snapshots)

    def boundaries(self) -> np.ndarray:
        return boundaries(self.cfg)

    @property
    def finished(self) -> bool:
        return self.evals_done == self.cfg.evals

    def run(self, on_eval: Callable[[int], None] | None = None, stop: Callable[[], bool] | None = None) -> bool:
        """Train and evaluate until done (True) or until ``stop()`` (False, at a safe point: the
        learners, the step counter and ``evals_done`` agree). ``on_eval(i)`` after evaluation i."""
        together = Together(stop)
        together.add(self, on_eval)
        return together.run()

    @property
    def launched(self) -> int:
        """Evaluations launched so far (read or queued)."""
        return self.evals_done + len(self._queued)

    @property
    def queued(self) -> int:
        return len(self._queued)

    @property
    def can_launch(self) -> bool:
        return self.launched < self.cfg.evals and len(self._queued) < self.window

    def keep_snapshots(self, every: int, before: Callable[[], None] | None = None):
        """Take a snapshot of the learners right after each evaluation i with (i + 1) % every == 0
        (but the last), in stream order, i.e. the state a checkpoint after evaluation i holds, however
        far training has been queued beyond it; it waits in ``snapshots[i]``. ``before()`` runs
        before each (e.g. waits until the previous snapshot is written: the host buffers are
        reused); the window shrinks to ``every``, so that snapshot i is read before i + every is
        taken."""
        self._snapshot_every, self._before_snapshot = int(every), before
        if every:
            self.window = min(self.window, int(every))

    def advance(self, stop=None) -> bool:
        """Queue the training up to the next evaluation, the evaluation and the copy of its returns
        to the host (asynchronous on a GPU); False when ``stop()`` interrupted the training (at a
        safe point)."""
        i = self.launched
        bound = int(self.boundaries()[i])
        self.learners.train(bound - self.learners.steps_done, stop=stop)
        if self.learners.steps_done < bound:
            return False
        cuda = self.learners.device.is_cuda
        host = self._spare.pop() if self._spare else wp.empty(len(self.spec), dtype=float, device="cpu", pinned=cuda)
        self._queued.append((i, host, self.learners.evaluate_launch(self.cfg.eval_horizon, into=host)))
        every = self._snapshot_every
        if every and (i + 1) % every == 0 and i + 1 < self.cfg.evals:
            if self._before_snapshot is not None:
                self._before_snapshot()
            self.snapshots[i] = self.learners.snapshot()
        return True

    def collect(self) -> int:
        """Read the oldest queued evaluation (waiting for it, and for nothing queued after it);
        returns its index."""
        i, host, event = self._queued.popleft()
        if event is not None:
            wp.synchronize_event(event)
        ret = host.numpy().copy()
        self._spare.append(host)
        self.returns[i] = ret
        if self.shard == (0, self.total):
            self.curves[:, :, i] = curve_point(ret, self.cfg)
        self.evals_done = i + 1
        return i

    def state_dict(self) -> dict:
        """Everything a resumed run needs, as arrays the caller owns."""
        return {**self.learners.state_dict(), **self._own_state()}

    def snapshot(self):
        """The same as ``state_dict``, for a checkpoint written while training goes on: (the
        learners' ``Snapshot``, the evaluator's own arrays, copied). Nothing may be queued (see
        ``snapshots`` for the checkpoints taken while training is queued ahead)."""
        if self._queued:
            raise RuntimeError("collect the queued evaluations before a snapshot of the current state")
        return self.learners.snapshot(), self._own_state()

    def checkpoint_after(self, i: int):
        """What ``snapshot`` gives, for the checkpoint after evaluation i (just read): the snapshot
        kept right after it (``keep_snapshots``) with the evaluator's arrays now; None when no
        checkpoint falls after i."""
        snap = self.snapshots.pop(i, None)
        return None if snap is None else (snap, self._own_state())

    def _own_state(self) -> dict:
        """The evaluator's arrays (curves, returns, evaluations read), copied."""
        return {"curves": self.curves.copy(), "returns": self.returns.copy(), "evals_done": np.array(self.evals_done),
                "shard": np.array(self.shard)}

    def load_state_dict(self, d: dict):
        if self._queued:
            raise RuntimeError("a checkpoint is loaded before any evaluation is launched")
        if d["curves"].shape != self.curves.shape or tuple(d["shard"]) != self.shard:
            raise ValueError(f"the checkpoint holds curves {d['curves'].shape} of learners {tuple(d['shard'])}, "
                             f"this run {self.curves.shape} of learners {self.shard}")
        self.learners.load_state_dict(d)
        self.curves = np.array(d["curves"])
        self.returns = np.array(d["returns"])
        self.evals_done = int(d["evals_done"])

    def decision_counts(self) -> tuple[np.ndarray, np.ndarray]:
        """Per learner: decisions made and options picked."""
        return (self.learners.arrays["decisions"].numpy().copy(), self.learners.arrays["option_picks"].numpy().copy())

    def option_share(self) -> np.ndarray:
        """Per method: the share of decisions that picked an option."""
        return option_share(*self.decision_counts(), len(self.cfg.methods))


WINDOW = 16  # evaluations an evaluator queues ahead on a GPU (grid-3's 16: about 1 s of its training)


@dataclasses.dataclass
class _Entry:
    ev: "Evaluator"
    on_eval: Callable[[int], None] | None
    on_done: Callable[[], None] | None
    stream: object  # its CUDA stream (None on the CPU)
    since: float  # perf_counter when it joined
    active: bool = True


class Together:
    """Several evaluators trained and evaluated at once; evaluators may join while others train.

    On a GPU each evaluator launches on a CUDA stream of its own and keeps up to its ``window``
    evaluations queued ahead (``Evaluator.advance``); the host reads an evaluation only when it is
    the oldest queued one, so the evaluators' kernels overlap one another, and the host's own work
    between two reads (results, logs, checkpoints, another evaluator's option discovery before it
    joins) overlaps the kernels. On the CPU it is a plain round-robin, an evaluation at a time.
    Learners are independent, so the results equal those of running the evaluators one after
    another. ``on_eval(i)`` runs after evaluation i is read; ``on_done()`` once an evaluator has read
    its last. ``stop()`` (polled between launches) ends the run at a safe point: nothing more is
    launched and what is queued is read."""

    def __init__(self, stop: Callable[[], bool] | None = None):
        self.stop = stop
        self.entries: list[_Entry] = []
        self.stopped = False

    def add(self, ev: "Evaluator", on_eval: Callable[[int], None] | None = None,
            on_done: Callable[[], None] | None = None):
        dev = ev.learners.device
        stream = None
        if dev.is_cuda:
            stream = wp.Stream(dev)
            stream.wait_stream(dev.stream)  # the learners' arrays were made on the device's current stream
        self.entries.append(_Entry(ev, on_eval, on_done, stream, time.perf_counter()))
        if ev.finished:
            self._done(self.entries[-1])

    @staticmethod
    def _scope(e: _Entry):
        # sync_enter=False: the evaluator's stream does not wait for the device's current stream,
        # where another evaluator's option discovery may be running.
        return wp.ScopedStream(e.stream, sync_enter=False) if e.stream is not None else contextlib.nullcontext()

    def _active(self) -> list[_Entry]:
        return [e for e in self.entries if e.active]

    def launch(self):
        """Queue every evaluator's next evaluations, up to its window (on a GPU this returns at once)."""
        if self.stopped:
            return
        for e in self._active():
            with self._scope(e):
                while e.ev.can_launch:
                    if not e.ev.advance(self.stop):
                        self.stopped = True
                        return

    def collect(self):
        """Read the oldest queued evaluation of every evaluator, in turn (waiting for each)."""
        for e in self._active():
            if e.ev.queued:
                with self._scope(e):
                    i = e.ev.collect()
                    if e.on_eval is not None:
                        e.on_eval(i)
                if e.ev.finished:
                    self._done(e)

    @staticmethod
    def _settle(e: _Entry):
        # Everything launched on the evaluator's stream is complete (its arrays may be read or
        # copied on any stream after this).
        if e.stream is not None:
            wp.synchronize_stream(e.stream)

    def _done(self, e: _Entry):
        e.active = False
        self._settle(e)
        e.ev.train_seconds += time.perf_counter() - e.since
        if e.on_done is not None:
            e.on_done()

    def run(self) -> bool:
        """Until every evaluator is done (True) or ``stop()`` (False: every evaluator at a safe
        point, everything it launched read)."""
        while self._active():
            self.launch()
            if self.stopped:
                while any(e.ev.queued for e in self._active()):
                    self.collect()
                now = time.perf_counter()
                for e in self._active():
                    self._settle(e)  # a stop inside a block leaves training launched after the last evaluation
                    e.ev.train_seconds += now - e.since
                    e.since = now
                return not self._active()
            self.collect()
            if self.stop is not None and any(e.ev.launched < e.ev.cfg.evals for e in self._active()) and self.stop():
                self.stopped = True
        return True


def boundaries(cfg: EvaluateConfig) -> np.ndarray:
    """Primitive step after which evaluation i runs: evenly spaced along training."""
    return np.round(np.arange(1, cfg.evals + 1) * cfg.steps / cfg.evals).astype(np.int64)


def curve_point(returns: np.ndarray, cfg: EvaluateConfig) -> np.ndarray:
    """(methods, seeds): the mean greedy return over pairs, from every learner's return (L,)."""
    return returns.reshape(len(cfg.methods), cfg.seeds, cfg.pairs).mean(axis=2)


def option_share(decisions: np.ndarray, picks: np.ndarray, nmethod: int) -> np.ndarray:
    """Per method: options picked / decisions made, over all its learners."""
    return picks.reshape(nmethod, -1).sum(axis=1) / np.maximum(decisions.reshape(nmethod, -1).sum(axis=1), 1)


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
    return np.repeat(np.asarray(per_method, dtype=np.float64), cfg.seeds * cfg.pairs)


def run_evaluation(world: gridworld.GridWorld, cfg: EvaluateConfig, sets: dict[str, OptionSet], device=None,
             methods: dict | None = None) -> dict:
    """Run a whole evaluation in memory (no files): returns {"curves": (methods, seeds, evals),
    "steps": the evaluation steps, "methods": the per-method summary}. ``methods`` extends the
    METHODS table (e.g. {"mine": Method("mine", "nu", "my options")} with ``sets["mine"]``)."""
    table = {**METHODS, **(methods or {})}
    cfg = cfg.resolved(world)
    cfg.validate(world, table)
    ev = Evaluator(world, cfg, sets, device if device is not None else cfg.device, table)
    ev.run()
    summary = summarise(ev.curves, cfg.methods, table)
    for j, m in enumerate(cfg.methods):
        summary[m]["option_share_of_decisions"] = float(ev.option_share()[j])
    return {"curves": ev.curves, "steps": ev.boundaries(), "methods": summary}
