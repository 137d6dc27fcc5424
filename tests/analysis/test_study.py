"""warp-sro study: the verdict rule on hand-made summaries (holds / fails / tie, the every-grid
rule, the sentence across variants), the command end to end on small fake sweep folders written
by hand (no real runs), and the refusal of paths that are not sweeps."""

import json
from pathlib import Path

import numpy as np
import pytest

from warp_sro import cli
from warp_sro.analysis import stats, study, study_fetch

METHODS = ("q", "sr", "sr-nu", "sr-ae", "eigen", "eigen-nu")


def _ms(x) -> dict:
    x = np.asarray(x, dtype=np.float64)
    return {"mean": float(x.mean()), "se": float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else None,
            "per_seed": x.tolist()}


def methods_from(auc: dict, first: dict | None = None) -> dict:
    """An evaluate summary's "methods" from per-seed AUCs (and first evaluations; default: the AUCs)."""
    first = first or auc
    return {m: {"label": study.LABELS[m], "auc": _ms(auc[m]), "first": _ms(first[m]), "last": _ms(auc[m])}
            for m in auc}


def fake_methods(means: dict, rng, seeds=5, noise=0.01, first_means: dict | None = None) -> dict:
    """Per-seed values: the method's mean + a seed effect shared by every method (what pairing
    removes) + a little noise of its own."""
    seed_effect = rng.normal(0, 0.1, seeds)
    auc = {m: mu + seed_effect + rng.normal(0, noise, seeds) for m, mu in means.items()}
    first = {m: mu + seed_effect + rng.normal(0, noise, seeds) for m, mu in (first_means or means).items()}
    return methods_from(auc, first)


def _write(path: Path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=1))


def fake_sweep(root: Path, job: str, trials: list[tuple[str, dict, object]], name: str, seconds=100.0) -> Path:
    """A sweep folder as warp-sro sweep writes it: sweep.json and a run folder per trial.

    trials: [(name, overrides, content)]; content: reproduce: {grid: methods} (or None: the
    trial failed); incremental/fetch: the summary (None: failed)."""
    root.mkdir(parents=True, exist_ok=True)
    rows = []
    for tname, overrides, content in trials:
        folder = root / "trials" / tname
        status = "complete" if content is not None else "failed"
        rows.append({"name": tname, "overrides": overrides, "folder": f"trials/{tname}", "status": status,
                     "error": "" if content is not None else "RuntimeError: out of memory"})
        cfg = {"seed": overrides.get("seed", 0), **({"k": 4} if job == "fetch" else {})}
        if job == "incremental":
            cfg = {"env": overrides.get("env", "grid-4"),
                   "incremental": {"horizon": overrides.get("incremental.horizon", 100),
                                   "episodes": overrides.get("incremental.episodes", 3)}}
        if job == "reproduce":
            cfg = {"grids": list(content or ["grid-1"])}
        _write(folder / "config.json", {"job": job, "config": cfg, "device": "cuda:0"})
        _write(folder / "status.json", {"job": job, "state": status})
        if content is None:
            continue
        if job == "reproduce":
            for g, methods in content.items():
                _write(folder / g / "summary.json", {"env": g, "methods": methods, "device": "cuda:0",
                                                     "seconds": {"discovery": 1.5, "training": 40.0,
                                                                 "visitation": 0.5}})
                _write(folder / g / "config.json", {"job": "evaluate", "config": {"env": g}})
            (folder / "report.md").write_text("# ...\n\nTotal wall time: 123.4 s.\n")
        else:
            _write(folder / "summary.json", content)
    _write(root / "sweep.json", {"job": job, "spec": {"job": job, "name": name}, "device": "cuda",
                                 "trials": rows, "seconds": seconds})
    return root


