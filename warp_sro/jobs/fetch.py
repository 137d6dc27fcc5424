"""``warp-sro fetch``: Deep Successor Options on batched Fetch-Reach (paper Section 4.6, Figure 7).

random-policy transitions -> successor features (TD) -> k-means on psi -> PPO option policies ->
roll-outs, figures, summary. The defaults finish in about 3.5 minutes on a 2-core CPU. A large GPU run,
``warp-sro fetch --device cuda --worlds 8192 --sf-steps 500 --sf.updates 20000 --ppo-steps 20000000``,
takes about 4 minutes on an H100; seed 0 gave 3 of 5 options ending in their own cluster (README,
"Where each option's reward leads": summary.json's reward peaks tell which options the reward misleads).

Files: config.json, status.json, sf.pt, options.pt (weights on the CPU; :func:`load_run` reads them
back), clusters.png, option_trajectories.png, summary.json, metrics.csv (every scalar: SF losses,
PPO losses, mean option rewards per PPO iteration), run.rrd (unless --no-rrd).

The settings of each stage are defined once, in its config: ``sf`` (:class:`SFConfig`: phi, psi and
their TD training) and ``ppo`` (:class:`PPOConfig`: the option episodes, PPO and the option reward
scale); the job's own fields are the sizes of the run. A run cannot resume: an
interrupted run keeps nothing and is rerun with --force.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from warp_sro import figures
from warp_sro.base import device as devices
from warp_sro.base import palette
from warp_sro.base.config import SEED_MAX, ConfigError, check_int
from warp_sro.fetch import ppo
from warp_sro.fetch import sf as sfm
from warp_sro.fetch import subgoals as sg
from warp_sro.fetch.env import FetchReachVec
from warp_sro.fetch.ppo import PPOConfig
from warp_sro.fetch.sf import SFConfig
from warp_sro.jobs import Job, RunOptions, progress_flag, run_log
from warp_sro.runs import files, interrupts, numbers, runfolder
from warp_sro.runs import recording as rec

OUT = "runs/fetch"
# Short flag names for fields of the stage configs -> their full names (both are accepted).
ALIASES = {
    "--sf-updates": "--sf.updates",
    "--feature-dim": "--sf.feature-dim",
    "--hidden": "--sf.hidden",
    "--phi": "--sf.phi-kind",
    "--phi-inputs": "--sf.phi-inputs",
    "--aggregation-weight": "--sf.aggregation-weight",
    "--sf-target-update": "--sf.target-update",
    "--gamma": "--sf.gamma",
    "--horizon": "--ppo.horizon",
    "--reward-scale": "--ppo.reward-scale",
}
START_BANK = 65536  # random-policy states the PPO episodes start from (at most)


@dataclasses.dataclass
class Config:
    """Deep Successor Options on batched Fetch-Reach."""

    worlds: int = 128  # parallel mujoco_warp worlds (world w runs option w % k in PPO)
    sf_steps: int = 80  # random-policy env steps per world for the SF data (transitions = worlds x sf_steps)
    psi_samples: int = 4096  # psi vectors clustered by k-means (at most the transitions)
    k: int = 5  # number of sub-goals / options
    ppo_steps: int = 25600  # PPO env steps over all worlds, rounded up to whole iterations of worlds x ppo.rollout
    seed: int = 0  # random seed of the run (the job also uses seed + 1 and seed + 2)
    device: str = "cpu"  # cpu, cuda or cuda:N
    sf: SFConfig = dataclasses.field(default_factory=SFConfig)
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)

    def validate(self):
        """Every field in range, or a ConfigError naming it, its value and what is allowed."""
        check_int("worlds", self.worlds, 1, 2**20)
        check_int("sf_steps", self.sf_steps, 1, 10**6, hint=" (random-policy env steps per world)")
        check_int("k", self.k, 1, 10**4)
        check_int("psi_samples", self.psi_samples, 1, 2**24)
        check_int("ppo_steps", self.ppo_steps, 1, 2**48, hint=" (PPO env steps over all worlds)")
        check_int("seed", self.seed, 0, SEED_MAX - 2, hint=" (the job also seeds with seed + 1 and seed + 2; "
                                                           "Warp's RNG takes 31-bit seeds)")
        if not isinstance(self.device, str) or not self.device.strip():
            raise ConfigError("device", self.device, "write cpu, cuda or cuda:N")
        if self.worlds < self.k:
            raise ConfigError("worlds", self.worlds, f"must be >= k ({self.k}): world w runs option w % k, so every "
                                                     "option needs a world")
        if self.psi_samples < self.k:
            raise ConfigError("psi_samples", self.psi_samples, f"must be >= k ({self.k}): k-means needs at least k "
                                                               "points")
        self.sf.validate("sf")
        self.ppo.validate("ppo")

    @property
    def iterations(self) -> int:
        """PPO iterations: ppo_steps over worlds x steps per iteration, rounded up."""
        return math.ceil(self.ppo_steps / (self.worlds * self.ppo.steps_per_iteration))


@dataclasses.dataclass
class Prepared:
    cfg: Config  # validated and resolved (ppo.rollout filled in)
    device: str


def prepare(cfg: Config) -> Prepared:
    """Validation and resolution; nothing is written and nothing simulated."""
    import importlib.util

    cfg.validate()
    dev = str(devices.get(cfg.device))  # a ValueError naming the device if it is not here
    if dev.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError("device", cfg.device, "this torch build sees no CUDA GPU; use --device cpu")
    if importlib.util.find_spec("mujoco_warp") is None:
        raise ValueError("warp-sro fetch needs mujoco_warp (pip install mujoco-warp); it is not installed here")
    resolved = dataclasses.replace(cfg, device=dev, sf=dataclasses.replace(cfg.sf), ppo=cfg.ppo.resolved())
    resolved.validate()
    return Prepared(resolved, dev)


def _stop(where: str, folder: runfolder.RunFolder):
    interrupts.STOP.check(f"{where}; a fetch run cannot resume: rerun it with --force --out {folder.out}")


def execute(p: Prepared, folder: runfolder.RunFolder, opts: RunOptions) -> dict:
    import torch

    cfg, out = p.cfg, folder.out
    if p.device == "cpu":
        # The networks are tiny (64 wide): a second intra-op thread gains nothing, and on a shared
        # 2-core machine its spin-waiting made the default run several times slower (measured).
        torch.set_num_threads(1)
    progress = progress_flag(opts)
    t_start = time.perf_counter()
    recording = None
    if opts.rrd:
        recording = rec.Recording(out / "run.rrd", "warp_sro_fetch", views=[
            ("3d", rec.FETCH_CLUSTERS, "psi clusters (end effector)"),
            ("3d", rec.FETCH_TRAJECTORIES, "option roll-outs"),
            ("series", rec.FETCH_LOSS, "losses and option returns"),
        ])
    log = run_log(out, recording, opts, "fetch")
    try:
        env = FetchReachVec(cfg.worlds, p.device, seed=cfg.seed)
        tdev = env.action.device

        # 1. random-policy transitions and successor features
        env.step(torch.zeros((cfg.worlds, 4), device=tdev))  # compile / warm up outside the timings
        _stop("before the random-policy transitions", folder)
        data, sim_s = sfm.collect_random(env, cfg.sf_steps, cfg.seed, progress)
        env_sps = cfg.worlds * cfg.sf_steps / max(sim_s, 1e-9)
        _stop("after the random-policy transitions", folder)

        def log_sf(i, td, recon):
            log.time(i, "sf_update")
            log.scalar(f"{rec.FETCH_LOSS}/sf_td", td)
            log.scalar(f"{rec.FETCH_LOSS}/sf_recon", recon)
            _stop(f"at SF update {i}", folder)

        sf, sf_hist = sfm.train_sf(data, cfg.sf, cfg.seed, log_sf, progress)
        save_sf(out / "sf.pt", sf, cfg.sf)

        # 2. sub-goals: k-means on psi
        goals = sg.find_subgoals(sf, data["obs"], cfg.k, cfg.psi_samples, cfg.seed)
        figures.fetch_clusters(goals, out / "clusters.png")
        log.points3d(rec.FETCH_CLUSTERS, goals.ee, colors=palette.colour(goals.labels), static=True)
        log.points3d(f"{rec.FETCH_CLUSTERS}/centres", goals.ee_centres, colors=palette.colour(np.arange(cfg.k)),
                     radii=0.02, static=True)
        log.points3d(f"{rec.FETCH_CLUSTERS}/reward_peaks", goals.reward_peak_ee,
                     colors=palette.colour(np.arange(cfg.k)), radii=0.012, static=True)
        _stop("after the sub-goals", folder)

        # 3. option policies by PPO from random start states (states of the random-policy data)
        pc = cfg.ppo
        g = torch.Generator(device=tdev).manual_seed(cfg.seed + 1)
        pick = torch.randperm(data["obs"].shape[0], generator=g, device=tdev)[:START_BANK]
        env.set_start_bank({"qpos": data["qpos"][pick], "qvel": data["qvel"][pick],
                            "observation": data["obs"][pick], "welded": data["welded"][pick]}, prob=1.0)
        env.set_episode_length(pc.horizon)
        reward = ppo.OptionReward(sf, goals.psi_centres)
        if pc.reward_scale is not None:
            reward.scale = torch.full((cfg.k,), float(pc.reward_scale), device=tdev)
        else:
            reward.calibrate(data["obs"], data["next_obs"])
        policy = ppo.OptionPolicy(sf.obs_mean, sf.obs_std, cfg.k, pc.hidden, pc.init_log_std).to(tdev)

        def log_ppo(it, r, pl, vl):
            log.time(it, "ppo_iteration")
            log.scalar(f"{rec.FETCH_LOSS}/ppo_policy", pl)
            log.scalar(f"{rec.FETCH_LOSS}/ppo_value", vl)
            for o, v in enumerate(r):
                log.scalar(f"{rec.FETCH_LOSS}/option_reward/{o}", float(v))
            _stop(f"after PPO iteration {it + 1}/{cfg.iterations}", folder)

        t_ppo = time.perf_counter()
        hist = ppo.train_options(env, policy, reward, pc, cfg.iterations, cfg.seed, log_ppo, progress)
        ppo_s = time.perf_counter() - t_ppo
        save_options(out / "options.pt", policy, pc, reward)

        # 4. roll every option out from random starts; where do they end?
        option, traj, final = ppo.rollout_options(env, policy, pc.horizon, cfg.seed + 2)
        with torch.no_grad():
            end_cluster = sg.assign(sf.psi(final).cpu().numpy(), goals.psi_centres)
        summary = summarise(cfg, goals, option, traj, end_cluster, sf_hist, hist, env_sps, ppo_s)
        summary["wall_time_s"] = time.perf_counter() - t_start
        files.write_json(out / "summary.json", summary)
        figures.fetch_trajectories(goals, option, traj, out / "option_trajectories.png")
        if recording is not None:
            for t in range(traj.shape[0]):
                log.time(t, "rollout_step")
                log.lines3d(rec.FETCH_TRAJECTORIES, [traj[: t + 1, w] for w in range(traj.shape[1])],
                            colors=palette.colour(option))
    finally:
        log.close()
    if not opts.quiet:
        print_summary(summary)
        print(f"wrote {out}/")
    return summary


# ---------------------------------------------------------------- weights
# sf.pt and options.pt hold only dicts of tensors, numbers, strings and None (state dicts, config
# fields, the psi centres and reward scales as tensors), and are read with torch.load(weights_only=
# True): a file that holds any other Python object is refused, so that reading a run folder can
# never run code that a crafted file carries.

WEIGHTS = {"sf.pt": ("state_dict", "config"),
           "options.pt": ("state_dict", "config", "k", "psi_centres", "reward_scale")}


def _cpu_state(module) -> dict:
    """A module's state dict on the CPU, so that a GPU run's weights load on any machine."""
    return {k: v.detach().cpu() for k, v in module.state_dict().items()}


def save_sf(path, sf, sfc: SFConfig):
    """sf.pt: {"state_dict": the SF network's tensors, "config": the SFConfig fields}."""
    import torch

    state = {"state_dict": _cpu_state(sf), "config": dataclasses.asdict(sfc)}
    files.atomic(Path(path), lambda tmp: torch.save(state, tmp))


def save_options(path, policy, pc: PPOConfig, reward):
    """options.pt: {"state_dict": the option policy's tensors, "config": the PPOConfig fields, "k",
    "psi_centres" (k, d) and "reward_scale" (k,) float32 tensors: the option reward as trained}."""
    import torch

    state = {"state_dict": _cpu_state(policy), "config": dataclasses.asdict(pc), "k": int(policy.k),
             "psi_centres": reward.centres.detach().cpu(), "reward_scale": reward.scale.detach().cpu()}
    files.atomic(Path(path), lambda tmp: torch.save(state, tmp))


def _refusal(err) -> str:
    """What torch's weights-only unpickler refused (e.g. "unsupported GLOBAL posix.system"), without
    its advice to load the file with weights_only=False."""
    for line in str(err).splitlines():
        line = line.replace("WeightsUnpickler error:", "").strip()
        if line and not line.startswith(("Weights only load failed", "Check the documentation", "Please file",
                                         "(1)", "(2)", "In PyTorch")) and "weights_only" not in line:
            return line
    return type(err).__name__


def read_weights(path) -> dict:
    """The dict of sf.pt or options.pt, read with ``torch.load(weights_only=True)`` on the CPU. A
    file that holds anything but tensors, numbers, strings, None and containers of them (a pickled
    object, which unpickling could let run code) is refused unread, as is a damaged file or one
    without the entries ``WEIGHTS`` names: ``files.DamagedFile`` saying so and how to write it again."""
    import pickle

    import torch

    path = Path(path)
    rerun = f"rerun `warp-sro fetch --force --out {path.parent}` to write it again"
    try:
        d = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except pickle.UnpicklingError as err:
        if "global" not in str(err).lower():  # not an object it refused: bytes that are no pickle
            raise files.DamagedFile(f"{path} is damaged ({_refusal(err)}); {rerun}") from None
        raise files.DamagedFile(
            f"{path} holds more than weights (tensors, numbers and strings) and is not loaded: reading "
            f"the objects in it could run code ({_refusal(err)}); {rerun}") from None
    except Exception as err:  # RuntimeError (not a zip file), EOFError, ...
        raise files.DamagedFile(f"{path} is damaged ({type(err).__name__}: {err}); {rerun}") from None
    want = WEIGHTS.get(path.name, ("state_dict", "config"))
    missing = [k for k in want if not isinstance(d, dict) or k not in d]
    if missing:
        raise files.DamagedFile(f"{path} is not a `warp-sro fetch` weights file (no {', '.join(missing)}); {rerun}")
    if not isinstance(d["state_dict"], dict) or not all(isinstance(v, torch.Tensor) for v in d["state_dict"].values()):
        raise files.DamagedFile(f"{path}: its state_dict is not a dict of tensors; {rerun}")
    if not isinstance(d["config"], dict):
        raise files.DamagedFile(f"{path}: its config is not a dict of settings; {rerun}")
    return d


def _config_of(cls, d: dict, path: Path):
    """``cls`` (SFConfig or PPOConfig) from a weights file's config fields."""
    try:
        return cls(**d["config"])
    except TypeError as err:
        raise files.DamagedFile(f"{path}: its config does not fit {cls.__name__} ({err}); rerun "
                                f"`warp-sro fetch --force --out {path.parent}` to write it again") from None


def _load_state(module, d: dict, path: Path):
    """A weights file's state dict into ``module``; one that does not fit it is a DamagedFile."""
    try:
        module.load_state_dict(d["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise files.DamagedFile(f"{path}: its weights do not fit the network its config describes ({err}); rerun "
                                f"`warp-sro fetch --force --out {path.parent}` to write it again") from None


def load_run(run_dir, device="cpu"):
    """The trained networks of a ``warp-sro fetch`` run folder: (sf, policy, reward), with
    ``reward`` the frozen option reward psi_g . (phi(s') - phi(s)) (clipped and scaled as trained:
    options.pt stores the scales used, also where the config's reward_scale is None, calibrated).
    Both files are read by :func:`read_weights`, which refuses anything but weights."""
    import torch

    run_dir = Path(run_dir)
    for name in ("sf.pt", "options.pt"):
        if not (run_dir / name).exists():
            raise FileNotFoundError(f"{run_dir / name} not found: is {run_dir} a finished `warp-sro fetch` run folder?")
    s = read_weights(run_dir / "sf.pt")
    c = _config_of(sfm.SFConfig, s, run_dir / "sf.pt")
    if not isinstance(s["state_dict"].get("obs_mean"), torch.Tensor) or s["state_dict"]["obs_mean"].ndim != 1:
        raise files.DamagedFile(f"{run_dir / 'sf.pt'}: no observation statistics (obs_mean) in its weights; rerun "
                                f"`warp-sro fetch --force --out {run_dir}` to write it again")
    obs_dim = s["state_dict"]["obs_mean"].shape[0]
    sf = sfm.SuccessorFeatures(obs_dim, c.feature_dim, c.hidden, c.phi_kind, sfm.INPUTS[c.phi_inputs])
    _load_state(sf, s, run_dir / "sf.pt")
    o = read_weights(run_dir / "options.pt")
    pc = _config_of(ppo.PPOConfig, o, run_dir / "options.pt")
    policy = ppo.OptionPolicy(torch.zeros(obs_dim), torch.ones(obs_dim), int(o["k"]), pc.hidden, pc.init_log_std)
    _load_state(policy, o, run_dir / "options.pt")
    sf, policy = sf.to(device).eval(), policy.to(device).eval()
    return sf, policy, ppo.OptionReward(sf, o["psi_centres"], o["reward_scale"])


# ---------------------------------------------------------------- summary


def summarise(cfg: Config, goals, option, traj, end_cluster, sf_hist, hist, env_sps, ppo_s) -> dict:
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
        "psi_centre_norms": np.linalg.norm(np.asarray(goals.psi_centres, dtype=np.float64), axis=1),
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


def headline(summary: dict) -> dict:
    """A sweep's results.csv column of a fetch run: whether the options end mostly in their own
    cluster (in successor-feature space)."""
    return {"options_mostly_in_own_cluster": summary.get("options_mostly_in_own_cluster_psi")}


# ---------------------------------------------------------------- what warp-sro compare reports of a run


def numbers_of(s: dict):
    """The shares of roll-outs and of options ending in their own cluster (of the k options)."""
    k = len(s.get("options") or []) or float("nan")

    def share(key):
        v = s.get(key)
        return [float(v) / k] if isinstance(v, (int, float)) and k == k else []

    yield "", "", {"rollouts_own_cluster_psi": numbers.per_seed(s.get("confusion_diagonal_fraction")),
                   "rollouts_nearest_own_centre_ee": numbers.per_seed(s.get("confusion_ee_diagonal_fraction")),
                   "options_own_cluster_psi": share("options_mostly_in_own_cluster_psi"),
                   "reward_peak_own_centre": share("options_whose_reward_peaks_nearest_own_centre")}


COMPARE = numbers.Rule(numbers_of, {
    "rollouts_own_cluster_psi": "roll-outs in own cluster (psi)",
    "rollouts_nearest_own_centre_ee": "roll-outs nearest own centre (position)",
    "options_own_cluster_psi": "options mostly in own cluster (psi)",
    "reward_peak_own_centre": "reward peaks nearest own centre"},
    item_title="", per_seed=False, note="One value per run: shares of the option roll-outs, and of the options.")


JOB = Job(name="fetch", compare=COMPARE, config=Config, prepare=prepare, execute=execute, out=OUT,
          outputs=("summary.json", "sf.pt", "options.pt"), aliases=ALIASES, headline=headline,
          cannot_redraw="a fetch run's figures are drawn from the sampled end-effector positions and the option "
                        "roll-outs, which the run does not save; rerun it to redraw them")
