"""Nothing lost, nothing silently wrong: interrupted runs resume to the same bytes, run folders
belong to one run at a time, and damaged files get a message that says what to do."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from warp_sro import cli

HERE = Path(__file__).parent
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

    from warp_sro import recording as rec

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


@pytest.mark.parametrize("point,n,sig", KILL_POINTS)
def test_evaluate_interrupted_anywhere_resumes_to_the_same_bytes(reference, tmp_path, point, n, sig):
    out = tmp_path / "run"
    first = _driver(point, n, sig, ["evaluate", *SMALL, "--out", str(out)], tmp_path)
    assert first.returncode == (-9 if sig == "KILL" else 130), (first.returncode, first.stderr[-2000:])
    if sig != "KILL":
        assert "stopped" in first.stderr  # it says where it stopped and how to continue
    again = subprocess.run([sys.executable, "-m", "warp_sro.cli", "evaluate", "--resume", str(out), "--quiet"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert (out / "curves.csv").read_bytes() == (reference / "curves.csv").read_bytes()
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


@pytest.mark.parametrize("point,n,sig", [("eval", 6, "KILL"), ("train", 3, "INT"), ("options", 2, "KILL"),
                                         ("options", 2, "INT")])
def test_reproduce_interrupted_resumes_to_the_same_bytes(reproduce_reference, tmp_path, point, n, sig):
    out = tmp_path / "rep"
    first = _driver(point, n, sig, ["reproduce", *REPRO, "--no-rrd", "--out", str(out)], tmp_path)
    assert first.returncode == (-9 if sig == "KILL" else 130), first.stderr[-2000:]
    if sig != "KILL":
        assert "reproduce --resume" in first.stderr
    again = subprocess.run([sys.executable, "-m", "warp_sro.cli", "reproduce", *REPRO, "--no-rrd", "--resume",
                            "--out", str(out)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    for g in ("grid-1", "grid-2"):
        assert (out / g / "curves.csv").read_bytes() == (reproduce_reference / g / "curves.csv").read_bytes()
        assert _summary(out / g / "summary.json") == _summary(reproduce_reference / g / "summary.json")
    assert json.loads((out / "verdicts.json").read_text()) == json.loads(
        (reproduce_reference / "verdicts.json").read_text())