def incremental_summary(rng, reached_gain: float, spread_gain: float, seeds=5, env="grid-4", horizon=100) -> dict:
    base = rng.normal(60, 8, seeds)
    spread = rng.normal(10, 1, seeds)
    inc = {"states_reached": {"per_seed": (base + reached_gain + rng.normal(0, 1, seeds)).tolist()},
           "subgoal_spread": {"per_seed": (spread + spread_gain + rng.normal(0, 0.3, seeds)).tolist()}}
    plain = {"states_reached": {"per_seed": base.tolist()}, "subgoal_spread": {"per_seed": spread.tolist()}}
    for d in (inc, plain):
        for v in d.values():
            v["mean"] = float(np.mean(v["per_seed"]))
    return {"env": env, "seeds": seeds, "horizon": horizon,
            "equal_budget": {"incremental": inc, "plain": plain}, "seconds": {"total": 12.5}}


def fetch_summary(rng, good: bool, k=4) -> dict:
    centres = rng.uniform(-0.2, 0.2, (k, 3)) + np.array([1.3, 0.75, 0.55])
    if not good:
        centres[1] = centres[0] + 0.01  # two clusters almost on top of each other
    conf = np.eye(k, dtype=int) * 50 + 2
    if not good:
        conf[1] = [40, 5, 3, 4]
    peaks = list(range(k)) if good else [0, 0, 2, 3]
    sizes = [1000] * k if good else [1800, 200, 1000, 1000]
    options = [{"option": o, "fraction_ending_in_own_cluster_psi": float(conf[o, o] / conf[o].sum()),
                "reward_peak_nearest_centre": peaks[o], "distance_to_own_centre": 0.02 if conf[o, o] > 40 else 0.1,
                "nearest_centre": o} for o in range(k)]
    return {"cluster_sizes": sizes, "cluster_ee_centres": centres.tolist(), "options": options,
            "confusion_options_x_end_cluster": conf.tolist(),
            "confusion_diagonal_fraction": float(np.trace(conf) / conf.sum()),
            "options_mostly_in_own_cluster_psi": int(sum(int(np.argmax(conf[o]) == o) for o in range(k))),
            "options_mostly_nearest_own_centre_ee": k if good else k - 1,
            "options_whose_reward_peaks_nearest_own_centre": int(sum(p == o for o, p in enumerate(peaks))),
            "sf_loss": {"td_final": 0.01, "recon_final": 0.02}, "ppo_reward_first_last": [[0.1] * k, [0.9] * k],
            "wall_time_s": 600.0}


# ---------------------------------------------------------------- the rule


def test_verdict_is_the_95_percent_t_interval_each_way():
    # 5 seeds: t(0.975, 4) = 2.776; holds / fails when the interval mean ± 2.776 s.e. excludes 0
    assert study.verdict(1.2, 0.4, n=5) == "holds" and study.verdict(-1.2, 0.4, n=5) == "fails"
    assert study.verdict(1.0, 0.4, n=5) == "tie" and study.verdict(-1.0, 0.4, n=5) == "tie"
    assert study.verdict(1.0, 0.4, n=200) == "holds"  # many seeds: t -> 1.97
    assert study.verdict(0.0, 0.0, n=5) == "tie"
    assert study.verdict(1.0, 0.0, n=1) == "tie"  # one seed: no standard error, no verdict
    j = study.judged(1.0, 0.4, 5)  # 2.5 s.e.: beyond 2 (the earlier rule holds), within 2.776 (a tie now)
    assert j["verdict"] == "tie" and j["verdict_2se"] == "holds" and j["t"] == pytest.approx(2.776445, abs=1e-6)
    assert j["ci"] == pytest.approx([1.0 - 2.776445105 * 0.4, 1.0 + 2.776445105 * 0.4])
    assert study.judged(1.0, None, 1) == {"verdict": "tie", "ci": None, "t": None, "verdict_2se": "tie"}


