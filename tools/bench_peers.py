"""Successor Options among its peers: the paper's evaluation (``warp-sro evaluate``) of every option
set x exploration rule on the paper's four grids and on finite gymnasium envs, one run per env on
this machine, timed per env; the AUC table with 95 % Student-t intervals over the seeds, the
verdict on "SR-options beat each peer under the same sampling" (paired over seeds,
``warp_sro.analysis.study.peer_claims``) and a figure.

    python tools/bench_peers.py --out runs/bench_peers [--docs docs/peers.md] [--quick]

Prints a table (env, seconds, learner-steps/s of the kernels while training, the real env's
steps/s in its check: the baseline), writes bench_peers.json, peers.png and, with --docs, the
docs page. --quick: grid-1 and FrozenLake 4x4 at a tiny size (the test's)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from warp_sro import cli  # noqa: E402
from warp_sro.analysis import stats, study  # noqa: E402
from warp_sro.base.names import LABELS  # noqa: E402
from warp_sro.runs import files  # noqa: E402

METHODS = ("q", "sr", "sr-nu", "sr-ae", "eigen", "eigen-nu", "covering", "covering-nu", "betweenness",
           "betweenness-nu", "random", "random-nu")
PEERS = ("eigen", "covering", "betweenness", "random")
# (name, the evaluate flags that select it)
ENVS = [
    ("grid-1", ["--env", "grid-1"]),
    ("grid-2", ["--env", "grid-2"]),
    ("grid-3", ["--env", "grid-3"]),
    ("grid-4", ["--env", "grid-4"]),
    ("FrozenLake 8x8", ["--gym", "FrozenLake-v1", "--gym-kwargs", "map_name=8x8,is_slippery=False"]),
    ("FrozenLake 8x8 slippery", ["--gym", "FrozenLake-v1", "--gym-kwargs", "map_name=8x8"]),
    ("CliffWalking", ["--gym", "CliffWalking-v1"]),
    ("Taxi", ["--gym", "Taxi-v4"]),
    ("MiniGrid FourRooms", ["--gym", "MiniGrid-FourRooms-v0"]),
    ("MiniGrid DoorKey 5x5", ["--gym", "MiniGrid-DoorKey-5x5-v0"]),
]
QUICK = [("grid-1", ["--env", "grid-1", "--steps", "3000", "--sr.updates", "20000", "--options.steps", "20000"]),
         ("FrozenLake 4x4", ["--gym", "FrozenLake-v1", "--gym-kwargs", "is_slippery=False", "--steps", "3000",
                             "--finite.transitions", "4000"])]


def run_env(name: str, flags: list, out: Path, seeds: int, pairs: int, evals: int, extra: list) -> dict:
    folder = out / "runs" / name.replace(" ", "_")
    t = time.perf_counter()
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = cli.main(["evaluate", *flags, "--methods", ",".join(METHODS), "--seeds", str(seeds), "--pairs",
                       str(pairs), "--evals", str(evals), *extra, "--quiet", "--no-rrd", "--force",
                       "--out", str(folder)])
    wall = time.perf_counter() - t
    if rc != 0:
        why = [line for line in err.getvalue().splitlines() if "error" in line] or err.getvalue().splitlines()[-1:]
        return {"env": name, "refused": (why[0] if why else f"exit {rc}").split("error: ", 1)[-1], "seconds": wall}
    return {"env": name, "seconds": wall, "folder": str(folder), **read_run(folder)}


def read_run(folder: Path) -> dict:
    """What the page reports of a finished run folder (its summary.json)."""
    summary = json.loads((Path(folder) / "summary.json").read_text())
    s = summary.get("seconds", {})
    training = float(s.get("training", float("nan")))
    steps = int(summary.get("steps", 0))
    rate = summary.get("learner_steps_per_s") or (summary["learners"] * steps / training if training else None)
    real = s.get("real_env")
    real_rate = None
    if real and summary.get("learners"):  # the check plays at most eval_horizon steps per learner
        real_rate = summary["learners"] * summary.get("eval_horizon", 0) / real
    auc = {m: r["auc"] for m, r in summary["methods"].items()}
    check = {m: {"model": r["final_undiscounted_model"]["mean"], "real": (r.get("final_undiscounted_real_env") or
                                                                       {}).get("mean")}
             for m, r in summary["methods"].items() if "final_undiscounted_model" in r}
    return {"training_seconds": training, "learner_steps_per_s": rate, "real_env_steps_per_s_at_most": real_rate,
            "steps": steps, "auc": auc, "verdicts": study.peer_claims(summary, PEERS), "task": summary.get("task"),
            "real_env_check": check}


def ci_text(a: dict) -> str:
    ci = stats.t_interval(a["per_seed"])
    return stats.fmt_ci(a["mean"], ci, len(a["per_seed"]), digits=3)


def draw(rows: list, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if "auc" in r]
    n = len(done)
    cols = min(n, 5)
    fig, axes = plt.subplots(math.ceil(n / cols), cols, figsize=(3.3 * cols, 3.6 * math.ceil(n / cols)),
                             squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, r in zip(axes.ravel(), done):
        ms = [m for m in METHODS if m in r["auc"]]
        y = np.arange(len(ms))[::-1]
        means = [r["auc"][m]["mean"] for m in ms]
        cis = [stats.t_interval(r["auc"][m]["per_seed"]) for m in ms]
        lo = [mu - (c[0] if c else mu) for mu, c in zip(means, cis)]
        hi = [(c[1] if c else mu) - mu for mu, c in zip(means, cis)]
        colours = ["#d62728" if m.startswith("sr") else "#7f7f7f" if m == "q" else "#1f77b4" for m in ms]
        ax.errorbar(means, y, xerr=[lo, hi], fmt="none", ecolor="#444", capsize=2, lw=1)
        ax.scatter(means, y, c=colours, zorder=3, s=18)
        ax.set_yticks(y, [LABELS.get(m, m) for m in ms], fontsize=7)
        ax.set_title(r["env"], fontsize=9)
        ax.tick_params(axis="x", labelsize=7)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle("AUC (mean greedy return over the evaluations), 95 % t interval over seeds; red: SR-options",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def page(rows: list, meta: dict, figure: str) -> str:
    lines = ["# Successor Options among its peers", "",
             "The paper's evaluation (SMDP Q-learning with intra-option updates, `warp-sro evaluate`) of every option "
             "set beside SR-options — Eigen-options (Machado et al. 2017), covering options (Jinnai et al. 2019), "
             "betweenness sub-goals (Şimşek & Barto 2008) and random sub-goals — each under uniform and NU "
             "exploration, on the paper's four grids and on finite gymnasium envs (`--gym`: the env's own rewards, "
             "terminations and starts). Sub-goal peers (betweenness, random) follow the learnt SR's rows "
             "psi_g as SR-options do, so they differ from SR-options only in where the sub-goals are.", "",
             f"Measured with `python tools/bench_peers.py --docs docs/peers.md` on {meta['device']} "
             f"({meta['date']}, commit {meta['commit']}): {meta['seeds']} seeds, {meta['pairs']} start/goal pairs "
             f"(grids) or starts (gym envs), {meta['evals']} evaluations; grids at the paper's training steps with "
             f"every option set solved exactly (`--options.solver exact`: no peer is a half-learnt baseline), gym envs "
             f"at {meta['gym_steps']:,} steps with the options by value iteration on a random walk's model; "
             f"{meta['total_seconds']:.0f} s in all.", "",
             f"![AUC per env]({figure})", "",
             "## AUC per env (mean [95 % t interval] over seeds)", ""]
    done = [r for r in rows if "auc" in r]
    lines.append("| method | " + " | ".join(r["env"] for r in done) + " |")
    lines.append("|---|" + "---|" * len(done))
    for m in METHODS:
        cells = [ci_text(r["auc"][m]) if m in r["auc"] else "—" for r in done]
        lines.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
    lines += ["", "## SR-options against each peer", "",
              "Paired over seeds, AUC: SR-options − peer (uniform) and SR-NU − peer-NU; *holds* where the 95 % t "
              "interval lies above 0, *fails* below, *tie* otherwise; a peer's verdict combines its two parts "
              "(holds if both hold, fails if either fails), the study's rule.", ""]
    lines.append("| env | " + " | ".join(LABELS[p] for p in PEERS) + " |")
    lines.append("|---|" + "---|" * len(PEERS))
    for r in done:
        cells = []
        for p in PEERS:
            v = r["verdicts"].get(p)
            if v is None:
                cells.append("—")
                continue
            parts = ", ".join(f"{k} {d['mean']:+.3f}" for k, d in v["parts"].items())
            cells.append(f"**{v['verdict']}** ({parts})")
        lines.append(f"| {r['env']} | " + " | ".join(cells) + " |")
    tally = {p: {} for p in PEERS}
    for r in done:
        for p in PEERS:
            if p in r["verdicts"]:
                tally[p][r["verdicts"][p]["verdict"]] = tally[p].get(r["verdicts"][p]["verdict"], 0) + 1
    lines += ["", "Over the envs: " + "; ".join(
        f"against {LABELS[p]}: " + ", ".join(f"{v} on {n}" for v, n in sorted(t.items())) for p, t in tally.items())
        + ".", ""]
    checked = [r for r in done if r.get("real_env_check")]
    if checked:
        lines += ["## The real env's check", "",
                  "The final greedy policies rolled out once each in the real gymnasium env from the same starts: the "
                  "mean undiscounted return there beside the learners' model's (deterministic envs agree exactly; "
                  "a stochastic one within sampling error; MiniGrid's reward falls with the episode's length, which "
                  "the empirical model averages).", "",
                  "| env | " + " | ".join(LABELS.get(m, m) for m in ("q", "sr", "sr-nu", "eigen")) + " |",
                  "|---|" + "---|" * 4]
        for r in checked:
            cells = []
            for m in ("q", "sr", "sr-nu", "eigen"):
                c = r["real_env_check"].get(m)
                cells.append("—" if c is None or c["real"] is None else f"{c['model']:.3f} / {c['real']:.3f}")
            lines.append(f"| {r['env']} | " + " | ".join(cells) + " |")
        lines += ["", "(model / real env)", ""]
    refused = [r for r in rows if "refused" in r]
    if refused:
        lines += ["## Not evaluated", ""] + [f"- {r['env']}: refused — {r['refused']}" for r in refused] + [""]
    lines += ["## Time per env", "",
              "| env | wall (s) | learner-steps/s (kernels, training) | task |", "|---|---|---|---|"]
    for r in rows:
        if "auc" not in r:
            continue
        task = r.get("task") or {}
        what = ("the map" if not task else f"{task.get('model')}, {task.get('successors_per_state_action')} "
                "successor(s) per (s, a)")
        rate = r["learner_steps_per_s"]
        lines.append(f"| {r['env']} | {r['seconds']:.1f} | {rate:.3g} | {what} |" if rate else
                     f"| {r['env']} | {r['seconds']:.1f} | — | {what} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/bench_peers")
    ap.add_argument("--docs", default=None, help="write the docs page here (its figure beside it)")
    ap.add_argument("--quick", action="store_true", help="grid-1 and FrozenLake 4x4 at a tiny size")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--pairs", type=int, default=100)
    ap.add_argument("--evals", type=int, default=50)
    ap.add_argument("--gym-steps", type=int, default=50_000)
    ap.add_argument("--transitions", type=int, default=100_000, help="--finite.transitions of the gym envs")
    ap.add_argument("--redraw", action="store_true", help="the page and figure again from --out's bench_peers.json "
                                                          "and run folders (nothing runs)")
    a = ap.parse_args(argv)
    if a.redraw:
        return redraw(Path(a.out), a.docs)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    envs = QUICK if a.quick else ENVS
    seeds, pairs, evals = (2, 6, 3) if a.quick else (a.seeds, a.pairs, a.evals)
    rows = []
    t0 = time.perf_counter()
    print(f"{'env':<26} {'seconds':>8} {'learner-steps/s':>16} {'real env steps/s':>17}")
    for name, flags in envs:
        if a.quick:
            extra = []
        elif "--env" in flags:  # the options by value iteration: exact, so no peer is a half-learnt baseline
            extra = ["--options.solver", "exact"]
        else:
            extra = ["--steps", str(a.gym_steps), "--finite.transitions", str(a.transitions)]
        r = run_env(name, flags, out, seeds, pairs, evals, extra)
        rows.append(r)
        if "refused" in r:
            print(f"{name:<26} refused: {r['refused'][:90]}")
            continue
        rate, real = r["learner_steps_per_s"], r["real_env_steps_per_s_at_most"]
        print(f"{name:<26} {r['seconds']:>8.1f} {rate or float('nan'):>16.3g} {real or float('nan'):>17.3g}")
    total = time.perf_counter() - t0
    import platform
    import subprocess

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
    meta = {"device": f"the CPU ({platform.processor() or platform.machine()}, {__import__('os').cpu_count()} cores)",
            "date": time.strftime("%Y-%m-%d"), "commit": commit.strip() or "?", "seeds": seeds, "pairs": pairs,
            "evals": evals, "gym_steps": a.gym_steps, "total_seconds": total}
    files.write_json(out / "bench_peers.json", {"meta": meta, "envs": rows})
    draw(rows, out / "peers.png")
    print(f"total {total:.1f} s; wrote {out}/bench_peers.json, {out}/peers.png")
    if a.docs:
        docs = Path(a.docs)
        fig = docs.with_name(docs.stem + ".png")
        draw(rows, fig)
        files.write_text(docs, page(rows, meta, fig.name))
        print(f"wrote {docs}, {fig}")
    return 0


def redraw(out: Path, docs: str | None) -> int:
    """The figure and (with ``docs``) the page from an earlier run's JSON and folders."""
    data = json.loads((out / "bench_peers.json").read_text())
    rows = [r if "refused" in r else {**r, **read_run(Path(r["folder"]))} for r in data["envs"]]
    files.write_json(out / "bench_peers.json", {"meta": data["meta"], "envs": rows})
    draw(rows, out / "peers.png")
    if docs:
        fig = Path(docs).with_name(Path(docs).stem + ".png")
        draw(rows, fig)
        files.write_text(Path(docs), page(rows, data["meta"], fig.name))
        print(f"wrote {docs}, {fig}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
