"""Option policies by PPO (clipped objective, GAE, value head) on the batched env, one policy
conditioned on the option (a one-hot input; each option also has its own log-std).

World w runs option w % k, so every option trains in every iteration. The option reward is
Eq. (deep SO): r = psi_g . (phi(s') - phi(s)), with the SF network frozen, scaled and clipped as
the authors' code does: clip(r / scale, -1, 1).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch
from torch import nn

from warp_sro.base.config import check_float, check_int
from warp_sro.base.loops import Progress


@dataclasses.dataclass
class PPOConfig:
    """PPO for the option policies (one network, the option as an input)."""

    horizon: int = 25  # env steps of one option episode (the env is truncated there)
    rollout: int | None = None  # steps per world per PPO iteration (None: horizon, one option episode per world)
    # 8 epochs at lr 1e-3 (the authors: lr 3e-4): the CPU default has only 8 PPO iterations; on a
    # kinematic stand-in of the arm (position += 0.05 a) with the same SF reward, 4 epochs at 3e-4
    # left 1-2 of 5 options ending elsewhere, 8 at 1e-3 ended all 5 in their own cluster (measured).
    epochs: int = 8  # passes over each rollout (8 at lr 1e-3: measured better than the authors' 4 at 3e-4)
    minibatches: int = 4  # minibatches per epoch
    lr: float = 1e-3  # Adam learning rate (the authors: 3e-4)
    gamma: float = 0.99  # discount of the option reward
    lam: float = 0.95  # GAE lambda
    clip: float = 0.2  # PPO ratio clip epsilon
    vf_coef: float = 0.5  # weight of the value loss
    ent_coef: float = 0.0  # weight of the entropy bonus
    max_grad_norm: float = 0.5  # gradient-norm clip
    hidden: int = 64  # hidden width of the policy and value networks
    init_log_std: float = -0.5  # initial log standard deviation of the Gaussian policy
    reward_scale: float | None = None
    """Option reward clip(r / scale, -1, 1). None: calibrated per option, the 99th percentile of |r|
    on the random transitions; a number > 0: that fixed scale for every option (0 is refused).
    options.pt stores the scales used either way."""

    @property
    def steps_per_iteration(self) -> int:
        """Env steps per world in one PPO iteration: ``rollout``, or ``horizon`` where it is None."""
        return int(self.horizon if self.rollout is None else self.rollout)

    def resolved(self) -> "PPOConfig":
        """A copy with ``rollout`` None replaced by the horizon it stands for."""
        return dataclasses.replace(self, rollout=self.steps_per_iteration)

    def validate(self, where: str = "ppo"):
        """Every field in its allowed range (a ConfigError naming ``where.field``, the value and the range)."""
        check_int(f"{where}.horizon", self.horizon, 1, 10**6, hint=" (env steps of one option episode)")
        if self.rollout is not None:
            check_int(f"{where}.rollout", self.rollout, 1, 10**6, hint=" (or None: the horizon)")
        check_int(f"{where}.epochs", self.epochs, 1, 10**4)
        check_int(f"{where}.minibatches", self.minibatches, 1, 2**24)
        check_float(f"{where}.lr", self.lr, 0.0, lo_open=True)
        check_float(f"{where}.gamma", self.gamma, 0.0, 1.0)
        check_float(f"{where}.lam", self.lam, 0.0, 1.0)
        check_float(f"{where}.clip", self.clip, 0.0, 1.0, lo_open=True, hi_open=True)
        check_float(f"{where}.vf_coef", self.vf_coef, 0.0)
        check_float(f"{where}.ent_coef", self.ent_coef, 0.0)
        check_float(f"{where}.max_grad_norm", self.max_grad_norm, 0.0, lo_open=True)
        check_int(f"{where}.hidden", self.hidden, 1, 65536)
        check_float(f"{where}.init_log_std", self.init_log_std, -20.0, 5.0)
        if self.reward_scale is not None:
            check_float(f"{where}.reward_scale", self.reward_scale, 0.0, lo_open=True,
                        hint=" (or None: calibrated per option)")


def gae(rewards, values, next_values, dones, gamma: float, lam: float):
    """Generalised advantage estimation on (T, N) tensors. next_values[t] is V(s_{t+1}) of the true
    next state (also at truncation, which bootstraps); dones[t] cuts the trace after step t.
    Returns (advantages, returns)."""
    T = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    notdone = 1.0 - dones.to(rewards.dtype)
    for t in reversed(range(T)):
        # delta_t = r_t + gamma V(s_{t+1}) - V(s_t); A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}
        delta = rewards[t] + gamma * next_values[t] - values[t]
        running = delta + gamma * lam * notdone[t] * running
        adv[t] = running
    return adv, adv + values


def clipped_loss(logp_new, logp_old, adv, clip: float):
    """PPO's clipped surrogate, as a loss: -E[min(rho A, clip(rho, 1 - eps, 1 + eps) A)]."""
    ratio = torch.exp(logp_new - logp_old)
    return -torch.min(ratio * adv, torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * adv).mean()


