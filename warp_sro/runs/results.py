"""Reading what runs and sweeps wrote, in one place, with one rule for each kind of folder:

- a run folder holds ``config.json`` ({"job", "config", ...}); its state is status.json's; its
  results are ``summary.json`` (a subgoals run: ``subgoals.json``);
- a reproduce run's grid is a run folder inside it, finished when it holds ``summary.json``;
- a sweep folder holds ``sweep.json`` ({"job", "spec", "trials": [...]}); a trial's folder is the
  first of the places sweep.json names that holds ``config.json``;
- ``curves.csv``: rows ``method, seed, eval, step, return``, every method with every seed at every
  evaluation.
- ``returns.npz`` (evaluate runs and reproduce grids of this version on): every learner's greedy
  return, ``returns`` float32 (evals, methods, seeds, pairs), with ``methods``, ``steps``, ``seeds``,
  ``starts``, ``goals`` (``read_returns``); runs without one are read from curves.csv alone.

Every refusal is a ``ResultsError`` whose message names the path, what is missing or damaged and
what to do.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import re
from pathlib import Path

import numpy as np

from warp_sro.base.config import from_dict
from warp_sro.runs import files, runfolder
from warp_sro.tabular import gridworld


class ResultsError(ValueError):
    """A run, sweep or file that cannot be read as what it should be; the message says which and why."""


# Files that stand for the run or sweep folder holding them when named on a command line.
FOLDER_FILES = ("config.json", "sweep.json", "summary.json", "status.json", "subgoals.json")
CURVES_HEADER = ("method", "seed", "eval", "step", "return")


def read_json(path, what: str) -> dict:
    """A JSON object, or a ResultsError naming the file and what it should have been."""
    return files.read_json(Path(path), what, ResultsError)


def is_run(p) -> bool:
    """Whether folder ``p`` holds a run (a config.json)."""
    return (Path(p) / "config.json").is_file()


def is_sweep(p) -> bool:
    """Whether folder ``p`` holds a sweep (a sweep.json)."""
    return (Path(p) / "sweep.json").is_file()


def state(folder) -> str | None:
    """status.json's state ("running", "interrupted", "complete", "failed"), None without one."""
    s = runfolder.read_status(Path(folder))
    return s.get("state") if isinstance(s, dict) else None


def _listing(p: Path, holds, what: str) -> str:
    inside = sorted(q.name for q in p.iterdir() if q.is_dir() and holds(q))
    return (f"; it holds {what}: {', '.join(inside[:8])}{', ...' if len(inside) > 8 else ''} (name them, e.g. {p}/*)"
            if inside else "")


def folder(path) -> Path:
    """``path`` as a run or sweep folder (a file of FOLDER_FILES stands for its folder)."""
    p = Path(path)
    if not p.exists():
        raise ResultsError(f"{p}: no such file or folder")
    if p.is_file():
        if p.name in FOLDER_FILES:
            return p.parent if is_run(p.parent) or is_sweep(p.parent) else folder(p.parent)
        raise ResultsError(f"{p} is a file, not a run folder or a sweep folder")
    if not (is_run(p) or is_sweep(p)):
        hint = _listing(p, lambda q: is_run(q) or is_sweep(q), "these")
        raise ResultsError(f"{p} is not a run folder or a sweep folder: it has no config.json (a run of "
                           f"warp-sro JOB) and no sweep.json (a warp-sro sweep){hint}")
    return p


def sweep_folder(path) -> Path:
    """``path`` as a sweep folder (sweep.json named stands for its folder); a ResultsError says
    what the path is instead."""
    p = Path(path)
    if not p.exists():
        raise ResultsError(f"{p}: no such file or folder")
    if p.is_file():
        if p.name == "sweep.json":
            return p.parent
        raise ResultsError(f"{p} is a file, not a sweep folder (a folder written by warp-sro sweep SPEC, with "
                           f"sweep.json)")
    if not is_sweep(p):
        if is_run(p):
            what = (f": it is a run folder (warp-sro {_job(p) or '?'}), not a sweep; name the sweep folder that holds "
                    "its trials")
        else:
            what = _listing(p, is_sweep, "these sweeps")
        raise ResultsError(f"{p} is not a sweep folder: it has no sweep.json (warp-sro study reads the folders "
                           f"that warp-sro sweep SPEC writes){what}")
    return p


