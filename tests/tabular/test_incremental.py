import csv
import json

import numpy as np
import pytest
import warp as wp
from conftest import poison
from reference import incremental as ref
from reference import tabular as tref

from warp_sro import cli
from warp_sro.base.config import ConfigError
from warp_sro.jobs import incremental as job
from warp_sro.kernels import incremental as kinc
from warp_sro.runs import interrupts
from warp_sro.tabular import gridworld, sr
from warp_sro.tabular import incremental as inc
from warp_sro.tabular.gridworld import init_rng
from warp_sro.tabular.options import OptionConfig, Options


def _random_options(rng, nworld, nopt, nstate, p_stop=0.3):
    policy = rng.integers(0, 5, (nworld, nopt, nstate)).astype(np.int32)
    beta = (rng.random((nworld, nopt, nstate)) < p_stop).astype(np.int32)
    return policy, beta


@pytest.mark.parametrize("nopt", [0, 3])
def test_episode_kernel_matches_reference(device, rng, nopt):
    world = gridworld.load("grid-2")
    nworld, nepisode, horizon = 2, 5, 23
    policy, beta = _random_options(rng, nworld, max(nopt, 1), world.nstate)
    start = rng.integers(0, world.nstate, nworld).astype(np.int32)
    r0 = tref.init_rng(int(rng.integers(1 << 30)), nworld * nepisode).reshape(nworld, nepisode)
    rngs = wp.array(r0.astype(np.uint32), dtype=wp.uint32, device=device)
    outs = [poison(wp.empty((nworld, nepisode, horizon), dtype=wp.int32, device=device)) for _ in range(3)]
    outs += [poison(wp.empty((nworld, nepisode), dtype=wp.int32, device=device)) for _ in range(2)]
    wp.launch(kinc._explore_episodes, dim=(nworld, nepisode),
              inputs=[world.device_table(device), wp.array(policy, dtype=wp.int32, device=device),
                      wp.array(beta, dtype=wp.int32, device=device), nopt,
                      wp.array(start, dtype=wp.int32, device=device), horizon],
              outputs=[rngs, *outs], device=device)
    want = ref.explore_episodes(world.next_state, policy, beta, nopt, start, horizon, r0)
    for got, exp in zip([o.numpy() for o in outs] + [rngs.numpy()], want):
        np.testing.assert_array_equal(got, exp)
    if nopt:
        # Some episodes ran an option for a few steps: the test covers both branches.
        assert (want[4] > 0).any() and (want[4] < horizon).any()


def test_sr_transitions_kernel_matches_reference(device, rng):
    world = gridworld.load("grid-1")
    nworld, ntrans = 3, 200
    s = rng.integers(0, world.nstate, (nworld, ntrans)).astype(np.int32)
    s2 = world.next_state[s, rng.integers(0, 5, s.shape)].astype(np.int32)
    mask = (rng.random(s.shape) < 0.7).astype(np.int32)
    psi0 = rng.random((nworld, world.nstate, world.nstate)).astype(np.float32)
    want = ref.sr_td_transitions(psi0, s, s2, mask, 0.9, 0.3)
    args = [wp.array(a, dtype=wp.int32, device=device) for a in (s, s2, mask)]
    for cpt in (1, 7, world.nstate):  # one column per thread (GPU layout), blocks, one block per world
        psi = wp.array(psi0, dtype=float, device=device)
        sr.sr_td_transitions(psi, *args, gamma=0.9, alpha=0.3, columns_per_thread=cpt)
        np.testing.assert_allclose(psi.numpy(), want, rtol=1e-5, atol=1e-6)


def test_l1_norm_kernel(device, rng):
    psi = rng.normal(size=(2, 17, 17)).astype(np.float32)
    out = poison(wp.empty((2, 17), dtype=float, device=device))
    wp.launch(kinc._sr_l1_norm, dim=(2, 17), inputs=[wp.array(psi, dtype=float, device=device)], outputs=[out],
              device=device)
    np.testing.assert_allclose(out.numpy(), np.abs(psi).sum(-1), rtol=1e-5)


