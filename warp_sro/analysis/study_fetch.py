"""The study's verdicts on Fetch-Reach sweeps (Deep Successor Options): per seed, where the options
end and where their rewards peak, and the numbers that tell good seeds from bad ones; pure
functions of the trials' summaries (``warp-sro study``)."""

from __future__ import annotations

import math

import numpy as np

from warp_sro.analysis import stats
from warp_sro.analysis.study import variant_labels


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