# ---------------------------------------------------------------- runs


@dataclasses.dataclass
class Run:
    """A run folder's config.json and state."""

    folder: Path
    job: str
    config: dict  # config.json's "config" (nested, as the job's Config)
    record: dict  # the whole config.json (device, command line, versions)
    state: str | None  # status.json's


@dataclasses.dataclass
class Outcome:
    """The results of a run, or of one grid of a reproduce run."""

    grid: str  # the grid's folder name; "" for a run that is not a reproduce run
    folder: Path  # where its files are
    config: dict  # its config.json's "config" (a grid: the grid's own)
    summary: dict  # its results file


def _job(p: Path) -> str | None:
    try:
        job = read_json(p / "config.json", "a run's settings").get("job")
    except ResultsError:
        return None
    return job if isinstance(job, str) else None


def read_run(p) -> Run:
    """The run in folder ``p``, or a ResultsError (no config.json, or not a warp-sro run's)."""
    p = Path(p)
    rec = read_json(p / "config.json", "a run's settings")
    job, cfg = rec.get("job"), rec.get("config")
    if not isinstance(job, str) or not isinstance(cfg, dict):
        raise ResultsError(f"{p}/config.json is not a warp-sro run's config.json (it has no \"job\" and \"config\")")
    return Run(p, job, cfg, rec, state(p))


def unfinished(run: Run) -> str:
    """Why a run has no results, and what to do."""
    s = run.state or "unknown"
    if s in ("interrupted", "running"):
        return f"the run is {s}; continue it with warp-sro {run.job} --resume --out {run.folder}, or leave it out"
    if s == "complete":
        return (f"the run is complete but the file is gone; rerun it: warp-sro {run.job} --config "
                f"{run.folder}/config.json --out NEW_FOLDER")
    return f"the run is {s}"


def read_results(run: Run, name: str = "summary.json") -> dict:
    """The run's results file ``name`` (its job's ``Job.results``)."""
    if not (run.folder / name).is_file():
        raise ResultsError(f"{run.folder}: no {name} ({unfinished(run)})")
    return read_json(run.folder / name, "results")


def grids(run: Run) -> tuple[list[str], list[str]]:
    """A reproduce run's grids: (finished ones, in the config's order; the others). Its grids: the
    config's "grids", or (without) the run folders inside it."""
    named = [str(g) for g in run.config.get("grids") or []] or sorted(
        q.name for q in run.folder.iterdir() if is_run(q))
    done = [g for g in named if is_run(run.folder / g) and (run.folder / g / "summary.json").is_file()]
    return done, [g for g in named if g not in done]


def outcomes(run: Run, name: str = "summary.json", grids_inside: bool = False) -> tuple[list[Outcome], list[str]]:
    """The results of a run (its results file ``name``): one Outcome; a run whose folder holds a run
    per grid (``grids_inside``: reproduce): one per finished grid, and the names of the unfinished
    ones. A run with none raises a ResultsError that says why. ``warp_sro.jobs.reads(run.job)`` gives
    both from the job's record."""
    if not grids_inside:
        return [Outcome("", run.folder, run.config, read_results(run, name))], []
    done, missing = grids(run)
    if not done:
        raise ResultsError(f"{run.folder}: a reproduce run with no finished grid (no {run.folder / missing[0]}/"
                           f"summary.json) ({unfinished(run)})" if missing else
                           f"{run.folder}: a reproduce run with no grid folder")
    found = []
    for g in done:
        grid = read_run(run.folder / g)
        found.append(Outcome(g, grid.folder, grid.config, read_json(grid.folder / "summary.json", "a grid's results")))
    return found, missing


def wall_time(p) -> float | None:
    """The total wall time a run's report.md gives ("Total wall time: X s"), None without one."""
    report = Path(p) / "report.md"
    m = re.search(r"Total wall time: ([0-9.eE+-]+) s", report.read_text()) if report.is_file() else None
    return float(m.group(1)) if m else None




# ---------------------------------------------------------------- sweeps


