"""An evaluation's learners split over Ray workers: contiguous shards of (almost) equal work, each
trained and evaluated by a Ray task that checkpoints into the run folder and stops at a safe point
once a stop file appears; merged in learner order, the returns give a one-process run's bytes."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np

from warp_sro.base.config import from_dict, to_jsonable
from warp_sro.runs.checkpoint import Checkpointer
from warp_sro.runs.found_options import FoundOptions, discover_options
from warp_sro.tabular import finite_evaluate as fe
from warp_sro.tabular import gridworld
from warp_sro.tabular.evaluate import EvaluateConfig, curve_point
from warp_sro.tabular.evaluator import Evaluator


def ray_address(address: str | None) -> str:
    """Where Ray runs: the address given (``--address``), else ``RAY_ADDRESS`` (Ray's own variable,
    set for a Ray job), else "local": a new Ray on this machine. Without "local", ``ray.init``
    would join any cluster that ``ray start`` left running here, and refuse the CPU count."""
    return address or os.environ.get("RAY_ADDRESS") or "local"


def ray_init(address: str | None, workers: int) -> bool:
    """Start (or join) Ray for the shards; True when this call started it. The process's own
    SIGINT and SIGTERM handlers (``warp_sro.runs.interrupts``) are kept: Ray's would end the driver
    with a dump instead of a checkpoint."""
    import ray

    if ray.is_initialized():
        return False
    kept = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    kw = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        if ray_address(address) != "local":
            ray.init(address=ray_address(address), **kw)
        else:
            ray.init(address="local", num_cpus=max(workers, os.cpu_count() or 1), **kw)
    finally:
        for s, h in kept.items():
            if h is not None:
                signal.signal(s, h)
    return True


def task_resources(device: str, ntasks: int) -> dict:
    """Per task: one CPU core, and on a GPU run a GPU each (enough of them) or a share of one."""
    import ray

    if not device.startswith("cuda"):
        return {"num_cpus": 1, "num_gpus": 0}
    ngpu = int(ray.cluster_resources().get("GPU", 0))
    return {"num_cpus": 1, "num_gpus": 1 if ngpu >= ntasks else 1 / ntasks}


def shard_checkpoint(folder: Path, i: int, n: int) -> Path:
    return Path(folder) / f"checkpoint.shard-{i}-of-{n}.npz"


def run_shard(cfg_d: dict, found: FoundOptions, shard: tuple[int, int], checkpoint: str, stop_file: str,
              device: str) -> dict:
    """One shard in a Ray worker: train and evaluate learners shard[0]..shard[1]-1, resuming from and
    writing its checkpoint; stops at a safe point once ``stop_file`` exists."""
    cfg = from_dict(EvaluateConfig, cfg_d)
    cfg.device = device
    world = gridworld.load(cfg.env)
    ev = Evaluator(world, cfg, found.sets(), device, shard=shard)
    stop = Path(stop_file)
    ckpt = Checkpointer(checkpoint, f"shard {shard[0]}..{shard[1]}", "delete it to restart that shard",
                        background=False)
    if ckpt.exists():
        ckpt.load(ev)
    ev.keep_snapshots(cfg.checkpoint_every, seconds=cfg.checkpoint_seconds)  # each written (in line) before the next

    def on_eval(i):
        state = ev.checkpoint_after(i)
        if state is not None:
            ckpt.save(ev, state=state)

    finished = ev.run(on_eval, stop=stop.exists)
    if not finished:
        ckpt.save(ev)
    dec, picks = ev.decision_counts()
    return {"returns": ev.returns, "decisions": dec, "picks": picks, "finished": finished,
            "evals_done": ev.evals_done, "seconds": ev.train_seconds}


def run_shards(cfg: EvaluateConfig, found: FoundOptions, parts: list[tuple[int, int]], folder: Path, stop,
               device: str) -> tuple[list[dict], float]:
    """Every shard as a Ray task (Ray must be running); ``stop()`` is polled while they run and
    creates the stop file they watch. Returns the shards' results in learner order and the wall
    time."""
    import ray

    stop_file = Path(folder) / ".stop"
    stop_file.unlink(missing_ok=True)
    try:
        task = ray.remote(**task_resources(device, len(parts)))(run_shard)
        found_ref = ray.put(found)
        cfg_d = to_jsonable(cfg)
        gpu = device.startswith("cuda")
        t0 = time.perf_counter()
        refs = [task.remote(cfg_d, found_ref, part, str(shard_checkpoint(folder, i, len(parts))), str(stop_file),
                            "cuda:0" if gpu else "cpu")
                for i, part in enumerate(parts)]
        pending = list(refs)
        while pending:
            _, pending = ray.wait(pending, timeout=0.2)
            if stop() and not stop_file.exists():
                stop_file.touch()  # the shards poll it at their safe points
        return ray.get(refs), time.perf_counter() - t0
    finally:
        stop_file.unlink(missing_ok=True)


def discover_task(cfg_d: dict, device: str) -> tuple[FoundOptions, np.ndarray]:
    """One run's option discovery in a Ray worker: the found options and the SR."""
    cfg = from_dict(EvaluateConfig, cfg_d)
    cfg.device = device
    return discover_options(gridworld.load(cfg.env), cfg, device)


def merge_returns(returns: list[np.ndarray], cfg: EvaluateConfig) -> np.ndarray:
    """Shards' returns (evals, learners of the shard), in learner order -> curves (methods, seeds,
    evals), computed exactly as one process computes them."""
    full = np.concatenate(returns, axis=1)
    curves = np.full((len(cfg.methods), cfg.seeds, cfg.evals), np.nan)
    for i in range(cfg.evals):
        curves[:, :, i] = curve_point(full[i], cfg)
    return curves


def finite_shard(cfg_d: dict, shared, shard: tuple[int, int], kwargs: dict, device: str) -> dict:
    """One shard of a --gym evaluation in a Ray worker (``finite_evaluate.train_finite``); shared:
    (task, starts, option sets), made once by the driver."""
    cfg = from_dict(EvaluateConfig, cfg_d)
    task, starts, opts = shared
    return fe.train_finite(cfg.gym, kwargs, task, starts, opts, list(cfg.methods), e=cfg.e, steps=cfg.steps,
                           evals=cfg.evals, seed=cfg.seed, eval_horizon=cfg.eval_horizon, smdp=cfg.smdp, device=device,
                           shard=tuple(shard))


def run_finite_shards(cfg: EvaluateConfig, shared, parts: list[tuple[int, int]], kwargs: dict, device: str,
                      stop) -> tuple[list[dict], float]:
    """Every shard of a --gym evaluation as a Ray task (Ray must be running): their results in learner
    order and the wall time; ``stop()`` polled while they run cancels them (a --gym evaluation keeps no
    checkpoint: it runs again whole)."""
    import ray

    task = ray.remote(**task_resources(device, len(parts)))(finite_shard)
    shared_ref, cfg_d = ray.put(shared), to_jsonable(cfg)
    t0 = time.perf_counter()
    refs = [task.remote(cfg_d, shared_ref, part, kwargs, "cuda:0" if device.startswith("cuda") else "cpu")
            for part in parts]
    pending = list(refs)
    while pending:
        _, pending = ray.wait(pending, timeout=0.2)
        if pending and stop():
            for ref in pending:
                ray.cancel(ref, force=True)
            return [], time.perf_counter() - t0
    return ray.get(refs), time.perf_counter() - t0
