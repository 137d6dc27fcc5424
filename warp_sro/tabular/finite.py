"""Successor Options on any finite-state gymnasium environment (Discrete observations and actions):
the paper's Section 3.1 with the grid world replaced by a model learnt from the environment.

1. a uniformly random walk collected through the environment (a gymnasium sync vector env, or the
   env itself; reset on termination or truncation), ``random_walk``;
2. the empirical model (``empirical_model``): P(s'|s) = N(s, s') / N(s) of the random walk, and
   P(s'|s, a) = N(s, a, s') / N(s, a) for the options (an action never tried: a self-loop);
3. the SR psi = (I - gamma P)^-1 exactly, and by TD(0) on the recorded transitions (Eq. 1,
   ``sr.sr_td_transitions``); a state where the walk never acted (it ended episodes there, or was
   never reached) has the row e_s, psi(s, .) = 1[s = .]: it is where the walk stops;
4. k-means++ over the SR rows of the states where the walk acted (``kmeans.find_subgoals``);
5. options by value iteration on the empirical model for r(s, a, s') = psi_g[s'] - psi_g[s] (Eq. 3,
   ``options.model_option_q``), an option free to stop anywhere (worth 0, as the grid world's no-op
   makes it), terminating where max_a Q_g(s, a) <= 0.

States never reached are reported (``FiniteDiscovery.unreached``, ``warnings``) and never clustered;
their option is beta = 1 (terminate at once). MiniGrid environments (``MiniGrid-*`` ids) are wrapped
by ``warp_sro.tabular.finite_envs.MiniGridStates``: the agent's (x, y, direction) as one state; the env side
(spaces, making envs, layouts, digests) is ``warp_sro.tabular.finite_envs``."""

from __future__ import annotations

import dataclasses
import time

import gymnasium as gym
import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.base import stop as _stop
from warp_sro.base.config import check_int
from warp_sro.base.loops import Progress
from warp_sro.tabular.finite_config import FiniteConfig
from warp_sro.tabular.finite_envs import (
    Layout,
    MiniGridStates,
    SpaceError,
    check_spaces,
    env_digest,
    env_name,
    grid_layout,
    make_env,
    make_vec,
)
from warp_sro.tabular.kmeans import KMeansConfig, Subgoals, check_k, find_subgoals
from warp_sro.tabular.options import OptionConfig, Options, model_option_q, policy_and_termination
from warp_sro.tabular.sr import SRConfig, sr_error, sr_td_transitions

# The env side, used here and named here for the callers: ``finite.make_env``, ``finite.grid_layout``, ...
__all__ = ["FiniteConfig", "Walk", "random_walk", "EmpiricalModel", "empirical_model", "model_sr", "td_sr",
           "option_termination", "FiniteDiscovery", "discover_finite", "Layout", "MiniGridStates", "SpaceError",
           "check_spaces", "env_digest", "env_name", "grid_layout", "make_env", "make_vec"]
@dataclasses.dataclass
class Walk:
    """The random walk's transitions in the order they happened: state, action, next_state (n,) int32
    (indices from 0), terminated (n,) bool; nstate, nactions: the sizes of the spaces; reward (n,)
    float32: the env's reward of each transition."""

    state: np.ndarray
    action: np.ndarray
    next_state: np.ndarray
    terminated: np.ndarray
    nstate: int
    nactions: int
    reward: np.ndarray | None = None


