import csv
import json

import numpy as np
import pytest

from warp_sro import cli, evaluate

SMALL = ["--env", "grid-1", "--pairs", "20", "--seeds", "2", "--steps", "4000", "--evals", "8",
         "--sr-updates", "200000", "--option-steps", "100000", "--quiet"]


def test_evaluate_writes_curves_summary_figures(tmp_path):
    out = tmp_path / "ev"
    assert cli.main(["evaluate", *SMALL, "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "curves.csv").open()))
    assert list(rows[0]) == ["method", "seed", "eval", "step", "return"]
    assert len(rows) == 6 * 2 * 8
    assert {r["method"] for r in rows} == set(evaluate.METHODS)
    assert [int(r["step"]) for r in rows[:8]] == [500 * (i + 1) for i in range(8)]
    s = json.loads((out / "summary.json").read_text())
    for m in evaluate.METHODS:
        auc = s["methods"][m]["auc"]
        assert len(auc["per_seed"]) == 2 and auc["se"] >= 0
        per = [np.mean([float(r["return"]) for r in rows if r["method"] == m and int(r["seed"]) == k]) for k in (0, 1)]
        np.testing.assert_allclose(auc["per_seed"], per, rtol=1e-5)
    for f in ("curves.png", "visitation.png", "run.rrd", "config.json"):
        assert (out / f).stat().st_size > 0
    assert not (out / "checkpoint.npz").exists()
    # The recording holds each method's curve, one point per evaluation, and the visitation maps.
    from rerun.chunk import RrdReader

    from warp_sro import recording as rec

    rows = {}
    for c in RrdReader(str(out / "run.rrd")).stream():
        rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
    for m in evaluate.METHODS:
        assert rows.get(f"/{rec.EVAL_RETURN}/{m}", 0) == 8, (m, sorted(rows))
    assert any(p.startswith(f"/{rec.VISITATION}/") for p in rows)
    # Refuses to overwrite without --force.
    assert cli.main(["evaluate", *SMALL, "--out", str(out)]) == 2


def test_interrupted_run_resumes_to_the_same_result(tmp_path, monkeypatch):
    full = tmp_path / "full"
    assert cli.main(["evaluate", *SMALL, "--out", str(full), "--no-rrd"]) == 0
    part = tmp_path / "part"
    calls = {"n": 0}
    original = evaluate.SMDPLearners.evaluate

    def flaky(self, horizon):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return original(self, horizon)

    monkeypatch.setattr(evaluate.SMDPLearners, "evaluate", flaky)
    assert cli.main(["evaluate", *SMALL, "--out", str(part), "--no-rrd"]) == 130
    assert (part / "checkpoint.npz").exists()
    assert len(list(csv.DictReader((part / "curves.csv").open()))) == 6 * 2 * 3  # finished work is kept
    monkeypatch.setattr(evaluate.SMDPLearners, "evaluate", original)
    assert cli.main(["evaluate", "--resume", str(part), "--quiet", "--no-rrd"]) == 0
    assert (full / "curves.csv").read_text() == (part / "curves.csv").read_text()


@pytest.mark.parametrize("args,needle", [
    (["--methods", "q,bogus"], "unknown method"),
    (["--pairs", "0"], "--pairs"),
    (["--steps", "3"], "--steps"),
])
def test_bad_protocol_is_a_clear_error(tmp_path, capsys, args, needle):
    assert cli.main(["evaluate", *SMALL, "--out", str(tmp_path / "x"), *args]) == 2
    assert needle in capsys.readouterr().err
