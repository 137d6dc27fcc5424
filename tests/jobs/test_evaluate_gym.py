"""warp-sro evaluate --gym: the paper's evaluation on a finite gymnasium env, as an evaluate run:
its files, compare reading it, the bytes of a stopped and rerun run, and clear refusals."""

import csv
import json
import os
import signal

import numpy as np
import pytest

from warp_sro import cli
from warp_sro.runs import results
from warp_sro.tabular import finite_evaluate

GYM = ["--gym", "FrozenLake-v1", "--gym-kwargs", "is_slippery=False", "--methods", "q,sr,covering-nu",
       "--pairs", "6", "--seeds", "2", "--steps", "3000", "--evals", "4", "--finite.transitions", "4000", "--quiet"]


def test_a_gym_evaluation_writes_an_evaluate_run_that_compare_reads(tmp_path):
    out = tmp_path / "ev"
    assert cli.main(["evaluate", *GYM, "--no-rrd", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "curves.csv").open()))
    assert len(rows) == 3 * 2 * 4 and rows[0]["method"] == "q"
    s = json.loads((out / "summary.json").read_text())
    assert list(s["methods"]) == ["q", "sr", "covering-nu"] and s["task"]["deterministic"]
    assert s["task"]["model"].startswith("the env's own table")
    for r in s["methods"].values():  # the real env agrees with the model exactly on a deterministic env
        np.testing.assert_allclose(r["final_undiscounted_real_env"]["per_seed"], r["final_undiscounted_model"]["per_seed"],
                                   rtol=1e-6)
    assert set(s["subgoals"]) == {"sr", "eigen", "covering"}
    r = results.read_returns(out)
    assert r.returns.shape == (4, 3, 2, 6) and (r.goals == -1).all() and r.starts.shape == (2, 6)
    assert (out / "curves.png").stat().st_size > 0 and (out / "metrics.csv").exists()
    cmp = tmp_path / "cmp"
    assert cli.main(["compare", str(out), "--out", str(cmp)]) == 0
    assert "covering-NU" in (cmp / "compare.md").read_text()


def test_a_stopped_gym_evaluation_reruns_to_the_same_bytes(tmp_path, monkeypatch):
    full = tmp_path / "full"
    assert cli.main(["evaluate", *GYM, "--no-rrd", "--out", str(full)]) == 0
    part = tmp_path / "part"
    original = finite_evaluate.FiniteLearners.evaluate
    calls = {"n": 0}

    def evaluate(self, horizon):
        calls["n"] += 1
        if calls["n"] == 2:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C during the run
        return original(self, horizon)

    monkeypatch.setattr(finite_evaluate.FiniteLearners, "evaluate", evaluate)
    assert cli.main(["evaluate", *GYM, "--no-rrd", "--out", str(part)]) == 130
    assert json.loads((part / "status.json").read_text())["state"] == "interrupted"
    monkeypatch.setattr(finite_evaluate.FiniteLearners, "evaluate", original)
    assert cli.main(["evaluate", "--resume", str(part), "--quiet", "--no-rrd"]) == 0
    for f in ("curves.csv", "returns.npz"):
        assert (full / f).read_bytes() == (part / f).read_bytes(), f


@pytest.mark.parametrize("args,needle", [
    (["--gym", "MiniGrid-DoorKey-5x5-v0"], "has a door and a key"),
    (["--gym", "CartPole-v1"], "is not Discrete"),
    (["--gym", "FrozenLake-v1", "--gym-kwargs", "map_name=9x9"], "gym_kwargs"),
    (["--gym", "FrozenLake-v1", "--k", "99"], "k = 99"),
])
def test_a_gym_evaluation_refuses_bad_input_naming_it(tmp_path, capsys, args, needle):
    assert cli.main(["evaluate", *args, "--quiet", "--no-rrd", "--out", str(tmp_path / "x")]) == 2
    assert needle in capsys.readouterr().err


@pytest.mark.slow
def test_workers_split_the_learners_and_give_one_process_bytes(tmp_path):
    pytest.importorskip("ray")
    one, two = tmp_path / "one", tmp_path / "two"
    assert cli.main(["evaluate", *GYM, "--no-rrd", "--out", str(one)]) == 0
    assert cli.main(["evaluate", *GYM, "--no-rrd", "--workers", "2", "--out", str(two)]) == 0
    for f in ("curves.csv", "returns.npz"):
        assert (one / f).read_bytes() == (two / f).read_bytes(), f
    a, b = (json.loads((d / "summary.json").read_text()) for d in (one, two))
    assert a["methods"] == b["methods"]  # the real env's check too