def random_walk(env, transitions: int, seed: int = 0, envs: int = 8, env_kwargs: dict | None = None,
                progress: bool | None = False, stop=None) -> Walk:
    """``transitions`` transitions under uniformly random actions. env: a gymnasium id (``envs``
    copies in a sync vector env), a gymnasium.Env (reset by hand on termination or truncation) or a
    gymnasium VectorEnv (its autoreset mode NEXT_STEP or SAME_STEP). stop: a ``warp_sro.base.stop`` token
    polled every 256 steps (``Interrupted``); progress: a bar (None: tqdm's rule)."""
    check_int("transitions", transitions, 1, 2**31 - 1)
    own = isinstance(env, str)
    if own:
        probe = make_env(env, **(env_kwargs or {}))
        try:
            check_spaces(probe, env)  # one clear refusal before the vector env is built
        finally:
            probe.close()
        env = make_vec(env, envs, **(env_kwargs or {}))
    nstate, nactions, s0, a0 = check_spaces(env)
    rng = np.random.default_rng(seed)
    parts = []  # (s, a, s', terminated, reward) blocks
    count = 0
    bar = Progress(transitions, "random walk", progress, unit="transitions") if progress is not False else None

    def tick(i):
        if i % 256 == 0:
            _stop.check(stop, "while the random walk was collected")
            if bar is not None:
                bar.update(count)

    try:
        if isinstance(env, gym.vector.VectorEnv):
            mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
            if mode not in (gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP):
                raise ValueError(f"{env_name(env)}: a vector env with autoreset mode {mode} cannot be walked; "
                                 "use NEXT_STEP (gymnasium's default) or SAME_STEP")
            obs, _ = env.reset(seed=seed)
            skip = np.zeros(env.num_envs, dtype=bool)  # NEXT_STEP: this step only resets env i
            while count < transitions:
                tick(len(parts))
                a = rng.integers(0, nactions, env.num_envs)
                nxt, rew, term, trunc, info = env.step(a + a0)
                s2 = np.array(nxt, dtype=np.int64)
                if mode == gym.vector.AutoresetMode.SAME_STEP and (term | trunc).any():
                    done = np.flatnonzero(term | trunc)
                    s2[done] = np.asarray(info["final_obs"])[done]
                ok = ~skip
                parts.append((np.asarray(obs)[ok], a[ok], s2[ok], np.asarray(term)[ok], np.asarray(rew)[ok]))
                count += int(ok.sum())
                skip = (term | trunc) if mode == gym.vector.AutoresetMode.NEXT_STEP else skip
                obs = nxt
        else:
            obs, _ = env.reset(seed=seed)
            for a in rng.integers(0, nactions, transitions):
                tick(count)
                nxt, rew, term, trunc, _ = env.step(int(a) + a0)
                parts.append(([obs], [a], [nxt], [term], [rew]))
                obs = env.reset()[0] if (term or trunc) else nxt
                count += 1
    finally:
        if own:
            env.close()
        if bar is not None:
            bar.close()
    s, a, s2, t, rew = (np.concatenate([np.asarray(p[i]) for p in parts])[:transitions] for i in range(5))
    for obs in (s, s2):
        outside = (obs < s0) | (obs >= s0 + nstate)
        if outside.any():
            raise SpaceError(f"{env_name(env) if not own else env}: observation {obs[outside][0].item()!r} is outside its "
                             f"observation space Discrete({nstate}, start={s0}) (states {s0}..{s0 + nstate - 1}); "
                             "the env's observation_space must hold every observation it returns")
    return Walk((s - s0).astype(np.int32), a.astype(np.int32), (s2 - s0).astype(np.int32), t.astype(bool),
                nstate, nactions, rew.astype(np.float32))


@dataclasses.dataclass
class EmpiricalModel:
    """P(s'|s) of the random walk, (nstate, nstate) float64 (a zero row where it never acted), and
    P(s'|s, a) as successor lists: next_state, prob (nstate, nactions, M) (probabilities summing to
    1 per (s, a); padding has prob 0; an action never tried is a self-loop); visits (nstate,) N(s);
    tried (nstate, nactions) N(s, a) > 0; reached (nstate,): seen as s or s'."""

    P: np.ndarray
    next_state: np.ndarray
    prob: np.ndarray
    visits: np.ndarray
    tried: np.ndarray
    reached: np.ndarray

    @property
    def nstate(self) -> int:
        return int(self.P.shape[0])


def empirical_model(walk: Walk) -> EmpiricalModel:
    """The walk's model: P(s'|s) under the uniform random policy and P(s'|s,a), counts over visits
    (a state the walk never acted in keeps a zero row, reported as unreached)."""
    S, A = walk.nstate, walk.nactions
    s, a, s2 = (x.astype(np.int64) for x in (walk.state, walk.action, walk.next_state))
    visits = np.bincount(s, minlength=S)
    P = np.bincount(s * S + s2, minlength=S * S).reshape(S, S).astype(np.float64)
    P /= np.maximum(visits, 1)[:, None]  # P(s'|s) = N(s, s') / N(s)
    keys, counts = np.unique((s * A + a) * S + s2, return_counts=True)
    sa, nxt = keys // S, keys % S
    n_sa = np.bincount(sa, weights=counts, minlength=S * A)
    width = max(int(np.bincount(sa, minlength=S * A).max()), 1)
    rank = np.arange(len(keys)) - np.searchsorted(sa, sa)  # the successor's place among those of (s, a)
    next_state = np.repeat(np.repeat(np.arange(S), A)[:, None], width, axis=1)
    prob = np.zeros((S * A, width))
    prob[:, 0] = n_sa == 0  # an action never tried: a self-loop
    next_state[sa, rank] = nxt
    prob[sa, rank] = counts / n_sa[sa]  # P(s'|s, a) = N(s, a, s') / N(s, a)
    reached = np.zeros(S, dtype=bool)
    reached[s] = reached[s2] = True
    return EmpiricalModel(P, next_state.reshape(S, A, width).astype(np.int32), prob.reshape(S, A, width),
                          visits, (n_sa > 0).reshape(S, A), reached)


