"""Grid worlds: map loading and validation, the deterministic 5-action transition table,
and the batched walker step.

A map is text, one line per row: ``#`` a wall, ``.`` a free cell; row 0 is the top line.
Free cells are the states, numbered in row-major order. The four maps of the paper ship as
``grid-1`` ... ``grid-4``; any other map loads from a file in the same format.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from importlib import resources
from pathlib import Path

import numpy as np
import warp as wp

from warp_sro.base import device as _device
from warp_sro.kernels import constants as _kc
from warp_sro.kernels import grid as _k

# Actions (paper Section 4.1): no-op, left, right, up, down (their count lives in kernels/constants.py).
ACTIONS = ("noop", "left", "right", "up", "down")
NUM_ACTIONS = int(_kc.NUM_ACTIONS)
assert len(ACTIONS) == NUM_ACTIONS
# (drow, dcol) of each action; row 0 is the top line, so "up" is drow = -1.
ACTION_DELTAS = ((0, 0), (0, -1), (0, 1), (-1, 0), (1, 0))

BUILTIN_MAPS = ("grid-1", "grid-2", "grid-3", "grid-4", "corridor")  # corridor: two rooms joined by a 32-cell corridor (ours, for the incremental study)

WALL, FREE = "#", "."

# The largest map: 2^20 free cells. Its SR (nstate^2 float32) alone is 4 TiB, more than any one
# device holds, so nothing is lost by refusing more; the refusal comes before the map is built
# (open-N / open-RxC: from the numbers; a map file: from its size and its count of free cells).
MAX_CELLS = 2**20
MAX_MAP_BYTES = 16 * MAX_CELLS  # a map file's size (walls and line ends included) 16 MiB at most


class MapError(ValueError):
    """A map text that is not a valid grid world; the message names the line and column."""


@dataclasses.dataclass(frozen=True)
class GridWorld:
    """A validated grid world.

    Attributes:
        name: map name (``grid-3``) or the file it came from.
        free: (rows, cols) bool, True where the cell is free.
        cells: (nstate, 2) int32, the [row, col] of each state, row-major.
        state_index: (rows, cols) int32, the state of each free cell, -1 on walls.
        next_state: (nstate, 5) int32, the deterministic successor of each (state, action);
            a move into a wall stays put.
    """

    name: str
    free: np.ndarray
    cells: np.ndarray
    state_index: np.ndarray
    next_state: np.ndarray

    @property
    def nstate(self) -> int:
        return int(self.cells.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.free.shape)

    def state_of(self, row: int, col: int) -> int:
        """The state index of free cell (row, col)."""
        s = int(self.state_index[row, col]) if 0 <= row < self.shape[0] and 0 <= col < self.shape[1] else -1
        if s < 0:
            raise ValueError(f"cell (row {row}, col {col}) of {self.name} is not a free cell")
        return s

    def transition_matrix(self) -> np.ndarray:
        """P (nstate, nstate) of the uniform random policy over the 5 actions (float64)."""
        P = np.zeros((self.nstate, self.nstate))
        np.add.at(P, (np.repeat(np.arange(self.nstate), NUM_ACTIONS), self.next_state.ravel()), 1.0 / NUM_ACTIONS)
        return P

    def distances(self) -> np.ndarray:
        """All-pairs shortest-path lengths (nstate, nstate) in moves (-1 where unreachable): a
        breadth-first search from every state, a Warp CPU kernel thread each (O(5 nstate^2), a few
        milliseconds for grid-3). Computed once per world and kept (read-only)."""
        kept = self.__dict__.get("_distances")
        if kept is not None:
            return kept
        n = self.nstate
        dist = wp.empty((n, n), dtype=wp.int32, device="cpu")
        queue = wp.empty((n, n), dtype=wp.int32, device="cpu")
        wp.launch(_k._distances, dim=n, inputs=[self.device_table("cpu")], outputs=[dist, queue], device="cpu")
        dist = dist.numpy().copy()
        dist.setflags(write=False)
        object.__setattr__(self, "_distances", dist)  # a frozen dataclass: its one cache
        return dist

    def bottom_left(self) -> int:
        """The free cell with the largest row, then the smallest column (the paper's start)."""
        order = np.lexsort((self.cells[:, 1], -self.cells[:, 0]))
        return int(order[0])

    def top_right(self) -> int:
        """The free cell with the smallest row, then the largest column (the paper's goal)."""
        order = np.lexsort((-self.cells[:, 1], self.cells[:, 0]))
        return int(order[0])

    def to_grid(self, values: np.ndarray, fill: float = np.nan) -> np.ndarray:
        """Scatter per-state values (..., nstate) onto the map (..., rows, cols); walls get ``fill``."""
        values = np.asarray(values)
        out = np.full(values.shape[:-1] + self.shape, fill, dtype=np.result_type(values.dtype, np.float32))
        out[..., self.cells[:, 0], self.cells[:, 1]] = values
        return out

    def device_table(self, device) -> wp.array:
        """The transition table as a (nstate, 5) int32 Warp array on ``device``."""
        return wp.array(self.next_state, dtype=wp.int32, device=_device.get(device))


def parse_map(text: str, name: str = "<map>") -> GridWorld:
    """Parse and validate a map text; raise MapError naming the line and column of a fault."""
    nfree = text.count(FREE)
    if nfree > MAX_CELLS:
        raise MapError(f"{name}: {nfree:,} free cells; {_limit()}")
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise MapError(f"{name}: the map is empty; write one text line per row of '#' (wall) and '.' (free)")
    width = len(lines[0])
    for r, line in enumerate(lines):
        if len(line) != width:
            raise MapError(
                f"{name}: line {r + 1} has {len(line)} characters but line 1 has {width}; "
                "every row must have the same length (ragged rows)"
            )
        for c, ch in enumerate(line):
            if ch not in (WALL, FREE):
                raise MapError(
                    f"{name}: line {r + 1}, column {c + 1}: unknown character {ch!r}; "
                    f"use '{WALL}' for a wall and '{FREE}' for a free cell"
                )
    free = np.array([[ch == FREE for ch in line] for line in lines], dtype=bool)
    rows, cols = free.shape
    if not free.any():
        raise MapError(f"{name}: the map has no free cell ('{FREE}'); a grid world needs at least one state")
    for r, c in zip(*np.nonzero(free)):
        if r in (0, rows - 1) or c in (0, cols - 1):
            raise MapError(
                f"{name}: line {r + 1}, column {c + 1}: free cell on the border; "
                f"free cells must be enclosed by walls ('{WALL}') on every side"
            )
    cells = np.argwhere(free).astype(np.int32)
    state_index = np.full(free.shape, -1, dtype=np.int32)
    state_index[cells[:, 0], cells[:, 1]] = np.arange(len(cells), dtype=np.int32)
    next_state = np.empty((len(cells), NUM_ACTIONS), dtype=np.int32)
    for a, (dr, dc) in enumerate(ACTION_DELTAS):
        target = state_index[cells[:, 0] + dr, cells[:, 1] + dc]
        next_state[:, a] = np.where(target >= 0, target, np.arange(len(cells)))
    # Connectivity: BFS from the first free cell.
    seen = np.zeros(len(cells), dtype=bool)
    seen[0] = True
    queue = deque([0])
    while queue:
        s = queue.popleft()
        for s2 in next_state[s]:
            if not seen[s2]:
                seen[s2] = True
                queue.append(s2)
    if not seen.all():
        r0, c0 = cells[0]
        lost = cells[~seen]
        listed = ", ".join(f"(line {r + 1}, column {c + 1})" for r, c in lost[:5])
        more = f" and {len(lost) - 5} more" if len(lost) > 5 else ""
        raise MapError(
            f"{name}: free cells are not all connected: {len(lost)} free cell(s) cannot be reached from "
            f"line {r0 + 1}, column {c0 + 1}: {listed}{more}; open a path or wall them off"
        )
    return GridWorld(name=name, free=free, cells=cells, state_index=state_index, next_state=next_state)


def load(name_or_path: str | Path) -> GridWorld:
    """Load a built-in map (``grid-1`` ... ``grid-4``) or a map file; ``open-N`` or ``open-RxC``
    generates an open room of N x N (R x C) free cells inside a wall, for scaling studies."""
    key = str(name_or_path)
    if key in BUILTIN_MAPS:
        text = resources.files("warp_sro").joinpath("maps", f"{key}.txt").read_text()
        return parse_map(text, name=key)
    if key.startswith("open-") and not Path(key).exists():
        return open_grid(*_parse_size(key[5:], key))
    path = Path(key)
    if not path.is_file():
        raise FileNotFoundError(
            f"no map named {key!r}: use one of {', '.join(BUILTIN_MAPS)}, open-N / open-RxC, or a path to a map file"
        )
    size = path.stat().st_size
    if size > MAX_MAP_BYTES:
        raise MapError(f"map file {path}: {size:,} bytes; a map file is {MAX_MAP_BYTES:,} bytes at most "
                       f"(MAX_MAP_BYTES) and holds at most {MAX_CELLS:,} free cells (MAX_CELLS)")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise MapError(f"map file {path}: not a text file (a map is lines of '#' and '.')") from None
    try:
        return parse_map(text, name=str(path))
    except MapError as err:
        msg = str(err)
        raise MapError(msg if str(path) in msg else f"map file {path}: {msg}") from None


def _parse_size(text: str, key: str) -> tuple[int, int]:
    try:
        parts = [int(p) for p in text.lower().split("x")]
    except ValueError:
        parts = []
    if len(parts) not in (1, 2) or min(parts) < 1:
        raise ValueError(f"{key!r}: write open-N or open-RxC with positive integers, e.g. open-100")
    return (parts[0], parts[-1])


def _limit() -> str:
    return (f"a map has at most {MAX_CELLS:,} free cells (gridworld.MAX_CELLS: the SR of that many states, "
            f"nstate^2 float32, is {4 * MAX_CELLS**2 / 2**40:.0f} TiB); choose a smaller map")


def open_grid(rows: int, cols: int) -> GridWorld:
    """An open room of rows x cols free cells surrounded by one wall; more than ``MAX_CELLS``
    cells are refused before anything is built."""
    if rows * cols > MAX_CELLS:
        raise MapError(f"open-{rows}x{cols}: {rows:,} x {cols:,} = {rows * cols:,} free cells; {_limit()}")
    lines = [WALL * (cols + 2)] + [WALL + FREE * cols + WALL for _ in range(rows)] + [WALL * (cols + 2)]
    return parse_map("\n".join(lines), name=f"open-{rows}x{cols}")


def step(table: wp.array, state: wp.array, action: wp.array, state_out: wp.array | None = None) -> wp.array:
    """Batched step: state_out[w, i] = next_state[state[w, i], action[w, i]].

    Args:
        table: (nstate, 5) int32 transition table (``GridWorld.device_table``).
        state: (nworld, nwalker) int32 on the table's device.
        action: (nworld, nwalker) int32 on the table's device.
        state_out: where to write the next states (a new array if None).
    """
    if state.shape != action.shape or state.ndim != 2:
        raise ValueError(f"state {state.shape} and action {action.shape} must both be (nworld, nwalker)")
    if state_out is None:
        state_out = wp.empty_like(state)
    wp.launch(_k._step, dim=state.shape, inputs=[table, state, action], outputs=[state_out], device=table.device)
    return state_out


class RandomWalkers:
    """(nworld, nwalker) walkers under the uniform random policy, each with its own RNG stream.

    After ``advance()``, ``state_prev`` holds s and ``state`` holds s' of the transition just taken.
    """

    def __init__(self, world: GridWorld, nworld: int, nwalker: int, seed: int, device=None, start=None):
        if nworld < 1 or nwalker < 1:
            raise ValueError(f"nworld ({nworld}) and nwalker ({nwalker}) must be at least 1")
        self.device = _device.get(device)
        self.table = world.device_table(self.device)
        rng = np.random.default_rng(seed)
        if start is None:
            s0 = rng.integers(0, world.nstate, size=(nworld, nwalker), dtype=np.int32)
        else:
            s0 = np.broadcast_to(np.asarray(start, dtype=np.int32), (nworld, nwalker)).copy()
        self.state = wp.array(s0, dtype=wp.int32, device=self.device)
        self.state_prev = wp.array(s0, dtype=wp.int32, device=self.device)
        self.rng = init_rng(seed, (nworld, nwalker), self.device)

    def advance(self, nstep: int = 1):
        """Take ``nstep`` uniform-random steps with every walker (one launch)."""
        wp.launch(
            _k._random_walk_step,
            dim=self.state.shape,
            inputs=[self.table, int(nstep)],
            outputs=[self.state, self.state_prev, self.rng],
            device=self.device,
        )


SEED_LIMIT = 2**31  # rand_init takes a 31-bit seed: larger seeds would repeat smaller ones' streams


def check_stream_seed(seed) -> int:
    """A seed the worlds' random streams can take (0 .. 2**31 - 1), else a ValueError saying why."""
    if not 0 <= int(seed) < SEED_LIMIT:
        raise ValueError(f"seed={seed}: the worlds' random streams take seeds 0..{SEED_LIMIT - 1:,} (Warp's rand_init "
                         "has 31 bits of seed; a larger one would repeat a smaller one's episodes)")
    return int(seed)


def init_rng(seed: int, shape, device, offset: int = 0) -> wp.array:
    """Per-thread RNG states: rng[idx] = rand_init(seed, offset + flat index) (the offset places a
    shard of a batch in the whole batch's streams)."""
    rng = wp.empty(shape, dtype=wp.uint32, device=device)
    flat = rng.reshape(-1)
    wp.launch(_k.init_rng_streams, dim=flat.shape[0], inputs=[int(seed) & 0x7FFFFFFF, int(offset)], outputs=[flat],
              device=device)
    return rng
