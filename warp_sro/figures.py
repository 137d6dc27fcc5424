"""PNG figures in the style of the paper's (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from warp_sro.palette import PALETTE, colour, label_rgb  # noqa: E402


def _map_axes(ax, world, title, fontsize=10):
    ax.set_title(title, fontsize=fontsize)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlim(-0.5, world.shape[1] - 0.5)
    ax.set_ylim(world.shape[0] - 0.5, -0.5)


def sr_of_state(world, sr_row: np.ndarray, state: int, path, title: str | None = None):
    """Figure 2: the SR of one state, psi(s, .), drawn on the grid."""
    fig, ax = plt.subplots(figsize=(4.5, 4.5 * world.shape[0] / world.shape[1] + 0.5))
    grid = np.ma.masked_invalid(world.to_grid(sr_row))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.15")
    im = ax.imshow(grid, cmap=cmap, interpolation="nearest")
    r, c = world.cells[state]
    ax.plot(c, r, marker="*", color="red", markersize=14, markeredgecolor="white")
    _map_axes(ax, world, title or f"SR of state ({r}, {c})")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def subgoal_panels(world, panels, path, suptitle: str | None = None):
    """Figure 4a: sub-goals (stars) over clusters (colours) on the map, one panel per method.

    panels: [(title, labels (nstate,) or None, subgoal states (k,))]."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.2 * world.shape[0] / world.shape[1] + 0.6))
    axes = np.atleast_1d(axes)
    for ax, (title, labels, subgoals) in zip(axes, panels):
        lab = np.full(world.nstate, -1) if labels is None else np.asarray(labels)
        ax.imshow(label_rgb(world, lab), interpolation="nearest")
        for i, s in enumerate(np.asarray(subgoals)):
            r, c = world.cells[s]
            colour = PALETTE[i % len(PALETTE)] / 255 if labels is not None else (1, 0.1, 0.1)
            ax.plot(c, r, marker="*", color=colour, markersize=16, markeredgecolor="black", markeredgewidth=1.2)
        _map_axes(ax, world, title)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def curve(x, ys: dict, path, xlabel: str, ylabel: str, title: str = "", logy: bool = False, bands: dict | None = None):
    """Line plot of named series (with optional shaded bands (lo, hi) per name)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (name, y) in enumerate(ys.items()):
        col = PALETTE[i % len(PALETTE)] / 255
        ax.plot(x if not isinstance(x, dict) else x[name], y, label=name, color=col)
        if bands and name in bands:
            lo, hi = bands[name]
            ax.fill_between(x if not isinstance(x, dict) else x[name], lo, hi, color=col, alpha=0.2)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def curve_panels(panels: dict, path, xlabel: str = "training steps", ylabel: str = "return"):
    """Figure 4c: one panel per grid, a line per method (mean over seeds) with a +-1 s.e. band.

    panels: {title: {label: (steps (n,), per-seed values (seeds, n))}}."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 3.8), squeeze=False)
    for ax, (title, lines) in zip(axes[0], panels.items()):
        for i, (label, (x, y)) in enumerate(lines.items()):
            y = np.atleast_2d(np.asarray(y, dtype=np.float64))
            mean = y.mean(axis=0)
            se = y.std(axis=0, ddof=1) / np.sqrt(len(y)) if len(y) > 1 else np.zeros_like(mean)
            col = PALETTE[i % len(PALETTE)] / 255
            ax.plot(x, mean, label=label, color=col)
            ax.fill_between(x, mean - se, mean + se, color=col, alpha=0.2)
        ax.set_title(title)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(ylabel)
    axes[0, -1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def visitation(world, visits: np.ndarray, subgoals, titles, path):
    """Figure 4b: state visitation (log scale) of exploration under each options : actions ratio,
    with the sub-goals as stars."""
    n = len(titles)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.2 * world.shape[0] / world.shape[1] + 0.6))
    axes = np.atleast_1d(axes)
    cmap = plt.get_cmap("magma").with_extremes(bad="0.15")
    for ax, v, title in zip(axes, visits, titles):
        share = v / max(v.sum(), 1)
        im = ax.imshow(np.ma.masked_invalid(world.to_grid(np.log10(share + 1e-6))), cmap=cmap, interpolation="nearest")
        for s in np.asarray(subgoals):
            r, c = world.cells[s]
            ax.plot(c, r, marker="*", color="cyan", markersize=12, markeredgecolor="black")
        _map_axes(ax, world, title)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="log10 share of visits")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------- Incremental Successor Options


