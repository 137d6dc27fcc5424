"""Figures of the fetch job (Figure 7): end-effector positions by psi cluster, and option roll-outs."""

from __future__ import annotations

import numpy as np

from warp_sro.base.palette import colour
from warp_sro.figures.common import plt, save


def workspace_axes(fig, pos):
    """A 3-d axes of the arm's workspace, in metres."""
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
    ax = workspace_axes(fig, 111)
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
    return save(fig, path, dpi=120)


def fetch_trajectories(goals, option, traj, path, max_worlds: int = 200):
    """Option roll-outs: the end-effector path of (up to ``max_worlds``) worlds, coloured by the
    world's option (option (n,), traj (steps + 1, n, 3)), with the cluster centres as stars."""
    fig = plt.figure(figsize=(6, 5))
    ax = workspace_axes(fig, 111)
    n = traj.shape[1]
    for w in range(min(n, max_worlds)):
        col = colour(option[w]) / 255.0
        ax.plot(traj[:, w, 0], traj[:, w, 1], traj[:, w, 2], color=col, lw=0.7, alpha=0.6)
        ax.scatter(*traj[-1, w], color=col, s=6)
    c = goals.ee_centres
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=colour(np.arange(len(c))) / 255.0, s=150, marker="*", edgecolors="k")
    ax.set_title("Option roll-outs (colour: option; stars: cluster centres)")
    fig.tight_layout()
    return save(fig, path, dpi=120)
