"""The subgoals job: its run folder, its recording, reruns from config.json and its refusals."""

import json

import numpy as np
import pytest

from warp_sro import cli
from warp_sro.runs import optionfile
from warp_sro.tabular import gridworld

SMALL = ["--env", "grid-1", "--k", "2", "--sr-updates", "200000", "--option-steps", "100000", "--quiet"]


def _run(tmp_path, name, *extra):
    out = tmp_path / name
    assert cli.main(["subgoals", *SMALL, "--out", str(out), *extra]) == 0
    return out


def test_subgoals_writes_the_run_folder(tmp_path):
    out = _run(tmp_path, "a")
    for f in ("config.json", "subgoals.json", "sr.npy", "options.npz", "sr_state.png", "subgoals.png", "run.rrd"):
        assert (out / f).stat().st_size > 0, f
    rec = json.loads((out / "config.json").read_text())
    assert rec["job"] == "subgoals" and set(rec) >= {"config", "command_line", "versions", "git_commit", "device"}
    cfg = rec["config"]
    assert cfg["k"] == 2 and cfg["sr"]["updates"] == 200000 and cfg["env"] == "grid-1"
    assert {"warp-lang", "numpy", "mujoco", "mujoco-warp", "torch", "rerun-sdk", "python"} <= set(rec["versions"])
    res = json.loads((out / "subgoals.json").read_text())
    assert len(res["subgoals"]) == 2 and len(res["labels"]) == 121 and sum(res["cluster_sizes"]) == 121
    assert res["sr_error"] < 0.1 and res["options_terminate_from_every_state"]
    # Labels are aligned with the free states in row-major order; each sub-goal is in its own cluster.
    assert [res["labels"][s] for s in res["subgoal_states"]] == [0, 1]
    opts = np.load(out / "options.npz")
    assert opts["q"].shape == (2, 121, 5) and opts["beta"].shape == (2, 121)
    assert np.load(out / "sr.npy").shape == (121, 121)
    # The option sets as files that leave the project, checked against the map they belong to.
    for name, subgoals in (("sr", res["subgoal_states"]), ("eigen", None)):
        o = optionfile.load_options(out / f"{name}_options.npz", gridworld.load("grid-1"))
        assert (o.name, o.env, o.nstate, o.nactions, o.noptions) == (name, "grid-1", 121, 5, 2)
        np.testing.assert_array_equal(o.policy, opts[f"{'' if name == 'sr' else 'eigen_'}policy"])
        assert subgoals is None or o.subgoals.tolist() == subgoals


def test_same_seed_same_results_on_cpu(tmp_path):
    a, b = _run(tmp_path, "a"), _run(tmp_path, "b")
    c = _run(tmp_path, "c", "--seed", "1")
    ja, jb = (json.loads((p / "subgoals.json").read_text()) for p in (a, b))
    ja.pop("seconds"), jb.pop("seconds")
    assert ja == jb
    np.testing.assert_array_equal(np.load(a / "sr.npy"), np.load(b / "sr.npy"))
    np.testing.assert_array_equal(np.load(a / "options.npz")["q"], np.load(b / "options.npz")["q"])
    assert not np.array_equal(np.load(a / "sr.npy"), np.load(c / "sr.npy"))


def test_recording_holds_the_run(tmp_path):
    from rerun.chunk import RrdReader

    from warp_sro.runs import recording as rec

    out = _run(tmp_path, "a")
    reader = RrdReader(str(out / "run.rrd"))
    paths = {c.entity_path: 0 for c in reader.stream()}
    rows = {}
    for c in reader.stream():
        rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
    for p in (rec.SR_ERROR, rec.SR_HEATMAP, rec.SUBGOALS, rec.CLUSTERS, f"{rec.OPTION_RETURN}/sr_0"):
        assert "/" + p in paths, (p, sorted(paths))
    assert rows["/" + rec.SR_ERROR] >= 10  # the SR-error curve grows during learning
    assert reader.blueprints()  # a default blueprint is stored


def test_existing_run_needs_force(tmp_path, capsys):
    out = _run(tmp_path, "a")
    assert cli.main(["subgoals", *SMALL, "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert cli.main(["subgoals", *SMALL, "--out", str(out), "--force"]) == 0


@pytest.mark.parametrize("args,needle", [
    (["--k", "0"], "k = 0"),
    (["--k", "500"], "larger than the number of states"),
    (["--env", "nope"], "no map named 'nope'"),
    (["--device", "cuda:7"], "cuda"),
    (["--sr-gamma", "1.0"], "gamma"),
])
def test_bad_arguments_are_clear_errors(tmp_path, capsys, args, needle):
    assert cli.main(["subgoals", *SMALL, "--out", str(tmp_path / "x"), *args]) == 2
    assert needle in capsys.readouterr().err


def test_an_interrupted_subgoals_folder_is_not_told_to_resume(tmp_path, capsys):
    """subgoals has no --resume: rerunning into its interrupted folder says it starts again."""
    import json

    from warp_sro import cli

    out = tmp_path / "run"
    argv = ["subgoals", "--env", "grid-1", "--k", "2", "--sr.updates", "20000", "--options.steps", "10000",
            "--quiet", "--no-rrd", "--out", str(out)]
    assert cli.main(argv) == 0
    status = json.loads((out / "status.json").read_text())
    (out / "status.json").write_text(json.dumps({**status, "state": "interrupted"}))
    capsys.readouterr()
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "cannot resume" in err and "--resume" not in err and "--force" in err


@pytest.mark.parametrize("how", ["map", "gym"])
def test_the_python_api_and_the_command_line_find_the_same_subgoals(tmp_path, how):
    """The same settings and seed give the same sub-goals from warp_sro's functions and from warp-sro subgoals."""
    from warp_sro.envs import successor_options
    from warp_sro.tabular import finite

    if how == "map":
        api = successor_options("grid-1", k=3, seed=2).potential.argmax(-1)[0].tolist()
        args = ["--env", "grid-1"]
    else:
        api = finite.discover_finite("FrozenLake-v1", 3, seed=2, env_kwargs={"is_slippery": False}).subgoals.states[0]
        api, args = api.tolist(), ["--gym", "FrozenLake-v1", "--gym-kwargs", "is_slippery=False"]
    out = tmp_path / "sg"
    assert cli.main(["subgoals", *args, "--k", "3", "--seed", "2", "--quiet", "--no-rrd", "--out", str(out)]) == 0
    assert json.loads((out / "subgoals.json").read_text())["subgoal_states"] == api
