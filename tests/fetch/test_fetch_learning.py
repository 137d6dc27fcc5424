"""Successor features, sub-goals and PPO of the fetch stage against NumPy references, the `warp-sro
fetch` job's config (flags, aliases, validation before anything is written), and one tiny run end to end."""

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch
from reference import fetch_reference as ref

from warp_sro.fetch import ppo
from warp_sro.fetch import sf as sfm
from warp_sro.fetch.subgoals import find_subgoals

torch.set_num_threads(1)  # tiny networks: extra threads only contend on shared CPUs


def _np_mlp(layers, x, acts):
    for (w, b), act in zip(layers, acts):
        x = x @ w.T + b
        x = np.tanh(x) if act else x
    return x


def _weights(seq):
    lin = [m for m in seq if isinstance(m, torch.nn.Linear)]
    return [(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in lin]


def _np_softmax(x):
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


@pytest.mark.parametrize("kind, n_inputs", [("tanh", 3), ("tanh", None), ("soft", 3)])
def test_td_target_and_option_reward_match_hand_computation(rng, kind, n_inputs):
    torch.manual_seed(0)
    net = sfm.SuccessorFeatures(10, 6, 16, kind, n_inputs)
    target = sfm.SuccessorFeatures(10, 6, 16, kind, n_inputs)  # different weights: the target network
    obs = torch.as_tensor(rng.normal(size=(32, 10)), dtype=torch.float32)
    nxt = torch.as_tensor(rng.normal(size=(32, 10)), dtype=torch.float32)
    net.set_normaliser(obs)
    target.load_state_dict({**target.state_dict(), "obs_mean": net.obs_mean, "obs_std": net.obs_std})
    mean, std = net.obs_mean.double().numpy(), net.obs_std.double().numpy()

    k = 10 if n_inputs is None else n_inputs  # phi reads the first k observation entries

    def phi_np(m, o):
        x = (o[:, :k] - mean[:k]) / std[:k]
        if kind == "tanh":
            return _np_mlp(_weights(m.phi_net), x, [True, True])
        return _np_softmax(_np_mlp(_weights(m.phi_net), x, [True, True, False]))  # soft aggregation

    o, n = obs.double().numpy(), nxt.double().numpy()
    psi_next = _np_mlp(_weights(target.psi_net), phi_np(target, n), [True, False])
    y = sfm.td_target(target, net.phi(obs), nxt, 0.99)
    np.testing.assert_allclose(y.numpy(), ref.sf_td_target(phi_np(net, o), psi_next, 0.99), rtol=1e-5, atol=1e-5)
    if n_inputs == 3:  # phi of the gripper position only: velocities and fingers do not reach it
        moved = obs.clone()
        moved[:, 3:] += torch.as_tensor(rng.normal(size=(32, 7)), dtype=torch.float32)
        torch.testing.assert_close(net.phi(moved), net.phi(obs), rtol=0, atol=0)
    # option reward psi_g . (phi(s') - phi(s)), then clip(r / scale, -1, 1)
    centres = rng.normal(size=(3, 6)).astype(np.float32)
    reward = ppo.OptionReward(net, centres, scale=[0.5, 1.0, 2.0])
    option = torch.as_tensor(np.arange(32) % 3)
    raw = (centres[option.numpy()] * (phi_np(net, n) - phi_np(net, o))).sum(-1)
    np.testing.assert_allclose(reward.raw(obs, nxt, option).numpy(), raw, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(reward(obs, nxt, option).numpy(),
                               np.clip(raw / np.array([0.5, 1.0, 2.0])[option.numpy()], -1, 1), rtol=1e-4, atol=1e-5)


def _random_walk(rng, n=4096):
    """Transitions of a bounded 3-D random walk shaped like Fetch-Reach observations."""
    pos = rng.uniform(-0.15, 0.15, size=(n, 3)) + np.array([1.34, 0.75, 0.53])
    step = 0.03 * rng.uniform(-1, 1, size=(n, 3))
    nxt_pos = np.clip(pos + step, 1.34 - 0.15 + np.array([0, -0.59, -0.81]), None)
    def obs(p, v):
        return np.concatenate([p, np.zeros((n, 2)), v, 1e-6 * rng.normal(size=(n, 2))], 1)
    return {"obs": torch.as_tensor(obs(pos, step), dtype=torch.float32),
            "next_obs": torch.as_tensor(obs(nxt_pos, step), dtype=torch.float32)}


# Bounds of the collapse test; measured with phi reading the position (the default): linear
# read-out residual (fraction of position variance) 0.10 soft, 0.005 tanh; soft phi: mean largest
# entry 0.71, cell spread 0.51 of the walk's, all 8 cells used.
RESID_MAX = {"soft": 0.2, "tanh": 0.1}
SOFT_MAX_MEAN = 0.6
CELL_SPREAD = 0.65


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["soft", "tanh"])
def test_phi_does_not_collapse_and_td_does_not_train_phi(rng, kind):
    data = _random_walk(rng)
    cfg = sfm.SFConfig(feature_dim=8, hidden=32, updates=600, batch_size=128, target_update=100, phi_kind=kind)
    sf, hist = sfm.train_sf(data, cfg, seed=0)
    with torch.no_grad():
        phi = sf.phi(data["obs"][:1024])
        pos = data["obs"][:1024, :3]
    # informative features: they vary across states and a linear read-out recovers the position
    assert phi.std(0).max() > 0.2
    X = torch.cat([phi, torch.ones(len(phi), 1)], 1).double()
    coef = torch.linalg.lstsq(X, pos.double()).solution
    resid = (X @ coef - pos.double()).pow(2).mean(0) / pos.double().var(0)
    assert resid.max() < RESID_MAX[kind], resid
    assert hist["recon"][-1][1] < 0.25 * hist["recon"][0][1]
    if kind == "soft":
        # a soft state aggregation: rows are distributions, mostly on one cell, cells are used, and
        # each cell is a compact region of positions (smaller spread than the whole walk's)
        assert phi.min() >= 0 and torch.allclose(phi.sum(-1), torch.ones(len(phi)), atol=1e-5)
        assert phi.max(-1).values.mean() > SOFT_MAX_MEAN
        cell = phi.argmax(-1)
        used = [c for c in range(8) if (cell == c).sum() >= 20]
        assert len(used) >= 4, torch.bincount(cell, minlength=8)
        spread = np.mean([pos[cell == c].std(0).mean().item() for c in used])
        assert spread < CELL_SPREAD * pos.std(0).mean().item(), spread
    # the TD loss reaches the psi head only: phi = 0 is never a direction it pushes
    sf.zero_grad()
    target = sfm.SuccessorFeatures(10, 8, 32, kind, 3)
    td, _, _ = sfm.sf_losses(sf, target, data["obs"][:64], data["next_obs"][:64], 0.99)
    td.backward()
    assert all(p.grad is None or not p.grad.any() for p in sf.phi_net.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in sf.psi_net.parameters())


def test_gae_matches_reference(rng):
    T, N = 7, 5
    r, v, nv = rng.normal(size=(3, T, N))
    dones = rng.uniform(size=(T, N)) < 0.3
    adv, ret = ppo.gae(*(torch.as_tensor(a) for a in (r, v, nv, dones)), gamma=0.97, lam=0.9)
    adv_ref, ret_ref = ref.gae(r, v, nv, dones.astype(float), 0.97, 0.9)
    np.testing.assert_allclose(adv.numpy(), adv_ref, rtol=1e-10)
    np.testing.assert_allclose(ret.numpy(), ret_ref, rtol=1e-10)


def test_clipped_loss_matches_reference(rng):
    lp_old = rng.normal(size=200)
    lp_new = lp_old + rng.normal(scale=0.5, size=200)  # many ratios outside [0.8, 1.2]
    adv = rng.normal(size=200)
    loss = ppo.clipped_loss(*(torch.as_tensor(a) for a in (lp_new, lp_old, adv)), clip=0.2)
    np.testing.assert_allclose(float(loss), ref.ppo_clip_loss(lp_new, lp_old, adv, 0.2), rtol=1e-12)
    # clipped samples carry no gradient: d loss / d logp_new = 0 where the clip is active
    lp = torch.as_tensor(lp_new, dtype=torch.float64).requires_grad_()
    ppo.clipped_loss(lp, torch.as_tensor(lp_old), torch.as_tensor(adv), 0.2).backward()
    ratio = np.exp(lp_new - lp_old)
    active = ((adv > 0) & (ratio > 1.2)) | ((adv < 0) & (ratio < 0.8))
    assert active.sum() > 10
    np.testing.assert_array_equal(lp.grad.numpy()[active], 0.0)
    assert np.all(lp.grad.numpy()[~active] != 0.0)


class _FakeSF:
    """psi(s) = 10 * end-effector position: clusters of psi are clusters of positions."""

    def psi(self, obs):
        return 10.0 * obs[:, :3]

    def phi(self, obs):
        return obs[:, :3]


def test_subgoals_cluster_separable_psi(rng):
    centres = np.array([[1.2, 0.6, 0.4], [1.5, 0.9, 0.4], [1.3, 0.7, 0.7]])
    blob = np.repeat(np.arange(3), 100)
    ee = centres[blob] + 0.01 * rng.normal(size=(300, 3))
    obs = torch.as_tensor(np.concatenate([ee, np.zeros((300, 7))], 1), dtype=torch.float32)
    g = find_subgoals(_FakeSF(), obs, k=3, samples=300, seed=0)
    assert sorted(g.sizes.tolist()) == [100, 100, 100]
    # each k-means cluster is exactly one blob, and its mean end-effector position is the blob's
    perm = torch.randperm(300, generator=torch.Generator().manual_seed(0)).numpy()
    for c in range(3):
        members = blob[perm][g.labels == c]
        assert len(set(members.tolist())) == 1
        np.testing.assert_allclose(g.ee_centres[c], centres[members[0]], atol=0.005)
        np.testing.assert_allclose(g.psi_centres[c], 10 * g.ee_centres[c], atol=1e-3)


def test_reward_peaks_find_the_argmax_of_the_potential(rng):
    from warp_sro.fetch.subgoals import reward_peaks

    phi = rng.normal(size=(50, 4))
    centres = rng.normal(size=(3, 4))
    ee = rng.normal(size=(50, 3))
    peak_ee, peak = reward_peaks(phi, centres, ee)
    for g in range(3):
        u = [float(phi[i] @ centres[g]) for i in range(50)]  # U_g(s) = psi_g . phi(s), state by state
        assert peak[g] == pytest.approx(max(u))
        np.testing.assert_array_equal(peak_ee[g], ee[int(np.argmax(u))])


# ---------------------------------------------------------------- the job's config


def test_fetch_config_composes_the_stage_configs_with_the_earlier_defaults():
    from warp_sro.jobs.fetch import Config

    c = Config()
    # the earlier FetchRunConfig's defaults, each now defined once in its stage config
    assert (c.worlds, c.sf_steps, c.psi_samples, c.k, c.ppo_steps, c.seed, c.device) == \
        (128, 80, 4096, 5, 25600, 0, "cpu")
    assert c.sf == sfm.SFConfig() and c.ppo == ppo.PPOConfig()
    assert (c.sf.updates, c.sf.feature_dim, c.sf.hidden, c.sf.phi_kind, c.sf.phi_inputs, c.sf.aggregation_weight,
            c.sf.target_update, c.sf.gamma) == (3000, 10, 64, "tanh", "position", 0.5, 250, 0.99)
    assert (c.ppo.horizon, c.ppo.steps_per_iteration, c.ppo.reward_scale) == (25, 25, None)
    assert c.iterations == 8  # 25,600 steps / (128 worlds x 25 steps)
    names = {f.name for f in dataclasses.fields(Config)}
    assert names == {"worlds", "sf_steps", "psi_samples", "k", "ppo_steps", "seed", "device", "sf", "ppo"}


def test_fetch_earlier_flag_names_still_work():
    from warp_sro.cli import parse

    cfg, opts = parse("fetch", ["--worlds", "16", "--sf-steps", "3", "--sf-updates", "7", "--feature-dim", "4",
                                "--hidden", "9", "--phi", "soft", "--phi-inputs", "all", "--aggregation-weight", "0.1",
                                "--sf-target-update", "11", "--gamma=0.9", "--horizon", "6", "--reward-scale", "2",
                                "--k", "3", "--psi-samples", "50", "--ppo-steps", "99", "--seed", "4", "--no-rrd"])
    assert (cfg.worlds, cfg.sf_steps, cfg.k, cfg.psi_samples, cfg.ppo_steps, cfg.seed) == (16, 3, 3, 50, 99, 4)
    assert cfg.sf == sfm.SFConfig(updates=7, feature_dim=4, hidden=9, phi_kind="soft", phi_inputs="all",
                                  aggregation_weight=0.1, target_update=11, gamma=0.9)
    assert cfg.ppo == ppo.PPOConfig(horizon=6, reward_scale=2.0)
    assert cfg.ppo.steps_per_iteration == 6  # rollout None: one episode per world per iteration, as before
    assert opts.rrd is False
    cfg, _ = parse("fetch", ["--sf.updates", "5", "--ppo.reward-scale", "None", "--ppo.rollout", "10"])
    assert cfg.sf.updates == 5 and cfg.ppo.reward_scale is None and cfg.ppo.steps_per_iteration == 10


@pytest.mark.parametrize("args, field", [
    (["--ppo-steps", "0"], "ppo_steps"),  # ran one iteration (worlds x horizon steps) before
    (["--reward-scale", "-1"], "ppo.reward_scale"),  # counted as "calibrated" before
    (["--reward-scale", "0"], "ppo.reward_scale"),  # "calibrated" in earlier versions: now None
    (["--sf-steps", "0"], "sf_steps"),  # failed inside torch.cat after the env compiled
    (["--sf-updates", "0"], "sf.updates"),  # IndexError after writing sf.pt
    (["--worlds", "4", "--k", "5"], "worlds"),
    (["--worlds", "0"], "worlds"),
    (["--k", "0"], "k"),
    (["--psi-samples", "3"], "psi_samples"),
    (["--seed", "-1"], "seed"),
    (["--seed", "2147483647"], "seed"),
    (["--gamma", "1.0"], "sf.gamma"),
    (["--phi", "relu"], "sf.phi_kind"),
    (["--phi-inputs", "velocity"], "sf.phi_inputs"),
    (["--sf-target-update", "0"], "sf.target_update"),
    (["--aggregation-weight", "-0.5"], "sf.aggregation_weight"),
    (["--sf.lr", "0"], "sf.lr"),
    (["--sf.batch-size", "0"], "sf.batch_size"),
    (["--feature-dim", "0"], "sf.feature_dim"),
    (["--horizon", "0"], "ppo.horizon"),
    (["--ppo.rollout", "0"], "ppo.rollout"),
    (["--ppo.epochs", "0"], "ppo.epochs"),
    (["--ppo.clip", "1.5"], "ppo.clip"),
    (["--ppo.lam", "nan"], "ppo.lam"),
    (["--ppo.lr", "-1e-3"], "ppo.lr"),
    (["--device", "tpu"], "device"),
])
def test_fetch_bad_settings_are_refused_before_anything_is_written(tmp_path, capsys, monkeypatch, args, field):
    """Each bad setting is refused by name, with its value and what is allowed, before the run folder
    exists and before anything is simulated."""
    from warp_sro.cli import main
    from warp_sro.jobs import fetch

    def must_not_run(*a, **k):
        raise AssertionError("execute ran: the refusal came too late")

    monkeypatch.setattr(fetch, "execute", must_not_run)
    out = tmp_path / "fetch"
    assert main(["fetch", *args, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    # a choice outside a Literal's is refused by the parser, naming the flag and the choices
    choice = f"for argument '--{field.replace('_', '-')}'. Expected one of"
    assert f"error: {field} = " in err or (field == "device" and "device 'tpu'" in err) or choice in " ".join(err.split()), err
    assert not (out / "config.json").exists() and not out.exists()


def test_fetch_config_validate_names_the_field():
    from warp_sro.base.config import ConfigError
    from warp_sro.jobs.fetch import Config, prepare

    with pytest.raises(ConfigError, match=r"ppo_steps = 0: must be an integer >= 1") as err:
        Config(ppo_steps=0).validate()
    assert err.value.field == "ppo_steps"
    with pytest.raises(ConfigError, match=r"ppo.reward_scale = -1"):
        Config(ppo=ppo.PPOConfig(reward_scale=-1.0)).validate()
    with pytest.raises(ConfigError, match=r"worlds = 4: must be >= k \(5\)"):
        Config(worlds=4).validate()
    with pytest.raises(ConfigError, match=r"sf.updates = 0"):
        sfm.train_sf({"obs": torch.zeros(4, 10), "next_obs": torch.zeros(4, 10)}, sfm.SFConfig(updates=0))
    # prepare resolves ppo.rollout (None: the horizon) so config.json records the number run
    p = prepare(Config(ppo=ppo.PPOConfig(horizon=7)))
    assert p.cfg.ppo.rollout == 7 and p.device == "cpu" and p.cfg.ppo.reward_scale is None


# ---------------------------------------------------------------- end to end


@pytest.mark.slow
def test_fetch_command_writes_its_outputs_and_weights_load_back(tmp_path):
    """A tiny `warp-sro fetch` run on the CPU (earlier flag names): every promised file, config.json
    in the jobs' layout, metrics.csv with every logged scalar, a summary whose confusion table counts
    every roll-out, and sf.pt / options.pt that load back (on the CPU) into the same networks."""
    pytest.importorskip("mujoco_warp")
    from warp_sro.cli import main
    from warp_sro.jobs.fetch import load_run, save_options, save_sf

    out = tmp_path / "fetch"
    argv = ["fetch", "--worlds", "10", "--k", "2", "--sf-steps", "6", "--sf-updates", "60", "--psi-samples", "40",
            "--ppo-steps", "50", "--horizon", "5", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    for name in ("config.json", "status.json", "sf.pt", "options.pt", "clusters.png", "option_trajectories.png",
                 "summary.json", "metrics.csv", "run.rrd"):
        assert (out / name).stat().st_size > 0, name
    record = json.loads((out / "config.json").read_text())
    assert record["job"] == "fetch" and record["device"] == "cpu"
    c = record["config"]
    assert (c["worlds"], c["k"], c["sf"]["updates"], c["ppo"]["horizon"], c["ppo"]["rollout"]) == (10, 2, 60, 5, 5)
    assert c["ppo"]["reward_scale"] is None
    assert json.loads((out / "status.json").read_text())["state"] == "complete"
    summary = json.loads((out / "summary.json").read_text())
    confusion = np.array(summary["confusion_options_x_end_cluster"])
    assert confusion.shape == (2, 2) and confusion.sum() == 10  # every world's roll-out, one option each
    assert sum(summary["cluster_sizes"]) == 40
    assert all(o["reward_peak_nearest_centre"] in (0, 1) for o in summary["options"])
    assert summary["ppo_env_steps"] == 50  # one iteration of 10 worlds x 5 steps
    # the study reads a real summary (its test fixture is hand-made): per seed the headline of k,
    # the PPO reward of the last iteration per option
    from warp_sro.analysis import study_fetch
    seed = study_fetch.fetch_seed(summary, 2)
    assert seed["k"] == 2 and seed["own_cluster_psi"] == summary["options_mostly_in_own_cluster_psi"]
    last = summary["ppo_reward_first_last"][1]
    assert seed["numbers"]["PPO reward (last, lowest option)"] == pytest.approx(min(last))
    # metrics.csv: every scalar of the recording (SF losses every 50 updates and at the last,
    # PPO losses and each option's mean reward per iteration)
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    got = {(r["phase"], int(r["step"]), r["name"]) for r in rows}
    assert all(np.isfinite(float(r["value"])) for r in rows)
    want = {("sf_update", i, f"fetch/loss/{n}") for i in (0, 50, 59) for n in ("sf_td", "sf_recon")}
    want |= {("ppo_iteration", 0, f"fetch/loss/{n}") for n in ("ppo_policy", "ppo_value", "option_reward/0",
                                                                "option_reward/1")}
    assert got == want and len(rows) == len(want)
    _, policy, reward = load_run(out)
    assert reward.centres.shape == (2, 10) and policy.k == 2
    # save -> load gives the same networks (weights saved on the CPU)
    sfc, pc = sfm.SFConfig(feature_dim=6, hidden=16, phi_kind="soft", phi_inputs="all"), ppo.PPOConfig(hidden=8)
    torch.manual_seed(0)
    sf = sfm.SuccessorFeatures(10, 6, 16, "soft", None)
    sf.set_normaliser(torch.randn(50, 10) * 0.2 + 1.0)
    policy = ppo.OptionPolicy(sf.obs_mean, sf.obs_std, 3, pc.hidden, pc.init_log_std)
    reward = ppo.OptionReward(sf, torch.randn(3, 6).numpy(), scale=[0.5, 1.0, 2.0])
    save_sf(out / "sf.pt", sf, sfc)
    save_options(out / "options.pt", policy, pc, reward)
    sf2, policy2, reward2 = load_run(out)
    obs, nxt = torch.randn(7, 10) * 0.2 + 1.0, torch.randn(7, 10) * 0.2 + 1.0
    option = torch.tensor([0, 1, 2, 0, 1, 2, 0])
    with torch.no_grad():
        torch.testing.assert_close(sf2.psi(obs), sf.psi(obs), rtol=0, atol=0)
        torch.testing.assert_close(reward2(obs, nxt, option), reward(obs, nxt, option), rtol=0, atol=0)
        torch.testing.assert_close(policy2.dist(obs, option).mean, policy.dist(obs, option).mean, rtol=0, atol=0)
        torch.testing.assert_close(policy2.value(obs, option), policy.value(obs, option), rtol=0, atol=0)
    with pytest.raises(FileNotFoundError, match="finished `warp-sro fetch` run"):
        load_run(tmp_path)
    assert main(argv) == 2  # the folder holds a run: --force is needed to overwrite it


def test_fetch_interrupt_stops_at_a_safe_point(tmp_path, monkeypatch, capsys):
    """SIGINT during the random-policy transitions stops the run after them: status.json says
    interrupted, nothing of the later phases is written, and the message says to rerun with --force."""
    pytest.importorskip("mujoco_warp")
    from warp_sro.cli import main
    from warp_sro.runs import interrupts

    collect = sfm.collect_random

    def collect_then_interrupt(*a, **k):
        result = collect(*a, **k)
        interrupts.STOP.request("SIGINT")  # as the SIGINT handler does
        return result

    monkeypatch.setattr(sfm, "collect_random", collect_then_interrupt)
    out = tmp_path / "fetch"
    assert main(["fetch", "--worlds", "4", "--k", "2", "--sf-steps", "2", "--sf-updates", "5", "--psi-samples", "8",
                 "--ppo-steps", "8", "--horizon", "2", "--no-rrd", "--out", str(out), "--quiet"]) == 130
    assert "stopped by SIGINT after the random-policy transitions" in capsys.readouterr().err
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "interrupted" and "--force" in status["reason"]
    assert (out / "config.json").exists() and not (out / "sf.pt").exists() and not (out / "summary.json").exists()


@pytest.mark.slow
def test_fetch_fixed_reward_scale_without_recording(tmp_path):
    """--ppo.reward-scale 0.5: every option's reward is scaled by 0.5 (no calibration); --no-rrd
    writes no run.rrd, and metrics.csv still has every number."""
    pytest.importorskip("mujoco_warp")
    from warp_sro.cli import main

    out = tmp_path / "fetch"
    assert main(["fetch", "--worlds", "6", "--k", "3", "--sf-steps", "3", "--sf.updates", "10", "--psi-samples", "18",
                 "--ppo-steps", "12", "--ppo.horizon", "2", "--ppo.reward-scale", "0.5", "--no-rrd", "--out", str(out),
                 "--quiet"]) == 0
    assert not (out / "run.rrd").exists()
    o = torch.load(out / "options.pt", weights_only=True)  # only weights: tensors, numbers, strings
    np.testing.assert_array_equal(o["reward_scale"], [0.5, 0.5, 0.5])
    assert o["config"]["reward_scale"] == 0.5 and o["config"]["rollout"] == 2
    names = {r["name"] for r in csv.DictReader((out / "metrics.csv").open())}
    assert {"fetch/loss/sf_td", "fetch/loss/ppo_policy", "fetch/loss/option_reward/2"} <= names


class _RunsCode:
    """A pickled object whose unpickling runs a shell command (here: creating a marker file)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        import os

        return os.system, (f"touch '{self.marker}'",)


def _tiny_weights(folder):
    from warp_sro.jobs.fetch import save_options, save_sf

    sf = sfm.SuccessorFeatures(10, 4, 8, "tanh", sfm.INPUTS["position"])
    policy = ppo.OptionPolicy(sf.obs_mean, sf.obs_std, 2, 8)
    save_sf(folder / "sf.pt", sf, sfm.SFConfig(feature_dim=4, hidden=8))
    save_options(folder / "options.pt", policy, ppo.PPOConfig(hidden=8), ppo.OptionReward(sf, np.ones((2, 4))))


@pytest.mark.parametrize("name", ["sf.pt", "options.pt"])
def test_load_run_refuses_a_weights_file_that_would_run_code(tmp_path, name):
    """A crafted sf.pt / options.pt (a pickle whose object runs os.system when unpickled) is refused
    unread by load_run with a message that says why and how to rewrite it; the command never runs."""
    import pickle

    from warp_sro.jobs.fetch import load_run
    from warp_sro.runs.files import DamagedFile

    live = tmp_path / "live"
    pickle.loads(pickle.dumps(_RunsCode(live), protocol=2))  # the payload is real: unpickled, it runs
    assert live.exists()
    run = tmp_path / "run"
    run.mkdir()
    _tiny_weights(run)
    load_run(run)  # the folder's real weights load
    marker = tmp_path / "marker"
    (run / name).write_bytes(pickle.dumps({"state_dict": _RunsCode(marker), "config": {}}, protocol=2))
    with pytest.raises(DamagedFile) as err:
        load_run(run)
    msg = str(err.value)
    assert f"{run / name} holds more than weights" in msg and "could run code" in msg
    assert f"warp-sro fetch --force --out {run}" in msg and "weights_only" not in msg
    assert not marker.exists() and "GLOBAL posix.system" in msg


def test_weights_files_hold_only_tensors_and_plain_values(tmp_path):
    """sf.pt and options.pt load with torch.load(weights_only=True): state dicts, config fields and
    the option reward's centres and scales as tensors; a file of another kind is a DamagedFile."""
    from warp_sro.jobs.fetch import load_run
    from warp_sro.runs.files import DamagedFile

    _tiny_weights(tmp_path)
    o = torch.load(tmp_path / "options.pt", weights_only=True)
    assert isinstance(o["psi_centres"], torch.Tensor) and o["psi_centres"].shape == (2, 4)
    assert isinstance(o["reward_scale"], torch.Tensor) and o["k"] == 2 and o["config"]["hidden"] == 8
    s = torch.load(tmp_path / "sf.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in s["state_dict"].values())
    (tmp_path / "sf.pt").write_bytes(b"not a weights file")
    with pytest.raises(DamagedFile, match=r"sf.pt is damaged .*--force"):
        load_run(tmp_path)
    torch.save({"config": {}}, tmp_path / "sf.pt")
    with pytest.raises(DamagedFile, match="not a `warp-sro fetch` weights file \\(no state_dict\\)"):
        load_run(tmp_path)