def test_a_verdict_that_changes_between_the_rules_is_listed_in_the_report():
    from warp_sro.jobs import study_report

    # SR-AE minus SR-NU on a grid: 2.5 s.e. above 0 over 5 seeds: holds by 2 s.e., a tie by t(4) = 2.78
    d = np.array([0.0, 0.4, 0.05, 0.45, 0.1])
    m, se = d.mean(), d.std(ddof=1) / np.sqrt(5)
    assert 2 < m / se < 2.776
    auc = {"q": np.zeros(5), "sr": np.zeros(5), "sr-nu": np.full(5, 1.0), "sr-ae": 1.0 + d, "eigen": np.zeros(5),
           "eigen-nu": np.zeros(5)}
    summary = {"methods": {k: {"auc": {"per_seed": v.tolist(), "mean": float(v.mean())},
                               "first": {"per_seed": v.tolist(), "mean": float(v.mean())}} for k, v in auc.items()}}
    s = study.reproduce_study([{"name": "t0", "overrides": {}, "grids": {"grid-1": summary}}])
    a = s["variants"][0]["grids"]["grid-1"]["a"]
    assert a["verdict"] == "tie" and a["verdict_2se"] == "holds"
    assert a["parts"][0]["ci"][0] < 0 < a["parts"][0]["ci"][1]
    sw = {"name": "sw", "study": s}
    changes = study_report.rule_changes([sw])
    assert {(x["variant"], x["grid"], x["claim"], x["before"], x["now"]) for x in changes} >= {
        ("t0", "grid-1", "a", "holds", "tie")}
    md = "\n".join(study_report.rule_changes_md([sw]))
    assert "Verdicts the t rule changes" in md and "t(0.975, 4) = 2.78" in md
    d = stats.paired([3.0, 4.0, 5.0], [1.0, 1.5, 3.5])  # differences 2, 2.5, 1.5
    assert d["mean"] == pytest.approx(2.0) and d["se"] == pytest.approx(0.5 / np.sqrt(3)) and d["n"] == 3
    with pytest.raises(ValueError, match="same seeds"):
        stats.paired([1.0, 2.0], [1.0, 2.0, 3.0])


def _grid(ae, others, nu_minus_sr=0.3, sr_minus_eigen=0.2):
    """Hand-made per-seed AUCs: SR-AE at ``ae`` + seed effect; the rest as given."""
    seed = np.array([0.0, 0.3, -0.2, 0.1, -0.1])
    jitter = np.array([0.01, -0.01, 0.02, -0.02, 0.0])
    auc = {"q": seed + others - 0.5, "sr": seed + others, "sr-nu": seed + others + nu_minus_sr + jitter,
           "sr-ae": seed + ae + jitter[::-1], "eigen": seed + others - sr_minus_eigen + jitter,
           "eigen-nu": seed + others - sr_minus_eigen + nu_minus_sr}
    return {"methods": methods_from(auc)}


def test_grid_claims_holds_fails_and_tie_from_paired_differences():
    held = study.grid_claims("g", _grid(ae=1.0, others=0.5))
    # the best other is SR-NU (0.8): SR-AE ahead by 0.2, seed effects cancel in the pairing
    a = held["a"]["parts"][0]
    assert a["b"] == "sr-nu" and a["mean"] == pytest.approx(0.2, abs=0.02) and a["verdict"] == "holds"
    assert held["a"]["verdict"] == held["b"]["verdict"] == "holds"
    assert held["c"]["verdict"] == "holds" and [p["verdict"] for p in held["c"]["parts"]] == ["holds"] * 3
    assert held["d"]["verdict"] == "holds"

    failed = study.grid_claims("g", _grid(ae=0.3, others=0.5, sr_minus_eigen=-0.2))
    assert failed["a"]["verdict"] == "fails" and failed["a"]["parts"][0]["b"] == "eigen-nu"  # Eigen-NU leads here
    assert [p["verdict"] for p in failed["c"]["parts"]] == ["holds", "fails", "holds"]
    assert failed["c"]["verdict"] == "fails"  # one part fails: the claim fails on the grid
    assert failed["d"]["verdict"] == "fails"

    # unpaired means would say SR-AE is ahead; the paired differences scatter around 0: a tie
    tie = {m: dict(r) for m, r in _grid(ae=0.8, others=0.5)["methods"].items()}
    tie["sr-ae"] = {**tie["sr-ae"], "auc": _ms(np.array(tie["sr-nu"]["auc"]["per_seed"]) + [0.05, -0.04, 0.03, -0.05,
                                                                                           0.02])}
    t = study.grid_claims("g", {"methods": tie})
    assert t["a"]["verdict"] == "tie" and abs(t["a"]["parts"][0]["mean"]) < 2 * t["a"]["parts"][0]["se"]
    # c: two parts hold, one ties -> tie
    tie_c = study.grid_claims("g", _grid(ae=0.5005, others=0.5, nu_minus_sr=0.3))
    assert [p["verdict"] for p in tie_c["c"]["parts"]] == ["holds", "tie", "holds"] and tie_c["c"]["verdict"] == "tie"