@pytest.mark.parametrize("pmin,pmax,thr", [(5, 40, 0.0), (5, 30, 1.0), (0, 100, 0.5), (20, 21, 0.0)])
def test_candidate_selection_matches_reference(device, rng, pmin, pmax, thr):
    nworld, nstate = 4, 300
    l1 = (rng.random((nworld, nstate)) * 20).astype(np.float32)
    l1[rng.random(l1.shape) < 0.4] = 0.0  # unreached states
    l1[3] = 0.0  # a world that reached nothing has no candidate
    l1[2, :5] = l1[2, 5]  # ties
    cand, lo, hi = inc.candidate_states(wp.array(l1, dtype=float, device=device), pmin, pmax, thr)
    want = ref.candidate_states(l1, pmin, pmax, thr)
    np.testing.assert_array_equal(cand, want)
    assert not cand[3].any() and np.isnan(lo[3])
    for w in range(3):
        reached = l1[w][l1[w] > thr]
        assert lo[w] == pytest.approx(ref.percentile(reached, pmin)) and hi[w] == pytest.approx(ref.percentile(reached, pmax))


def _planted(world, start, device):
    """One option that walks right from the start until the east wall (beta = 1 there)."""
    n = world.nstate
    policy = np.full((1, 1, n), 2, dtype=np.int32)  # right
    beta = np.zeros((1, 1, n), dtype=np.int32)
    east = world.cells[:, 1] == world.shape[1] - 2
    beta[0, 0, east] = 1
    length = world.shape[1] - 2 - world.cells[start, 1]
    return Options(np.zeros((1, 1, n, 5), np.float32), policy, beta, np.zeros((1, 1, n), np.float32)), int(length)


def test_sr_is_not_updated_inside_options(device, rng):
    world = gridworld.open_grid(3, 9)
    start = world.bottom_left()
    opts, length = _planted(world, start, device)
    assert length == 8
    table = world.device_table(device)
    start_d = wp.full(1, start, dtype=wp.int32, device=device)
    psi0 = rng.random((1, world.nstate, world.nstate)).astype(np.float32)
    # The whole episode is the option run: the SR stays exactly as it was.
    rngs = init_rng(3, (1, 4), device)
    ep = inc.run_episodes(world, table, start_d, rngs, length, opts, device)
    psi = wp.array(psi0, dtype=float, device=device)
    inc.update_sr(psi, ep, 0.95, 0.1)
    np.testing.assert_array_equal(psi.numpy(), psi0)
    assert (ep.primitive.numpy() == 0).all() and (ep.option_steps.numpy() == length).all()
    # A longer episode: the option's 8 steps leave no trace; the SR is the TD update on the
    # primitive steps alone (from the east wall on).
    ep = inc.run_episodes(world, table, start_d, init_rng(4, (1, 4), device), 20, opts, device)
    psi = wp.array(psi0, dtype=float, device=device)
    inc.update_sr(psi, ep, 0.95, 0.1)
    prim = ep.primitive.numpy()
    assert (prim[:, :, :length] == 0).all() and (prim[:, :, length:] == 1).all()
    s, s2 = ep.state.numpy(), ep.state_next.numpy()
    np.testing.assert_array_equal(s[0, :, :length], np.tile(np.arange(start, start + length), (4, 1)))
    only_prim = ref.sr_td_transitions(psi0, s[:, :, length:].reshape(1, -1), s2[:, :, length:].reshape(1, -1),
                                      np.ones((1, 4 * (20 - length)), np.int32), 0.95, 0.1)
    np.testing.assert_allclose(psi.numpy(), only_prim, rtol=1e-6, atol=1e-6)
    # Rows of the states the option walked through, never left by a primitive step, are unchanged.
    untouched = np.setdiff1d(np.arange(start, start + length), s[:, :, length:])
    assert untouched.size > 0
    np.testing.assert_array_equal(psi.numpy()[0, untouched], psi0[0, untouched])


def test_subgoal_spread_in_an_open_room():
    world = gridworld.open_grid(5, 7)
    g = np.array([[0, 6, 34], [3, 3, 3]])
    cells = world.cells
    manhattan = lambda a, b: abs(cells[a] - cells[b]).sum()  # noqa: E731
    want0 = np.mean([manhattan(0, 6), manhattan(0, 34), manhattan(6, 34)])
    np.testing.assert_allclose(inc.subgoal_spread(world, g), [want0, 0.0])


