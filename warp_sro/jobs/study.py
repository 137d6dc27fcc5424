"""``warp-sro study SWEEP [SWEEP ...] [--out DIR]``: verdicts on the paper's claims over the variants
(trials) of the sweeps of a study (``warp-sro sweep`` folders; the specs ship in ``warp_sro/studies``).

Reads each sweep's ``sweep.json`` and its complete trials' summaries (nothing is rerun) and writes
to --out (default ``runs/study``):

- ``report.md``: per sweep, the verdicts (holds / fails / tie) per variant and claim, one sentence
  per claim across the variants, the paired differences ± s.e. per grid, the figures, and the
  device and wall time of every trial and of the sweep;
- ``verdicts.json``: the same numbers and verdicts;
- PNG figures: reproduce sweeps: ``<sweep>_claim_<a..d>.png`` (forest plots: the paired
  differences ± 2 s.e. per grid and variant, coloured by verdict) and ``<sweep>_verdicts.png``;
  incremental sweeps: ``<sweep>_differences.png`` (env x horizon x episodes) and
  ``<sweep>_forest.png``; fetch sweeps: ``<sweep>_seeds.png``.

Reproduce sweeps: the claims (a) SR-AE has the best AUC, (b) SR-AE is best at the first
evaluation, (c) NU/AE beat uniform sampling, (d) SR-options beat Eigen-options under the same
sampling. Incremental sweeps: incremental minus plain SR-options at an equal budget (states
reached, sub-goal spread). Fetch sweeps: per seed, options ending mostly in their own cluster, the
reward-peak diagnostic and the clusters' geometry; good against bad seeds where they split. The
rule (``warp_sro.study``): paired differences over seeds, "holds" beyond +2 s.e., "fails" beyond
-2 s.e., "tie" between.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import tyro

from warp_sro import figures, results, stats, study
from warp_sro.files import write_json, write_text

OUT = "runs/study"
JOBS = ("reproduce", "incremental", "fetch")


# What warp-sro study refuses (a path warp_sro.results cannot read, a sweep of another job): the message names it.
StudyError = results.ResultsError


@dataclasses.dataclass
class StudyArgs:
    """Verdicts on the paper's claims over the variants of a study's sweeps (warp-sro sweep folders)."""

    # sweep folders (each holds sweep.json); A+B reads sweeps A and B as one (the same job, e.g. the
    # readings of one question run as two sweeps)
    sweeps: tyro.conf.Positional[tuple[str, ...]]
    out: str = OUT  # where report.md, verdicts.json and the figures go
    quiet: bool = False  # do not print the sentences and the files written


def main(name: str, argv: list[str]) -> int:
    try:
        args = tyro.cli(StudyArgs, args=list(argv), prog=f"warp-sro {name}", description=__doc__.split("\n\n")[0])
    except SystemExit as err:  # --help (0) or a bad flag (2)
        return int(err.code or 0)
    try:
        result = run(args.sweeps, args.out)
    except (StudyError, ValueError, OSError) as err:
        print(f"warp-sro {name}: error: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        for sw in result["sweeps"]:
            print(f"{sw['name']} ({sw['job']}, {len(sw['loaded'])} of {len(sw['trials'])} trials complete):")
            for s in _sentences(sw):
                print(f"  {s}")
            for note in sw["notes"]:
                print(f"  note: {note}")
        print(f"wrote {', '.join(str(f) for f in result['files'])}")
    return 0


# ---------------------------------------------------------------- reading sweep folders


def read_sweep(path) -> dict:
    """A sweep folder's record, its trials (name, overrides, folder, status) and the complete
    trials' results ("loaded"), with notes on what was left out (read through warp_sro.results)."""
    sw = results.read_sweep(path)
    p = sw.folder
    if sw.job not in JOBS:
        raise StudyError(f"{p} is a sweep of {sw.job!r}; warp-sro study reads sweeps of {', '.join(JOBS)} "
                         f"(for other jobs, warp-sro compare {p})")
    notes, loaded, rows = [], [], []
    for t in sw.trials:
        row = {"name": t.name, "overrides": t.overrides, "folder": str(t.folder), "status": t.status,
               "error": t.error}
        rows.append(row)
        if t.status != "complete":
            notes.append(t.left_out)
            continue
        try:
            run = results.read_run(t.folder)
            found, missing = results.outcomes(run)
        except StudyError as err:
            notes.append(f"trial {t.name} is complete but left out: {err}")
            continue
        entry = {**row, "config": run.config, "device": run.record.get("device")}
        if sw.job == "reproduce":
            entry.update(grids={o.grid: o.summary for o in found}, missing_grids=missing,
                         wall_s=results.wall_time(t.folder))
            if missing:
                notes.append(f"trial {t.name}: grid(s) {', '.join(missing)} have no summary.json, left out")
        else:
            entry["summary"] = found[0].summary
        loaded.append(entry)
    return {"name": str(sw.spec.get("name") or p.name), "folder": str(p), "job": sw.job, "spec": sw.spec,
            "seconds": sw.seconds, "device": sw.device, "trials": rows, "loaded": loaded, "notes": notes}


