"""``warp-sro sweep SPEC``: many runs of one job over axes of its config, as Ray Tune trials.

A spec (TOML or YAML) names a job, its base config, and axes:

    job = "evaluate"
    [config]                     # the base config, as in a --config file
    env = "grid-1"
    pairs = 100
    [grid]                       # every combination of these (dotted names reach nested settings)
    e = [1, 5, 15, 50, 500]
    k = [4, 8]
    seed = [0, 1]
    [[zip]]                      # axes varied together (equal lengths), crossed with the grid
    "sr.gamma" = [0.9, 0.99]
    "sr.updates" = [1000000, 4000000]
    [[variants]]                 # alternatives (one axis at a time): each table is one variant,
    [[variants]]                 # crossed with the rest; an empty table is the base config
    "sr.gamma" = 0.9
    [resources]                  # per trial (default: 1 CPU; 1 CPU + 0.25 GPU for GPU trials;
    cpu = 1                      # gpu applies to GPU trials only); each a finite number > 0
    [scheduler]                  # a Tune scheduler fed after every evaluation (warp_sro.jobs.sweep_tune):
    type = "asha"                # asha, median or fifo; metric: e.g. "sr-ae.auc"; mode, grace_period,
    metric = "sr-ae.auc"         # max_t, reduction_factor (sweep_spec.SCHEDULERS); stopped trials: "stopped"
    [space]                      # axes drawn at random (Ray Tune's sampling domains): uniform,
    "smdp.lr" = {loguniform = [0.01, 0.5]}   # loguniform, randint ([low, high]) or choice ([a, b, ...])
    [search]                     # grid (every trial) or random: samples = N of them, seed = S; with
    type = "random"              # [space]: N points drawn from it, each crossed with the grid
    samples = 8

A map file named by a relative path (``env = "my.txt"``, in the spec or in ``--set``) is read
from the spec's folder; the trials get its absolute path. ``--set`` changes the base config only:
a setting that is an axis (of grid, zip or variants) is refused. The spec, its maps and its
resources are checked before Ray starts or any folder is made.

Each trial is a normal run folder ``trials/<overrides>/`` (config.json, outputs, recording). The
sweep writes ``results.csv`` (a row per trial: status, overrides, headline numbers, error) and
``sweep.json``. Faults: a failing trial is reported and the others go on; SIGINT or SIGTERM
stops the trials, writes results.csv for what finished and exits 130; running the same command
again continues the sweep: finished trials are kept, interrupted ones resume from their own
checkpoints (the run folders' exact resume), the rest start. With no ``--address`` (and no
``RAY_ADDRESS``, which a Ray job's driver has) a new local Ray runs on this machine, even where
``ray start`` left a cluster running; ``--address auto`` or ``ray://host:port`` sends the same trials to a
cluster (the sweep folder must then be on storage every node sees).

Ray Tune schedules the trials, gives each its resources and keeps their logs (``ray/``); which
trials still need running is read from the trial folders, whose status files are written by the
trials themselves, so a driver killed at any point loses nothing that finished.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import errno
import io
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import tyro

from warp_sro import jobs
from warp_sro.base.config import check_int, from_dict, load_file, to_dict
from warp_sro.jobs import studies, sweep_tune
from warp_sro.jobs.sweep_spec import (
    Trial,
    check_fits,
    check_shape,
    headline,
    plan,
    resources,
    scheduler,
    with_settings,
)
from warp_sro.runs import files, interrupts, results, runfolder, sharding


@dataclasses.dataclass
class SweepOptions:
    """How to run a sweep."""

    spec: tyro.conf.Positional[str]  # the sweep spec (TOML or YAML), or a study shipped with the package (tie_cap, axes, ...)
    out: str | None = None  # sweep folder (default: runs/sweep-<spec name>)
    address: str | None = None  # Ray cluster: None starts a local Ray; "auto" or "ray://host:port" joins one
    device: str | None = None  # set every trial's device (cpu, cuda, cuda:N); resources follow it
    cpus: int | None = None  # CPUs of the local Ray (None: all of this machine's)
    max_concurrent: int | None = None  # trials at once (None: as many as the resources allow)
    # KEY=VALUE change to the spec's base config (dotted names, TOML values); repeat the flag for
    # several: --set pairs=100 --set sr.gamma=0.9 (a repeated flag adds, it never replaces)
    set: tyro.conf.UseAppendAction[tuple[str, ...]] = ()
    force: bool = False  # move an earlier sweep in --out (with a different spec) aside and start again
    rrd: bool = True  # trials write run.rrd
    tensorboard: bool = True  # trials write TensorBoard event files (tb/, where tensorboard is installed)
    wandb: bool = False  # trials log to Weights & Biases (the wandb extra)
    quiet: bool = False  # no per-trial output
    list: bool = False  # print the trials the spec makes (folder and overrides) and exit: nothing runs or is written


def _trial_summary(job: str, folder: Path) -> dict | None:
    """A trial's results, read by ``warp_sro.runs.results`` (a subgoals run's subgoals.json, a reproduce
    run's finished grids); None when it has none."""
    try:
        found, _ = results.outcomes(results.read_run(folder), *jobs.reads(job))
    except results.ResultsError:
        return None
    return {"grids": {o.grid: o.summary for o in found}} if jobs.get(job).grids_inside else found[0].summary