def test_each_iteration_reaches_at_least_as_many_states():
    world = gridworld.load("grid-1")
    cfg = inc.IncrementalConfig(horizon=30, iterations=5, episodes=4, k=3)
    r = inc.incremental_sr_options(world, cfg, nworld=2, seed=3, device="cpu", option_config=OptionConfig(steps=2000))
    reached = np.array([it.reached for it in r.iterations])  # (iterations, nworld)
    assert (np.diff(reached, axis=0) >= 0).all(), reached
    assert (reached[-1] > reached[0]).all(), reached
    # Options open later episodes and take steps; the first iteration has none.
    assert (r.iterations[0].option_fraction == 0).all()
    assert max(it.option_fraction.mean() for it in r.iterations[1:]) > 0
    # Sub-goals are candidates of their iteration.
    for it in r.iterations:
        assert np.take_along_axis(it.candidates, it.subgoals, axis=1).all()


@pytest.mark.parametrize("field,value,words", [
    ("horizon", 0, [">= 1"]), ("iterations", 0, [">= 1"]), ("episodes", 0, [">= 1"]), ("k", 0, [">= 1"]),
    ("sr_min", -1.0, ["[0.0, 100.0]"]), ("sr_max", 101.0, ["[0.0, 100.0]"]), ("gamma", 1.0, ["[0.0, 1.0)"]),
    ("alpha", 0.0, ["(0.0, 1.0]"]), ("reach_threshold", -0.5, ["[0.0, 3.4028235e+38]", "float32"]),
    ("option_starts", "some", ["reached, all"]), ("horizon", 2.5, ["integer"]),
])
def test_config_errors_name_the_field(field, value, words):
    cfg = inc.IncrementalConfig(**{field: value})
    with pytest.raises(ConfigError) as err:
        cfg.validate()
    assert err.value.field == f"incremental.{field}"
    for w in [f"incremental.{field} = {value!r}", *words]:
        assert w in str(err.value), str(err.value)


def test_k_is_bounded_by_the_states_of_the_map():
    world = gridworld.load("grid-1")
    inc.IncrementalConfig(k=world.nstate).validate(world)
    with pytest.raises(ConfigError, match=rf"incremental.k = {world.nstate + 1}: .*<= {world.nstate}"):
        inc.IncrementalConfig(k=world.nstate + 1).validate(world)


# Today's flag names, and the same run in the flag names of earlier versions.
SMALL = ["--env", "grid-1", "--incremental.horizon", "30", "--incremental.iterations", "4",
         "--incremental.episodes", "3", "--incremental.k", "2", "--options.steps", "1000", "--seeds", "2", "--quiet"]
SMALL_OLD = ["--env", "grid-1", "--horizon", "30", "--iterations", "4", "--episodes", "3", "--k", "2",
             "--option-steps", "1000", "--seeds", "2", "--quiet"]