def read_joined(arg: str) -> dict:
    """``A+B+...``: the sweeps read as one (their trials in order; the wall time their sum); a
    plain path: read_sweep. The parts must be sweeps of one job with distinct trial names."""
    parts = [q for q in str(arg).split("+") if q]
    if len(parts) == 1 and Path(str(arg)).exists():
        return read_sweep(arg)
    sweeps = [read_sweep(q) for q in parts]
    jobs = sorted({sw["job"] for sw in sweeps})
    if len(jobs) > 1:
        raise StudyError(f"{arg}: joined sweeps must be of one job; these are of {', '.join(jobs)}")
    names = [t["name"] for sw in sweeps for t in sw["trials"]]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise StudyError(f"{arg}: trial {dup[0]!r} is in more than one of the joined sweeps; join sweeps of "
                         "different variants")
    seconds = [sw["seconds"] for sw in sweeps]
    devices = sorted({str(sw["device"]) for sw in sweeps if sw["device"] is not None}) or [None]
    return {"name": " + ".join(sw["name"] for sw in sweeps), "folder": " + ".join(sw["folder"] for sw in sweeps),
            "job": jobs[0], "spec": sweeps[0]["spec"], "device": devices[0] if len(devices) == 1 else ", ".join(devices),
            "seconds": sum(seconds) if all(isinstance(x, (int, float)) for x in seconds) else None,
            "trials": [t for sw in sweeps for t in sw["trials"]], "loaded": [t for sw in sweeps for t in sw["loaded"]],
            "notes": [n for sw in sweeps for n in sw["notes"]] + [
                f"read as one from {len(sweeps)} sweeps: " + "; ".join(
                    f"{sw['name']} ({len(sw['loaded'])} trials"
                    + (f", {sw['seconds']:.0f} s" if isinstance(sw["seconds"], (int, float)) else "") + ")"
                    for sw in sweeps)]}


# ---------------------------------------------------------------- the study


def analyse(sw: dict) -> dict:
    """The verdicts of one read sweep (warp_sro.study's functions of its summaries)."""
    if not sw["loaded"]:
        return {"kind": sw["job"], "empty": True}
    if sw["job"] == "reproduce":
        return study.reproduce_study(sw["loaded"])
    if sw["job"] == "incremental":
        return study.incremental_study(sw["loaded"])
    return study.fetch_study(sw["loaded"])


