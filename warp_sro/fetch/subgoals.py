"""Sub-goals of Deep Successor Options: k-means on sampled psi vectors (the project's k-means++ kernels)."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import warp as wp

from warp_sro.tabular.kmeans import KMeansConfig, kmeans


@dataclasses.dataclass
class FetchSubgoals:
    """psi_centres (k, d): the sub-goals in psi space; labels (n,): cluster of every sampled state;
    ee (n, 3): the end-effector position of every sampled state; ee_centres (k, 3): mean
    end-effector position per cluster; sizes (k,); inertia; reward_peak_ee (k, 3): for each option,
    the end-effector position of the sampled state where its reward potential peaks (see
    :func:`reward_peaks`)."""

    psi_centres: np.ndarray
    labels: np.ndarray
    ee: np.ndarray
    ee_centres: np.ndarray
    sizes: np.ndarray
    inertia: float
    reward_peak_ee: np.ndarray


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
    peak_ee, _ = reward_peaks(sf.phi(o).float().cpu().numpy(), res.centres[0], ee)
    return FetchSubgoals(res.centres[0], labels, ee, ee_centres, res.sizes[0], float(res.inertia[0]), peak_ee)


def reward_peaks(phi: np.ndarray, psi_centres: np.ndarray, ee: np.ndarray):
    """Where each option's reward leads. The option reward r = psi_g . (phi(s') - phi(s)) sums along
    a trajectory to the gain of the potential U_g(s) = psi_g . phi(s), so an option run long enough
    heads for the states where U_g peaks. Returns, over the sampled states (phi (n, d), ee (n, 3)),
    the end-effector position of the argmax of U_g for every option (k, 3) and the peak values (k,)."""
    potential = np.asarray(phi) @ np.asarray(psi_centres).T  # (n, k): U_g(s)
    return np.asarray(ee)[potential.argmax(0)], potential.max(0)


def assign(psi: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Nearest psi centre (k-means assignment) of every row of psi (n, d)."""
    d = ((np.asarray(psi)[:, None, :] - np.asarray(centres)[None]) ** 2).sum(-1)
    return d.argmin(1)