@dataclasses.dataclass
class Trial:
    """One trial of a sweep: its name, overrides, run folder, status and error."""

    name: str
    overrides: dict
    folder: Path  # trial_folder's
    status: str  # sweep.json's; the folder's status.json's where the trial ran since; "not run" without either
    error: str  # sweep.json's error of a failed trial ("" without one)

    @property
    def left_out(self) -> str:
        """Why an incomplete trial is left out: "trial NAME left out (STATUS: ERROR)"."""
        return f"trial {self.name} left out ({self.status}{': ' + self.error if self.error else ''})"


@dataclasses.dataclass
class Sweep:
    """A sweep folder as read: its job, spec, device, wall time and trials."""

    folder: Path
    job: str | None
    spec: dict
    seconds: object  # sweep.json's wall time of the last `warp-sro sweep` (a number, or None)
    device: object
    trials: list[Trial]


def trial_folder(sweep: Path, trial: dict) -> Path:
    """The folder of a trial of sweep.json: the first of the places it names (its "folder":
    absolute, or relative to the sweep, to the working folder, or under the sweep's trials/; then
    trials/NAME) that holds config.json; none does: the first place."""
    where, tries = trial.get("folder"), []
    if where:
        w = Path(where)
        tries += [w] if w.is_absolute() else [sweep / w, w, sweep / "trials" / w.name]
    tries.append(sweep / "trials" / str(trial.get("name", "")))
    return next((t for t in tries if is_run(t)), tries[0])


def read_sweep(path) -> Sweep:
    """The sweep folder ``path`` (or its sweep.json): its record and trials."""
    p = sweep_folder(path)
    sw = read_json(p / "sweep.json", "a sweep's trials")
    if not isinstance(sw.get("trials"), list):
        raise ResultsError(f"{p}/sweep.json has no \"trials\" list (is it a warp-sro sweep's?)")
    trials = []
    for i, t in enumerate(sw["trials"]):
        t = t if isinstance(t, dict) else {}
        where = trial_folder(p, t)
        status, now = t.get("status"), state(where)
        status = (now if status == "complete" and now not in (None, "complete") else status) or now or "not run"
        trials.append(Trial(str(t.get("name", f"trial-{i}")), t.get("overrides") or {}, where, status,
                            str(t.get("error") or "")))
    spec = sw.get("spec") if isinstance(sw.get("spec"), dict) else {}
    return Sweep(p, sw.get("job"), spec, sw.get("seconds"), sw.get("device"), trials)


# ---------------------------------------------------------------- curves.csv


def _fix(path: Path) -> str:
    """What to do about a damaged file of the run that holds ``path``."""
    run, job = path.parent, _job(path.parent)
    if job is not None and _job(run.parent) is not None:  # a grid's run inside a reproduce run: redo that one
        run, job = run.parent, _job(run.parent)
    if job is None:
        return "rerun the job that wrote it, or continue an interrupted run with --resume"
    return (f"rerun the run (warp-sro {job} --config {run}/config.json --out NEW_FOLDER) or, if it was interrupted, "
            f"continue it (warp-sro {job} --resume --out {run})")


