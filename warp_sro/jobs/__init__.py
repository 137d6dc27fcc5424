"""Jobs: one module per ``warp-sro`` command, turning a config into a run folder.

Each job module defines ``Config`` (a dataclass composed of the stage configs: the single source
of its settings), ``ALIASES`` (earlier flag names that still work), ``OUT`` (the default output
folder), ``RESUMABLE``, and ``execute(cfg, folder, opts) -> summary``. ``launch`` is the one
place that validates, locks the folder, records config.json and handles interrupts, so every
job behaves alike.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
from pathlib import Path

from warp_sro import interrupts, runfolder

# command -> (module, help)
JOBS = {
    "subgoals": ("warp_sro.jobs.subgoals", "learn the SR, find sub-goals by k-means++ and learn their options"),
    "evaluate": ("warp_sro.jobs.evaluate", "SMDP Q-learning evaluation of the six methods (Figure 4c)"),
    "reproduce": ("warp_sro.jobs.reproduce", "the whole Figure 4: four grids, six methods, a report page"),
    "incremental": ("warp_sro.jobs.incremental", "Incremental Successor Options (Algorithm 1, Figures 5 and 6)"),
    "fetch": ("warp_sro.jobs.fetch", "Deep Successor Options on batched Fetch-Reach (Figure 7)"),
}


@dataclasses.dataclass
class RunOptions:
    """How a run is run (not part of the experiment, so not in config.json's "config")."""

    out: str | None = None  # output folder (default: runs/JOB)
    force: bool = False  # move a previous run in --out into --out/.previous and start again
    resume: bool = False  # continue the interrupted run in --out, with its config.json
    rrd: bool = True  # write the rerun recording run.rrd (--no-rrd: metrics.csv still has every number)
    quiet: bool = False  # no progress bars
    workers: int = 1  # evaluate, reproduce: split the learners over N Ray workers (CPU cores or GPUs)
    address: str | None = None  # Ray cluster for --workers (None: a local Ray on this machine; "auto"; "ray://...")


def module(job: str):
    if job not in JOBS:
        raise ValueError(f"unknown job {job!r}; choose one of: {', '.join(JOBS)}")
    return importlib.import_module(JOBS[job][0])


def load_saved(job: str, out: Path):
    """The config of the run in ``out`` (for --resume), strictly parsed."""
    from warp_sro.config import from_dict

    mod = module(job)
    path = Path(out) / "config.json"
    try:
        import json

        saved = json.loads(path.read_text())
    except FileNotFoundError:
        raise runfolder.RunFolderError(f"--resume {out}: no run there (no config.json); start one with --out {out}") \
            from None
    except ValueError as err:
        raise runfolder.RunFolderError(f"{path} is damaged ({err}); rerun with --force --out {out}") from None
    if saved.get("job", job) != job:
        raise runfolder.RunFolderError(f"--resume {out}: that folder holds a {saved.get('job')} run, not {job}; "
                                   f"continue it with: warp-sro {saved.get('job')} --resume --out {out}")
    return from_dict(mod.Config, saved.get("config", {}))


def launch(job: str, cfg, opts: RunOptions | None = None, saved=None):
    """Validate ``cfg``, then run the job into its folder; returns the summary.

    With ``opts.resume`` the folder's config.json is the config: ``cfg`` (from the command line)
    must not differ from it, and each differing field is named in the refusal."""
    from warp_sro.config import differences

    mod = module(job)
    opts = opts or RunOptions()
    out = Path(opts.out or mod.OUT)
    if opts.resume:
        if not mod.RESUMABLE:
            raise ValueError(f"warp-sro {job} cannot resume; rerun it with --force")
        saved = saved if saved is not None else load_saved(job, out)
        diff = differences(saved, cfg)
        if diff:
            lines = "; ".join(f"{k}: {a!r} in the run, {b!r} now" for k, a, b in diff)
            raise ValueError(f"--resume {out}: these settings differ from the run's config.json ({lines}); "
                             f"resume without them, or start a new run with --out")
        cfg = saved
    from warp_sro.config import check_int

    check_int("workers", opts.workers, 1, 4096)
    if opts.workers > 1 and not getattr(mod, "SHARDED", False):
        raise ValueError(f"--workers {opts.workers}: warp-sro {job} runs in one process; --workers is for "
                         "evaluate and reproduce (use warp-sro sweep for many runs)")
    prepared = mod.prepare(cfg)  # validation and resolution: nothing is written before it passes
    mode = "resume" if opts.resume else ("force" if opts.force else "new")
    with interrupts.interrupts(), runfolder.RunFolder(out, job, mode) as folder:
        if not opts.resume or not (out / "config.json").exists():
            folder.start(runfolder.config_record(job, prepared.cfg, prepared.device, dataclasses.asdict(opts)))
        else:
            folder.set_status("running")
        return mod.execute(prepared, folder, opts)


def progress_flag(opts: RunOptions):
    """None: tqdm's rule (a terminal or a notebook); False with --quiet."""
    return False if opts.quiet else None


def say(opts: RunOptions, *args):
    if not opts.quiet:
        print(*args, flush=True)


def warn(*args):
    print(*args, file=sys.stderr, flush=True)
