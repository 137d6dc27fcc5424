"""The paper's evaluation (Section 4.4) on any finite gymnasium environment: SMDP Q-learning with
intra-option updates, batched as Warp kernels (``kernels/finite_smdp.py``), on the environment's
own rewards, terminations and start states.

- The task (``Task``): toy-text envs that publish their model (``env.unwrapped.P``: FrozenLake,
  CliffWalking, Taxi) are stepped on that exact table; any other env on the empirical model of a
  uniformly random walk (each (s, a)'s successors with their frequencies, mean rewards and whether
  the episode ended; the samples per (s, a) are reported). Deterministic envs have one successor
  per (s, a) and draw nothing; stochastic ones (slippery FrozenLake) draw the successor in the kernel
  from the categorical table.
- The learners: a learner is one (method, seed, start), in ``evaluate.Learners``' order (starts drawn
  by the env's own reset, new for each seed); each trains in episodes from its start and is
  evaluated greedily from it after every block: the discounted return sum gamma^t r_t (the curves,
  as the grids' greedy return) and the undiscounted one (the env's own score).
- The option sets, per seed: SR-options from ``finite.discover_finite`` (the random walk's SR,
  k-means++ over its rows, value iteration on the empirical model), Eigen-options and every peer
  of ``discovery.PEERS`` the methods name, on the same walk's state graph (sub-goal peers take the
  SR's rows psi_g as their potential, as SR-options do), each by the same value iteration.
- The check (``real_env_returns``): the final greedy policies rolled out in the real gymnasium env
  from the same starts, their mean undiscounted return beside the project's model's.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.kernels import finite_smdp as _kf
from warp_sro.tabular import gridworld
from warp_sro.tabular.discovery import PEERS
from warp_sro.tabular.evaluate import METHODS, Learners, peers_of
from warp_sro.tabular.finite import FiniteConfig, MiniGridStates, discover_finite, make_env
from warp_sro.tabular.kmeans import KMeansConfig
from warp_sro.tabular.options import OptionConfig, model_option_q, policy_and_termination
from warp_sro.tabular.smdp import SCHEMES, SMDPConfig
from warp_sro.tabular.sr import SRConfig


@dataclasses.dataclass
class Task:
    """A finite env's MDP as the learners step it: for each (s, a) M successors, succ (S, A, M)
    int32, prob (S, A, M) float64 (summing to 1; padding 0), reward (S, A, M) float32 and ends
    (S, A, M) bool (the episode terminates on that transition). exact: from the env's own table
    (``env.unwrapped.P``); else from a random walk, samples (S, A) its transitions per (s, a)."""

    env: str
    succ: np.ndarray
    prob: np.ndarray
    reward: np.ndarray
    ends: np.ndarray
    exact: bool
    samples: np.ndarray | None = None

    @property
    def nstate(self) -> int:
        return int(self.succ.shape[0])

    @property
    def nactions(self) -> int:
        return int(self.succ.shape[1])

    @property
    def nsucc(self) -> int:
        return int(self.succ.shape[2])


def exact_task(env_id: str, env) -> Task | None:
    """The task from the env's published model ``P[s][a] = [(p, s', r, terminated), ...]`` (gymnasium's
    toy-text envs), None where the env has none."""
    P = getattr(env.unwrapped, "P", None)
    if not isinstance(P, dict) or not P:
        return None
    S, A = int(env.observation_space.n), int(env.action_space.n)
    M = max(len(P[s][a]) for s in range(S) for a in range(A))
    succ = np.repeat(np.repeat(np.arange(S, dtype=np.int32)[:, None], A, axis=1)[:, :, None], M, axis=2)
    prob = np.zeros((S, A, M))
    reward = np.zeros((S, A, M), dtype=np.float32)
    ends = np.zeros((S, A, M), dtype=bool)
    for s in range(S):
        for a in range(A):
            for m, (p, s2, r, done) in enumerate(P[s][a]):
                succ[s, a, m], prob[s, a, m], reward[s, a, m], ends[s, a, m] = s2, p, r, done
    return Task(env_id, succ, prob, reward, ends, True)


def empirical_task(env_id: str, walk) -> Task:
    """The task from a random walk with rewards (``finite.Walk``): for each (s, a) the successors seen
    (s', ended) with their frequencies and mean rewards; an (s, a) never tried stays put, reward 0."""
    S, A = walk.nstate, walk.nactions
    s, a, s2 = (x.astype(np.int64) for x in (walk.state, walk.action, walk.next_state))
    end = walk.terminated.astype(np.int64)
    keys, inverse, counts = np.unique(((s * A + a) * S + s2) * 2 + end, return_inverse=True, return_counts=True)
    rsum = np.bincount(inverse, weights=walk.reward.astype(np.float64), minlength=len(keys))
    sa, rest = keys // (2 * S), keys % (2 * S)
    nxt, ended = rest // 2, rest % 2
    n_sa = np.bincount(sa, weights=counts, minlength=S * A)
    M = max(int(np.bincount(sa, minlength=S * A).max()), 1)
    rank = np.arange(len(keys)) - np.searchsorted(sa, sa)
    succ = np.repeat(np.repeat(np.arange(S, dtype=np.int32), A)[:, None], M, axis=1)
    prob = np.zeros((S * A, M))
    prob[:, 0] = n_sa == 0
    reward = np.zeros((S * A, M), dtype=np.float32)
    ends = np.zeros((S * A, M), dtype=bool)
    succ[sa, rank] = nxt
    prob[sa, rank] = counts / n_sa[sa]
    reward[sa, rank] = rsum / counts
    ends[sa, rank] = ended.astype(bool)
    return Task(env_id, succ.reshape(S, A, M), prob.reshape(S, A, M), reward.reshape(S, A, M), ends.reshape(S, A, M),
                False, n_sa.reshape(S, A).astype(np.int64))


def draw_starts(env_id: str, env_kwargs: dict, pairs: int, seeds: int, seed: int) -> np.ndarray:
    """(seeds, pairs) int32 start states, each from the env's own ``reset(seed=...)``, new for each
    seed."""
    env = make_env(env_id, **env_kwargs)
    try:
        return np.array([[int(env.reset(seed=int(np.random.default_rng([seed, s, 13]).integers(2**31)) + i)[0])
                          for i in range(pairs)] for s in range(seeds)], dtype=np.int32)
    finally:
        env.close()


class ModelGraph:
    """A finite env's state graph as the peers read a map's (``nstate``, ``next_state`` (S, A * M):
    the successors of positive probability, a self-loop in place of the others)."""

    def __init__(self, model):
        S = model.nstate
        self.nstate = S
        self.next_state = np.where(model.prob > 0, model.next_state,
                                   np.arange(S)[:, None, None]).reshape(S, -1).astype(np.int32)


@dataclasses.dataclass
class FiniteOptionSets:
    """Per seed and option set: policy, beta (seeds, k, S) int32, size_ratio (seeds, k) (AE), the
    states each option heads for (seeds, k) and the SR's error (seeds,); walk: the first seed's
    random walk (with rewards), the empirical task of an env that publishes no model."""

    policy: dict
    beta: dict
    size_ratio: dict
    subgoals: dict
    sr_error: np.ndarray
    seconds: float
    walk: object = None


def finite_option_sets(env_id: str, env_kwargs: dict, sets: tuple[str, ...], k: int, seeds: int, seed: int,
                       finite: FiniteConfig, sr: SRConfig, kmeans: KMeansConfig, options: OptionConfig,
                       device) -> FiniteOptionSets:
    """SR-options and the named peers' options for every seed (see the module's docstring)."""
    t = time.perf_counter()
    out = FiniteOptionSets({}, {}, {}, {}, np.zeros(seeds), 0.0)
    per = {n: ([], [], [], []) for n in ("sr", *sets)}
    for s in range(seeds):
        fd = discover_finite(env_id, k, seed=seed + s, device=device, config=finite, sr_config=sr,
                             kmeans_config=kmeans, option_config=options, env_kwargs=env_kwargs)
        out.sr_error[s] = fd.sr_error
        if s == 0:
            out.walk = fd.walk  # random_walk(env, transitions, seed, envs, kwargs): the task's walk too
        sizes = fd.subgoals.sizes[0].astype(np.float64)
        per["sr"][0].append(fd.options.policy[0])
        per["sr"][1].append(fd.options.beta[0])
        per["sr"][2].append((sizes / sizes.mean()).astype(np.float32))
        per["sr"][3].append(fd.subgoals.states[0])
        graph = ModelGraph(fd.model)
        for n in sets:
            found = PEERS[n].find(graph, k, 1, seed + s)[0]
            if PEERS[n].potentials is not None:
                phi, heads = found.astype(np.float64), found.argmax(axis=-1)
            else:
                phi, heads = fd.sr[found], found
            q, _ = model_option_q(fd.model.next_state, phi, options.gamma, prob=fd.model.prob, stop=True)
            policy, beta = policy_and_termination(q, noop=None)
            for lst, v in zip(per[n], (policy, beta, np.ones(k, np.float32), heads)):
                lst.append(v)
    for n, (pol, bet, ratio, heads) in per.items():
        out.policy[n], out.beta[n] = np.array(pol, np.int32), np.array(bet, np.int32)
        out.size_ratio[n], out.subgoals[n] = np.array(ratio, np.float32), np.array(heads, np.int32)
    out.seconds = time.perf_counter() - t
    return out


class FiniteLearners:
    """The (method, seed, start) learners of one finite env: ``train(n)`` steps every learner n
    primitive steps, ``evaluate(horizon)`` gives every learner's greedy (discounted, undiscounted)
    return, (L,) each."""

    def __init__(self, task: Task, layout: Learners, starts: np.ndarray, opts: FiniteOptionSets, e: float,
                 cfg: SMDPConfig, total_steps: int, seed: int, device, table: dict | None = None,
                 shard: tuple[int, int] | None = None):
        """shard (a, b): only learners a..b-1 of the layout, with the random streams they have in the
        whole batch (rand_init(seed, a + i)), so that shards run anywhere and, joined in order, give
        one process's returns."""
        table = table or METHODS
        self.device = _device.get(device)
        dev = self.device
        used = [n for n in opts.policy if any(table[m].option_set == n for m in layout.methods)]
        k = next(iter(opts.policy.values())).shape[1]
        nset = max(len(used), 1) * layout.seeds
        S, A = task.nstate, task.nactions
        policy = np.zeros((nset, k, S), np.int32)
        beta = np.ones((nset, k, S), np.int32)
        ratio = np.ones((nset, k), np.float32)
        for i, n in enumerate(used):
            policy[i * layout.seeds:(i + 1) * layout.seeds] = opts.policy[n]
            beta[i * layout.seeds:(i + 1) * layout.seeds] = opts.beta[n]
            ratio[i * layout.seeds:(i + 1) * layout.seeds] = opts.size_ratio[n]
        cols = {f: [] for f in ("start", "optset", "nopt", "scheme", "ratio")}
        for m in layout.methods:  # Learners' order: method, seed, start
            meth = table[m]
            for s in range(layout.seeds):
                cols["start"].append(starts[s])
                base = 0 if meth.option_set is None else used.index(meth.option_set) * layout.seeds
                cols["optset"].append(np.full(layout.pairs, base + s))
                cols["nopt"].append(np.full(layout.pairs, 0 if meth.option_set is None else k))
                cols["scheme"].append(np.full(layout.pairs, SCHEMES[meth.scheme]))
                cols["ratio"].append(np.full(layout.pairs, 1.0 if meth.scheme == "uniform" else e))
        a, b = shard if shard is not None else (0, len(layout))
        if not 0 <= a < b <= len(layout):
            raise ValueError(f"shard {a}..{b} is outside the {len(layout)} learners")
        cat = {f: np.concatenate(v)[a:b] for f, v in cols.items()}
        L = b - a
        self.L, self.k, self.A = L, k, A
        self.model = _kf.Model()
        cum = np.cumsum(task.prob, axis=-1)
        cum[..., -1] = np.where(task.prob.sum(-1) > 0, 1.0 + 1e-6, cum[..., -1])  # the last successor takes u -> 1
        for f, v, dt in (("succ", task.succ, wp.int32), ("cum", cum.astype(np.float32), float),
                         ("reward", task.reward, float), ("ends", task.ends.astype(np.int32), wp.int32)):
            setattr(self.model, f, wp.array(np.ascontiguousarray(v), dtype=dt, device=dev))
        self.tasks = _kf.Tasks()
        for f, dt in (("start", wp.int32), ("optset", wp.int32), ("nopt", wp.int32), ("scheme", wp.int32),
                      ("ratio", float)):
            setattr(self.tasks, f, wp.array(cat[f].astype(np.float32 if dt is float else np.int32), dtype=dt,
                                            device=dev))
        self.opts = _kf.Options()
        self.opts.policy = wp.array(policy, dtype=wp.int32, device=dev)
        self.opts.beta = wp.array(beta, dtype=wp.int32, device=dev)
        self.opts.size_ratio = wp.array(ratio, dtype=float, device=dev)
        self.params = _kf.Params()
        p = self.params
        p.gamma, p.lr, p.eps_start, p.eps_end = cfg.gamma, cfg.lr, cfg.eps_start, cfg.eps_end
        p.eps_steps = int(cfg.eps_steps or total_steps)
        p.train_horizon = int(cfg.train_horizon)
        p.max_option_steps = int(cfg.max_option_steps or S)
        p.nactions, p.nsucc = A, task.nsucc
        ln = self.ln = _kf.Learners()
        ln.q = wp.zeros((L, S, A + k), dtype=float, device=dev)
        ln.state = wp.array(cat["start"].astype(np.int32), dtype=wp.int32, device=dev)
        for f in ("opt_start", "opt_steps", "episode_steps", "decisions", "option_picks"):
            setattr(ln, f, wp.zeros(L, dtype=wp.int32, device=dev))
        for f in ("option", "last_option"):
            setattr(ln, f, wp.full(L, -1, dtype=wp.int32, device=dev))
        ln.opt_return = wp.zeros(L, dtype=float, device=dev)
        ln.opt_discount = wp.ones(L, dtype=float, device=dev)
        ln.rng = gridworld.init_rng(seed, (L,), dev, a)
        ln.visits = wp.zeros((L, S), dtype=wp.int32, device=dev)
        self.steps_done = 0

    def train(self, n: int):
        wp.launch(_kf.finite_train, dim=self.L, inputs=[self.model, self.tasks, self.opts, self.params,
                                                        self.steps_done, int(n)], outputs=[self.ln], device=self.device)
        self.steps_done += int(n)

    def evaluate(self, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        ret = wp.empty(self.L, dtype=float, device=self.device)
        total = wp.empty(self.L, dtype=float, device=self.device)
        steps = wp.empty(self.L, dtype=wp.int32, device=self.device)
        wp.launch(_kf.finite_evaluate, dim=self.L, inputs=[self.model, self.tasks, self.opts, self.params, self.ln.q,
                                                           self.ln.rng, int(horizon)],
                  outputs=[ret, total, steps], device=self.device)
        return ret.numpy(), total.numpy()


def kernel_modules() -> list:
    """The Warp module this evaluation launches, for ``device.preload``."""
    return [wp.get_module(_kf.__name__)]


def real_env_returns(env_id: str, env_kwargs: dict, learners: FiniteLearners, horizon: int,
                     seed: int) -> np.ndarray | None:
    """The undiscounted return of each learner's final greedy policy (actions and options, as the
    kernel plays it) rolled out once in the real gymnasium env from its start, (L,); None where the
    env cannot be put in a given state (toy-text envs can, through ``unwrapped.s``, and MiniGrid's
    through ``MiniGridStates.set_state``)."""
    env = make_env(env_id, **env_kwargs)
    try:
        env.reset(seed=seed)
        if isinstance(env, MiniGridStates):
            put = env.set_state
        elif hasattr(env.unwrapped, "s"):
            def put(s):
                env.unwrapped.s = s
        else:
            return None
        q = learners.ln.q.numpy()
        A = learners.A
        optset, nopt = learners.tasks.optset.numpy(), learners.tasks.nopt.numpy()
        pol, bet = learners.opts.policy.numpy(), learners.opts.beta.numpy()
        out = np.zeros(learners.L)
        start = learners.tasks.start.numpy()
        for l in range(learners.L):
            env.reset(seed=seed + l)
            put(int(start[l]))
            s, o, tau, total = int(start[l]), -1, 0, 0.0
            for _ in range(horizon):
                if o < 0:
                    choices = [q[l, s, c] for c in range(A)] + [q[l, s, A + j] if bet[optset[l], j, s] == 0 else -np.inf
                                                              for j in range(nopt[l])]
                    c = int(np.argmax(choices))
                    o, tau = (c - A, 0) if c >= A else (-1, 0)
                    a = c if c < A else int(pol[optset[l], o, s])
                else:
                    a = int(pol[optset[l], o, s])
                s, r, term, trunc, _ = env.step(a)
                s, total, tau = int(s), total + float(r), tau + 1
                if term:
                    break
                if o >= 0 and (bet[optset[l], o, s] == 1 or tau >= learners.params.max_option_steps):
                    o = -1
            out[l] = total
        return out
    finally:
        env.close()


@dataclasses.dataclass
class FiniteRun:
    """A finite env's evaluation: curves (methods, seeds, evals) of the mean discounted greedy return
    over starts, totals (methods, seeds, evals) of the undiscounted one, returns (evals, L) every
    learner's discounted return; the task, the starts (seeds, pairs), the option sets, the real env's
    undiscounted returns of the final policies (L,) or None, and the boundaries (evals,)."""

    curves: np.ndarray
    totals: np.ndarray
    returns: np.ndarray
    task: Task
    starts: np.ndarray
    options: FiniteOptionSets
    real: np.ndarray | None
    model_final: np.ndarray
    steps: np.ndarray
    seconds: dict


def prepare_finite(env_id: str, env_kwargs: dict, methods, *, k: int, pairs: int, seeds: int, seed: int,
                   sr: SRConfig, kmeans: KMeansConfig, options: OptionConfig, finite: FiniteConfig, device,
                   table: dict | None = None) -> tuple[Task, np.ndarray, FiniteOptionSets]:
    """What every shard of an evaluation shares: the task, the starts (seeds, pairs) and the option sets."""
    env = make_env(env_id, **env_kwargs)
    try:
        task = exact_task(env_id, env)
    finally:
        env.close()
    starts = draw_starts(env_id, env_kwargs, pairs, seeds, seed)
    opts = finite_option_sets(env_id, env_kwargs, peers_of(methods, table or METHODS), k, seeds, seed, finite, sr,
                              kmeans, options, device)
    if task is None:  # no published model: the empirical one of the random walk (the first seed's, walked once)
        task = empirical_task(env_id, opts.walk)
    return task, starts, opts


def train_finite(env_id: str, env_kwargs: dict, task: Task, starts: np.ndarray, opts: FiniteOptionSets, methods, *,
                 e: float, steps: int, evals: int, seed: int, eval_horizon: int, smdp: SMDPConfig, device,
                 table: dict | None = None, shard: tuple[int, int] | None = None, on_eval=None) -> dict:
    """Train and evaluate the learners (of ``shard``, or all): {"returns", "totals": (evals, learners)
    float32, "real": the real env's undiscounted returns of the final policies (learners,) or None,
    "seconds"}; on_eval(i, returns so far (i + 1, learners))."""
    seeds, pairs = starts.shape
    layout = Learners(tuple(methods), seeds, pairs)
    learners = FiniteLearners(task, layout, starts, opts, e, smdp, steps, seed, device, table, shard)
    bounds = np.round(np.arange(1, evals + 1) * steps / evals).astype(np.int64)
    returns = np.full((evals, learners.L), np.nan, np.float32)
    totals = np.full((evals, learners.L), np.nan, np.float32)
    t = time.perf_counter()
    done = 0
    for i, b in enumerate(bounds):
        learners.train(int(b) - done)
        done = int(b)
        returns[i], totals[i] = learners.evaluate(eval_horizon)
        if on_eval is not None:
            on_eval(i, returns[: i + 1])
    seconds = {"training": time.perf_counter() - t}
    t = time.perf_counter()
    real = real_env_returns(env_id, env_kwargs, learners, eval_horizon, seed)
    seconds["real_env"] = time.perf_counter() - t
    return {"returns": returns, "totals": totals, "real": real, "seconds": seconds}


def assemble(task: Task, starts: np.ndarray, opts: FiniteOptionSets, methods, parts: list[dict], steps: int,
             evals: int, seconds: dict) -> FiniteRun:
    """A FiniteRun from the shards' results (``train_finite``'s), joined in learner order."""
    layout = Learners(tuple(methods), *starts.shape)
    returns = np.concatenate([p["returns"] for p in parts], axis=1)
    totals = np.concatenate([p["totals"] for p in parts], axis=1)
    real = None if any(p["real"] is None for p in parts) else np.concatenate([p["real"] for p in parts])
    bounds = np.round(np.arange(1, evals + 1) * steps / evals).astype(np.int64)
    curves = np.moveaxis(layout.split(returns).mean(axis=-1), 0, -1)  # (methods, seeds, evals)
    tot = np.moveaxis(layout.split(totals).mean(axis=-1), 0, -1)
    return FiniteRun(curves, tot, returns, task, starts, opts, real, totals[-1], bounds, seconds)


def evaluate_finite(env_id: str, env_kwargs: dict, methods, *, k: int, e: float, steps: int, evals: int, pairs: int,
                    seeds: int, seed: int, eval_horizon: int, smdp: SMDPConfig, sr: SRConfig, kmeans: KMeansConfig,
                    options: OptionConfig, finite: FiniteConfig, device, table: dict | None = None,
                    on_eval=None) -> FiniteRun:
    """The whole evaluation of ``methods`` on a finite env in this process (see the module's
    docstring); on_eval(i, curves so far (i + 1, methods, seeds)) after each evaluation."""
    t = time.perf_counter()
    task, starts, opts = prepare_finite(env_id, env_kwargs, methods, k=k, pairs=pairs, seeds=seeds, seed=seed, sr=sr,
                                        kmeans=kmeans, options=options, finite=finite, device=device, table=table)
    seconds = {"discovery": time.perf_counter() - t}
    layout = Learners(tuple(methods), seeds, pairs)
    report = None if on_eval is None else (lambda i, r: on_eval(i, layout.split(r).mean(axis=-1)))
    part = train_finite(env_id, env_kwargs, task, starts, opts, methods, e=e, steps=steps, evals=evals, seed=seed,
                        eval_horizon=eval_horizon, smdp=smdp, device=device, table=table, on_eval=report)
    return assemble(task, starts, opts, methods, [part], steps, evals, {**seconds, **part["seconds"]})

