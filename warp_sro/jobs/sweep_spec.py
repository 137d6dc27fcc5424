"""A sweep spec read and checked: its trials (the grid's product, crossed with each zip block and the
variants), ``--set`` changes to its base config (refused on an axis), its map files read from the
spec's folder, its resources, and each trial's config validated by its job before anything runs
(``warp-sro sweep`` itself is ``warp_sro.jobs.sweep``)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path

from warp_sro import gridworld, jobs
from warp_sro.config import ConfigError, from_dict, with_overrides

SPEC_KEYS = {"job", "name", "config", "grid", "zip", "variants", "resources"}


RESOURCES = {"cpu": "the CPUs each trial asks of Ray", "gpu": "the share of a GPU each GPU trial asks of Ray"}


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


def axes(spec: dict) -> dict[str, str]:
    """The spec's axes: dotted name -> where the spec sets it (``[grid] k = [2, 4]``)."""
    out = {}
    for key, values in (spec.get("grid") or {}).items():
        out.setdefault(key, f"[grid] {key} = {json.dumps(values)}")
    zips = spec.get("zip") or []
    for block in [zips] if isinstance(zips, dict) else zips:
        for key, values in (block.items() if isinstance(block, dict) else ()):
            out.setdefault(key, f"[[zip]] {key} = {json.dumps(values)}")
    variants = spec.get("variants") or []
    for table in variants if isinstance(variants, list) else ():
        for key, value in (table.items() if isinstance(table, dict) else ()):
            out.setdefault(key, f"[[variants]] {key} = {json.dumps(value)}")
    return out


def with_settings(spec: dict, settings) -> dict:
    """The spec with KEY=VALUE changes to its base config (``--set pairs=100 --set sr.gamma=0.9``;
    a value is read as TOML, else kept as a string); the changed spec is what sweep.json records.
    A KEY that is an axis of the spec, or a table holding one, is refused (the axis would win)."""
    import copy

    import tomllib

    spec = copy.deepcopy(spec)
    varied = axes(spec)
    for item in settings:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError("--set", item, "write KEY=VALUE, e.g. --set pairs=100")
        for axis, where in varied.items():
            if axis == key.strip() or axis.startswith(key.strip() + ".") or key.strip().startswith(axis + "."):
                raise ValueError(f"--set {item}: {axis} is an axis of the sweep ({where}); change its values in "
                                 "the spec, or take it out of the axes to set it for every trial")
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


def map_file(value: str, root: Path) -> str:
    """A map setting of a trial: a map name (grid-1, open-N, ...) as it is; a map file as an
    absolute path, a relative one read from ``root`` (the spec's folder); a missing file refused."""
    if value in gridworld.BUILTIN_MAPS:
        return value
    path = Path(value).expanduser()
    if not path.is_absolute():
        if value.startswith("open-") and not (root / path).exists():
            return value
        path = root / path
    if not path.is_file():
        raise ConfigError("env", value, f"no map file {path} (a relative map path is read from the spec's folder, "
                                        f"{root}); name a map file that exists, or one of "
                                        f"{', '.join(gridworld.BUILTIN_MAPS)}, open-N")
    return str(path)


def plan(spec: dict, device: str | None = None, root: str | Path | None = None):
    """(job, base config, trials, prepared configs), everything validated before anything runs:
    an unknown field or a bad value names the field and the trial. Relative map paths are read
    from ``root`` (the spec's folder; default: the working folder)."""
    root = Path(root if root is not None else Path.cwd()).resolve()

    unknown = set(spec) - SPEC_KEYS
    if unknown:
        raise ConfigError(sorted(unknown)[0], spec[sorted(unknown)[0]],
                          f"unknown key of a sweep spec; a spec has {', '.join(sorted(SPEC_KEYS))}")
    job = spec.get("job")
    if job not in jobs.JOBS:
        raise ConfigError("job", job, f"choose one of {', '.join(jobs.JOBS)}")
    mod = jobs.get(job)
    base = from_dict(mod.config, spec.get("config", {}) or {}, "config")
    if device is not None:
        base = dataclasses.replace(base, device=device)
    trials, prepared = [], {}
    for overrides in expand(spec):
        name = ",".join(f"{k}={slug(v)}" for k, v in overrides.items()) or "base"
        try:
            cfg = with_overrides(base, overrides)
            if isinstance(getattr(cfg, "env", None), str):
                cfg = dataclasses.replace(cfg, env=map_file(cfg.env, root))
            prepared[name] = mod.prepare(cfg)
        except ValueError as err:
            raise ValueError(f"trial {name}: {err}") from None
        trials.append(Trial(name, overrides, f"trials/{name}"))
    if len({t.name for t in trials}) != len(trials):
        raise ValueError("two trials have the same overrides: an axis repeats a value")
    return job, base, trials, prepared


def resources(spec: dict, device: str) -> dict:
    """A trial's Ray resources: the spec's [resources] (default 1 CPU, and 0.25 GPU for GPU
    trials); a GPU share applies to GPU trials only, so one spec serves --device cpu and cuda.
    Each is a finite number > 0 (checked for both devices); other names are refused."""
    res = spec.get("resources", {}) or {}
    if not isinstance(res, dict):
        raise ConfigError("resources", res, "a table of a trial's resources: [resources] cpu = 1, gpu = 0.25")
    for key, value in res.items():
        if key not in RESOURCES:
            raise ConfigError(f"resources.{key}", value,
                              f"unknown resource; a trial's resources are {', '.join(RESOURCES)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise ConfigError(f"resources.{key}", value, f"must be a finite number > 0 ({RESOURCES[key]})")
    res = dict(res)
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
