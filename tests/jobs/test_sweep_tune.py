"""Sweeps under a Ray Tune scheduler (warp_sro.jobs.sweep_tune): trials report after every
evaluation, ASHA stops the worst trials of a small sweep early and they are marked stopped in
results.csv and in their folders (plot and compare leave them out, saying why); a random search
runs some of the spec's trials; [scheduler] and [search] are checked like the rest of the spec."""

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from warp_sro import cli
from warp_sro.jobs import evaluate as ev_job
from warp_sro.jobs import sweep, sweep_spec

BASE = {"env": "grid-1", "pairs": 6, "seeds": 1, "steps": 20000, "evals": 8, "methods": ["q"],
        "sr": {"updates": 20000}, "options": {"steps": 10000}, "checkpoint_every": 2}
ASHA = {"type": "asha", "metric": "q.auc", "mode": "max", "grace_period": 1, "reduction_factor": 2}


def _spec(**extra):
    return {"job": "evaluate", "config": dict(BASE), **extra}


def _rows(out):
    return list(csv.DictReader((Path(out) / "results.csv").open()))


def _held(lock: Path) -> bool:
    """Whether a process holds the run folder's lock (its flock)."""
    import fcntl
    import os

    if not lock.exists():
        return False
    fd = os.open(lock, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


@pytest.mark.slow
def test_asha_stops_the_worst_trials_early_and_the_best_completes(tmp_path, capsys, local_ray):
    # One trial learns (lr 0.5), two hardly do (lr 1e-6, 2e-6): one at a time, the best first, so
    # that each later trial meets the earlier ones' results at every rung.
    spec = _spec(grid={"smdp.lr": [0.5, 1e-6, 2e-6]}, scheduler=ASHA)
    t = time.perf_counter()
    rows = sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), cpus=1, max_concurrent=1, quiet=True,
                                          rrd=False))
    print(f"ASHA sweep: {time.perf_counter() - t:.1f} s")
    status = {r["trial"]: r["status"] for r in rows}
    assert status["smdp.lr=0.5"] == "complete"
    stopped = [r for r in rows if r["status"] == "stopped"]
    assert {r["trial"] for r in stopped} == {"smdp.lr=1e-06", "smdp.lr=2e-06"}, status
    for r in stopped:
        assert r["error"].startswith("stopped early by ASHA after ") and "q.auc" in r["error"], r["error"]
        folder = tmp_path / "sw" / r["folder"]
        s = json.loads((folder / "status.json").read_text())
        assert s["state"] == "stopped" and s["reason"] == r["error"]
        assert not (folder / "summary.json").exists() and (folder / "config.json").exists()
        assert not _held(folder / ".lock")  # no run holds it (a killed trial's pid text may stay: the kernel freed it)
    assert {r["status"] for r in _rows(tmp_path / "sw")} == set(status.values())
    # The trials' metrics.csv rows and the scheduler's reports: the complete trial reported all 8.
    done = tmp_path / "sw" / next(r["folder"] for r in rows if r["trial"] == "smdp.lr=0.5")
    assert len([r for r in csv.DictReader((done / "metrics.csv").open()) if r["phase"] == "train_step"]) == 8
    # plot and compare read the complete trials and say why the stopped ones are left out.
    assert cli.main(["plot", str(tmp_path / "sw")]) == 0
    assert "left out (stopped: stopped early by ASHA" in capsys.readouterr().err
    # Running the sweep again keeps the stopped trials (nothing to run).
    again = sweep.sweep(sweep.SweepOptions(spec=spec, out=str(tmp_path / "sw"), cpus=1, quiet=True, rrd=False))
    assert {r["trial"]: r["status"] for r in again} == status