def model_sr(model: EmpiricalModel, gamma: float) -> np.ndarray:
    """The SR of the empirical random walk, psi = (I - gamma P)^-1, (nstate, nstate) float64."""
    return np.linalg.inv(np.eye(model.nstate) - gamma * model.P)


def td_sr(walk: Walk, model: EmpiricalModel, config: SRConfig, epochs: int, device=None, on_sr=None) -> np.ndarray:
    """TD(0) on the recorded transitions, in order, ``epochs`` times (Eq. 1: psi[s] += alpha (1_s +
    gamma psi[s'] - psi[s])), alpha linear from config.alpha to config.alpha_final; rows where the
    walk never acted start (and stay) at e_s. on_sr(transitions done, psi (nstate, nstate)) after
    each block. Returns psi (nstate, nstate) float32."""
    dev = _device.get(device)
    S, n = model.nstate, len(walk.state)
    init = np.zeros((1, S, S), dtype=np.float32)
    idle = np.flatnonzero(model.visits == 0)
    init[0, idle, idle] = 1.0
    sr = wp.array(init, dtype=float, device=dev)
    s = wp.array(walk.state[None], dtype=wp.int32, device=dev)
    s2 = wp.array(walk.next_state[None], dtype=wp.int32, device=dev)
    ones = wp.ones((1, n), dtype=wp.int32, device=dev)
    blocks = min(50, n)
    edges = np.linspace(0, n, blocks + 1).astype(np.int64)
    total = epochs * blocks
    for e in range(epochs):
        for b in range(blocks):
            lo, hi = int(edges[b]), int(edges[b + 1])
            mid = (e * blocks + b + 0.5) / total
            alpha = config.alpha + (config.alpha_final - config.alpha) * mid
            sr_td_transitions(sr, s[:, lo:hi], s2[:, lo:hi], ones[:, lo:hi], config.gamma, alpha)
            if on_sr is not None:
                on_sr(e * n + hi, sr.numpy()[0])
    return sr.numpy()[0].copy()


def option_termination(model: EmpiricalModel, policy: np.ndarray, beta: np.ndarray):
    """Whether each option, followed greedily under the empirical model from each state, terminates
    with probability 1, and its expected primitive steps until beta = 1: (terminates (K, nstate)
    bool, steps (K, nstate) float64, NaN-free: 0 where it never terminates).

    A state terminates with probability 1 unless it can reach, through beta = 0 states, a state from
    which no beta = 1 state can be reached. Steps: t = 0 where beta = 1, t = 1 + sum p t(s') else."""
    K, S = policy.shape
    rows = np.arange(S)
    nxt = model.next_state[rows, policy]  # (K, S, M)
    edge = model.prob[rows, policy] > 0
    stop = beta.astype(bool)
    k = np.arange(K)[:, None, None]

    def closure(seed):  # the states that can reach ``seed`` through beta = 0 states
        reach = seed.copy()
        while True:
            grown = reach | (~stop & (reach[k, nxt] & edge).any(-1))
            if (grown == reach).all():
                return reach
            reach = grown

    trapped = ~closure(stop)
    terminates = ~closure(trapped)
    steps = np.zeros((K, S))
    for o in range(K):
        go = np.flatnonzero(terminates[o] & ~stop[o])
        if go.size == 0:
            continue
        Q = np.zeros((S, S))
        np.add.at(Q, (np.repeat(rows, nxt.shape[-1]), nxt[o].ravel()), model.prob[rows, policy[o]].ravel())
        Q = Q[np.ix_(go, go)]  # the moves between states that go on (a move to a beta = 1 state ends)
        steps[o, go] = np.linalg.solve(np.eye(go.size) - Q, np.ones(go.size))
    return terminates, steps


@dataclasses.dataclass
class FiniteDiscovery:
    """What ``discover_finite`` found. env: the env's name; walk, model: the random walk and its
    empirical model; sr: the SR the sub-goals come from (nstate, nstate) float64; sr_exact, sr_td:
    both SRs (sr_td float32); sr_error: ||psi_TD - psi|| / ||psi||; subgoals: k-means over the rows of
    ``clustered`` (labels of the clustered states only); options: SR-options (nworld = 1; q
    (1, K, nstate, nactions)); terminates (K, nstate), steps (K, nstate): ``option_termination``;
    vi_sweeps: value-iteration sweeps; unreached / terminal: states never seen / seen only where an
    episode ended; warnings: lines for the user; seconds: wall time per stage."""

    env: str
    walk: Walk
    model: EmpiricalModel
    sr: np.ndarray
    sr_exact: np.ndarray
    sr_td: np.ndarray
    sr_error: float
    clustered: np.ndarray
    subgoals: Subgoals
    options: Options
    terminates: np.ndarray
    steps: np.ndarray
    vi_sweeps: int
    unreached: list
    terminal: list
    warnings: list
    seconds: dict

    @property
    def labels(self) -> np.ndarray:
        """The cluster of every state (nstate,), -1 where a state was not clustered."""
        lab = np.full(self.model.nstate, -1, dtype=np.int32)
        lab[self.clustered] = self.subgoals.labels[0, : len(self.clustered)]
        return lab


