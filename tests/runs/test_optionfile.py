"""Options files (warp_sro.runs.optionfile): a round trip gives the same arrays and bytes; options of
another map or env, damaged files, unknown versions and inconsistent arrays are refused by name."""

import json

import numpy as np
import pytest

from warp_sro.runs import files, optionfile
from warp_sro.runs.found_options import map_digest
from warp_sro.tabular import finite, gridworld


@pytest.fixture(scope="module")
def grid1():
    return gridworld.load("grid-1")


def _options(world, k=3, seed=0):
    rng = np.random.default_rng(seed)
    policy = rng.integers(0, gridworld.NUM_ACTIONS, (k, world.nstate))
    beta = rng.integers(0, 2, (k, world.nstate))
    return policy, beta, rng.choice(world.nstate, k, replace=False)


def _save(path, world, **kw):
    policy, beta, sub = _options(world)
    args = dict(name="sr", env=world.name, digest=map_digest(world), nactions=gridworld.NUM_ACTIONS)
    args.update(kw)
    return optionfile.save_options(path, policy, beta, sub, arrays={"cells": world.cells}, actions=["a"] * 5, **args)


def test_round_trip_gives_the_arrays_and_the_bytes(tmp_path, grid1):
    policy, beta, sub = _options(grid1)
    pot = np.random.default_rng(1).random((3, grid1.nstate)).astype(np.float32)
    for name in ("a.npz", "b.npz"):
        optionfile.save_options(tmp_path / name, policy, beta, sub, name="sr", env="grid-1", digest=map_digest(grid1),
                                nactions=5, arrays={"potential": pot}, actions=list(gridworld.ACTIONS))
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()  # fixed zip times
    o = optionfile.load_options(tmp_path / "a.npz", grid1)
    np.testing.assert_array_equal(o.policy, policy)
    np.testing.assert_array_equal(o.beta, beta)
    np.testing.assert_array_equal(o.subgoals, sub)
    np.testing.assert_array_equal(o.arrays["potential"], pot)
    assert (o.name, o.env, o.nstate, o.nactions, o.noptions) == ("sr", "grid-1", grid1.nstate, 5, 3)
    assert o.metadata["actions"] == list(gridworld.ACTIONS) and o.metadata["version"] == optionfile.VERSION
    assert o.policy.dtype == np.int32 and o.beta.dtype == np.int32
    with np.load(tmp_path / "a.npz", allow_pickle=False) as z:  # a plain npz: NumPy alone reads it
        assert json.loads(str(z["metadata"]))["format"] == "warp-sro-options"
    optionfile.load_options(tmp_path / "a.npz", map_digest(grid1))  # the digest as text


def test_options_of_another_map_are_refused_by_name(tmp_path, grid1):
    path = _save(tmp_path / "options.npz", grid1)
    with pytest.raises(optionfile.OptionFileError,
                       match=r"options.npz belongs to grid-1 \(digest [0-9a-f]{12}\.\.\.\); this env is grid-3"):
        optionfile.load_options(path, gridworld.load("grid-3"))
    with pytest.raises(ValueError, match="64 hex digits"):
        optionfile.load_options(path, "grid-1")


def test_options_of_another_gym_env_are_refused(tmp_path):
    env4 = finite.make_env("FrozenLake-v1", is_slippery=False)
    env8 = finite.make_env("FrozenLake-v1", map_name="8x8", is_slippery=False)
    d4 = finite.env_digest(env4)
    assert d4 == finite.env_digest(finite.make_env("FrozenLake-v1", is_slippery=False)) != finite.env_digest(env8)
    path = optionfile.save_options(tmp_path / "o.npz", np.zeros((2, 16)), np.ones((2, 16)), name="sr",
                                   env="FrozenLake-v1", digest=d4, nactions=4)
    assert optionfile.load_options(path, env4).subgoals.tolist() == [-1, -1]
    with pytest.raises(optionfile.OptionFileError, match="belongs to FrozenLake-v1 .* this env is FrozenLake-v1"):
        optionfile.load_options(path, env8)


def test_damaged_or_truncated_files_are_refused(tmp_path, grid1):
    path = _save(tmp_path / "o.npz", grid1)
    data = path.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(files.DamagedFile, match=r"the options file .*cut.npz is damaged .*rerun warp-sro subgoals"):
        optionfile.load_options(cut)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(files.DamagedFile, match="is damaged"):
        optionfile.load_options(junk)
    plain = tmp_path / "plain.npz"
    np.savez(plain, policy=np.zeros((1, 3), np.int32))
    with pytest.raises(optionfile.OptionFileError, match="not a warp-sro options file"):
        optionfile.load_options(plain)
    with pytest.raises(FileNotFoundError, match="no options file"):
        optionfile.load_options(tmp_path / "none.npz")


