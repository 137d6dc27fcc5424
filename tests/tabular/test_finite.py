"""Successor Options on finite gymnasium envs (warp_sro.tabular.finite): the random walk records only real
transitions, the SR of its empirical model is (I - gamma P)^-1 and TD approaches it, the options
terminate from every reached state (in the env itself), unreached states are reported, spaces that
are not Discrete are refused, MiniGrid is a finite env, and ``warp-sro subgoals --gym`` writes its
run folder."""

import json

import gymnasium as gym
import numpy as np
import pytest

from warp_sro import cli, figures
from warp_sro.runs import optionfile
from warp_sro.tabular import finite, gridworld
from warp_sro.tabular.options import exact_option_q, model_option_q

FL4 = "FrozenLake-v1"


@pytest.fixture(scope="module", params=[False, True], ids=["deterministic", "slippery"])
def lake(request):
    kw = {"is_slippery": request.param}
    return kw, finite.discover_finite(FL4, 3, seed=0, transitions=6000, config=finite.FiniteConfig(envs=4),
                                      env_kwargs=kw)


def _successors(env):
    P = env.unwrapped.P  # toy_text's model: P[s][a] = [(p, s', r, terminated)]
    return {(s, a): {(s2, bool(t)) for p, s2, _, t in P[s][a] if p > 0} for s in P for a in P[s]}


def test_the_walk_records_only_real_transitions(lake):
    kw, d = lake
    real = _successors(gym.make(FL4, **kw))
    w = d.walk
    seen = {(int(s), int(a), int(s2), bool(t)) for s, a, s2, t in zip(w.state, w.action, w.next_state, w.terminated)}
    assert all((s2, t) in real[(s, a)] for s, a, s2, t in seen)  # no reset is taken for a step
    assert len(w.state) == 6000 and (w.nstate, w.nactions) == (16, 4)


def test_same_step_vector_envs_are_walked_too():
    vec = gym.make_vec(FL4, num_envs=3, vectorization_mode="sync", is_slippery=False,
                       vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    w = finite.random_walk(vec, 1500, seed=1)
    real = _successors(gym.make(FL4, is_slippery=False))
    assert all((int(s2), bool(t)) in real[(int(s), int(a))]
               for s, a, s2, t in zip(w.state, w.action, w.next_state, w.terminated))
    assert w.terminated.any()


def test_exact_sr_is_the_inverse_of_the_empirical_model(lake):
    _, d = lake
    w = d.walk
    counts = np.zeros((16, 16))
    np.add.at(counts, (w.state, w.next_state), 1.0)
    P = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
    np.testing.assert_allclose(d.sr_exact, np.linalg.inv(np.eye(16) - 0.95 * P), rtol=1e-10, atol=1e-12)
    for s in d.terminal:  # holes and the goal: the walk stops there, psi(s, .) = e_s
        np.testing.assert_array_equal(d.sr_exact[s], np.eye(16)[s])
    assert sorted(d.terminal) == [5, 7, 11, 12, 15] and d.unreached == []
    assert d.sr_error < 0.1  # TD(0) on the same transitions approaches it
    np.testing.assert_array_equal(d.sr, d.sr_exact)  # sr_source "exact" by default


def test_options_terminate_from_every_reached_state_in_the_env(lake):
    kw, d = lake
    assert d.terminates[:, d.clustered].all()
    assert (d.steps[:, d.clustered] >= 0).all() and np.isfinite(d.steps).all()
    policy, beta = d.options.policy[0], d.options.beta[0]
    assert beta[:, d.terminal].all()  # no option acts where episodes end
    env = gym.make(FL4, **kw)
    env.reset(seed=0)
    for o in range(len(policy)):
        for s0 in d.clustered:
            for _ in range(8 if kw["is_slippery"] else 1):
                env.unwrapped.s, s = int(s0), int(s0)
                for _ in range(2000):
                    if beta[o, s]:
                        break
                    s, _, terminated, _, _ = env.step(int(policy[o, s]))
                    if terminated:
                        break
                else:
                    pytest.fail(f"option {o} does not terminate from state {s0}")


def test_subgoals_lie_in_their_clusters(lake):
    _, d = lake
    labels = d.labels
    assert [labels[s] for s in d.subgoals.states[0]] == [0, 1, 2]
    assert (labels[d.terminal] == -1).all() and set(labels[d.clustered]) == {0, 1, 2}


def test_model_option_q_is_exact_option_q_on_a_grid():
    world = gridworld.load("grid-1")
    phi = np.random.default_rng(0).random((2, 3, world.nstate))
    q, _ = model_option_q(world.next_state, phi, 0.9999)
    np.testing.assert_array_equal(q, exact_option_q(world, phi, 0.9999))  # the same bits


def test_model_option_q_stochastic_against_a_dense_reference():
    rng = np.random.default_rng(2)
    S, A, M = 7, 3, 2
    nxt = rng.integers(0, S, (S, A, M))
    prob = rng.dirichlet(np.ones(M), (S, A))
    phi = rng.random((2, S))
    T = np.zeros((S, A, S))
    for s in range(S):
        for a in range(A):
            for m in range(M):
                T[s, a, nxt[s, a, m]] += prob[s, a, m]
    R = np.einsum("sat,kt->ksa", T, phi) - phi[:, :, None]  # sum_s' T(s, a, s') (phi[s'] - phi[s])
    q = np.zeros((2, S, A))
    for _ in range(5000):
        q = R + 0.9 * np.einsum("sat,kt->ksa", T, np.maximum(q.max(-1), 0))
    got, sweeps = model_option_q(nxt, phi, 0.9, prob=prob, stop=True)
    np.testing.assert_allclose(got, q, rtol=1e-9, atol=1e-10)
    assert sweeps < 5000


class _BoxActions(gym.Env):
    observation_space = gym.spaces.Discrete(3)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,))


