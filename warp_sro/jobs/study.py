"""``warp-sro study SWEEP [SWEEP ...] [--out DIR]``: verdicts on the paper's claims over the variants
(trials) of the sweeps of a study (``warp-sro sweep`` folders; the specs ship in ``warp_sro/jobs/studies``).

Reads each sweep's ``sweep.json`` and its complete trials' summaries (nothing is rerun) and writes
to --out (default ``runs/study``):

- ``report.md``: per sweep, the verdicts (holds / fails / tie) per variant and claim, one sentence
  per claim across the variants, the paired differences ± s.e. per grid, the figures, and the
  device and wall time of every trial and of the sweep;
- ``verdicts.json``: the same numbers and verdicts;
- PNG figures: reproduce sweeps: ``<sweep>_claim_<a..d>.png`` (forest plots: the paired
  differences with their 95 % t intervals per grid and variant, coloured by verdict) and ``<sweep>_verdicts.png``;
  incremental sweeps: ``<sweep>_differences.png`` (env x horizon x episodes) and
  ``<sweep>_forest.png``; fetch sweeps: ``<sweep>_seeds.png``.

Reproduce sweeps: the claims (a) SR-AE has the best AUC, (b) SR-AE is best at the first
evaluation, (c) NU/AE beat uniform sampling, (d) SR-options beat Eigen-options under the same
sampling. Incremental sweeps: incremental minus plain SR-options at an equal budget (states
reached, sub-goal spread). Fetch sweeps: per seed, options ending mostly in their own cluster, the
reward-peak diagnostic and the clusters' geometry; good against bad seeds where they split. The
rule (``warp_sro.analysis.study``): paired differences over seeds, "holds" when their 95 % Student-t interval
(n - 1 d.o.f.) lies above 0, "fails" when below, "tie" otherwise; report.md lists the verdicts that
differ under the earlier rule (beyond ± 2 s.e.).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import tyro

from warp_sro import figures, jobs
from warp_sro.analysis import study, study_fetch
from warp_sro.base.names import LABELS
from warp_sro.jobs.study_report import RULE, report
from warp_sro.runs import results
from warp_sro.runs.files import write_json, write_text

OUT = "runs/study"
JOBS = ("reproduce", "incremental", "fetch")


# What warp-sro study refuses (a path warp_sro.runs.results cannot read, a sweep of another job): the message names it.
StudyError = results.ResultsError


@dataclasses.dataclass
class StudyArgs:
    """Verdicts on the paper's claims over the variants of a study's sweeps (warp-sro sweep folders)."""

    # sweep folders (each holds sweep.json); A+B reads sweeps A and B as one (the same job, e.g. the
    # readings of one question run as two sweeps)
    sweeps: tyro.conf.Positional[tuple[str, ...]]
    out: str = OUT  # where report.md, verdicts.json and the figures go
    # an earlier study's verdicts.json: the report lists the verdicts that changed against it
    before: str | None = None
    quiet: bool = False  # do not print the sentences and the files written


def main(name: str, argv: list[str]) -> int:
    def body(args: StudyArgs):
        result = run(args.sweeps, args.out, before=args.before)
        if not args.quiet:
            for sw in result["sweeps"]:
                print(f"{sw['name']} ({sw['job']}, {len(sw['loaded'])} of {len(sw['trials'])} trials complete):")
                for s in _sentences(sw):
                    print(f"  {s}")
                for note in sw["notes"]:
                    print(f"  note: {note}")
            print(f"wrote {', '.join(str(f) for f in result['files'])}")

    return jobs.command(name, StudyArgs, argv, body, description=__doc__.split("\n\n")[0])


# ---------------------------------------------------------------- reading sweep folders


def read_sweep(path) -> dict:
    """A sweep folder's record, its trials (name, overrides, folder, status) and the complete
    trials' results ("loaded"), with notes on what was left out (read through warp_sro.runs.results)."""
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
            found, missing = results.outcomes(run, *jobs.reads(run.job))
        except StudyError as err:
            notes.append(f"trial {t.name} is complete but left out: {err}")
            continue
        entry = {**row, "config": run.config, "device": run.record.get("device")}
        if jobs.get(sw.job).grids_inside:
            entry.update(grids={o.grid: o.summary for o in found}, missing_grids=missing,
                         wall_s=results.wall_time(t.folder), returns={o.grid: results.read_returns(o.folder)
                                                                      for o in found})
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
    """The verdicts of one read sweep (warp_sro.analysis.study's functions of its summaries)."""
    if not sw["loaded"]:
        return {"kind": sw["job"], "empty": True}
    if sw["job"] == "reproduce":
        return study.reproduce_study(sw["loaded"])
    if sw["job"] == "incremental":
        return study.incremental_study(sw["loaded"])
    return study_fetch.fetch_study(sw["loaded"])


def run(paths, out=OUT, before: str | None = None) -> dict:
    """Read the sweeps, decide, write report.md, verdicts.json and the figures into ``out``;
    ``before``: an earlier study's verdicts.json, whose changed verdicts the report lists."""
    if not paths:
        raise StudyError("name at least one sweep folder (warp-sro study SWEEP ...)")
    earlier = None
    if before is not None:
        try:
            earlier = json.loads(Path(before).read_text())
        except (OSError, ValueError) as e:
            raise StudyError(f"--before {before}: not a readable verdicts.json ({e}); name the verdicts.json an "
                             "earlier warp-sro study wrote") from None
        if not isinstance(earlier, dict) or not isinstance(earlier.get("sweeps"), list):
            raise StudyError(f"--before {before}: not a verdicts.json of warp-sro study (no list of sweeps)")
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
    write_text(out / "report.md", report(sweeps, earlier, before or ""))
    write_json(out / "verdicts.json", {"rule": RULE, "sweeps": [
        {k: sw[k] for k in ("name", "folder", "job", "seconds", "device", "trials", "notes", "figures")}
        | {"study": sw["study"]} for sw in sweeps]})
    return {"sweeps": sweeps, "files": [out / "report.md", out / "verdicts.json", *files]}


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
                                            "mean": p.get("mean"), "se": p.get("se"), "ci": p.get("ci"),
                                            "verdict": p["verdict"],
                                            "note": f"vs {LABELS.get(p['b'], p['b'])}" if rival and p.get("b")
                                            else None}
                                           for p in (v["grids"].get(g) or {}).get(c, {}).get("parts", [])])
                             for v in variants]
            f = f"{tag}_claim_{c}.png"
            what = {"auc": "AUC", "first": "first evaluation"}[spec["parts"][0][2]]
            figures.study_forest(panels, out / f, suptitle=f"{sw['name']}: ({c}) {spec['title']}; paired "
                                 "differences over seeds, 95 % t intervals, colour = verdict (hollow: tie)",
                                 xlabel=f"paired difference in {what} (95 % t interval)")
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
                                                 "se": r["claims"][m]["se"], "ci": r["claims"][m].get("ci"),
                                                 "verdict": r["claims"][m]["verdict"]}])
                                  for r in rows] for m, spec in study.INCREMENTAL_CLAIMS.items()}
        f = f"{tag}_forest.png"
        figures.study_forest(panels, out / f, suptitle=f"{sw['name']}: incremental minus plain SR-options "
                             "(equal budget), paired over seeds, 95 % t intervals", xlabel="difference (95 % t interval)")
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
