import csv
import json

import numpy as np
import pytest

from warp_sro import cli
from warp_sro.runs import results
from warp_sro.tabular import evaluate

SMALL = ["--env", "grid-1", "--pairs", "20", "--seeds", "2", "--steps", "4000", "--evals", "8",
         "--sr-updates", "200000", "--option-steps", "100000", "--quiet"]


@pytest.mark.slow
def test_evaluate_writes_curves_summary_figures(tmp_path):
    out = tmp_path / "ev"
    assert cli.main(["evaluate", *SMALL, "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "curves.csv").open()))
    assert list(rows[0]) == ["method", "seed", "eval", "step", "return"]
    assert len(rows) == 6 * 2 * 8
    assert {r["method"] for r in rows} == set(evaluate.PAPER_METHODS)
    assert [int(r["step"]) for r in rows[:8]] == [500 * (i + 1) for i in range(8)]
    s = json.loads((out / "summary.json").read_text())
    for m in evaluate.PAPER_METHODS:  # the default methods: the paper's six
        auc = s["methods"][m]["auc"]
        assert len(auc["per_seed"]) == 2 and auc["se"] >= 0
        per = [np.mean([float(r["return"]) for r in rows if r["method"] == m and int(r["seed"]) == k]) for k in (0, 1)]
        np.testing.assert_allclose(auc["per_seed"], per, rtol=1e-5)
    r = results.read_returns(out)  # every learner's return; curves.csv holds their mean over pairs
    assert r.returns.shape == (8, 6, 2, 20) and r.returns.dtype == np.float32
    assert r.methods == list(evaluate.PAPER_METHODS) and r.steps.tolist() == [500 * (i + 1) for i in range(8)]
    assert r.seeds.tolist() == [0, 1] and r.starts.shape == r.goals.shape == (2, 20)
    curves = results.read_curves(out / "curves.csv")
    for j, m in enumerate(r.methods):
        np.testing.assert_allclose(r.returns[:, j].mean(axis=2).T, curves[m][1], atol=1e-6)
    for f in ("curves.png", "visitation.png", "run.rrd", "config.json"):
        assert (out / f).stat().st_size > 0
    assert not (out / "checkpoint.npz").exists()
    # The recording holds each method's curve, one point per evaluation, and the visitation maps.
    from rerun.chunk import RrdReader

    from warp_sro.runs import recording as rec

    rows = {}
    for c in RrdReader(str(out / "run.rrd")).stream():
        rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
    for m in evaluate.PAPER_METHODS:
        assert rows.get(f"/{rec.EVAL_RETURN}/{m}", 0) == 8, (m, sorted(rows))
    assert any(p.startswith(f"/{rec.VISITATION}/") for p in rows)
    # Refuses to overwrite without --force.
    assert cli.main(["evaluate", *SMALL, "--out", str(out)]) == 2


@pytest.mark.slow
def test_ctrl_c_stops_at_a_safe_point_and_resumes_to_the_same_result(tmp_path, monkeypatch):
    import os
    import signal

    full = tmp_path / "full"
    assert cli.main(["evaluate", *SMALL, "--out", str(full), "--no-rrd"]) == 0
    part = tmp_path / "part"
    calls = {"n": 0}
    original = evaluate.SMDPLearners.train

    def train(self, nstep, per_launch=256, stop=None):
        calls["n"] += int((self.spec.goal >= 0).all())  # the evaluation's learners (not Figure 4b's walkers)
        if calls["n"] == 4:  # Ctrl-C in the middle of a training block (between two launches)
            os.kill(os.getpid(), signal.SIGINT)
        return original(self, nstep, 64, stop)

    monkeypatch.setattr(evaluate.SMDPLearners, "train", train)
    assert cli.main(["evaluate", *SMALL, "--out", str(part), "--no-rrd"]) == 130
    assert (part / "checkpoint.npz").exists()
    assert json.loads((part / "status.json").read_text())["state"] == "interrupted"
    assert len(list(csv.DictReader((part / "curves.csv").open()))) == 6 * 2 * 3  # finished work is kept
    step = int(np.load(part / "checkpoint.npz")["step"][0])
    assert 1500 < step < 2000, step  # stopped inside the 4th block, where counter and state agree
    monkeypatch.setattr(evaluate.SMDPLearners, "train", original)
    assert cli.main(["evaluate", "--resume", str(part), "--quiet", "--no-rrd"]) == 0
    assert (full / "curves.csv").read_bytes() == (part / "curves.csv").read_bytes()
    assert (full / "returns.npz").read_bytes() == (part / "returns.npz").read_bytes()


@pytest.mark.parametrize("args,needle", [
    (["--methods", "q,bogus"], "methods = 'bogus'"),
    (["--methods", "sr,sr,q"], "sr named twice"),
    (["--pairs", "0"], "pairs = 0"),
    (["--steps", "3"], "steps = 3"),
    (["--steps", "0"], "steps = 0"),
    (["--k", "0"], "k = 0"),
    (["--eval-horizon", "0"], "eval_horizon = 0"),
    (["--eval-horizon", "-3"], "eval_horizon = -3"),
    (["--e", "-1"], "e = -1"),
    (["--e", "nan"], "e = nan"),
    (["--eps-start", "2"], "smdp.eps_start = 2"),
    (["--eps-end", "-1"], "smdp.eps_end = -1"),
    (["--seed", "-1"], "seed = -1"),
    (["--seed", str(2**31)], "31-bit"),
    (["--steps", str(2**31)], "steps = 2147483648"),
])
def test_bad_protocol_is_a_clear_error_before_anything_is_written(tmp_path, capsys, args, needle):
    assert cli.main(["evaluate", *SMALL, "--out", str(tmp_path / "x"), *args]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # validation happens before the folder is made


def test_the_learners_q_tables_are_saved_and_read_back(tmp_path):
    from warp_sro.tabular import gridworld

    out = tmp_path / "ev"
    args = ["evaluate", "--env", "grid-1", "--pairs", "6", "--seeds", "2", "--steps", "6000", "--evals", "3",
            "--methods", "q,sr-nu", "--sr.updates", "50000", "--options.steps", "50000", "--quiet", "--no-rrd"]
    assert cli.main([*args, "--save-learners", "--out", str(out)]) == 0
    saved = results.read_learners(out)
    w = gridworld.load("grid-1")
    assert saved.q.shape == (2, 2, 6, w.nstate, 5 + 4) and saved.methods == ["q", "sr-nu"]
    returns = results.read_returns(out).returns[-1]  # (methods, seeds, pairs): the last greedy evaluation
    pol = saved.greedy("q")  # Q-learning's learners: actions only
    for s in range(2):
        for p in range(6):
            state, goal, steps = int(saved.starts[s, p]), int(saved.goals[s, p]), 0
            while state != goal and steps < 200:
                state, steps = int(w.next_state[state, pol[s, p, state]]), steps + 1
            assert (state == goal) == (returns[0, s, p] > 0)  # the saved Q's greedy walk is the evaluated one
    with pytest.raises(results.ResultsError, match="holds no learner of 'eigen'"):
        saved.greedy("eigen")
    assert cli.main([*args, "--out", str(tmp_path / "plain")]) == 0 and not (tmp_path / "plain" / "learners.npz").exists()
    with pytest.raises(results.ResultsError, match="run the evaluation with --save-learners"):
        results.read_learners(tmp_path / "plain")
