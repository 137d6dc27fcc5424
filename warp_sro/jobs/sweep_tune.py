"""A sweep's trials under a Ray Tune scheduler: what a trial reports after each evaluation, the
scheduler a spec's ``[scheduler]`` names, and trials it stopped early marked ``stopped``.

An evaluate or reproduce trial reports its numbers so far after every evaluation (``jobs.evaluate.eval_metrics``:
per method AUC, first and last mean return, and ``evals``) through ``RunOptions.on_eval``, which
the job calls from its evaluator's ``on_eval``; the algorithms never see Ray. When the scheduler
stops a trial, Tune ends the trial's next ``report`` with ``SystemExit``: the ``Reporter`` takes
it as a stop request (``interrupts.STOP``), so the run stops at its next safe point with its
checkpoint, and the trial folder's status.json is then ``stopped`` with the reason ("stopped early
by ASHA ..."). A trial process that Tune ends before that is marked by the driver
(``mark_stopped``), once its folder's lock is free. A stopped trial is final: running the sweep
again keeps it (``warp-sro evaluate --resume --out TRIAL`` continues it by hand).

Each report is also a line of the trial folder's reports.jsonl (written before Tune sees it), so
that a sweep run again after a stop or a kill gives its new ASHA every result the old one had
(``replay``): the rungs hold the same values, the trials it stopped stay stopped, and a trial
stopped at a rung it had reached just before the kill is stopped there again.
"""

from __future__ import annotations

import json
import os
import types
from pathlib import Path
from typing import Callable

from warp_sro.runs import interrupts, runfolder

NAMES = {"asha": "ASHA", "median": "the median stopping rule", "fifo": "FIFO"}
STOPPED = "stopped"  # status.json's state of a trial its scheduler stopped early
REPORTS = "reports.jsonl"  # in a trial folder: what the trial reported to its scheduler, a line each


class Reporter:
    """``RunOptions.on_eval`` of a trial: each evaluation's numbers, merged with the latest of the
    others (a reproduce trial's grids), reported with ``evals`` (every evaluation reported so far).
    ``stopped``: the reason, once the scheduler stopped the trial."""

    def __init__(self, report: Callable[[dict], None], scheduler: str | None, metric: str | None, planned: int = 0,
                 driver_stopping: Callable[[], bool] = lambda: False, log: Path | None = None):
        self.report, self.scheduler, self.metric, self.planned = report, scheduler, metric, int(planned)
        self.log = log  # reports.jsonl of the trial folder (None: not kept)
        self.driver_stopping = driver_stopping  # True once the sweep's driver asked its trials to stop
        self.latest: dict = {}
        self.stopped: str | None = None
        self.ended = False  # Tune ended this trial's reports

    @property
    def evals(self) -> int:
        return int(sum(v for k, v in self.latest.items() if k == "evals" or k.endswith(".evals")))

    def __call__(self, metrics: dict):
        if self.ended:
            return
        before = dict(self.latest)
        self.latest.update(metrics)
        result = {**self.latest, "evals": self.evals, "planned": self.planned}
        if self.log is not None:  # before Tune sees it: a rerun's scheduler gets every result this one got
            with open(self.log, "a") as f:
                f.write(json.dumps(result) + "\n")
        try:
            self.report(result)
        except SystemExit:  # Tune ended the trial: its scheduler stopped it, or the driver is going
            self.latest, self.ended = before, True
            if self.scheduler in (None, "fifo") or self.driver_stopping() or interrupts.STOP.requested:
                # not the scheduler's decision: the trial stops at its next safe point, interrupted and
                # resumable, as when the driver's stop request reaches it first
                interrupts.STOP.request("the sweep's stop request")
                return
            self.stopped = stop_reason(self.scheduler, self.metric, self.latest, self.evals)
            interrupts.STOP.request(self.stopped)

    def final(self, headline: dict) -> dict:
        """The trial's last report: its headline numbers over the latest evaluation's."""
        return {**self.latest, **headline, "evals": self.evals, "planned": self.planned}


def stop_reason(scheduler: str | None, metric: str | None, latest: dict, evals: int) -> str:
    value = latest.get(metric) if metric else None
    number = f"; {metric} {value:.4g} then" if isinstance(value, (int, float)) else ""
    return f"stopped early by {NAMES.get(scheduler or '', 'the scheduler')} after {evals} evaluations{number}"


