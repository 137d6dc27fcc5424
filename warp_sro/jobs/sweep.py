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
    cpu = 1                      # gpu applies to GPU trials only)

Each trial is a normal run folder ``trials/<overrides>/`` (config.json, outputs, recording). The
sweep writes ``results.csv`` (a row per trial: status, overrides, headline numbers, error) and
``sweep.json``. Faults: a failing trial is reported and the others go on; running the same
command again continues the sweep: finished trials are kept, interrupted ones resume from their
own checkpoints (the run folders' exact resume), the rest start. With no ``--address`` a local
Ray runs on this machine; ``--address auto`` or ``ray://host:port`` sends the same trials to a
cluster (the sweep folder must then be on storage every node sees).

Ray Tune schedules the trials, gives each its resources and keeps their logs (``ray/``); which
trials still need running is read from the trial folders, whose status files are written by the
trials themselves, so a driver killed at any point loses nothing that finished.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import json
import sys
import time
from pathlib import Path

import tyro

from warp_sro import files, interrupts, runfolder
from warp_sro.config import ConfigError, from_dict, load_file, to_dict, with_overrides

SPEC_KEYS = {"job", "name", "config", "grid", "zip", "variants", "resources"}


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
    quiet: bool = False  # no per-trial output


@dataclasses.dataclass
class Trial:
    name: str
    overrides: dict
    folder: str


def slug(value) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return "".join(c if c.isalnum() or c in "-._" else "_" for c in text)


def expand(spec: dict) -> list[dict]:
    """The overrides of every trial: the grid's product, crossed with each zip block's rows."""
    grid = spec.get("grid", {}) or {}
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise ConfigError(f"grid.{k}", v, "an axis is a non-empty list of values")
    points = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())] if grid else [{}]
    zips = spec.get("zip", []) or []
    if isinstance(zips, dict):
        zips = [zips]
    for block in zips:
        lengths = {k: len(v) if isinstance(v, list) else -1 for k, v in block.items()}
        if len(set(lengths.values())) != 1 or -1 in lengths.values() or 0 in lengths.values():
            raise ConfigError("zip", lengths, "zipped axes are non-empty lists of the same length")
        n = next(iter(lengths.values()))
        rows = [{k: block[k][i] for k in block} for i in range(n)]
        points = [{**p, **r} for p in points for r in rows]
    variants = spec.get("variants")
    if variants is not None:
        if not isinstance(variants, list) or not variants or not all(isinstance(v, dict) for v in variants):
            raise ConfigError("variants", variants, "a list of tables of overrides ([[variants]] in TOML)")
        points = [{**p, **v} for p in points for v in variants]
    return points


def with_settings(spec: dict, settings) -> dict:
    """The spec with KEY=VALUE changes to its base config (``--set pairs=100 --set sr.gamma=0.9``;
    a value is read as TOML, else kept as a string); the changed spec is what sweep.json records."""
    import copy

    import tomllib

    spec = copy.deepcopy(spec)
    for item in settings:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError("--set", item, "write KEY=VALUE, e.g. --set pairs=100")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        node = spec.setdefault("config", {})
        *parents, leaf = key.strip().split(".")
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError("--set", item, f"{part} is a value, not a table of settings")
        node[leaf] = value
    return spec


def plan(spec: dict, device: str | None = None):
    """(job, base config, trials, prepared configs), everything validated before anything runs:
    an unknown field or a bad value names the field and the trial."""
    from warp_sro import jobs

    unknown = set(spec) - SPEC_KEYS
    if unknown:
        raise ConfigError(sorted(unknown)[0], spec[sorted(unknown)[0]],
                          f"unknown key of a sweep spec; a spec has {', '.join(sorted(SPEC_KEYS))}")
    job = spec.get("job")
    if job not in jobs.JOBS:
        raise ConfigError("job", job, f"choose one of {', '.join(jobs.JOBS)}")
    mod = jobs.module(job)
    base = from_dict(mod.Config, spec.get("config", {}) or {}, "config")
    if device is not None:
        base = dataclasses.replace(base, device=device)
    trials, prepared = [], {}
    for overrides in expand(spec):
        name = ",".join(f"{k}={slug(v)}" for k, v in overrides.items()) or "base"
        try:
            cfg = with_overrides(base, overrides)
            prepared[name] = mod.prepare(cfg)
        except ValueError as err:
            raise ValueError(f"trial {name}: {err}") from None
        trials.append(Trial(name, overrides, f"trials/{name}"))
    if len({t.name for t in trials}) != len(trials):
        raise ValueError("two trials have the same overrides: an axis repeats a value")
    return job, base, trials, prepared


def resources(spec: dict, device: str) -> dict:
    """A trial's Ray resources: the spec's [resources] (default 1 CPU, and 0.25 GPU for GPU
    trials); a GPU share applies to GPU trials only, so one spec serves --device cpu and cuda."""
    res = dict(spec.get("resources", {}) or {})
    res.setdefault("cpu", 1)
    if str(device).startswith("cuda"):
        res.setdefault("gpu", 0.25)
    else:
        res.pop("gpu", None)
    return res


