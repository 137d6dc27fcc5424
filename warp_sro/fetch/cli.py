"""``warp-sro fetch``: Deep Successor Options on batched Fetch-Reach (paper Section 4.6, Figure 7).

random-policy transitions -> successor features (TD) -> k-means on psi -> PPO option policies ->
roll-outs, figures, summary. The defaults finish in about 3.5 minutes on a 2-core CPU. A large GPU run,
``warp-sro fetch --device cuda --worlds 8192 --sf-steps 500 --sf-updates 20000 --ppo-steps 20000000``,
takes about 4 minutes on an H100; seed 0 gave 3 of 5 options ending in their own cluster (README,
"Where each option's reward leads": summary.json's reward peaks tell which options the reward misleads).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from warp_sro import recording as rec
from warp_sro import runio


@dataclasses.dataclass
class FetchRunConfig:
    worlds: int = 128
    sf_steps: int = 80  # random-policy env steps per world (transitions = worlds * sf_steps)
    sf_updates: int = 3000
    feature_dim: int = 10
    hidden: int = 64
    phi: str = "tanh"  # "tanh": autoencoder code; "soft": softmax state aggregation (see warp_sro.fetch.sf)
    phi_inputs: str = "position"  # what phi reads: the gripper position, or "all" 10 observation entries
    aggregation_weight: float = 0.5
    sf_target_update: int = 250
    gamma: float = 0.99
    k: int = 5
    psi_samples: int = 4096
    ppo_steps: int = 25600  # total PPO env steps over all worlds
    horizon: int = 25
    reward_scale: float = 0.0
    device: str = "cpu"
    seed: int = 0


def add_arguments(p: argparse.ArgumentParser):
    from warp_sro.cli import add_common

    d = FetchRunConfig()
    p.add_argument("--worlds", type=int, default=d.worlds, help="parallel mujoco_warp worlds")
    p.add_argument("--sf-steps", type=int, default=d.sf_steps, help="random-policy env steps per world for the SF data")
    p.add_argument("--sf-updates", type=int, default=d.sf_updates, help="SF gradient steps")
    p.add_argument("--feature-dim", type=int, default=d.feature_dim, help="size of phi and psi")
    p.add_argument("--hidden", type=int, default=d.hidden, help="hidden width of the SF networks")
    p.add_argument("--phi", choices=("soft", "tanh"), default=d.phi,
                   help="phi: soft state aggregation (softmax) or the plain tanh autoencoder code")
    p.add_argument("--phi-inputs", choices=("position", "all"), default=d.phi_inputs,
                   help="phi reads the gripper position (default) or the whole 10-d observation")
    p.add_argument("--aggregation-weight", type=float, default=d.aggregation_weight,
                   help="weight of the soft-aggregation loss on phi (--phi soft)")
    p.add_argument("--sf-target-update", type=int, default=d.sf_target_update,
                   help="SF updates between target-network copies")
    p.add_argument("--gamma", type=float, default=d.gamma)
    p.add_argument("--k", type=int, default=d.k, help="number of sub-goals / options")
    p.add_argument("--psi-samples", type=int, default=d.psi_samples, help="psi vectors clustered")
    p.add_argument("--ppo-steps", type=int, default=d.ppo_steps, help="PPO env steps (all worlds together)")
    p.add_argument("--horizon", type=int, default=d.horizon, help="env steps of one option episode")
    p.add_argument("--reward-scale", type=float, default=d.reward_scale,
                   help="option reward clip(r / scale, -1, 1); 0: calibrated per option")
    add_common(p, "runs/fetch")


def run(args):
    import torch

    from warp_sro.fetch import ppo, sf as sfm, subgoals as sg
    from warp_sro.fetch.env import FetchReachVec

    cfg = FetchRunConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(FetchRunConfig)})
    if cfg.device == "cpu":
        # The networks are tiny (64 wide): a second intra-op thread gains nothing, and on a shared
        # 2-core machine its spin-waiting made the default run several times slower (measured).
        torch.set_num_threads(1)
    if cfg.worlds < cfg.k:
        raise ValueError(f"--worlds {cfg.worlds} must be >= --k {cfg.k} (world w runs option w % k)")
    out = runio.prepare(args.out, args.force)
    runio.write_json(out / "config.json", {"command": runio.command_line(), "config": cfg})
    progress = False if args.quiet else None  # None: a bar only when stderr is a terminal
    t_start = time.perf_counter()
    env = FetchReachVec(cfg.worlds, cfg.device, seed=cfg.seed)
    tdev = env.action.device
    recording = None
    if args.rrd:
        recording = rec.Recording(out / "run.rrd", "warp_sro_fetch", views=[
            ("3d", rec.FETCH_CLUSTERS, "psi clusters (end effector)"),
            ("3d", rec.FETCH_TRAJECTORIES, "option roll-outs"),
            ("series", rec.FETCH_LOSS, "losses and option returns"),
        ])

    # 1. random-policy transitions and successor features
    env.step(torch.zeros((cfg.worlds, 4), device=tdev))  # compile / warm up outside the timings
    data, sim_s = sfm.collect_random(env, cfg.sf_steps, cfg.seed, progress)
    env_sps = cfg.worlds * cfg.sf_steps / max(sim_s, 1e-9)

    def log_sf(i, td, recon):
        if recording is not None:
            recording.time(i, "sf_update")
            recording.scalar(f"{rec.FETCH_LOSS}/sf_td", td)
            recording.scalar(f"{rec.FETCH_LOSS}/sf_recon", recon)

    sfc = sfm.SFConfig(feature_dim=cfg.feature_dim, hidden=cfg.hidden, gamma=cfg.gamma, updates=cfg.sf_updates,
                       target_update=cfg.sf_target_update, phi_kind=cfg.phi, aggregation_weight=cfg.aggregation_weight,
                       phi_inputs=cfg.phi_inputs)
    sf, sf_hist = sfm.train_sf(data, sfc, cfg.seed, log_sf, progress)
    save_sf(out / "sf.pt", sf, sfc)

    # 2. sub-goals: k-means on psi
    goals = sg.find_subgoals(sf, data["obs"], cfg.k, cfg.psi_samples, cfg.seed)
    plot_clusters(out / "clusters.png", goals)
    if recording is not None:
        recording.points3d(rec.FETCH_CLUSTERS, goals.ee, colors=rec.colour(goals.labels), static=True)
        recording.points3d(f"{rec.FETCH_CLUSTERS}/centres", goals.ee_centres, colors=rec.colour(np.arange(cfg.k)),
                           radii=0.02, static=True)
        recording.points3d(f"{rec.FETCH_CLUSTERS}/reward_peaks", goals.reward_peak_ee,
                           colors=rec.colour(np.arange(cfg.k)), radii=0.012, static=True)

    # 3. option policies by PPO from random start states (states of the random-policy data)
    pc = ppo.PPOConfig(horizon=cfg.horizon, rollout=cfg.horizon, reward_scale=cfg.reward_scale)
    g = torch.Generator(device=tdev).manual_seed(cfg.seed + 1)
    pick = torch.randperm(data["obs"].shape[0], generator=g, device=tdev)[:65536]
    env.set_start_bank({"qpos": data["qpos"][pick], "qvel": data["qvel"][pick],
                        "observation": data["obs"][pick], "welded": data["welded"][pick]}, prob=1.0)
    env.set_episode_length(cfg.horizon)
    reward = ppo.OptionReward(sf, goals.psi_centres)
    if cfg.reward_scale > 0:
        reward.scale = torch.full((cfg.k,), cfg.reward_scale, device=tdev)
    else:
        reward.calibrate(data["obs"], data["next_obs"])
    policy = ppo.OptionPolicy(sf.obs_mean, sf.obs_std, cfg.k, pc.hidden, pc.init_log_std).to(tdev)
    iterations = max(1, math.ceil(cfg.ppo_steps / (cfg.worlds * pc.rollout)))

    def log_ppo(it, r, pl, vl):
        if recording is not None:
            recording.time(it, "ppo_iteration")
            recording.scalar(f"{rec.FETCH_LOSS}/ppo_policy", pl)
            recording.scalar(f"{rec.FETCH_LOSS}/ppo_value", vl)
            for o, v in enumerate(r):
                recording.scalar(f"{rec.FETCH_LOSS}/option_reward/{o}", float(v))

    t_ppo = time.perf_counter()
    hist = ppo.train_options(env, policy, reward, pc, iterations, cfg.seed, log_ppo, progress)
    ppo_s = time.perf_counter() - t_ppo
    save_options(out / "options.pt", policy, pc, reward)

    # 4. roll every option out from random starts; where do they end?
    option, traj, final = ppo.rollout_options(env, policy, cfg.horizon, cfg.seed + 2)
    with torch.no_grad():
        end_cluster = sg.assign(sf.psi(final).cpu().numpy(), goals.psi_centres)
    summary = summarise(cfg, goals, option, traj, end_cluster, sf_hist, hist, env_sps, ppo_s)
    summary["wall_time_s"] = time.perf_counter() - t_start
    runio.write_json(out / "summary.json", summary)
    plot_trajectories(out / "option_trajectories.png", goals, option, traj)
    if recording is not None:
        for t in range(traj.shape[0]):
            recording.time(t, "rollout_step")
            recording.lines3d(rec.FETCH_TRAJECTORIES, [traj[: t + 1, w] for w in range(traj.shape[1])],
                              colors=rec.colour(option))
        recording.close()
    if not args.quiet:
        print_summary(summary)
    return summary


def _cpu_state(module) -> dict:
    """A module's state dict on the CPU, so that a GPU run's weights load on any machine."""
    return {k: v.detach().cpu() for k, v in module.state_dict().items()}


def save_sf(path, sf, sfc):
    import torch

    torch.save({"state_dict": _cpu_state(sf), "config": dataclasses.asdict(sfc)}, path)


def save_options(path, policy, pc, reward):
    import torch

    torch.save({"state_dict": _cpu_state(policy), "config": dataclasses.asdict(pc), "k": policy.k,
                "psi_centres": reward.centres.cpu().numpy(), "reward_scale": reward.scale.cpu().numpy()}, path)


def load_run(run_dir, device="cpu"):
    """The trained networks of a ``warp-sro fetch`` run folder: (sf, policy, reward), with
    ``reward`` the frozen option reward psi_g . (phi(s') - phi(s)) (clipped and scaled as trained)."""
    import pathlib

    import torch

    from warp_sro.fetch import ppo, sf as sfm

    run_dir = pathlib.Path(run_dir)
    for name in ("sf.pt", "options.pt"):
        if not (run_dir / name).exists():
            raise FileNotFoundError(f"{run_dir / name} not found: is {run_dir} a finished `warp-sro fetch` run folder?")
    s = torch.load(run_dir / "sf.pt", map_location="cpu", weights_only=False)
    c = sfm.SFConfig(**s["config"])
    obs_dim = s["state_dict"]["obs_mean"].shape[0]
    sf = sfm.SuccessorFeatures(obs_dim, c.feature_dim, c.hidden, c.phi_kind, sfm.INPUTS[c.phi_inputs])
    sf.load_state_dict(s["state_dict"])
    o = torch.load(run_dir / "options.pt", map_location="cpu", weights_only=False)
    pc = ppo.PPOConfig(**o["config"])
    policy = ppo.OptionPolicy(torch.zeros(obs_dim), torch.ones(obs_dim), o["k"], pc.hidden, pc.init_log_std)
    policy.load_state_dict(o["state_dict"])
    sf, policy = sf.to(device).eval(), policy.to(device).eval()
    return sf, policy, ppo.OptionReward(sf, o["psi_centres"], o["reward_scale"])


def summarise(cfg, goals, option, traj, end_cluster, sf_hist, hist, env_sps, ppo_s) -> dict:
    """Two confusion tables over options x clusters, from the roll-outs' final states: by psi (the
    k-means assignment of psi(final state)) and by position (the cluster whose mean end-effector
    position is nearest the final end-effector position; "nearer its own cluster's region")."""
    k = cfg.k
    final = traj[-1]
    confusion = np.zeros((k, k), dtype=int)
    np.add.at(confusion, (option, end_cluster), 1)
    dist = np.linalg.norm(final[:, None, :] - goals.ee_centres[None], axis=-1)  # (n, k)
    confusion_ee = np.zeros((k, k), dtype=int)
    np.add.at(confusion_ee, (option, dist.argmin(1)), 1)
    options = []
    for o in range(k):
        sel = option == o
        mean_final = final[sel].mean(0)
        d_all = dist[sel].mean(0)
        options.append({
            "option": o,
            "mean_final_ee": mean_final,
            "distance_to_own_centre": float(np.linalg.norm(mean_final - goals.ee_centres[o])),
            "mean_distance_to_each_centre": d_all,
            "nearest_centre": int(np.argmin(d_all)),
            "start_to_end_m": float(np.linalg.norm(traj[-1, sel] - traj[0, sel], axis=-1).mean()),
            "mean_distance_to_own_centre": float(d_all[o]),
            "fraction_ending_in_own_cluster_psi": float(confusion[o, o] / max(confusion[o].sum(), 1)),
            "fraction_ending_nearest_own_centre_ee": float(confusion_ee[o, o] / max(confusion_ee[o].sum(), 1)),
            "reward_peak_ee": goals.reward_peak_ee[o],
            "reward_peak_nearest_centre": int(np.argmin(np.linalg.norm(goals.ee_centres - goals.reward_peak_ee[o], axis=1))),
        })
    t = hist["timing"]
    return {
        "sf_loss": {"td_final": sf_hist["td"][-1][1], "recon_final": sf_hist["recon"][-1][1],
                    "td_first": sf_hist["td"][0][1], "recon_first": sf_hist["recon"][0][1],
                    "aggregation_final": sf_hist["aggregation"][-1][1]},
        "cluster_sizes": goals.sizes,
        "cluster_ee_centres": goals.ee_centres,
        "options": options,
        "confusion_options_x_end_cluster": confusion,
        "confusion_diagonal_fraction": float(np.trace(confusion) / max(confusion.sum(), 1)),
        "confusion_options_x_nearest_ee_centre": confusion_ee,
        "confusion_ee_diagonal_fraction": float(np.trace(confusion_ee) / max(confusion_ee.sum(), 1)),
        "options_mostly_in_own_cluster_psi": int(sum(int(np.argmax(confusion[o]) == o) for o in range(k))),
        "options_mostly_nearest_own_centre_ee": int(sum(int(np.argmax(confusion_ee[o]) == o) for o in range(k))),
        "options_nearest_own_centre": int(sum(o["nearest_centre"] == o["option"] for o in options)),
        "options_whose_reward_peaks_nearest_own_centre": int(sum(o["reward_peak_nearest_centre"] == o["option"] for o in options)),
        "ppo_reward_first_last": [hist["reward"][0], hist["reward"][-1]],
        "ppo_time_split_s": t,
        "env_steps_per_s_random_policy": env_sps,
        "env_steps_per_s_ppo_total": hist["steps"][-1] / max(ppo_s, 1e-9),
        "ppo_env_steps": hist["steps"][-1],
    }


def print_summary(s: dict):
    print(f"SF loss: TD {s['sf_loss']['td_final']:.4g}, reconstruction {s['sf_loss']['recon_final']:.4g}")
    print(f"cluster sizes: {[int(v) for v in s['cluster_sizes']]}")
    print(f"env steps/s (random policy, physics + env kernels): {s['env_steps_per_s_random_policy']:.4g}")
    print("options x end cluster: by psi of the final state | by nearest cluster centre (end effector)")
    ce = np.asarray(s["confusion_options_x_nearest_ee_centre"])
    for o, row in enumerate(np.asarray(s["confusion_options_x_end_cluster"])):
        print(f"  option {o}: {' '.join(f'{v:5d}' for v in row)} | {' '.join(f'{v:5d}' for v in ce[o])}   "
              f"mean final position to own centre {s['options'][o]['distance_to_own_centre']:.3f} m")
    print(f"options mostly in their own cluster: {s['options_mostly_in_own_cluster_psi']} of {len(ce)} by psi, "
          f"{s['options_mostly_nearest_own_centre_ee']} by position")
    print(f"options whose reward potential psi_g . phi peaks nearest their own centre: "
          f"{s['options_whose_reward_peaks_nearest_own_centre']} of {len(ce)} "
          f"(peaks nearest centres {[o['reward_peak_nearest_centre'] for o in s['options']]})")
    print(f"PPO time split (s): {', '.join(f'{k} {v:.2f}' for k, v in s['ppo_time_split_s'].items())}")


def _workspace_axes(fig, pos):
    ax = fig.add_subplot(pos, projection="3d")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    return ax


def plot_clusters(path, goals):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(6, 5))
    ax = _workspace_axes(fig, 111)
    cols = rec.colour(goals.labels) / 255.0
    ax.scatter(goals.ee[:, 0], goals.ee[:, 1], goals.ee[:, 2], c=cols, s=3, alpha=0.6)
    c = goals.ee_centres
    kc = rec.colour(np.arange(len(c))) / 255.0
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=kc, s=120, marker="*", edgecolors="k", label="cluster centre")
    p = goals.reward_peak_ee
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=kc, s=70, marker="X", edgecolors="k", label="peak of psi_g . phi")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title("End-effector positions coloured by psi cluster (Figure 7)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_trajectories(path, goals, option, traj):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(6, 5))
    ax = _workspace_axes(fig, 111)
    n = traj.shape[1]
    for w in range(min(n, 200)):
        col = rec.colour(option[w]) / 255.0
        ax.plot(traj[:, w, 0], traj[:, w, 1], traj[:, w, 2], color=col, lw=0.7, alpha=0.6)
        ax.scatter(*traj[-1, w], color=col, s=6)
    c = goals.ee_centres
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=rec.colour(np.arange(len(c))) / 255.0, s=150, marker="*", edgecolors="k")
    ax.set_title("Option roll-outs (colour: option; stars: cluster centres)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