@pytest.mark.parametrize("section, needle", [
    ({"scheduler": {"type": "hyperband"}}, "scheduler.type = 'hyperband': choose one of fifo, asha, median"),
    ({"scheduler": {**ASHA, "metric": "auc"}}, "scheduler.metric = 'auc': a number every trial reports after each "
                                               "evaluation; choose one of q.auc, q.first, q.last"),
    ({"scheduler": {**ASHA, "mode": "best"}}, "scheduler.mode = 'best': choose max"),
    ({"scheduler": {**ASHA, "grace": 1}}, "scheduler.grace = 1: unknown key of the asha scheduler; it takes type, "
                                          "metric, mode, grace_period, max_t, reduction_factor, brackets"),
    ({"scheduler": {**ASHA, "reduction_factor": 1}}, "scheduler.reduction_factor = 1"),
    ({"scheduler": {**ASHA, "grace_period": 9}}, "scheduler.grace_period = 9: at most max_t = 8"),
    ({"scheduler": "asha"}, "scheduler = 'asha': a table"),
    ({"search": {"type": "bayes"}}, "search.type = 'bayes': choose one of grid, random"),
    ({"search": {"type": "random"}}, "search.samples = None: a random search names how many trials run (1 to 2)"),
    ({"search": {"type": "random", "samples": 3}}, "search.samples = 3"),
    ({"search": {"type": "random", "samples": 1, "n": 2}}, "search.n = 2: unknown key of a random search; it takes "
                                                           "type, samples, seed"),
    ({"space": {"smdp.lr": {"normal": [0, 1]}}, "search": {"type": "random", "samples": 2}},
     "space.smdp.lr = {'normal': [0, 1]}: an axis of the space is one of {uniform = [low, high]}"),
    ({"space": {"smdp.lr": {"loguniform": [0, 1]}}, "search": {"type": "random", "samples": 2}},
     "space.smdp.lr.loguniform = [0, 1]: [low, high] with 0 < low"),
    ({"space": {"smdp.lr": {"uniform": [0.5, 0.1]}}, "search": {"type": "random", "samples": 2}},
     "space.smdp.lr.uniform = [0.5, 0.1]: [low, high]"),
    ({"space": {"k": {"randint": [2, 4.5]}}, "search": {"type": "random", "samples": 2}},
     "space.k.randint = [2, 4.5]: [low, high], integers"),
    ({"space": {"e": {"choice": [1, 2]}}, "search": {"type": "random", "samples": 2}},
     "space.e = {'choice': [1, 2]}: e is an axis of the grid too"),
    ({"space": {"smdp.lr": {"uniform": [0.1, 0.5]}}}, "a [space] is drawn by a random search"),
    ({"space": {"smdp.lr": {"uniform": [0.1, 0.5]}}, "search": {"type": "random", "samples": 0}}, "search.samples = 0"),
    ({"space": {"k": {"choice": [4]}}, "search": {"type": "random", "samples": 2}},
     "two trials have the same overrides (e=5,k=4): an axis repeats a value, or two draws of [space] are the same"),
    ({"space": {"sr.nope": {"uniform": [0.1, 0.5]}}, "search": {"type": "random", "samples": 1}},
     "trial e=5,sr.nope=0.3195: sr.nope = 0.3195: unknown setting of EvaluateConfig"),
])
def test_a_bad_scheduler_or_search_is_refused_naming_the_key_and_the_choices(section, needle):
    with pytest.raises(ValueError) as err:
        sweep_spec.plan(_spec(grid={"e": [5, 15]}, **section))
    assert needle in str(err.value)


def test_a_scheduler_needs_a_job_that_reports_after_each_evaluation():
    spec = {"job": "subgoals", "config": {"env": "grid-1"}, "scheduler": {"type": "asha", "metric": "sr_error"}}
    with pytest.raises(ValueError, match="a subgoals trial reports once, at its end"):
        sweep_spec.plan(spec)


def test_a_random_search_draws_some_of_the_trials_by_its_seed():
    spec = _spec(grid={"e": [1, 5, 15, 50]}, search={"type": "random", "samples": 2, "seed": 3})
    _, _, trials, prepared = sweep_spec.plan(spec)
    again = sweep_spec.plan(spec)[2]
    assert len(trials) == 2 and [t.name for t in trials] == [t.name for t in again] and set(prepared) == {
        t.name for t in trials}