class OptionPolicy(nn.Module):
    """Gaussian policy over the 3 position deltas and a value head, both on [normalised obs, one-hot option]."""

    def __init__(self, obs_mean, obs_std, k: int, hidden: int = 64, init_log_std: float = -0.5):
        super().__init__()
        d = obs_mean.shape[0]
        self.k = k
        self.register_buffer("obs_mean", obs_mean.clone())
        self.register_buffer("obs_std", obs_std.clone())

        def mlp(out):
            return nn.Sequential(nn.Linear(d + k, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                                 nn.Linear(hidden, out))

        self.pi, self.v = mlp(3), mlp(1)
        self.log_std = nn.Parameter(torch.full((k, 3), float(init_log_std)))

    def _x(self, obs, option):
        return torch.cat([(obs - self.obs_mean) / self.obs_std, nn.functional.one_hot(option, self.k).float()], -1)

    def dist(self, obs, option):
        """The Gaussian action distribution of ``option`` (N,) at ``obs`` (N, 10)."""
        x = self._x(obs, option)
        return torch.distributions.Normal(self.pi(x), self.log_std[option].exp())

    def value(self, obs, option):
        """The value estimate of ``option`` at ``obs``, (N,)."""
        return self.v(self._x(obs, option)).squeeze(-1)

    @torch.no_grad()
    def act(self, obs, option, deterministic: bool = False):
        """(action, its log-probability, value) at ``obs``; the mean action if ``deterministic``."""
        dist = self.dist(obs, option)
        a = dist.mean if deterministic else dist.sample()
        return a, dist.log_prob(a).sum(-1), self.value(obs, option)


class OptionReward:
    """r = clip(psi_g . (phi(s') - phi(s)) / scale_g, -1, 1) with frozen SF."""

    def __init__(self, sf, psi_centres, scale=None):
        self.sf = sf
        self.centres = torch.as_tensor(np.asarray(psi_centres), dtype=torch.float32, device=sf.obs_mean.device)
        k = self.centres.shape[0]
        self.scale = torch.ones(k, device=self.centres.device) if scale is None else torch.as_tensor(scale, dtype=torch.float32, device=self.centres.device)

    @torch.no_grad()
    def raw(self, obs, next_obs, option):
        """psi_g . (phi(s') - phi(s)) before scaling and clipping, (N,)."""
        return (self.centres[option] * (self.sf.phi(next_obs) - self.sf.phi(obs))).sum(-1)

    @torch.no_grad()
    def __call__(self, obs, next_obs, option):
        return torch.clamp(self.raw(obs, next_obs, option) / self.scale[option], -1.0, 1.0)

    @torch.no_grad()
    def calibrate(self, obs, next_obs, q: float = 0.99):
        """Per option, scale = the q-quantile of |raw reward| over the given transitions."""
        k = self.centres.shape[0]
        s = []
        for g in range(k):
            opt = torch.full((obs.shape[0],), g, dtype=torch.long, device=obs.device)
            s.append(torch.quantile(self.raw(obs, next_obs, opt).abs(), q).clamp_min(1e-8))
        self.scale = torch.stack(s)
        return self.scale


def _sync(dev):
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def train_options(env, policy: OptionPolicy, reward: OptionReward, config: PPOConfig, iterations: int,
                  seed: int = 0, on_iteration=None, progress: bool = False):
    """PPO on ``env`` (its episodes must be ``config.horizon`` long). Returns history: per iteration
    mean reward per option, losses, and wall-time split {"simulation", "networks", "host"} (s)."""
    config.validate()
    dev = env.action.device
    n, k = env.nworld, policy.k
    option = torch.arange(n, device=dev) % k
    opt = torch.optim.Adam(policy.parameters(), lr=config.lr)
    g = torch.Generator(device=dev).manual_seed(int(seed))
    obs, _ = env.reset(seed=seed)
    obs = obs["observation"].clone()
    T = config.steps_per_iteration
    hist = {"iteration": [], "reward": [], "policy_loss": [], "value_loss": [], "steps": []}
    timing = {"simulation": 0.0, "networks": 0.0, "host": 0.0}
    bar = Progress(iterations, "option policies (PPO)", enabled=progress)
    zeros = torch.zeros((n, 1), device=dev)
    for it in range(iterations):
        t0 = time.perf_counter()
        buf = {key: [] for key in ("obs", "act", "logp", "val", "rew", "next_val", "done")}
        for t in range(T):
            a, logp, v = policy.act(obs, option)
            _sync(dev)
            t1 = time.perf_counter()
            timing["networks"] += t1 - t0
            nobs, _, _, truncated, info = env.step(torch.cat([a, zeros], -1))
            _sync(dev)
            t0 = time.perf_counter()
            timing["simulation"] += t0 - t1
            final = info["final_obs"]["observation"]
            with torch.no_grad():
                buf["rew"].append(reward(obs, final, option))
                buf["next_val"].append(policy.value(final, option))
            buf["obs"].append(obs)
            buf["act"].append(a)
            buf["logp"].append(logp)
            buf["val"].append(v)
            buf["done"].append(truncated.clone())
            obs = nobs["observation"].clone()
        b = {key: torch.stack(val) for key, val in buf.items()}
        adv, ret = gae(b["rew"], b["val"], b["next_val"], b["done"], config.gamma, config.lam)
        flat = {"obs": b["obs"].reshape(T * n, -1), "act": b["act"].reshape(T * n, -1),
                "logp": b["logp"].reshape(-1), "adv": adv.reshape(-1), "ret": ret.reshape(-1),
                "option": option.repeat(T)}
        flat["adv"] = (flat["adv"] - flat["adv"].mean()) / (flat["adv"].std() + 1e-8)
        mb = max(1, (T * n) // config.minibatches)
        for _ in range(config.epochs):
            perm = torch.randperm(T * n, generator=g, device=dev)
            for s in range(0, T * n, mb):
                i = perm[s:s + mb]
                dist = policy.dist(flat["obs"][i], flat["option"][i])
                logp = dist.log_prob(flat["act"][i]).sum(-1)
                pl = clipped_loss(logp, flat["logp"][i], flat["adv"][i], config.clip)
                vl = ((policy.value(flat["obs"][i], flat["option"][i]) - flat["ret"][i]) ** 2).mean()
                loss = pl + config.vf_coef * vl - config.ent_coef * dist.entropy().sum(-1).mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm)
                opt.step()
        per_option = torch.stack([b["rew"][:, option == o].mean() for o in range(k)])
        _sync(dev)
        t1 = time.perf_counter()
        timing["networks"] += t1 - t0
        # the only device-to-host copies of the loop: a few logged scalars per iteration
        r = per_option.cpu().numpy()
        pl_v, vl_v = float(pl.detach()), float(vl.detach())
        t0 = time.perf_counter()
        timing["host"] += t0 - t1
        hist["iteration"].append(it)
        hist["reward"].append(r.tolist())
        hist["policy_loss"].append(pl_v)
        hist["value_loss"].append(vl_v)
        hist["steps"].append((it + 1) * T * n)
        if on_iteration is not None:
            on_iteration(it, r, pl_v, vl_v)
        bar.update(it + 1)
    bar.close()
    hist["timing"] = timing
    return hist


@torch.no_grad()
def rollout_options(env, policy: OptionPolicy, steps: int, seed: int = 0, deterministic: bool = True):
    """Roll every world's option (w % k) out for ``steps`` steps from the env's start states.
    Returns (option (n,), trajectory (steps + 1, n, 3) end-effector positions, final_obs (n, 10))."""
    dev = env.action.device
    n = env.nworld
    option = torch.arange(n, device=dev) % policy.k
    obs, _ = env.reset(seed=seed)
    traj = [obs["achieved_goal"].clone()]
    zeros = torch.zeros((n, 1), device=dev)
    final = obs["observation"].clone()
    for _ in range(steps):
        a, _, _ = policy.act(obs["observation"], option, deterministic)
        obs, _, _, _, info = env.step(torch.cat([a, zeros], -1))
        traj.append(info["final_obs"]["achieved_goal"].clone())
        final = info["final_obs"]["observation"].clone()
    return option.cpu().numpy(), torch.stack(traj).cpu().numpy(), final
