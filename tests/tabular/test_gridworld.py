import numpy as np
import pytest
import warp as wp
from conftest import poison
from reference import tabular as ref

from warp_sro.tabular import gridworld


@pytest.mark.parametrize("name,shape,nfree", [("grid-1", (15, 12), 121), ("grid-2", (12, 12), 85),
                                              ("grid-3", (28, 31), 616), ("grid-4", (28, 31), 599)])
def test_builtin_maps(name, shape, nfree):
    w = gridworld.load(name)
    assert w.shape == shape and w.nstate == nfree
    # Transitions: rows of the random-walk matrix sum to one, moves go to 4-neighbours or stay.
    np.testing.assert_allclose(w.transition_matrix().sum(1), 1.0)
    step = np.abs(w.cells[w.next_state] - w.cells[:, None, :]).sum(-1)
    assert step.max() == 1 and (step[:, 0] == 0).all()


def test_actions_and_walls():
    w = gridworld.parse_map("#####\n#...#\n#.#.#\n#####")
    s = w.state_of(1, 1)
    noop, left, right, up, down = w.next_state[s]
    assert noop == s and left == s and up == s  # walls: stay put
    assert tuple(w.cells[right]) == (1, 2) and tuple(w.cells[down]) == (2, 1)
    assert w.bottom_left() == w.state_of(2, 1) and w.top_right() == w.state_of(1, 3)


@pytest.mark.parametrize("text,needle", [
    ("####\n#..#\n###", "line 3 has 3 characters"),
    ("####\n#.x#\n####", "line 2, column 3: unknown character 'x'"),
    ("####\n####", "no free cell"),
    ("####\n#...\n####", "line 2, column 4: free cell on the border"),
    ("#####\n#.#.#\n#####", "not all connected: 1 free cell(s) cannot be reached from line 2, column 2: (line 2, column 4)"),
    ("", "empty"),
])
def test_bad_maps_name_line_and_column(text, needle):
    with pytest.raises(gridworld.MapError, match=None) as err:
        gridworld.parse_map(text, name="bad.txt")
    assert needle in str(err.value) and "bad.txt" in str(err.value)


def test_map_files_and_generated(tmp_path):
    p = tmp_path / "m.txt"
    p.write_text("####\n#..#\n####\n")
    assert gridworld.load(p).nstate == 2
    assert gridworld.load("open-3x4").nstate == 12
    with pytest.raises(FileNotFoundError, match="grid-1"):
        gridworld.load(tmp_path / "missing.txt")
    with pytest.raises(ValueError, match="open-N"):
        gridworld.load("open-0")


@pytest.mark.parametrize("name", ["grid-2", "grid-4", "open-5x7"])
def test_distances_match_one_bfs_per_source(name):
    w = gridworld.load(name)
    d = w.distances()
    np.testing.assert_array_equal(d, ref.distances(w.next_state))
    assert (d == d.T).all() and (np.diag(d) == 0).all() and d.min() >= 0  # moves are reversible, maps connected
    if name.startswith("open"):  # no walls inside: the shortest path is the Manhattan distance
        np.testing.assert_array_equal(d, np.abs(w.cells[:, None, :] - w.cells[None, :, :]).sum(-1))


def test_step_kernel(device, rng):
    w = gridworld.load("grid-2")
    table = w.device_table(device)
    s = rng.integers(0, w.nstate, (3, 17)).astype(np.int32)
    a = rng.integers(0, 5, (3, 17)).astype(np.int32)
    out = poison(wp.empty((3, 17), dtype=wp.int32, device=device))
    gridworld.step(table, wp.array(s, device=device), wp.array(a, device=device), out)
    np.testing.assert_array_equal(out.numpy(), w.next_state[s, a])


def test_random_walk_kernel(device, rng):
    w = gridworld.load("grid-1")
    walkers = gridworld.RandomWalkers(w, 2, 33, seed=7, device=device)
    s0 = walkers.state.numpy().copy()
    r0 = walkers.rng.numpy().astype(np.uint64)  # astype copies
    np.testing.assert_array_equal(r0.ravel(), ref.init_rng(7, 66))
    poison(walkers.state_prev)
    walkers.advance(3)
    s1, sp, r1 = ref.random_walk_step(w.next_state, s0.ravel(), r0.ravel(), 3)
    np.testing.assert_array_equal(walkers.state.numpy().ravel(), s1)
    np.testing.assert_array_equal(walkers.state_prev.numpy().ravel(), sp)
    np.testing.assert_array_equal(walkers.rng.numpy().ravel().astype(np.uint64), r1)
    # Uniform policy: over many steps each action is taken about 1/5 of the time.
    counts = np.zeros(5)
    st = ref.Stream(ref.init_rng(3, 20000))
    counts += np.bincount(st.randi(0, 5), minlength=5)
    assert np.all(np.abs(counts / counts.sum() - 0.2) < 0.01)


def _not_built(*a, **k):
    raise AssertionError("the map was built")


@pytest.mark.parametrize("name, text", [("open-2000", "open-2000x2000: 2,000 x 2,000 = 4,000,000"),
                                        ("open-1x1048577", "open-1x1048577: 1 x 1,048,577 = 1,048,577"),
                                        ("open-100000", "open-100000x100000: 100,000 x 100,000 = 10,000,000,000")])
def test_an_open_map_above_the_limit_is_refused_before_it_is_built(monkeypatch, name, text):
    monkeypatch.setattr(gridworld, "parse_map", _not_built)
    with pytest.raises(gridworld.MapError) as err:
        gridworld.load(name)
    assert str(err.value) == (f"{text} free cells; a map has at most 1,048,576 free cells (gridworld.MAX_CELLS: the "
                              "SR of that many states, nstate^2 float32, is 4 TiB); choose a smaller map")


def test_the_largest_open_map_is_allowed(monkeypatch):
    assert gridworld.MAX_CELLS == 2**20
    monkeypatch.setattr(gridworld, "parse_map", _not_built)
    with pytest.raises(AssertionError, match="the map was built"):  # 1 x 2^20 cells: within the limit
        gridworld.load("open-1x1048576")


def test_a_map_file_above_the_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    big = tmp_path / "big.txt"
    with big.open("wb") as f:  # a sparse file: its size, not its bytes
        f.truncate(gridworld.MAX_MAP_BYTES + 1)
    monkeypatch.setattr(type(big), "read_text", lambda self, *a, **k: pytest.fail("the file was read"))
    with pytest.raises(gridworld.MapError, match=r"big.txt: 16,777,217 bytes; a map file is 16,777,216 bytes at most"):
        gridworld.load(str(big))
    monkeypatch.undo()
    many = "\n".join(["#" * 1026] + ["#" + "." * 1024 + "#"] * 1025 + ["#" * 1026])  # 1,049,600 free cells
    monkeypatch.setattr(gridworld.np, "array", _not_built)
    with pytest.raises(gridworld.MapError, match=r"^<map>: 1,049,600 free cells; a map has at most 1,048,576"):
        gridworld.parse_map(many)


def test_open_100000_on_the_command_line_is_refused_at_once(tmp_path, capsys):
    from warp_sro import cli

    out = tmp_path / "x"
    assert cli.main(["evaluate", "--env", "open-100000", "--quiet", "--out", str(out)]) == 2
    assert "10,000,000,000 free cells; a map has at most 1,048,576 free cells" in capsys.readouterr().err
    assert not out.exists()