def test_cli_writes_the_run_folder(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["incremental", *SMALL, "--out", str(out)]) == 0
    for f in ("config.json", "summary.json", "final.npz", "l1_norms.png", "final_subgoals.png", "run.rrd",
              "metrics.csv"):
        assert (out / f).stat().st_size > 0, f
    assert json.loads((out / "status.json").read_text())["state"] == "complete"
    assert sorted(p.name for p in out.glob("iteration_*.npz")) == [f"iteration_0{i}.npz" for i in range(1, 5)]
    it = np.load(out / "iteration_02.npz")
    assert it["l1"].shape == (2, 121) and it["candidates"].dtype == bool and it["subgoals"].shape[0] == 2
    s = json.loads((out / "summary.json").read_text())
    assert [x["iteration"] for x in s["iterations"]] == [1, 2, 3, 4]
    eb = s["equal_budget"]
    assert eb["incremental"]["total_steps"] <= eb["plain"]["total_steps"] < eb["incremental"]["total_steps"] + 30
    assert len(eb["plain"]["states_reached"]["per_seed"]) == 2 and "sd" in eb["incremental"]["subgoal_spread"]
    rec_cfg = json.loads((out / "config.json").read_text())
    assert rec_cfg["job"] == "incremental" and rec_cfg["device"] == "cpu"
    c = rec_cfg["config"]
    # Resolved: the start cell is written out; the option steps are the one setting of options.
    assert c["incremental"]["horizon"] == 30 and c["start"] == "13,1" and c["options"]["steps"] == 1000
    assert "option_steps" not in c["incremental"]
    # metrics.csv: the states reached of every iteration (mean and per seed), as in summary.json.
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert list(rows[0]) == ["phase", "step", "name", "value"]
    reached = {int(r["step"]): float(r["value"]) for r in rows
               if r["phase"] == "iteration" and r["name"] == "curves/states_reached/incremental"}
    assert reached == {x["iteration"]: x["states_reached"]["mean"] for x in s["iterations"]}
    for seed in (0, 1):
        per = [float(r["value"]) for r in rows if r["name"] == f"curves/states_reached/incremental/seed_{seed}"]
        assert per == [x["states_reached"]["per_seed"][seed] for x in s["iterations"]]
    final = {r["name"]: float(r["value"]) for r in rows if r["phase"] == "final"}
    assert final["curves/states_reached/final/plain"] == eb["plain"]["states_reached"]["mean"]
    from rerun.chunk import RrdReader

    from warp_sro.runs import recording as rec

    reader = RrdReader(str(out / "run.rrd"))
    rows = {}
    for c in reader.stream():
        rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
    for p in (rec.L1_NORM, rec.L1_SUBGOALS, rec.L1_CANDIDATES, f"{rec.STATES_REACHED}/incremental",
              f"{rec.FINAL_SUBGOALS}/plain", f"{rec.FINAL_SUBGOALS}/incremental/subgoals"):
        assert "/" + p in rows, (p, sorted(rows))
    assert rows["/" + rec.L1_NORM] == 4  # one L1-norm image per iteration
    assert reader.blueprints()
    # Not resumable: refused, and the finished run is left as it was.
    assert cli.main(["incremental", "--resume", "--out", str(out)]) == 2
    assert json.loads((out / "status.json").read_text())["state"] == "complete"


def test_old_flag_names_and_a_rerun_from_config_json_give_the_same_run(tmp_path):
    old = ["--sr-min", "10", "--sr-max", "50", "--reach-threshold", "0.5", "--sr-gamma", "0.9", "--sr-alpha", "0.2",
           "--option-walkers", "8", "--option-lr", "0.2", "--option-gamma", "0.99", "--kmeans-restarts", "3",
           "--option-starts", "all"]
    new = ["--incremental.sr-min", "10", "--incremental.sr-max", "50", "--incremental.reach-threshold", "0.5",
           "--incremental.gamma", "0.9", "--incremental.alpha", "0.2", "--options.walkers", "8", "--options.lr", "0.2",
           "--options.gamma", "0.99", "--kmeans.restarts", "3", "--incremental.option-starts", "all"]
    cfg_old, _ = cli.parse("incremental", [*SMALL_OLD, *old])
    cfg_new, _ = cli.parse("incremental", [*SMALL, *new])
    assert cfg_old == cfg_new
    assert (cfg_new.incremental.gamma, cfg_new.options.walkers, cfg_new.kmeans.restarts) == (0.9, 8, 3)
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main(["incremental", *SMALL_OLD, *old, "--out", str(a), "--no-rrd"]) == 0
    assert cli.main(["incremental", "--config", str(a / "config.json"), "--out", str(b), "--no-rrd", "--quiet"]) == 0
    for f in ["final.npz"] + [f"iteration_0{i}.npz" for i in range(1, 5)]:
        za, zb = np.load(a / f), np.load(b / f)
        assert za.files == zb.files
        for k in za.files:
            assert za[k].tobytes() == zb[k].tobytes(), (f, k)
    strip = lambda d: {k: v for k, v in d.items() if k not in ("seconds", "iterations")}  # noqa: E731
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert strip(sa) == strip(sb)


