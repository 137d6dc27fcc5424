"""Verdicts on the paper's claims over the variants (trials) of a study's sweeps: pure functions of
the trials' summaries (``warp-sro study``, in ``warp_sro.jobs.study``, reads the folders and writes
the report).

Every verdict comes from PAIRED differences over seeds (the same seeds, and within a seed the same
start/goal pairs, for every method): the mean of the per-seed differences and its standard error
sd(ddof=1) / sqrt(n). A claimed difference "holds" when it is more than 2 s.e. in the claimed
direction, "fails" when it is more than 2 s.e. in the opposite direction, and is a "tie"
otherwise (and always with a single seed: no s.e.).

A claim with several parts (c, d) holds on a grid when every part holds, fails when any part fails,
and is a tie otherwise (not measured, "n/a", where a method it needs was not run and no part
fails). Over the grids of a variant: holds when it holds on every grid, fails when it fails on any
grid, a tie otherwise.
"""

from __future__ import annotations

import math

import numpy as np

from warp_sro import stats
from warp_sro.reproduce import paired_margin
from warp_sro.reproduce import verdicts as reproduce_verdicts

HOLDS, FAILS, TIE, NA = "holds", "fails", "tie", "n/a"
ORDER = (HOLDS, FAILS, TIE, NA)

LABELS = {"q": "Q-learning", "sr": "SR-options", "sr-nu": "SR-NU", "sr-ae": "SR-AE", "eigen": "Eigen-options",
          "eigen-nu": "Eigen-NU"}

# The paper's claims about Figure 4. parts: (a, b, key) paired differences a - b; a b of None is
# the best other method by the mean of key ("rival"); part_names: what a report's cell calls each part.
CLAIMS = {
    "a": {"title": "SR-AE has the best area under the curve",
          "short": "SR-AE best AUC", "parts": [("sr-ae", None, "auc")]},
    "b": {"title": "SR-AE is best at the first evaluation",
          "short": "SR-AE best first eval.", "parts": [("sr-ae", None, "first")]},
    "c": {"title": "non-uniform (NU) and adaptive (AE) sampling beat uniform sampling (AUC)",
          "short": "NU/AE beat uniform",
          "parts": [("sr-nu", "sr", "auc"), ("sr-ae", "sr", "auc"), ("eigen-nu", "eigen", "auc")],
          "part_names": ["SR-NU", "SR-AE", "Eigen-NU"]},
    "d": {"title": "SR-options beat Eigen-options under the same sampling (AUC)",
          "short": "SR beats Eigen", "parts": [("sr", "eigen", "auc"), ("sr-nu", "eigen-nu", "auc")],
          "part_names": ["uniform", "NU"]},
}

INCREMENTAL_CLAIMS = {
    "states_reached": {"title": "Incremental SR-options reach more states than SR-options at an equal step budget",
                       "short": "states reached"},
    "subgoal_spread": {"title": "Incremental SR-options spread their sub-goals wider than SR-options at an equal "
                                "step budget", "short": "sub-goal spread"},
}


# ---------------------------------------------------------------- the rule


def verdict(mean: float, se: float | None, n: int = 2) -> str:
    """holds: more than 2 s.e. in the claimed (positive) direction; fails: more than 2 s.e. the
    other way; tie otherwise (and with fewer than 2 seeds)."""
    if n < 2 or not stats.clear(mean, se):
        return TIE
    return HOLDS if mean > 0 else FAILS


def combine(verdicts) -> str:
    """Several verdicts (the parts of a claim on a grid, or a claim's grids): holds when every one
    holds, fails when any fails, tie otherwise; n/a entries are left out (all n/a: n/a)."""
    vs = [v for v in verdicts if v != NA]
    if not vs:
        return NA
    if all(v == HOLDS for v in vs):
        return HOLDS
    if any(v == FAILS for v in vs):
        return FAILS
    return TIE


# ---------------------------------------------------------------- reproduce sweeps


def _label(methods: dict, m: str) -> str:
    return (methods.get(m) or {}).get("label") or LABELS.get(m, m)


