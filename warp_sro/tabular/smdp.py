"""One batched SMDP Q-learner for every method (paper Section 4.4).

Q over the primitive actions plus the method's options; SMDP Q-learning for option executions,
intra-option value updates for every option whose policy agrees with the action taken, and
epsilon-greedy exploration whose exploratory pick follows the method's scheme (uniform, NU or AE).
Methods differ only in data: their option set and their exploration ratio.
"""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.base.config import INT32_MAX, check_choice, check_float, check_int
from warp_sro.kernels import constants as _kc
from warp_sro.kernels import schedule as _ks
from warp_sro.kernels import smdp as _k
from warp_sro.tabular.gridworld import NUM_ACTIONS, GridWorld, init_rng

# Exploration schemes by name (the values are the kernels' constants).
SCHEMES = {"uniform": int(_kc.SCHEME_UNIFORM), "nu": int(_kc.SCHEME_NU), "ae": int(_kc.SCHEME_AE)}

# The choices of the kernels' TIE_RULES and OPTION_CHOICES as types, so that the command line lists
# them (tests/tabular/test_smdp.py checks that the two agree).
TieRule = typing.Literal["lowest", "random", "lowest-move"]
OptionChoice = typing.Literal["initiation", "no-immediate"]


@dataclasses.dataclass
class SMDPConfig:
    """Learner settings (the paper is silent on most; defaults from the authors' code).

    lr: Q-learning rate (0.05). gamma: discount (0.99). eps_start, eps_end: epsilon, linear over
    ``eps_steps`` primitive steps (None: the whole training run), 1 -> 0.2. goal_reward: +10.
    train_horizon: a training episode restarts from the start after this many primitive steps.
    max_option_steps: an option is cut after this many steps (None: the number of states), in
    training and in evaluation.

    Choices the paper leaves open (defaults: the authors' code, i.e. this learner's behaviour
    before they were settings; ``warp_sro.kernels.smdp.smdp_kernels`` defines them exactly):
    tie_rule_train, tie_rule_eval: how the greedy choice breaks ties among the maximal Q(s, c):
    ``lowest`` (lowest choice index: the no-op when all Q are 0), ``random`` (uniform among the
    tied, one draw when more than one ties; training draws from the learner's RNG stream,
    evaluation from its own stream rand_init(learner's RNG state, EVAL_STREAM), which leaves the
    training stream untouched, so resumed runs are unchanged), ``lowest-move`` (the lowest tied
    choice other than the no-op, where one exists).
    option_choice: where an option may be chosen (and counts in max_c Q(s, c)): ``initiation``
    (beta_o(s) = 0), or ``no-immediate`` (also its first step moves, s' != s, to a state with
    beta_o(s') = 0: no option that would stop after a single step or stand still).
    The evaluation episode's cap is ``EvaluateConfig.eval_horizon`` (primitive steps, options
    included: an option still executing at the cap is cut there).
    """

    lr: float = 0.05
    gamma: float = 0.99
    eps_start: float = 1.0
    eps_end: float = 0.2
    eps_steps: int | None = None
    goal_reward: float = 10.0
    train_horizon: int = 1000
    max_option_steps: int | None = None
    tie_rule_train: TieRule = "lowest"  # greedy ties in training: lowest (index; no-op first), random (learner's RNG) or lowest-move (lowest non-no-op)
    tie_rule_eval: TieRule = "lowest"  # greedy ties in evaluation: lowest, random (own stream from the learner's RNG state) or lowest-move
    option_choice: OptionChoice = "initiation"  # where an option may be chosen: initiation (beta(s) = 0) or no-immediate (also not if its first step stays put or ends it)

    def validate(self, where: str = "smdp"):
        """Raise ``ConfigError`` naming the first setting outside its range (``where``: its prefix)."""
        check_float(f"{where}.lr", self.lr, 0.0, 1.0, lo_open=True)
        check_float(f"{where}.gamma", self.gamma, 0.0, 1.0, hi_open=True)
        check_float(f"{where}.eps_start", self.eps_start, 0.0, 1.0)
        check_float(f"{where}.eps_end", self.eps_end, 0.0, 1.0)
        check_int(f"{where}.eps_steps", self.eps_steps, 1, INT32_MAX, none_ok=True)
        check_float(f"{where}.goal_reward", self.goal_reward, 0.0, lo_open=True)
        check_int(f"{where}.train_horizon", self.train_horizon, 1, INT32_MAX)
        check_int(f"{where}.max_option_steps", self.max_option_steps, 1, INT32_MAX, none_ok=True)
        check_choice(f"{where}.tie_rule_train", self.tie_rule_train, _k.TIE_RULES)
        check_choice(f"{where}.tie_rule_eval", self.tie_rule_eval, _k.TIE_RULES)
        check_choice(f"{where}.option_choice", self.option_choice, _k.OPTION_CHOICES)


