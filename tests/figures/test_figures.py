"""Every drawing function of warp_sro.figures, once on tiny inputs: it writes a valid PNG at the
path it returns, through an atomic write (no temporary file left beside it), and a write that
cannot happen raises and leaves no file, whole or partial."""

import os
import types

import numpy as np
import pytest

from warp_sro import figures
from warp_sro.figures import common
from warp_sro.tabular import gridworld
from warp_sro.tabular.finite_envs import Layout

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def world():
    return gridworld.open_grid(3, 4)


def _curves(seeds, n=6):
    x = np.arange(n) * 10
    return x, np.arange(seeds * n, dtype=float).reshape(seeds, n) ** 0.5


def _goals(rng, n=30, k=3):
    return types.SimpleNamespace(ee=rng.normal(size=(n, 3)), labels=np.arange(n) % k,
                                 ee_centres=rng.normal(size=(k, 3)), reward_peak_ee=rng.normal(size=(k, 3)))


def _calls(world, rng):
    """(name, function, args before the path, keyword args) for every drawing function."""
    ns = world.nstate
    sub = np.array([0, ns - 1])
    l1 = [rng.uniform(0, 3, ns) for _ in range(5)]
    cand = [rng.uniform(size=ns) < 0.3 for _ in range(5)]
    goals = _goals(rng)
    x, y3 = _curves(3)
    _, y1 = _curves(1)
    point = {"name": "part", "mean": 0.3, "se": 0.1, "verdict": "holds", "note": "rival"}
    one_seed = {"name": "part", "mean": -0.2, "se": None, "verdict": "tie"}
    heat = {"rows": [10, 20], "cols": [1, 2], "row_name": "horizon", "col_name": "episodes",
            "cells": {(10, 1): (0.25, 0.05, "holds"), (10, 2): (-0.5, None, "tie"), (20, 1): (0.1, 0.3, "fails")}}
    return [
        ("sr_of_state", figures.sr_of_state, (world, rng.uniform(size=ns), 2), {}),
        ("subgoal_panels", figures.subgoal_panels,
         (world, [("clusters", np.arange(ns) % 2, sub), ("none", None, sub)]), {"suptitle": "k = 2"}),
        ("curve", figures.curve, (x, {"a": y3[0], "b": y3[1]}), {"xlabel": "step", "ylabel": "return",
                                                                "title": "t", "logy": True,
                                                                "bands": {"a": (y3[0] - 1, y3[0] + 1)}}),
        ("curve_panels", figures.curve_panels, ({"grid-1": {"m": (x, y3), "one seed": (x, y1)}},), {}),
        ("visitation", figures.visitation, (world, rng.integers(0, 9, (2, ns)), sub, ["1 : 1", "1 : 2"]), {}),
        ("l1_norms", figures.l1_norms, (world, l1, [3, 4, 5, 6, 7], cand, [sub, [], sub, [1], sub]),
         {"start": 0}),
        ("final_subgoals", figures.final_subgoals, (world, [("plain", l1[0], sub), ("incremental", l1[1], [1])]),
         {"start": 0, "goal": ns - 1, "total_steps": 1000}),
        ("finite_subgoals", figures.finite_subgoals,  # a MiniGrid-like layout: 4 directions per cell
         (Layout(np.array([list("#..G")]), np.repeat([[0, 1], [0, 2], [0, 3]], 4, axis=0), np.tile(np.arange(4), 3)),
          np.r_[np.arange(8) % 2, -1, -1, -1, -1], [1, 6], np.arange(12) != 9), {"title": "k = 2"}),
        ("fetch_clusters", figures.fetch_clusters, (goals,), {}),
        ("fetch_trajectories", figures.fetch_trajectories,
         (goals, np.arange(4) % 3, rng.normal(size=(5, 4, 3))), {}),
        ("curve_grid", figures.curve_grid,
         ([("row", {"p1": {"a": (x, y3)}, "p2": {"a": (x, y3), "b": (x, y1)}}), ("row", {"p3": {"b": (x, y1)}})],),
         {"suptitle": "a grid"}),
        ("metric_points", figures.metric_points,
         ({"m1": {"a": (["g1", "g2"], [1.0, 2.0], [0.1, None]), "b": (["g1"], [1.5], [np.nan])}},),
         {"suptitle": "points"}),
        ("curve_grid", figures.curve_grid, ({"": {"p": {"a": (x, y3), "b": (x, y1)}}},),
         {"interval": ("iqm", "bootstrap")}),
        ("metric_points", figures.metric_points, ({"m": {"a": (["g1", "g2"], [1.0, 2.0], [(0.8, 1.1), None])}},), {}),
        ("profiles", figures.profiles,
         ({"grid": {"a": {"tau": np.linspace(0, 1, 5), "fraction": np.linspace(1, 0, 5), "low": np.linspace(0.9, 0, 5),
                          "high": np.linspace(1, 0.1, 5)},
                    "b": {"tau": np.linspace(0, 1, 5), "fraction": np.linspace(1, 0, 5), "low": None, "high": None}}},),
         {"suptitle": "profiles"}),
        ("study_forest", figures.study_forest,
         ({"claim 1": [("variant a, long label", [point, one_seed]), ("b", [point, {**point, "mean": None}])],
           "claim 2": [("variant a, long label", [one_seed, point]), ("b", [point, point])]},),
         {"suptitle": "forest"}),
        ("study_verdict_matrix", figures.study_verdict_matrix,
         (["v1", "v2"], ["g1 a", "g1 b", "g2 a"], {("v1", "g1 a"): "holds", ("v2", "g2 a"): "fails",
                                                   ("v1", "g2 a"): "tie"}), {"suptitle": "verdicts"}),
        ("study_heatmaps", figures.study_heatmaps, ({"env: metric": heat, "env: other": heat, "third": heat},),
         {"suptitle": "heat"}),
        ("study_seeds", figures.study_seeds,
         ([{"kind": "hist", "title": "own cluster", "values": [3, 2, 3], "top": 3},
           {"kind": "dots", "title": "numbers", "seeds": [0, 1, 2], "values": [1.0, None, 2.0],
            "groups": ["good", "bad", "other"], "ref": 1.5, "top": None},
           {"kind": "dots", "title": "count", "seeds": [0, 1], "values": [2, 3], "top": 3}],),
         {"suptitle": "per seed"}),
    ]


