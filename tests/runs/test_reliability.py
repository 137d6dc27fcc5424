"""Nothing lost, nothing silently wrong: interrupted runs resume to the same bytes, run folders
belong to one run at a time, and damaged files get a message that says what to do."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from interrupting import sigint_in_training

from warp_sro import cli

HERE = Path(__file__).parents[1]  # tests/: crash_driver.py
SMALL = ["--env", "grid-1", "--pairs", "20", "--seeds", "2", "--steps", "4000", "--evals", "8",
         "--checkpoint-every", "2", "--sr-updates", "200000", "--option-steps", "100000", "--quiet"]
REPRO = ["--grids", "grid-1,grid-2", "--steps-scale", "0.08", "--pairs", "10", "--seeds", "2", "--evals", "4",
         "--checkpoint-every", "1", "--methods", "q,sr,sr-ae", "--sr-updates", "100000", "--option-steps", "50000",
         "--quiet"]


def _driver(point, n, sig, args, cwd):
    env = dict(os.environ, PYTHONPATH=str(HERE.parent) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, str(HERE / "crash_driver.py"), point, str(n), sig, "--", *args],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def _summary(path):
    s = json.loads(Path(path).read_text())
    for key in ("seconds", "learner_steps_per_s"):
        s.pop(key, None)
    return s


def _eval_steps(folder: Path) -> dict:
    """method -> the set of training steps at which the recording (all its segments) has a return."""
    from rerun.chunk import RrdReader

    from warp_sro.runs import recording as rec

    steps = {}
    for seg in sorted(folder.glob("run*.rrd")):
        for c in RrdReader(str(seg)).stream():
            if c.entity_path.startswith(f"/{rec.EVAL_RETURN}/"):
                m = c.entity_path.rsplit("/", 1)[1]
                steps.setdefault(m, set()).update(c.to_record_batch().column("train_step").to_pylist())
    return steps


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "evaluate"
    assert cli.main(["evaluate", *SMALL, "--out", str(out)]) == 0
    return out


# (point, N, signal): spread over discovery (SR, options), training, evaluation, checkpoint writes
# and the figures at the end; SIGINT and SIGTERM stop at a safe point, SIGKILL at once.
KILL_POINTS = [("sr", 2, "INT"), ("sr", 5, "KILL"), ("options", 3, "KILL"), ("options", 2, "TERM"),
               ("train", 5, "INT"), ("train", 11, "KILL"), ("train", 22, "TERM"), ("eval", 3, "INT"),
               ("eval", 5, "KILL"), ("save", 4, "KILL"), ("save", 7, "INT"), ("figure", 1, "KILL")]


# Checkpoints by time (after every evaluation here, the time set tiny), stopped at the 10th file write.
BY_TIME = [*SMALL[:SMALL.index("--checkpoint-every")], "--checkpoint-every", "0", "--checkpoint-seconds", "1e-6",
           *SMALL[SMALL.index("--checkpoint-every") + 2:]]


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["KILL", "INT"])
def test_checkpoints_by_time_resume_to_the_same_bytes(reference, tmp_path, sig):
    out = tmp_path / "run"
    first = _driver("save", 10, sig, ["evaluate", *BY_TIME, "--out", str(out)], tmp_path)
    assert first.returncode == (-9 if sig == "KILL" else 130), (first.returncode, first.stderr[-2000:])
    kept = np.load(out / "checkpoint.npz")
    assert 0 < int(kept["evals_done"]) < 8  # a checkpoint written by time, mid-run
    assert cli.main(["evaluate", "--resume", str(out), "--quiet"]) == 0
    for f in ("curves.csv", "returns.npz"):
        assert (out / f).read_bytes() == (reference / f).read_bytes()
    assert _summary(out / "summary.json") == _summary(reference / "summary.json")


def test_a_short_run_writes_no_checkpoint(tmp_path, monkeypatch):
    """With the default checkpoint_seconds (60 s), a run of a few seconds writes no checkpoint."""
    from warp_sro.runs import checkpoint

    saves = []
    original = checkpoint.Checkpointer.save
    monkeypatch.setattr(checkpoint.Checkpointer, "save", lambda self, *a, **k: saves.append(1) or original(self, *a, **k))
    args = [a for i, a in enumerate(SMALL) if a != "--checkpoint-every" and SMALL[i - 1] != "--checkpoint-every"]
    assert cli.main(["evaluate", *args, "--out", str(tmp_path / "run")]) == 0
    assert saves == [] and not (tmp_path / "run" / "checkpoint.npz").exists()


@pytest.mark.slow
@pytest.mark.parametrize("point,n,sig", KILL_POINTS)
def test_evaluate_interrupted_anywhere_resumes_to_the_same_bytes(reference, tmp_path, point, n, sig):
    out = tmp_path / "run"
    first = _driver(point, n, sig, ["evaluate", *SMALL, "--out", str(out)], tmp_path)
    assert first.returncode == (-9 if sig == "KILL" else 130), (first.returncode, first.stderr[-2000:])
    if sig != "KILL":
        assert "stopped" in first.stderr  # it says where it stopped and how to continue
    assert cli.main(["evaluate", "--resume", str(out), "--quiet"]) == 0  # the resume reads only the folder
    assert (out / "curves.csv").read_bytes() == (reference / "curves.csv").read_bytes()
    assert (out / "returns.npz").read_bytes() == (reference / "returns.npz").read_bytes()
    assert _summary(out / "summary.json") == _summary(reference / "summary.json")
    every = set(range(500, 4001, 500))
    assert all(s >= every for s in _eval_steps(out).values()) and len(_eval_steps(out)) == 6
    assert json.loads((out / "status.json").read_text())["state"] == "complete"
    assert not (out / "checkpoint.npz").exists()


@pytest.fixture(scope="module")
def reproduce_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("rref") / "reproduce"
    assert cli.main(["reproduce", *REPRO, "--no-rrd", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
@pytest.mark.parametrize("point,n,sig", [("eval", 6, "KILL"), ("train", 3, "INT"), ("options", 2, "KILL"),
                                         ("options", 2, "INT")])
def test_reproduce_interrupted_resumes_to_the_same_bytes(reproduce_reference, tmp_path, point, n, sig):
    out = tmp_path / "rep"
    first = _driver(point, n, sig, ["reproduce", *REPRO, "--no-rrd", "--out", str(out)], tmp_path)
    assert first.returncode == (-9 if sig == "KILL" else 130), first.stderr[-2000:]
    if sig != "KILL":
        assert "reproduce --resume" in first.stderr
    assert cli.main(["reproduce", *REPRO, "--no-rrd", "--resume", "--out", str(out)]) == 0
    for g in ("grid-1", "grid-2"):
        assert (out / g / "curves.csv").read_bytes() == (reproduce_reference / g / "curves.csv").read_bytes()
        assert (out / g / "returns.npz").read_bytes() == (reproduce_reference / g / "returns.npz").read_bytes()
        assert _summary(out / g / "summary.json") == _summary(reproduce_reference / g / "summary.json")
    assert json.loads((out / "verdicts.json").read_text()) == json.loads(
        (reproduce_reference / "verdicts.json").read_text())


# ---------------------------------------------------------------- resuming only what belongs to the run


def _interrupted(tmp_path, monkeypatch, *extra, name="part"):
    """An evaluate run stopped by SIGINT in its 4th training block (checkpoint after evaluation 2)."""
    out = tmp_path / name
    assert sigint_in_training(monkeypatch, ["evaluate", *SMALL, *extra, "--out", str(out), "--no-rrd"]) == 130
    return out


def _set_config(out: Path, **changes):
    rec = json.loads((out / "config.json").read_text())
    rec["config"].update(changes)
    (out / "config.json").write_text(json.dumps(rec))


def test_a_discovery_made_with_other_settings_is_not_reused(tmp_path, monkeypatch, capsys):
    out = _interrupted(tmp_path, monkeypatch)
    _set_config(out, k=3)  # config.json edited after the run started; the checkpoint goes too
    (out / "checkpoint.npz").unlink()
    assert cli.main(["evaluate", "--resume", "--out", str(out), "--quiet", "--no-rrd"]) == 2
    err = capsys.readouterr().err
    assert "discovery" in err and "other settings" in err and "k" in err, err
    assert json.loads((out / "status.json").read_text())["state"] == "interrupted"  # nothing marked


def test_a_changed_map_is_refused_on_resume_from_any_folder(tmp_path, monkeypatch, capsys):
    from warp_sro.tabular import gridworld

    text = (Path(gridworld.__file__).parents[1] / "maps" / "grid-1.txt").read_text()
    mine = tmp_path / "maps" / "my.txt"
    mine.parent.mkdir()
    mine.write_text(text)
    monkeypatch.chdir(mine.parent)
    out = _interrupted(tmp_path, monkeypatch, "--env", "my.txt")
    assert json.loads((out / "config.json").read_text())["config"]["env"] == str(mine)  # stored resolved
    monkeypatch.chdir(tmp_path)  # a resume from another folder finds the same file
    rows = text.splitlines()
    r = max(i for i, row in enumerate(rows) if "." in row)
    c = rows[r].rindex(".")
    rows[r] = rows[r][:c] + "#" + rows[r][c + 1:]  # one free cell walled up
    mine.write_text("\n".join(rows) + "\n")
    assert cli.main(["evaluate", "--resume", "--out", str(out), "--quiet", "--no-rrd"]) == 2
    assert "map changed" in capsys.readouterr().err
    mine.write_text(text)  # restored: the run resumes
    assert cli.main(["evaluate", "--resume", "--out", str(out), "--quiet", "--no-rrd"]) == 0


def test_resuming_a_finished_run_is_refused_and_metrics_never_hold_a_row_twice(tmp_path, monkeypatch, capsys):
    import csv

    out = _interrupted(tmp_path, monkeypatch)
    (out / "checkpoint.npz").unlink()  # the training starts again from the beginning
    assert cli.main(["evaluate", "--resume", "--out", str(out), "--quiet", "--no-rrd"]) == 0
    rows = [tuple(r) for r in csv.reader((out / "metrics.csv").open())]
    assert len(rows) == len(set(rows)), len(rows)
    assert sum(r[0] == "train_step" for r in rows) == 8 * 6  # every evaluation of every method, once
    before = (out / "metrics.csv").read_bytes(), (out / "curves.csv").read_bytes()
    capsys.readouterr()
    assert cli.main(["evaluate", "--resume", "--out", str(out), "--quiet", "--no-rrd"]) == 2
    assert "complete, nothing to resume" in capsys.readouterr().err
    assert ((out / "metrics.csv").read_bytes(), (out / "curves.csv").read_bytes()) == before


@pytest.mark.parametrize("saved,missing", [({}, "job"), ({"job": "evaluate", "config": {}, "versions": {}}, "env"),
                                           ({"job": "evaluate", "config": {"env": "grid-1", "sr": {}}}, "sr.gamma")])
def test_an_incomplete_config_json_is_refused_and_nothing_is_marked(tmp_path, monkeypatch, capsys, saved, missing):
    out = _interrupted(tmp_path, monkeypatch)
    (out / "config.json").write_text(json.dumps(saved))
    status = (out / "status.json").read_bytes()
    capsys.readouterr()
    assert cli.main(["evaluate", "--resume", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "config.json" in err and missing in err, err
    assert (out / "status.json").read_bytes() == status


def test_resume_on_a_folder_of_another_job_names_the_command_that_works(tmp_path, capsys):
    out = tmp_path / "sg"
    assert cli.main(["subgoals", "--env", "grid-1", "--k", "2", "--sr.updates", "20000", "--options.steps", "10000",
                     "--quiet", "--no-rrd", "--out", str(out)]) == 0
    assert cli.main(["evaluate", "--resume", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"warp-sro subgoals --force --out {out}" in err and "subgoals --resume" not in err, err


@pytest.mark.slow
def test_sigterm_to_a_sharded_run_checkpoints_and_resumes_to_the_same_bytes(tmp_path, local_ray):
    """--workers 2: SIGTERM is an interrupt like SIGINT (exit 130, status interrupted, the resume
    command named), not Ray's dump; the resumed run gives the one-process bytes."""
    import signal
    import time

    longer = [*SMALL, "--steps", "200000", "--evals", "20"]  # long enough to be stopped mid-training
    reference = tmp_path / "one"
    assert cli.main(["evaluate", *longer, "--no-rrd", "--out", str(reference)]) == 0
    out = tmp_path / "w2"
    env = dict(os.environ, PYTHONPATH=str(HERE.parent) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    args = [sys.executable, "-m", "warp_sro.cli", "evaluate", *longer, "--workers", "2", "--no-rrd", "--out", str(out)]
    proc = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while not list(out.glob("checkpoint.shard-*.npz")) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)  # the shards are training (their first checkpoints are written)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err[-3000:]
    assert "--resume --workers 2" in err and "Traceback" not in err, err[-3000:]
    assert json.loads((out / "status.json").read_text())["state"] == "interrupted"
    assert cli.main(["evaluate", "--resume", "--workers", "2", "--out", str(out), "--quiet", "--no-rrd"]) == 0
    assert (out / "curves.csv").read_bytes() == (reference / "curves.csv").read_bytes()
