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

import numpy as np

from warp_sro import jobs
from warp_sro.base.config import ConfigError, check_int, from_dict, with_overrides
from warp_sro.tabular import gridworld

SPEC_KEYS = {"job", "name", "config", "grid", "zip", "variants", "space", "resources", "scheduler", "search"}


# The shape of each part of a spec: (a test of the value, what it should be).
SHAPES = {
    "grid": (lambda v: isinstance(v, dict), "a table of axes: [grid] k = [2, 4]"),
    "zip": (lambda v: isinstance(v, dict) or (isinstance(v, list) and all(isinstance(b, dict) for b in v)),
            "tables of axes zipped together: [[zip]] k = [2, 4] and e = [5, 10]"),
    "variants": (lambda v: isinstance(v, list) and all(isinstance(b, dict) for b in v),
                 "a list of tables of overrides ([[variants]] in TOML)"),
    "config": (lambda v: isinstance(v, dict), "a table of the job's settings: [config] pairs = 100"),
    "space": (lambda v: isinstance(v, dict), "a table of axes: [space] \"sr.lr\" = {loguniform = [0.01, 0.5]}"),
    "resources": (lambda v: isinstance(v, dict), "a table: [resources] cpu = 1"),
    "scheduler": (lambda v: isinstance(v, dict), "a table: [scheduler] type = \"asha\""),
    "search": (lambda v: isinstance(v, dict), "a table: [search] type = \"random\""),
}


def check_shape(spec, where="the spec") -> dict:
    """Refuse a spec whose parts are not the tables and lists they must be, naming the part."""
    if not isinstance(spec, dict):
        raise ConfigError("spec", type(spec).__name__, f"{where} holds a {type(spec).__name__}; a sweep spec is a table: "
                          "job = \"evaluate\", [config], [grid], [[zip]], [[variants]], [space], [search]")
    for key, (ok, what) in SHAPES.items():
        if spec.get(key) is not None and not ok(spec[key]):
            raise ConfigError(key, spec[key], what)
    return spec


RESOURCES = {"cpu": "the CPUs each trial asks of Ray", "gpu": "the share of a GPU each GPU trial asks of Ray"}


@dataclasses.dataclass
class Trial:
    name: str
    overrides: dict
    folder: str


MAX_TRIALS = 10_000  # trials one sweep plans at most (each is a folder and a Ray trial)


def slug(value) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return "".join(c if c.isalnum() or c in "-._" else "_" for c in text)


def expand(spec: dict) -> list[dict]:
    """The overrides of every trial: the grid's product, crossed with each zip block's rows."""
    check_shape(spec)
    grid = spec.get("grid", {}) or {}
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise ConfigError(f"grid.{k}", v, "an axis is a non-empty list of values")
    zips = spec.get("zip", []) or []
    if isinstance(zips, dict):
        zips = [zips]
    count = math.prod(len(v) for v in grid.values())
    for block in zips:
        count *= max((len(v) for v in block.values() if isinstance(v, list)), default=1)
    if count > MAX_TRIALS:
        raise ConfigError("grid", {k: len(v) for k, v in grid.items()}, f"{count:,} trials; a sweep holds at most "
                          f"{MAX_TRIALS:,} (split it, or draw fewer with a [space] and a random [search])")
    points = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())] if grid else [{}]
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
    space = spec.get("space") or {}
    for key, value in (space.items() if isinstance(space, dict) else ()):
        out.setdefault(key, f"[space] {key} = {json.dumps(value)}")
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
    check_shape(spec)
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
    for overrides in drawn(spec, expand(spec)):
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
        twice = next(t.name for t in trials if [u.name for u in trials].count(t.name) > 1)
        raise ValueError(f"two trials have the same overrides ({twice}): an axis repeats a value"
                         + (", or two draws of [space] are the same (a space of few choices repeats: list them "
                            "in [grid] instead, or widen the space)" if spec.get("space") else ""))
    trials = trials if spec.get("space") else searched(spec, trials)
    prepared = {t.name: prepared[t.name] for t in trials}
    scheduler(spec, job, prepared)  # checked here, with the trials it will compare
    return job, base, trials, prepared


# ---------------------------------------------------------------- schedulers and search

# [scheduler] type -> {key: what it is}; every type takes metric and mode.
SCHEDULERS = {
    "fifo": {},
    "asha": {"grace_period": "evaluations a trial runs before it may be stopped (default 1)",
             "max_t": "evaluations after which every trial stops (default: the trials' evals)",
             "reduction_factor": "the share 1/reduction_factor of trials kept at each rung (default 2)",
             "brackets": "ASHA's brackets (default 1)"},
    "median": {"grace_period": "evaluations a trial runs before it may be stopped (default 1)",
               "min_samples_required": "trials that must have reached an evaluation before one is stopped (default 3)"},
}
SEARCHES = {"grid": {}, "random": {"samples": "how many of the spec's trials run, drawn without repetition "
                                              "(with [space]: how many points are drawn from it)",
                                   "seed": "the draw's seed (default 0)"}}