def check_pairing(grid: str, methods: dict):
    """Every method of a grid has the same number of seeds (a paired difference needs them)."""
    n = {f"{m}.{k}": len(r[k]["per_seed"]) for m, r in methods.items() for k in ("auc", "first") if k in r}
    if len(set(n.values())) > 1:
        raise ValueError(f"{grid}: the methods have different numbers of seeds ({n}); paired differences need the "
                         f"same seeds for every method")


def grid_claims(grid: str, summary: dict) -> dict:
    """The four claims on one grid's evaluate summary: {claim: {"verdict", "parts": [...]}}; each
    part: a, b (method keys), label ("SR-AE − SR-NU"), key, mean, se, n, verdict."""
    methods = summary["methods"]
    check_pairing(grid, methods)
    rivals = reproduce_verdicts({grid: summary})[grid]  # SR-AE's paired margins over the best other method
    out = {}
    for c, spec in CLAIMS.items():
        parts = []
        for a, b, key in spec["parts"]:
            if b is None:
                mg = rivals.get(f"sr_ae_margin_{key}")
                if a not in methods or mg is None:
                    parts.append({"a": a, "b": None, "key": key, "label": f"{LABELS[a]} − best other",
                                  "verdict": NA, "missing": [a] if a not in methods else ["a second method"]})
                    continue
                b = mg["vs"]
                mean, se = mg["mean"], mg["se"]
                n = len(methods[a][key]["per_seed"])
            else:
                missing = [m for m in (a, b) if m not in methods]
                if missing:
                    parts.append({"a": a, "b": b, "key": key, "label": f"{LABELS[a]} − {LABELS[b]}",
                                  "verdict": NA, "missing": missing})
                    continue
                mg = paired_margin(methods, a, b, key)
                mean, se, n = mg["mean"], mg["se"], len(methods[a][key]["per_seed"])
            parts.append({"a": a, "b": b, "key": key, "label": f"{_label(methods, a)} − {_label(methods, b)}",
                          "mean": mean, "se": se, "n": n, "verdict": verdict(mean, se, n)})
        vs = [p["verdict"] for p in parts]
        # a part not measured (a method not run): the claim cannot hold on the grid, it can still fail
        out[c] = {"verdict": combine(vs) if NA not in vs else (FAILS if FAILS in vs else NA), "parts": parts}
    return out


def over_grids(per_grid: dict) -> dict:
    """One claim's verdicts per grid -> the variant's verdict and the grids where it fails, ties or
    is not measured."""
    by = {v: [g for g, r in per_grid.items() if r["verdict"] == v] for v in ORDER}
    return {"verdict": combine(r["verdict"] for r in per_grid.values()), "holds_on": by[HOLDS], "fails_on": by[FAILS],
            "tie_on": by[TIE], "na_on": by[NA]}


def reproduce_study(trials: list[dict]) -> dict:
    """trials: [{"name", "overrides", "grids": {grid: evaluate summary}}] (complete trials).
    Returns {"kind": "reproduce", "claims": CLAIMS titles, "variants": [{name, label, overrides,
    grids: {g: {claim: ...}}, claims: {claim: over_grids}}], "sentences": {claim: text}}."""
    labels = variant_labels([t.get("overrides") or {} for t in trials], [t["name"] for t in trials])
    variants = []
    for t, label in zip(trials, labels):
        grids = {g: grid_claims(g, s) for g, s in t["grids"].items()}
        claims = {c: over_grids({g: grids[g][c] for g in grids}) for c in CLAIMS}
        variants.append({"name": t["name"], "label": label, "overrides": t.get("overrides") or {}, "grids": grids,
                         "claims": claims})
    sentences = {c: sentence(f"({c}) {CLAIMS[c]['title']}", [(v["label"], v["claims"][c]) for v in variants])
                 for c in CLAIMS}
    return {"kind": "reproduce", "claims": {c: CLAIMS[c]["title"] for c in CLAIMS}, "variants": variants,
            "sentences": sentences}


# ---------------------------------------------------------------- naming variants and the sentences


def _show(v) -> str:
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return repr(v)
    return str(v)


