"""``warp-sro reproduce``: the whole Figure 4 (four grids, six methods, seeds x pairs) and one
report page comparing the result with the paper's claim, whatever it shows."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from warp_sro import figures, runio
from warp_sro.evaluate import (LABELS, Evaluation, add_protocol_arguments, config_from, config_from_json,
                               print_summary)
from warp_sro.paper import PAPER
from warp_sro.pipeline import versions

CLAIM = "SR-AE has the best training curve in all four grids (area under the curve and performance at t = 0)."


def add_arguments(p):
    from warp_sro.cli import add_common

    p.add_argument("--grids", default=",".join(PAPER), help="comma-separated grids")
    p.add_argument("--steps-scale", type=float, default=1.0,
                   help="scale the paper's training steps (e.g. 0.1 for a quick run)")
    add_protocol_arguments(p, with_env=False)
    p.add_argument("--resume", action="store_true", help="keep finished grids and resume an interrupted one")
    add_common(p, "runs/reproduce")


def run(args):
    grids = [g.strip() for g in args.grids.split(",") if g.strip()]
    out = runio.prepare(args.out, args.force, resume=args.resume, marker="report.md")
    results = {}
    t0 = time.perf_counter()
    for g in grids:
        gdir = out / g
        gdir.mkdir(exist_ok=True)
        if args.resume and (gdir / "summary.json").exists() and not (gdir / "checkpoint.npz").exists():
            results[g] = json.loads((gdir / "summary.json").read_text())
            print(f"{g}: finished earlier, kept")
            continue
        resume = args.resume and (gdir / "checkpoint.npz").exists()
        if resume:
            cfg = config_from_json(json.loads((gdir / "config.json").read_text())["config"])
        else:
            cfg = config_from(args, env=g)
            cfg.steps = max(int(round(PAPER[g].steps * args.steps_scale)) if g in PAPER else 50_000, cfg.evals)
        ev = Evaluation(cfg, gdir, args.device, record=args.rrd, progress=False if args.quiet else None)
        if not resume:
            runio.write_json(gdir / "config.json", {"command": "evaluate", "command_line": runio.command_line(),
                                                    "device": str(ev.device), "config": ev.cfg, "versions": versions()})
        results[g] = ev.run(resume=resume)
        print_summary(results[g], ev)
    total = time.perf_counter() - t0
    runio.write_json(out / "config.json", {"command": "reproduce", "command_line": runio.command_line(),
                                           "grids": grids, "device": args.device, "versions": versions()})
    write_report(out, results, total)
    print(f"wrote {out / 'report.md'}")


def paired_margin(methods: dict, a: str, b: str, key: str = "auc") -> dict:
    """a - b per seed (same seeds and pairs for every method): mean and standard error."""
    d = np.asarray(methods[a][key]["per_seed"]) - np.asarray(methods[b][key]["per_seed"])
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    return {"vs": b, "mean": float(d.mean()), "se": se, "clear": bool(abs(d.mean()) > 2 * se)}


def verdicts(results: dict) -> dict:
    """Per grid: the best method by AUC and by the first evaluation, whether SR-AE is best, and
    SR-AE's paired margin over the best other method (clear: more than 2 standard errors)."""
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


def write_report(out: Path, results: dict, total_seconds: float):
    v = verdicts(results)
    lines = ["# Successor Options, Figure 4: reproduced", "", f"The paper's claim: {CLAIM}", ""]
    held_auc = [g for g in v if v[g]["sr_ae_best_auc"]]
    held_first = [g for g in v if v[g]["sr_ae_best_first"]]
    lines += [f"**Result.** SR-AE has the best area under the curve in {len(held_auc)} of {len(v)} grids"
              f"{' (' + ', '.join(held_auc) + ')' if held_auc else ''}, and the best first evaluation in "
              f"{len(held_first)} of {len(v)}{' (' + ', '.join(held_first) + ')' if held_first else ''}.", ""]
    for g, s in results.items():
        lines += [f"## {g}", "",
                  f"{s['learners']} learners ({len(s['methods'])} methods), {s['steps']:,} training steps each, "
                  f"evaluation horizon {s['eval_horizon']}; device {s['device']}; "
                  f"training + evaluation {s['seconds']['training']:.1f} s "
                  f"({s['learner_steps_per_s']:.3g} learner-steps/s), option discovery {s['seconds']['discovery']:.1f} s.",
                  "",
                  "| method | AUC (mean return over evaluations) | first evaluation | last evaluation |",
                  "|---|---|---|---|"]
        for k, r in sorted(s["methods"].items(), key=lambda kv: -kv[1]["auc"]["mean"]):
            lines.append(f"| {r['label']} | {r['auc']['mean']:.3f} ± {r['auc']['se']:.3f} | "
                         f"{r['first']['mean']:.3f} ± {r['first']['se']:.3f} | "
                         f"{r['last']['mean']:.3f} ± {r['last']['se']:.3f} |")
        lines += ["", f"Best AUC: {LABELS[v[g]['best_auc']]}; best first evaluation: {LABELS[v[g]['best_first']]}. "
                  "(± is one standard error over seeds.)"]
        for key, what in (("auc", "AUC"), ("first", "first evaluation")):
            mg = v[g].get(f"sr_ae_margin_{key}")
            if mg:
                lines.append(f"SR-AE minus {LABELS[mg['vs']]} ({what}, paired over seeds): {mg['mean']:+.3f} ± "
                             f"{mg['se']:.3f}, {'a clear difference' if mg['clear'] else 'within 2 standard errors'}.")
        lines += ["",
                  f"![curves]({g}/curves.png)", "", f"![visitation]({g}/visitation.png)", ""]
    lines += [f"Total wall time: {total_seconds:.1f} s.", ""]
    (out / "report.md").write_text("\n".join(lines))
    runio.write_json(out / "verdicts.json", v)
    _panel_figure(out, results)


def _panel_figure(out: Path, results: dict):
    import csv

    import matplotlib.pyplot as plt

    from warp_sro.recording import PALETTE

    grids = list(results)
    fig, axes = plt.subplots(1, len(grids), figsize=(4.5 * len(grids), 3.8), squeeze=False)
    for ax, g in zip(axes[0], grids):
        rows = list(csv.DictReader((out / g / "curves.csv").open()))
        methods = list(dict.fromkeys(r["method"] for r in rows))
        for i, m in enumerate(methods):
            data = {}
            for r in rows:
                if r["method"] == m:
                    data.setdefault(int(r["eval"]), (int(r["step"]), []))[1].append(float(r["return"]))
            steps = np.array([data[e][0] for e in sorted(data)])
            vals = [np.array(data[e][1]) for e in sorted(data)]
            mean = np.array([x.mean() for x in vals])
            se = np.array([x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else 0.0 for x in vals])
            col = PALETTE[i % len(PALETTE)] / 255
            ax.plot(steps, mean, label=LABELS[m], color=col)
            ax.fill_between(steps, mean - se, mean + se, color=col, alpha=0.2)
        ax.set_title(g)
        ax.set_xlabel("training steps")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("return")
    axes[0, -1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "figure4c.png", dpi=110)
    plt.close(fig)
