"""Jobs: one module per ``warp-sro`` command, turning a config into a run folder.

A job module fills in one ``Job`` (its ``JOB``): the config dataclass (the single source of its
settings), ``prepare`` (validate and resolve: nothing is written before it passes), ``execute``
(the stages, into the run folder), its default folder, the files that hold its results, whether
it resumes and shards, earlier flag names, and how its figures are redrawn from its files.
``launch`` is the one place that validates, locks the folder, records config.json and handles
interrupts, so every job behaves alike; the command line (``warp_sro.cli``) is generated from the
config. A new job is one module plus its row in ``JOBS``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import importlib.util
import io
import json
import sys
import textwrap
from pathlib import Path
from typing import Annotated, Any, Callable

import tyro

from warp_sro.base.config import ConfigError, check_int, differences, flatten, from_dict, to_dict
from warp_sro.runs import interrupts, numbers, recording, runfolder, tracking

# command -> (module, help)
JOBS = {
    "subgoals": ("warp_sro.jobs.subgoals", "learn the SR, find sub-goals by k-means++ and learn their options"),
    "evaluate": ("warp_sro.jobs.evaluate", "SMDP Q-learning evaluation of the six methods (Figure 4c)"),
    "reproduce": ("warp_sro.jobs.reproduce", "the whole Figure 4: four grids, six methods, a report page"),
    "incremental": ("warp_sro.jobs.incremental", "Incremental Successor Options (Algorithm 1, Figures 5 and 6)"),
    "fetch": ("warp_sro.jobs.fetch", "Deep Successor Options on batched Fetch-Reach (Figure 7)"),
}

# pyproject's optional extras -> the modules of theirs that the code imports; a job that needs one
# names it in NEEDS, and it is checked before the job's module loads (so before any folder exists).
EXTRAS = {"fetch": ("torch", "mujoco", "mujoco_warp"), "sweep": ("ray",), "tensorboard": ("tensorboard",),
          "wandb": ("wandb",)}
NEEDS = {"fetch": "fetch"}


class MissingExtra(ValueError):
    """A feature whose optional extra is not installed; the message is the one line to act on."""


def _installed(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def require(extra: str, what: str) -> None:
    """Refuse ``what`` (e.g. "warp-sro fetch") in one line naming the extra when a module of it is
    not installed."""
    missing = [m for m in EXTRAS[extra] if not _installed(m)]
    if missing:
        raise MissingExtra(f"{what} needs the {extra} extra ({', '.join(missing)} not installed): "
                           f"pip install 'warp-sro[{extra}]'")


@dataclasses.dataclass(frozen=True)
class Job:
    """What a job is. prepare(cfg) -> a Prepared value with ``cfg`` (resolved), ``device`` and
    optionally ``maps`` ({env: map digest}, recorded in config.json and checked on resume);
    execute(prepared, folder, opts) -> the summary; redraw(folder, config record) -> (figures
    written, notes), for ``warp-sro plot``."""

    name: str
    config: type
    prepare: Callable[[Any], Any]
    execute: Callable[[Any, runfolder.RunFolder, "RunOptions"], dict]
    out: str  # the default output folder
    outputs: tuple[str, ...] = ()  # the files that hold its results
    resumable: bool = False
    sharded: bool = False  # --workers N splits its learners over Ray workers
    aliases: dict = dataclasses.field(default_factory=dict)  # earlier flag names -> today's
    redraw: Callable[[Path, dict], tuple[list, list]] | None = None
    # check_resume(prepared, folder): refuse (raise) before the folder is opened when what the
    # folder holds (a discovery, a checkpoint) does not belong to these settings
    check_resume: Callable[[Any, Path], None] | None = None
    # headline(summary): the numbers of a run's summary that a sweep's results.csv holds (flat
    # names: "sr-ae.auc"); a job without one adds no columns
    headline: Callable[[dict], dict] | None = None
    # why `warp-sro plot` cannot redraw its figures, where it has figures but no redraw
    cannot_redraw: str | None = None
    results: str = "summary.json"  # the file of its results (read by compare, sweep and study)
    grids_inside: bool = False  # its run folder holds an evaluate run per grid (reproduce)
    # what `warp-sro compare` reports of its runs (None: every numeric leaf of the results)
    compare: numbers.Rule | None = None


@dataclasses.dataclass
class RunOptions:
    """How a run is run (not part of the experiment, so not in config.json's "config")."""

    out: str | None = None  # output folder (None: runs/JOB)
    force: bool = False  # move a previous run in --out into --out/.previous and start again
    resume: bool = False  # continue the interrupted run in --out, with its config.json
    rrd: bool = True  # write the rerun recording run.rrd (--no-rrd: metrics.csv still has every number)
    tensorboard: bool = True  # TensorBoard event files of metrics.csv's scalars in tb/ (where tensorboard is installed)
    wandb: bool = False  # log metrics.csv's scalars to Weights & Biases too (the wandb extra; WANDB_MODE=offline)
    quiet: bool = False  # no progress bars
    workers: int = 1  # evaluate, reproduce: split the learners over N Ray workers (CPU cores or GPUs)
    address: str | None = None  # Ray cluster for --workers (None: a local Ray on this machine; "auto"; "ray://...")
    save_learners: bool = False  # evaluate: write learners.npz, every learner's final Q table (warp_sro.runs.results.read_learners)
    # evaluate, reproduce: called after each evaluation with the numbers so far (a sweep's trial
    # reports them to its scheduler); not a flag, and not recorded in config.json
    on_eval: Annotated[Callable[[dict], None] | None, tyro.conf.Suppress] = None

    def record(self) -> dict:
        """The options as config.json's "run" records them."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "on_eval"}


# The run options a job's command line shows: --resume only where the job resumes, --workers and
# --address only where it shards (Suppress: not on the command line, the default kept).
@dataclasses.dataclass
class _NoResume(RunOptions):
    resume: Annotated[bool, tyro.conf.Suppress] = False


@dataclasses.dataclass
class _OneProcess(RunOptions):
    workers: Annotated[int, tyro.conf.Suppress] = 1
    address: Annotated[str | None, tyro.conf.Suppress] = None
    save_learners: Annotated[bool, tyro.conf.Suppress] = False


@dataclasses.dataclass
class _OneProcessNoResume(_OneProcess):
    resume: Annotated[bool, tyro.conf.Suppress] = False


def run_options_class(spec: Job) -> type:
    """The RunOptions (sub)class whose flags ``warp-sro JOB`` takes (its fields are RunOptions')."""
    return {(True, True): RunOptions, (False, True): _NoResume, (True, False): _OneProcess,
            (False, False): _OneProcessNoResume}[(spec.resumable, spec.sharded)]


def module(job: str):
    """The module of a command, imported once its extra is checked (``require``)."""
    if job not in JOBS:
        raise ValueError(f"unknown job {job!r}; choose one of: {', '.join(JOBS)}")
    if job in NEEDS:
        require(NEEDS[job], f"warp-sro {job}")
    return importlib.import_module(JOBS[job][0])


def get(job: str) -> Job:
    """The ``Job`` of a command."""
    return module(job).JOB


def reads(job: str) -> tuple[str, bool]:
    """How a run of ``job`` is read back (``warp_sro.runs.results.outcomes(run, *reads(run.job))``):
    its results file (``Job.results``) and whether its folder holds a run per grid
    (``Job.grids_inside``); a job this version does not know: summary.json in its own folder."""
    if job not in JOBS:
        return "summary.json", False
    spec = get(job)
    return spec.results, spec.grids_inside


def _missing(cls, data: dict, prefix: str = "") -> list[str]:
    """Fields of the config dataclass ``cls`` that ``data`` (a config.json's "config") lacks."""
    out = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.name not in data:
            out.append(prefix + f.name)
            continue
        sub = f.default_factory() if f.default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(sub) and isinstance(data[f.name], dict):
            out += _missing(type(sub), data[f.name], f"{prefix}{f.name}.")
    return out


def load_saved(job: str, out: Path):
    """The config of the run in ``out`` (for --resume), strictly parsed: a config.json that is not
    a complete config of this job is refused, naming what is missing."""
    spec = get(job)
    path = Path(out) / "config.json"
    try:
        saved = json.loads(path.read_text())
    except FileNotFoundError:
        raise runfolder.RunFolderError(f"--resume {out}: no run there (no config.json); start one with --out {out}") \
            from None
    except (ValueError, UnicodeDecodeError) as err:
        raise runfolder.RunFolderError(f"{path} is damaged ({err}); rerun with --force --out {out}") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("config"), dict) or "job" not in saved:
        raise runfolder.RunFolderError(f"{path} is not a run's config.json (it needs \"job\" and \"config\"); "
                                       f"rerun with --force --out {out}")
    if saved["job"] != job:
        other = saved["job"]
        how = (f"continue it with: warp-sro {other} --resume --out {out}" if other in JOBS and get(other).resumable
               else f"a {other} run cannot resume: rerun it with warp-sro {other} --force --out {out}")
        raise runfolder.RunFolderError(f"--resume {out}: that folder holds a {other} run, not {job}; {how}")
    missing = _missing(spec.config, saved["config"])
    if missing:
        raise runfolder.RunFolderError(f"{path} is not a complete {job} config (missing: {', '.join(missing)}); "
                                       f"restore it, or rerun with --force --out {out}")
    return from_dict(spec.config, saved["config"]), saved


def resolve_env(env: str) -> str:
    """A map given as a file path, made absolute (so that a resume from another folder finds the
    same file); map names (grid-1, open-N, ...) are kept."""
    p = Path(env).expanduser()
    return str(p.resolve()) if p.is_file() else env


def launch(job: "str | Job", cfg, opts: RunOptions | None = None, saved=None):
    """Validate ``cfg``, then run the job into its folder; returns the summary.

    With ``opts.resume`` the folder's config.json is the config: ``cfg`` (from the command line)
    must not differ from it, and each differing field is named in the refusal. A finished run is
    not resumed, and a map that changed since the run started is refused."""
    spec = get(job) if isinstance(job, str) else job
    opts = opts or RunOptions()
    out = Path(opts.out or spec.out)
    record = None
    if opts.resume:
        if not spec.resumable:
            raise ValueError(f"warp-sro {spec.name} cannot resume; rerun it with --force")
        saved_cfg, record = load_saved(spec.name, out)
        saved = saved if saved is not None else saved_cfg
        diff = differences(saved, cfg)
        if diff:
            lines = "; ".join(f"{k}: {a!r} in the run, {b!r} now" for k, a, b in diff)
            raise ValueError(f"--resume {out}: these settings differ from the run's config.json ({lines}); "
                             f"resume without them, or start a new run with --out")
        state = (runfolder.read_status(out) or {}).get("state")
        if state == "complete":
            raise runfolder.RunFolderError(f"--resume {out}: that run is complete, nothing to resume; its results "
                                           f"are in {out}; pass --force (without --resume) to run it again")
        cfg = saved
    check_int("workers", opts.workers, 1, 4096)
    if opts.workers > 1 and not spec.sharded:
        raise ValueError(f"--workers {opts.workers}: warp-sro {spec.name} runs in one process; --workers is for "
                         "evaluate and reproduce (use warp-sro sweep for many runs)")
    if opts.workers > 1:
        require("sweep", f"--workers {opts.workers}")
    if opts.wandb:
        require("wandb", "--wandb")
    prepared = spec.prepare(cfg)  # validation and resolution: nothing is written before it passes
    maps = dict(getattr(prepared, "maps", {}) or {})
    if record is not None and "maps" in record:
        changed = [m for m, digest in maps.items() if record["maps"].get(m, digest) != digest]
        if changed:
            raise ConfigError("env", ", ".join(changed), "the map changed since the run started (its content "
                              "differs from config.json's digest); restore it, or start a new run with --out")
    if opts.resume and spec.check_resume is not None:
        spec.check_resume(prepared, out)
    mode = "resume" if opts.resume else ("force" if opts.force else "new")
    with interrupts.interrupts(), runfolder.RunFolder(out, spec.name, mode, spec.resumable) as folder:
        if not opts.resume or not (out / "config.json").exists():
            rec = runfolder.config_record(spec.name, prepared.cfg, prepared.device, opts.record())
            if maps:
                rec["maps"] = maps
            folder.start(rec)
        else:
            folder.set_status("running")
        try:
            summary = spec.execute(prepared, folder, opts)
        except BaseException:
            recording.close_open()  # a recording the failing run left open, closed within its time-out
            tracking.close_open(out)
            raise
        try:  # settings, headline numbers and figures, for the trackers the run's log opened
            tracking.record_end(out, flatten(to_dict(prepared.cfg)), spec.headline(summary) if spec.headline else {})
        except Exception as err:  # the run's results are written: a tracker's failure does not undo them
            warn(f"warning: the trackers did not get the run's settings and figures ({type(err).__name__}: {err})")
        return summary


# Help-screen group titles that read badly as tyro makes them ("<prefix> options"), with a
# replacement of the same width (so that the box around the group keeps its shape).
RETITLE = {"options options": "option policies"}


def tidy_help(text: str) -> str:
    """tyro's help screen with the group titles of RETITLE replaced and the description (the
    lines outside the groups' boxes, which tyro prints unwrapped) wrapped to the boxes' width."""
    for old, new in RETITLE.items():
        text = text.replace(old, new)
    lines = text.split("\n")
    boxed = [len(line) for line in lines if line[:1] in ("╭", "│", "╰", " ")]
    width = max(boxed, default=80) or 80
    out = []
    for line in lines:
        if len(line) > width and line[:1] not in ("╭", "│", "╰", " "):
            out.extend(textwrap.wrap(line, width, break_on_hyphens=False))
        else:
            out.append(line)
    return "\n".join(out)


class _Capture(io.StringIO):
    """A stand-in for stdout that tyro formats for as it would for the real one (its encoding
    decides the box characters, isatty the colours)."""

    def __init__(self, real):
        super().__init__()
        self._real = real

    @property
    def encoding(self):
        return getattr(self._real, "encoding", "utf-8")

    def isatty(self):
        return bool(getattr(self._real, "isatty", lambda: False)())


def parse_args(args_cls, argv, **kwargs):
    """``tyro.cli(args_cls, args=argv, ...)`` with the help screen tidied (``tidy_help``)."""
    buf = _Capture(sys.stdout)
    try:
        with contextlib.redirect_stdout(buf):
            return tyro.cli(args_cls, args=list(argv), **kwargs)
    finally:
        sys.stdout.write(tidy_help(buf.getvalue()))
        sys.stdout.flush()


def command(name: str, args_cls, argv, body: Callable[[Any], Any], description: str | None = None,
            stopped: str = "") -> int:
    """A command that is not a run of a job (sweep, compare, plot, study): argv parsed into
    ``args_cls`` by tyro (--help: 0, a bad flag: 2), then ``body(args)``, whose int result (or 0)
    is the exit code; a refusal (ValueError, OSError) is one line and exit 2, a stop (Interrupted,
    a second Ctrl-C) exit 130 (``stopped``: what to do then)."""
    try:
        args = parse_args(args_cls, argv, prog=f"warp-sro {name}", description=description)
    except SystemExit as err:  # --help (0) or a bad flag (2)
        return int(err.code or 0)
    try:
        code = body(args)
    except interrupts.Interrupted as err:
        print(f"warp-sro {name}: {err.message}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"warp-sro {name}: stopped at once (a second Ctrl-C){'; ' + stopped if stopped else ''}", file=sys.stderr)
        return 130
    except (ValueError, OSError) as err:
        print(f"warp-sro {name}: error: {err}", file=sys.stderr)
        return 2
    return 0 if code is None else int(code)


def run_log(out: Path, rec: "recording.Recording | None", opts: RunOptions, job: str = "") -> recording.RunLog:
    """A run's log: metrics.csv in ``out``, the recording, and the trackers the run options ask
    for (TensorBoard events in ``out/tb``, W&B)."""
    trackers = tracking.open_trackers(out, tensorboard=opts.tensorboard, wandb=opts.wandb, job=job)
    return recording.RunLog(Path(out) / "metrics.csv", rec, trackers)


def progress_flag(opts: RunOptions):
    """None: tqdm's rule (a terminal or a notebook); False with --quiet."""
    return False if opts.quiet else None


def say(opts: RunOptions, *args):
    """Print unless ``--quiet``."""
    if not opts.quiet:
        print(*args, flush=True)


def warn(*args):
    """Print on stderr."""
    print(*args, file=sys.stderr, flush=True)