def test_spaces_that_are_not_discrete_are_refused():
    with pytest.raises(finite.SpaceError, match=r"CartPole-v1: observation space Box\(.*\) is not Discrete; "
                                                r"warp-sro discovers options on finite \(Discrete\) spaces; wrap it"):
        finite.discover_finite("CartPole-v1", 2, transitions=10)
    with pytest.raises(finite.SpaceError, match=r"_BoxActions: action space Box\(.*\) is not Discrete.*ActionWrapper"):
        finite.random_walk(_BoxActions(), 10)


def test_an_unreached_state_is_reported_never_a_nan():
    # (1, 2) is walled in by two holes and the goal: no walk reaches it.
    kw = {"desc": ["SFH", "FHF", "FFG"], "is_slippery": False}
    d = finite.discover_finite(FL4, 2, seed=0, transitions=2000, config=finite.FiniteConfig(envs=2), env_kwargs=kw)
    assert d.unreached == [5] and sorted(d.terminal) == [2, 4, 8]
    assert "1 of 9 states were never reached by 2,000 random-walk transitions (states 5)" in d.warnings[0]
    assert d.labels[5] == -1 and d.options.beta[0, :, 5].all()
    for a in (d.sr, d.sr_td, d.options.q, d.options.potential, d.steps):
        assert np.isfinite(a).all()
    np.testing.assert_array_equal(d.sr[5], np.eye(9)[5])


def test_layouts_of_the_toy_text_envs():
    lake8 = finite.grid_layout(finite.make_env(FL4, map_name="8x8"))
    assert lake8.shape == (8, 8) and lake8.tiles[0, 0] == "S" and lake8.tiles[7, 7] == "G"
    assert (lake8.tiles == "H").sum() == 10 and lake8.cells[9].tolist() == [1, 1]
    cliff = finite.grid_layout(finite.make_env("CliffWalking-v1"))
    assert cliff.shape == (4, 12) and (cliff.tiles[3, 1:11] == "C").all() and cliff.tiles[3, 11] == "G"
    assert finite.grid_layout(finite.make_env("Taxi-v4")) is None  # 500 states, no grid of them


def test_minigrid_fourrooms_is_a_finite_env():
    pytest.importorskip("minigrid")
    env = finite.make_env("MiniGrid-FourRooms-v0")
    n, na, _, _ = finite.check_spaces(env)
    tiles, cells, direction = env.get_wrapper_attr("state_layout")
    assert n == len(cells) == 4 * (tiles != "#").sum() and na == 3 and tiles.shape == (19, 19)
    s, _ = env.reset(seed=3)
    assert env.reset(seed=3)[0] == s  # reproducible from the seed
    u = env.unwrapped
    for a in (2, 0, 2, 1, 2):  # forward, left, forward, right, forward
        s, *_ = env.step(a)
        assert cells[s].tolist() == [u.agent_pos[1], u.agent_pos[0]] and direction[s] == u.agent_dir
    w = finite.random_walk("MiniGrid-FourRooms-v0", 400, seed=0, envs=2)
    assert w.nstate == n and w.state.max() < n and len(w.state) == 400


