"""The study's report.md: per sweep, the verdict on each claim of the paper for each variant, the
paired differences behind it, the figures, and how long the sweeps took."""

from __future__ import annotations

from warp_sro.analysis import stats, study
from warp_sro.base.names import LABELS

RULE = ("Paired differences over seeds (the same seeds and pairs for every method): mean of the n per-seed "
        "differences, s.e. = sd(ddof=1) / sqrt(n), and its 95 % Student-t interval mean ± t(0.975, n − 1) · s.e. "
        "(t = 2.78 for 5 seeds, 12.7 for 2). holds: the interval lies above 0 (the claimed direction); fails: it "
        "lies below 0; tie otherwise (and with one seed). A claim of several parts holds on a grid when every part "
        "holds (fails when any fails); over grids: holds when it holds on every grid, fails when it fails on any. "
        "Earlier studies used ± 2 s.e. in place of the interval: the section \"Verdicts the t rule changes\" lists "
        "the cells where the two rules differ.")


def _cell_md(r: dict) -> str:
    """A variant's verdict on a claim over grids, with the grids where it fails or ties."""
    v = f"**{r['verdict']}**"
    bits = [f"fails on {', '.join(r['fails_on'])}" if r.get("fails_on") else "",
            f"tie on {', '.join(r['tie_on'])}" if r.get("tie_on") else "",
            f"not measured on {', '.join(r['na_on'])}" if r.get("na_on") else ""]
    bits = [b for b in bits if b]
    return v + (f" ({'; '.join(bits)})" if bits else "")


def _part_md(p: dict, with_name: bool, name: str | None = None) -> str:
    """One paired difference: "+0.012 ± 0.004 vs SR-NU **holds**" (with_name: "NAME: +0.058 ± 0.010 holds")."""
    if p["verdict"] == "n/a":
        text = f"n/a (no {', '.join(p.get('missing', []))})"
    else:
        vs = f" vs {LABELS.get(p['b'], p['b'])}" if not with_name and p.get("b") else ""
        ci = p.get("ci")
        d = stats.decimals(p["se"], p["mean"])
        ci = f" [{ci[0]:+.{d}f}, {ci[1]:+.{d}f}]" if ci else ""
        wins = f", wins {100 * p['pair_wins']:.0f} % of pairs" if p.get("pair_wins") is not None else ""
        text = f"{stats.fmt(p['mean'], p['se'], sign=True)}{ci}{vs}{wins} " + (p["verdict"] if with_name else
                                                                               f"**{p['verdict']}**")
    return f"{name or p['label']}: {text}" if with_name else text


def _seconds(x) -> float | None:
    if isinstance(x, (int, float)):
        return float(x)
    if isinstance(x, dict):
        if isinstance(x.get("total"), (int, float)):
            return float(x["total"])
        vals = [v for v in x.values() if isinstance(v, (int, float))]
        return float(sum(vals)) if vals else None
    return None


def _fmt_s(x) -> str:
    if x is None:
        return "—"
    if x < 600:
        return f"{x:.1f} s"
    return f"{x:.0f} s ({x / 60:.1f} min)" if x < 3600 else f"{x:.0f} s ({x / 3600:.2f} h)"