def _heat_axes(ax, world, values, title, vmax=None):
    """Per-state values (an SR L1 norm) as a viridis map from 0, walls dark grey."""
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.15")
    im = ax.imshow(np.ma.masked_invalid(world.to_grid(values)), cmap=cmap, interpolation="nearest", vmin=0, vmax=vmax)
    _map_axes(ax, world, title, fontsize=9)
    return im


def _mark(ax, world, start, goal=None):
    """The start state (white square) and the goal (red diamond)."""
    r, c = world.cells[start]
    ax.plot(c, r, marker="s", color="white", markersize=7, markeredgecolor="black", linestyle="none")
    if goal is not None:
        r, c = world.cells[goal]
        ax.plot(c, r, marker="D", color="red", markersize=6, markeredgecolor="white", linestyle="none")


def _stars(ax, world, states, colour=(1.0, 0.15, 0.15)):
    for s in np.asarray(states):
        r, c = world.cells[s]
        ax.plot(c, r, marker="*", color=colour, markersize=14, markeredgecolor="black", markeredgewidth=1.0)


def l1_norms(world, l1, reached, candidates, subgoals, path, start: int):
    """Figure 5: |psi(s)|_1 of every state after UpdateSR of the first four iterations of one seed,
    with the candidate states (dots) and the sub-goals found from them (stars).

    Per iteration: l1 (nstate,), reached (states above the threshold), candidates (nstate,) bool,
    subgoals (the sub-goal states; may be empty). Iterations past the fourth are not drawn."""
    n = min(4, len(l1))
    vmax = max(float(np.nanmax(l1[i])) for i in range(n)) or 1.0
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n + 0.8, 3.6 * world.shape[0] / world.shape[1] + 0.7),
                             squeeze=False)
    im = None
    for i, ax in enumerate(axes[0]):
        im = _heat_axes(ax, world, l1[i], f"iteration {i + 1}: {int(reached[i])} reached", vmax=vmax)
        cand = np.flatnonzero(candidates[i])
        ax.plot(world.cells[cand, 1], world.cells[cand, 0], ".", color="white", markersize=3, linestyle="none")
        _stars(ax, world, subgoals[i])
        _mark(ax, world, start)
    fig.colorbar(im, ax=list(axes[0]), fraction=0.02, pad=0.01, label=r"$\|\psi(s)\|_1$")
    fig.suptitle(f"{world.name}: SR L1 norm per iteration (dots: candidates, stars: sub-goals, square: start)",
                 fontsize=10)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return Path(path)