STOP_FILE = ".stop"  # in the sweep folder while the driver asks its trials to stop (SIGINT/SIGTERM)


def run_trial(config: dict, job: str, trials: dict, root: str, rrd: bool, tracking: tuple = (True, False),
              sched: tuple = (None, None)):
    """The Tune trainable: one trial = one job run into its folder (resumed where it was
    interrupted); reports its numbers to Tune after each evaluation (evaluate, reproduce:
    ``sweep_tune.Reporter``) and its headline numbers at the end. Once the sweep folder holds
    STOP_FILE the job is asked to stop (its ``interrupts.STOP``): it stops at its next safe point,
    keeps its checkpoint and marks its folder interrupted, and the trial returns without a report;
    a trial its scheduler (``sched``: type, metric) stops ends the same way, marked stopped."""
    from ray import tune

    t = trials[config["trial"]]
    runfolder.COMMAND_LINE = t["command"]  # the trial's config.json names the sweep, not the Ray worker's argv
    folder = Path(root) / t["folder"]
    mod = jobs.get(job)
    cfg = from_dict(mod.config, t["config"])
    status = runfolder.read_status(folder) or {}
    resume = mod.resumable and status.get("state") in ("interrupted", "running") and (folder / "config.json").exists()
    planned = getattr(cfg, "evals", 0) * len(getattr(cfg, "grids", "_"))  # evaluations it reports in all
    if not resume:  # a new run: the reports of an earlier one in this folder are not its own
        with contextlib.suppress(FileNotFoundError):
            (folder / sweep_tune.REPORTS).unlink()
    reporter = sweep_tune.Reporter(tune.report, *sched, planned=planned,
                                   driver_stopping=(Path(root) / STOP_FILE).exists, log=folder / sweep_tune.REPORTS)
    opts = jobs.RunOptions(out=str(folder), resume=resume, force=not resume, rrd=rrd, quiet=True,
                           tensorboard=tracking[0], wandb=tracking[1], on_eval=reporter)
    sweep_tune.thread_timeout()
    _wait_unlocked(folder)
    interrupts.STOP.clear()
    done = threading.Event()
    threading.Thread(target=_watch_stop, args=(Path(root) / STOP_FILE, done), daemon=True).start()
    try:
        summary = jobs.launch(job, cfg, opts)
    except interrupts.Interrupted:
        if reporter.stopped is not None:
            sweep_tune.mark_stopped(folder, reporter.stopped)
        return
    finally:
        done.set()
    if mod.grids_inside:
        summary = {"grids": summary["grids"]}
    import ray

    node = ray.get_runtime_context().get_node_id()
    if isinstance(node, str) and node:
        files.write_json(folder / "ray_node.json", {"node_id": node})
    metrics = {k: float(v) for k, v in headline(job, summary).items() if isinstance(v, (int, float))}
    if reporter.stopped is None and not reporter.latest:  # reported after each evaluation: nothing new
        tune.report(reporter.final(metrics))


def _watch_stop(path: Path, done: threading.Event) -> None:
    while not done.wait(0.1):
        if path.exists():
            interrupts.STOP.request("the sweep's stop request")
            return


def _wait_unlocked(folder: Path, seconds: float = 60.0) -> None:
    """Wait (up to ``seconds``) while another process holds the trial folder's lock: the trial of
    a killed driver, whose Ray worker ends a few seconds after the driver. After that the run
    folder's own refusal names the holder."""
    import fcntl

    path = folder / runfolder.LOCK
    deadline = time.monotonic() + seconds
    while path.exists():
        try:
            fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(fd, fcntl.LOCK_UN)
            return
        except OSError as err:
            if err.errno not in (errno.EAGAIN, errno.EACCES) or time.monotonic() > deadline:
                return
        finally:
            os.close(fd)
        time.sleep(0.2)


