"""The paper's evaluation (Section 4.4, Figures 4b and 4c), batched: six methods x seeds x
(start, goal) pairs as independent SMDP learners in the same kernels, and the ``warp-sro evaluate``
job (resumable after Ctrl-C)."""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from warp_sro import device as _device
from warp_sro import figures, gridworld, runio
from warp_sro import recording as rec
from warp_sro.kmeans import KMeansConfig
from warp_sro.options import OptionConfig
from warp_sro.paper import protocol
from warp_sro.pipeline import (Discovery, add_option_arguments, add_sr_arguments, configs_from, discover,
                               eigen_subgoals, versions)
from warp_sro.smdp import SCHEMES, LearnerSpec, SMDPConfig, SMDPLearners
from warp_sro.sr import SRConfig

# method -> (option set, exploration scheme)
METHODS = {
    "q": (None, "uniform"),
    "sr": ("sr", "uniform"),
    "sr-nu": ("sr", "nu"),
    "sr-ae": ("sr", "ae"),
    "eigen": ("eigen", "uniform"),
    "eigen-nu": ("eigen", "nu"),
}
LABELS = {"q": "Q-learning", "sr": "SR-options", "sr-nu": "SR-NU", "sr-ae": "SR-AE", "eigen": "Eigen-options",
          "eigen-nu": "Eigen-NU"}


@dataclasses.dataclass
class EvaluateConfig:
    """The protocol. None means the paper's value for the named grid (paper.py): steps, k, e.

    eval_horizon: primitive steps of a greedy evaluation episode (None: twice the grid's diameter).
    checkpoint_every: evaluations between checkpoints (0: only when interrupted)."""

    env: str = "grid-1"
    methods: tuple = tuple(METHODS)
    pairs: int = 500
    seeds: int = 5
    steps: int | None = None
    evals: int = 100
    k: int | None = None
    e: float | None = None
    eval_horizon: int | None = None
    seed: int = 0
    checkpoint_every: int = 25
    smdp: SMDPConfig = dataclasses.field(default_factory=SMDPConfig)
    sr: SRConfig = dataclasses.field(default_factory=SRConfig)
    kmeans: KMeansConfig = dataclasses.field(default_factory=KMeansConfig)
    options: OptionConfig = dataclasses.field(default_factory=OptionConfig)

    def resolved(self, world: gridworld.GridWorld) -> "EvaluateConfig":
        proto = protocol(self.env)
        c = dataclasses.replace(self)
        c.steps = self.steps or proto.steps
        c.k = self.k or proto.k
        c.e = self.e if self.e is not None else proto.e
        c.eval_horizon = self.eval_horizon or 2 * int(world.distances().max())
        c.methods = tuple(self.methods)
        return c

    def validate(self):
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise ValueError(f"unknown method(s) {bad}; choose from {','.join(METHODS)}")
        for name in ("pairs", "seeds", "evals"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name} must be >= 1, got {getattr(self, name)}")
        if self.steps is not None and self.steps < self.evals:
            raise ValueError(f"--steps ({self.steps}) must be at least --evals ({self.evals})")
        self.smdp.validate()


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