# [space] axis = {kind = [arguments]}: Ray Tune's sampling domain of that name, and its arguments
SPACE = {"uniform": "[low, high]: a float drawn uniformly",
         "loguniform": "[low, high] with 0 < low: a float drawn uniformly in log space",
         "randint": "[low, high], integers: an integer low <= n < high",
         "choice": "[a, b, ...]: one of the values"}
SIGNIFICANT = 4  # a float drawn from [space] is kept to 4 significant digits (its trial's name is its value)


def _typed(section: str, table, types: dict, default: str) -> tuple[str, dict]:
    if not isinstance(table, dict):
        raise ConfigError(section, table, f"a table: [{section}] type = \"{default}\", ...")
    kind = table.get("type", default)
    if kind not in types:
        raise ConfigError(f"{section}.type", kind, f"choose one of {', '.join(types)}")
    return kind, {k: v for k, v in table.items() if k != "type"}


def _search(spec: dict) -> tuple[str, dict]:
    """The [search] table's type and keys, an unknown key refused naming the keys its type takes."""
    kind, keys = _typed("search", spec.get("search") or {}, SEARCHES, "grid")
    for k, v in keys.items():
        if k not in SEARCHES[kind]:
            raise ConfigError(f"search.{k}", v, f"unknown key of a {kind} search; it takes "
                              f"{', '.join(['type', *SEARCHES[kind]])}")
    return kind, keys


def _domain(axis: str, table):
    """The Tune domain of one [space] axis (``{loguniform = [0.01, 0.5]}``), checked."""
    from ray import tune

    forms = "; ".join(f"{{{k} = {what.split(':')[0]}}} ({what.split(': ')[1]})" for k, what in SPACE.items())
    if not isinstance(table, dict) or len(table) != 1 or next(iter(table)) not in SPACE:
        raise ConfigError(f"space.{axis}", table, f"an axis of the space is one of {forms}")
    kind, args = next(iter(table.items()))
    if not isinstance(args, list) or not args:
        raise ConfigError(f"space.{axis}.{kind}", args, f"a list: {SPACE[kind]}")
    if kind == "choice":
        return tune.choice(args)
    numbers = len(args) == 2 and all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)
    if not numbers or not args[0] < args[1] or (kind == "loguniform" and args[0] <= 0) \
            or (kind == "randint" and not all(isinstance(a, int) for a in args)):
        raise ConfigError(f"space.{axis}.{kind}", args, SPACE[kind])
    return getattr(tune, kind)(*args)


