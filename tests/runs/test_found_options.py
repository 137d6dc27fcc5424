"""FoundOptions, the hand-off from discovery to the evaluation: the same option sets in memory and
after a save and load, and a saved discovery refused under other settings or when damaged."""

import json

import numpy as np
import pytest

from warp_sro.base.config import from_dict, to_jsonable
from warp_sro.runs import files, found_options
from warp_sro.tabular import gridworld
from warp_sro.tabular.evaluate import EvaluateConfig
from warp_sro.tabular.kmeans import KMeansConfig
from warp_sro.tabular.options import OptionConfig
from warp_sro.tabular.sr import SRConfig


@pytest.fixture(scope="module")
def found():
    world = gridworld.load("grid-1")
    cfg = EvaluateConfig(env="grid-1", seeds=2, k=2, sr=SRConfig(updates=100000), kmeans=KMeansConfig(),
                         options=OptionConfig(steps=50000))
    f, psi = found_options.discover_options(world, cfg, "cpu")
    return world, cfg, f, psi


def test_a_saved_discovery_loads_to_the_same_option_sets(tmp_path, found):
    world, cfg, f, psi = found
    assert psi.shape == (2, world.nstate, world.nstate)
    key = found_options.fingerprint(cfg, found_options.map_digest(world))
    f.save(tmp_path / "d.npz", key)
    g = found_options.FoundOptions.load(tmp_path / "d.npz", key)
    for name, s in f.sets().items():
        t = g.sets()[name]
        for a in ("policy", "beta", "size_ratio"):
            assert getattr(s, a).dtype == getattr(t, a).dtype and np.array_equal(getattr(s, a), getattr(t, a)), (name, a)
    np.testing.assert_array_equal(g.subgoals, f.subgoals)
    np.testing.assert_array_equal(g.sr_error, f.sr_error)
    # AE's ratio: cluster size over the mean size of the seed's clusters
    np.testing.assert_allclose(g.sr.size_ratio, f.sizes / f.sizes.mean(axis=1, keepdims=True), rtol=1e-6)


@pytest.mark.parametrize("change", [{"k": 3}, {"seed": 1}, {"options": {"lr": 0.5}}, "map"])
def test_a_discovery_is_refused_under_other_settings(tmp_path, found, change):
    world, cfg, f, _ = found
    f.save(tmp_path / "d.npz", found_options.fingerprint(cfg, found_options.map_digest(world)))
    if change == "map":
        other, digest = cfg, found_options.map_digest(gridworld.load("grid-2"))
        name = "map"
    else:
        d = json.loads(json.dumps(to_jsonable(cfg)))
        for k, v in change.items():
            d[k] = {**d[k], **v} if isinstance(v, dict) else v
        other, digest, name = from_dict(EvaluateConfig, d), found_options.map_digest(world), next(iter(change))
    with pytest.raises(found_options.StaleDiscovery, match=f"other settings.*{name}"):
        found_options.FoundOptions.load(tmp_path / "d.npz", found_options.fingerprint(other, digest))


def test_a_damaged_discovery_says_what_to_do(tmp_path, found):
    world, cfg, f, _ = found
    key = found_options.fingerprint(cfg, found_options.map_digest(world))
    path = f.save(tmp_path / "d.npz", key)
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(files.DamagedFile, match="delete .* and resume"):
        found_options.FoundOptions.load(path, key)


def test_the_map_digest_is_the_layout():
    a, b = gridworld.load("grid-1"), gridworld.load("grid-1")
    assert found_options.map_digest(a) == found_options.map_digest(b) != found_options.map_digest(gridworld.load("grid-2"))
