"""Verdicts on the paper's claims over the variants (trials) of a study's sweeps: pure functions of
the trials' summaries (``warp-sro study``, in ``warp_sro.jobs.study``, reads the folders and writes
the report).

Every verdict comes from PAIRED differences over seeds (the same seeds, and within a seed the same
start/goal pairs, for every method): the mean of the n per-seed differences and its 95 % Student-t
interval, mean ± t_{0.975, n-1} · sd(ddof=1) / sqrt(n) (``stats.interval_of``; t = 2.78 at 4 d.o.f.).
A claimed difference "holds" when the interval lies above 0 (in the claimed direction), "fails"
when it lies below 0, and is a "tie" otherwise (and always with a single seed: no interval). The
earlier rule (more than 2 s.e.; ``verdict_2se``) is kept beside it in every part
(``verdict_2se``), so that a report can list the verdicts the change of rule moved.

A claim with several parts (c, d) holds on a grid when every part holds, fails when any part fails,
and is a tie otherwise (not measured, "n/a", where a method it needs was not run and no part
fails). Over the grids of a variant: holds when it holds on every grid, fails when it fails on any
grid, a tie otherwise.
"""

from __future__ import annotations

import numpy as np

from warp_sro.analysis import stats
from warp_sro.analysis.verdicts import paired_margin
from warp_sro.analysis.verdicts import verdicts as reproduce_verdicts
from warp_sro.base.names import LABELS

HOLDS, FAILS, TIE, NA = "holds", "fails", "tie", "n/a"
ORDER = (HOLDS, FAILS, TIE, NA)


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
    """holds: the 95 % t interval (n - 1 d.o.f.) lies above 0 (the claimed direction); fails: below
    0; tie otherwise (and with fewer than 2 seeds)."""
    return {1: HOLDS, -1: FAILS, 0: TIE}[stats.excludes_zero(stats.interval_of(mean, se, n))]


def verdict_2se(mean: float, se: float | None, n: int = 2) -> str:
    """The earlier rule: holds (fails) when the mean is more than 2 s.e. above (below) 0."""
    return TIE if n < 2 or not stats.clear(mean, se) else HOLDS if mean > 0 else FAILS


def judged(mean: float, se: float | None, n: int) -> dict:
    """A paired difference's verdict under the rule, its interval ("ci": [low, high], None with one
    seed), the t quantile and the earlier rule's verdict."""
    ci = stats.interval_of(mean, se, n)
    return {"verdict": verdict(mean, se, n), "ci": None if ci is None else list(ci), "t": stats.t_quantile(n),
            "verdict_2se": verdict_2se(mean, se, n)}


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


def pair_wins(returns, a: str, b: str, key: str) -> float | None:
    """With the grid's per-learner returns (``results.Returns``; None: none): the share of the
    (seed, pair) learners on which a's number beats b's on the same start/goal pair (ties count a
    half); None without them."""
    if returns is None or a not in returns.methods or b not in returns.methods:
        return None
    x, y = returns.per_learner(a, key), returns.per_learner(b, key)
    return float(np.mean((x > y) + 0.5 * (x == y)))


def grid_claims(grid: str, summary: dict, returns=None) -> dict:
    """The four claims on one grid's evaluate summary: {claim: {"verdict", "parts": [...]}}; each
    part: a, b (method keys), label ("SR-AE − SR-NU"), key, mean, se, n, verdict, ci, t,
    verdict_2se, and (with the grid's returns.npz, ``returns``) pair_wins."""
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
                          "mean": mean, "se": se, "n": n, **judged(mean, se, n)})
            if returns is not None:
                parts[-1]["pair_wins"] = pair_wins(returns, a, b, key)
        # a part not measured (a method not run): the claim cannot hold on the grid, it can still fail
        out[c] = {rule: _grid_verdict([p.get(rule, p["verdict"]) for p in parts]) for rule in ("verdict", "verdict_2se")}
        out[c]["parts"] = parts
    return out


def _grid_verdict(vs: list[str]) -> str:
    return combine(vs) if NA not in vs else (FAILS if FAILS in vs else NA)


def over_grids(per_grid: dict) -> dict:
    """One claim's verdicts per grid -> the variant's verdict and the grids where it fails, ties or
    is not measured."""
    by = {v: [g for g, r in per_grid.items() if r["verdict"] == v] for v in ORDER}
    return {"verdict": combine(r["verdict"] for r in per_grid.values()), "holds_on": by[HOLDS], "fails_on": by[FAILS],
            "tie_on": by[TIE], "na_on": by[NA],
            "verdict_2se": combine(r.get("verdict_2se", r["verdict"]) for r in per_grid.values())}


def reproduce_study(trials: list[dict]) -> dict:
    """trials: [{"name", "overrides", "grids": {grid: evaluate summary}, "returns"?: {grid:
    results.Returns or None}}] (complete trials).
    Returns {"kind": "reproduce", "claims": CLAIMS titles, "variants": [{name, label, overrides,
    grids: {g: {claim: ...}}, claims: {claim: over_grids}}], "sentences": {claim: text}}."""
    labels = variant_labels([t.get("overrides") or {} for t in trials], [t["name"] for t in trials])
    variants = []
    for t, label in zip(trials, labels):
        grids = {g: grid_claims(g, s, (t.get("returns") or {}).get(g)) for g, s in t["grids"].items()}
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
        out[k] = {**d, **judged(d["mean"], d["se"], d["n"]),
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
                     "verdict": combine(r["verdict"] for r in res.values()),
                     "verdict_2se": combine(r["verdict_2se"] for r in res.values())})
    sentences = {k: sentence(INCREMENTAL_CLAIMS[k]["title"],
                             [(r["label"], {"verdict": r["claims"][k]["verdict"]}) for r in rows])
                 for k in INCREMENTAL_CLAIMS}
    return {"kind": "incremental", "claims": {k: v["title"] for k, v in INCREMENTAL_CLAIMS.items()},
            "trials": rows, "sentences": sentences}


# ---------------------------------------------------------------- SR-options among their peers


def peer_claims(summary: dict, peers=("eigen", "covering", "betweenness", "random")) -> dict:
    """"SR-options beat each peer under the same sampling (AUC)", per peer of an evaluate summary
    that ran it: the paired AUC differences sr - peer (uniform) and sr-nu - peer-nu (NU) over seeds,
    each judged by the rule, and the peer's verdict combined over its parts as claim (d)'s is."""
    methods = summary.get("methods") or {}
    out = {}
    for p in peers:
        parts = {}
        for name, a, b in (("uniform", "sr", p), ("NU", "sr-nu", f"{p}-nu")):
            if a in methods and b in methods:
                d = stats.paired(methods[a]["auc"]["per_seed"], methods[b]["auc"]["per_seed"])
                parts[name] = {**d, **judged(d["mean"], d["se"], d["n"]), "a": a, "b": b}
        if parts:
            out[p] = {"verdict": combine(v["verdict"] for v in parts.values()), "parts": parts}
    return out
