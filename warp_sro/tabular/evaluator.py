"""The training/evaluation loop of the paper's protocol: ``Evaluator`` trains every (method, seed,
pair) learner in blocks and evaluates it greedily after each block, keeping evaluations queued
ahead on a GPU (its window) and snapshots for checkpoints; ``Together`` runs several evaluators
at once; ``run_evaluation`` is the whole evaluation in memory. The protocol's data (methods,
configs, option sets, the learner table) is ``warp_sro.tabular.evaluate``."""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import time
from typing import Callable

import numpy as np
import warp as wp

from warp_sro.tabular import discovery, gridworld, smdp
from warp_sro.tabular.evaluate import (
    METHODS,
    EvaluateConfig,
    Learners,
    OptionSet,
    boundaries,
    build_spec,
    curve_point,
    option_share,
    sample_pairs,
    stack_option_sets,
    summarise,
)
from warp_sro.tabular.smdp import LearnerSpec, SMDPLearners


def kernel_modules(cfg: EvaluateConfig) -> list:
    """The Warp modules a resolved protocol ``cfg`` launches: option discovery's for its k (when a
    method uses options) and the SMDP kernels for its option sets (K = k; 1 for Q-learning alone),
    for ``device.preload``."""
    options = any(METHODS[m].option_set for m in cfg.methods)
    K = cfg.k if options else 1
    return (discovery.kernel_modules(cfg.k) if options else []) + smdp.kernel_modules(K, cfg.smdp)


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
        self.layout = Learners.of(cfg)
        spec = build_spec(list(cfg.methods), self.table, sets, index, self.starts, self.goals, cfg.e)
        self.total = len(self.layout)
        assert len(spec) == self.total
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
        self._snapshot_seconds, self._clock, self._last_snapshot = 0.0, time.monotonic, 0.0
        self.snapshots = {}  # evaluation index -> the learners' Snapshot right after it (keep_snapshots)

    def boundaries(self) -> np.ndarray:
        """Primitive step after which each evaluation runs, (evals,) int64."""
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

    def keep_snapshots(self, every: int = 0, before: Callable[[], None] | None = None, seconds: float = 0.0,
                       clock: Callable[[], float] = time.monotonic):
        """Take a snapshot of the learners right after an evaluation i (but the last), in stream
        order, i.e. the state a checkpoint after evaluation i holds, however far training has been
        queued beyond it; it waits in ``snapshots[i]``. One is taken when ``seconds`` (> 0) have
        passed on ``clock`` since the run started or the last snapshot was taken, and after each
        i with (i + 1) % every == 0 (``every`` > 0); never while an earlier one waits unread (the
        host buffers are reused). ``before()`` runs before each (e.g. waits until the previous
        snapshot is written). With ``every``, the window shrinks to it, so that snapshot i is read
        before i + every is due."""
        self._snapshot_every, self._before_snapshot = int(every), before
        self._snapshot_seconds, self._clock = float(seconds), clock
        self._last_snapshot = clock()
        if every:
            self.window = min(self.window, int(every))

    def _snapshot_due(self, i: int) -> bool:
        if i + 1 >= self.cfg.evals or self.snapshots:
            return False
        every, seconds = self._snapshot_every, self._snapshot_seconds
        return bool((every and (i + 1) % every == 0)
                    or (seconds > 0 and self._clock() - self._last_snapshot >= seconds))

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
        if self._snapshot_due(i):
            if self._before_snapshot is not None:
                self._before_snapshot()
            self.snapshots[i] = self.learners.snapshot()
            self._last_snapshot = self._clock()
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
        return option_share(*self.decision_counts(), self.layout)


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
        """Train ``ev`` with the others from now on (on its own CUDA stream on a GPU);
        ``on_eval(i)`` is called after its evaluation i is read, ``on_done()`` when it finishes."""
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