@dataclasses.dataclass
class LearnerSpec:
    """Per-learner data (L,): start, goal, option set index, option count, scheme, ratio e."""

    start: np.ndarray
    goal: np.ndarray
    optset: np.ndarray
    nopt: np.ndarray
    scheme: np.ndarray
    ratio: np.ndarray

    def __len__(self):
        return len(self.start)


def choosable(next_state: np.ndarray, policy: np.ndarray, beta: np.ndarray, option_choice: str) -> np.ndarray:
    """Where each option may be chosen, (nset, K, nstate) int32 (see ``SMDPConfig.option_choice``):
    initiation, beta(s) = 0; no-immediate, also s' = next_state[s, policy(s)] != s and beta(s') = 0."""
    ok = beta == 0
    if option_choice == "no-immediate":
        s = np.arange(policy.shape[-1])
        s1 = np.asarray(next_state)[s, policy]  # (nset, K, nstate) the first step's state
        ok &= (s1 != s) & (np.take_along_axis(beta, s1, axis=-1) == 0)
    return ok.astype(np.int32)


def pack_options(policy: np.ndarray, beta: np.ndarray, choosable: np.ndarray) -> np.ndarray:
    """The option sets as the SMDP kernels read them (``kernels/smdp.py``: ``option_words``):
    (nset, K, nstate) policy in 0..4, beta and choosable in {0, 1} -> (nset, nstate, W) int32:
    word k // 8 bits 4 (k % 8).. = pi_k(s) (``POLICY_BITS`` = 4); word pw + k // 32 bit k % 32 = beta_k(s); word
    pw + bw + k // 32 bit k % 32 = choosable_k(s)."""
    nset, K, nstate = policy.shape
    pw, bw, W = _k.option_words(K)
    words = np.zeros((nset, nstate, W), np.uint32)
    for k in range(K):
        p, b = divmod(k, _k.POLICIES_PER_WORD)
        words[:, :, p] |= policy[:, k, :].astype(np.uint32) << np.uint32(_k.POLICY_BITS * b)
        words[:, :, pw + k // 32] |= beta[:, k, :].astype(np.uint32) << np.uint32(k % 32)
        words[:, :, pw + bw + k // 32] |= choosable[:, k, :].astype(np.uint32) << np.uint32(k % 32)
    return words.view(np.int32)


@dataclasses.dataclass
class Snapshot:
    """The learners' state at one point, in host buffers (``SMDPLearners.snapshot``)."""

    event: object  # the copy's CUDA event (None on the CPU: the copy is done)
    host: dict

    def arrays(self) -> dict:
        """The arrays, once the copy is complete (waits for it on a GPU)."""
        if self.event is not None:
            wp.synchronize_event(self.event)
        return self.host


STATE_FIELDS = ("q", "state", "option", "opt_start", "opt_return", "opt_discount", "opt_steps", "episode_steps",
                "last_option", "rng", "visits", "decisions", "option_picks")


def kernel_modules(K: int, config: SMDPConfig) -> list:
    """The Warp modules of the SMDP kernels for option sets of ``K`` options under ``config``'s tie
    rules (training and evaluation), for ``device.preload``."""
    ks = _k.smdp_kernels(K, config.tie_rule_train, config.tie_rule_eval)
    return [ks.train.module, ks.evaluate.module]


class SMDPLearners:
    """L independent SMDP learners on one grid, trained and evaluated in single launches.

    option_policy, option_beta: (nset, K, nstate) int32; size_ratio: (nset, K) float.
    """

    def __init__(self, world: GridWorld, spec: LearnerSpec, option_policy, option_beta, size_ratio,
                 config: SMDPConfig, total_steps: int, seed: int = 0, device=None):
        config.validate()
        self.world, self.spec, self.config = world, spec, config
        self.device = dev = _device.get(device)
        L = len(spec)
        policy = np.asarray(option_policy, dtype=np.int32)
        if policy.ndim != 3 or policy.shape[2] != world.nstate:
            raise ValueError(f"option policies must be (nset, K, {world.nstate}), got {policy.shape}")
        K = policy.shape[1]
        if (np.asarray(spec.nopt) > K).any():
            raise ValueError(f"a learner asks for more options than the {K} in its set")
        if (spec.start == spec.goal).any():
            raise ValueError("every learner needs start != goal")
        self.K = K
        self.kernels = _k.smdp_kernels(K, config.tie_rule_train, config.tie_rule_eval)
        self.table = world.device_table(dev)
        t = _k.Tasks()
        t.start = wp.array(spec.start, dtype=wp.int32, device=dev)
        t.goal = wp.array(spec.goal, dtype=wp.int32, device=dev)
        t.optset = wp.array(spec.optset, dtype=wp.int32, device=dev)
        t.nopt = wp.array(spec.nopt, dtype=wp.int32, device=dev)
        t.scheme = wp.array(spec.scheme, dtype=wp.int32, device=dev)
        t.ratio = wp.array(spec.ratio, dtype=float, device=dev)
        self.tasks = t
        beta = np.asarray(option_beta, dtype=np.int32)
        if beta.shape != policy.shape:
            raise ValueError(f"option terminations must be {policy.shape} like the policies, got {beta.shape}")
        if ((policy < 0) | (policy >= NUM_ACTIONS)).any():
            raise ValueError(f"option policies must be actions 0..{NUM_ACTIONS - 1}, got {policy.min()}..{policy.max()}")
        if ((beta != 0) & (beta != 1)).any():
            raise ValueError("option terminations must be 0 (the option goes on) or 1 (it stops)")
        o = _k.OptionSets()
        o.packed = wp.array(pack_options(policy, beta, choosable(world.next_state, policy, beta,
                                                                    config.option_choice)),
                            dtype=wp.int32, device=dev)
        o.size_ratio = wp.array(np.asarray(size_ratio, dtype=np.float32).reshape(policy.shape[:2]), dtype=float,
                                device=dev)
        self.sets = o
        p = _k.Params()
        p.gamma, p.lr = float(config.gamma), float(config.lr)
        p.eps_start, p.eps_end = float(config.eps_start), float(config.eps_end)
        p.eps_steps = int(config.eps_steps or total_steps)
        p.goal_reward = float(config.goal_reward)
        p.train_horizon = int(config.train_horizon)
        p.max_option_steps = int(config.max_option_steps or world.nstate)
        self.params = p
        self.arrays = {
            "q": wp.zeros((L, world.nstate, NUM_ACTIONS + K), dtype=float, device=dev),
            "state": wp.array(spec.start, dtype=wp.int32, device=dev),
            "option": wp.full(L, -1, dtype=wp.int32, device=dev),
            "opt_start": wp.zeros(L, dtype=wp.int32, device=dev),
            "opt_return": wp.zeros(L, dtype=float, device=dev),
            "opt_discount": wp.ones(L, dtype=float, device=dev),
            "opt_steps": wp.zeros(L, dtype=wp.int32, device=dev),
            "episode_steps": wp.zeros(L, dtype=wp.int32, device=dev),
            "last_option": wp.full(L, -1, dtype=wp.int32, device=dev),
            "rng": init_rng(seed, (L,), dev),
            "visits": wp.zeros((L, world.nstate), dtype=wp.int32, device=dev),
            "decisions": wp.zeros(L, dtype=wp.int32, device=dev),
            "option_picks": wp.zeros(L, dtype=wp.int32, device=dev),
        }
        self.step = wp.zeros(1, dtype=wp.int32, device=dev)
        self.steps_done = 0  # host mirror of ``step``
        self._returns = wp.zeros(L, dtype=float, device=dev)
        self._steps = wp.zeros(L, dtype=wp.int32, device=dev)
        self._host = None  # the snapshots' host buffers, made by the first
        self._bind()

    def _bind(self):
        ln = _k.Learners()
        for name in STATE_FIELDS:
            setattr(ln, name, self.arrays[name])
        self.learners = ln

    @property
    def q(self) -> wp.array:
        return self.arrays["q"]

    def train(self, nstep: int, per_launch: int = 256, stop=None) -> int:
        """Advance every learner ``nstep`` primitive steps; returns the steps taken.

        ``stop()`` (optional) is polled between launches: when it returns True, training stops
        there, with the learners' state and the step counter in agreement (a safe point). The
        result does not depend on how the steps are split into launches."""
        done = 0
        while done < nstep:
            m = min(per_launch, nstep - done)
            wp.launch(self.kernels.train, dim=len(self.spec),
                      inputs=[self.table, self.tasks, self.sets, self.params, self.step, int(m)],
                      outputs=[self.learners], device=self.device)
            wp.launch(_ks.advance_counter, dim=1, inputs=[int(m)], outputs=[self.step], device=self.device)
            done += m
            self.steps_done += m
            if stop is not None and done < nstep and stop():
                break
        return done

    def evaluate(self, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """Greedy return (L,) from each start within ``horizon`` primitive steps (options included),
        and steps taken. Reads the learners' state only (the random tie rule draws from a stream
        derived from the RNG state, which is not advanced): evaluating twice gives the same."""
        self.evaluate_launch(horizon)
        return self.evaluate_result()

    def evaluate_launch(self, horizon: int, into: wp.array | None = None):
        """Launch the greedy evaluation without waiting for it (``evaluate_result`` reads it). With
        ``into`` (a host float32 array (L,), page-locked for a GPU) the copy of the returns into it
        is queued after it, and the copy's CUDA event is returned (None on the CPU, where the copy
        is done on return)."""
        wp.launch(self.kernels.evaluate, dim=len(self.spec),
                  inputs=[self.table, self.tasks, self.sets, self.params, self.q, self.arrays["rng"], int(horizon)],
                  outputs=[self._returns, self._steps], device=self.device)
        if into is None:
            return None
        wp.copy(into, self._returns)
        return self.device.stream.record_event() if self.device.is_cuda else None

    def evaluate_result(self) -> tuple[np.ndarray, np.ndarray]:
        """The last evaluation's greedy return and steps of every learner, host copies (L,) each."""
        return self._returns.numpy().copy(), self._steps.numpy().copy()

    # -- checkpoints: every array of the learners' state, and the step counter
    def state_dict(self) -> dict:
        """A copy of the state that the caller owns (see ``snapshot`` for the checkpoints' copy)."""
        return {name: np.array(a) for name, a in self.snapshot().arrays().items()}

    def snapshot(self) -> "Snapshot":
        """Copy the state now (a consistent point: the current stream's work so far) into host
        buffers that these learners keep, so that later checkpoints neither allocate nor touch new
        memory (a fresh 554 MB copy of grid-3's Q tables costs seconds; into the kept buffers, tens
        of milliseconds). On a GPU the buffers are page-locked and the copy is queued on the current
        stream, which only that copy delays. The buffers are reused: a snapshot's arrays are valid
        until the next ``snapshot``."""
        state = {**self.arrays, "step": self.step}
        if self._host is None:
            self._host = {name: wp.empty(a.shape, dtype=a.dtype, device="cpu", pinned=self.device.is_cuda)
                          for name, a in state.items()}
        for name, a in state.items():
            wp.copy(self._host[name], a)
        return Snapshot(self.device.stream.record_event() if self.device.is_cuda else None,
                        {name: h.numpy() for name, h in self._host.items()})

    def load_state_dict(self, d: dict):
        for name, a in self.arrays.items():
            if d[name].shape != tuple(a.shape):
                raise ValueError(f"checkpoint field {name} has shape {d[name].shape}, expected {a.shape}")
            a.assign(wp.array(np.ascontiguousarray(d[name]), dtype=a.dtype, device=self.device))
        self.step.assign(wp.array(d["step"], dtype=wp.int32, device=self.device))
        self.steps_done = int(np.asarray(d["step"]).reshape(-1)[0])