def check_fits(res: dict, cluster: dict) -> None:
    """Refuse a sweep whose trials ask for more than the Ray cluster has (Tune would wait forever)."""
    for key, ray_key in (("cpu", "CPU"), ("gpu", "GPU")):
        need, have = float(res.get(key, 0) or 0), float(cluster.get(ray_key, 0))
        if need > have:
            raise ValueError(f"each trial asks for {need:g} {key.upper()} ([resources] {key} = {res[key]}) but the "
                             f"Ray cluster has {have:g}; lower [resources] {key}, or run on a machine or cluster "
                             "that has them")


def headline(job: str, summary: dict) -> dict:
    """The numbers of a trial's summary that go into results.csv (flat names)."""
    out = {}
    if job in ("evaluate",):
        for m, r in summary["methods"].items():
            for key in ("auc", "first", "last"):
                out[f"{m}.{key}"] = r[key]["mean"]
                out[f"{m}.{key}_se"] = r[key]["se"]
    elif job == "reproduce":
        for g, s in summary["grids"].items():
            for m, r in s["methods"].items():
                out[f"{g}.{m}.auc"] = r["auc"]["mean"]
                out[f"{g}.{m}.auc_se"] = r["auc"]["se"]
                out[f"{g}.{m}.first"] = r["first"]["mean"]
    elif job == "subgoals":
        out = {"sr_error": summary["sr_error"], "terminates": summary["options_terminate_from_every_state"]}
    elif job == "incremental":
        for name, r in (("incremental", summary["equal_budget"]["incremental"]),
                        ("plain", summary["equal_budget"]["plain"])):
            out[f"{name}.states_reached"] = r["states_reached"]["mean"]
            out[f"{name}.subgoal_spread"] = r["subgoal_spread"]["mean"]
    elif job == "fetch":
        out = {"options_mostly_in_own_cluster": summary.get("options_mostly_in_own_cluster_psi")}
    return out


def _trial_summary(job: str, folder: Path) -> dict | None:
    if job == "reproduce":
        grids = {}
        for g in sorted(p for p in folder.iterdir() if (p / "summary.json").exists()):
            grids[g.name] = json.loads((g / "summary.json").read_text())
        return {"grids": grids} if grids else None
    path = folder / "summary.json"
    return json.loads(path.read_text()) if path.exists() else None


def run_trial(config: dict, job: str, trials: dict, root: str, rrd: bool):
    """The Tune trainable: one trial = one job run into its folder (resumed where it was
    interrupted); reports the headline numbers to Tune."""
    from ray import tune

    from warp_sro import jobs

    t = trials[config["trial"]]
    runfolder.COMMAND_LINE = t["command"]  # the trial's config.json names the sweep, not the Ray worker's argv
    folder = Path(root) / t["folder"]
    mod = jobs.module(job)
    cfg = from_dict(mod.Config, t["config"])
    status = runfolder.read_status(folder) or {}
    resume = mod.RESUMABLE and status.get("state") in ("interrupted", "running") and (folder / "config.json").exists()
    opts = jobs.RunOptions(out=str(folder), resume=resume, force=not resume, rrd=rrd, quiet=True)
    summary = jobs.launch(job, cfg, opts)
    if job == "reproduce":
        summary = {"grids": summary["grids"]}
    import ray

    metrics = {k: float(v) for k, v in headline(job, summary).items() if isinstance(v, (int, float))}
    tune.report({**metrics, "node_id": ray.get_runtime_context().get_node_id()})


def main(name: str, argv: list[str]) -> int:
    try:
        opts = tyro.cli(SweepOptions, args=argv, prog="warp-sro sweep",
                        description=__doc__.split("\n\n")[0])
    except SystemExit as err:
        return int(err.code or 0)
    try:
        results = sweep(opts)
    except interrupts.Interrupted as err:
        print(f"warp-sro sweep: {err.message}", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, OSError) as err:
        print(f"warp-sro sweep: error: {err}", file=sys.stderr)
        return 2
    return 0 if all(r["status"] == "complete" for r in results) else 1