def run(paths, out=OUT) -> dict:
    """Read the sweeps, decide, write report.md, verdicts.json and the figures into ``out``."""
    if not paths:
        raise StudyError("name at least one sweep folder (warp-sro study SWEEP ...)")
    sweeps = [read_joined(p) for p in paths]
    seen = {}
    for sw in sweeps:  # figure names: one per sweep
        n = seen[sw["name"]] = seen.get(sw["name"], 0) + 1
        sw["tag"] = _slug(sw["name"] if n == 1 else f"{sw['name']}-{n}")
    out = Path(out)
    if (out / "sweep.json").is_file() or (out / "config.json").is_file():
        raise StudyError(f"--out {out} holds a run or a sweep; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for sw in sweeps:
        sw["study"] = analyse(sw)
        sw["figures"] = draw(sw, out)
        files += [out / f for f in sw["figures"]]
    write_text(out / "report.md", report(sweeps))
    write_json(out / "verdicts.json", {"rule": RULE, "sweeps": [
        {k: sw[k] for k in ("name", "folder", "job", "seconds", "device", "trials", "notes", "figures")}
        | {"study": sw["study"]} for sw in sweeps]})
    return {"sweeps": sweeps, "files": [out / "report.md", out / "verdicts.json", *files]}


RULE = ("Paired differences over seeds (the same seeds and pairs for every method): mean of the per-seed "
        "differences, s.e. = sd(ddof=1) / sqrt(n). holds: > 2 s.e. in the claimed direction; fails: > 2 s.e. in "
        "the opposite direction; tie otherwise. A claim of several parts holds on a grid when every part holds "
        "(fails when any fails); over grids: holds when it holds on every grid, fails when it fails on any.")


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)


def _sentences(sw: dict) -> list[str]:
    s = sw["study"]
    if s.get("empty"):
        return ["no complete trial"]
    if s["kind"] == "fetch":
        return [s["sentence"]]
    return list(s["sentences"].values())


# ---------------------------------------------------------------- figures