def option_sets(found: Discovery) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack per-seed SR-option and Eigen-option sets: set = 2 * seed + (0 SR, 1 eigen)."""
    nworld, k = found.options.policy.shape[:2]
    eig = found.eigen_options
    policy = np.stack([found.options.policy, eig.policy], axis=1).reshape(2 * nworld, k, -1)
    beta = np.stack([found.options.beta, eig.beta], axis=1).reshape(2 * nworld, k, -1)
    sizes = found.subgoals.sizes.astype(np.float64)
    ratio = sizes / sizes.mean(axis=1, keepdims=True)
    size_ratio = np.stack([ratio, np.ones_like(ratio)], axis=1).reshape(2 * nworld, k)
    return policy, beta, size_ratio


def build_spec(methods, starts, goals, k: int, e: float) -> LearnerSpec:
    """Learners ordered (method, seed, pair)."""
    seeds, pairs = starts.shape
    cols = {f: [] for f in ("start", "goal", "optset", "nopt", "scheme", "ratio")}
    for m in methods:
        kind, scheme = METHODS[m]
        for s in range(seeds):
            cols["start"].append(starts[s])
            cols["goal"].append(goals[s])
            cols["optset"].append(np.full(pairs, 2 * s + (1 if kind == "eigen" else 0)))
            cols["nopt"].append(np.full(pairs, 0 if kind is None else k))
            cols["scheme"].append(np.full(pairs, SCHEMES[scheme]))
            cols["ratio"].append(np.full(pairs, 1.0 if scheme == "uniform" else e))
    cat = {f: np.concatenate(v) for f, v in cols.items()}
    return LearnerSpec(cat["start"].astype(np.int32), cat["goal"].astype(np.int32), cat["optset"].astype(np.int32),
                       cat["nopt"].astype(np.int32), cat["scheme"].astype(np.int32), cat["ratio"].astype(np.float32))


def exploration_visits(world, found: Discovery, ratios, steps: int, walkers: int, horizon: int, seed: int, device):
    """Figure 4b: state visits of pure exploration (epsilon = 1, no learning) with SR-options of
    seed 0, picking options : actions = 1 : e for each e in ``ratios``; (len(ratios), nstate)."""
    policy, beta, size_ratio = option_sets(found)
    k = found.options.nopt
    rng = np.random.default_rng(seed)
    start = rng.integers(0, world.nstate, walkers).astype(np.int32)
    n = len(ratios)
    spec = LearnerSpec(np.tile(start, n), np.full(n * walkers, -1, np.int32), np.zeros(n * walkers, np.int32),
                       np.full(n * walkers, k, np.int32), np.full(n * walkers, SCHEMES["nu"], np.int32),
                       np.repeat(np.asarray(ratios, np.float32), walkers))
    cfg = SMDPConfig(lr=1e-9, eps_start=1.0, eps_end=1.0, train_horizon=horizon)
    learners = SMDPLearners(world, spec, policy[:1], beta[:1], size_ratio[:1], cfg, steps, seed, device)
    learners.train(steps)
    visits = learners.arrays["visits"].numpy().reshape(n, walkers, world.nstate).sum(axis=1)
    return visits


def visitation_metrics(world, visits: np.ndarray, subgoals: np.ndarray) -> dict:
    """Share of visits at the sub-goals or next to them, and the normalised entropy of visits."""
    near = np.zeros(world.nstate, dtype=bool)
    for g in subgoals:
        near[g] = True
        near[world.next_state[g]] = True
    p = visits / np.maximum(visits.sum(axis=-1, keepdims=True), 1)
    entropy = -(np.where(p > 0, p * np.log(np.where(p > 0, p, 1)), 0)).sum(-1) / np.log(world.nstate)
    return {"near_subgoal_share": (p[:, near].sum(-1)).tolist(), "entropy": entropy.tolist()}


def summarise(curves: np.ndarray, methods) -> dict:
    """curves (methods, seeds, evals) of mean returns -> per method AUC (mean over evaluations),
    first and last return: mean and standard error over seeds."""
    out = {}
    nseed = curves.shape[1]

    def ms(x):
        return {"mean": float(x.mean()), "se": float(x.std(ddof=1) / np.sqrt(nseed)) if nseed > 1 else 0.0,
                "per_seed": x.tolist()}

    for i, m in enumerate(methods):
        out[m] = {"label": LABELS[m], "auc": ms(curves[i].mean(axis=1)), "first": ms(curves[i, :, 0]),
                  "last": ms(curves[i, :, -1])}
    return out


class Evaluation:
    """One evaluate run: discovery, learners, the training/evaluation loop, checkpoints, outputs."""

    def __init__(self, cfg: EvaluateConfig, out: Path, device, record: bool = True, progress: bool | None = None):
        self.world = gridworld.load(cfg.env)
        self.cfg = cfg.resolved(self.world)
        self.cfg.validate()
        self.out = Path(out)
        self.device = _device.get(device)
        self.record = record
        self.progress = progress
        self.seconds = {}

    @property
    def checkpoint_path(self) -> Path:
        return self.out / "checkpoint.npz"

    def setup(self):
        c, world = self.cfg, self.world
        t = time.perf_counter()
        self.found = discover(world, c.k, c.sr, c.kmeans, c.options, nworld=c.seeds, seed=c.seed,
                              device=self.device, eigen_options=True, progress=False)
        self.seconds["discovery"] = time.perf_counter() - t
        self.starts, self.goals = sample_pairs(world, c.pairs, c.seeds, c.seed)
        policy, beta, size_ratio = option_sets(self.found)
        self.spec = build_spec(c.methods, self.starts, self.goals, c.k, c.e)
        self.learners = SMDPLearners(world, self.spec, policy, beta, size_ratio, c.smdp, c.steps, c.seed, self.device)
        self.curves = np.full((len(c.methods), c.seeds, c.evals), np.nan)
        self.evals_done = 0

    def boundaries(self) -> np.ndarray:
        """Primitive step at which evaluation i runs (after training up to it): evenly spaced."""
        c = self.cfg
        return np.round(np.arange(1, c.evals + 1) * c.steps / c.evals).astype(np.int64)

    def save_checkpoint(self):
        d = self.learners.state_dict()
        d["curves"] = self.curves
        d["evals_done"] = np.array(self.evals_done)
        tmp = self.out / "checkpoint.tmp.npz"
        np.savez(tmp, **d)
        tmp.replace(self.checkpoint_path)

    def load_checkpoint(self):
        d = dict(np.load(self.checkpoint_path))
        self.learners.load_state_dict(d)
        if d["curves"].shape != self.curves.shape:
            raise ValueError("the checkpoint does not match this configuration; run without --resume and --force")
        self.curves = d["curves"]
        self.evals_done = int(d["evals_done"])

    def run(self, resume: bool = False):
        c = self.cfg
        self.setup()
        if resume and self.checkpoint_path.exists():
            self.load_checkpoint()
            print(f"resuming {self.out} after evaluation {self.evals_done}/{c.evals}")
        recording = self._recording()
        nl = len(self.spec)
        bounds = self.boundaries()
        t0 = time.perf_counter()
        steps_at_start = int(self.learners.step.numpy()[0])
        from warp_sro._launch import Progress

        bar = Progress(c.evals, f"{c.env} evaluate", None if self.progress is None else self.progress)
        try:
            for i in range(self.evals_done, c.evals):
                done = int(self.learners.step.numpy()[0])
                self.learners.train(int(bounds[i]) - done)
                ret, _ = self.learners.evaluate(c.eval_horizon)
                self.curves[:, :, i] = ret.reshape(len(c.methods), c.seeds, c.pairs).mean(axis=2)
                self.evals_done = i + 1
                bar.update(i + 1)
                if recording is not None:
                    recording.time(int(bounds[i]), "train_step")
                    for j, m in enumerate(c.methods):
                        recording.scalar(f"{rec.EVAL_RETURN}/{m}", float(self.curves[j, :, i].mean()))
                if c.checkpoint_every and (i + 1) % c.checkpoint_every == 0 and i + 1 < c.evals:
                    self.save_checkpoint()
                    self.write_curves()
        except KeyboardInterrupt:
            self.save_checkpoint()
            self.write_curves()
            if recording is not None:
                recording.close()
            print(f"\ninterrupted after evaluation {self.evals_done}/{c.evals}; "
                  f"continue with: warp-sro evaluate --resume {self.out}")
            raise
        bar.close()
        self.seconds["training"] = time.perf_counter() - t0
        trained = int(self.learners.step.numpy()[0]) - steps_at_start
        self.learner_steps_per_s = nl * trained / max(self.seconds["training"], 1e-9)
        self.write_curves()
        self.finish(recording)
        if self.checkpoint_path.exists():
            self.checkpoint_path.unlink()
        return self.summary

    def _recording(self):
        if not self.record:
            return None
        return rec.Recording(self.out / "run.rrd", "warp_sro_evaluate", views=[
            ("series", rec.EVAL_RETURN, "return (mean over pairs and seeds)"),
            ("2d", rec.VISITATION, "exploration visits"),
        ])

    def write_curves(self):
        c = self.cfg
        bounds = self.boundaries()
        tmp = self.out / "curves.csv.tmp"
        with tmp.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["method", "seed", "eval", "step", "return"])
            for j, m in enumerate(c.methods):
                for s in range(c.seeds):
                    for i in range(self.evals_done):
                        w.writerow([m, s, i, int(bounds[i]), f"{self.curves[j, s, i]:.6f}"])
        tmp.replace(self.out / "curves.csv")

    def finish(self, recording):
        c, world = self.cfg, self.world
        t = time.perf_counter()
        e_vis = [1.0, c.e, 500.0]
        visits = exploration_visits(world, self.found, e_vis, steps=2000, walkers=256, horizon=100,
                                    seed=c.seed, device=self.device)
        self.seconds["visitation"] = time.perf_counter() - t
        subgoals = self.found.subgoals.states[0]
        vis = visitation_metrics(world, visits, subgoals)
        vis["ratios"] = e_vis
        figures.visitation(world, visits, subgoals, [f"options : actions = 1 : {r:g}" for r in e_vis],
                           self.out / "visitation.png")
        bounds = self.boundaries()
        labels = [LABELS[m] for m in c.methods]
        mean = self.curves.mean(axis=1)
        se = self.curves.std(axis=1, ddof=1) / np.sqrt(c.seeds) if c.seeds > 1 else np.zeros_like(mean)
        figures.curve(bounds, {lab: mean[j] for j, lab in enumerate(labels)}, self.out / "curves.png",
                      "training steps", "return (greedy, mean over pairs)",
                      f"{c.env}: {c.pairs} pairs x {c.seeds} seeds (band: +-1 s.e. over seeds)",
                      bands={lab: (mean[j] - se[j], mean[j] + se[j]) for j, lab in enumerate(labels)})
        methods = summarise(self.curves, c.methods)
        dec = self.learners.arrays["decisions"].numpy().reshape(len(c.methods), -1).sum(axis=1)
        picks = self.learners.arrays["option_picks"].numpy().reshape(len(c.methods), -1).sum(axis=1)
        for j, m in enumerate(c.methods):
            methods[m]["option_share_of_decisions"] = float(picks[j] / max(dec[j], 1))
        self.summary = {
            "env": c.env, "methods": methods, "visitation": vis,
            "learners": len(self.spec), "learner_steps_per_s": self.learner_steps_per_s,
            "seconds": self.seconds, "device": str(self.device), "eval_horizon": c.eval_horizon, "steps": c.steps,
            "sr_error": self.found.sr_error.tolist(),
            "subgoals": [world.cells[g].tolist() for g in self.found.subgoals.states],
            "eigen_subgoals": [world.cells[g].tolist() for g in eigen_subgoals(self.found.eigen_options)],
        }
        runio.write_json(self.out / "summary.json", self.summary)
        if recording is not None:
            for i, r in enumerate(e_vis):
                recording.heatmap(f"{rec.VISITATION}/ratio_{r:g}", world.to_grid(np.log1p(visits[i])), static=True)
            recording.close()


# ---------------------------------------------------------------- command line


def add_protocol_arguments(p, with_env: bool = True):
    d = EvaluateConfig()
    s = SMDPConfig()
    if with_env:
        p.add_argument("--env", default=d.env, help="grid-1..grid-4, open-N, or a map file")
        p.add_argument("--steps", type=int, default=None, help="training steps per pair (default: the paper's)")
        p.add_argument("--k", type=int, default=None, help="options per method (default: the paper's)")
        p.add_argument("--e", type=float, default=None, help="NU/AE ratio e (default: the paper's)")
        p.add_argument("--eval-horizon", type=int, default=None, help="greedy evaluation steps (default: 2 x diameter)")
    p.add_argument("--methods", default=",".join(d.methods), help="comma-separated methods")
    p.add_argument("--pairs", type=int, default=d.pairs, help="random (start, goal) pairs per seed")
    p.add_argument("--seeds", type=int, default=d.seeds, help="seeds (option sets, pairs)")
    p.add_argument("--evals", type=int, default=d.evals, help="evaluations, evenly along training")
    p.add_argument("--lr", type=float, default=s.lr, help="SMDP Q-learning rate")
    p.add_argument("--gamma", type=float, default=s.gamma, help="task discount")
    p.add_argument("--eps-start", type=float, default=s.eps_start, help="epsilon at the start (linear)")
    p.add_argument("--eps-end", type=float, default=s.eps_end, help="epsilon at the end of training")
    p.add_argument("--train-horizon", type=int, default=s.train_horizon, help="steps before a training episode restarts")
    p.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every, help="evaluations between checkpoints")
    add_sr_arguments(p)
    add_option_arguments(p)


def config_from(args, env=None) -> EvaluateConfig:
    sr, km, opt = configs_from(args)
    smdp = SMDPConfig(lr=args.lr, gamma=args.gamma, eps_start=args.eps_start, eps_end=args.eps_end,
                      train_horizon=args.train_horizon)
    return EvaluateConfig(
        env=env or args.env, methods=tuple(m.strip() for m in args.methods.split(",") if m.strip()),
        pairs=args.pairs, seeds=args.seeds, steps=getattr(args, "steps", None), evals=args.evals,
        k=getattr(args, "k", None), e=getattr(args, "e", None), eval_horizon=getattr(args, "eval_horizon", None),
        seed=args.seed, checkpoint_every=args.checkpoint_every, smdp=smdp, sr=sr, kmeans=km, options=opt)


def add_arguments(p):
    from warp_sro.cli import add_common

    add_protocol_arguments(p)
    p.add_argument("--resume", default=None, metavar="DIR", help="continue an interrupted run in DIR")
    add_common(p, "runs/evaluate")


def run(args):
    if args.resume:
        out = Path(args.resume)
        if not (out / "config.json").exists():
            raise FileNotFoundError(f"--resume {out}: no config.json there; start a new run with --out")
        saved = json.loads((out / "config.json").read_text())
        if (out / "summary.json").exists() and not (out / "checkpoint.npz").exists():
            print(f"{out} is already complete (summary.json); nothing to resume")
            return
        cfg = config_from_json(saved["config"])
        device = saved["device"] if args.device == "cpu" and saved["device"] != "cpu" else args.device
    else:
        cfg = config_from(args)
        out = runio.prepare(args.out, args.force)
        device = args.device
    ev = Evaluation(cfg, out, device, record=args.rrd, progress=False if args.quiet else None)
    if not args.resume:
        for stale in ("checkpoint.npz", "summary.json", "curves.csv"):
            (out / stale).unlink(missing_ok=True)
        runio.write_json(out / "config.json", {"command": "evaluate", "command_line": runio.command_line(),
                                               "device": str(ev.device), "config": ev.cfg, "versions": versions()})
    summary = ev.run(resume=bool(args.resume))
    print_summary(summary, ev)


def config_from_json(d: dict) -> EvaluateConfig:
    return EvaluateConfig(
        **{k: v for k, v in d.items() if k not in ("smdp", "sr", "kmeans", "options", "methods")},
        methods=tuple(d["methods"]), smdp=SMDPConfig(**d["smdp"]), sr=SRConfig(**d["sr"]),
        kmeans=KMeansConfig(**d["kmeans"]), options=OptionConfig(**d["options"]))


def print_summary(summary: dict, ev: Evaluation):
    c = ev.cfg
    print(f"{c.env}: {len(c.methods)} methods x {c.seeds} seeds x {c.pairs} pairs = {summary['learners']} learners, "
          f"{c.steps:,} steps, {c.evals} evaluations (horizon {c.eval_horizon}), device {ev.device}")
    print(f"{'method':<14} {'AUC':>14} {'first':>14} {'last':>14}")
    for m, r in summary["methods"].items():
        print(f"{r['label']:<14} {r['auc']['mean']:>8.3f}+-{r['auc']['se']:<5.3f} {r['first']['mean']:>8.3f}+-"
              f"{r['first']['se']:<5.3f} {r['last']['mean']:>8.3f}+-{r['last']['se']:<5.3f}")
    s = summary["seconds"]
    print(f"time: discovery {s['discovery']:.1f} s, training+evaluation {s['training']:.1f} s "
          f"({summary['learner_steps_per_s']:.3g} learner-steps/s), visitation {s['visitation']:.1f} s")
    print(f"wrote {ev.out}/")
