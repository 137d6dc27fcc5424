"""Stable-Baselines3 DQN on grid-1 with and without Successor Options (warp_sro.envs.OptionsWrapper).

The task is the paper's: start in the bottom-left cell, goal in the top-right one (21 moves apart,
through the door between the two rooms), +10 on reaching it, 0 otherwise, episodes cut at 500
primitive steps. "with options" adds the 4 Successor Options of grid-1 (the project's pipeline,
``warp_sro.envs.successor_options``) to the 5 actions; an option's step returns its discounted
return. SB3's DQN bootstraps every decision with gamma^1 (it has no SMDP target gamma^tau), a
simplification of the paper's SMDP Q-learning. Both agents get the same budget of primitive env
steps; every ``--eval-every`` steps the greedy policy runs one episode (the grid is deterministic)
and its primitive steps to the goal are recorded (500: not reached), beside the share of the
training episodes of that window that reached the goal.

    pip install -e ".[sb3]"
    python tools/sb3_grid.py                     # 3 seeds x 100,000 primitive steps, ~10 min on a 2-core CPU
    python tools/sb3_grid.py --seeds 5 --steps 100000

Writes docs/img/sb3_grid1.png (--png) and sb3_grid1.json beside it (--out DIR, or $OUT when set).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warp_sro.envs import ENV_ID, OptionsWrapper, successor_options  # noqa: E402
from warp_sro.tabular import gridworld  # noqa: E402

HORIZON = 500


def make_env(world, options):
    env = gym.make(ENV_ID, map=world, start=world.bottom_left(), goal=world.top_right(), max_episode_steps=HORIZON)
    counter = PrimitiveSteps(env)
    return (OptionsWrapper(counter, options) if options is not None else counter), counter


class PrimitiveSteps(gym.Wrapper):
    """Counts the primitive steps taken (under the OptionsWrapper, which may take many a decision)
    and the episodes ended, and those that reached the goal."""

    def __init__(self, env):
        super().__init__(env)
        self.steps = self.episodes = self.successes = 0

    def step(self, action):
        self.steps += 1
        out = self.env.step(action)
        if out[2] or out[3]:
            self.episodes += 1
            self.successes += int(out[2])
        return out


def greedy_steps(model, world, options) -> int:
    env, counter = make_env(world, options)
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, term, trunc, _ = env.step(int(action))
        done = term or trunc
    return counter.steps if term else HORIZON


def train(world, options, seed, steps, eval_every):
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    env, counter = make_env(world, options)
    curve, success, last = [], [], [0, 0]

    def evaluate(model):
        curve.append(greedy_steps(model, world, options))
        # the share of the training episodes ended in this window that reached the goal
        ended, won = counter.episodes - last[0], counter.successes - last[1]
        success.append(won / ended if ended else 0.0)
        last[:] = [counter.episodes, counter.successes]

    class Budget(BaseCallback):
        """Greedy evaluations every eval_every primitive steps; stops at the primitive-step budget."""

        def _on_step(self):
            while counter.steps >= (len(curve) + 1) * eval_every and len(curve) < steps // eval_every:
                evaluate(self.model)
            return counter.steps < steps

    model = DQN("MlpPolicy", env, learning_rate=1e-3, buffer_size=50_000, learning_starts=1_000, batch_size=64,
                gamma=0.99, train_freq=4, target_update_interval=500, policy_kwargs={"net_arch": [64, 64]}, seed=seed, verbose=0, device="cpu")
    # epsilon linear from 1 to 0.05 over the first 30% of the primitive steps (SB3's own schedule counts
    # decisions, which with options are far fewer than primitive steps)
    model.exploration_schedule = lambda _progress: max(0.05, 1.0 - 0.95 * counter.steps / (0.3 * steps))
    model.learn(total_timesteps=10 * steps, callback=Budget())  # the callback stops it at `steps` primitive steps
    while len(curve) < steps // eval_every:
        evaluate(model)
    return curve, success


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--steps", type=int, default=100_000, help="primitive env steps per run")
    p.add_argument("--eval-every", type=int, default=5_000)
    p.add_argument("--k", type=int, default=4, help="Successor Options")
    p.add_argument("--png", default="docs/img/sb3_grid1.png")
    p.add_argument("--out", default=os.environ.get("OUT"), help="folder for sb3_grid1.json (default: the PNG's)")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)  # a small MLP: one thread is faster than several (on a shared 2-core CPU, by 3-5x)
    world = gridworld.load("grid-1")
    t0 = time.perf_counter()
    opts = successor_options(world, k=args.k, seed=0)
    print(f"{args.k} Successor Options of grid-1 in {time.perf_counter() - t0:.1f} s")
    curves = {"actions": [], "actions + Successor Options": []}
    wins = {name: [] for name in curves}
    for name, options in (("actions", None), ("actions + Successor Options", opts)):
        for seed in range(args.seeds):
            t = time.perf_counter()
            greedy, success = train(world, options, seed, args.steps, args.eval_every)
            curves[name].append(greedy)
            wins[name].append(success)
            print(f"{name}, seed {seed}: greedy steps to goal {greedy}; training episodes reaching it "
                  f"{np.round(success, 2).tolist()} ({time.perf_counter() - t:.0f} s)")
    x = [(i + 1) * args.eval_every for i in range(args.steps // args.eval_every)]
    result = {"map": "grid-1", "start": int(world.bottom_left()), "goal": int(world.top_right()),
              "shortest_path": int(world.distances()[world.bottom_left(), world.top_right()]), "horizon": HORIZON,
              "seeds": args.seeds, "primitive_steps": x, "greedy_steps_to_goal": curves,
              "training_success_share": wins,
              "agent": "stable-baselines3 DQN, MLP 64-64 on the one-hot state, lr 1e-3, gamma 0.99"}
    out = Path(args.out or Path(args.png).parent)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sb3_grid1.json").write_text(json.dumps(result, indent=2))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), dpi=120)
    for name, colour in zip(curves, ("tab:gray", "tab:blue")):
        for ax, runs in zip(axes, (curves[name], wins[name])):
            y = np.asarray(runs, float)
            ax.plot(x, y.mean(0), color=colour, label=f"{name} (mean of {len(runs)} seeds)")
            ax.fill_between(x, y.min(0), y.max(0), color=colour, alpha=0.2, linewidth=0)
    axes[0].axhline(result["shortest_path"], color="k", ls=":", lw=1, label="shortest path")
    axes[0].set_ylabel(f"greedy steps to goal ({HORIZON}: not reached)")
    axes[1].set_ylabel("training episodes reaching the goal")
    for ax in axes:
        ax.set_xlabel("primitive env steps of training")
    fig.suptitle(f"SB3 DQN on grid-1, start bottom-left, goal top-right (band: min..max over {args.seeds} seeds)",
                 fontsize=10)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    Path(args.png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png)
    print(f"wrote {args.png} and {out / 'sb3_grid1.json'}")


if __name__ == "__main__":
    main()