def drawn(spec: dict, points: list[dict]) -> list[dict]:
    """The points of a sweep: ``points`` (grid, zip, variants) as they are, or, with a [space],
    ``[search] samples`` draws from it, each crossed with every point (as Tune's random search
    crosses its samples with a grid). The draws are Ray Tune's sampling domains (``tune.uniform``,
    ``tune.loguniform``, ``tune.randint``, ``tune.choice``) fed by NumPy's ``RandomState(seed)``,
    so the same spec draws the same trials: rerunning a sweep finds its trial folders."""
    space = spec.get("space")
    if not space:
        return points
    if not isinstance(space, dict):
        raise ConfigError("space", space, "a table of axes: [space] \"sr.lr\" = {loguniform = [0.01, 0.5]}")
    fixed = set(axes({**spec, "space": None}))
    for axis in space:
        if axis in fixed:
            raise ConfigError(f"space.{axis}", space[axis], f"{axis} is an axis of the grid too; "
                              "name it in one of [grid], [[zip]], [[variants]] and [space]")
    domains = {axis: _domain(axis, table) for axis, table in space.items()}
    kind, keys = _search(spec)
    if kind != "random" or "samples" not in keys:
        raise ConfigError("search", spec.get("search"), "a [space] is drawn by a random search: "
                          "[search] type = \"random\", samples = N (the points drawn), seed = S")
    check_int("search.samples", keys["samples"], 1, max(1, MAX_TRIALS // max(len(points), 1)),
              hint=f" (a sweep holds at most {MAX_TRIALS:,} trials; each draw is crossed with {len(points)} grid point(s))")
    check_int("search.seed", keys.get("seed", 0), 0)
    rng = np.random.RandomState(keys.get("seed", 0))
    out = []
    for _ in range(keys["samples"]):
        draw = {}
        for axis, domain in domains.items():
            v = domain.sample(random_state=rng)
            v = v.item() if isinstance(v, np.generic) else v
            draw[axis] = float(f"{v:.{SIGNIFICANT}g}") if isinstance(v, float) else v
        out += [{**p, **draw} for p in points]
    return out


def searched(spec: dict, trials: list) -> list:
    """The trials that run: every one ([search] type = "grid", the default), or ``samples`` of
    them drawn at random with ``seed`` (type = "random"), in the order drawn."""
    kind, keys = _search(spec)
    if kind == "grid":
        return trials
    import random

    if "samples" not in keys:
        raise ConfigError("search.samples", None, f"a random search names how many trials run (1 to {len(trials)})")
    check_int("search.samples", keys["samples"], 1, len(trials), hint=f" (the spec has {len(trials)} trials)")
    check_int("search.seed", keys.get("seed", 0), 0)
    return random.Random(keys.get("seed", 0)).sample(trials, keys["samples"])


def reported(job: str, prepared: dict) -> tuple[set, int]:
    """(the metric names every trial reports after each evaluation, the most evaluations of a
    trial); evaluate: per method, reproduce: per grid and method; other jobs report only at the end."""
    names, most = None, 0
    for p in prepared.values():
        inside = jobs.get(job).grids_inside
        grids = {f"{g}.": gp.cfg for g, gp in p.grids.items()} if inside else {"": p.cfg}
        mine = {f"{pre}{m}.{key}" for pre, c in grids.items() for m in c.methods for key in ("auc", "first", "last")}
        names = mine if names is None else names & mine
        most = max(most, *(c.evals * (len(grids) if inside else 1) for c in grids.values()))
    return names or set(), most


def default_metric(names) -> str | None:
    """A scheduler's metric where the spec names none: the LAST mean return (not the AUC so far,
    which stops a trial that learns late however well it ends) of SR-AE, the paper's method, else
    of the first method; a reproduce trial's on its last grid (the largest of the paper's)."""
    last = sorted(n for n in names if n.endswith(".last"))
    if not last:
        return None
    grids = sorted({n.rsplit(".", 2)[0] for n in last if n.count(".") == 2})
    prefix = f"{grids[-1]}." if grids else ""
    mine = [n for n in last if n.startswith(prefix) and n.count(".") == prefix.count(".") + 1]
    return f"{prefix}sr-ae.last" if f"{prefix}sr-ae.last" in mine else (mine or last)[0]


def scheduler(spec: dict, job: str, prepared: dict):
    """The spec's [scheduler], checked: (type, metric, mode, settings) or None without one. Its
    time is ``evals``, the evaluations a trial has reported (a reproduce trial: over its grids)."""
    if spec.get("scheduler") is None:
        return None
    kind, keys = _typed("scheduler", spec["scheduler"], SCHEDULERS, "asha")
    for k, v in keys.items():
        if k not in ("metric", "mode", *SCHEDULERS[kind]):
            raise ConfigError(f"scheduler.{k}", v, f"unknown key of the {kind} scheduler; it takes "
                              f"{', '.join(['type', 'metric', 'mode', *SCHEDULERS[kind]])}")
    if kind == "fifo":
        return kind, None, None, {}
    if job not in ("evaluate", "reproduce"):
        raise ConfigError("scheduler.type", kind, f"a {job} trial reports once, at its end, so no scheduler can "
                          "stop it early; schedulers are for evaluate and reproduce sweeps (or type = \"fifo\")")
    names, most = reported(job, prepared)
    metric = keys.pop("metric", None) or default_metric(names)
    if metric not in names:
        raise ConfigError("scheduler.metric", metric, "a number every trial reports after each evaluation; choose "
                          f"one of {', '.join(sorted(names))}")
    mode = keys.pop("mode", "max")
    if mode not in ("max", "min"):
        raise ConfigError("scheduler.mode", mode, "choose max (a larger metric is better) or min")
    for k, v in keys.items():
        check_int(f"scheduler.{k}", v, 2 if k == "reduction_factor" else 1, hint=f" ({SCHEDULERS[kind][k]})")
    if kind == "asha":
        keys.setdefault("max_t", most)
        if keys.get("grace_period", 1) > keys["max_t"]:
            raise ConfigError("scheduler.grace_period", keys["grace_period"],
                              f"at most max_t = {keys['max_t']} (the evaluations after which every trial stops)")
    return kind, metric, mode, keys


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
    """The numbers of a trial's summary that go into results.csv (flat names): its job's
    ``Job.headline``."""
    fn = jobs.get(job).headline
    return fn(summary) if fn is not None else {}
