import numpy as np
import pytest
import warp as wp
from reference import tabular as ref

from warp_sro.base import memory
from warp_sro.kernels import schedule as ks
from warp_sro.kernels import sr as ksr
from warp_sro.tabular import gridworld, sr


def _td_walk(device, world, state, rngs, psi, t0, nstep, wpt, gamma=0.9, a0=0.3, a1=0.05, ntotal=40):
    d = device
    s_out = wp.full(state.shape, -1, dtype=wp.int32, device=d)
    r_out = wp.zeros(state.shape, dtype=wp.uint32, device=d)
    sr_arr = wp.array(psi, dtype=float, device=d)
    groups = -(-state.shape[1] // wpt)
    wp.launch(ksr._sr_td_walk, dim=(state.shape[0], groups, world.nstate),
              inputs=[world.device_table(d), wp.array(state, dtype=wp.int32, device=d),
                      wp.array(rngs.astype(np.uint32), dtype=wp.uint32, device=d),
                      wp.array([t0], dtype=wp.int32, device=d), nstep, wpt, gamma, a0, a1, ntotal],
              outputs=[sr_arr, s_out, r_out], device=d)
    return sr_arr.numpy(), s_out.numpy(), r_out.numpy().astype(np.uint64)


def test_td_walk_kernel_matches_reference(device, rng):
    world = gridworld.load("grid-2")
    state = rng.integers(0, world.nstate, (2, 5)).astype(np.int32)
    rngs = ref.init_rng(int(rng.integers(1 << 30)), 10).reshape(2, 5)
    psi = rng.random((2, world.nstate, world.nstate)).astype(np.float32)
    got = _td_walk(device, world, state, rngs, psi, t0=3, nstep=7, wpt=5)
    want = ref.sr_td_walk(world.next_state, state, rngs, psi, 3, 7, 0.9, 0.3, 0.05, 40, 5)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_array_equal(got[2], want[2])


def test_td_walk_one_walker_per_thread(device, rng):
    # Walkers in groups of one (the CUDA layout); with one walker per world there is nothing to race.
    world = gridworld.load("grid-1")
    state = rng.integers(0, world.nstate, (3, 1)).astype(np.int32)
    rngs = ref.init_rng(5, 3).reshape(3, 1)
    psi = rng.random((3, world.nstate, world.nstate)).astype(np.float32)
    got = _td_walk(device, world, state, rngs, psi, t0=0, nstep=4, wpt=1)
    want = ref.sr_td_walk(world.next_state, state, rngs, psi, 0, 4, 0.9, 0.3, 0.05, 40, 1)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-5, atol=1e-6)


def test_counter_kernel(device):
    step = wp.array([5], dtype=wp.int32, device=device)
    wp.launch(ks.advance_counter, dim=1, inputs=[7], outputs=[step], device=device)
    assert step.numpy()[0] == 12


def test_exact_sr_is_fixed_point():
    world = gridworld.load("grid-1")
    psi = sr.exact_sr(world, 0.9)
    P = world.transition_matrix()
    # psi = I + gamma P psi
    np.testing.assert_allclose(psi, np.eye(world.nstate) + 0.9 * P @ psi, atol=1e-10)


def test_learnt_sr_converges_to_exact(device):
    world = gridworld.load("grid-1")
    exact = sr.exact_sr(world, 0.95)
    errs = [sr.sr_error(sr.learn_sr(world, sr.SRConfig(updates=n), seed=1, device=device, progress=False).numpy(),
                        exact)[0] for n in (20_000, 100_000, 1_000_000)]
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[2] < 0.05, errs


def test_sr_batched_worlds_are_independent(device):
    world = gridworld.load("grid-2")
    cfg = sr.SRConfig(updates=20_000, walkers=8)
    psi = sr.learn_sr(world, cfg, nworld=3, seed=4, device=device, progress=False).numpy()
    assert psi.shape == (3, world.nstate, world.nstate) and np.isfinite(psi).all()
    assert not np.allclose(psi[0], psi[1])  # different walks
    exact = sr.exact_sr(world, cfg.gamma)
    assert (sr.sr_error(psi, exact) < 0.5).all()