def test_a_missing_method_is_not_measured_and_unequal_seeds_are_refused():
    m = _grid(ae=1.0, others=0.5)["methods"]
    del m["eigen-nu"]
    r = study.grid_claims("g", {"methods": m})
    assert r["c"]["parts"][2]["verdict"] == "n/a" and r["c"]["verdict"] == "n/a"  # cannot hold without Eigen-NU
    assert r["d"]["parts"][1]["verdict"] == "n/a"
    m["q"]["auc"] = _ms([0.1, 0.2])
    with pytest.raises(ValueError, match="same seeds"):
        study.grid_claims("grid-3", {"methods": m})


def test_every_grid_rule():
    h, f, t = ({"verdict": v} for v in ("holds", "fails", "tie"))
    assert study.over_grids({"g1": h, "g2": h})["verdict"] == "holds"
    r = study.over_grids({"g1": h, "g2": t, "g3": t})
    assert r["verdict"] == "tie" and r["tie_on"] == ["g2", "g3"] and r["holds_on"] == ["g1"]
    r = study.over_grids({"g1": h, "g2": f, "g3": t})
    assert r["verdict"] == "fails" and r["fails_on"] == ["g2"] and r["tie_on"] == ["g3"]
    assert study.over_grids({"g1": {"verdict": "n/a"}})["verdict"] == "n/a"


def test_variant_labels_name_zipped_twins_once_and_name_the_base():
    ov = [{"smdp.tie_rule_train": r, "smdp.tie_rule_eval": r, "eval_horizon": h}
          for r in ("lowest", "random") for h in ("None", 100)]
    labels = study.variant_labels(ov)
    assert labels[3] == "smdp.tie_rule_train=tie_rule_eval=random, eval_horizon=100"
    assert study.variant_labels([{}, {"sr.gamma": 0.9}, {"e": 5.0}], ["base", "sr.gamma=0.9", "e=5.0"]) == \
        ["base", "sr.gamma=0.9", "e=5.0"]


def test_the_sentence_across_variants():
    h = {"verdict": "holds", "fails_on": [], "tie_on": []}
    assert study.sentence("(a) X", [("A", h), ("B", h)]) == "(a) X: holds under every variant."
    rows = [("A", h), ("B", h),
            ("C", {"verdict": "fails", "fails_on": ["grid-2"], "tie_on": ["grid-3"]}),
            ("D", {"verdict": "tie", "fails_on": [], "tie_on": ["grid-1", "grid-4"]})]
    assert study.sentence("(a) X", rows) == ("(a) X: holds under `A`, `B`; fails under `C` (fails on grid-2; tie on "
                                             "grid-3); tie under `D` (tie on grid-1, grid-4).")
    assert study.sentence("(b) Y", [("A", {"verdict": "fails", "fails_on": ["grid-1"], "tie_on": []})]) == \
        "(b) Y: fails under every variant: `A` (fails on grid-1)."


