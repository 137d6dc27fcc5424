"""A sweep's trials under a Ray Tune scheduler: what a trial reports after each evaluation, the
scheduler a spec's ``[scheduler]`` names, and trials it stopped early marked ``stopped``.

An evaluate or reproduce trial reports its numbers so far after every evaluation (``eval_metrics``:
per method AUC, first and last mean return, and ``evals``) through ``RunOptions.on_eval``, which
the job calls from its evaluator's ``on_eval``; the algorithms never see Ray. When the scheduler
stops a trial, Tune ends the trial's next ``report`` with ``SystemExit``: the ``Reporter`` takes
it as a stop request (``interrupts.STOP``), so the run stops at its next safe point with its
checkpoint, and the trial folder's status.json is then ``stopped`` with the reason ("stopped early
by ASHA ..."). A trial process that Tune ends before that is marked by the driver
(``mark_stopped``), once its folder's lock is free. A stopped trial is final: running the sweep
again keeps it (``warp-sro evaluate --resume --out TRIAL`` continues it by hand).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

from warp_sro import interrupts, runfolder

NAMES = {"asha": "ASHA", "median": "the median stopping rule", "fifo": "FIFO"}
STOPPED = "stopped"  # status.json's state of a trial its scheduler stopped early


class Reporter:
    """``RunOptions.on_eval`` of a trial: each evaluation's numbers, merged with the latest of the
    others (a reproduce trial's grids), reported with ``evals`` (every evaluation reported so far).
    ``stopped``: the reason, once the scheduler stopped the trial."""

    def __init__(self, report: Callable[[dict], None], scheduler: str | None, metric: str | None, planned: int = 0,
                 driver_stopping: Callable[[], bool] = lambda: False):
        self.report, self.scheduler, self.metric, self.planned = report, scheduler, metric, int(planned)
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
        try:
            self.report({**self.latest, "evals": self.evals, "planned": self.planned})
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
    default, FIFO), recording in ``stopped`` {trial name: reason} each trial it stops."""
    from ray.tune.schedulers import AsyncHyperBandScheduler, FIFOScheduler, MedianStoppingRule, TrialScheduler

    if sched is None or sched[0] == "fifo":
        return FIFOScheduler()
    kind, metric, mode, keys = sched
    cls = {"asha": AsyncHyperBandScheduler, "median": MedianStoppingRule}[kind]
    s = cls(time_attr="evals", metric=metric, mode=mode, **keys)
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