def test_sr_logging_and_remainder_steps(device):
    world = gridworld.load("grid-1")
    cfg = sr.SRConfig(updates=64 * 300, walkers=64)  # 300 steps: not a multiple of a launch block
    logged = []
    learner = sr.SRLearner(world, cfg, device=device)
    learner.run(cfg.steps, on_chunk=lambda step: logged.append(step), progress=False, log_every=64)
    assert logged[-1] == 300 and learner.step.numpy()[0] == 300


@pytest.mark.parametrize("bad", [dict(gamma=1.0), dict(alpha=0.0), dict(updates=0), dict(walkers=0)])
def test_sr_config_errors(bad):
    with pytest.raises(ValueError):
        sr.SRConfig(**bad).validate()


def test_random_walk_record_kernel(device, rng):
    from conftest import poison

    from warp_sro.kernels import grid as kgrid

    world = gridworld.load("grid-2")
    s0 = rng.integers(0, world.nstate, (2, 3)).astype(np.int32)
    r0 = ref.init_rng(21, 6).reshape(2, 3)
    state = wp.array(s0, dtype=wp.int32, device=device)
    rngs = wp.array(r0.astype(np.uint32), dtype=wp.uint32, device=device)
    path = poison(wp.empty((2, 5 * 3), dtype=wp.int32, device=device))
    wp.launch(kgrid.random_walk_record, dim=(2, 3), inputs=[world.device_table(device), 4],
              outputs=[state, rngs, path], device=device)
    st = ref.Stream(r0.reshape(-1))
    s = s0.reshape(-1).copy()
    want = [s.copy()]
    for _ in range(4):
        s = world.next_state[s, st.randi(0, 5)]
        want.append(s.copy())
    want = np.stack(want).reshape(5, 2, 3).transpose(1, 0, 2).reshape(2, 15)
    np.testing.assert_array_equal(path.numpy(), want)
    np.testing.assert_array_equal(state.numpy().reshape(-1), s)