def test_a_space_is_drawn_by_tune_domains_from_its_seed_and_crossed_with_the_grid(tmp_path, capsys):
    np = pytest.importorskip("numpy")
    tune = pytest.importorskip("ray.tune")
    space = {"smdp.lr": {"loguniform": [0.01, 0.5]}, "k": {"randint": [2, 9]}}
    spec = _spec(grid={"e": [5, 15]}, space=space, search={"type": "random", "samples": 3, "seed": 7})
    _, _, trials, prepared = sweep_spec.plan(spec)
    assert len(trials) == 3 * 2 and [t.name for t in trials] == [t.name for t in sweep_spec.plan(spec)[2]]
    # the draws by hand: Tune's domains on RandomState(7), axis by axis, the lr to 4 significant digits
    rng = np.random.RandomState(7)
    want = []
    for _ in range(3):
        lr, k = tune.loguniform(0.01, 0.5).sample(random_state=rng), tune.randint(2, 9).sample(random_state=rng)
        want += [{"e": e, "smdp.lr": float(f"{lr:.4g}"), "k": int(k)} for e in (5, 15)]
    assert [t.overrides for t in trials] == want
    for t in trials:
        cfg = prepared[t.name].cfg
        assert (cfg.smdp.lr, cfg.k, cfg.e) == (t.overrides["smdp.lr"], t.overrides["k"], t.overrides["e"])
        assert 0.01 <= cfg.smdp.lr <= 0.5 and 2 <= cfg.k < 9
    other = sweep_spec.plan({**spec, "search": {"type": "random", "samples": 3, "seed": 8}})[2]
    assert {t.name for t in other} != {t.name for t in trials}
    # --set may not change an axis of the space; --list prints the trials and writes nothing
    with pytest.raises(ValueError, match=r"smdp.lr is an axis of the sweep \(\[space\]"):
        sweep_spec.with_settings(spec, ["smdp.lr=0.2"])
    path = tmp_path / "space.json"
    path.write_text(json.dumps(spec))
    assert cli.main(["sweep", str(path), "--list", "--out", str(tmp_path / "sw")]) == 0
    printed = capsys.readouterr().out
    assert "6 trials of evaluate (--list: nothing runs)" in printed and f"trials/{trials[0].name}" in printed
    assert not (tmp_path / "sw").exists()


def test_eval_metrics_are_the_headline_numbers_so_far():
    import numpy as np

    from warp_sro.tabular.evaluate import summarise

    curves = np.random.default_rng(0).normal(size=(2, 3, 5))
    m = ev_job.eval_metrics(curves, ["q", "sr-ae"], 5)
    final = summarise(curves, ["q", "sr-ae"])
    assert m["evals"] == 5 and m["sr-ae.auc"] == final["sr-ae"]["auc"]["mean"]
    early = ev_job.eval_metrics(curves, ["q", "sr-ae"], 2, "grid-1.")
    assert early["grid-1.evals"] == 2 and early["grid-1.q.last"] == pytest.approx(curves[0, :, 1].mean())
    assert early["grid-1.q.auc"] == pytest.approx(curves[0, :, :2].mean())


def test_the_reporter_merges_a_reproduce_trials_grids_and_takes_a_stop_as_a_stop_request():
    from warp_sro.jobs import sweep_tune
    from warp_sro.runs import interrupts

    sent = []

    def report(metrics):
        if len(sent) == 2:
            raise SystemExit(0)  # what Tune does to the report of a trial its scheduler stopped
        sent.append(metrics)

    r = sweep_tune.Reporter(report, "asha", "grid-1.q.auc", planned=4)
    interrupts.STOP.clear()
    try:
        r({"grid-1.evals": 1, "grid-1.q.auc": 2.0})
        r({"grid-2.evals": 1, "grid-2.q.auc": 5.0})
        assert sent[1] == {"grid-1.evals": 1, "grid-1.q.auc": 2.0, "grid-2.evals": 1, "grid-2.q.auc": 5.0, "evals": 2,
                           "planned": 4}
        r({"grid-1.evals": 2, "grid-1.q.auc": 1.0})
        assert r.stopped == "stopped early by ASHA after 2 evaluations; grid-1.q.auc 2 then"
        assert interrupts.STOP.requested and interrupts.STOP.reason == r.stopped
        r({"grid-2.evals": 2})  # nothing more is reported
        assert len(sent) == 2
    finally:
        interrupts.STOP.clear()


