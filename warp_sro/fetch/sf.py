"""Successor features (paper Section 3.3): phi(s) and psi(s) with psi(s_t) <- phi(s_t) + gamma psi(s_{t+1}).

Collapse guard: phi is an autoencoder code. It is trained only by reconstructing the (normalised)
observation from phi(s); the TD loss trains the psi head alone (phi detached, and the TD target
comes from a target copy of psi). phi = 0 would make the TD loss zero, but it cannot satisfy the
reconstruction loss, and the TD loss never pulls phi towards it.

What phi reads (``phi_inputs``): by default only the gripper position (observation[:3]). The
observation's velocity terms (gripper velocity * dt, finger velocities) are, under the random
policy, the last action's noise, and the finger positions are held at 0. Fed to phi, they let a
policy collect the option reward psi_g . (phi(s') - phi(s)) by choosing its velocity (moving in
the direction whose features psi_g weights most) rather than by going to g's region. Measured: with
all 10 inputs (the authors' choice, ``"all"``) and PPO at 4 epochs, lr 3e-4, the CPU default run
ended 2 of 5 options mostly in their own cluster, 0.13-0.25 m beyond their centres towards the
workspace edge; with the position only and PPO at 8 epochs, lr 1e-3 it ends 5 of 5, every roll-out
in its own cluster, 0.02-0.04 m from the centres (seed 0; docs/fetch.md). On a kinematic stand-in of
the arm (position += 0.05 a, same SF reward and PPO) the inputs are what matters: with the new PPO
settings, all 10 inputs end the options 0.30-0.46 m from their centres, the position 0.02-0.06 m.

What phi is (``phi_kind``):

- ``"tanh"`` (default): the autoencoder code above (tanh).
- ``"soft"``: a soft state aggregation, phi(s) = softmax(logits(s)), non-negative and summing to
  one, trained by the reconstruction loss plus an aggregation loss: the mean per-state entropy of
  phi (low: each state sits mostly in one cell) minus the entropy of the batch-mean phi (high: all
  cells used). psi(s)[j] is then the discounted occupancy of cell j, the tabular SR with cells for
  states, and psi_g . phi(s) peaks on g's cell as the tabular psi_g[s] peaks at g. Tried as the
  fix for the overshoot above; measured on a kinematic stand-in of the arm (position += 0.05 a,
  the same SF reward and PPO): it too ends 5 of 5 options in their own cluster once phi reads the
  position only, but 0.12-0.25 m from their centres (psi_g . phi is flat inside a cell, so a policy
  stops anywhere in it), against 0.02-0.06 m for tanh. Kept for comparison.
"""

from __future__ import annotations

import copy
import dataclasses
import time
import typing

import torch
from torch import nn

from warp_sro.base.config import check_choice, check_float, check_int
from warp_sro.base.loops import Progress

INPUTS = {"position": 3, "all": None}  # how many leading observation entries phi reads (None: all)


@dataclasses.dataclass
class SFConfig:
    """Successor-feature network and its TD training (see the module's docstring)."""

    feature_dim: int = 10  # size of phi and psi (the authors: 10)
    hidden: int = 64  # hidden width of phi, psi and the decoder
    gamma: float = 0.99  # discount of the successor features
    lr: float = 1e-3  # Adam learning rate
    batch_size: int = 256  # transitions per gradient step
    updates: int = 3000  # gradient steps
    target_update: int = 250  # copy psi into the target network every this many updates
    recon_weight: float = 1.0  # weight of the reconstruction loss (what trains phi)
    phi_kind: typing.Literal["tanh", "soft"] = "tanh"  # "tanh": autoencoder code; "soft": softmax state aggregation
    aggregation_weight: float = 0.5  # weight of the aggregation loss (soft phi only)
    phi_inputs: typing.Literal["position", "all"] = "position"  # "position": observation[:3] (the gripper); "all": the 10-d observation

    def validate(self, where: str = "sf"):
        """Every field in its allowed range (a ConfigError naming ``where.field``, the value and the range)."""
        check_int(f"{where}.feature_dim", self.feature_dim, 1, 4096)
        check_int(f"{where}.hidden", self.hidden, 1, 65536)
        check_float(f"{where}.gamma", self.gamma, 0.0, 1.0, hi_open=True, hint=" (gamma = 1 has no finite psi)")
        check_float(f"{where}.lr", self.lr, 0.0, lo_open=True)
        check_int(f"{where}.batch_size", self.batch_size, 1, 2**24)
        check_int(f"{where}.updates", self.updates, 1, 2**40, hint=" (SF gradient steps)")
        check_int(f"{where}.target_update", self.target_update, 1, 2**40,
                  hint=" (updates between target-network copies)")
        check_float(f"{where}.recon_weight", self.recon_weight, 0.0, lo_open=True,
                    hint=" (the reconstruction loss is what trains phi)")
        check_choice(f"{where}.phi_kind", self.phi_kind, ("tanh", "soft"))
        check_float(f"{where}.aggregation_weight", self.aggregation_weight, 0.0)
        check_choice(f"{where}.phi_inputs", self.phi_inputs, tuple(INPUTS))