def variant_labels(overrides: list[dict], names: list[str] | None = None) -> list[str]:
    """How the report names each variant: its overrides, "key=value, ..."; keys that hold the same
    value in every trial (axes zipped together, e.g. the tie rule of training and of evaluation) are
    named once, "smdp.tie_rule_train=tie_rule_eval=random" (the second key without the dotted
    prefix they share); no override: "base" (or the trial's name)."""
    keys = list(dict.fromkeys(k for o in overrides for k in o))
    twin = {}  # key -> the earlier key it repeats
    for i, k in enumerate(keys):
        for k0 in keys[:i]:
            if k0 not in twin and all((k in o) == (k0 in o) and (k not in o or o[k] == o[k0]) for o in overrides):
                twin[k] = k0
                break

    def name(k):
        later = [k2 for k2, k0 in twin.items() if k0 == k]
        prefix = k.rpartition(".")[0] + "." if "." in k else ""
        return "=".join([k] + [k2[len(prefix):] if k2.startswith(prefix) else k2 for k2 in later])

    out = []
    for j, o in enumerate(overrides):
        parts = [f"{name(k)}={_show(v)}" for k, v in o.items() if k not in twin]
        out.append(", ".join(parts) if parts else ((names[j] if names else "") or "base"))
    return out


def _grids_note(r: dict) -> str:
    """' (fails on grid-2; tie on grid-3)': where a variant's claim fails or ties ("" if nowhere)."""
    bits = [f"{what} on {', '.join(r[key])}" for key, what in (("fails_on", "fails"), ("tie_on", "tie"))
            if r.get(key)]
    return f" ({'; '.join(bits)})" if bits else ""


def sentence(claim: str, rows: list[tuple[str, dict]]) -> str:
    """One sentence on a claim across variants: rows [(label, {"verdict", "fails_on", "tie_on"})]
    -> "CLAIM: holds under every variant." or "CLAIM: holds under `X`, `Y`; fails under `Z` (fails
    on grid-2; tie on grid-3); tie under `W` (tie on grid-1)." (labels in backticks: they hold
    commas; the grids in parentheses where the rows have them)."""
    if not rows:
        return f"{claim}: no complete variant."
    groups = {v: [(lab, r) for lab, r in rows if r["verdict"] == v] for v in ORDER}
    if len(groups[HOLDS]) == len(rows):
        return f"{claim}: holds under every variant."
    bits = []
    for v, what in ((HOLDS, "holds"), (FAILS, "fails"), (TIE, "tie"), (NA, "not measured")):
        g = groups[v]
        if not g:
            continue
        who = ", ".join(f"`{lab}`" + ("" if v == HOLDS else _grids_note(r)) for lab, r in g)
        if len(g) == len(rows):
            bits.append(f"{what} under every variant" + (f": {who}" if any(_grids_note(r) for _, r in g) else ""))
        else:
            bits.append(f"{what} under {who}")
    return f"{claim}: " + "; ".join(bits) + "."


# ---------------------------------------------------------------- incremental sweeps


def incremental_trial(summary: dict) -> dict:
    """One incremental trial: incremental minus plain SR-options at an equal budget, paired per seed,
    in states reached and sub-goal spread: {metric: {mean, se, n, per_seed, verdict}}."""
    eb = summary["equal_budget"]
    out = {}
    for k in INCREMENTAL_CLAIMS:
        try:
            d = stats.paired(eb["incremental"][k]["per_seed"], eb["plain"][k]["per_seed"])
        except KeyError:
            diff = eb["incremental_minus_plain"][k]["per_seed"]
            d = stats.paired(diff, np.zeros(len(diff)))
        out[k] = {**d, "verdict": verdict(d["mean"], d["se"], d["n"]),
                  "incremental": stats.mean(eb["incremental"][k]["per_seed"]) if "incremental" in eb else None,
                  "plain": stats.mean(eb["plain"][k]["per_seed"]) if "plain" in eb else None}
    return out


