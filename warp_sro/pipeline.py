"""The tabular Successor Options pipeline (paper Section 3.1) and the ``warp-sro subgoals`` job:
SR by TD -> k-means++ on SR rows -> sub-goals -> options by Q-learning (+ Eigen-options beside)."""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from pathlib import Path

import numpy as np

from warp_sro import device as _device
from warp_sro import eigen, figures, gridworld, runio
from warp_sro import recording as rec
from warp_sro.kmeans import KMeansConfig, Subgoals, check_k, find_subgoals
from warp_sro.options import OptionConfig, Options, learn_options, subgoal_potential, termination_report
from warp_sro.paper import protocol
from warp_sro.sr import SRConfig, exact_sr, learn_sr, sr_error


@dataclasses.dataclass
class Discovery:
    """What the pipeline found, per world (seed).

    sr: (nworld, nstate, nstate) float32; sr_error: (nworld,) relative error to the exact SR;
    subgoals: k-means result; options: SR-options; eigen_options: Eigen-options (or None);
    seconds: wall time of each stage."""

    sr: np.ndarray
    sr_error: np.ndarray
    subgoals: Subgoals
    options: Options
    eigen_options: Options | None
    seconds: dict


def discover(
    world: gridworld.GridWorld,
    k: int,
    sr_config: SRConfig | None = None,
    kmeans_config: KMeansConfig | None = None,
    option_config: OptionConfig | None = None,
    nworld: int = 1,
    seed: int = 0,
    device=None,
    eigen_options: bool = True,
    recording: rec.Recording | None = None,
    sr_state: int = 0,
    progress: bool | None = None,
) -> Discovery:
    """Run the pipeline for ``nworld`` independent worlds (seeds) at once."""
    sr_config = sr_config or SRConfig()
    option_config = option_config or OptionConfig()
    dev = _device.get(device)
    check_k(k, world.nstate)
    exact = exact_sr(world, sr_config.gamma)
    seconds = {}

    def log_sr(step, sr):
        psi = sr.numpy()
        recording.time(step, "sr_step")
        recording.scalar(rec.SR_ERROR, float(sr_error(psi[0], exact)))
        recording.heatmap(rec.SR_HEATMAP, world.to_grid(psi[0, sr_state]))

    t = time.perf_counter()
    log_every = max(sr_config.steps // 50, 1) if recording is not None else 0
    sr = learn_sr(world, sr_config, nworld, seed, dev, log_every=log_every,
                  on_log=log_sr if recording is not None else None, progress=progress).numpy()
    seconds["sr"] = time.perf_counter() - t
    err = sr_error(sr, exact)

    t = time.perf_counter()
    subgoals = find_subgoals(sr, k, kmeans_config, seed)
    seconds["kmeans"] = time.perf_counter() - t

    potentials = [subgoal_potential(sr, subgoals.states)]
    if eigen_options:
        potentials.append(np.broadcast_to(eigen.eigen_potentials(world, k), (nworld, k, world.nstate)))
    potential = np.concatenate(potentials, axis=1)

    def log_opt(step, learner):
        q = learner.q.numpy()
        recording.time(step, "option_step")
        v = q.max(axis=-1).mean(axis=-1)[0]  # mean V per option
        for o in range(k):
            recording.scalar(f"{rec.OPTION_RETURN}/sr_{o}", float(v[o]))
        for o in range(k, potential.shape[1]):
            recording.scalar(f"{rec.OPTION_RETURN}/eigen_{o - k}", float(v[o]))

    t = time.perf_counter()
    nsteps = -(-option_config.steps_for(world.nstate) // option_config.walkers)
    opts = learn_options(world, potential, option_config, seed, dev, progress=progress,
                         on_log=log_opt if recording is not None else None,
                         log_every=max(nsteps // 50, 1) if recording is not None else 0)
    seconds["options"] = time.perf_counter() - t
    sr_opts = _slice(opts, 0, k)
    eig_opts = _slice(opts, k, potential.shape[1]) if eigen_options else None
    return Discovery(sr, err, subgoals, sr_opts, eig_opts, seconds)


def _slice(o: Options, a: int, b: int) -> Options:
    return Options(o.q[:, a:b], o.policy[:, a:b], o.beta[:, a:b], o.potential[:, a:b])


def eigen_subgoals(options: Options) -> np.ndarray:
    """Where each eigen-option heads: the state maximising its potential, (nworld, nopt)."""
    return options.potential.argmax(axis=-1).astype(np.int32)


def central_state(world: gridworld.GridWorld) -> int:
    """The free cell nearest the middle of the map (the default state of the SR figure)."""
    mid = (np.array(world.shape) - 1) / 2.0
    return int(np.argmin(((world.cells - mid) ** 2).sum(axis=1)))


# ---------------------------------------------------------------- command line


def add_sr_arguments(p):
    d = SRConfig()
    p.add_argument("--sr-gamma", type=float, default=d.gamma, help="SR discount")
    p.add_argument("--sr-alpha", type=float, default=d.alpha, help="SR TD learning rate at the start")
    p.add_argument("--sr-alpha-final", type=float, default=d.alpha_final, help="SR learning rate at the end (linear)")
    p.add_argument("--sr-updates", type=int, default=d.updates, help="SR TD updates per world")
    p.add_argument("--sr-walkers", type=int, default=d.walkers, help="random walkers per world")


def add_option_arguments(p):
    d = OptionConfig()
    p.add_argument("--option-lr", type=float, default=d.lr, help="option Q-learning rate")
    p.add_argument("--option-gamma", type=float, default=d.gamma, help="option discount")
    p.add_argument("--option-steps", type=int, default=None, help="Q-learning transitions per option (default 2000 x states)")
    p.add_argument("--option-walkers", type=int, default=d.walkers, help="epsilon-greedy walkers per option")
    p.add_argument("--kmeans-restarts", type=int, default=KMeansConfig().restarts, help="k-means++ restarts")


def configs_from(args):
    sr = SRConfig(args.sr_gamma, args.sr_alpha, args.sr_alpha_final, args.sr_updates, args.sr_walkers)
    opt = OptionConfig(lr=args.option_lr, gamma=args.option_gamma, steps=args.option_steps, walkers=args.option_walkers)
    km = KMeansConfig(restarts=args.kmeans_restarts)
    return sr, km, opt


def add_arguments(p):
    from warp_sro.cli import add_common

    p.add_argument("--env", default="grid-3", help="grid-1..grid-4, open-N, or a map file")
    p.add_argument("--k", type=int, default=None, help="number of sub-goals/options (default: the paper's per grid)")
    p.add_argument("--sr-state", default=None, help="ROW,COL of the state whose SR is drawn (default: central cell)")
    p.add_argument("--no-eigen", dest="eigen", action="store_false", help="skip the Eigen-options panel")
    add_sr_arguments(p)
    add_option_arguments(p)
    add_common(p, "runs/subgoals")


def versions() -> dict:
    import warp as wp

    return {"warp_sro": __import__("warp_sro").__version__, "warp": wp.__version__, "numpy": np.__version__,
            "python": platform.python_version()}


def run(args):
    world = gridworld.load(args.env)
    k = args.k if args.k is not None else protocol(args.env).k
    sr_cfg, km_cfg, opt_cfg = configs_from(args)
    sr_cfg.validate()
    opt_cfg.validate()
    km_cfg.validate()
    dev = _device.get(args.device)
    if args.sr_state:
        try:
            r, c = (int(v) for v in args.sr_state.split(","))
        except ValueError:
            raise ValueError(f"--sr-state {args.sr_state!r}: write ROW,COL, e.g. 5,7") from None
        sr_state = world.state_of(r, c)
    else:
        sr_state = central_state(world)
    out = runio.prepare(args.out, args.force)
    config = {
        "command": "subgoals", "command_line": runio.command_line(), "env": args.env, "k": k, "device": str(dev),
        "seed": args.seed, "sr_state": world.cells[sr_state].tolist(), "eigen": args.eigen,
        "sr": sr_cfg, "kmeans": km_cfg, "options": opt_cfg, "versions": versions(),
    }
    runio.write_json(out / "config.json", config)
    recording = None
    if args.rrd:
        recording = rec.Recording(out / "run.rrd", "warp_sro_subgoals", views=[
            ("2d", rec.MAP, "sub-goals and clusters"), ("2d", rec.SR_HEATMAP, "SR of one state"),
            ("series", rec.SR_ERROR, "SR error"), ("series", rec.OPTION_RETURN, "option values"),
        ])
        recording.image(rec.MAP, rec.label_rgb(world, np.full(world.nstate, -1)), static=True)
    t0 = time.perf_counter()
    found = discover(world, k, sr_cfg, km_cfg, opt_cfg, 1, args.seed, dev, args.eigen, recording, sr_state,
                     progress=False if args.quiet else None)
    total = time.perf_counter() - t0
    write_outputs(out, world, found, sr_state, recording)
    report = termination_report(world, found.options)
    summary = json.loads((out / "subgoals.json").read_text())
    summary["seconds"] = {**found.seconds, "total": total}
    summary["options_terminate_from_every_state"] = bool(report["terminates"].all())
    runio.write_json(out / "subgoals.json", summary)
    print(f"{world.name}: {world.nstate} states, k = {k}, device {dev}")
    print(f"SR relative error {found.sr_error[0]:.4f} after {sr_cfg.updates:,} TD updates")
    print("sub-goals [row, col]:", summary["subgoals"])
    print("cluster sizes:", summary["cluster_sizes"])
    print(f"options terminate from every state: {summary['options_terminate_from_every_state']}")
    print(f"time: SR {found.seconds['sr']:.1f} s, k-means {found.seconds['kmeans']:.1f} s, "
          f"options {found.seconds['options']:.1f} s, total {total:.1f} s")
    print(f"wrote {out}/")


def write_outputs(out: Path, world, found: Discovery, sr_state: int, recording=None, w: int = 0):
    sg = found.subgoals
    cells = world.cells[sg.states[w]]
    summary = {
        "env": world.name,
        "subgoals": cells.tolist(),
        "subgoal_states": sg.states[w].tolist(),
        "labels": sg.labels[w].tolist(),
        "cluster_sizes": sg.sizes[w].tolist(),
        "inertia": float(sg.inertia[w]),
        "sr_error": float(found.sr_error[w]),
    }
    panels = [("SR-options (clusters, sub-goals)", sg.labels[w], sg.states[w])]
    if found.eigen_options is not None:
        eg = eigen_subgoals(found.eigen_options)[w]
        summary["eigen_subgoals"] = world.cells[eg].tolist()
        panels.append(("Eigen-options (sub-goals)", None, eg))
    runio.write_json(out / "subgoals.json", summary)
    runio.save_npy(out / "sr.npy", found.sr[w])
    arrays = dict(q=found.options.q[w], policy=found.options.policy[w], beta=found.options.beta[w],
                  potential=found.options.potential[w], subgoal_states=sg.states[w], cells=world.cells)
    if found.eigen_options is not None:
        arrays.update(eigen_q=found.eigen_options.q[w], eigen_policy=found.eigen_options.policy[w],
                      eigen_beta=found.eigen_options.beta[w], eigen_potential=found.eigen_options.potential[w])
    runio.save_npz(out / "options.npz", **arrays)
    figures.sr_of_state(world, found.sr[w, sr_state], sr_state, out / "sr_state.png")
    figures.subgoal_panels(world, panels, out / "subgoals.png", suptitle=f"{world.name}: k = {len(cells)}")
    if recording is not None:
        recording.image(rec.CLUSTERS, rec.label_rgb(world, sg.labels[w]), static=True)
        recording.points2d(rec.SUBGOALS, rec.cell_xy(cells), colors=rec.colour(np.arange(len(cells))), radii=0.45,
                           labels=[f"g{i}" for i in range(len(cells))], static=True)
        recording.close()