def test_replay_layout_matches_reference(device):
    world = gridworld.load("grid-1")
    cfg = sr.SRConfig(updates=4 * 70, walkers=4, alpha=0.3, alpha_final=0.05)
    learner = sr.SRLearner(world, cfg, nworld=2, seed=5, device=device, layout="replay", steps_per_launch=16)
    s0 = learner.state.numpy().copy()
    r0 = learner._rng[0].numpy().astype(np.uint64)
    learner.run(cfg.steps, progress=False)
    want, s_end = ref.sr_replay_learner(world.next_state, s0, r0, cfg.steps, 16, cfg.gamma, 0.3, 0.05, cfg.steps,
                                        world.nstate)
    np.testing.assert_allclose(learner.sr.numpy(), want, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(learner.state.numpy(), s_end)


def test_memory_check_asks_the_gpu_only_about_a_large_sr(monkeypatch):
    """The free-memory query of a GPU waits for the device: a small SR skips it, a large one is
    still refused with the GPU's free memory in the message (a stand-in GPU with 1 GiB free)."""
    from warp_sro.base.config import ConfigError

    class StandInGPU:
        is_cuda = True

        def __str__(self):
            return "cuda:9"

    asked = []
    monkeypatch.setattr(sr._device, "get", lambda device: StandInGPU())
    monkeypatch.setattr(memory, "host_available", lambda: asked.append("cpu") or 24 * 2**30)
    monkeypatch.setattr(memory, "device_available", lambda device: asked.append(str(device)) or 2**30)
    sr.check_memory(gridworld.load("grid-4"), 5, "cuda:9")  # 5 x 599^2 float32 = 7 MB
    assert asked == ["cpu"]
    with pytest.raises(ConfigError, match=r"10,000 states.*1\.0 GiB are free on cuda:9"):
        sr.check_memory(gridworld.load("open-100"), 5, "cuda:9")  # 5 x 10,000^2 float32 = 1.9 GiB
    assert asked == ["cpu", "cpu", "cuda:9"]


def test_the_whole_evaluation_is_checked_against_free_memory(monkeypatch):
    """Not the SR alone: the SMDP learners' arrays (methods x seeds x pairs learners x nstate x
    (5 + K) float32 Q values, and the rest) are estimated before anything is allocated, and a run
    that does not fit is refused with the estimate, the memory free and the setting to lower."""
    from warp_sro.base import memory
    from warp_sro.base.config import ConfigError
    from warp_sro.tabular.evaluate import EvaluateConfig

    monkeypatch.setattr(memory, "host_available", lambda: 100 * 2**20)
    world = gridworld.load("grid-1")
    EvaluateConfig(env="grid-1", pairs=200, seeds=2, evals=40).validate(world)  # 23 MiB: fits
    with pytest.raises(ConfigError) as err:
        EvaluateConfig(env="grid-1", pairs=2000, seeds=2, evals=40).validate(world)
    assert str(err.value) == (
        "pairs = 2000: the run needs about 228.0 MiB on cpu while the learners train (the checkpoints' copy of the "
        "learners 111.8 MiB; the learners' Q tables (6 methods x 2 seeds x 2,000 pairs = 24,000 learners x 121 "
        "states x (5 + 4) float32) 99.7 MiB; their visit counts and state 12.8 MiB), but 100.0 MiB are free there; "
        "lower --pairs (or --seeds, --methods)")
    # Q-learning alone has no options: K = 1 (5 + 1 Q values a state)
    with pytest.raises(ConfigError, match=r"1 methods x 2 seeds x 12,000 pairs = 24,000 learners x 121 states x "
                                          r"\(5 \+ 1\) float32\) 66\.5 MiB"):
        EvaluateConfig(env="grid-1", pairs=12000, seeds=2, evals=40, methods=("q",)).validate(world)


def test_the_issues_run_of_ten_million_pairs_is_refused_up_front(tmp_path, capsys):
    from warp_sro import cli

    out = tmp_path / "x"
    assert cli.main(["evaluate", "--env", "grid-1", "--pairs", "10000000", "--seeds", "5", "--steps", "400000",
                     "--evals", "40", "--checkpoint-every", "5", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("warp-sro evaluate: error: pairs = 10000000: the run needs about 2,782.8 GiB on cpu while "
                          "the learners train (") and err.endswith("are free there; lower --pairs (or --seeds, --methods)\n")
    assert not out.exists()


def test_the_evaluation_estimate_asks_the_gpu_only_about_a_large_run(monkeypatch):
    """On a GPU the device's arrays are checked against its free memory, the host's (the
    checkpoints' copy, the returns) against the host's, and the GPU is queried only above
    DEVICE_QUERY_ABOVE (a stand-in GPU with 1 GiB free)."""
    from warp_sro.base import memory
    from warp_sro.base.config import ConfigError
    from warp_sro.tabular.evaluate import METHODS, EvaluateConfig

    class StandInGPU:
        is_cuda = True

        def __str__(self):
            return "cuda:9"

    asked = []
    monkeypatch.setattr(memory._device, "get", lambda device: StandInGPU())
    monkeypatch.setattr(memory, "device_available", lambda device: asked.append(str(device)) or 2**30)
    monkeypatch.setattr(memory, "host_available", lambda: asked.append("host") or 64 * 2**30)
    small = EvaluateConfig(env="grid-1", pairs=500, seeds=5, device="cuda:9")  # 15,000 learners: 62 MiB of Q
    memory.check_evaluation(small, 121, METHODS, 4)
    assert asked == ["host"]  # the host's available memory is a file read; the GPU is not asked
    asked.clear()
    big = EvaluateConfig(env="grid-1", pairs=50_000, seeds=5, device="cuda:9")  # 1.5 million learners: 6.1 GiB of Q
    with pytest.raises(ConfigError, match=r"^pairs = 50000: the run needs about 6\.9 GiB on cuda:9 while the learners "
                                          r"train .* but 1\.0 GiB are free there; lower --pairs"):
        memory.check_evaluation(big, 121, METHODS, 4)
    assert asked == ["host", "cuda:9"]


@pytest.mark.parametrize("env", ["grid-1", "grid-2"])
def test_exact_sr_kernel_is_the_inverse(device, env):
    """(I - gamma P)^-1 by Jacobi sweeps on the device against LAPACK's inverse: within the sweeps'
    stated relative error."""
    w = gridworld.load(env)
    want = sr.exact_sr(w, 0.95)
    got = sr.exact_sr_on(w, 0.95, device).numpy()
    assert got.dtype == np.float64 and got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=10 * sr.EXACT_SR_TOLERANCE * np.abs(want).max())
    np.testing.assert_allclose(sr.exact_sr(w, 0.5, device), sr.exact_sr(w, 0.5), rtol=0, atol=1e-11)