def mark_stopped(folder: Path, reason: str, driver: bool = False) -> None:
    """status.json of a trial the scheduler stopped (unless it completed): ``stopped``, the reason
    (the driver's, from the result the scheduler stopped it on, replaces the trial's own)."""
    if not (folder / "config.json").exists():
        return
    with runfolder.briefly_locked(folder):  # the driver and the trial's process may both be here at once
        status = runfolder.read_status(folder) or {}
        if status.get("state") == "complete":
            return
        if status.get("state") == STOPPED and (not driver or status.get("reason") == reason):
            return
        runfolder.RunFolder(folder, status.get("job") or "").set_status(STOPPED, reason=reason)


def thread_timeout(seconds: int = 60) -> None:
    """How long Tune waits for a stopped trial's thread before it reuses the actor (its default,
    2 s, is less than a run needs to reach a safe point and write its checkpoint)."""
    os.environ["TUNE_FUNCTION_THREAD_TIMEOUT_S"] = str(seconds)


def build_scheduler(sched, stopped: dict):
    """The Tune scheduler of a checked ``[scheduler]`` (``sweep_spec.scheduler``; None: Tune's
    default, FIFO), recording in ``stopped`` {trial name: reason} each trial it stops. ASHA keys
    its trials by their names (Tune's trial ids are new in every run of the sweep), so that
    ``replay`` can give it the results of an earlier run."""
    from ray.tune.schedulers import AsyncHyperBandScheduler, FIFOScheduler, MedianStoppingRule, TrialScheduler

    if sched is None or sched[0] == "fifo":
        return FIFOScheduler()
    kind, metric, mode, keys = sched
    cls = {"asha": AsyncHyperBandScheduler, "median": MedianStoppingRule}[kind]
    s = cls(time_attr="evals", metric=metric, mode=mode, **keys)
    if kind == "asha":
        for name in ("on_trial_add", "on_trial_result", "on_trial_complete", "on_trial_remove"):
            setattr(s, name, _by_name(getattr(s, name)))
    inner = s.on_trial_result

    def on_trial_result(tune_controller, trial, result):
        decision = inner(tune_controller, trial, result)
        if decision == TrialScheduler.STOP and result.get("evals", 0) >= result.get("planned", float("inf")):
            return TrialScheduler.CONTINUE  # its last evaluation (max_t): the trial ends by itself, complete
        if decision == TrialScheduler.STOP:
            stopped.setdefault(trial.config["trial"], stop_reason(kind, metric, result, int(result.get("evals", 0))))
        return decision

    s.on_trial_result = on_trial_result
    return s


def _by_name(method):
    """ASHA's ``method`` with the trial as a stand-in whose id is the trial's name."""
    def call(tune_controller, trial, *args):
        return method(tune_controller, types.SimpleNamespace(trial_id=trial.config["trial"], config=trial.config),
                      *args)
    return call


def replay(scheduler, sched, trials: list[tuple[str, Path]]) -> dict:
    """Give a new ASHA ``scheduler`` (of ``sched``) what the trials (name, folder), in the spec's
    order, reported in earlier runs of the sweep (their reports.jsonl), each report as Tune gave it
    to the old one, and a complete trial's last result again as Tune gives it at the end. Returns
    {trial: reason} for the trials not ended (interrupted) that it stops on the way, as the old
    scheduler would have at a rung they had reached; {} without ASHA (the others start afresh)."""
    from ray.tune.schedulers import TrialScheduler

    if scheduler is None or sched is None or sched[0] != "asha":  # (None: nothing left to run)
        return {}
    kind, metric = sched[:2]
    newly = {}
    for name, folder in trials:
        reports = read_reports(folder / REPORTS)
        if not reports:
            continue
        trial = types.SimpleNamespace(config={"trial": name})
        state = (runfolder.read_status(folder) or {}).get("state")
        scheduler.on_trial_add(None, trial)
        for r in reports:
            decision = scheduler.on_trial_result(None, trial, r)
            if decision == TrialScheduler.STOP and state not in ("complete", STOPPED):
                newly[name] = stop_reason(kind, metric, r, int(r.get("evals", 0)))
                break
        if state == "complete":
            scheduler.on_trial_complete(None, trial, reports[-1])
    return newly


def read_reports(path: Path) -> list[dict]:
    """A trial's reports.jsonl (a line a report); a last line cut short by a kill is left out."""
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        return []
    out = []
    for line in lines:
        try:
            r = json.loads(line)
        except ValueError:
            break
        if isinstance(r, dict):
            out.append(r)
    return out