def test_reproduce_study_over_variants():
    rng = np.random.default_rng(0)
    good = {"q": 0.2, "sr": 0.5, "sr-nu": 0.6, "sr-ae": 0.8, "eigen": 0.3, "eigen-nu": 0.4}
    bad = {**good, "sr-ae": 0.55}
    trials = [{"name": "eval_horizon=None", "overrides": {"eval_horizon": "None"},
               "grids": {g: {"methods": fake_methods(good, rng)} for g in ("grid-1", "grid-2")}},
              {"name": "eval_horizon=100", "overrides": {"eval_horizon": 100},
               "grids": {"grid-1": {"methods": fake_methods(good, rng)},
                         "grid-2": {"methods": fake_methods(bad, rng)}}}]
    s = study.reproduce_study(trials)
    assert [v["claims"]["a"]["verdict"] for v in s["variants"]] == ["holds", "fails"]
    assert s["variants"][1]["claims"]["a"]["fails_on"] == ["grid-2"]
    assert s["sentences"]["a"] == ("(a) SR-AE has the best area under the curve: holds under `eval_horizon=None`; "
                                   "fails under `eval_horizon=100` (fails on grid-2).")
    assert s["sentences"]["d"].endswith("holds under every variant.")


def test_incremental_and_fetch_studies():
    rng = np.random.default_rng(1)
    inc = study.incremental_study([
        {"name": "h=50", "overrides": {"incremental.horizon": 50}, "config": {"incremental": {"episodes": 3}},
         "summary": incremental_summary(rng, 15.0, 2.0)},
        {"name": "h=200", "overrides": {"incremental.horizon": 200}, "config": {"incremental": {"episodes": 3}},
         "summary": incremental_summary(rng, -15.0, 0.0)}])
    assert [r["claims"]["states_reached"]["verdict"] for r in inc["trials"]] == ["holds", "fails"]
    assert inc["trials"][0]["claims"]["subgoal_spread"]["verdict"] == "holds"
    assert "fails under `incremental.horizon=200`" in inc["sentences"]["states_reached"]

    f = study_fetch.fetch_study([{"name": f"seed={s}", "overrides": {"seed": s}, "config": {"seed": s, "k": 4},
                            "summary": fetch_summary(rng, good=s != 2)} for s in range(4)])
    assert [x["own_cluster_psi"] for x in f["seeds"]] == [4, 4, 3, 4] and f["split"] and not f["bimodal"]
    assert f["bad"] == ["seed=2"] and f["seeds"][2]["reward_peaks_own"] == 3
    rows = {r["number"]: r for r in f["good_vs_bad"]}
    gap = rows["min distance between cluster centres (m)"]
    assert gap["bad"] < gap["good"] and gap["separates"]
    # seed 2's option 1 (the smallest cluster, rank 4) ends in cluster 0, the largest
    assert f["bad_seed_options"] == [{"seed": "seed=2", "not_in_own_cluster": [1], "reward_peak_misplaced": [1],
                                      "failing": [{"option": 1, "ends_in": 0, "own_size_rank": 4,
                                                   "ends_in_size_rank": 1}]}]
    assert f["failing_touch_largest"] == {"failing": 1, "touch_largest": 1, "chance_all": 0.5}
    # one bad seed of 4: any number puts it outside the 3 good ones' range with probability 2/4
    assert f["chance_of_separation"] == 0.5
    assert rows["confusion diagonal fraction (psi)"]["criterion"] and not gap["criterion"]
    assert f["separating_numbers"]["tested"] == sum(not r["criterion"] for r in f["good_vs_bad"])
    assert f["separating_numbers"]["expected_by_chance"] == 0.5 * f["separating_numbers"]["tested"]


def test_two_modes_need_a_lower_bin_between_them_and_chance_separation_is_two_in_c_n_b():
    assert not study_fetch.bimodal_counts([0, 0, 0, 0, 4, 3])  # 4 seeds at 4 of 5, 3 at 5 of 5: adjacent, one mode
    assert study_fetch.bimodal_counts([0, 0, 3, 0, 0, 3]) and study_fetch.bimodal_counts([2, 0, 1, 0, 0, 1])
    assert not study_fetch.bimodal_counts([0, 3, 3, 0]) and not study_fetch.bimodal_counts([0, 0, 0, 0, 0, 7])
    assert study_fetch.chance_of_separation(3, 4) == 2 / 35 and study_fetch.chance_of_separation(1, 1) == 1.0
    # brute force over the labellings of 7 distinct values: 2 of the 35 put the 4 bad on one side
    import itertools
    hits = sum(max(b) < min(set(range(7)) - set(b)) or min(b) > max(set(range(7)) - set(b))
               for b in itertools.combinations(range(7), 4))
    assert hits == 2


