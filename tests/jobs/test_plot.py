"""warp-sro plot: figures redrawn from a run's files are the job's own, pixel for pixel; a sweep
redraws its complete trials; a curves.csv cut short ends the command with exit code 2 and one line
naming the file, the line and what to do. Fixtures: a tiny evaluate run (about 1 s)."""

import json
import shutil

import matplotlib.image as mpimg
import numpy as np
import pytest

from warp_sro import cli
from warp_sro.jobs import plot as plot_job

TINY = ["--env", "grid-1", "--pairs", "8", "--seeds", "2", "--steps", "800", "--evals", "4", "--sr-updates", "20000",
        "--option-steps", "10000", "--quiet", "--no-rrd"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One evaluate run: 6 methods x 2 seeds x 4 evaluations, 48 rows of curves.csv."""
    out = tmp_path_factory.mktemp("runs") / "a"
    assert cli.main(["evaluate", *TINY, "--out", str(out)]) == 0
    return out


def _pixels(folder, names):
    return {n: mpimg.imread(folder / n) for n in names}


def test_plot_redraws_the_figures_of_an_evaluate_run(run, tmp_path, capsys):
    one = tmp_path / "run"
    shutil.copytree(run, one)
    names = ["curves.png", "visitation.png"]
    before = _pixels(one, names)
    for n in names:
        (one / n).unlink()
    assert cli.main(["plot", str(one)]) == 0
    assert "redrew curves.png, visitation.png" in capsys.readouterr().out
    after = _pixels(one, names)
    for n in names:
        assert np.array_equal(before[n], after[n]), n  # the same function on the same data
    # Without .visits.npy: curves.png only, and a note.
    (one / ".visits.npy").unlink()
    (one / "curves.png").unlink()
    files, notes = plot_job.plot(one)
    assert [f.name for f in files] == ["curves.png"] and "no .visits.npy" in notes[0]
    assert np.array_equal(mpimg.imread(one / "curves.png"), before["curves.png"])
    assert not [p for p in one.iterdir() if p.name.startswith(".plot")]  # the scratch folder is gone
    assert cli.main(["plot", str(tmp_path)]) == 2
    assert "is not a run folder or a sweep folder" in capsys.readouterr().err


def test_plot_redraws_each_complete_trial_of_a_sweep_once(run, tmp_path):
    sweep = tmp_path / "sweep"
    shutil.copytree(run, sweep / "trials" / "e_5")
    (sweep / "trials" / "e_5" / "curves.png").unlink()
    trials = [{"name": "e_5", "overrides": {"e": 5.0}, "status": "complete", "folder": "trials/e_5"},
              {"name": "e_20", "overrides": {"e": 20.0}, "status": "failed", "error": "ValueError: boom",
               "folder": "trials/e_20"}]
    (sweep / "sweep.json").write_text(json.dumps({"job": "evaluate", "trials": trials}))
    files, notes = plot_job.plot(sweep)
    assert [str(f.relative_to(sweep)) for f in files] == ["trials/e_5/curves.png", "trials/e_5/visitation.png"]
    assert notes == [f"{sweep}: trial e_20 left out (failed: ValueError: boom)"]
    assert (sweep / "trials" / "e_5" / "curves.png").is_file()


def _cut(text: bytes, case: str) -> tuple[bytes, str]:
    """curves.csv damaged as ``case``; the words the refusal must hold."""
    rows = text.split(b"\r\n")[:-1]  # header + 48 rows, each ended by \r\n
    assert len(rows) == 49
    keep = b"".join(r + b"\r\n" for r in rows[:30])  # header + 29 rows
    if case == "mid_row":  # the file ends in the middle of line 31
        return keep + rows[30][:5], "line 31: the last row ('" + rows[30][:5].decode() + "') has no line end"
    if case == "mid_return":  # the last row loses a digit of its return and its line end
        return text[:-3], "line 49: the last row"
    if case == "row_boundary":  # rows 1-29: methods 1-3 (8 rows each) and 5 rows of the fourth
        return keep, "line 30: the file ends without a row of"
    if case == "method_boundary":  # the rows of two methods, none of the other four
        return b"".join(r + b"\r\n" for r in rows[:17]), "line 17: the file ends without rows of"
    if case == "no_return":  # line 10 has an empty return
        bad = rows[9].rsplit(b",", 1)[0] + b","
        return b"".join(r + b"\r\n" for r in rows[:9] + [bad] + rows[10:]), \
            "line 10: a seed, eval, step or return that is not a number"
    if case == "short_row":  # line 10 has no return field
        bad = rows[9].rsplit(b",", 1)[0]
        return b"".join(r + b"\r\n" for r in rows[:9] + [bad] + rows[10:]), \
            "line 10: 4 fields where the header has 5"
    if case == "header_cut":
        return text[:10], "line 1: the header lacks"
    raise AssertionError(case)


@pytest.mark.parametrize("case", ["mid_row", "mid_return", "row_boundary", "method_boundary", "no_return",
                                  "short_row", "header_cut"])
def test_plot_refuses_a_curves_csv_cut_short_with_exit_2_and_one_line(run, tmp_path, capsys, case):
    one = tmp_path / "run"
    shutil.copytree(run, one)
    damaged, words = _cut((one / "curves.csv").read_bytes(), case)
    (one / "curves.csv").write_bytes(damaged)
    assert cli.main(["plot", str(one)]) == 2
    captured = capsys.readouterr()
    err = captured.err
    assert err.count("\n") == 1 and err.startswith("warp-sro plot: error: "), err
    assert f"{one}/curves.csv, {words}" in err, err
    assert "the file is cut short or damaged" in err
    assert (f"rerun the run (warp-sro evaluate --config {one}/config.json --out NEW_FOLDER) or, if it was "
            f"interrupted, continue it (warp-sro evaluate --resume --out {one})") in err
    assert "Traceback" not in captured.out + err


def test_plot_of_a_run_with_no_evaluation_yet_says_so(run, tmp_path, capsys):
    one = tmp_path / "run"
    shutil.copytree(run, one)
    (one / "curves.csv").write_bytes(b"method,seed,eval,step,return\r\n")
    assert cli.main(["plot", str(one)]) == 2
    assert capsys.readouterr().err == (f"warp-sro plot: error: {one}/curves.csv: no rows yet (the run finished no "
                                       "evaluation), nothing to draw from\n")


@pytest.mark.slow
@pytest.mark.parametrize("job", ["subgoals", "incremental", "reproduce"])
def test_plot_redraws_the_figures_of_other_jobs(job, tmp_path):
    out = tmp_path / job
    args = {"subgoals": ["--env", "grid-1", "--sr-updates", "20000", "--option-steps", "10000"],
            "incremental": ["--env", "grid-1", "--seeds", "2", "--incremental.iterations", "3",
                            "--incremental.episodes", "3", "--options.steps", "2000"],
            "reproduce": ["--grids", "grid-1", "--pairs", "8", "--seeds", "2", "--evals", "4", "--steps-scale", "0.005",
                          "--sr-updates", "20000", "--option-steps", "10000"]}[job]
    assert cli.main([job, *args, "--quiet", "--no-rrd", "--out", str(out)]) == 0
    names = {"subgoals": ["sr_state.png", "subgoals.png"], "incremental": ["l1_norms.png", "final_subgoals.png"],
             "reproduce": ["figure4c.png", "grid-1/curves.png", "grid-1/visitation.png"]}[job]
    before = _pixels(out, names)
    for n in names:
        (out / n).unlink()
    files, notes = plot_job.plot(out)
    assert not notes and {str(f.relative_to(out)) for f in files} >= set(names)
    after = _pixels(out, names)
    for n in names:
        assert np.array_equal(before[n], after[n]), n


def test_plot_of_a_fetch_run_says_why_it_cannot_redraw(run, tmp_path, capsys):
    """The job's record says why (Job.cannot_redraw): a fetch run's figures need what it does not save."""
    one = tmp_path / "fetch"
    shutil.copytree(run, one)
    record = json.loads((one / "config.json").read_text())
    (one / "config.json").write_text(json.dumps({**record, "job": "fetch"}))
    assert cli.main(["plot", str(one)]) == 2
    err = capsys.readouterr().err
    assert f"{one}: a fetch run's figures are drawn from the sampled end-effector positions" in err, err
