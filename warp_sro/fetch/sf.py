"""Successor features (paper Section 3.3): phi(s) and psi(s) with psi(s_t) <- phi(s_t) + gamma psi(s_{t+1}).

Collapse guard: phi is an autoencoder code. It is trained only by reconstructing the (normalised)
observation from phi(s); the TD loss trains the psi head alone (phi detached, and the TD target
comes from a target copy of psi). phi = 0 would make the TD loss zero, but it cannot satisfy the
reconstruction loss, and the TD loss never pulls phi towards it.
"""

from __future__ import annotations

import copy
import dataclasses
import time

import torch
from torch import nn

from warp_sro._launch import Progress


@dataclasses.dataclass
class SFConfig:
    feature_dim: int = 10  # size of phi and psi (the authors: 10)
    hidden: int = 64  # hidden width of phi, psi and the decoder
    gamma: float = 0.99
    lr: float = 1e-3
    batch_size: int = 256
    updates: int = 3000  # gradient steps
    target_update: int = 250  # copy psi into the target network every this many updates
    recon_weight: float = 1.0

    def validate(self):
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"gamma = {self.gamma} must be in [0, 1)")
        if min(self.feature_dim, self.hidden, self.batch_size, self.target_update) < 1 or self.updates < 0:
            raise ValueError("SF sizes, batch size and target update period must be >= 1")


class SuccessorFeatures(nn.Module):
    """phi: obs (10) -> hidden -> feature_dim (tanh); psi: phi -> hidden -> feature_dim; decoder:
    phi -> hidden -> obs. Observations are normalised by fixed statistics stored as buffers."""

    def __init__(self, obs_dim: int = 10, feature_dim: int = 10, hidden: int = 64):
        super().__init__()
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        self.phi_net = nn.Sequential(nn.Linear(obs_dim, hidden), nn.Tanh(), nn.Linear(hidden, feature_dim), nn.Tanh())
        self.psi_net = nn.Sequential(nn.Linear(feature_dim, hidden), nn.Tanh(), nn.Linear(hidden, feature_dim))
        self.decoder = nn.Sequential(nn.Linear(feature_dim, hidden), nn.Tanh(), nn.Linear(hidden, obs_dim))

    def normalise(self, obs):
        return (obs - self.obs_mean) / self.obs_std

    def set_normaliser(self, obs, min_std: float = 1e-3):
        self.obs_mean.copy_(obs.mean(0))
        self.obs_std.copy_(obs.std(0).clamp_min(min_std))

    def phi(self, obs):
        return self.phi_net(self.normalise(obs))

    def psi(self, obs):
        return self.psi_net(self.phi(obs).detach())

    def forward(self, obs):
        return self.phi(obs), self.psi(obs)


def td_target(sf_target: SuccessorFeatures, phi_t, next_obs, gamma: float):
    """y = phi(s_t) + gamma * psi_target(s_{t+1}); Fetch-Reach never terminates (truncation bootstraps)."""
    with torch.no_grad():
        return phi_t.detach() + gamma * sf_target.psi(next_obs)


def sf_losses(sf: SuccessorFeatures, sf_target: SuccessorFeatures, obs, next_obs, gamma: float):
    """(TD loss, reconstruction loss) on a batch of transitions."""
    phi = sf.phi(obs)
    psi = sf.psi_net(phi.detach())
    td = ((psi - td_target(sf_target, phi, next_obs, gamma)) ** 2).sum(-1).mean()
    recon = ((sf.decoder(phi) - sf.normalise(obs)) ** 2).sum(-1).mean()
    return td, recon


@torch.no_grad()
def collect_random(env, steps: int, seed: int = 0, progress: bool = False):
    """Random-policy transitions from the batched env: {"obs", "next_obs", "qpos", "qvel",
    "welded"} with (steps * nworld) rows each on the env's torch device (next_obs is the true next
    observation, also at truncation), and the wall time of the env steps."""
    n = env.nworld
    dev = env.action.device
    g = torch.Generator(device=dev).manual_seed(int(seed))
    env.reset(seed=seed)
    rows = {k: [] for k in ("obs", "next_obs", "qpos", "qvel", "welded")}
    bar = Progress(steps, "random transitions", enabled=progress)
    sim = 0.0
    for t in range(steps):
        snap = env.snapshot()
        a = torch.rand((n, 4), generator=g, device=dev) * 2.0 - 1.0
        t0 = time.perf_counter()
        _, _, _, _, info = env.step(a)
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        sim += time.perf_counter() - t0
        rows["obs"].append(snap["observation"])
        rows["next_obs"].append(info["final_obs"]["observation"].clone())
        rows["qpos"].append(snap["qpos"])
        rows["qvel"].append(snap["qvel"])
        rows["welded"].append(snap["welded"])
        bar.update(t + 1)
    bar.close()
    return {k: torch.cat(v) for k, v in rows.items()}, sim


def train_sf(data: dict, config: SFConfig | None = None, seed: int = 0, on_update=None, progress: bool = False):
    """TD-train successor features on transitions {"obs", "next_obs"}. Returns (sf, history) with
    history = {"td": [...], "recon": [...]} per update; on_update(i, td, recon) is called every 50."""
    config = config or SFConfig()
    config.validate()
    obs, nxt = data["obs"], data["next_obs"]
    dev = obs.device
    torch.manual_seed(seed)
    sf = SuccessorFeatures(obs.shape[1], config.feature_dim, config.hidden).to(dev)
    sf.set_normaliser(obs)
    target = copy.deepcopy(sf).requires_grad_(False)
    opt = torch.optim.Adam(sf.parameters(), lr=config.lr)
    g = torch.Generator(device=dev).manual_seed(int(seed))
    hist = {"td": [], "recon": []}
    bar = Progress(config.updates, "successor features", enabled=progress)
    for i in range(config.updates):
        idx = torch.randint(0, obs.shape[0], (config.batch_size,), generator=g, device=dev)
        td, recon = sf_losses(sf, target, obs[idx], nxt[idx], config.gamma)
        loss = td + config.recon_weight * recon
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if (i + 1) % config.target_update == 0:
            target.load_state_dict(sf.state_dict())
        if i % 50 == 0 or i == config.updates - 1:
            td_v, rc_v = float(td.detach()), float(recon.detach())
            hist["td"].append((i, td_v))
            hist["recon"].append((i, rc_v))
            if on_update is not None:
                on_update(i, td_v, rc_v)
        bar.update(i + 1)
    bar.close()
    return sf.eval(), hist