def sweep(opts: SweepOptions) -> list[dict]:
    """Run (or continue) a sweep; returns the rows of results.csv."""
    if isinstance(opts.spec, str) and not Path(opts.spec).exists():
        from warp_sro import studies

        if opts.spec in studies.NAMES:  # a study shipped with the package: `warp-sro sweep tie_cap`
            opts = dataclasses.replace(opts, spec=studies.path(opts.spec))
    spec = load_file(opts.spec, run_config=False) if not isinstance(opts.spec, dict) else opts.spec
    spec = with_settings(spec, opts.set)
    job, base, trials, prepared = plan(spec, opts.device)
    name = spec.get("name") or Path(str(opts.spec)).stem
    out = Path(opts.out or f"runs/sweep-{name}").resolve()
    record = {"job": job, "spec": spec, "device": opts.device}
    existing = out / "sweep.json"
    mode = "new"
    if existing.exists():
        then = json.loads(existing.read_text())
        if then.get("spec") == spec and then.get("device") == opts.device:
            mode = "resume"
        elif not opts.force:
            raise runfolder.RunFolderError(f"{out} holds a sweep of another spec; pass --force to move it aside, or "
                                       "choose another --out")
        else:
            mode = "force"
    t0 = time.perf_counter()
    with runfolder.RunFolder(out, "sweep", mode) as folder:
        if mode != "resume":
            folder.start({**record, "trials": [dataclasses.asdict(t) for t in trials]})
        files.write_json(out / "sweep.json", {**record, "trials": [dataclasses.asdict(t) for t in trials]})
        todo = [t for t in trials if (runfolder.read_status(out / t.folder) or {}).get("state") != "complete"]
        kept = len(trials) - len(todo)
        if not opts.quiet:
            print(f"sweep {name}: {len(trials)} trials of {job}; {kept} finished earlier, {len(todo)} to run")
        errors = {}
        if todo:
            errors = _tune(job, todo, prepared, out, spec, opts)
        rows = _results(job, trials, out, errors)
        files.write_text(out / "results.csv", _csv(rows))
        files.write_json(out / "sweep.json", {**record, "trials": [{**dataclasses.asdict(t), "status": r["status"],
                                                                    "error": r["error"]}
                                                                   for t, r in zip(trials, rows)],
                                              "seconds": time.perf_counter() - t0, "address": opts.address})
    if not opts.quiet:
        failed = [r for r in rows if r["status"] != "complete"]
        print(f"sweep {name}: {len(rows) - len(failed)} of {len(rows)} trials complete in "
              f"{time.perf_counter() - t0:.1f} s; wrote {out / 'results.csv'}")
        for r in failed:
            print(f"  {r['trial']}: {r['status']}: {r['error']}")
    return rows


def _tune(job, todo, prepared, out: Path, spec, opts: SweepOptions) -> dict:
    """Run the trials on Ray Tune; returns {trial: error} for trials that raised."""
    import os

    import ray
    from ray import tune

    # Tune's newer console output prints its tables at any verbosity; the sweep prints its own lines
    # (and --quiet none), so the classic output, silent at verbose=0, is asked for.
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    # Tune's per-trial JSON/CSV/TensorBoard result logs: the trial folders and results.csv hold the
    # results, and the loggers cost about 0.15 s a trial.
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    started = False
    if not ray.is_initialized():
        kw = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR")
        if opts.address:
            ray.init(address=opts.address, **kw)
        else:
            ray.init(num_cpus=opts.cpus, **kw)
        started = True
    try:
        device = next(iter(prepared.values())).device
        res = resources(spec, device)
        check_fits(res, ray.cluster_resources())
        table = {t.name: {"folder": t.folder, "config": to_dict(prepared[t.name].cfg),
                          "command": f"{runfolder.command_line()}  # trial {t.name}"} for t in todo}
        trainable = tune.with_resources(
            tune.with_parameters(run_trial, job=job, trials=table, root=str(out), rrd=opts.rrd), res)
        tuner = tune.Tuner(
            trainable,
            param_space={"trial": tune.grid_search([t.name for t in todo])},
            tune_config=tune.TuneConfig(max_concurrent_trials=opts.max_concurrent, reuse_actors=True,
                                        trial_dirname_creator=lambda tr: tr.config["trial"][:120]),
            run_config=tune.RunConfig(name="tune", storage_path=str(out / "ray"), verbose=0, log_to_file=True,
                                      failure_config=tune.FailureConfig(max_failures=0)))
        grid = tuner.fit()
        errors = {}
        for r in grid:
            if r.error is not None:
                errors[r.config["trial"]] = f"{type(r.error).__name__}: {str(r.error).strip().splitlines()[-1]}"
            elif r.metrics:
                files.write_json(out / table[r.config["trial"]]["folder"] / "ray_node.json",
                                 {"node_id": r.metrics.get("node_id")})
        return errors
    finally:
        if started:
            ray.shutdown()


def _results(job, trials, out: Path, errors: dict) -> list[dict]:
    rows = []
    for t in trials:
        folder = out / t.folder
        status = runfolder.read_status(folder) or {}
        state = status.get("state", "not run")
        summary = _trial_summary(job, folder) if state == "complete" else None
        error = errors.get(t.name) or (status.get("reason") if state != "complete" else "") or ""
        row = {"trial": t.name, "status": state if not (state == "complete" and summary is None) else "failed",
               "error": error, "folder": t.folder}
        row.update({f"override.{k}": v for k, v in t.overrides.items()})
        node = folder / "ray_node.json"
        row["node"] = json.loads(node.read_text())["node_id"][:12] if node.exists() else ""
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