def draw(sw: dict, out: Path) -> list[str]:
    """The sweep's figures into ``out``; returns their file names."""
    s, tag = sw["study"], sw["tag"]
    if s.get("empty"):
        return []
    files = []
    if s["kind"] == "reproduce":
        variants = s["variants"]
        grids = list(dict.fromkeys(g for v in variants for g in v["grids"]))
        for c, spec in study.CLAIMS.items():
            panels = {}
            rival = spec["parts"][0][1] is None
            for g in grids:
                panels[g] = [(v["label"], [{"name": "SR-AE − best other" if rival else p["label"],
                                            "mean": p.get("mean"), "se": p.get("se"), "verdict": p["verdict"],
                                            "note": f"vs {study.LABELS.get(p['b'], p['b'])}" if rival and p.get("b")
                                            else None}
                                           for p in (v["grids"].get(g) or {}).get(c, {}).get("parts", [])])
                             for v in variants]
            f = f"{tag}_claim_{c}.png"
            what = {"auc": "AUC", "first": "first evaluation"}[spec["parts"][0][2]]
            figures.study_forest(panels, out / f, suptitle=f"{sw['name']}: ({c}) {spec['title']}; paired "
                                 "differences over seeds, ± 2 s.e., colour = verdict (hollow: tie)",
                                 xlabel=f"paired difference in {what} (± 2 s.e.)")
            files.append(f)
        cols = [f"({c}) {g}" for c in study.CLAIMS for g in grids]
        cells = {(v["label"], f"({c}) {g}"): v["grids"][g][c]["verdict"] for v in variants for c in study.CLAIMS
                 for g in v["grids"]}
        f = f"{tag}_verdicts.png"
        figures.study_verdict_matrix([v["label"] for v in variants], cols, cells, out / f,
                                     suptitle=f"{sw['name']}: verdict per variant, claim and grid")
        files.append(f)
    elif s["kind"] == "incremental":
        rows = s["trials"]
        keys = [(r["env"], r["horizon"], r["episodes"]) for r in rows]
        if len(set(keys)) == len(keys) and all(k[1] is not None and k[2] is not None for k in keys):
            envs = list(dict.fromkeys(r["env"] for r in rows))
            hs = sorted({r["horizon"] for r in rows})
            es = sorted({r["episodes"] for r in rows})
            panels = {}
            for metric, spec in study.INCREMENTAL_CLAIMS.items():
                for env in envs:
                    panels[f"{env}: {spec['short']}"] = {
                        "rows": hs, "cols": es, "row_name": "horizon", "col_name": "episodes per iteration",
                        "cells": {(r["horizon"], r["episodes"]): (r["claims"][metric]["mean"],
                                                                  r["claims"][metric]["se"],
                                                                  r["claims"][metric]["verdict"])
                                  for r in rows if r["env"] == env}}
            f = f"{tag}_differences.png"
            figures.study_heatmaps(panels, out / f, suptitle=f"{sw['name']}: incremental minus plain SR-options at "
                                   "an equal budget (paired over seeds, mean ± s.e.), colour = verdict")
            files.append(f)
        panels = {spec["short"]: [(r["label"], [{"name": spec["short"], "mean": r["claims"][m]["mean"],
                                                 "se": r["claims"][m]["se"], "verdict": r["claims"][m]["verdict"]}])
                                  for r in rows] for m, spec in study.INCREMENTAL_CLAIMS.items()}
        f = f"{tag}_forest.png"
        figures.study_forest(panels, out / f, suptitle=f"{sw['name']}: incremental minus plain SR-options "
                             "(equal budget), paired over seeds, ± 2 s.e.", xlabel="difference (± 2 s.e.)")
        files.append(f)
    else:
        seeds = s["seeds"]
        labels = [str(x["seed"]) if x["seed"] is not None else x["label"] for x in seeds]
        groups = ["good" if x["own_cluster_psi"] == x["k"] else "bad" for x in seeds]
        k = s["k"]
        panels = [{"kind": "hist", "title": "options mostly in own cluster (psi):\nseeds per count",
                   "values": [x["own_cluster_psi"] for x in seeds if x["own_cluster_psi"] is not None], "top": k},
                  {"kind": "dots", "title": "options mostly in own cluster (psi)", "seeds": labels,
                   "values": [x["own_cluster_psi"] for x in seeds], "groups": groups, "ref": k, "top": k},
                  {"kind": "dots", "title": "options whose reward peak is nearest own centre", "seeds": labels,
                   "values": [x["reward_peaks_own"] for x in seeds], "groups": groups, "ref": k, "top": k}]
        for num in ("min distance between cluster centres (m)", "smallest cluster share",
                    "min fraction of roll-outs ending in own cluster (psi)"):
            if all(num in x["numbers"] for x in seeds):
                panels.append({"kind": "dots", "title": num, "seeds": labels,
                               "values": [x["numbers"][num] for x in seeds], "groups": groups, "ref": None})
        f = f"{tag}_seeds.png"
        figures.study_seeds(panels, out / f, suptitle=f"{sw['name']}: per seed (k = {k})")
        files.append(f)
    return files


# ---------------------------------------------------------------- report.md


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
        vs = f" vs {study.LABELS.get(p['b'], p['b'])}" if not with_name and p.get("b") else ""
        text = f"{stats.fmt(p['mean'], p['se'], sign=True)}{vs} " + (p["verdict"] if with_name else f"**{p['verdict']}**")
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
              "Mean of the per-seed differences ± one standard error, and the verdict on the grid.", ""]
    for c, spec in study.CLAIMS.items():
        parts = spec["parts"]
        if parts[0][1] is None:
            how = (f"SR-AE minus the best other method by mean {'AUC' if parts[0][2] == 'auc' else 'first evaluation'}"
                   " (named)")
        else:
            names = spec.get("part_names") or [None] * len(parts)
            how = "; ".join(f"{n}: {study.LABELS[a]} − {study.LABELS[b]}" if n else f"{study.LABELS[a]} − "
                            f"{study.LABELS[b]}" for (a, b, _), n in zip(parts, names)) + \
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


def report(sweeps: list[dict]) -> str:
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
    return "\n".join(lines)