@pytest.mark.slow
def test_a_reproduce_run_calls_on_eval_after_every_grids_evaluation(tmp_path):
    from warp_sro import jobs
    from warp_sro.jobs import reproduce

    seen = []
    cfg = reproduce.Config(grids=("grid-1", "grid-2"), steps_scale=0.02, pairs=4, seeds=1, evals=3, methods=("q",),
                           device="cpu")
    cfg.sr.updates, cfg.options.steps = 20000, 10000
    jobs.launch("reproduce", cfg, jobs.RunOptions(out=str(tmp_path / "r"), quiet=True, rrd=False, on_eval=seen.append))
    assert sorted((k, m[k]) for m in seen for k in m if k.endswith("evals")) == [
        (f"{g}.evals", i) for g in ("grid-1", "grid-2") for i in (1, 2, 3)]
    assert all(set(m) == {f"{g}.evals", f"{g}.q.auc", f"{g}.q.first", f"{g}.q.last"}
               for m in seen for g in [next(iter(m)).split(".")[0]])
    record = json.loads((tmp_path / "r" / "config.json").read_text())
    assert "on_eval" not in record["run"]


ASHA_TOML = ('job = "evaluate"\n[config]\nenv = "grid-1"\npairs = 6\nseeds = 1\nsteps = 20000\nevals = 8\n'
             'methods = ["q"]\ncheckpoint_every = 2\n[config.sr]\nupdates = 20000\n[config.options]\nsteps = 10000\n'
             '[grid]\n"smdp.lr" = [0.5, 1e-6, 2e-6]\n'
             '[scheduler]\ntype = "asha"\nmetric = "q.auc"\nmode = "max"\ngrace_period = 1\nreduction_factor = 2\n')
ASHA_CMD = [sys.executable, "-m", "warp_sro.cli", "sweep", "spec.toml", "--out", "sw", "--cpus", "1",
            "--max-concurrent", "1", "--no-rrd", "--quiet"]


def _asha_driver(folder: Path) -> subprocess.Popen:
    return subprocess.Popen(ASHA_CMD, cwd=folder, stdout=subprocess.DEVNULL, stderr=(folder / "driver.err").open("a"),
                            start_new_session=True)


def _asha_end(driver: subprocess.Popen, timeout: float = 240) -> int:
    try:
        return driver.wait(timeout=timeout)
    finally:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(driver.pid, signal.SIGKILL)  # what a killed driver's Ray left behind


def _asha_killed(folder: Path, sig) -> str:
    """The ASHA sweep stopped by ``sig`` once its second trial runs (the first complete: ASHA has its
    results at every rung), then rerun to the end; returns what went wrong, or ""."""
    folder.mkdir()
    (folder / "spec.toml").write_text(ASHA_TOML)
    second = folder / "sw" / "trials" / "smdp.lr=1e-06" / "status.json"
    driver = _asha_driver(folder)
    while driver.poll() is None and not (second.exists() and '"running"' in second.read_text()):
        time.sleep(0.02)
    if driver.poll() is not None:
        return f"{sig.name}: the sweep ended (exit {driver.returncode}) before its second trial ran"
    os.kill(driver.pid, sig)
    code = _asha_end(driver)
    if code not in (130, -signal.SIGKILL):
        return f"{sig.name}: exit {code}: {(folder / 'driver.err').read_text()[-2000:]}"
    code = _asha_end(_asha_driver(folder))
    return "" if code == 0 else f"{sig.name}: the rerun exited {code}: {(folder / 'driver.err').read_text()[-2000:]}"


