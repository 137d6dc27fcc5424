"""Successor features, sub-goals and PPO of the fetch stage against NumPy references, and one tiny
`warp-sro fetch` run end to end."""

import json

import numpy as np
import pytest
import torch

from reference import fetch_reference as ref
from warp_sro.fetch import ppo, sf as sfm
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


def test_fetch_command_writes_its_outputs_and_weights_load_back(tmp_path):
    """A tiny `warp-sro fetch` run on the CPU: every promised file, a summary whose confusion table
    counts every roll-out, and sf.pt / options.pt that load back (on the CPU) into the same networks."""
    pytest.importorskip("mujoco_warp")
    from warp_sro.cli import main
    from warp_sro.fetch.cli import load_run, save_options, save_sf

    out = tmp_path / "fetch"
    argv = ["fetch", "--worlds", "10", "--k", "2", "--sf-steps", "6", "--sf-updates", "60", "--psi-samples", "40",
            "--ppo-steps", "50", "--horizon", "5", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    for name in ("config.json", "sf.pt", "options.pt", "clusters.png", "option_trajectories.png", "summary.json", "run.rrd"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    confusion = np.array(summary["confusion_options_x_end_cluster"])
    assert confusion.shape == (2, 2) and confusion.sum() == 10  # every world's roll-out, one option each
    assert sum(summary["cluster_sizes"]) == 40
    assert all(o["reward_peak_nearest_centre"] in (0, 1) for o in summary["options"])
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