def final_subgoals(world, panels, path, start: int, goal: int, total_steps: int):
    """Figure 6: the final sub-goals of plain and of incremental SR-options at the same step budget,
    over the L1 norm of each method's final SR (one seed).

    panels: [(title, l1 (nstate,), sub-goal states)], drawn side by side on one colour scale."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.3 * len(panels), 3.9 * world.shape[0] / world.shape[1] + 0.8),
                             squeeze=False)
    im = None
    vmax = max(float(np.max(l1)) for _, l1, _ in panels) or 1.0
    for ax, (title, l1, subgoals) in zip(axes[0], panels):
        im = _heat_axes(ax, world, l1, title, vmax=vmax)
        _stars(ax, world, subgoals)
        _mark(ax, world, start, goal)
    fig.colorbar(im, ax=list(axes[0]), fraction=0.03, pad=0.02, label=r"$\|\psi(s)\|_1$")
    fig.suptitle(f"{world.name}: final sub-goals at about {total_steps:,} env steps each", fontsize=10)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return Path(path)


# ---- Fetch-Reach (warp-sro fetch: Figure 7) -------------------------------------------------------


def _workspace_axes(fig, pos):
    ax = fig.add_subplot(pos, projection="3d")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    return ax


def fetch_clusters(goals, path):
    """Figure 7: the sampled end-effector positions coloured by their psi cluster, each cluster's
    mean position (stars) and where each option's reward potential psi_g . phi peaks (crosses).
    ``goals``: a ``warp_sro.fetch.subgoals.FetchSubgoals``."""
    fig = plt.figure(figsize=(6, 5))
    ax = _workspace_axes(fig, 111)
    cols = colour(goals.labels) / 255.0
    ax.scatter(goals.ee[:, 0], goals.ee[:, 1], goals.ee[:, 2], c=cols, s=3, alpha=0.6)
    c = goals.ee_centres
    kc = colour(np.arange(len(c))) / 255.0
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=kc, s=120, marker="*", edgecolors="k", label="cluster centre")
    p = goals.reward_peak_ee
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=kc, s=70, marker="X", edgecolors="k", label="peak of psi_g . phi")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title("End-effector positions coloured by psi cluster (Figure 7)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def fetch_trajectories(goals, option, traj, path, max_worlds: int = 200):
    """Option roll-outs: the end-effector path of (up to ``max_worlds``) worlds, coloured by the
    world's option (option (n,), traj (steps + 1, n, 3)), with the cluster centres as stars."""
    fig = plt.figure(figsize=(6, 5))
    ax = _workspace_axes(fig, 111)
    n = traj.shape[1]
    for w in range(min(n, max_worlds)):
        col = colour(option[w]) / 255.0
        ax.plot(traj[:, w, 0], traj[:, w, 1], traj[:, w, 2], color=col, lw=0.7, alpha=0.6)
        ax.scatter(*traj[-1, w], color=col, s=6)
    c = goals.ee_centres
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=colour(np.arange(len(c))) / 255.0, s=150, marker="*", edgecolors="k")
    ax.set_title("Option roll-outs (colour: option; stars: cluster centres)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


# ---- comparisons of runs (warp-sro compare) -------------------------------------------------------


def _legend_below(fig, handles, labels):
    """One legend for the whole figure, under the panels, in as many columns as its width holds;
    returns the height it takes (figure fraction)."""
    longest = max(len(str(lab)) for lab in labels)
    ncol = max(1, min(len(labels), int(fig.get_size_inches()[0] / (0.4 + 0.065 * longest))))
    nrow = -(-len(labels) // ncol)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    return (0.15 + 0.2 * nrow) / fig.get_size_inches()[1]


def _suptitle(fig, text: str):
    import textwrap

    if text:
        fig.suptitle(textwrap.fill(text, int(fig.get_size_inches()[0] * 13)), fontsize=10)


def curve_grid(rows: dict, path, xlabel: str = "training steps", ylabel: str = "return", suptitle: str = ""):
    """Curves in a grid of panels: a row per entry of ``rows``, a panel per entry of each row, a line
    per label (mean over the stacked seeds, +-1 s.e. band, as ``curve_panels``). A label keeps its
    colour in every panel; one legend under the panels; panels of a row share the y axis.

    rows: {row title: {panel title: {label: (steps (n,), per-seed values (seeds, n))}}}, or a list of
    (row title, panels) pairs (row titles may repeat)."""
    rows = list(rows.items()) if isinstance(rows, dict) else list(rows)
    nrow = len(rows)
    ncol = max(len(p) for _, p in rows)
    order = list(dict.fromkeys(lab for _, panels in rows for lines in panels.values() for lab in lines))
    fig, axes = plt.subplots(nrow, ncol, figsize=(max(3.7 * ncol + 0.6, 6.0), 3.0 * nrow + 1.0), squeeze=False,
                             sharey="row")
    handles = {}
    for r, (row, panels) in enumerate(rows):
        for c in range(ncol):
            ax = axes[r, c]
            if c >= len(panels):
                ax.set_visible(False)
                continue
            title, lines = list(panels.items())[c]
            for label, (x, y) in lines.items():
                y = np.atleast_2d(np.asarray(y, dtype=np.float64))
                mean = y.mean(axis=0)
                se = y.std(axis=0, ddof=1) / np.sqrt(len(y)) if len(y) > 1 else np.zeros_like(mean)
                j = order.index(label)
                col = PALETTE[j % len(PALETTE)] / 255
                (h,) = ax.plot(x, mean, color=col, lw=1.6, ls=("-", "--", "-.", ":")[j % 4])  # equal lines stay seen
                ax.fill_between(x, mean - se, mean + se, color=col, alpha=0.2, lw=0)
                handles.setdefault(label, h)
            ax.set_title(title, fontsize=10)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=8)
            if r == nrow - 1 or c >= len(rows[r + 1][1]):
                ax.set_xlabel(xlabel, fontsize=9)
            if c == 0:
                ax.set_ylabel(f"{row}\n{ylabel}" if row else ylabel, fontsize=9)
            ax.yaxis.set_tick_params(labelleft=True)
    bottom = _legend_below(fig, [handles[lab] for lab in order], order)
    _suptitle(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def metric_points(panels: dict, path, suptitle: str = ""):
    """Numbers with error bars: a panel per metric, the groups along x, a marker per item (method),
    offset side by side; a NaN error bar (one value only) draws the marker alone.

    panels: {metric title: {item: (group labels [g], means [g], errors [g])}}."""
    n = len(panels)
    order = list(dict.fromkeys(item for lines in panels.values() for item in lines))
    groups = list(dict.fromkeys(g for lines in panels.values() for gl, _, _ in lines.values() for g in gl))
    ncol = 2 if n == 4 else min(n, 3)
    nrow = -(-n // ncol)
    width = max(3.6, 0.9 * len(groups) + 1.2)
    fig, axes = plt.subplots(nrow, ncol, figsize=(width * ncol + 0.4, 3.2 * nrow + 0.9), squeeze=False)
    handles = {}
    for i, ax in enumerate(axes.flat):
        if i >= n:
            ax.set_visible(False)
            continue
        title, lines = list(panels.items())[i]
        for item, (gl, mean, err) in lines.items():
            j = order.index(item)
            off = (j - (len(order) - 1) / 2) * min(0.6 / max(len(order), 1), 0.15)
            xs = np.array([groups.index(g) for g in gl]) + off
            col = PALETTE[j % len(PALETTE)] / 255
            err = np.nan_to_num(np.asarray(err, dtype=np.float64), nan=0.0)
            h = ax.errorbar(xs, mean, yerr=err, fmt="o", color=col, capsize=3, ms=5)
            handles.setdefault(item, h)
        ax.set_xticks(range(len(groups)), groups, fontsize=8, rotation=20 if len(groups) > 3 else 0)
        ax.set_xlim(-0.6, len(groups) - 0.4)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, axis="y")
        ax.tick_params(axis="y", labelsize=8)
    bottom = _legend_below(fig, [handles[k] for k in order], order) if len(order) > 1 or order[0] else 0.0
    _suptitle(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


# ---- verdicts over a study's sweeps (warp-sro study) ---------------------------------------------
# Appended as one section; uses only matplotlib, plt, np, Path, PALETTE, _legend_below and _suptitle
# from above in this module.

VERDICT_COLOURS = {"holds": "#1f9e4a", "fails": "#d62728", "tie": "#8c8c8c", "n/a": "#cfcfcf"}
_PART_MARKERS = ("o", "s", "^", "D", "v", "P")


def _wrap_label(text: str, width: int = 30) -> str:
    """A variant's label over lines at its ", " joints (each line at most ~width characters)."""
    lines, cur = [], ""
    for piece in str(text).split(", "):
        cand = f"{cur}, {piece}" if cur else piece
        if cur and len(cand) > width:
            lines.append(cur + ",")
            cur = piece
        else:
            cur = cand
    lines.append(cur)
    return "\n".join(lines)


def _verdict_handles(used):
    from matplotlib.lines import Line2D

    return [Line2D([], [], color=VERDICT_COLOURS[v], marker="o", ls="-", lw=1.5, ms=6, label=v,
                   mfc="white" if v == "tie" else VERDICT_COLOURS[v]) for v in VERDICT_COLOURS if v in used]


def study_forest(panels: dict, path, suptitle: str = "", xlabel: str = "paired difference (± 2 s.e.)"):
    """A forest plot: a panel per entry of ``panels`` (a grid), a row per variant (the same rows in
    every panel, top to bottom), a point per part of the claim (marker by part) with its ± 2 s.e.
    bar, coloured by its verdict; a zero line; an optional note beside a point (the rival).

    panels: {panel title: [(row label, [{"name", "mean", "se", "verdict", "note"?}])]}; a point whose
    mean is None (not measured) is left out."""
    titles = list(panels)
    rows = [lab for lab, _ in panels[titles[0]]] if titles else []
    nparts = max((len(pts) for p in panels.values() for _, pts in p) if panels else [1], default=1)
    part_names = next((
        [pt["name"] for pt in pts] for p in panels.values() for _, pts in p if len(pts) == nparts), [])
    ncol = len(titles)
    labels = [_wrap_label(r) for r in rows]
    label_lines = max((lab.count("\n") + 1 for lab in labels), default=1)
    row_h = max(0.26 * nparts + 0.12, 0.16 * label_lines + 0.1)
    height = row_h * len(rows) + 1.6 + (0.25 if nparts > 1 else 0)
    fig, axes = plt.subplots(1, ncol, figsize=(3.2 * ncol + 2.2, max(height, 2.8)), squeeze=False, sharey=True)
    used = set()
    span = 0.7
    for c, title in enumerate(titles):
        ax = axes[0, c]
        for r, (_, pts) in enumerate(panels[title]):
            y0 = len(rows) - 1 - r
            for j, pt in enumerate(pts):
                if pt.get("mean") is None:
                    continue
                y = y0 + (span / 2 - span * (j + 0.5) / len(pts)) if len(pts) > 1 else y0
                col = VERDICT_COLOURS.get(pt["verdict"], "k")
                used.add(pt["verdict"])
                ax.errorbar(pt["mean"], y, xerr=2 * pt["se"], fmt=_PART_MARKERS[j % len(_PART_MARKERS)], color=col,
                            ecolor=col, capsize=2.5, ms=5, lw=1.4, mfc=col if pt["verdict"] != "tie" else "white")
                if pt.get("note"):
                    ax.annotate(pt["note"], (pt["mean"], y), xytext=(0, 4.5), textcoords="offset points",
                                ha="center", va="bottom", fontsize=6.5, color="0.25")
        ax.axvline(0.0, color="k", lw=0.9, ls="--", zorder=0)
        for r in range(len(rows) - 1):
            ax.axhline(r + 0.5, color="0.85", lw=0.6, zorder=0)
        ax.set_ylim(-0.6, len(rows) - 0.4)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, axis="x")
        ax.tick_params(axis="x", labelsize=8)
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(nbins=5))
        ax.set_xlabel(xlabel, fontsize=8)
        lo, hi = ax.get_xlim()
        m = max(abs(lo), abs(hi))
        ax.set_xlim(min(lo, -0.05 * m), max(hi, 0.05 * m))  # the zero line is always in view
    axes[0, 0].set_yticks(range(len(rows)), labels[::-1], fontsize=8)
    handles = _verdict_handles(used)
    if nparts > 1:
        from matplotlib.lines import Line2D

        handles += [Line2D([], [], color="0.3", marker=_PART_MARKERS[j % len(_PART_MARKERS)], ls="", ms=6,
                           label=str(n)) for j, n in enumerate(part_names)]
    bottom = _legend_below(fig, handles, [h.get_label() for h in handles]) if handles else 0.0
    _suptitle(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def study_verdict_matrix(rows: list, cols: list, cells: dict, path, suptitle: str = ""):
    """Verdicts at a glance: a cell per (row, column), coloured by verdict, with its word.

    rows: row labels (variants); cols: column labels (claim/grid); cells: {(row, col): verdict}."""
    labels = [_wrap_label(r, 36) for r in rows]
    lines = max((lab.count("\n") + 1 for lab in labels), default=1)
    fig, ax = plt.subplots(figsize=(0.75 * len(cols) + 3.2, (0.18 * lines + 0.22) * len(rows) + 1.6))
    from matplotlib.colors import to_rgb

    img = np.ones((len(rows), len(cols), 3))
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            v = cells.get((r, c))
            if v is not None:
                img[i, j] = to_rgb(VERDICT_COLOURS.get(v, "#ffffff"))
                ax.text(j, i, v, ha="center", va="center", fontsize=7, color="white" if v in ("holds", "fails")
                        else "black")
    ax.imshow(img, aspect="auto", interpolation="nearest")
    ax.set_xticks(range(len(cols)), cols, fontsize=7, rotation=45, ha="right")
    ax.set_yticks(range(len(rows)), labels, fontsize=7.5)
    ax.set_xticks(np.arange(len(cols) + 1) - 0.5, minor=True)
    ax.set_yticks(np.arange(len(rows) + 1) - 0.5, minor=True)
    ax.grid(which="minor", color="white", lw=1.5)
    ax.tick_params(which="minor", length=0)
    for j in range(1, len(cols)):  # a dark line where the column's group (the text before a space) changes
        if str(cols[j]).split(" ")[0] != str(cols[j - 1]).split(" ")[0]:
            ax.axvline(j - 0.5, color="k", lw=2.0)
    _suptitle(fig, suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def study_heatmaps(panels: dict, path, suptitle: str = ""):
    """Differences on a grid of settings: a panel per entry (e.g. an env and a metric), rows x
    columns of settings (e.g. horizon x episodes), each cell coloured by its verdict and showing
    the mean ± s.e.

    panels: {title: {"rows": [..], "cols": [..], "row_name", "col_name", "cells": {(row, col):
    (mean, se, verdict)}}}."""
    n = len(panels)
    ncol = min(n, 2)
    nrow = -(-n // ncol)
    first = next(iter(panels.values()))
    w = max(len(first["cols"]) * 1.25 + 1.6, 3.4)
    h = max(len(first["rows"]) * 0.62 + 1.3, 2.4)
    fig, axes = plt.subplots(nrow, ncol, figsize=(w * ncol, h * nrow + 0.5), squeeze=False)
    from matplotlib.colors import to_rgb

    for i, ax in enumerate(axes.flat):
        if i >= n:
            ax.set_visible(False)
            continue
        title, p = list(panels.items())[i]
        img = np.ones((len(p["rows"]), len(p["cols"]), 3))
        for a, r in enumerate(p["rows"]):
            for b, c in enumerate(p["cols"]):
                cell = p["cells"].get((r, c))
                if cell is None:
                    ax.text(b, a, "—", ha="center", va="center", fontsize=8)
                    continue
                mean, se, v = cell
                img[a, b] = 0.45 * np.array(to_rgb(VERDICT_COLOURS.get(v, "#ffffff"))) + 0.55
                digits = _digits(se)
                ax.text(b, a, f"{mean:+.{digits}f}\n± {se:.{digits}f}\n{v}", ha="center", va="center", fontsize=7.5)
        ax.imshow(img, aspect="auto", interpolation="nearest")
        ax.set_xticks(range(len(p["cols"])), [str(c) for c in p["cols"]], fontsize=8)
        ax.set_yticks(range(len(p["rows"])), [str(r) for r in p["rows"]], fontsize=8)
        ax.set_xlabel(p.get("col_name", ""), fontsize=8)
        ax.set_ylabel(p.get("row_name", ""), fontsize=8)
        ax.set_title(title, fontsize=9)
    handles = _verdict_handles({v for p in panels.values() for (_, _, v) in p["cells"].values()})
    bottom = _legend_below(fig, handles, [hd.get_label() for hd in handles]) if handles else 0.0
    _suptitle(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _digits(se: float) -> int:
    """Decimals that show a standard error to about two significant digits."""
    import math

    if not se or not math.isfinite(se):
        return 3
    return int(min(max(1 - math.floor(math.log10(abs(se))), 0), 6))


def study_seeds(panels: list, path, suptitle: str = ""):
    """Numbers per seed: panels of kind "hist" (a count's distribution over seeds: bars over
    0..top) and "dots" (a value per seed, coloured by group, with a reference line).

    panels: [{"kind": "hist", "title", "values": [...], "top": k}] or [{"kind": "dots", "title",
    "seeds": [labels], "values": [...], "groups": [group per seed], "ref": value or None, "top": k or
    None (a count: the y axis 0..k)}]."""
    n = len(panels)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    seeds = max((len(p.get("seeds", [])) for p in panels), default=1)
    w = max(3.4, 0.45 * seeds + 1.6)
    fig, axes = plt.subplots(nrow, ncol, figsize=(w * ncol, 2.9 * nrow + 0.8), squeeze=False)
    groups = list(dict.fromkeys(g for p in panels for g in p.get("groups", [])))
    colours = {"good": VERDICT_COLOURS["holds"], "bad": VERDICT_COLOURS["fails"]}
    handles = {}
    for i, ax in enumerate(axes.flat):
        if i >= n:
            ax.set_visible(False)
            continue
        p = panels[i]
        if p["kind"] == "hist":
            top = int(p["top"])
            vals = [int(v) for v in p["values"]]
            counts = [vals.count(v) for v in range(top + 1)]
            ax.bar(range(top + 1), counts, color=[colours["good"] if v == top else colours["bad"]
                                                  for v in range(top + 1)], width=0.7)
            ax.set_xticks(range(top + 1))
            ax.set_xlabel("of k = %d" % top, fontsize=8)
            ax.set_ylabel("seeds", fontsize=8)
            ax.yaxis.get_major_locator().set_params(integer=True)
        else:
            xs = np.arange(len(p["values"]))
            for x, v, g in zip(xs, p["values"], p.get("groups", ["good"] * len(xs))):
                if v is None:  # not in this seed's summary
                    continue
                col = colours.get(g, PALETTE[groups.index(g) % len(PALETTE)] / 255 if g in groups else "k")
                h = ax.plot(x, v, "o", color=col, ms=7)[0]
                handles.setdefault(g, h)
            if p.get("ref") is not None:
                ax.axhline(p["ref"], color="k", lw=0.8, ls="--")
            if p.get("top") is not None:  # a count of options: 0..top, whole numbers
                ax.set_ylim(-0.3, p["top"] + 0.3)
                ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
            ax.set_xticks(xs, [str(s) for s in p["seeds"]], fontsize=8, rotation=30 if len(xs) > 6 else 0)
            ax.set_xlim(-0.6, len(xs) - 0.4)
            ax.set_xlabel("seed", fontsize=8)
        ax.set_title(p["title"], fontsize=9)
        ax.grid(alpha=0.3, axis="y")
        ax.tick_params(axis="y", labelsize=8)
    order = [g for g in ("good", "bad") if g in handles] + [g for g in handles if g not in ("good", "bad")]
    names = {"good": "all k options in own cluster", "bad": "fewer"}
    bottom = _legend_below(fig, [handles[g] for g in order], [names.get(g, g) for g in order]) if order else 0.0
    _suptitle(fig, suptitle)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
