"""The paper's claim about Figure 4 and the verdicts on it: pure functions of the per-grid
evaluation summaries (the ``warp-sro reproduce`` job that produces them is
``warp_sro.jobs.reproduce``)."""

from __future__ import annotations

from warp_sro.analysis import stats

CLAIM = "SR-AE has the best training curve in all four grids (area under the curve and performance at t = 0)."


def paired_margin(methods: dict, a: str, b: str, key: str = "auc") -> dict:
    """a - b per seed (same seeds and pairs for every method): its mean, standard error and 95 %
    Student-t interval ("ci", n - 1 d.o.f.; None with one seed); clear when the interval excludes 0."""
    d = stats.paired(methods[a][key]["per_seed"], methods[b][key]["per_seed"])
    ci = stats.t_interval(d["per_seed"])
    return {"vs": b, "mean": d["mean"], "se": d["se"], "ci": None if ci is None else list(ci),
            "clear": stats.excludes_zero(ci) != 0}


def verdicts(results: dict) -> dict:
    """Per grid: the best method by AUC and by the first evaluation, whether SR-AE is best, and
    SR-AE's paired margin over the best other method (clear: its 95 % t interval excludes 0)."""
    v = {}
    for g, s in results.items():
        m = s["methods"]
        best_auc = max(m, key=lambda k: m[k]["auc"]["mean"])
        best_first = max(m, key=lambda k: m[k]["first"]["mean"])
        v[g] = {"best_auc": best_auc, "best_first": best_first,
                "sr_ae_best_auc": best_auc == "sr-ae" if "sr-ae" in m else None,
                "sr_ae_best_first": best_first == "sr-ae" if "sr-ae" in m else None}
        if "sr-ae" in m and len(m) > 1:
            for key in ("auc", "first"):
                rival = max((k for k in m if k != "sr-ae"), key=lambda k: m[k][key]["mean"])
                v[g][f"sr_ae_margin_{key}"] = paired_margin(m, "sr-ae", rival, key)
    return v