def main(name: str, argv: list[str]) -> int:
    def body(opts: SweepOptions) -> int:
        return 0 if all(r["status"] in ("complete", sweep_tune.STOPPED) for r in sweep(opts)) else 1

    return jobs.command(name, SweepOptions, argv, body, description=__doc__.split("\n\n")[0],
                        stopped="finished trials are kept: rerun the same command to continue")


def check_options(opts: SweepOptions) -> None:
    """Refuse --cpus and --max-concurrent that are not whole numbers >= 1 (before Ray sees them)."""
    for flag, value, what in (("--cpus", opts.cpus, "the CPUs of the local Ray"),
                              ("--max-concurrent", opts.max_concurrent, "trials at once")):
        if value is not None:
            check_int(flag, value, 1, hint=f" ({what})")


def sweep(opts: SweepOptions) -> list[dict]:
    """Run (or continue) a sweep; returns the rows of results.csv.

    Everything is checked first (options, spec, maps, resources, and with Ray up, that a trial
    fits the cluster); only then is the sweep folder opened. SIGINT/SIGTERM stop the trials,
    results.csv is written for what exists, and ``Interrupted`` says to rerun the command."""
    jobs.require("sweep", "warp-sro sweep")
    check_options(opts)
    if isinstance(opts.spec, str) and not Path(opts.spec).exists():
        if opts.spec in studies.NAMES:  # a study shipped with the package: `warp-sro sweep tie_cap`
            opts = dataclasses.replace(opts, spec=studies.path(opts.spec))
    spec = load_file(opts.spec, run_config=False) if not isinstance(opts.spec, dict) else opts.spec
    spec = with_settings(check_shape(spec, str(opts.spec)), opts.set)
    root = Path(str(opts.spec)).resolve().parent if not isinstance(opts.spec, dict) else Path.cwd()
    job, base, trials, prepared = plan(spec, opts.device, root)
    res = resources(spec, next(iter(prepared.values())).device)
    name = spec.get("name") or Path(str(opts.spec)).stem
    if opts.list:
        print(f"sweep {name}: {len(trials)} trials of {job} (--list: nothing runs)")
        for t in trials:
            print(f"  {t.folder}  {json.dumps(t.overrides)}")
        return []
    out = Path(opts.out or f"runs/sweep-{name}").resolve()
    record = {"job": job, "spec": spec, "device": opts.device}
    mode = _mode(out, record, opts.force)
    todo = trials if mode == "force" else _todo(trials, out)
    if not opts.quiet:
        print(f"sweep {name}: {len(trials)} trials of {job}; {len(trials) - len(todo)} finished earlier, "
              f"{len(todo)} to run", flush=True)
    t0 = time.perf_counter()
    stop = interrupts.STOP
    with interrupts.interrupts(), contextlib.ExitStack() as stack:
        if todo:
            stack.enter_context(_ray(opts, res))  # a trial that does not fit is refused here, before any folder
        with runfolder.RunFolder(out, "sweep", mode) as folder:
            if mode != "resume":
                folder.start({**record, "trials": [dataclasses.asdict(t) for t in trials]})
            files.write_json(out / "sweep.json", {**record, "trials": [dataclasses.asdict(t) for t in trials]})
            with contextlib.suppress(FileNotFoundError):
                (out / STOP_FILE).unlink()  # the stop request of an earlier driver
            sched, stopped = scheduler(spec, job, prepared), {}
            tuner_sched = sweep_tune.build_scheduler(sched, stopped) if todo else None
            # an earlier run's results given to this run's ASHA; the trials it stops there are stopped
            for name, reason in sweep_tune.replay(tuner_sched, sched, [(t.name, out / t.folder) for t in trials]).items():
                sweep_tune.mark_stopped(out / next(t.folder for t in trials if t.name == name), reason, driver=True)
            todo = _todo(trials, out)
            errors = {}
            try:
                if todo and not stop.requested:
                    errors = _tune(job, todo, prepared, out, res, opts, tuner_sched, stopped)
            finally:  # results.csv and sweep.json say what exists, however the trials ended
                rows = _results(job, trials, out, errors)
                files.write_text(out / "results.csv", _csv(rows))
                files.write_json(out / "sweep.json",
                                 {**record, "trials": [{**dataclasses.asdict(t), "status": r["status"],
                                                        "error": r["error"]} for t, r in zip(trials, rows)],
                                  "seconds": time.perf_counter() - t0, "address": opts.address})
            if stop.requested:
                done = sum(r["status"] == "complete" for r in rows)
                raise interrupts.Interrupted(
                    f"stopped by {stop.reason}: {done} of {len(rows)} trials complete ({out / 'results.csv'}); "
                    f"rerun the same command to continue: {runfolder.command_line()}")
    if not opts.quiet:
        failed = [r for r in rows if r["status"] != "complete"]
        early = sum(r["status"] == sweep_tune.STOPPED for r in rows)
        print(f"sweep {name}: {len(rows) - len(failed)} of {len(rows)} trials complete"
              f"{f', {early} stopped early by the scheduler' if early else ''} in "
              f"{time.perf_counter() - t0:.1f} s; wrote {out / 'results.csv'}")
        for r in failed:
            print(f"  {r['trial']}: {r['status']}: {r['error']}")
    return rows


