"""Sub-goals of Deep Successor Options: k-means on sampled psi vectors (the project's k-means++ kernels)."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import warp as wp

from warp_sro.kmeans import KMeansConfig, kmeans


@dataclasses.dataclass
class FetchSubgoals:
    """psi_centres (k, d): the sub-goals in psi space; labels (n,): cluster of every sampled state;
    ee (n, 3): the end-effector position of every sampled state; ee_centres (k, 3): mean
    end-effector position per cluster; sizes (k,); inertia."""

    psi_centres: np.ndarray
    labels: np.ndarray
    ee: np.ndarray
    ee_centres: np.ndarray
    sizes: np.ndarray
    inertia: float


@torch.no_grad()
def find_subgoals(sf, obs: torch.Tensor, k: int = 5, samples: int = 4096, seed: int = 0,
                  config: KMeansConfig | None = None) -> FetchSubgoals:
    """Sample ``samples`` states of ``obs`` (n, 10), compute psi, cluster into k sub-goals."""
    g = torch.Generator(device=obs.device).manual_seed(int(seed))
    n = min(int(samples), obs.shape[0])
    idx = torch.randperm(obs.shape[0], generator=g, device=obs.device)[:n]
    o = obs[idx]
    psi = sf.psi(o).float().contiguous()
    dev = "cpu" if psi.device.type == "cpu" else f"cuda:{psi.device.index or 0}"
    x = wp.from_torch(psi).reshape((1, n, psi.shape[1])) if psi.device.type == "cuda" else psi.cpu().numpy()[None]
    res = kmeans(x, k, config, seed, dev)
    labels = res.labels[0]
    ee = o[:, :3].cpu().numpy().astype(np.float64)
    ee_centres = np.stack([ee[labels == c].mean(0) if (labels == c).any() else np.full(3, np.nan) for c in range(k)])
    return FetchSubgoals(res.centres[0], labels, ee, ee_centres, res.sizes[0], float(res.inertia[0]))


def assign(psi: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Nearest psi centre (k-means assignment) of every row of psi (n, d)."""
    d = ((np.asarray(psi)[:, None, :] - np.asarray(centres)[None]) ** 2).sum(-1)
    return d.argmin(1)