def test_every_drawing_function_is_exported_and_covered(world):
    names = {n for n, _, _, _ in _calls(world, np.random.default_rng(0))}
    assert names == set(figures.__all__) - {"save", "VERDICT_COLOURS"}
    for n in names:  # module-level, so that a painter process gets it by reference
        f = getattr(figures, n)
        assert f.__qualname__ == n and f.__module__.startswith("warp_sro.figures.")


@pytest.mark.parametrize("name", [n for n, _, _, _ in _calls(gridworld.open_grid(3, 4), np.random.default_rng(0))])
def test_each_figure_writes_a_png_atomically(world, tmp_path, name):
    import matplotlib.pyplot as plt

    calls = {n: (f, a, k) for n, f, a, k in _calls(world, np.random.default_rng(1))}
    f, args, kwargs = calls[name]
    path = tmp_path / f"{name}.png"
    open_before = set(plt.get_fignums())
    got = f(*args, path, **kwargs)
    assert got == path
    data = path.read_bytes()
    assert data[:8] == PNG and len(data) > 1000
    assert sorted(os.listdir(tmp_path)) == [path.name]  # no temporary file left beside it
    assert set(plt.get_fignums()) == open_before  # the figure is closed


def _tiny(path):
    x, y = _curves(2)
    return figures.curve(x, {"a": y[0]}, path, "x", "y")


def test_a_write_into_a_missing_folder_raises_and_leaves_nothing(tmp_path):
    import matplotlib.pyplot as plt

    before = set(plt.get_fignums())
    with pytest.raises(FileNotFoundError):
        _tiny(tmp_path / "missing" / "x.png")
    assert not (tmp_path / "missing").exists() and os.listdir(tmp_path) == []
    assert set(plt.get_fignums()) == before  # closed on failure too


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_write_into_a_read_only_folder_raises_and_leaves_nothing(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(PermissionError):
            _tiny(ro / "x.png")
        assert os.listdir(ro) == []
    finally:
        ro.chmod(0o755)


def test_a_failed_rename_leaves_no_partial_file_and_keeps_the_old_one(tmp_path, monkeypatch):
    """The PNG is written in full to a temporary file, then renamed: when the rename fails (as on a
    full disk or a folder that refuses it) the temporary file is removed and the old figure stays."""
    path = tmp_path / "x.png"
    path.write_bytes(b"old figure")

    def refuse(src, dst):
        assert os.path.getsize(src) > 1000  # the whole PNG was written to the temporary file
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OSError, match="No space left"):
        _tiny(path)
    assert os.listdir(tmp_path) == ["x.png"] and path.read_bytes() == b"old figure"


def test_a_failed_draw_leaves_no_partial_file(tmp_path, monkeypatch):
    """A savefig that fails part-way (bytes already written) leaves neither the temporary file nor
    a torn figure."""
    import matplotlib.figure

    def torn(self, fname, **kwargs):
        with open(fname, "wb") as f:
            f.write(PNG + b"torn")
        raise RuntimeError("the renderer failed")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", torn)
    with pytest.raises(RuntimeError, match="renderer failed"):
        _tiny(tmp_path / "x.png")
    assert os.listdir(tmp_path) == []


def test_one_seed_draws_no_band_and_its_error_is_none():
    mean, err = common.mean_band([[1.0, 2.0, 4.0]])
    np.testing.assert_array_equal(mean, [1.0, 2.0, 4.0])
    assert err is None
    mean, err = common.mean_band([[1.0, 2.0], [3.0, 6.0]])
    np.testing.assert_allclose(mean, [2.0, 4.0])
    np.testing.assert_allclose(err, [1.0, 2.0])  # s.d. (ddof 1) / sqrt(2)


def test_visitation_panels_share_one_colour_scale(monkeypatch, tmp_path):
    """Compared panels share their colour scale: the range over all of them, one colour bar."""
    from warp_sro.figures import grid as fg
    from warp_sro.tabular import gridworld

    seen = {}
    original = fg.save

    def keep(fig, path, **kw):
        seen["fig"] = fig
        seen["clims"] = [im.get_clim() for ax in fig.axes for im in ax.get_images()]
        return original(fig, path, **kw)

    monkeypatch.setattr(fg, "save", keep)
    w = gridworld.load("grid-1")
    few = np.zeros(w.nstate)
    few[:3] = 5
    many = np.arange(w.nstate, dtype=float)
    fg.visitation(w, np.stack([few, many]), [3], ["a", "b"], tmp_path / "v.png")
    assert len(seen["clims"]) == 2 and seen["clims"][0] == seen["clims"][1]
    lo, hi = seen["clims"][0]
    assert lo == pytest.approx(-6.0) and hi == pytest.approx(np.log10(5 / 15 + 1e-6))  # the range over both panels
    assert len(seen["fig"].axes) == 3  # two panels and one colour bar