def _mode(out: Path, record: dict, force: bool) -> str:
    """How the sweep folder is opened: "new", "resume" (it holds this sweep) or "force"."""
    then = None
    for name in ("sweep.json", "config.json"):  # config.json is written first: a driver killed between the two
        try:
            then = json.loads((out / name).read_text())
            break
        except (OSError, ValueError):
            continue
    if not isinstance(then, dict) or "spec" not in then:
        return "new"
    if then.get("spec") == record["spec"] and then.get("device") == record["device"]:
        return "resume"
    if not force:
        raise runfolder.RunFolderError(f"{out} holds a sweep of another spec; pass --force to move it aside, or "
                                       "choose another --out")
    return "force"


def _todo(trials: list[Trial], out: Path) -> list[Trial]:
    """The trials still to run: neither complete nor stopped early by the scheduler."""
    return [t for t in trials if (runfolder.read_status(out / t.folder) or {}).get("state")
            not in ("complete", sweep_tune.STOPPED)]


@contextlib.contextmanager
def _ray(opts: SweepOptions, res: dict):
    """Ray for the trials: the caller's (when initialised), the ``--address`` cluster or a local
    one, which is shut down on the way out. SIGINT and SIGTERM stay stop requests: ray.init
    answers SIGTERM with sys.exit while it starts (taken here as the request), and Ray's C++
    failure handler, which dumps a stack and aborts on SIGTERM, is left out of the driver."""
    if "ray" not in sys.modules:
        before = os.environ.get("RAY_DISABLE_FAILURE_SIGNAL_HANDLER")
        os.environ["RAY_DISABLE_FAILURE_SIGNAL_HANDLER"] = "1"  # read when ray is imported
        import ray

        if before is None:  # the Ray processes started below keep their own handlers
            del os.environ["RAY_DISABLE_FAILURE_SIGNAL_HANDLER"]
        else:
            os.environ["RAY_DISABLE_FAILURE_SIGNAL_HANDLER"] = before
    import ray

    if ray.is_initialized():
        check_fits(res, ray.cluster_resources())
        yield
        return
    main = threading.current_thread() is threading.main_thread()
    ours = signal.getsignal(signal.SIGTERM) if main else None
    kw = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        try:
            if sharding.ray_address(opts.address) != "local":
                ray.init(address=sharding.ray_address(opts.address), **kw)
            else:
                ray.init(address="local", num_cpus=opts.cpus, **kw)
        except SystemExit as err:
            if err.code != signal.SIGTERM:
                raise
            interrupts.STOP.request("SIGTERM")
        finally:
            if ours is not None:
                signal.signal(signal.SIGTERM, ours)
        if ray.is_initialized() and not interrupts.STOP.requested:
            check_fits(res, ray.cluster_resources())
        yield
    finally:
        ray.shutdown()