def discover_finite(env, k: int, seed: int = 0, transitions: int | None = None, gamma: float | None = None,
                    device=None, config: FiniteConfig | None = None, sr_config: SRConfig | None = None,
                    kmeans_config: KMeansConfig | None = None, option_config: OptionConfig | None = None,
                    env_kwargs: dict | None = None, on_sr=None, progress: bool | None = False,
                    stop=None) -> FiniteDiscovery:
    """Successor Options on a finite env: a gymnasium id, a gymnasium.Env or a VectorEnv with Discrete
    spaces. transitions, gamma: shortcuts for config.transitions and sr_config.gamma. The TD SR and
    k-means run on ``device``; on_sr(step, psi, error to the exact SR) while TD runs; progress, stop:
    the random walk's (``random_walk``). See the module's docstring."""
    config = dataclasses.replace(config or FiniteConfig(), **({"transitions": transitions} if transitions else {}))
    sr_config = dataclasses.replace(sr_config or SRConfig(), **({"gamma": gamma} if gamma is not None else {}))
    option_config = option_config or OptionConfig()
    for c in (config, sr_config, option_config):
        c.validate()
    name = env if isinstance(env, str) else env_name(env)
    seconds = {}
    t = time.perf_counter()
    walk = random_walk(env, config.transitions, seed, config.envs, env_kwargs, progress, stop)
    model = empirical_model(walk)
    seconds["walk"] = time.perf_counter() - t
    S = walk.nstate
    clustered = np.flatnonzero(model.visits > 0)  # the states where the walk acted
    check_k(k, len(clustered), "states where the random walk acted")
    t = time.perf_counter()
    exact = model_sr(model, sr_config.gamma)
    psi_td = td_sr(walk, model, sr_config, config.td_epochs, device,
                   on_sr=(lambda step, psi: on_sr(step, psi, float(sr_error(psi, exact)))) if on_sr else None)
    err = float(sr_error(psi_td, exact))
    sr = exact if config.sr_source == "exact" else psi_td.astype(np.float64)
    seconds["sr"] = time.perf_counter() - t
    t = time.perf_counter()
    sg = find_subgoals(sr[None].astype(np.float32), k, kmeans_config, seed, rows=[clustered], device=device)
    seconds["kmeans"] = time.perf_counter() - t
    t = time.perf_counter()
    phi = sr[sg.states[0]]  # Eq. 3's potential psi_g: the SR row of each sub-goal, (K, nstate)
    q, sweeps = model_option_q(model.next_state, phi, option_config.gamma, prob=model.prob, stop=True)
    policy, beta = policy_and_termination(q, noop=None)
    terminates, steps = option_termination(model, policy, beta)
    seconds["options"] = time.perf_counter() - t
    opts = Options(q[None].astype(np.float32), policy[None], beta[None], phi[None].astype(np.float32))
    unreached = np.flatnonzero(~model.reached).tolist()
    terminal = np.flatnonzero(model.reached & (model.visits == 0)).tolist()
    notes = []
    if unreached:
        shown = ", ".join(map(str, unreached[:12])) + (", ..." if len(unreached) > 12 else "")
        notes.append(f"warning: {name}: {len(unreached)} of {S} states were never reached by {len(walk.state):,} "
                     f"random-walk transitions (states {shown}); they have no sub-goal and their options terminate "
                     "at once (beta = 1); collect more (--finite.transitions) unless they cannot be reached")
    untried = int((~model.tried[clustered]).sum())
    if untried:
        notes.append(f"warning: {name}: {untried} (state, action) pairs of the reached states were never tried; "
                     "the model takes them as staying put (collect more with --finite.transitions)")
    if not terminates[:, clustered].all():
        notes.append(f"warning: {name}: some options do not terminate from every state (under the empirical "
                     "model): more transitions or a lower --options.gamma may help")
    return FiniteDiscovery(name, walk, model, sr, exact, psi_td, err, clustered, sg, opts, terminates, steps, sweeps,
                           unreached, terminal, notes, seconds)