def _asha_table(out: Path) -> list[tuple]:
    return [(r["trial"], r["status"], r["error"], r["q.auc"], r["q.last"]) for r in _rows(out)]


@pytest.mark.slow
def test_an_asha_sweep_stopped_and_rerun_ends_as_an_uninterrupted_one(tmp_path):
    """SIGTERM and SIGKILL to the driver of an ASHA sweep (one trial at a time) while its second trial
    runs, then the same command again: the rerun's ASHA meets the earlier trials' results at every
    rung (each trial's reports.jsonl), so the trials it stopped in the uninterrupted sweep are
    stopped again (not run to the end) and results.csv is the uninterrupted sweep's."""
    from concurrent.futures import ThreadPoolExecutor

    base = tmp_path / "uninterrupted"
    base.mkdir()
    (base / "spec.toml").write_text(ASHA_TOML)
    with ThreadPoolExecutor(3) as pool:
        first = pool.submit(lambda: _asha_end(_asha_driver(base)))
        chains = {s: pool.submit(_asha_killed, tmp_path / s.name, s) for s in (signal.SIGTERM, signal.SIGKILL)}
        assert first.result() == 0, (base / "driver.err").read_text()[-3000:]
        problems = [c.result() for c in chains.values()]
    assert not any(problems), "\n".join(problems)
    want = _asha_table(base / "sw")
    assert [s for _, s, *_ in want] == ["complete", "stopped", "stopped"], want
    for s in chains:
        assert _asha_table(tmp_path / s.name / "sw") == want, s.name


def test_replay_gives_asha_the_earlier_results_and_stops_where_it_had(tmp_path):
    """sweep_tune.replay: a complete trial's reports fill ASHA's rungs; an interrupted trial whose
    reports fall under a rung's cutoff is stopped there (the reason names the rung); a last line cut
    short by a kill is left out; without ASHA nothing is replayed."""
    from warp_sro.jobs import sweep_tune
    from warp_sro.runs import runfolder

    sched = ("asha", "q.auc", "max", {"grace_period": 1, "reduction_factor": 2, "max_t": 8})
    trials = []
    for name, state, aucs in (("good", "complete", [5, 6, 7, 8, 8, 8, 8, 8]), ("bad", "interrupted", [1, 1, 1])):
        folder = tmp_path / name
        folder.mkdir()
        runfolder.RunFolder(folder, "evaluate").start({"job": "evaluate"})
        runfolder.RunFolder(folder, "evaluate").set_status(state)
        lines = [json.dumps({"q.auc": a, "evals": i + 1, "planned": 8}) for i, a in enumerate(aucs)]
        (folder / sweep_tune.REPORTS).write_text("\n".join(lines) + '\n{"q.auc": 1, "ev')
        trials.append((name, folder))
    assert len(sweep_tune.read_reports(tmp_path / "bad" / sweep_tune.REPORTS)) == 3
    stopped = {}
    s = sweep_tune.build_scheduler(sched, stopped)
    assert sweep_tune.replay(s, sched, trials) == {"bad": "stopped early by ASHA after 1 evaluations; q.auc 1 then"}
    assert sweep_tune.replay(sweep_tune.build_scheduler(None, {}), None, trials) == {}


def test_a_scheduler_without_a_metric_judges_the_last_return_not_the_auc_so_far():
    from warp_sro.jobs.sweep_spec import default_metric

    ev = {f"{m}.{k}" for m in ("q", "sr", "sr-ae") for k in ("auc", "first", "last")}
    assert default_metric(ev) == "sr-ae.last"
    assert default_metric({"q.auc", "q.last", "sr.last"}) == "q.last"  # no SR-AE: the first method's
    rep = {f"{g}.{m}.{k}" for g in ("grid-1", "grid-4") for m in ("q", "sr-ae") for k in ("auc", "last")}
    assert default_metric(rep) == "grid-4.sr-ae.last"
    assert default_metric({"sr_error"}) is None
