"""warp-sro compare: tables and a figure across runs and sweeps. Fixtures: tiny evaluate runs (about
1 s each) and folders built by hand."""

import csv
import json
import math
import shutil

import matplotlib.image as mpimg
import numpy as np
import pytest

from warp_sro import cli, jobs
from warp_sro.jobs import compare as cmp
from warp_sro.jobs import compare_stats as cs
from warp_sro.runs import results

TINY = ["--env", "grid-1", "--pairs", "8", "--seeds", "2", "--steps", "800", "--evals", "4", "--sr-updates", "20000",
        "--option-steps", "10000", "--quiet", "--no-rrd"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Three evaluate runs: e=5 seed 0, e=5 seed 1 (a replicate), e=10 seed 0."""
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for name, extra in (("a", ["--e", "5", "--seed", "0"]), ("b", ["--e", "5", "--seed", "1"]),
                        ("c", ["--e", "10", "--seed", "0"])):
        assert cli.main(["evaluate", *TINY, *extra, "--out", str(root / name)]) == 0
        out[name] = root / name
    return out


def _per_seed_auc(run, method):
    """AUC per seed by hand, from curves.csv: the mean return over the evaluations."""
    rows = [r for r in csv.DictReader((run / "curves.csv").open()) if r["method"] == method]
    seeds = sorted({int(r["seed"]) for r in rows})
    return [np.mean([float(r["return"]) for r in rows if int(r["seed"]) == s]) for s in seeds]


def _row(c, method, **group):
    found = [r for r in c.rows if r.item == method and dict(zip(c.fields, r.group)) == group]
    assert len(found) == 1, (method, group, [(r.item, r.group) for r in c.rows])
    return found[0]


@pytest.mark.slow
def test_groups_by_the_field_that_differs_and_pools_seeds(runs, tmp_path):
    c = cmp.compare([runs["a"], runs["b"], runs["c"]], out=tmp_path / "cmp")
    assert c.fields == ["e"]  # seed differs too, but it tells replicates apart
    for m in ("sr-ae", "q"):
        r = _row(c, m, e=5.0)
        assert r.runs == 2
        x = _per_seed_auc(runs["a"], m) + _per_seed_auc(runs["b"], m)  # 2 runs x 2 seeds, pooled
        mean = sum(x) / 4
        se = math.sqrt(sum((v - mean) ** 2 for v in x) / 3) / math.sqrt(4)
        got_mean, got_se, n = r.stats["auc"]
        assert n == 4
        np.testing.assert_allclose([got_mean, got_se], [mean, se], rtol=1e-5, atol=1e-7)
        # first/last: the pooled per-seed values of summary.json
        first = [v for k in "ab" for v in json.loads((runs[k] / "summary.json").read_text())["methods"][m]["first"]
                 ["per_seed"]]
        np.testing.assert_allclose(r.stats["first"][:2], [np.mean(first), np.std(first, ddof=1) / 2], rtol=1e-9)
        assert _row(c, m, e=10.0).runs == 1
    # The files: a markdown table, a csv with the same numbers, a figure.
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "Grouped by e" in md and "| e " in md and "SR-AE" in md and "2 / 4" in md and "![compare](compare.png)" in md
    rows = list(csv.DictReader((tmp_path / "cmp" / "compare.csv").open()))
    assert list(rows[0])[:7] == ["env", "e", "method", "label", "runs", "n", "auc_mean"]
    got = [r for r in rows if r["method"] == "sr-ae" and float(r["e"]) == 5.0]
    assert len(got) == 1 and int(got[0]["n"]) == 4
    np.testing.assert_allclose(float(got[0]["auc_se"]), _row(c, "sr-ae", e=5.0).stats["auc"][1], rtol=1e-12)
    img = mpimg.imread(tmp_path / "cmp" / "compare.png")
    assert img.shape[0] > 300 and img.shape[1] > 600


def test_by_a_field_pools_what_else_differs_and_names_unknown_fields(runs, tmp_path, capsys):
    c = cmp.compare([runs["a"], runs["b"], runs["c"]], by=["seed"], out=tmp_path / "s")
    assert c.fields == ["seed"]
    assert _row(c, "sr", seed=0).runs == 2 and _row(c, "sr", seed=1).runs == 1
    assert any("also differ in e" in n for n in c.notes)  # a and c pooled, though their e differ
    # The command line: repeated --by, dashes as in the flags; the table is printed.
    assert cli.main(["compare", str(runs["a"]), str(runs["c"]), "--by", "e", "--by", "sr.alpha-final",
                     "--out", str(tmp_path / "cli")]) == 0
    printed = capsys.readouterr().out
    assert "sr.alpha_final" in printed and "SR-AE" in printed
    assert next(csv.reader((tmp_path / "cli" / "compare.csv").open()))[:3] == ["env", "e", "sr.alpha_final"]
    with pytest.raises(cmp.CompareError, match=r"--by sr\.gama: no run has that setting; did you mean sr\.gamma"):
        cmp.compare([runs["a"]], by=["sr.gama"], out=tmp_path / "x")


def test_reads_a_sweep_folder(runs, tmp_path):
    sweep = tmp_path / "sweep"
    (sweep / "trials").mkdir(parents=True)
    shutil.copytree(runs["a"], sweep / "trials" / "e_5")
    shutil.copytree(runs["c"], sweep / "trials" / "e_10")
    trials = [{"name": "e_5", "overrides": {"e": 5.0}, "status": "complete", "error": None, "folder": "trials/e_5"},
              {"name": "e_10", "overrides": {"e": 10.0}, "status": "complete", "error": None,
               "folder": str(sweep / "trials" / "e_10")},
              {"name": "e_20", "overrides": {"e": 20.0}, "status": "failed", "error": "ValueError: boom",
               "folder": "trials/e_20"}]
    (sweep / "sweep.json").write_text(json.dumps({"job": "evaluate", "spec": {"axes": {"e": [5, 10, 20]}},
                                                  "trials": trials}))
    c = cmp.compare([sweep], out=tmp_path / "cmp")
    assert c.fields == ["e"] and len(c.units) == 2
    assert [u.name for u in c.units] == ["sweep/e_5", "sweep/e_10"]
    assert any("e_20 left out (failed: ValueError: boom)" in n for n in c.notes)
    np.testing.assert_allclose(_row(c, "sr", e=10.0).stats["auc"][0],
                               np.mean(_per_seed_auc(runs["c"], "sr")), rtol=1e-5)
    # A sweep and a run together: the run pools with the sweep's trial of the same e.
    c2 = cmp.compare([sweep, runs["b"]], out=tmp_path / "cmp2")
    assert _row(c2, "sr", e=5.0).runs == 2
    assert "sweep/e_20" not in (tmp_path / "cmp" / "compare.md").read_text().split("## Notes")[0]


def test_refuses_what_is_not_a_run_naming_the_path(runs, tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli.main(["compare", str(empty), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{empty} is not a run folder or a sweep folder" in err and "no config.json" in err
    with pytest.raises(cmp.CompareError, match="no such file or folder"):
        cmp.compare([tmp_path / "missing"], out=tmp_path / "o")
    # A folder of runs: the refusal lists them.
    parent = tmp_path / "parent"
    shutil.copytree(runs["a"], parent / "a")
    with pytest.raises(cmp.CompareError, match=r"it holds these: a \(name them"):
        cmp.compare([parent], out=tmp_path / "o")
    # Runs of different jobs.
    sg = tmp_path / "sg"
    sg.mkdir()
    (sg / "config.json").write_text(json.dumps({"job": "subgoals", "config": {"env": "grid-1"}}))
    (sg / "subgoals.json").write_text(json.dumps({"sr_error": 0.1}))
    with pytest.raises(cmp.CompareError, match=r"runs of different jobs: .*a is an evaluate run, .*sg is a subgoals"):
        cmp.compare([runs["a"], sg], out=tmp_path / "o")
    # An unfinished run: no summary.json.
    part = tmp_path / "part"
    shutil.copytree(runs["a"], part)
    (part / "summary.json").unlink()
    (part / "status.json").write_text(json.dumps({"job": "evaluate", "state": "interrupted"}))
    with pytest.raises(cmp.CompareError, match=r"part: no summary.json \(the run is interrupted; continue it with "
                                               r"warp-sro evaluate --resume"):
        cmp.compare([part], out=tmp_path / "o")
    # A config.json that is not a run's.
    odd = tmp_path / "odd"
    odd.mkdir()
    (odd / "config.json").write_text("{}")
    with pytest.raises(cmp.CompareError, match="not a warp-sro run's config.json"):
        cmp.compare([odd], out=tmp_path / "o")


def _fake_run(folder, job, config, summary, name="summary.json"):
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"job": job, "config": config}))
    (folder / "status.json").write_text(json.dumps({"job": job, "state": "complete"}))
    (folder / name).write_text(json.dumps(summary))
    return folder


def test_headline_numbers_of_other_jobs_and_every_leaf(tmp_path):
    sgs = [_fake_run(tmp_path / f"sg{i}", "subgoals", {"env": "grid-1", "seed": i, "sr": {"updates": u}},
                     {"sr_error": e, "inertia": 10.0 + i, "options_terminate_from_every_state": True}, "subgoals.json")
           for i, (u, e) in enumerate([(1000, 0.5), (1000, 0.3), (1000, 0.4), (2000, 0.1)])]
    c = cmp.compare(sgs, out=tmp_path / "sg")
    assert c.fields == ["sr.updates"]
    r = _row(c, "", **{"sr.updates": 1000})
    assert r.runs == 3
    np.testing.assert_allclose(r.stats["sr_error"][:2], [0.4, 0.1 / math.sqrt(3)])  # sd 0.1 over 3 runs
    assert _row(c, "", **{"sr.updates": 2000}).stats["sr_error"] == (0.1, None, 1)  # one run: no s.e.
    assert "0.400 ± 0.058" in c.text and "| runs |" in c.text.replace("  ", " ")
    assert "0.100 (1 seed)" in c.text and "nan" not in c.text.lower() and "± 0.000" not in c.text
    one = next(r for r in csv.DictReader((tmp_path / "sg" / "compare.csv").open()) if r["sr.updates"] == "2000")
    assert (one["sr_error_mean"], one["sr_error_se"], one["n"]) == ("0.1", "", "1")  # no s.e.: an empty cell
    assert (tmp_path / "sg" / "compare.png").stat().st_size > 0
    fetch = [_fake_run(tmp_path / f"f{i}", "fetch", {"k": 2, "seed": i}, {
        "confusion_diagonal_fraction": f, "confusion_ee_diagonal_fraction": 0.5, "options_mostly_in_own_cluster_psi": o,
        "options_whose_reward_peaks_nearest_own_centre": 1, "options": [{}, {}]}) for i, (f, o) in
        enumerate([(0.6, 1), (0.8, 2)])]
    c = cmp.compare(fetch, out=tmp_path / "f")
    r = _row(c, "")
    np.testing.assert_allclose(r.stats["rollouts_own_cluster_psi"][:2], [0.7, 0.1])
    np.testing.assert_allclose(r.stats["options_own_cluster_psi"][:2], [0.75, 0.25])
    # --all (and a job without a rule): every numeric leaf, a per-seed entry pooled per seed.
    c = cmp.compare(fetch, out=tmp_path / "all", every=True)
    assert {r.item for r in c.rows} >= {"confusion_diagonal_fraction", "options_mostly_in_own_cluster_psi"}
    assert not (tmp_path / "all" / "compare.png").exists()


def test_a_truncated_curves_csv_is_refused_naming_the_file_and_line(runs, tmp_path, capsys):
    run = tmp_path / "cut"
    shutil.copytree(runs["a"], run)
    text = (run / "curves.csv").read_bytes()
    (run / "curves.csv").write_bytes(text[:-3])  # the last row loses a digit and its line end
    assert cli.main(["compare", str(run), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    lines = text.count(b"\n")
    assert err.splitlines() == [err.strip()] and err.startswith("warp-sro compare: error: ")
    assert f"{run}/curves.csv, line {lines}: the last row" in err and f"--resume --out {run}" in err


# ---------------------------------------------------------------- intervals, IQM, improvement, profiles


@pytest.mark.slow
def test_intervals_iqm_improvement_and_profiles(runs, tmp_path, capsys):
    from warp_sro.analysis import bootstrap, stats

    paths = [runs["a"], runs["b"], runs["c"]]
    # t: the mean and its Student-t interval (3 d.o.f. for 4 pooled seeds), by hand
    c = cmp.compare(paths, out=tmp_path / "t", ci="t")
    x = _per_seed_auc(runs["a"], "sr-ae") + _per_seed_auc(runs["b"], "sr-ae")
    point, ci, n = _row(c, "sr-ae", e=5.0).est["auc"]
    m, se = np.mean(x), np.std(x, ddof=1) / 2
    assert n == 4 and point == pytest.approx(m, rel=1e-5)
    np.testing.assert_allclose(ci, [m - 3.182446305 * se, m + 3.182446305 * se], rtol=1e-5, atol=1e-7)
    lo, hi = _row(c, "sr-ae", e=10.0).est["auc"][1]  # one run of 2 seeds: t(0.975, 1) = 12.7
    y = _per_seed_auc(runs["c"], "sr-ae")
    assert hi - lo == pytest.approx(2 * 12.70620474 * np.std(y, ddof=1) / np.sqrt(2), rel=1e-5)
    rows = list(csv.DictReader((tmp_path / "t" / "compare.csv").open()))
    assert {"auc_mean", "auc_low", "auc_high"} <= set(rows[0]) and "auc_se" not in rows[0]
    md = (tmp_path / "t" / "compare.md").read_text()
    assert "95 % Student-t interval" in md and "## Probability of improvement" in md
    assert "![performance profiles](compare_profile.png)" in md
    # iqm: the bootstrap's (the default interval of the IQM), reproducible
    c = cmp.compare(paths, out=tmp_path / "iqm", stat="iqm")
    point, ci, n = _row(c, "sr-ae", e=5.0).est["auc"]
    e = bootstrap.estimate(_row(c, "sr-ae", e=5.0).values["auc"], "iqm")
    assert point == stats.iqm(_row(c, "sr-ae", e=5.0).values["auc"]) and ci == e.ci and ci[0] <= point <= ci[1]
    assert "IQM (interquartile mean)" in (tmp_path / "iqm" / "compare.md").read_text()
    assert mpimg.imread(tmp_path / "iqm" / "compare_profile.png").shape[1] > 400
    # P(X > Y) between the items of a group: bootstrap.improvement of their pooled per-seed AUCs
    p = [r for r in cs.improvement(c, str) if r["x"] == "SR-AE" and r["y"] == "Eigen-options" and "5" in r["within"]]
    assert len(p) == 1
    want = bootstrap.improvement(x, _per_seed_auc(runs["a"], "eigen") + _per_seed_auc(runs["b"], "eigen"))
    assert p[0]["p"] == pytest.approx(want.point)
    # the profile's runs: every learner's AUC from returns.npz (2 seeds x 8 pairs per run)
    scores, kind = cs.profile_scores(_row(c, "sr-ae", e=5.0), "auc")
    assert scores.shape == (2 * 2 * 8,) and kind.startswith("learners")
    assert np.mean(scores) == pytest.approx(np.mean(x), rel=1e-5)
    # with several groups: a panel per grid and method, a line per group (e = 5, e = 10)
    drawn = {}

    class Figures:
        def profiles(self, panels, path, **kw):
            drawn.update(panels)

    assert cs.draw_profiles(c, tmp_path / "p.png", lambda g: "e=" + "/".join(map(str, g)), Figures()) == (True, "")
    methods = {r.label for r in c.rows}
    assert set(drawn) == {f"{r.section} · {m}" for r in c.rows for m in methods} and len(drawn) == len(methods)
    assert all(len(lines) == len({r.group for r in c.rows}) for lines in drawn.values())
    # the command line; the IQM's t interval is refused
    assert cli.main(["compare", *map(str, paths), "--stat", "iqm", "--ci", "bootstrap", "--out",
                     str(tmp_path / "cli"), "--quiet"]) == 0
    assert cli.main(["compare", *map(str, paths), "--stat", "iqm", "--ci", "t", "--out", str(tmp_path / "x")]) == 2
    assert "the IQM's interval is the bootstrap's" in capsys.readouterr().err


def test_an_interval_of_too_few_seeds_is_warned_of_by_name(runs, tmp_path):
    """With 2 seeds a 95 % bootstrap interval is about [min, max]: a FewSeedsWarning and a note in
    compare.md say so (the IQM's interval is the bootstrap's); 4 pooled seeds under t: no warning."""
    import warnings

    with pytest.warns(cs.FewSeedsWarning, match="pool only 2 value"):
        c = cmp.compare([runs["c"]], out=tmp_path / "few", stat="iqm")
    md = (tmp_path / "few" / "compare.md").read_text()
    assert "--ci bootstrap needs at least 5" in md and any("pool only 2" in n for n in c.notes)
    with warnings.catch_warnings():
        warnings.simplefilter("error", cs.FewSeedsWarning)
        cmp.compare([runs["a"], runs["b"]], out=tmp_path / "enough", ci="t")  # 4 seeds: a t interval says something
    assert cs.few_seeds([2, 4], "t") is None and cs.few_seeds([1, 4], "t") is not None
    assert cs.few_seeds([2, 8], "bootstrap") is not None and cs.few_seeds([5, 8], "bootstrap") is None
    assert cs.few_seeds([2], "se") is None  # one standard error is no 95 % claim


# ---------------------------------------------------------------- round three's defects (issue 41)


def test_a_run_named_twice_is_counted_once(runs, tmp_path):
    once = cmp.compare([runs["a"]], out=tmp_path / "one")
    thrice = cmp.compare([runs["a"], runs["a"] / "config.json", runs["a"] / "summary.json"], out=tmp_path / "three")
    assert [r.stats for r in thrice.rows] == [r.stats for r in once.rows]
    assert len(thrice.units) == 1 and sum("counted once" in n for n in thrice.notes) == 2


def test_returns_of_another_run_or_all_nan_are_refused(runs, tmp_path, capsys):
    import numpy as np

    run = tmp_path / "other"
    shutil.copytree(runs["a"], run)
    with np.load(run / "returns.npz") as z:
        d = {k: z[k] for k in z.files}
    short = {**d, "returns": d["returns"][:2], "steps": d["steps"][:2]}  # 2 evaluations in a 4-evaluation run
    np.savez(run / "returns.npz", **short)
    with pytest.raises(results.ResultsError, match="evals 2 where config.json has 4"):
        results.read_returns(run)
    np.savez(run / "returns.npz", **{**d, "returns": np.full_like(d["returns"], np.nan)})
    with pytest.raises(results.ResultsError, match="every return is NaN"):
        results.read_returns(run)
    assert cli.main(["compare", str(run), "--out", str(tmp_path / "o")]) == 2
    assert "returns.npz does not belong to its run" in capsys.readouterr().err


def test_a_failed_compare_keeps_the_earlier_comparison(runs, tmp_path):
    out = tmp_path / "o"
    assert cli.main(["compare", str(runs["a"]), "--out", str(out)]) == 0
    before = {f: (out / f).read_bytes() for f in ("compare.md", "compare.csv", "compare.png", "compare_profile.png")}
    run = tmp_path / "damaged"
    shutil.copytree(runs["b"], run)
    (run / "returns.npz").write_bytes(b"not a zip file")
    assert cli.main(["compare", str(run), "--out", str(out)]) == 2
    assert {f: (out / f).read_bytes() for f in before} == before
    assert not [p for p in out.iterdir() if p.name.startswith(".compare-")]  # no scratch folder left


def test_headline_numbers_of_each_job():
    """Each job's Job.compare rule reads its own summary; reproduce reports as evaluate does."""
    assert jobs.get("reproduce").compare is jobs.get("evaluate").compare
    ev = {"methods": {"sr": {"auc": {"per_seed": [1, 2]}, "first": {"per_seed": [0, 1]}, "last": {"mean": 3.0}}}}
    assert list(jobs.get("evaluate").compare.items(ev)) == [
        ("sr", "SR-options", {"auc": [1.0, 2.0], "first": [0.0, 1.0], "last": [3.0]})]
    fetch = {"options": [{}, {}, {}, {}], "confusion_diagonal_fraction": 0.9, "options_mostly_in_own_cluster_psi": 3}
    (_, _, got), = jobs.get("fetch").compare.items(fetch)
    assert got["options_own_cluster_psi"] == [0.75] and got["rollouts_own_cluster_psi"] == [0.9]
    assert got["reward_peak_own_centre"] == []
    inc = {"equal_budget": {"incremental": {"states_reached": {"per_seed": [10, 12]}}}}
    assert [k for k, _, _ in jobs.get("incremental").compare.items(inc)] == ["incremental"]
    assert math.isclose(next(jobs.get("subgoals").compare.items({"sr_error": 0.25}))[2]["sr_error"][0], 0.25)
