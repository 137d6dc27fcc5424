"""warp_sro.runs.results on folders written by hand: which folder is a run, a sweep, a trial of a sweep
(its folder holds config.json), a finished grid; the refusals (each names the path and what to do);
curves.csv read back, or refused where it is cut short; the headline numbers of a summary."""

import json

import numpy as np
import pytest

from warp_sro import jobs
from warp_sro.runs import numbers, results
from warp_sro.runs.results import ResultsError

CURVES = ("method,seed,eval,step,return\r\n"
          "q,0,0,100,1.000000\r\nq,0,1,200,2.000000\r\nq,1,0,100,3.000000\r\nq,1,1,200,4.000000\r\n"
          "sr,1,1,200,8.000000\r\nsr,0,0,100,5.000000\r\nsr,1,0,100,7.000000\r\nsr,0,1,200,6.000000\r\n")


def _write(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return path


def _run(folder, job="evaluate", config=None, state="complete", summary=None):
    _write(folder / "config.json", {"job": job, "config": config or {}, "device": "cpu"})
    _write(folder / "status.json", {"job": job, "state": state})
    if summary is not None:
        _write(folder / ("subgoals.json" if job == "subgoals" else "summary.json"), summary)
    return folder


# ---------------------------------------------------------------- curves.csv


def test_read_curves_gives_a_seed_by_eval_array_per_method(tmp_path):
    got = results.read_curves(_write(tmp_path / "curves.csv", CURVES))
    assert list(got) == ["q", "sr"]
    steps, y = got["sr"]  # rows in any order
    assert steps.dtype == np.int64 and steps.tolist() == [100, 200]
    assert y.tolist() == [[5.0, 6.0], [7.0, 8.0]]
    assert got["q"][1].tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert results.read_curves(_write(tmp_path / "h.csv", "method,seed,eval,step,return\r\n")) == {}


@pytest.mark.parametrize("text, words", [
    (CURVES[:-6], "line 9: the last row ('sr,0,1,200,6.00') has no line end"),
    (CURVES.replace("q,1,0,100,3.000000", "q,1,0,100,"), "line 4: a seed, eval, step or return that is not a number "
                                                          "('q,1,0,100,')"),
    (CURVES.replace("q,1,0,100,3.000000", "q,1,0,100"), "line 4: 4 fields where the header has 5 ('q,1,0,100')"),
    (CURVES.replace("sr,0,0,100,5.000000\r\n", ""), "line 8: the file ends without a row of sr, seed 0, eval 0 (every method has a row for "
                                                  "every seed at every evaluation)"),
    (CURVES + "q,0,0,100,1.000000\r\n", "line 10: a second row of q, seed 0, eval 0"),
    (CURVES.replace("q,0,1,200", "q,0,1,250"), "line 5: eval 1 at step 200, where an earlier row has step 250"),
    ("method,seed,eval\r\n", "line 1: the header lacks step, return (it should be method,seed,eval,step,return)"),
    ("", "line 1: the file is empty (no header)"),
])
def test_read_curves_refuses_a_damaged_file_naming_the_line(tmp_path, text, words):
    path = _write(tmp_path / "run" / "curves.csv", text)
    with pytest.raises(ResultsError) as err:
        results.read_curves(path)
    assert str(err.value) == (f"{path}, {words}; the file is cut short or damaged: rerun the job that wrote it, or "
                              "continue an interrupted run with --resume")


def test_read_curves_names_the_command_that_makes_the_file_again(tmp_path):
    rep = _run(tmp_path / "rep", "reproduce", {"grids": ["grid-1"]}, state="interrupted")
    _run(rep / "grid-1", "evaluate", {"env": "grid-1"}, state="interrupted")
    path = _write(rep / "grid-1" / "curves.csv", CURVES[:-2])
    with pytest.raises(ResultsError, match=r"line 9: the last row .*: rerun the run \(warp-sro reproduce --config "
                                           rf"{rep}/config.json --out NEW_FOLDER\) or, if it was interrupted, continue "
                                           rf"it \(warp-sro reproduce --resume --out {rep}\)$"):
        results.read_curves(path)
    with pytest.raises(ResultsError, match="the file ends without rows of sr-ae, eigen"):
        results.read_curves(_write(tmp_path / "c.csv", CURVES), methods=["q", "sr-ae", "sr", "eigen"])
    with pytest.raises(ResultsError, match="c2.csv: no rows yet"):
        results.read_curves(_write(tmp_path / "c2.csv", "method,seed,eval,step,return\r\n"), methods=["q"])


def test_pooled_curves_stack_the_seeds_of_runs_with_the_same_steps(tmp_path):
    for name in ("a", "b"):
        _write(tmp_path / name / "curves.csv", CURVES)
    _write(tmp_path / "c" / "curves.csv", CURVES.replace(",200,", ",300,"))
    (tmp_path / "d").mkdir()  # no curves.csv: left out
    got = results.pooled_curves([tmp_path / n for n in "abcd"])
    (x1, y1), (x2, y2) = got["sr"]
    assert x1.tolist() == [100, 200] and y1.shape == (4, 2) and x2.tolist() == [100, 300] and y2.shape == (2, 2)


# ---------------------------------------------------------------- runs and sweeps


def test_folder_takes_a_run_a_sweep_or_a_file_of_one_and_names_what_else_it_is(tmp_path):
    run = _run(tmp_path / "runs" / "a")
    assert results.folder(run) == run and results.folder(run / "config.json") == run
    _write(tmp_path / "sw" / "sweep.json", {"trials": []})
    assert results.folder(tmp_path / "sw" / "sweep.json") == tmp_path / "sw"
    with pytest.raises(ResultsError, match="nowhere: no such file or folder"):
        results.folder(tmp_path / "nowhere")
    with pytest.raises(ResultsError, match=r"is not a run folder or a sweep folder: it has no config.json .*; it "
                                           r"holds these: a \(name them, e.g. .*/runs/\*\)"):
        results.folder(tmp_path / "runs")
    with pytest.raises(ResultsError, match="notes.txt is a file, not a run folder or a sweep folder"):
        results.folder(_write(tmp_path / "notes.txt", "x"))


def test_sweep_folder_says_what_a_path_is_instead(tmp_path):
    run = _run(tmp_path / "run", "reproduce")
    with pytest.raises(ResultsError, match=r"is not a sweep folder: it has no sweep.json .*warp-sro sweep SPEC.*: it "
                                           r"is a run folder \(warp-sro reproduce\), not a sweep"):
        results.sweep_folder(run)
    _write(tmp_path / "all" / "s1" / "sweep.json", {"trials": []})
    with pytest.raises(ResultsError, match=r"it holds these sweeps: s1 \(name them"):
        results.sweep_folder(tmp_path / "all")
    with pytest.raises(ResultsError, match=r'bad/sweep.json has no "trials" list \(is it a warp-sro sweep\'s\?\)'):
        results.read_sweep(_write(tmp_path / "bad" / "sweep.json", {"job": "evaluate"}))


def test_a_run_its_results_and_why_they_are_missing(tmp_path):
    run = results.read_run(_run(tmp_path / "a", "evaluate", {"env": "grid-1"}, "interrupted"))
    assert (run.job, run.config, run.state, run.record["device"]) == ("evaluate", {"env": "grid-1"}, "interrupted",
                                                                      "cpu")
    with pytest.raises(ResultsError, match=rf"a: no summary.json \(the run is interrupted; continue it with warp-sro "
                                           rf"evaluate --resume --out {tmp_path / 'a'}, or leave it out\)"):
        results.read_results(run)
    sg = results.read_run(_run(tmp_path / "sg", "subgoals", summary={"sr_error": 0.1}))
    assert results.read_results(sg, "subgoals.json") == {"sr_error": 0.1}
    (got,), _ = results.outcomes(sg, *jobs.reads(sg.job))  # its job's record names the file: subgoals.json
    assert got.summary == {"sr_error": 0.1}
    _write(tmp_path / "odd" / "config.json", {"config": {}})
    with pytest.raises(ResultsError, match="is not a warp-sro run's config.json"):
        results.read_run(tmp_path / "odd")
    _write(tmp_path / "broken" / "config.json", "{not json")
    with pytest.raises(ResultsError, match="broken/config.json is damaged"):
        results.read_run(tmp_path / "broken")


def test_the_outcomes_of_a_reproduce_run_are_its_finished_grids(tmp_path):
    rep = _run(tmp_path / "rep", "reproduce", {"grids": ["grid-2", "grid-1", "grid-3"]}, "interrupted")
    _run(rep / "grid-1", config={"env": "grid-1"}, summary={"env": "grid-1"})
    _run(rep / "grid-2", config={"env": "grid-2"}, summary={"env": "grid-2"})
    _run(rep / "grid-3", config={"env": "grid-3"}, state="interrupted")  # no summary.json
    run = results.read_run(rep)
    assert results.grids(run) == (["grid-2", "grid-1"], ["grid-3"])
    found, missing = results.outcomes(run, *jobs.reads(run.job))  # reproduce's record: a run per grid inside
    assert [(o.grid, o.folder, o.config, o.summary) for o in found] == [
        ("grid-2", rep / "grid-2", {"env": "grid-2"}, {"env": "grid-2"}),
        ("grid-1", rep / "grid-1", {"env": "grid-1"}, {"env": "grid-1"})]
    assert missing == ["grid-3"]
    empty = results.read_run(_run(tmp_path / "e", "reproduce", {"grids": ["grid-1"]}, "interrupted"))
    with pytest.raises(ResultsError, match=r"a reproduce run with no finished grid \(no .*e/grid-1/summary.json\) "
                                           r"\(the run is interrupted; continue it"):
        results.outcomes(empty, *jobs.reads(empty.job))
    _write(rep / "report.md", "# ...\n\nTotal wall time: 123.4 s.\n")
    assert results.wall_time(rep) == 123.4 and results.wall_time(tmp_path / "e") is None


def test_a_trial_folder_is_the_first_named_place_that_holds_config_json(tmp_path):
    sweep = tmp_path / "sweep"
    (sweep / "moved" / "t").mkdir(parents=True)  # exists, but holds no run
    _run(sweep / "trials" / "t")
    assert results.trial_folder(sweep, {"name": "t", "folder": "moved/t"}) == sweep / "trials" / "t"
    _run(sweep / "moved" / "t")
    assert results.trial_folder(sweep, {"name": "t", "folder": "moved/t"}) == sweep / "moved" / "t"
    assert results.trial_folder(sweep, {"name": "x", "folder": "gone/x"}) == sweep / "gone" / "x"  # none: the first


def test_read_sweep_gives_each_trial_its_status(tmp_path):
    sweep = tmp_path / "sweep"
    _run(sweep / "trials" / "done")
    _run(sweep / "trials" / "rerun", state="interrupted")  # complete in sweep.json, interrupted since
    _run(sweep / "trials" / "ran", state="complete")  # no status in sweep.json: the folder's
    trials = [{"name": "done", "status": "complete", "overrides": {"e": 5}, "folder": "trials/done"},
              {"name": "rerun", "status": "complete", "folder": "trials/rerun"},
              {"name": "ran", "folder": "trials/ran"},
              {"name": "failed", "status": "failed", "error": "ValueError: boom", "folder": "trials/failed"},
              {"folder": "trials/nothing"}]
    _write(sweep / "sweep.json", {"job": "evaluate", "spec": {"name": "s"}, "seconds": 3.5, "trials": trials})
    sw = results.read_sweep(sweep / "sweep.json")
    assert (sw.folder, sw.job, sw.spec, sw.seconds) == (sweep, "evaluate", {"name": "s"}, 3.5)
    assert [(t.name, t.status) for t in sw.trials] == [("done", "complete"), ("rerun", "interrupted"),
                                                       ("ran", "complete"), ("failed", "failed"),
                                                       ("trial-4", "not run")]
    assert sw.trials[0].overrides == {"e": 5} and sw.trials[0].folder == sweep / "trials" / "done"
    assert sw.trials[3].left_out == "trial failed left out (failed: ValueError: boom)"
    assert sw.trials[1].left_out == "trial rerun left out (interrupted)"


# ---------------------------------------------------------------- the numbers of a summary


def test_per_seed_values_and_every_leaf():
    assert numbers.per_seed({"mean": 0.5, "se": 0.1, "per_seed": [0.4, 0.6]}) == [0.4, 0.6]
    assert numbers.per_seed({"mean": 0.5}) == [0.5] and numbers.per_seed(3) == [3.0]
    assert numbers.per_seed([True, False]) == [1.0, 0.0] and numbers.per_seed("x") == [] and numbers.per_seed([]) == []
    s = {"a": 1, "b": {"c": 2.5, "d": {"per_seed": [1, 2]}, "e": float("nan")}, "f": "text", "g": True}
    assert list(numbers.leaves(s)) == [("a", [1.0]), ("b.c", [2.5]), ("b.d", [1.0, 2.0]), ("g", [1.0])]


def test_read_returns_reads_what_the_evaluate_job_writes(tmp_path):
    from warp_sro.runs import files

    assert results.read_returns(tmp_path) is None  # a run without one (an earlier version's)
    r = np.arange(2 * 3 * 2 * 4, dtype=np.float32).reshape(2, 3, 2, 4)
    files.save_arrays(tmp_path / "returns.npz", returns=r, methods=np.array(["q", "sr", "sr-ae"]),
                      steps=np.array([10, 20]), seeds=np.arange(2))
    got = results.read_returns(tmp_path)
    assert got.methods == ["q", "sr", "sr-ae"] and got.steps.tolist() == [10, 20]
    np.testing.assert_array_equal(got.of("sr"), r[:, 1])
    np.testing.assert_allclose(got.auc("sr-ae"), r[:, 2].mean(axis=0))
    files.save_arrays(tmp_path / "returns.npz", returns=r, methods=np.array(["q"]), steps=np.array([10, 20]),
                      seeds=np.arange(2))
    with pytest.raises(ResultsError, match="do not match"):
        results.read_returns(tmp_path)
    (tmp_path / "returns.npz").write_bytes(b"not a zip")
    with pytest.raises(ResultsError, match="damaged"):
        results.read_returns(tmp_path / "returns.npz")