def read_curves(path, methods=()) -> dict:
    """curves.csv -> {method: (steps (n,), returns (seeds, n))}, or a ResultsError naming the file,
    the line and what to do where the file is cut short or damaged: a row without its line end or
    with fields missing, a field that is not a number, a (method, seed, eval) missing or repeated,
    one of ``methods`` (those the run's config names) without rows."""
    path = Path(path)
    try:
        text = path.read_bytes().decode()
    except UnicodeDecodeError:
        raise ResultsError(f"{path} is damaged (not text); {_fix(path)}") from None

    def damaged(line, why):
        return ResultsError(f"{path}, line {line}: {why}; the file is cut short or damaged: {_fix(path)}")

    if not text:
        raise damaged(1, "the file is empty (no header)")
    reader = csv.reader(io.StringIO(text, newline=""))
    header = next(reader, None)
    lacking = [c for c in CURVES_HEADER if c not in (header or [])]
    if lacking:
        raise damaged(1, f"the header lacks {', '.join(lacking)} (it should be {','.join(CURVES_HEADER)})")
    col = {c: header.index(c) for c in CURVES_HEADER}
    cut = None if text.endswith(("\n", "\r")) else text.count("\n") + 1  # the last line, when it has no line end
    cells, steps, last = {}, {}, 1  # (method, seed, eval) -> return; eval -> step
    for row in reader:
        last = reader.line_num
        if not row:
            continue
        if last == cut:
            raise damaged(last, f"the last row ({','.join(row)!r}) has no line end")
        if len(row) != len(header):
            raise damaged(last, f"{len(row)} fields where the header has {len(header)} ({','.join(row)!r})")
        try:
            m, seed, ev, step = row[col["method"]], int(row[col["seed"]]), int(row[col["eval"]]), int(row[col["step"]])
            ret = float(row[col["return"]])
        except ValueError:
            raise damaged(last, f"a seed, eval, step or return that is not a number ({','.join(row)!r})") from None
        if (m, seed, ev) in cells:
            raise damaged(last, f"a second row of {m}, seed {seed}, eval {ev}")
        if steps.setdefault(ev, step) != step:
            raise damaged(last, f"eval {ev} at step {step}, where an earlier row has step {steps[ev]}")
        cells[(m, seed, ev)] = ret
    if methods and not cells:
        raise ResultsError(f"{path}: no rows yet (the run finished no evaluation), nothing to draw from")
    seeds, evals = sorted({k[1] for k in cells}), sorted(steps)
    out = {}
    for m in dict.fromkeys(k[0] for k in cells):
        y = np.full((len(seeds), len(evals)), np.nan)
        for a, s in enumerate(seeds):
            for b, ev in enumerate(evals):
                if (m, s, ev) not in cells:
                    raise damaged(last, f"the file ends without a row of {m}, seed {s}, eval {ev} (every method "
                                        "has a row for every seed at every evaluation)")
                y[a, b] = cells[(m, s, ev)]
        out[m] = (np.array([steps[ev] for ev in evals], dtype=np.int64), y)
    absent = [m for m in methods if m not in out]
    if absent:
        raise damaged(last, f"the file ends without rows of {', '.join(absent)} (config.json's methods)")
    return out


RETURNS_KEYS = ("returns", "methods", "steps", "seeds")


@dataclasses.dataclass
class Returns:
    """returns.npz: every learner's greedy return at every evaluation."""

    returns: np.ndarray  # float32 (evals, methods, seeds, pairs)
    methods: list[str]
    steps: np.ndarray  # int64 (evals,)
    seeds: np.ndarray  # int64 (seeds,)
    starts: np.ndarray | None = None  # int32 (seeds, pairs): state indices
    goals: np.ndarray | None = None

    def of(self, method: str) -> np.ndarray:
        """One method's returns: (evals, seeds, pairs)."""
        return self.returns[:, self.methods.index(method)]

    def auc(self, method: str) -> np.ndarray:
        """Each learner's AUC (the mean of its returns over the evaluations): (seeds, pairs)."""
        return self.of(method).astype(np.float64).mean(axis=0)

    def per_learner(self, method: str, key: str) -> np.ndarray:
        """Each learner's summary number ``key`` as summary.json's per-seed one is of their mean:
        "auc", "first" or "last" evaluation: (seeds, pairs)."""
        if key == "auc":
            return self.auc(method)
        return self.of(method)[{"first": 0, "last": -1}[key]].astype(np.float64)


def read_returns(path) -> Returns | None:
    """A run's returns.npz (``path``: the file or the folder holding it); None where there is none
    (a run of an earlier version, or unfinished); a ResultsError naming the file when it is damaged
    or its arrays do not agree."""
    path = Path(path)
    path = path / "returns.npz" if path.is_dir() else path
    if not path.is_file():
        return None
    try:
        d = files.load_npz(path, "the per-learner returns", _fix(path))
    except files.DamagedFile as err:
        raise ResultsError(str(err)) from None
    lacking = [k for k in RETURNS_KEYS if k not in d]
    r = d.get("returns")
    if lacking or r is None or r.ndim != 4 or r.shape[:3] != (d["steps"].size, d["methods"].size, d["seeds"].size):
        raise ResultsError(f"{path} is damaged (" + (f"no {', '.join(lacking)}" if lacking else
                           f"returns {getattr(r, 'shape', None)} do not match its steps, methods and seeds")
                           + f"); {_fix(path)}")
    out = Returns(r, [str(m) for m in d["methods"]], d["steps"], d["seeds"], d.get("starts"), d.get("goals"))
    if why := _returns_disagree(out, path.parent / "config.json"):
        raise ResultsError(f"{path} does not belong to its run ({why}); {_fix(path)}")
    return out


