"""A discovery method of one's own is a row of PEERS and of METHODS: added here, in this test module
alone, it runs through evaluate, subgoals, compare and the option file."""

import json

import numpy as np
import pytest

from warp_sro import cli
from warp_sro.runs import optionfile
from warp_sro.tabular import discovery, evaluate, gridworld


def corners(world, k, nworld, seed):
    """The toy method: the k states farthest from the map's middle (the same for every seed)."""
    mid = world.cells.mean(axis=0)
    far = np.argsort(-((world.cells - mid) ** 2).sum(axis=1), kind="stable")[:k].astype(np.int32)
    return np.broadcast_to(far, (nworld, k))


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(discovery.PEERS, "corners", discovery.Peer("corner sub-goals", "this test", subgoals=corners))
    monkeypatch.setitem(evaluate.METHODS, "corners-nu", evaluate.Method("corners", "nu", "corners, NU"))


SMALL = ["--sr.updates", "20000", "--options.steps", "20000", "--quiet", "--no-rrd"]


def test_a_method_added_in_a_test_module_runs_through_every_job(toy, tmp_path):
    ev = tmp_path / "ev"
    assert cli.main(["evaluate", "--env", "grid-1", "--pairs", "10", "--seeds", "2", "--steps", "2000", "--evals", "4",
                     "--methods", "q,sr,corners-nu", *SMALL, "--out", str(ev)]) == 0
    s = json.loads((ev / "summary.json").read_text())
    assert list(s["methods"]) == ["q", "sr", "corners-nu"] and s["methods"]["corners-nu"]["label"] == "corners, NU"
    assert "corners" in s["option_quality"]
    w = gridworld.load("grid-1")
    assert s["corners_subgoals"] == [w.cells[corners(w, 4, 1, 0)[0]].tolist()] * 2

    sg = tmp_path / "sg"
    assert cli.main(["subgoals", "--env", "grid-1", "--k", "3", "--peers", "corners", *SMALL, "--out", str(sg)]) == 0
    got = optionfile.load_options(sg / "corners_options.npz")
    assert got.policy.shape == (3, w.nstate)
    np.testing.assert_array_equal(got.subgoals, corners(w, 3, 1, 0)[0])
    assert json.loads((sg / "subgoals.json").read_text())["corners_subgoals"] == w.cells[corners(w, 3, 1, 0)[0]].tolist()

    out = tmp_path / "cmp"
    assert cli.main(["compare", str(ev), "--out", str(out)]) == 0
    assert "corners, NU" in (out / "compare.md").read_text()


def test_a_peer_that_is_not_known_is_refused_naming_the_known_ones(tmp_path, capsys):
    assert cli.main(["subgoals", "--env", "grid-1", "--peers", "nope", *SMALL, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "peers" in err and "covering" in err and "betweenness" in err and not (tmp_path / "x").exists()
