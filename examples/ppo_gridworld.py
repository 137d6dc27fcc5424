"""PPO on the batched grid world, in one file (CleanRL's style: the whole algorithm in view, no
framework): ``gymnasium.make_vec("warp_sro/GridWorld-v0", num_envs=N)`` steps every world in one
Warp launch, with gymnasium 1.x's NEXT_STEP autoreset (the step after an episode's end only resets
that world: its transition is left out of the loss).

    python examples/ppo_gridworld.py                          # grid-1, 64 worlds, 200,000 steps, CPU
    python examples/ppo_gridworld.py --device cuda --num-envs 4096 --total-steps 5000000

Prints the mean undiscounted episode return and length (RecordEpisodeStatistics) as it trains (the
goal is fixed, so a shorter episode is a better policy) and writes nothing; ``main`` returns every
episode's length. Needs torch (the fetch extra, or any torch).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import warp_sro.envs  # noqa: F401  (registers warp_sro/GridWorld-v0)


def main(argv=None) -> list:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--map", default="grid-1")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--num-steps", type=int, default=64, help="steps per world per rollout")
    p.add_argument("--total-steps", type=int, default=200_000)
    p.add_argument("--device", default="cpu", help="the env's Warp device (the network runs on torch's CPU)")
    p.add_argument("--lr", type=float, default=2.5e-3)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatches", type=int, default=4)
    p.add_argument("--clip", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.01)
    p.add_argument("--max-episode-steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    torch.manual_seed(a.seed)

    envs = gym.wrappers.vector.RecordEpisodeStatistics(gym.make_vec(
        "warp_sro/GridWorld-v0", num_envs=a.num_envs, map=a.map, obs="onehot", device=a.device,
        max_episode_steps=a.max_episode_steps))
    n_obs, n_act = envs.single_observation_space.shape[0], envs.single_action_space.n
    actor = nn.Sequential(nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, n_act))
    critic = nn.Sequential(nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, 1))
    opt = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=a.lr, eps=1e-5)

    T, N = a.num_steps, a.num_envs
    obs_b = torch.zeros((T, N, n_obs))
    act_b, logp_b, rew_b, val_b = (torch.zeros((T, N)) for _ in range(4))
    done_b = torch.zeros((T, N))  # the episode ended at this step
    valid_b = torch.zeros((T, N))  # 0: a NEXT_STEP reset step (no transition of the agent's)
    obs, _ = envs.reset(seed=a.seed)
    obs = torch.as_tensor(obs)
    reset_next = np.zeros(N, bool)
    returns, lengths, t0, steps = [], [], time.perf_counter(), 0
    while steps < a.total_steps:
        for t in range(T):
            with torch.no_grad():
                logits = actor(obs)
                dist = torch.distributions.Categorical(logits=logits)
                action = dist.sample()
                val_b[t] = critic(obs).squeeze(-1)
            obs_b[t], act_b[t], logp_b[t] = obs, action, dist.log_prob(action)
            valid_b[t] = torch.as_tensor(~reset_next, dtype=torch.float32)
            nxt, rew, term, trunc, info = envs.step(action.numpy())
            rew_b[t] = torch.as_tensor(rew)
            done_b[t] = torch.as_tensor(term | trunc, dtype=torch.float32)
            reset_next = term | trunc
            if "episode" in info:
                returns += list(info["episode"]["r"][info["_episode"]])
                lengths += list(info["episode"]["l"][info["_episode"]])
            obs = torch.as_tensor(nxt)
        steps += T * N
        # GAE over the rollout; an episode's end (or a reset step) cuts the bootstrap
        with torch.no_grad():
            next_val = critic(obs).squeeze(-1)
            adv = torch.zeros((T, N))
            last = torch.zeros(N)
            for t in reversed(range(T)):
                v_next = next_val if t == T - 1 else val_b[t + 1]
                go_on = 1.0 - done_b[t]
                delta = rew_b[t] + a.gamma * v_next * go_on - val_b[t]
                last = delta + a.gamma * a.gae_lambda * go_on * last
                adv[t] = last
            target = adv + val_b
        keep = valid_b.reshape(-1) > 0
        b_obs, b_act, b_logp = obs_b.reshape(-1, n_obs)[keep], act_b.reshape(-1)[keep], logp_b.reshape(-1)[keep]
        b_adv, b_target = adv.reshape(-1)[keep], target.reshape(-1)[keep]
        size = len(b_obs)
        for _ in range(a.epochs):
            for idx in torch.randperm(size).chunk(a.minibatches):
                dist = torch.distributions.Categorical(logits=actor(b_obs[idx]))
                ratio = (dist.log_prob(b_act[idx]) - b_logp[idx]).exp()
                adv_n = (b_adv[idx] - b_adv[idx].mean()) / (b_adv[idx].std() + 1e-8)
                pg = -torch.min(ratio * adv_n, ratio.clamp(1 - a.clip, 1 + a.clip) * adv_n).mean()
                v_loss = 0.5 * (critic(b_obs[idx]).squeeze(-1) - b_target[idx]).pow(2).mean()
                loss = pg + 0.5 * v_loss - a.ent_coef * dist.entropy().mean()
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_([*actor.parameters(), *critic.parameters()], 0.5)
                opt.step()
        recent = (np.mean(returns[-200:]), np.mean(lengths[-200:])) if returns else (float("nan"),) * 2
        print(f"steps {steps:>9,}  episodes {len(returns):>6,}  last 200: mean return {recent[0]:6.2f}, "
              f"mean length {recent[1]:6.1f}  {steps / (time.perf_counter() - t0):,.0f} steps/s")
    return lengths


if __name__ == "__main__":
    main()