def _returns_disagree(r: Returns, config_path: Path) -> str:
    """Why returns.npz is not its run's (another run's file, or no return at all); "" when it is."""
    if r.returns.size and np.isnan(r.returns).all():
        return "every return is NaN"
    try:
        c = json.loads(config_path.read_text()).get("config", {})
    except (OSError, ValueError):
        return ""  # no config to check against (read_run reports a missing or damaged one)
    have = {"evals": r.returns.shape[0], "methods": r.methods, "seeds": r.returns.shape[2], "pairs": r.returns.shape[3]}
    return "; ".join(f"{k} {have[k]} where config.json has {c[k]}" for k in have
                     if k in c and (list(c[k]) if k == "methods" else c[k]) != have[k])


def pooled_curves(folders) -> dict:
    """{method: [(steps, per-seed returns (seeds, n))]} of the folders' curves.csv (those that have
    one), the seeds of runs with the same evaluation steps stacked."""
    out = {}
    for f in folders:
        if not (Path(f) / "curves.csv").is_file():
            continue
        for m, (x, y) in read_curves(Path(f) / "curves.csv").items():
            lines = out.setdefault(m, [])
            same = next((i for i, (x0, _) in enumerate(lines) if np.array_equal(x0, x)), None)
            if same is None:
                lines.append((x, y))
            else:
                lines[same] = (x, np.vstack([lines[same][1], y]))
    return out


# ---------------------------------------------------------------- redrawing a run's figures


def config_of(cls, run: "Run"):
    """The config of the run, strictly read; refused naming the file."""
    try:
        return from_dict(cls, run.config)
    except (ValueError, TypeError) as err:
        raise ResultsError(f"{run.folder}/config.json: {err} (written by another version of warp-sro?)") from None


def world_of(env: str, p: Path):
    """The map of the run in ``p``; refused naming it."""
    try:
        return gridworld.load(env)
    except (FileNotFoundError, ValueError, OSError) as err:
        raise ResultsError(f"{p}: cannot load its map {env!r} ({err})") from None


def states_of(world, cells) -> np.ndarray:
    """Grid cells [(row, col)] -> state indices."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    return world.state_index[cells[:, 0], cells[:, 1]].astype(np.int64)


def need(p: Path, *names: str):
    """Refuse a redraw whose run lacks one of the files ``names``."""
    for n in names:
        if not (p / n).is_file():
            raise ResultsError(f"{p}: no {n}, nothing to redraw from")


@dataclasses.dataclass
class SavedLearners:
    """learners.npz of an evaluate run (``--save-learners``): q (methods, seeds, pairs, nstate, 5 + K)
    float32 (Q over the 5 actions, then the options), the methods, starts and goals (seeds, pairs)."""

    q: np.ndarray
    methods: list
    starts: np.ndarray
    goals: np.ndarray

    def greedy(self, method: str) -> np.ndarray:
        """The greedy choice (ties to the lowest index) of every learner of ``method`` in every
        state: (seeds, pairs, nstate) int; c < 5 an action, 5 + k option k."""
        if method not in self.methods:
            raise ResultsError(f"learners.npz holds no learner of {method!r} (its methods: {', '.join(self.methods)})")
        return self.q[self.methods.index(method)].argmax(axis=-1)


def read_learners(path) -> SavedLearners:
    """An evaluate run's learners.npz (``path``: the file or its folder), or a ResultsError naming
    the file and what to do."""
    path = Path(path)
    path = path / "learners.npz" if path.is_dir() else path
    if not path.is_file():
        raise ResultsError(f"{path}: no learners.npz; run the evaluation with --save-learners")
    try:
        d = files.load_npz(path, "the learners' Q tables", f"rerun the evaluation with --save-learners ({_fix(path)})")
    except files.DamagedFile as err:
        raise ResultsError(str(err)) from None
    q = d.get("q")
    if q is None or q.ndim != 5 or "methods" not in d or q.shape[0] != d["methods"].size:
        raise ResultsError(f"{path} is damaged (its q and methods do not agree); {_fix(path)}")
    return SavedLearners(q, [str(m) for m in d["methods"]], d.get("starts"), d.get("goals"))