def incremental_study(trials: list[dict]) -> dict:
    """trials: [{"name", "overrides", "config" (the trial's config), "summary"}]. Per trial: env,
    horizon, episodes and the two paired differences with verdicts; a sentence per claim."""
    labels = variant_labels([t.get("overrides") or {} for t in trials], [t["name"] for t in trials])
    rows = []
    for t, label in zip(trials, labels):
        cfg, s = t.get("config") or {}, t["summary"]
        inc = cfg.get("incremental") or {}
        res = incremental_trial(s)
        b = s.get("budget") or {}
        budget = ({"exploration_steps": b["exploration_steps"],
                   "option_share": b["incremental_option_learning_steps"] / b["incremental_total"]}
                  if {"exploration_steps", "incremental_option_learning_steps", "incremental_total"} <= set(b) else None)
        rows.append({"budget": budget, "name": t["name"], "label": label, "overrides": t.get("overrides") or {},
                     "env": s.get("env", cfg.get("env")), "horizon": s.get("horizon", inc.get("horizon")),
                     "episodes": inc.get("episodes"), "seeds": s.get("seeds"), "claims": res,
                     "verdict": combine(r["verdict"] for r in res.values())})
    sentences = {k: sentence(INCREMENTAL_CLAIMS[k]["title"],
                             [(r["label"], {"verdict": r["claims"][k]["verdict"]}) for r in rows])
                 for k in INCREMENTAL_CLAIMS}
    return {"kind": "incremental", "claims": {k: v["title"] for k, v in INCREMENTAL_CLAIMS.items()},
            "trials": rows, "sentences": sentences}


# ---------------------------------------------------------------- fetch sweeps


def _pairwise(points) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or len(p) < 2:
        return np.zeros(0)
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    return d[np.triu_indices(len(p), 1)]


def _norm_leaves(d, prefix="") -> dict:
    """Numeric scalars whose key names a norm (psi norms, if the summary has them)."""
    out = {}
    if isinstance(d, dict):
        for k, v in d.items():
            name = f"{prefix}{k}"
            if isinstance(v, (int, float)) and not isinstance(v, bool) and "norm" in str(k).lower():
                out[name] = float(v)
            elif isinstance(v, dict):
                out.update(_norm_leaves(v, name + "."))
            elif isinstance(v, list) and "norm" in str(k).lower() and v and all(
                    isinstance(x, (int, float)) for x in v):
                out[f"{name} (mean)"] = stats.mean(v)
                out[f"{name} (min)"] = float(np.min(v))
    return out


def fetch_seed(summary: dict, k: int | None = None) -> dict:
    """The numbers of one fetch trial: the headline (options mostly ending in their own psi cluster,
    of k), the reward-peak diagnostic (options whose reward peak is nearest their own cluster
    centre; which are not), and the geometry the summary offers (distances between the clusters'
    end-effector centres, cluster sizes, distances of final positions to the own centre, psi norms
    if present, SF losses)."""
    options = summary.get("options") or []
    k = int(k or len(options) or len(summary.get("cluster_sizes") or []) or 0)
    f = {"k": k, "own_cluster_psi": summary.get("options_mostly_in_own_cluster_psi"),
         "own_centre_ee": summary.get("options_mostly_nearest_own_centre_ee"),
         "reward_peaks_own": summary.get("options_whose_reward_peaks_nearest_own_centre")}
    if f["reward_peaks_own"] is None and options:
        f["reward_peaks_own"] = sum(int(o.get("reward_peak_nearest_centre") == o.get("option")) for o in options)
    conf = summary.get("confusion_options_x_end_cluster")
    if conf is not None:
        conf = np.asarray(conf)
        f["options_not_in_own_cluster"] = [o for o in range(len(conf)) if int(np.argmax(conf[o])) != o]
        sizes = summary.get("cluster_sizes")
        if sizes and len(sizes) == len(conf):
            rank = {c: r + 1 for r, c in enumerate(np.argsort(-np.asarray(sizes), kind="stable"))}  # 1: the largest
            f["failing_options"] = [{"option": o, "ends_in": int(np.argmax(conf[o])), "own_size_rank": rank[o],
                                     "ends_in_size_rank": rank[int(np.argmax(conf[o]))]}
                                    for o in f["options_not_in_own_cluster"]]
    f["reward_peak_misplaced"] = [{"option": o.get("option"), "peak_nearest": o.get("reward_peak_nearest_centre")}
                                  for o in options if o.get("reward_peak_nearest_centre") != o.get("option")]
    numbers = {}
    fr = [o["fraction_ending_in_own_cluster_psi"] for o in options if "fraction_ending_in_own_cluster_psi" in o]
    if fr:
        numbers["min fraction of roll-outs ending in own cluster (psi)"] = float(np.min(fr))
        numbers["mean fraction of roll-outs ending in own cluster (psi)"] = stats.mean(fr)
    if "confusion_diagonal_fraction" in summary:
        numbers["confusion diagonal fraction (psi)"] = float(summary["confusion_diagonal_fraction"])
    centres = summary.get("cluster_ee_centres")
    if centres is not None:
        d = _pairwise(centres)
        d = d[np.isfinite(d)]
        if d.size:
            numbers["min distance between cluster centres (m)"] = float(d.min())
            numbers["mean distance between cluster centres (m)"] = stats.mean(d)
    sizes = summary.get("cluster_sizes")
    if sizes:
        sz = np.asarray(sizes, dtype=np.float64)
        numbers["smallest cluster share"] = float(sz.min() / max(sz.sum(), 1e-12))
        numbers["cluster size ratio (largest / smallest)"] = float(sz.max() / max(sz.min(), 1e-12)) \
            if sz.min() > 0 else float("inf")
    dist = [o["distance_to_own_centre"] for o in options if "distance_to_own_centre" in o]
    if dist:
        numbers["max distance of mean final position to own centre (m)"] = float(np.max(dist))
    sf = summary.get("sf_loss") or {}
    for key, name in (("td_final", "SF TD loss (final)"), ("recon_final", "SF reconstruction loss (final)")):
        if key in sf:
            numbers[name] = float(sf[key])
    rf = summary.get("ppo_reward_first_last")  # [first, last], each the mean PPO reward per option
    if rf and len(rf) == 2:
        last = np.asarray(rf[1], dtype=np.float64).ravel()
        numbers["PPO reward (last, lowest option)"] = float(last.min())
        numbers["PPO reward (last, mean over options)"] = stats.mean(last)
    numbers.update(_norm_leaves(summary))
    f["numbers"] = numbers
    f["seconds"] = summary.get("wall_time_s")
    return f


