import json

from warp_sro import cli
from warp_sro.analysis import verdicts as reproduce


def _summary(aucs: dict, firsts: dict):
    return {"methods": {m: {"label": m, "auc": {"mean": sum(a) / len(a), "per_seed": a},
                            "first": {"mean": sum(firsts[m]) / len(firsts[m]), "per_seed": firsts[m]}}
                        for m, a in aucs.items()}}


def test_verdicts_and_paired_margins():
    s = _summary({"sr-ae": [5.0, 5.2, 5.1], "sr-nu": [4.0, 4.1, 4.2], "q": [1.0, 1.0, 1.0]},
                 {"sr-ae": [1.0, 1.1, 0.9], "sr-nu": [1.05, 1.0, 1.0], "q": [0.0, 0.0, 0.0]})
    v = reproduce.verdicts({"g": s})["g"]
    assert v["best_auc"] == "sr-ae" and v["sr_ae_best_auc"]
    m = v["sr_ae_margin_auc"]
    assert m["vs"] == "sr-nu" and abs(m["mean"] - 1.0) < 1e-9 and m["clear"]
    f = v["sr_ae_margin_first"]  # 1.0 vs 1.0167 on average: not a clear difference
    assert f["vs"] == "sr-nu" and not f["clear"] and v["best_first"] == "sr-nu"


def test_a_margin_is_clear_by_its_95_t_interval_not_by_2_standard_errors():
    # Paired differences 0.4, 0.1, 0.5, -0.1, 0.3: mean 0.24, s.e. 0.1077 (2.23 s.e., past the old
    # 2-s.e. rule), t_4 = 2.776 so the interval is 0.24 -/+ 0.299 = [-0.059, 0.539]: it holds 0.
    rival = [1.0, 1.0, 1.0, 1.0, 1.0]
    s = _summary({"sr-ae": [1.4, 1.1, 1.5, 0.9, 1.3], "sr-nu": rival},
                 {"sr-ae": [2.0] * 5, "sr-nu": [1.0, 1.1, 0.9, 1.0, 1.0]})
    m = reproduce.verdicts({"g": s})["g"]["sr_ae_margin_auc"]
    assert abs(m["mean"] - 0.24) < 1e-12 and abs(m["se"] - 0.10770329614269007) < 1e-12
    assert abs(m["ci"][0] - (0.24 - 2.7764451051977987 * m["se"])) < 1e-9 and not m["clear"]
    first = reproduce.verdicts({"g": s})["g"]["sr_ae_margin_first"]
    assert first["clear"] and first["ci"][0] > 0
    one = reproduce.verdicts({"g": _summary({"sr-ae": [2.0], "sr-nu": [1.0]}, {"sr-ae": [1.0], "sr-nu": [1.0]})})
    assert one["g"]["sr_ae_margin_auc"]["ci"] is None and not one["g"]["sr_ae_margin_auc"]["clear"]


def test_reproduce_writes_a_report(tmp_path):
    out = tmp_path / "rep"
    args = ["reproduce", "--grids", "grid-1,grid-2", "--steps-scale", "0.08", "--pairs", "10", "--seeds", "2",
            "--evals", "4", "--methods", "q,sr,sr-ae", "--sr-updates", "100000", "--option-steps", "50000",
            "--quiet", "--no-rrd", "--out", str(out)]
    assert cli.main(args) == 0
    report = (out / "report.md").read_text()
    assert "## grid-1" in report and "## grid-2" in report and "SR-AE minus" in report
    v = json.loads((out / "verdicts.json").read_text())
    assert set(v) == {"grid-1", "grid-2"}
    assert (out / "figure4c.png").stat().st_size > 0
    # A finished run is not resumed; an interrupted one keeps its finished grids (not retrained).
    assert cli.main(args[:-2] + ["--out", str(out), "--resume"]) == 2
    status = json.loads((out / "status.json").read_text())
    (out / "status.json").write_text(json.dumps({**status, "state": "interrupted"}))
    kept = {g: (out / g / "curves.csv").stat().st_mtime_ns for g in ("grid-1", "grid-2")}
    assert cli.main(args[:-2] + ["--out", str(out), "--resume"]) == 0
    assert {g: (out / g / "curves.csv").stat().st_mtime_ns for g in kept} == kept