class SuccessorFeatures(nn.Module):
    """phi: obs (10) -> hidden -> feature_dim (softmax for phi_kind "soft", tanh for "tanh"); psi:
    phi -> hidden -> feature_dim; decoder: phi -> hidden -> obs. Observations are normalised by
    fixed statistics stored as buffers. phi and the decoder see the first ``n_inputs`` entries of the
    observation (None: all of it)."""

    def __init__(self, obs_dim: int = 10, feature_dim: int = 10, hidden: int = 64, phi_kind: str = "tanh",
                 n_inputs: int | None = None):
        super().__init__()
        self.phi_kind = phi_kind
        self.n_inputs = n = obs_dim if n_inputs is None else int(n_inputs)
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        obs_dim = n
        last = nn.Softmax(-1) if phi_kind == "soft" else nn.Tanh()
        self.phi_net = nn.Sequential(nn.Linear(obs_dim, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                                     nn.Linear(hidden, feature_dim), last) if phi_kind == "soft" else \
            nn.Sequential(nn.Linear(obs_dim, hidden), nn.Tanh(), nn.Linear(hidden, feature_dim), last)
        self.psi_net = nn.Sequential(nn.Linear(feature_dim, hidden), nn.Tanh(), nn.Linear(hidden, feature_dim))
        self.decoder = nn.Sequential(nn.Linear(feature_dim, hidden), nn.Tanh(), nn.Linear(hidden, obs_dim))

    def normalise(self, obs):
        """The normalised inputs of phi (the first n_inputs observation entries)."""
        n = self.n_inputs
        return (obs[..., :n] - self.obs_mean[:n]) / self.obs_std[:n]

    def set_normaliser(self, obs, min_std: float = 1e-3):
        """Fix the observation normaliser to the mean and std (at least ``min_std``) of ``obs`` (N, 10)."""
        self.obs_mean.copy_(obs.mean(0))
        self.obs_std.copy_(obs.std(0).clamp_min(min_std))

    def phi(self, obs):
        """phi(s), (N, feature_dim), from observations (N, 10)."""
        return self.phi_net(self.normalise(obs))

    def psi(self, obs):
        """psi(s), (N, feature_dim); phi is detached, so only the psi head learns from it."""
        return self.psi_net(self.phi(obs).detach())

    def forward(self, obs):
        return self.phi(obs), self.psi(obs)


def td_target(sf_target: SuccessorFeatures, phi_t, next_obs, gamma: float):
    """y = phi(s_t) + gamma * psi_target(s_{t+1}); Fetch-Reach never terminates (truncation bootstraps)."""
    with torch.no_grad():
        return phi_t.detach() + gamma * sf_target.psi(next_obs)


def aggregation_loss(phi, eps: float = 1e-8):
    """Mean entropy of the rows of phi (n, d) minus the entropy of their mean: low when every state
    is in one cell and the cells are used evenly (its minimum, -log d)."""
    h_rows = -(phi * (phi + eps).log()).sum(-1).mean()
    p = phi.mean(0)
    return h_rows + (p * (p + eps).log()).sum()


def sf_losses(sf: SuccessorFeatures, sf_target: SuccessorFeatures, obs, next_obs, gamma: float):
    """(TD loss, reconstruction loss, aggregation loss; 0 for tanh phi) on a batch of transitions."""
    phi = sf.phi(obs)
    psi = sf.psi_net(phi.detach())
    td = ((psi - td_target(sf_target, phi, next_obs, gamma)) ** 2).sum(-1).mean()
    recon = ((sf.decoder(phi) - sf.normalise(obs)) ** 2).sum(-1).mean()
    agg = aggregation_loss(phi) if sf.phi_kind == "soft" else torch.zeros((), device=phi.device)
    return td, recon, agg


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
    history = {"td": [...], "recon": [...], "aggregation": [...]} every 50 updates; on_update(i, td, recon) is called every 50."""
    config = config or SFConfig()
    config.validate()
    obs, nxt = data["obs"], data["next_obs"]
    dev = obs.device
    torch.manual_seed(seed)
    sf = SuccessorFeatures(obs.shape[1], config.feature_dim, config.hidden, config.phi_kind,
                           INPUTS[config.phi_inputs]).to(dev)
    sf.set_normaliser(obs)
    target = copy.deepcopy(sf).requires_grad_(False)
    opt = torch.optim.Adam(sf.parameters(), lr=config.lr)
    g = torch.Generator(device=dev).manual_seed(int(seed))
    hist = {"td": [], "recon": [], "aggregation": []}
    bar = Progress(config.updates, "successor features", enabled=progress)
    for i in range(config.updates):
        idx = torch.randint(0, obs.shape[0], (config.batch_size,), generator=g, device=dev)
        td, recon, agg = sf_losses(sf, target, obs[idx], nxt[idx], config.gamma)
        loss = td + config.recon_weight * recon + config.aggregation_weight * agg
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if (i + 1) % config.target_update == 0:
            target.load_state_dict(sf.state_dict())
        if i % 50 == 0 or i == config.updates - 1:
            td_v, rc_v = float(td.detach()), float(recon.detach())
            hist["td"].append((i, td_v))
            hist["recon"].append((i, rc_v))
            hist["aggregation"].append((i, float(agg.detach())))
            if on_update is not None:
                on_update(i, td_v, rc_v)
        bar.update(i + 1)
    bar.close()
    return sf.eval(), hist