# numbers computed from the criterion itself (roll-outs ending in their own psi cluster): they separate
# good from bad seeds by construction, so they carry no evidence of what makes a seed bad
CRITERION_NUMBERS = ("min fraction of roll-outs ending in own cluster (psi)",
                     "mean fraction of roll-outs ending in own cluster (psi)", "confusion diagonal fraction (psi)")


def bimodal_counts(histogram: list[int]) -> bool:
    """Two modes: the histogram of a count over 0..k has two local maxima with a strictly lower bin
    between them (4 seeds at 4 of 5 and 3 at 5 of 5 is one mode; 3 at 2 of 5 and 3 at 5 of 5 is two)."""
    peaks = [i for i, n in enumerate(histogram) if n > 0
             and (i == 0 or n >= histogram[i - 1]) and (i == len(histogram) - 1 or n >= histogram[i + 1])]
    return any(min(histogram[a:b + 1]) < min(histogram[a], histogram[b]) for a in peaks for b in peaks if b > a)


def chance_of_separation(n_good: int, n_bad: int) -> float:
    """The probability that a number unrelated to the split puts every bad seed on one side of every good
    seed: 2 of the C(n_good + n_bad, n_bad) equally likely labellings of distinct values do."""
    return min(1.0, 2.0 / math.comb(n_good + n_bad, n_bad))


