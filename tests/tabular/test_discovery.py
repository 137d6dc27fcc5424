"""discovery.discover: the SR, k-means++ sub-goals and options for several seeds at once, what it
reports while it learns, and its stop at a safe point."""

import numpy as np
import pytest

from warp_sro.base.stop import Interrupted, StopToken
from warp_sro.tabular import discovery, gridworld, options, sr
from warp_sro.tabular.kmeans import KMeansConfig
from warp_sro.tabular.options import OptionConfig
from warp_sro.tabular.sr import SRConfig

SMALL = dict(sr_config=SRConfig(updates=200000), kmeans_config=KMeansConfig(), option_config=OptionConfig(steps=100000))


def test_discover_finds_subgoals_and_options_that_terminate_for_every_seed():
    world = gridworld.load("grid-1")
    seen = {"sr": [], "options": []}
    found = discovery.discover(world, 2, **SMALL, nworld=2, seed=3, device="cpu", peers=("eigen",),
                              on_sr=lambda step, psi, err: seen["sr"].append((step, psi.shape, err)),
                              on_options=lambda step, v: seen["options"].append((step, len(v))),
                              progress=False)
    n = world.nstate
    assert found.sr.shape == (2, n, n) and found.sr_error.shape == (2,)
    np.testing.assert_allclose(found.sr_error[0], sr.sr_error(found.sr[0], sr.exact_sr(world, SMALL["sr_config"].gamma)), rtol=1e-6)
    assert found.subgoals.states.shape == (2, 2) and found.options.policy.shape == (2, 2, n)
    assert found.eigen_options.policy.shape == (2, 2, n)
    for w in range(2):
        assert options.termination_report(world, found.options, w)["terminates"].all()
    # on_sr: up to about 50 reports (at most one per launch block), steps rising, every seed's SR, the error falling
    steps = [s for s, _, _ in seen["sr"]]
    assert 10 <= len(steps) <= 60 and steps == sorted(steps)
    assert all(shape == (2, n, n) for _, shape, _ in seen["sr"])
    assert seen["sr"][-1][2] < seen["sr"][0][2]
    assert seen["options"] and all(k == 4 for _, k in seen["options"])  # 2 SR-options + 2 Eigen-options


@pytest.mark.parametrize("stage", ["sr", "options"])
def test_a_stop_token_ends_discovery_with_interrupted(stage):
    world = gridworld.load("grid-1")
    token = StopToken()
    hooks = {"on_sr": None, "on_options": None}
    hooks[f"on_{stage}"] = lambda *a: token.request("SIGINT")
    with pytest.raises(Interrupted, match="stopped by SIGINT"):
        discovery.discover(world, 2, **SMALL, device="cpu", progress=False, stop=token, **hooks)


def test_central_state_is_the_free_cell_nearest_the_middle():
    world = gridworld.load("open-5")  # 5 x 5 free cells inside a wall: rows and columns 1..5
    assert world.shape == (7, 7) and tuple(world.cells[discovery.central_state(world)]) == (3, 3)