def test_k_larger_than_the_states_is_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "x"
    assert cli.main(["incremental", *SMALL_OLD, "--k", "700", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "incremental.k = 700" in err and "<= 121" in err, err
    assert not (out / "config.json").exists()


@pytest.mark.parametrize("extra,words", [
    (["--incremental.horizon", "0"], ["incremental.horizon = 0", ">= 1"]),
    (["--horizon", "0"], ["incremental.horizon = 0", ">= 1"]),
    (["--sr-gamma", "1.0"], ["incremental.gamma = 1.0", "[0.0, 1.0)"]),
    (["--sr-alpha", "0"], ["incremental.alpha = 0.0", "(0.0, 1.0]"]),
    (["--sr-min", "-1"], ["incremental.sr_min = -1.0", "[0.0, 100.0]"]),
    (["--sr-max", "101"], ["incremental.sr_max = 101.0", "[0.0, 100.0]"]),
    (["--sr-min", "40", "--sr-max", "40"], ["incremental.sr_min = 40.0", "below incremental.sr_max (40.0)"]),
    (["--sr-min", "50", "--sr-max", "10"], ["incremental.sr_min = 50.0", "below incremental.sr_max (10.0)"]),
    (["--option-steps", "0"], ["options.steps = 0"]),
    (["--kmeans-restarts", "0"], ["kmeans.restarts = 0"]),
    (["--seeds", "0"], ["seeds = 0", ">= 1"]),
    (["--seed", str(2**31)], ["seed = 2147483648", "31-bit"]),
    (["--start", "0,0"], ["start = '0,0'", "is a wall", "--start 13,1"]),
    (["--start", "99,1"], ["outside", "--start ROW,COL"]),
    (["--start", "a,b"], ["write ROW,COL"]),
    (["--env", "grid-9"], ["env = 'grid-9'", "no map named"]),
])
def test_cli_errors_name_the_field_and_nothing_is_written(tmp_path, capsys, extra, words):
    out = tmp_path / "x"
    assert cli.main(["incremental", *SMALL_OLD, "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err
    assert not (out / "config.json").exists()


def test_an_interrupt_stops_between_iterations_and_keeps_them(tmp_path, capsys, monkeypatch):
    original = job.log_iteration

    def stop_after_two(log, world, i, it):
        original(log, world, i, it)
        if i == 1:  # as SIGINT's handler does
            interrupts.STOP.request("SIGINT")

    monkeypatch.setattr(job, "log_iteration", stop_after_two)
    out = tmp_path / "x"
    assert cli.main(["incremental", *SMALL, "--out", str(out), "--no-rrd"]) == 130
    err = capsys.readouterr().err
    assert "stopped by SIGINT after iteration 2 of 4" in err and "--force" in err, err
    assert sorted(p.name for p in out.glob("iteration_*.npz")) == ["iteration_01.npz", "iteration_02.npz"]
    assert not (out / "summary.json").exists()
    assert json.loads((out / "status.json").read_text())["state"] == "interrupted"
    steps = {r["step"] for r in csv.DictReader((out / "metrics.csv").open())}
    assert steps == {"1", "2"}


def test_the_sr_stays_on_the_device_between_iterations(device, monkeypatch):
    """Only the final SR (Result.sr) comes to the host; each iteration brings back the small outputs."""
    world = gridworld.load("grid-1")
    cfg = inc.IncrementalConfig(horizon=30, iterations=3, episodes=4, k=3)
    setup = inc._setup
    held = {}

    def spy(*args, **kwargs):
        out = setup(*args, **kwargs)
        held["sr"] = out[-1]
        return out

    copies = []
    real = wp.array.numpy

    def numpy(self):
        sr_d = held.get("sr")
        if sr_d is not None and self.ptr is not None and sr_d.ptr <= self.ptr < sr_d.ptr + sr_d.capacity:
            copies.append(self.shape)
        return real(self)

    monkeypatch.setattr(inc, "_setup", spy)
    monkeypatch.setattr(wp.array, "numpy", numpy)
    r = inc.incremental_sr_options(world, cfg, nworld=2, seed=3, device=device,
                                   option_config=OptionConfig(steps=1000, walkers=1))
    assert copies == [(2, world.nstate, world.nstate)]
    np.testing.assert_allclose(np.abs(r.sr).sum(-1), r.l1, rtol=1e-5)
    for it in r.iterations:
        assert it.l1.shape == it.candidates.shape == (2, world.nstate)
        assert np.take_along_axis(it.candidates, it.subgoals, axis=1).all()