def _reproduce_md(sw: dict) -> list[str]:
    s = sw["study"]
    variants = s["variants"]
    grids = list(dict.fromkeys(g for v in variants for g in v["grids"]))
    lines = ["### Verdicts", "", "| variant | " + " | ".join(f"({c}) {study.CLAIMS[c]['short']}" for c in study.CLAIMS)
             + " |", "|---|" + "---|" * len(study.CLAIMS)]
    for v in variants:
        lines.append(f"| `{v['label']}` | " + " | ".join(_cell_md(v["claims"][c]) for c in study.CLAIMS) + " |")
    lines += ["", "### Across variants", ""] + [f"- {t}" for t in s["sentences"].values()] + [""]
    lines += ["### Paired differences per grid", "",
              "Mean of the per-seed differences ± one standard error [its 95 % t interval], and the verdict on the "
              "grid; where the grids wrote returns.npz, \"wins X % of pairs\": the share of the (seed, start/goal "
              "pair) learners on which the first method beats the second on the same pair.", ""]
    for c, spec in study.CLAIMS.items():
        parts = spec["parts"]
        if parts[0][1] is None:
            how = (f"SR-AE minus the best other method by mean {'AUC' if parts[0][2] == 'auc' else 'first evaluation'}"
                   " (named)")
        else:
            names = spec.get("part_names") or [None] * len(parts)
            how = "; ".join(f"{n}: {LABELS[a]} − {LABELS[b]}" if n else f"{LABELS[a]} − "
                            f"{LABELS[b]}" for (a, b, _), n in zip(parts, names)) + \
                (" (the claim holds on a grid when every part holds, fails when any fails)" if len(parts) > 1 else "")
        lines += [f"#### ({c}) {spec['title']}", "", how + ".", "",
                  "| variant | " + " | ".join(grids) + " |", "|---|" + "---|" * len(grids)]
        for v in variants:
            cells = []
            for g in grids:
                r = (v["grids"].get(g) or {}).get(c)
                if r is None:
                    cells.append("—")
                    continue
                ps = r["parts"]
                if len(ps) == 1:
                    cells.append(_part_md(ps[0], False))
                else:
                    names = spec.get("part_names") or [None] * len(ps)
                    cells.append(f"**{r['verdict']}**<br>"
                                 + "<br>".join(_part_md(p, True, n) for p, n in zip(ps, names)))
            lines.append(f"| `{v['label']}` | " + " | ".join(cells) + " |")
        lines += ["", f"![({c})]({sw['tag']}_claim_{c}.png)", ""]
    lines += [f"![verdicts]({sw['tag']}_verdicts.png)", ""]
    lines += ["### Device and wall time", "",
              "Per grid: the grid's summary.json (option discovery + training and evaluation + visitation; the grids "
              "of a trial train together, so their times overlap); per trial: its report.md's total wall time.", "",
              "| variant | device | " + " | ".join(grids) + " | trial |", "|---|---|" + "---|" * len(grids) + "---|"]
    by_name = {t["name"]: t for t in sw["loaded"]}
    for v in variants:
        t = by_name[v["name"]]
        devs = sorted({str(s_.get("device")) for s_ in t["grids"].values()} - {"None"}) or [str(t.get("device"))]
        cells = [_fmt_s(_seconds((t["grids"].get(g) or {}).get("seconds"))) if g in t["grids"] else "—"
                 for g in grids]
        lines.append(f"| `{v['label']}` | {', '.join(devs)} | " + " | ".join(cells) + f" | {_fmt_s(t.get('wall_s'))} |")
    return lines + [""]