def fetch_study(trials: list[dict]) -> dict:
    """trials: [{"name", "overrides", "config", "summary"}] (one per seed). Per seed: fetch_seed;
    the distribution of the headline over seeds and whether it has two modes (bimodal_counts); when
    the seeds split (some k of k, others fewer): the good and the bad seeds and, per number, its
    mean over each group, the difference, whether it separates them, and how often chance alone
    separates them (chance_of_separation; the criterion's own numbers marked)."""
    labels = variant_labels([t.get("overrides") or {} for t in trials], [t["name"] for t in trials])
    seeds = []
    for t, label in zip(trials, labels):
        cfg = t.get("config") or {}
        s = fetch_seed(t["summary"], cfg.get("k"))
        seed = cfg.get("seed", (t.get("overrides") or {}).get("seed"))
        seeds.append({"name": t["name"], "label": label, "seed": seed, **s})
    k = max((s["k"] for s in seeds), default=0)
    counts = [s["own_cluster_psi"] for s in seeds if s["own_cluster_psi"] is not None]
    good = [s for s in seeds if s["own_cluster_psi"] is not None and s["own_cluster_psi"] == s["k"]]
    bad = [s for s in seeds if s["own_cluster_psi"] is not None and s["own_cluster_psi"] < s["k"]]
    out = {"kind": "fetch", "k": k, "seeds": seeds,
           "distribution": {str(v): counts.count(v) for v in sorted(set(counts))},
           "good": [s["label"] for s in good], "bad": [s["label"] for s in bad], "split": bool(good and bad),
           "bimodal": bimodal_counts([counts.count(v) for v in range(k + 1)]) if counts else False}
    if good and bad:
        names = list(dict.fromkeys(n for s in seeds for n in s["numbers"]))
        extra = [("reward peaks nearest own centre", "reward_peaks_own"), ("options mostly nearest own centre (ee)",
                                                                          "own_centre_ee")]
        table = []
        for title, key in extra:
            g, b = [s[key] for s in good if s[key] is not None], [s[key] for s in bad if s[key] is not None]
            if g and b:
                table.append({"number": title, "good": stats.mean(g), "bad": stats.mean(b),
                              "good_values": g, "bad_values": b})
        for n in names:
            g = [s["numbers"][n] for s in good if n in s["numbers"]]
            b = [s["numbers"][n] for s in bad if n in s["numbers"]]
            if g and b:
                table.append({"number": n, "good": stats.mean(g), "bad": stats.mean(b), "good_values": g,
                              "bad_values": b})
        for row in table:
            row["bad_minus_good"] = row["bad"] - row["good"]
            # separated: every bad seed on one side of every good seed
            row["separates"] = bool(max(row["bad_values"]) < min(row["good_values"])
                                    or min(row["bad_values"]) > max(row["good_values"]))
            row["criterion"] = row["number"] in CRITERION_NUMBERS
        out["good_vs_bad"] = table
        out["chance_of_separation"] = chance_of_separation(len(good), len(bad))
        other = [r for r in table if not r["criterion"]]
        out["separating_numbers"] = {"tested": len(other), "separate": sum(r["separates"] for r in other),
                                     "expected_by_chance": len(other) * out["chance_of_separation"]}
        # the options that fail in the bad seeds, against those whose reward peak is misplaced
        out["bad_seed_options"] = [{"seed": s["label"], "not_in_own_cluster": s.get("options_not_in_own_cluster"),
                                    "reward_peak_misplaced": [m["option"] for m in s["reward_peak_misplaced"]],
                                    "failing": s.get("failing_options")}
                                   for s in bad]
        # does a failing option belong to, or end in, the largest psi cluster? If the failing option and
        # the cluster it ends in were drawn uniformly, each would do so with probability 2/k
        failing = [x for s in bad for x in (s.get("failing_options") or [])]
        if failing and k:
            n = sum(x["own_size_rank"] == 1 or x["ends_in_size_rank"] == 1 for x in failing)
            out["failing_touch_largest"] = {"failing": len(failing), "touch_largest": n,
                                            "chance_all": (2 / k) ** len(failing) if n == len(failing) else None}
    if not counts:
        out["sentence"] = "No seed's summary has options_mostly_in_own_cluster_psi."
    elif good and not bad:
        out["sentence"] = f"Every seed ({len(good)}) has all {k} options ending mostly in their own psi cluster."
    elif bad and not good:
        out["sentence"] = (f"No seed has all {k} options ending mostly in their own psi cluster "
                           f"(per seed: {', '.join(str(c) for c in counts)} of {k}).")
    else:
        verb = "has" if len(bad) == 1 else "have"
        modes = ("two modes" if out["bimodal"] else
                 "one mode, not bimodal: " + ", ".join(f"{c} of {k} in {n}" for c, n in out["distribution"].items()))
        out["sentence"] = (f"Split over seeds ({modes}): {len(good)} of {len(seeds)} have all {k} options ending mostly "
                           f"in their own psi cluster ({', '.join(out['good'])}); {len(bad)} {verb} fewer "
                           "(" + ", ".join(f"{s['label']}: {s['own_cluster_psi']}" for s in bad) + ").")
    return out