def test_subgoals_gym_writes_its_run_folder(tmp_path, capsys):
    out = tmp_path / "lake"
    argv = ["subgoals", "--gym", FL4, "--gym-kwargs", "is_slippery=False", "--k", "3", "--finite.transitions", "3000",
            "--finite.envs", "3", "--finite.td-epochs", "2", "--quiet", "--out", str(out)]
    assert cli.main(argv) == 0
    for f in ("config.json", "subgoals.json", "sr.npy", "options.npz", "sr_options.npz", "subgoals.png", "metrics.csv",
              "run.rrd"):
        assert (out / f).stat().st_size > 0, f
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert cfg["gym"] == FL4 and cfg["finite"]["transitions"] == 3000
    res = json.loads((out / "subgoals.json").read_text())
    assert res["env"] == FL4 and res["env_kwargs"] == {"is_slippery": False} and len(res["subgoals"]) == 3
    assert all(len(rc) == 2 for rc in res["subgoals"]) and res["options_terminate_from_every_state"]
    assert res["terminal_states"] == [5, 7, 11, 12, 15] and res["unreached_states"] == []
    opts = optionfile.load_options(out / "sr_options.npz", finite.make_env(FL4, is_slippery=False))
    assert opts.policy.shape == (3, 16) and opts.subgoals.tolist() == res["subgoal_states"]
    with pytest.raises(optionfile.OptionFileError, match="belongs to FrozenLake-v1"):
        optionfile.load_options(out / "sr_options.npz", finite.make_env(FL4, is_slippery=True))
    assert "sr_step" in (out / "metrics.csv").read_text()
    assert cli.main(["plot", str(out)]) == 0  # redrawn from its files
    capsys.readouterr()
    assert cli.main(["subgoals", "--gym", "CartPole-v1", "--quiet", "--out", str(tmp_path / "x")]) == 2
    assert "observation space Box" in capsys.readouterr().err
    assert cli.main(["subgoals", "--gym", "NoSuchEnv-v0", "--quiet", "--out", str(tmp_path / "y")]) == 2
    assert "gym = 'NoSuchEnv-v0'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_an_env_without_a_grid_is_drawn_over_its_state_indices(tmp_path):
    labels = np.r_[np.arange(480) % 4, np.full(20, -1)]
    path = figures.finite_subgoals(None, labels, [3, 250], np.arange(500) < 490, tmp_path / "taxi.png", "Taxi-v4")
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_gym_kwargs_read_true_false_and_none_in_any_case():
    from warp_sro.jobs.subgoals_gym import parse_kwargs

    assert parse_kwargs("is_slippery=false,a=TRUE,b=None,c=null,map_name=8x8,n=3") == {
        "is_slippery": False, "a": True, "b": None, "c": None, "map_name": "8x8", "n": 3}


def test_subgoals_gym_records_the_lake_it_used(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["subgoals", "--gym", FL4, "--gym-kwargs", "is_slippery=false", "--k", "2", "--finite.transitions",
                     "2000", "--sr.updates", "2000", "--quiet", "--no-rrd", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["config"]["gym_kwargs"] == "is_slippery=false"
    from warp_sro.jobs.subgoals_gym import parse_kwargs

    kw = parse_kwargs(json.loads((out / "config.json").read_text())["config"]["gym_kwargs"])
    assert kw == {"is_slippery": False} and finite.make_env(FL4, **kw).spec.kwargs["is_slippery"] is False
    assert "'false'" not in (out / "subgoals.json").read_text()


def test_a_value_the_env_refuses_and_a_model_too_large_are_named(tmp_path, capsys, monkeypatch):
    assert cli.main(["subgoals", "--gym", "FrozenLake-v1", "--gym-kwargs", "map_name=9x9", "--quiet",
                     "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("warp-sro subgoals: error: ") and "gym_kwargs" in err and "9x9" in err
    from warp_sro.base import memory

    monkeypatch.setattr(memory, "host_available", lambda: 64 * 10 ** 2)  # room for a 10-state model only
    assert cli.main(["subgoals", "--gym", FL4, "--quiet", "--out", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err
    assert "discovery on its model needs about" in err and "up to about 10 states fits" in err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


class _Outside(gym.Env):
    """Declares Discrete(3) but returns state 7 after a step."""

    observation_space = gym.spaces.Discrete(3)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        return 7, 0.0, False, False, {}


def test_an_observation_outside_the_declared_space_is_named():
    with pytest.raises(finite.SpaceError, match=r"observation 7 is outside its observation space Discrete\(3, start=0\)"):
        finite.random_walk(_Outside(), 10)
