"""Benchmark of the tabular kernels against NumPy implementations of the same work, timed in the
same run, on every available device (or those given with --devices).

Measures: grid env-steps/s (uniform random walkers), SR TD updates/s and the bytes they move,
k-means assignment throughput, option Q-learning updates/s; sweeps the walker count and the state
count (open grids up to 100 x 100). Prints a table last and writes JSON (--out DIR/bench.json,
or $OUT/bench.json when OUT is set).

    python tools/bench.py                 # every device, default sizes
    python tools/bench.py --quick         # smaller sizes (CPU smoke run)
    python tools/bench.py --devices cuda --protocol full --protocol-only   # the protocol alone
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warp_sro.base import device as _device  # noqa: E402
from warp_sro.tabular import eigen, gridworld, kmeans, options, sr  # noqa: E402
from warp_sro.tabular.paper import protocol  # noqa: E402

BYTES_PER_TD_ELEMENT = 12  # read psi[s', j], read psi[s, j], write psi[s, j] (float32)


def timeit(fn, device, min_time=0.5, max_reps=10_000):
    """Median-free simple timing: repeat fn until min_time has passed; returns seconds per call."""
    fn()
    wp.synchronize_device(device)
    reps, t0 = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        if reps >= max_reps or (reps % 1 == 0 and time.perf_counter() - t0 > min_time):
            wp.synchronize_device(device)
            el = time.perf_counter() - t0
            if el > min_time or reps >= max_reps:
                return el / reps


def timeit_np(fn, min_time=0.5):
    fn()
    reps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_time:
        fn()
        reps += 1
    return (time.perf_counter() - t0) / reps


# ------------------------------------------------------------------ the work, twice


def bench_walk(world, dev, nwalker, nstep):
    walkers = gridworld.RandomWalkers(world, 1, nwalker, seed=0, device=dev)
    t = timeit(lambda: walkers.advance(nstep), dev)
    return nwalker * nstep / t


def numpy_walk(world, nwalker, nstep):
    rng = np.random.default_rng(0)
    s = rng.integers(0, world.nstate, nwalker)
    table = world.next_state

    def run():
        nonlocal s
        for _ in range(nstep):
            s = table[s, rng.integers(0, 5, nwalker)]

    return nwalker * nstep / timeit_np(run)


def bench_sr(world, dev, nworld, nwalker, nstep):
    cfg = sr.SRConfig(updates=nwalker * 10**6, walkers=nwalker)
    learner = sr.SRLearner(world, cfg, nworld=nworld, seed=0, device=dev)
    t = timeit(lambda: learner.run(nstep, progress=False), dev)
    updates = nworld * nwalker * nstep / t
    return updates, updates * world.nstate * BYTES_PER_TD_ELEMENT / 1e9


def numpy_sr(world, nwalker, nstep, gamma=0.95, alpha=0.1):
    rng = np.random.default_rng(0)
    n = world.nstate
    psi = np.zeros((n, n), np.float32)
    eye = np.eye(n, dtype=np.float32)
    s = rng.integers(0, n, nwalker)
    table = world.next_state

    def run():
        nonlocal s
        for _ in range(nstep):
            s2 = table[s, rng.integers(0, 5, nwalker)]
            delta = alpha * (eye[s] + gamma * psi[s2] - psi[s])  # Eq. 1 for every walker
            np.add.at(psi, s, delta)
            s = s2

    updates = nwalker * nstep / timeit_np(run)
    return updates, updates * n * BYTES_PER_TD_ELEMENT / 1e9


def bench_kmeans_assign(x_np, k, nrestart, dev):
    nworld, n, d = x_np.shape
    x = wp.array(x_np, dtype=float, device=dev)
    rng = np.random.default_rng(0)
    centres = wp.array(x_np[:, rng.integers(0, n, k)].repeat(nrestart, axis=0), dtype=float, device=dev)
    labels = wp.zeros((nworld * nrestart, n), dtype=wp.int32, device=dev)
    dist = wp.zeros((nworld * nrestart, n), dtype=float, device=dev)
    centres_t = wp.zeros((nworld * nrestart, d, k), dtype=float, device=dev)

    def run():  # the assignment step of kmeans.lloyd_step (transpose + K-specialised kernel)
        kmeans.assign(x, centres, centres_t, labels, dist, nrestart)

    t = timeit(run, dev)
    return nworld * nrestart * n / t  # point assignments per second (each k distances of length d)


def numpy_kmeans_assign(x_np, k, nrestart, blas: bool):
    """blas=False: the kernel's algorithm (sum of squared differences, broadcast);
    blas=True: ||x - c||^2 = |x|^2 - 2 x.c + |c|^2 with a matrix product, as NumPy k-means codes do."""
    nworld, n, d = x_np.shape
    rng = np.random.default_rng(0)
    centres = x_np[:, rng.integers(0, n, k)].repeat(nrestart, axis=0)
    xs = np.repeat(x_np, nrestart, axis=0)

    def run_blas():
        d2 = (xs**2).sum(-1)[:, :, None] - 2 * np.matmul(xs, centres.transpose(0, 2, 1)) + (centres**2).sum(-1)[:, None]
        return d2.argmin(-1)

    def run_direct():
        return np.stack([((xs[b][:, None, :] - centres[b][None]) ** 2).sum(-1).argmin(-1) for b in range(len(xs))])

    return nworld * nrestart * n / timeit_np(run_blas if blas else run_direct)


def bench_options(world, dev, nopt, nwalker, nstep):
    rng = np.random.default_rng(0)
    pot = rng.random((1, nopt, world.nstate)).astype(np.float32)
    learner = options.OptionLearner(world, pot, options.OptionConfig(walkers=nwalker, steps=10**9), device=dev)
    t = timeit(lambda: learner.run(nstep, progress=False), dev)
    return nopt * nwalker * nstep / t


def numpy_options(world, nopt, nwalker, nstep, lr=0.1, gamma=0.9999):
    rng = np.random.default_rng(0)
    n = world.nstate
    pot = rng.random((nopt, n)).astype(np.float32)
    q = np.zeros((nopt, n, 5), np.float32)
    o = np.repeat(np.arange(nopt), nwalker)
    s = rng.integers(0, n, nopt * nwalker)
    table = world.next_state

    def run():
        nonlocal s
        for _ in range(nstep):
            explore = rng.random(s.shape) < 0.5
            a = np.where(explore, rng.integers(0, 5, s.shape), q[o, s].argmax(-1))
            s2 = table[s, a]
            r = pot[o, s2] - pot[o, s]  # Eq. 3
            q[o, s, a] += lr * (r + gamma * q[o, s2].max(-1) - q[o, s, a])
            s = s2

    return nopt * nwalker * nstep / timeit_np(run)


def bench_options_per_map(dev) -> list[dict]:
    """Option learning at the default settings on each paper grid: the SR-options' and
    Eigen-options' potentials of 5 seeds (2k options per seed, from the exact SR and the
    Laplacian), learnt by Q-learning on ``dev``, beside value iteration on the same potentials
    (NumPy, the baseline) timed in the same run; and how many learnt options equal the exact ones."""
    rows = []
    for g in ("grid-1", "grid-2", "grid-3", "grid-4"):
        w = gridworld.load(g)
        k = protocol(g).k
        rng = np.random.default_rng(0)
        psi = sr.exact_sr(w, 0.95)
        goals = np.stack([rng.choice(w.nstate, k, replace=False) for _ in range(5)])
        eig = eigen.eigen_potentials(w, k)
        pot = np.concatenate([psi[goals], np.broadcast_to(eig, (5, k, w.nstate))], axis=1).astype(np.float32)
        cfg = options.OptionConfig()
        options.learn_options(w, pot[:1, :1], options.OptionConfig(steps=1000), device=dev, progress=False)  # compile
        t = time.perf_counter()
        learnt = options.learn_options(w, pot, cfg, device=dev, progress=False)
        t_learn = time.perf_counter() - t
        t = time.perf_counter()
        exact = options.exact_options(w, pot, cfg.gamma)
        t_exact = time.perf_counter() - t
        q = options.option_quality(w, learnt, exact)
        rows.append({"device": str(dev), "grid": g, "options": int(pot.shape[0] * pot.shape[1]),
                     "transitions_per_option": cfg.steps_for(w.nstate), "learn_s": t_learn, "value_iteration_s": t_exact,
                     "converged": int(np.sum(q["converged"])), "of": int(np.size(q["converged"]))})
    return rows


def memcpy_gbs(dev, nbytes=1 << 28):
    """Device-to-device copy bandwidth (read + write), the empirical memory-bandwidth ceiling."""
    a = wp.zeros(nbytes // 4, dtype=float, device=dev)
    b = wp.zeros_like(a)
    t = timeit(lambda: wp.copy(b, a), dev, min_time=0.3)
    return 2 * nbytes / t / 1e9


def one_cycle(n: int, rng) -> np.ndarray:
    """nxt of a single random cycle through n slots (Sattolo's shape: every chain walks all n, so
    no chain settles into a short cycle that a cache holds)."""
    order = rng.permutation(n).astype(np.int32)
    nxt = np.empty(n, np.int32)
    nxt[order] = np.roll(order, -1)
    return nxt


def bench_latency(dev, quick: bool) -> list[dict]:
    """The latency floor beside the SMDP step, on one device in one run. Each row is seconds per
    step of one launch whose threads each follow a chain of dependent loads through tables larger
    than the caches (on a GPU the chains run at once, so a launch's step is the latency of its
    chain's step; Warp's CPU runs them one after another): the floor (one 4-byte load a step), a
    row chase (16 floats of a row loaded together, their argmax, then the next state: an SMDP
    step's critical path), and the SMDP training step itself (grid-3, the protocol's 15,000
    learners: learners / learner-steps per second). The multiples of the floor say how far a step
    is from the memory latency it cannot beat; lanes per learner can only shorten what lies above
    the row chase."""
    from warp_sro.jobs.evaluate import Evaluation
    from warp_sro.tabular.evaluate import EvaluateConfig

    cuda = dev.is_cuda
    rng = np.random.default_rng(0)
    n = (1 << 26 if cuda else 1 << 22) if not quick else 1 << 16  # int32 slots: 256 MB on a GPU
    rows_n = (1 << 22 if cuda else 1 << 20) if not quick else 1 << 12  # 16-float rows: 256 MB on a GPU
    steps = (2000 if cuda else 100) if not quick else 10
    learners = (500 * 5 * 6) if not quick else 24
    nxt = one_cycle(n, rng)
    q = rng.random((rows_n, 16), dtype=np.float32)
    row_nxt = rng.integers(0, rows_n, (rows_n, 16), dtype=np.int32)
    out = []
    for chains in (learners, 4 * learners):
        start = rng.integers(0, n, chains)
        _, floor = _device.chase(nxt, start, steps, dev, timed=True)
        _, row = _device.chase(row_nxt, start % rows_n, steps, dev, q=q, timed=True)
        out += [{"device": str(dev), "what": "floor: one dependent 4-byte load", "chains": chains, "s_per_step": floor},
                {"device": str(dev), "what": "row chase: a 16-float row, its argmax, the next state", "chains": chains,
                 "s_per_step": row, "floors": row / floor}]
    smdp_steps = (50_000 if cuda else 1_000) if not quick else 50
    cfg = EvaluateConfig(env="grid-3", pairs=500 if not quick else 4, seeds=5 if not quick else 1, steps=smdp_steps,
                         evals=2, checkpoint_every=0)
    Evaluation(EvaluateConfig(env="grid-3", pairs=4, seeds=1, steps=50, evals=2, checkpoint_every=0), None, dev,
               progress=False).run()  # compiles
    summary = Evaluation(cfg, None, dev, progress=False).run()
    step = summary["learners"] / summary["learner_steps_per_s"]
    floor = next(r["s_per_step"] for r in out if r["chains"] == learners and r["what"].startswith("floor"))
    out.append({"device": str(dev), "what": "SMDP training step (grid-3, kernels/smdp.py)", "chains": summary["learners"],
                "s_per_step": step, "floors": step / floor})
    if cuda:
        resident = dev.sm_count * 2048  # threads an H100-class SM holds at once: 2,048
        for r in out:
            r["occupancy"] = min(1.0, r["chains"] / resident)
    return out


def bench_protocol(dev, scale: str, out: Path):
    """The paper's evaluation protocol end to end (option discovery, training, 100 evaluations,
    the visitation maps; in memory: no files, figures or checkpoints) on the four grids, one after
    another: 'full' = 6 methods x 5 seeds x 500 pairs at the paper's steps; 'reduced' = 6 methods
    x 2 seeds x 100 pairs at a tenth of the steps; 'warmup' = a tiny run."""
    from warp_sro.jobs.evaluate import Evaluation
    from warp_sro.tabular.evaluate import EvaluateConfig
    from warp_sro.tabular.paper import PAPER

    rows = []
    for g, proto in PAPER.items():
        if scale == "full":
            cfg = EvaluateConfig(env=g, checkpoint_every=0)
        elif scale == "warmup":  # compiles every kernel the timed pass uses
            cfg = EvaluateConfig(env=g, pairs=4, seeds=1, steps=200, evals=2, checkpoint_every=0)
        else:
            cfg = EvaluateConfig(env=g, pairs=100, seeds=2, steps=proto.steps // 10, checkpoint_every=0)
        t = time.perf_counter()
        summary = Evaluation(cfg, None, dev, progress=False).run()
        wall = time.perf_counter() - t
        rows.append({"grid": g, "scale": scale, "learners": summary["learners"], "steps": summary["steps"],
                     "wall_s": wall, "learner_steps_per_s": summary["learner_steps_per_s"],
                     "seconds": summary["seconds"]})
    return rows


# ------------------------------------------------------------------ driver


def run_device(name, quick):
    dev = _device.get(name)
    cuda = dev.is_cuda
    g3 = gridworld.load("grid-3")
    rows, sweeps = [], {}

    def row(what, size, ours, numpy, unit, extra=None):
        rows.append({"device": name, "what": what, "size": size, "warp": ours, "numpy": numpy,
                     "ratio": ours / numpy if numpy else None, "unit": unit, **(extra or {})})

    # Grid env steps.
    nw, ns = ((1 << 20, 64) if cuda else (1 << 14, 64)) if not quick else (4096, 16)
    row("grid env-steps/s (grid-3)", f"{nw} walkers", bench_walk(g3, dev, nw, ns),
        numpy_walk(g3, min(nw, 1 << 16), 8), "steps/s")

    # SR TD at grid-3: walkers to fill the device.
    nworld, nwalker = ((8, 8192) if cuda else (1, 64)) if not quick else (1, 32)
    nstep = 64 if cuda else (512 if not quick else 64)
    upd, gbs = bench_sr(g3, dev, nworld, nwalker, nstep)
    np_upd, np_gbs = numpy_sr(g3, 64, 64 if not quick else 8)
    extra = {"gb_per_s": gbs, "numpy_gb_per_s": np_gbs}
    if cuda:
        peak = memcpy_gbs(dev)
        extra["memcpy_gb_per_s"] = peak
        extra["fraction_of_memcpy"] = gbs / peak
    row("SR TD updates/s (grid-3, 616 states)", f"{nworld}x{nwalker} walkers", upd, np_upd, "updates/s", extra)

    # k-means assignment on SR rows of grid-3 (616 points x 616 dims, k=10, 8 restarts).
    x = sr.exact_sr(g3, 0.95).astype(np.float32)[None]
    if cuda:
        x = np.repeat(x, 8, axis=0)
    km = bench_kmeans_assign(x, 10, 8, dev)
    row("k-means assignments/s (616-d, k=10)", f"{x.shape[0]}x8 batches", km,
        numpy_kmeans_assign(x[:1], 10, 8, blas=False), "points/s")
    row("  same, NumPy with BLAS (x.c matmul)", f"{x.shape[0]}x8 batches", km,
        numpy_kmeans_assign(x[:1], 10, 8, blas=True), "points/s")

    # Option Q-learning: 10 options.
    nwalk = (4096 if cuda else 32) if not quick else 16
    row("option Q-learning updates/s (grid-3, 10 options)", f"10x{nwalk} walkers",
        bench_options(g3, dev, 10, nwalk, 256 if not quick else 64), numpy_options(g3, 10, 32, 16), "updates/s")

    # Sweep: walkers (SR at grid-3).
    walkers = ([256, 1024, 4096, 16384, 65536] if cuda else [16, 64, 256, 1024]) if not quick else [16, 64]
    sweeps["sr_walkers"] = []
    for w in walkers:
        u, g = bench_sr(g3, dev, 1, w, 16 if cuda else 64)
        sweeps["sr_walkers"].append({"walkers": w, "updates_per_s": u, "gb_per_s": g})
    # Sweep: state count (open grids), SR memory = nstate^2 * 4 bytes per world.
    sizes = ([10, 30, 50, 100] if cuda else [10, 30, 50, 100]) if not quick else [10, 30]
    sweeps["sr_states"] = []
    for side in sizes:
        wld = gridworld.open_grid(side, side)
        w = 4096 if cuda else 16
        steps = 8 if cuda else (8 if side >= 100 else 32)
        u, g = bench_sr(wld, dev, 1, w, steps)
        sweeps["sr_states"].append({"states": wld.nstate, "walkers": w, "updates_per_s": u, "gb_per_s": g,
                                    "sr_mib": wld.nstate**2 * 4 / 2**20})
    return rows, sweeps


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--devices", default=None, help="comma-separated devices (default: all available)")
    p.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    p.add_argument("--out", default=os.environ.get("OUT", "runs/bench"), help="folder for bench.json")
    p.add_argument("--protocol", choices=("none", "reduced", "full"), default="none",
                   help="also time the evaluation protocol on the four grids")
    p.add_argument("--protocol-only", action="store_true", help="no kernel rows (the protocol or --options-per-map alone)")
    p.add_argument("--latency", action="store_true",
                   help="the latency floor (dependent loads) beside the SMDP training step, per device")
    p.add_argument("--options-per-map", action="store_true",
                   help="time option learning at the defaults on each paper grid (beside value iteration)")
    args = p.parse_args(argv)
    if args.protocol_only and args.protocol == "none" and not (args.options_per_map or args.latency):
        p.error("--protocol-only (no kernel rows) needs --protocol reduced or full, --options-per-map or --latency")
    devices = args.devices.split(",") if args.devices else _device.available()
    result = {"host": platform.node(), "cpu_count": os.cpu_count(), "warp": wp.__version__, "numpy": np.__version__,
              "devices": {}, "rows": []}
    for name in devices:
        d = _device.get(name)
        rows, sweeps = run_device(name, args.quick) if not args.protocol_only else ([], {"sr_walkers": [], "sr_states": []})
        result["rows"] += rows
        result["devices"][name] = {"name": d.name, "sweeps": sweeps}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.protocol != "none":
        for name in devices:
            bench_protocol(name, "warmup", out)  # untimed: keeps compilation out of the timings
            result["devices"][name]["protocol"] = bench_protocol(name, args.protocol, out)
    if args.latency:
        result["latency"] = [r for name in devices for r in bench_latency(_device.get(name), args.quick)]
    if args.options_per_map:
        result["options_per_map"] = [r for name in devices for r in bench_options_per_map(_device.get(name))]
    (out / "bench.json").write_text(json.dumps(result, indent=2))
    for r in result.get("options_per_map", []):
        print(f"  options {r['device']} {r['grid']}: {r['options']} options x {r['transitions_per_option']:,} "
              f"transitions: Q-learning {r['learn_s']:.2f} s, value iteration (NumPy) {r['value_iteration_s']:.2f} s; "
              f"{r['converged']} of {r['of']} equal the exact options")
    for name, info in result["devices"].items():
        print(f"\n[{name}: {info['name']}] sweeps")
        for r in info["sweeps"]["sr_walkers"]:
            print(f"  SR walkers {r['walkers']:>6}: {r['updates_per_s']:.3g} updates/s, {r['gb_per_s']:.1f} GB/s")
        for r in info["sweeps"]["sr_states"]:
            print(f"  SR states {r['states']:>6} ({r['sr_mib']:.1f} MiB/world): {r['updates_per_s']:.3g} updates/s, "
                  f"{r['gb_per_s']:.1f} GB/s")
    for name, info in result["devices"].items():
        for r in info.get("protocol", []):
            print(f"  protocol ({r['scale']}) {r['grid']}: {r['learners']} learners x {r['steps']:,} steps in "
                  f"{r['wall_s']:.1f} s ({r['learner_steps_per_s']:.3g} learner-steps/s while training)")
        if info.get("protocol"):
            print(f"  protocol ({info['protocol'][0]['scale']}) total: {sum(r['wall_s'] for r in info['protocol']):.1f} s")
    if result.get("latency"):
        print(f"\n{'device':<8} {'latency: a launch step of chains of dependent loads':<56} {'chains':>7} "
              f"{'ns/step':>9} {'floors':>7} {'occupancy':>9}")
    for r in result.get("latency", []):
        occ = f"{100 * r['occupancy']:.1f}%" if "occupancy" in r else "-"
        floors = f"{r['floors']:.1f}" if "floors" in r else "1"
        print(f"{r['device']:<8} {r['what']:<56} {r['chains']:>7} {1e9 * r['s_per_step']:>9.1f} {floors:>7} {occ:>9}")
    print(f"\n{'device':<8} {'measure':<50} {'size':<20} {'warp':>10} {'numpy':>10} {'ratio':>7}")
    for r in result["rows"]:
        print(f"{r['device']:<8} {r['what']:<50} {r['size']:<20} {r['warp']:>10.3g} {r['numpy']:>10.3g} "
              f"{r['ratio']:>7.1f}")
        if "gb_per_s" in r:
            line = f"{'':<8} {'  SR bytes moved (12 B per element)':<50} {'':<20} {r['gb_per_s']:>8.1f}GB/s"
            if "memcpy_gb_per_s" in r:
                line += f"  = {100 * r['fraction_of_memcpy']:.0f}% of memcpy {r['memcpy_gb_per_s']:.0f} GB/s"
            print(line)
    print(f"wrote {out / 'bench.json'}")


if __name__ == "__main__":
    main()