def _tune(job, todo, prepared, out: Path, res: dict, opts: SweepOptions, scheduler, stopped: dict) -> dict:
    """Run the trials on Ray Tune (Ray is up) under ``scheduler`` (``sweep_tune.build_scheduler``,
    which records in ``stopped`` the trials it stops); returns {trial: error} for trials that raised.
    A stop request (``interrupts.STOP``) stops every trial and returns."""
    from ray import tune

    # Tune's newer console output prints its tables at any verbosity; the sweep prints its own lines
    # (and --quiet none), so the classic output, silent at verbose=0, is asked for.
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    # Tune's per-trial JSON/CSV/TensorBoard result logs: the trial folders and results.csv hold the
    # results, and the loggers cost about 0.15 s a trial.
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    # SIGINT is the sweep's stop request (interrupts.STOP, read by the stopper below), not Tune's.
    os.environ["TUNE_DISABLE_SIGINT_HANDLER"] = "1"
    # A trial asked to stop that has not ended after this many seconds is killed (its folder
    # resumes from its last checkpoint).
    os.environ.setdefault("TUNE_FORCE_TRIAL_CLEANUP_S", "30")

    class OnStopRequest(tune.Stopper):
        """Tune stops every trial once the driver is asked to stop; the trials are told through
        STOP_FILE (they may run on other nodes), so they end at a safe point, not when they finish."""

        def __call__(self, trial_id, result):
            return False

        def stop_all(self):
            if interrupts.STOP.requested and not (out / STOP_FILE).exists():
                files.write_text(out / STOP_FILE, f"{interrupts.STOP.reason}\n")
            return interrupts.STOP.requested

    table = {t.name: {"folder": t.folder, "config": to_dict(prepared[t.name].cfg),
                      "command": f"{runfolder.command_line()}  # trial {t.name}"} for t in todo}
    kind = {"AsyncHyperBandScheduler": "asha", "MedianStoppingRule": "median"}.get(type(scheduler).__name__)
    metric = getattr(scheduler, "_metric", None) if kind else None
    trainable = tune.with_resources(
        tune.with_parameters(run_trial, job=job, trials=table, root=str(out), rrd=opts.rrd,
                             tracking=(opts.tensorboard, opts.wandb), sched=(kind, metric)), res)
    tuner = tune.Tuner(
        trainable,
        param_space={"trial": tune.grid_search([t.name for t in todo])},
        # a trial its scheduler stops ends in a process of its own (a cached actor kept the trials
        # after it pending)
        tune_config=tune.TuneConfig(max_concurrent_trials=opts.max_concurrent, reuse_actors=kind is None,
                                    scheduler=scheduler,
                                    trial_dirname_creator=lambda tr: tr.config["trial"][:120]),
        run_config=tune.RunConfig(name="tune", storage_path=str(out / "ray"), verbose=0, log_to_file=True,
                                  stop=OnStopRequest(), failure_config=tune.FailureConfig(max_failures=0)))
    grid = tuner.fit()
    for t in todo:
        if t.name in stopped and not interrupts.STOP.requested:
            _wait_unlocked(out / t.folder)  # the trial's process may still be writing its checkpoint
            sweep_tune.mark_stopped(out / t.folder, stopped[t.name], driver=True)
    errors = {}
    for r in grid:
        if r.error is not None:
            errors[r.config["trial"]] = f"{type(r.error).__name__}: {str(r.error).strip().splitlines()[-1]}"
    return errors


def _node(folder: Path) -> str:
    """The Ray node a trial ran on (its ray_node.json, written by the trial), or "" when unknown."""
    try:
        node = json.loads((folder / "ray_node.json").read_text()).get("node_id")
    except (OSError, ValueError, AttributeError):
        return ""
    return node[:12] if isinstance(node, str) else ""


def _results(job, trials, out: Path, errors: dict) -> list[dict]:
    """A row per trial, from the trial folders. A trial left "running" when the sweep's Ray ended
    (the driver stopped or was killed) is reported as interrupted."""
    rows = []
    for t in trials:
        folder = out / t.folder
        status = runfolder.read_status(folder) or {}
        state = status.get("state", "not run")
        state = "interrupted" if state == "running" else state
        summary = _trial_summary(job, folder) if state == "complete" else None
        error = errors.get(t.name) or (status.get("reason") if state != "complete" else "") or ""
        row = {"trial": t.name, "status": state if not (state == "complete" and summary is None) else "failed",
               "error": error, "folder": t.folder}
        row.update({f"override.{k}": v for k, v in t.overrides.items()})
        row["node"] = _node(folder)
        if summary is not None:
            row.update(headline(job, summary))
        rows.append(row)
    return rows


def _csv(rows: list[dict]) -> str:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (json.dumps(v) if isinstance(v, (list, dict)) else v) for k, v in r.items()})
    return buf.getvalue()