def _incremental_md(sw: dict) -> list[str]:
    s = sw["study"]
    rows = s["trials"]
    lines = ["### Incremental minus plain SR-options at an equal budget", "",
             "Paired per seed: mean ± s.e. of the per-seed differences (incremental and plain means in brackets).", "",
             "The budget: incremental SR-options' exploration steps, and the share of its whole budget that goes "
             "to learning the options of every iteration (plain SR-options spend that share on exploring).", "",
             "| trial | env | horizon | episodes | seeds | exploration steps (option learning's share) | states reached "
             "| sub-goal spread |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = []
        for m in study.INCREMENTAL_CLAIMS:
            x = r["claims"][m]
            inner = (f" ({x['incremental']:.1f} vs {x['plain']:.1f})" if x.get("incremental") is not None
                     and x.get("plain") is not None else "")
            cells.append(f"{stats.fmt(x['mean'], x['se'], sign=True)} **{x['verdict']}**{inner}")
        b = r.get("budget")
        budget = f"{b['exploration_steps']:,} ({100 * b['option_share']:.0f}%)" if b else "—"
        lines.append(f"| `{r['label']}` | {r['env']} | {r['horizon']} | {r['episodes']} | {r['seeds'] or '—'} | "
                     f"{budget} | " + " | ".join(cells) + " |")
    lines += ["", "### Where the claims hold", ""]
    for m, spec in study.INCREMENTAL_CLAIMS.items():
        vs = [r["claims"][m]["verdict"] for r in rows]
        lines.append(f"- {spec['short']}: holds in {vs.count('holds')}, fails in {vs.count('fails')}, tie in "
                     f"{vs.count('tie')} of {len(vs)} trials.")
    lines += [f"- {t}" for t in s["sentences"].values()] + [""]
    for f in sw["figures"]:
        lines += [f"![{f}]({f})", ""]
    lines += ["### Device and wall time", "", "| trial | device | wall time (summary.json) |", "|---|---|---|"]
    for t, r in zip(sw["loaded"], rows):
        wall = _fmt_s(_seconds(t["summary"].get("seconds")))
        lines.append(f"| `{r['label']}` | {t.get('device') or '—'} | {wall} |")
    return lines + [""]


def _fetch_md(sw: dict) -> list[str]:
    s = sw["study"]
    k = s["k"]
    seeds = s["seeds"]
    lines = [s["sentence"], "", "### Per seed", "",
             "| seed | own cluster (psi) | nearest own centre (ee) | reward peaks nearest own centre | misplaced "
             "reward peaks (option → centre) | min centre distance (m) | smallest cluster share |",
             "|---|---|---|---|---|---|---|"]
    for x in seeds:
        mis = ", ".join(f"{m['option']} → {m['peak_nearest']}" for m in x["reward_peak_misplaced"]) or "none"
        num = x["numbers"]
        cd = num.get("min distance between cluster centres (m)")
        sh = num.get("smallest cluster share")
        lines.append(f"| {x['seed'] if x['seed'] is not None else x['label']} | {x['own_cluster_psi']} of {x['k']} | "
                     f"{x['own_centre_ee'] if x['own_centre_ee'] is not None else '—'} of {x['k']} | "
                     f"{x['reward_peaks_own'] if x['reward_peaks_own'] is not None else '—'} of {x['k']} | {mis} | "
                     f"{'—' if cd is None else f'{cd:.3f}'} | {'—' if sh is None else f'{sh:.3f}'} |")
    dist = ", ".join(f"{c} of {k}: {n} seed{'s' if n != 1 else ''}" for c, n in s["distribution"].items())
    lines += ["", f"Distribution of options mostly in their own psi cluster over seeds: {dist}.", ""]
    if s.get("split"):
        sep = s["separating_numbers"]
        lines += ["### Good seeds (all k options in their own cluster) against bad seeds", "",
                  f"Good: {', '.join(s['good'])}; bad: {', '.join(s['bad'])}. \"separates\": every bad seed lies on "
                  f"one side of every good seed. A number unrelated to the split does so by chance with probability "
                  f"{s['chance_of_separation']:.3f}: of the {sep['tested']} numbers that are not the criterion itself "
                  f"(marked *criterion*), {sep['expected_by_chance']:.1f} would separate by chance; "
                  f"{sep['separate']} do.", "",
                  "| number | good (mean) | bad (mean) | bad − good | separates | good values | bad values |",
                  "|---|---|---|---|---|---|---|"]
        for row in s["good_vs_bad"]:
            mark = " (*criterion*)" if row["criterion"] else ""
            lines.append(f"| {row['number']}{mark} | {row['good']:.4g} | {row['bad']:.4g} | {row['bad_minus_good']:+.4g} | "
                         f"{'yes' if row['separates'] else 'no'} | "
                         f"{', '.join(f'{v:.4g}' for v in row['good_values'])} | "
                         f"{', '.join(f'{v:.4g}' for v in row['bad_values'])} |")
        lines += ["", "In the bad seeds, the options not ending mostly in their own cluster, against those whose "
                      "reward peak is nearest another centre:", ""]
        for b in s["bad_seed_options"]:
            ends = "".join(f"; option {x['option']} (cluster size rank {x['own_size_rank']} of {k}) ends mostly in "
                           f"cluster {x['ends_in']} (size rank {x['ends_in_size_rank']})" for x in b.get("failing") or [])
            lines.append(f"- {b['seed']}: not in own cluster {b['not_in_own_cluster']}; reward peak misplaced "
                         f"{b['reward_peak_misplaced'] or 'none'}{ends}")
        t = s.get("failing_touch_largest")
        if t:
            chance = (f"; if the failing option and where it ends were uniform, all {t['failing']} would with "
                      f"probability (2/{k})^{t['failing']} = {t['chance_all']:.3f}") if t["chance_all"] else ""
            lines += ["", f"{t['touch_largest']} of the {t['failing']} failing options belong to, or end in, the "
                          f"largest psi cluster{chance}."]
        lines.append("")
    for f in sw["figures"]:
        lines += [f"![{f}]({f})", ""]
    lines += ["### Device and wall time", "", "| seed | device | wall time (summary.json) |", "|---|---|---|"]
    for t, x in zip(sw["loaded"], seeds):
        lines.append(f"| {x['seed'] if x['seed'] is not None else x['label']} | {t.get('device') or '—'} | "
                     f"{_fmt_s(x.get('seconds'))} |")
    return lines + [""]


def _claim_parts(sw: dict) -> dict:
    """(variant name, grid, claim) -> the grid's verdict and its paired differences, for a
    reproduce sweep's study (as in verdicts.json)."""
    out = {}
    for v in sw["study"].get("variants", []):
        for g, claims in v["grids"].items():
            for c, r in claims.items():
                out[(v["name"], g, c)] = r
    return out


def changes_md(sweeps: list[dict], before: dict, source: str) -> list[str]:
    """The verdicts that differ from an earlier study's (its verdicts.json), per sweep of the same
    name, variant, grid and claim: the earlier and the new verdict with their paired differences."""
    earlier = {sw["name"]: sw for sw in before.get("sweeps", []) if sw.get("study", {}).get("kind") == "reproduce"}
    lines = ["## Changes against an earlier study", "", f"Earlier verdicts: `{source}`. Per sweep of the same name: "
             "the (variant, grid, claim) cells whose verdict changed, with the paired differences before → now.", ""]
    matched = False
    for sw in sweeps:
        if sw["study"].get("kind") != "reproduce" or sw["name"] not in earlier:
            continue
        matched = True
        old, new = _claim_parts(earlier[sw["name"]]), _claim_parts(sw)
        common = sorted(set(old) & set(new), key=lambda k: (k[2], k[0], k[1]))
        changed = [k for k in common if old[k]["verdict"] != new[k]["verdict"]]
        lines += [f"### {sw['name']}: {len(changed)} of {len(common)} cells changed", ""]
        if changed:
            lines += ["| claim | variant | grid | before | now |", "|---|---|---|---|---|"]
            for k in changed:
                def cell(r):
                    return f"**{r['verdict']}**: " + "; ".join(_part_md(p, True) for p in r.get("parts", []))
                lines.append(f"| ({k[2]}) | `{k[0]}` | {k[1]} | {cell(old[k])} | {cell(new[k])} |")
            lines.append("")
    if not matched:
        lines += ["No sweep of this study has a namesake in the earlier one.", ""]
    return lines


def _why(p: dict) -> str:
    """Why a part's verdict differs between the rules: |mean| / s.e. against 2 and t(n − 1)."""
    ratio = abs(p["mean"]) / p["se"] if p.get("se") else float("inf")
    t = p.get("t") or stats.t_quantile(p["n"])
    return (f"{p['label']} ({p['key']}): {stats.fmt(p['mean'], p['se'], sign=True)}, n = {p['n']}: |mean| = "
            f"{ratio:.2f} s.e., beyond 2 but within t(0.975, {p['n'] - 1}) = {t:.2f}")


def rule_changes(sweeps: list[dict]) -> list[dict]:
    """Every (sweep, variant, grid, claim) whose verdict differs between the t rule and ± 2 s.e.
    (incremental sweeps: (sweep, trial, "", claim)): {"sweep", "variant", "grid", "claim", "now",
    "before", "why"}."""
    out = []
    for sw in sweeps:
        s = sw["study"]
        if s.get("kind") == "reproduce":
            for v in s["variants"]:
                for g, claims in v["grids"].items():
                    for c, r in claims.items():
                        if r.get("verdict_2se", r["verdict"]) != r["verdict"]:
                            why = [_why(p) for p in r["parts"] if p.get("verdict_2se", p["verdict"]) != p["verdict"]]
                            out.append({"sweep": sw["name"], "variant": v["label"], "grid": g, "claim": c,
                                        "now": r["verdict"], "before": r["verdict_2se"], "why": why})
        elif s.get("kind") == "incremental":
            for r in s["trials"]:
                for c, x in r["claims"].items():
                    if x.get("verdict_2se", x["verdict"]) != x["verdict"]:
                        out.append({"sweep": sw["name"], "variant": r["label"], "grid": r.get("env") or "",
                                    "claim": c, "now": x["verdict"], "before": x["verdict_2se"],
                                    "why": [_why({**x, "label": "incremental − plain", "key": c})]})
    return out


def rule_changes_md(sweeps: list[dict]) -> list[str]:
    changes = rule_changes(sweeps)
    lines = ["## Verdicts the t rule changes", "",
             "The cells (sweep, variant, grid, claim) whose verdict under the 95 % t interval differs from the "
             "earlier rule's (beyond ± 2 s.e.). The t quantile at n − 1 degrees of freedom is larger than 2 (2.78 at "
             "4 d.o.f., 5 seeds), so a difference between 2 and t standard errors from 0 was a holds or fails "
             f"before and is a tie now. {len(changes)} cell{'s' * (len(changes) != 1)} change.", ""]
    if changes:
        lines += ["| sweep | variant | grid | claim | before (± 2 s.e.) | now (t interval) | why |",
                  "|---|---|---|---|---|---|---|"]
        lines += [f"| {x['sweep']} | `{x['variant']}` | {x['grid']} | ({x['claim']}) | {x['before']} | **{x['now']}** "
                  f"| {'<br>'.join(x['why'])} |" for x in changes]
    return lines + [""]


def report(sweeps: list[dict], before: dict | None = None, before_source: str = "") -> str:
    lines = ["# Study: verdicts on the paper's claims over the variants of the sweeps", "", f"The rule. {RULE}", ""]
    for sw in sweeps:
        s = sw["study"]
        done = len(sw["loaded"])
        lines += [f"## {sw['name']} ({sw['job']}: {done} of {len(sw['trials'])} trials complete)", "",
                  f"Sweep folder `{sw['folder']}`; whole sweep: {_fmt_s(_seconds(sw.get('seconds')))} wall time "
                  f"(sweep.json, the last `warp-sro sweep` invocation)"
                  f"{'; device ' + str(sw['device']) if sw.get('device') else ''}.",
                  ""]
        if sw["notes"]:
            lines += [f"- note: {n}" for n in sw["notes"]] + [""]
        if s.get("empty"):
            lines += ["No complete trial: nothing to decide.", ""]
            continue
        lines += {"reproduce": _reproduce_md, "incremental": _incremental_md, "fetch": _fetch_md}[s["kind"]](sw)
    lines += rule_changes_md(sweeps)
    if before is not None:
        lines += changes_md(sweeps, before, before_source)
    return "\n".join(lines)