def _rewrite(src, dst, change):
    with np.load(src, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    meta = json.loads(str(d["metadata"]))
    change(d, meta)
    d["metadata"] = np.array(json.dumps(meta))
    np.savez(dst, **d)
    return dst


@pytest.mark.parametrize("change,needle", [
    (lambda d, m: m.update(version=2), "version 2; this warp-sro reads version 1"),
    (lambda d, m: m.update(format="other"), "not a warp-sro options file"),
    (lambda d, m: d.update(policy=d["policy"][:, :-1]), r"policy is int32 \(3, 120\), expected integers \(3, 121\)"),
    (lambda d, m: d.update(policy=d["policy"] + 5), "policy holds actions .* outside 0..4"),
    (lambda d, m: d.update(beta=d["beta"] * 2), "beta holds values other than 0 and 1"),
    (lambda d, m: d.update(subgoals=d["subgoals"] + 1000), "subgoals hold states outside"),
    (lambda d, m: d.pop("cells"), "the arrays cells named in its metadata are missing"),
    (lambda d, m: m.update(nstate="many"), "metadata nstate = 'many' is not a count"),
])
def test_inconsistent_files_are_refused(tmp_path, grid1, change, needle):
    path = _rewrite(_save(tmp_path / "o.npz", grid1), tmp_path / "bad.npz", change)
    with pytest.raises(optionfile.OptionFileError, match=needle):
        optionfile.load_options(path)


def test_save_refuses_what_it_could_not_read_back(tmp_path):
    with pytest.raises(ValueError, match="policy and beta must be"):
        optionfile.save_options(tmp_path / "o.npz", np.zeros((2, 4)), np.zeros((2, 5)), name="x", env="e",
                                digest="0" * 64, nactions=2)
    with pytest.raises(optionfile.OptionFileError, match="policy holds actions"):
        optionfile.save_options(tmp_path / "o.npz", np.full((2, 4), 3), np.zeros((2, 4)), name="x", env="e",
                                digest="0" * 64, nactions=2)
    with pytest.raises(ValueError, match="may not be named metadata"):
        optionfile.save_options(tmp_path / "o.npz", np.zeros((2, 4)), np.zeros((2, 4)), name="x", env="e",
                                digest="0" * 64, nactions=2, arrays={"metadata": np.zeros(1)})
    assert not (tmp_path / "o.npz").exists()


@pytest.mark.parametrize("change,needle", [
    (lambda d, m: m.update(version=True), "version True; this warp-sro reads version 1"),
    (lambda d, m: m.pop("name"), "its metadata has no name"),
    (lambda d, m: m.pop("digest"), "its metadata has no digest"),
])
def test_metadata_that_is_missing_or_not_an_int_is_refused(tmp_path, grid1, change, needle):
    path = _rewrite(_save(tmp_path / "o.npz", grid1), tmp_path / "bad.npz", change)
    with pytest.raises(optionfile.OptionFileError, match=needle):
        optionfile.load_options(path)


def test_a_member_larger_than_its_metadata_allows_is_not_decompressed(tmp_path, grid1, monkeypatch):
    """A small file whose extra array decompresses to far more than the metadata's sizes allow is
    refused from the zip's directory, before anything is read (a zip bomb)."""
    path = _save(tmp_path / "o.npz", grid1)
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    big = tmp_path / "big.npz"
    np.savez_compressed(big, **{**d, "cells": np.zeros(20 * 2**20, np.int32)})  # 80 MB of zeros, compressed
    assert big.stat().st_size < 2**20
    read = []
    original = np.lib.format.read_array
    monkeypatch.setattr(np.lib.format, "read_array", lambda *a, **k: read.append(1) or original(*a, **k))
    with pytest.raises(optionfile.OptionFileError, match="cells would decompress to 83,886,208 bytes"):
        optionfile.load_options(big)
    assert len(read) == 1  # the metadata only


def test_options_whose_sizes_were_edited_are_refused_for_the_env(tmp_path):
    """A 121-state option set whose digest was edited to grid-3's is refused: its sizes are not grid-3's."""
    g1, g3 = gridworld.load("grid-1"), gridworld.load("grid-3")
    path = _save(tmp_path / "o.npz", g1, digest=map_digest(g3))
    with pytest.raises(optionfile.OptionFileError, match="over 121 states and 5 actions; grid-3 has 616 and 5"):
        optionfile.load_options(path, g3)


def test_an_explicit_default_keyword_is_the_same_env():
    a, b = finite.make_env("FrozenLake-v1"), finite.make_env("FrozenLake-v1", is_slippery=True)
    c = finite.make_env("FrozenLake-v1", is_slippery=False)
    assert finite.env_digest(a) == finite.env_digest(b) != finite.env_digest(c)