# ---------------------------------------------------------------- the command


@pytest.mark.slow
def test_the_command_end_to_end_on_fake_sweeps(tmp_path, capsys):
    rng = np.random.default_rng(2)
    good = {"q": 0.2, "sr": 0.5, "sr-nu": 0.6, "sr-ae": 0.8, "eigen": 0.3, "eigen-nu": 0.4}
    rep = fake_sweep(tmp_path / "sweep-tie_cap", "reproduce", [
        (f"smdp.tie_rule_train={r},smdp.tie_rule_eval={r},eval_horizon={h}",
         {"smdp.tie_rule_train": r, "smdp.tie_rule_eval": r, "eval_horizon": h},
         {g: fake_methods(good if (r, g) != ("random", "grid-2") else {**good, "sr-ae": 0.45}, rng, seeds=3)
          for g in ("grid-1", "grid-2")})
        for r in ("lowest", "random") for h in ("None", 100)] + [("broken", {"eval_horizon": 7}, None)], "tie_cap")
    inc = fake_sweep(tmp_path / "sweep-inc", "incremental", [
        (f"env={e},incremental.horizon={h}", {"env": e, "incremental.horizon": h},
         incremental_summary(rng, 10.0 if h == 50 else -10.0, 1.0, env=e, horizon=h))
        for e in ("grid-4", "corridor") for h in (50, 200)],
        "incremental")
    fet = fake_sweep(tmp_path / "sweep-fetch", "fetch", [(f"seed={s}", {"seed": s}, fetch_summary(rng, s != 1))
                                                        for s in range(3)], "fetch_seeds")
    out = tmp_path / "study"
    assert cli.main(["study", str(rep), str(inc), str(fet / "sweep.json"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "fails under `smdp.tie_rule_train=tie_rule_eval=random, eval_horizon=None` (fails on grid-2)" in printed
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["report.md", "verdicts.json", "fetch_seeds_seeds.png", "incremental_differences.png",
                            "incremental_forest.png", "tie_cap_verdicts.png"]
                           + [f"tie_cap_claim_{c}.png" for c in "abcd"])
    v = json.loads((out / "verdicts.json").read_text())
    tie_cap = v["sweeps"][0]
    assert tie_cap["job"] == "reproduce" and len(tie_cap["study"]["variants"]) == 4
    assert [x["claims"]["a"]["verdict"] for x in tie_cap["study"]["variants"]] == ["holds", "holds", "fails", "fails"]
    assert any("broken left out (failed: RuntimeError: out of memory)" in n for n in tie_cap["notes"])
    assert v["sweeps"][2]["study"]["split"] is True
    md = (out / "report.md").read_text()
    for text in ("## tie_cap (reproduce: 4 of 5 trials complete)", "### Across variants", "![(a)](tie_cap_claim_a.png)",
                 "123.4 s", "whole sweep: 100.0 s", "cuda:0", "## incremental (incremental: 4 of 4",
                 "### Good seeds (all k options in their own cluster) against bad seeds",
                 "min distance between cluster centres (m)"):
        assert text in md, text
    for p in out.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_path_that_is_not_a_sweep_is_refused(tmp_path, capsys):
    assert cli.main(["study", str(tmp_path / "nowhere")]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli.main(["study", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "is not a sweep folder: it has no sweep.json" in err and "warp-sro sweep SPEC" in err
    _write(tmp_path / "run" / "config.json", {"job": "reproduce", "config": {}})
    assert cli.main(["study", str(tmp_path / "run")]) == 2
    assert "it is a run folder (warp-sro reproduce), not a sweep" in capsys.readouterr().err
    _write(tmp_path / "ev" / "sweep.json", {"job": "evaluate", "trials": []})
    assert cli.main(["study", str(tmp_path / "ev")]) == 2
    assert "warp-sro study reads sweeps of reproduce, incremental, fetch" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written


def test_two_sweeps_read_as_one_with_a_plus(tmp_path, capsys):
    """A+B: the readings of one question run as two sweeps give one section (trials in order, the
    wall times summed); sweeps of two jobs, or one trial in both, are refused."""
    rng = np.random.default_rng(3)
    good = {"q": 0.2, "sr": 0.5, "sr-nu": 0.6, "sr-ae": 0.8, "eigen": 0.3, "eigen-nu": 0.4}

    def trials(rules):
        return [(f"smdp.tie_rule_train={r},smdp.tie_rule_eval={r}", {"smdp.tie_rule_train": r, "smdp.tie_rule_eval": r},
                 {"grid-1": fake_methods(good, rng, seeds=3)}) for r in rules]

    a = fake_sweep(tmp_path / "a", "reproduce", trials(["lowest"]), "part_a", seconds=10.0)
    b = fake_sweep(tmp_path / "b", "reproduce", trials(["random", "lowest-move"]), "part_b", seconds=30.0)
    out = tmp_path / "study"
    assert cli.main(["study", f"{a}+{b}", "--out", str(out), "--quiet"]) == 0
    sw = json.loads((out / "verdicts.json").read_text())["sweeps"]
    assert len(sw) == 1 and sw[0]["name"] == "part_a + part_b" and sw[0]["seconds"] == 40.0
    assert [t["name"] for t in sw[0]["trials"]] == [f"smdp.tie_rule_train={r},smdp.tie_rule_eval={r}"
                                                   for r in ("lowest", "random", "lowest-move")]
    assert len(sw[0]["study"]["variants"]) == 3
    assert any("read as one from 2 sweeps: part_a (1 trials, 10 s); part_b (2 trials, 30 s)" in n for n in sw[0]["notes"])
    assert "## part_a + part_b (reproduce: 3 of 3 trials complete)" in (out / "report.md").read_text()
    inc = fake_sweep(tmp_path / "inc", "incremental", [("env=grid-4", {"env": "grid-4"},
                                                        incremental_summary(rng, 1.0, 1.0))], "inc")
    assert cli.main(["study", f"{a}+{inc}", "--out", str(tmp_path / "o2")]) == 2
    assert "joined sweeps must be of one job" in capsys.readouterr().err
    assert cli.main(["study", f"{a}+{a}", "--out", str(tmp_path / "o3")]) == 2
    assert "is in more than one of the joined sweeps" in capsys.readouterr().err


def test_one_seed_is_written_1_seed_and_decides_nothing(tmp_path, capsys):
    """One seed: no standard error, so every verdict is a tie and the report writes "(1 seed)",
    never "± 0.000" or nan; the figures are drawn all the same."""
    rng = np.random.default_rng(4)
    good = {"q": 0.2, "sr": 0.5, "sr-nu": 0.6, "sr-ae": 0.8, "eigen": 0.3, "eigen-nu": 0.4}
    rep = fake_sweep(tmp_path / "rep", "reproduce", [("base", {}, {"grid-1": fake_methods(good, rng, seeds=1)})], "one")
    inc = fake_sweep(tmp_path / "inc", "incremental", [("base", {}, incremental_summary(rng, 5.0, 1.0, seeds=1))],
                     "inc")
    out = tmp_path / "study"
    assert cli.main(["study", str(rep), str(inc), "--out", str(out), "--quiet"]) == 0
    v = json.loads((out / "verdicts.json").read_text())
    variant = v["sweeps"][0]["study"]["variants"][0]
    assert {c: variant["claims"][c]["verdict"] for c in "abcd"} == {c: "tie" for c in "abcd"}
    part = variant["grids"]["grid-1"]["d"]["parts"][0]  # SR - Eigen, one seed
    assert part["se"] is None and part["n"] == 1
    md = (out / "report.md").read_text()
    assert f"uniform: {part['mean']:+.3f} (1 seed) tie" in md
    assert v["sweeps"][1]["study"]["trials"][0]["claims"]["states_reached"]["se"] is None
    assert "(1 seed) **tie**" in md.split("## inc")[1]
    assert "± 0.000" not in md and "nan" not in md.lower()
    for p in out.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"



def test_before_lists_the_verdicts_that_changed_against_an_earlier_study(tmp_path, capsys):
    """--before OLD/verdicts.json: the report names each (variant, grid, claim) whose verdict
    changed, with both paired differences; an unreadable file is refused before anything is written."""
    good = {"q": 0.2, "sr": 0.5, "sr-nu": 0.6, "sr-ae": 0.8, "eigen": 0.3, "eigen-nu": 0.4}
    strong_eigen = {**good, "eigen": 0.55, "eigen-nu": 0.65}  # (d) turns from holds to fails
    trials = [("eval_horizon=None", {"eval_horizon": "None"}), ("eval_horizon=100", {"eval_horizon": 100})]
    old = fake_sweep(tmp_path / "old" / "tie_cap", "reproduce",
                     [(n, o, {"grid-1": fake_methods(good, np.random.default_rng(4), seeds=3)}) for n, o in trials],
                     "tie_cap")
    new = fake_sweep(tmp_path / "new" / "tie_cap", "reproduce",
                     [(n, o, {"grid-1": fake_methods(strong_eigen if n == "eval_horizon=100" else good,
                                                     np.random.default_rng(4), seeds=3)}) for n, o in trials],
                     "tie_cap")
    assert cli.main(["study", str(old), "--out", str(tmp_path / "s_old"), "--quiet"]) == 0
    before = tmp_path / "s_old" / "verdicts.json"
    assert cli.main(["study", str(new), "--out", str(tmp_path / "s_new"), "--before", str(before), "--quiet"]) == 0
    md = (tmp_path / "s_new" / "report.md").read_text()
    section = md[md.index("## Changes against an earlier study"):]
    assert "### tie_cap: 1 of 8 cells changed" in section
    row = [r for r in section.splitlines() if r.startswith("| (d) |")]
    assert len(row) == 1 and "`eval_horizon=100`" in row[0] and "grid-1" in row[0]
    assert row[0].count("**holds**") == 1 and row[0].count("**fails**") == 1
    assert "SR-options − Eigen-options: +0.188 ± 0.016 [+0.119, +0.258] holds" in row[0] and "SR-NU − Eigen-NU: -0.0369" in row[0]
    (tmp_path / "bad.json").write_text("{not json")
    assert cli.main(["study", str(new), "--out", str(tmp_path / "s_bad"), "--before", str(tmp_path / "bad.json")]) == 2
    assert "not a readable verdicts.json" in capsys.readouterr().err and not (tmp_path / "s_bad").exists()


def test_pair_wins_from_the_per_learner_returns():
    from warp_sro.jobs import study_report
    from warp_sro.runs import results

    # 2 evaluations x 2 methods x 1 seed x 4 pairs: sr-ae beats q on pairs 0 and 1, ties on 2, loses on 3
    r = np.zeros((2, 2, 1, 4), dtype=np.float32)
    r[:, 0, 0] = [1.0, 1.0, 2.0, 3.0]
    r[:, 1, 0] = [2.0, 3.0, 2.0, 1.0]
    ret = results.Returns(r, ["q", "sr-ae"], np.array([10, 20]), np.arange(1))
    assert study.pair_wins(ret, "sr-ae", "q", "auc") == pytest.approx((2 + 0.5) / 4)
    assert study.pair_wins(ret, "sr-ae", "eigen", "auc") is None and study.pair_wins(None, "sr-ae", "q", "auc") is None
    v = np.array([1.0, 2.0])
    summary = {"methods": {m: {"auc": {"per_seed": (v + i).tolist(), "mean": float((v + i).mean())},
                               "first": {"per_seed": (v + i).tolist(), "mean": float((v + i).mean())}}
                           for i, m in enumerate(["q", "sr-ae"])}}
    a = study.grid_claims("grid-1", summary, ret)["a"]["parts"][0]
    assert a["b"] == "q" and a["pair_wins"] == pytest.approx(0.625)
    assert "wins 62 % of pairs" in study_report._part_md(a, False)
    assert "pair_wins" not in study.grid_claims("grid-1", summary)["a"]["parts"][0]  # no returns.npz
