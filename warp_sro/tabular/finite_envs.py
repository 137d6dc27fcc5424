"""The env side of Successor Options on finite gymnasium environments (``warp_sro.tabular.finite``): which
envs are finite (``check_spaces``: Discrete observations and actions, or one clear refusal naming
the space and the fix), making them (``make_env``, ``make_vec``: a sync vector env), how their
states sit on a grid for drawing (``grid_layout``), what identifies one (``env_digest``, checked
when options are loaded), and MiniGrid as a finite env (``MiniGridStates``).

MiniGridStates: the agent's (x, y, direction) as one Discrete state, s = 4 * cell + direction over
the cells the agent can stand on (row-major), and the three moving actions (0 turn left, 1 turn
right, 2 forward: MiniGrid's numbers). The layout is drawn once, from ``layout_seed``, and kept for
every episode (MiniGrid draws a new one at each reset otherwise, e.g. FourRooms' doors and goal), so
the env is one finite MDP; each episode starts from a uniformly random free cell and direction
(``random_start``), as the grid world's random walkers do. A layout with objects that have a state
of their own (a key, a door, a ball, a box: DoorKey) is refused, naming them, since (x, y,
direction) would drop it. It reads the env's grid and agent only;
the ``minigrid`` package registers the ``MiniGrid-*`` ids (``pip install 'warp-sro[minigrid]'``)."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import json

import gymnasium as gym
import numpy as np

from warp_sro.base.config import ConfigError

TILES = {"wall": "#", "goal": "G", "lava": "L", "door": "D", "floor": ".", "key": "K", "ball": "B", "box": "X"}
# Objects with a state of their own (what it is), which MiniGridStates' (x, y, direction) would drop.
STATEFUL = {"key": "carried or not", "door": "open, closed or locked", "ball": "carried or where it lies",
            "box": "carried, opened or where it lies"}


class MiniGridStates(gym.Wrapper):
    """MiniGrid with observations s = 4 * cell + direction (Discrete(4 * cells)) and actions
    Discrete(3). skip_image: the 7 x 7 x 3 image observation, which nothing reads here, is not
    computed at each step (a step then takes about a twentieth of the time)."""

    def __init__(self, env: gym.Env, layout_seed: int = 0, random_start: bool = True, skip_image: bool = True):
        super().__init__(env)
        self.layout_seed, self.random_start = int(layout_seed), bool(random_start)
        u = env.unwrapped
        env.reset(seed=self.layout_seed)
        grid = u.grid
        self.width, self.height = int(u.width), int(u.height)
        tiles = np.full((self.height, self.width), ".", dtype="<U1")
        cells, starts = [], []
        for y in range(self.height):
            for x in range(self.width):
                obj = grid.get(x, y)
                if obj is not None:
                    tiles[y, x] = TILES.get(obj.type, "?")
                if obj is None or obj.can_overlap():
                    if obj is None:
                        starts.append(len(cells))
                    cells.append((y, x))
        movable = sorted({grid.get(x, y).type for y in range(self.height) for x in range(self.width)
                          if grid.get(x, y) is not None and grid.get(x, y).type in STATEFUL})
        if movable:
            name = getattr(env.spec, "id", None) or type(u).__name__
            raise SpaceError(f"{name}: its layout has {' and '.join(f'a {t}' for t in movable)}, whose state "
                             f"({', '.join(STATEFUL[t] for t in movable)}) the agent's (x, y, direction) does not hold; "
                             "warp-sro refuses it rather than drop that state: use a MiniGrid env without keys, doors, "
                             "balls or boxes (MiniGrid-FourRooms-v0, MiniGrid-Empty-*)")
        self.cells = np.array(cells, dtype=np.int32)  # [row, col] = [y, x]
        self.starts = np.array(starts, dtype=np.int64)  # the cells an episode may start on (nothing there)
        self.index = {(int(x), int(y)): i for i, (y, x) in enumerate(cells)}
        self.tiles = tiles
        self.observation_space = gym.spaces.Discrete(4 * len(cells))
        self.action_space = gym.spaces.Discrete(3)
        self._rng = np.random.default_rng(self.layout_seed)
        if skip_image:
            obs = u.gen_obs()
            # the first image again (a copy: gymnasium's checker wants new data each step); the state
            # index is the observation
            u.gen_obs = lambda: {key: v.copy() if isinstance(v, np.ndarray) else v for key, v in obs.items()}

    @property
    def state_layout(self):
        """(tiles (rows, cols), cells (nstate, 2) [row, col], direction (nstate,)) for drawing."""
        return self.tiles, np.repeat(self.cells, 4, axis=0), np.tile(np.arange(4, dtype=np.int32), len(self.cells))

    def state(self) -> int:
        u = self.env.unwrapped
        x, y = u.agent_pos
        return 4 * self.index[(int(x), int(y))] + int(u.agent_dir)

    def set_state(self, s: int):
        """Put the agent in state s (cell s // 4, direction s % 4), as a start."""
        y, x = self.cells[int(s) // 4]
        u = self.env.unwrapped
        u.agent_pos, u.agent_dir = (int(x), int(y)), int(s) % 4

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        _, info = self.env.reset(seed=self.layout_seed)  # the same layout every episode
        if self.random_start:
            u = self.env.unwrapped
            y, x = self.cells[self._rng.choice(self.starts)]
            u.agent_pos, u.agent_dir = (int(x), int(y)), int(self._rng.integers(4))
        return self.state(), info

    def step(self, action):
        _, reward, terminated, truncated, info = self.env.step(int(action))
        return self.state(), reward, terminated, truncated, info


class SpaceError(ValueError):
    """An environment whose observation or action space is not finite (Discrete)."""


def env_name(env) -> str:
    spec = getattr(env, "spec", None)
    return spec.id if spec is not None and spec.id else type(getattr(env, "unwrapped", env)).__name__


def check_spaces(env, name: str | None = None) -> tuple[int, int, int, int]:
    """(nstate, nactions, first observation, first action) of an env (or vector env) whose spaces are
    Discrete; any other space is refused naming it and the fix."""
    name = name or env_name(env)
    obs = getattr(env, "single_observation_space", env.observation_space)
    act = getattr(env, "single_action_space", env.action_space)
    fix = {"observation": "wrap it in a gymnasium.ObservationWrapper whose observation_space is Discrete(n) "
                          "(a state index), e.g. warp_sro.tabular.finite_envs.MiniGridStates for MiniGrid",
           "action": "wrap it in a gymnasium.ActionWrapper with a Discrete action space (a finite set of actions)"}
    for what, space in (("observation", obs), ("action", act)):
        if not isinstance(space, gym.spaces.Discrete):
            raise SpaceError(f"{name}: {what} space {space} is not Discrete; warp-sro discovers options on "
                             f"finite (Discrete) spaces; {fix[what]}")
    return int(obs.n), int(act.n), int(obs.start), int(act.start)


def _needs_minigrid(env_id: str):
    if env_id.startswith("MiniGrid-"):
        try:
            importlib.import_module("minigrid")  # registers the MiniGrid-* ids
        except ImportError:
            raise ConfigError("gym", env_id, "needs the minigrid package: pip install 'warp-sro[minigrid]' "
                              "(or pip install minigrid)") from None
        return [MiniGridStates]
    return []


def make_env(env_id: str, **kwargs) -> gym.Env:
    """One env of a gymnasium id (a MiniGrid id wrapped as ``MiniGridStates``); an unknown id is a
    ``ConfigError`` naming it."""
    wrappers = _needs_minigrid(env_id)
    try:
        env = gym.make(env_id, **kwargs)
    except gym.error.Error as err:
        raise ConfigError("gym", env_id, f"{err}") from None
    for w in wrappers:
        env = w(env)
    return env


def make_vec(env_id: str, num_envs: int, **kwargs):
    """``num_envs`` copies of ``env_id`` in a gymnasium sync vector env (autoreset NEXT_STEP)."""
    wrappers = _needs_minigrid(env_id)
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync", wrappers=wrappers or None, **kwargs)



@dataclasses.dataclass
class Layout:
    """How the states of an env sit on a grid, for drawing: tiles (rows, cols) one-character strings
    ('#' wall, '.' free, 'S' start, 'G' goal, 'H' hole, 'C' cliff, 'L' lava); cells (nstate, 2) the
    [row, col] of each state; direction (nstate,) 0..3 (east, south, west, north) or None."""

    tiles: np.ndarray
    cells: np.ndarray
    direction: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.tiles.shape)


def grid_layout(env) -> Layout | None:
    """The grid of a FrozenLake-like env (``desc`` with one state per cell), CliffWalking (4 x 12,
    the cliff on the bottom row) or a ``MiniGridStates`` env; None for any other env (Taxi)."""
    u = env.unwrapped
    n = check_spaces(env)[0]
    try:
        with_layout = env.get_wrapper_attr("state_layout")
    except AttributeError:
        with_layout = None
    if with_layout is not None:
        tiles, cells, direction = with_layout
        return Layout(tiles, cells, direction)
    desc = getattr(u, "desc", None)
    if desc is not None and np.asarray(desc).size == n:
        tiles = np.char.decode(np.asarray(desc), "utf-8") if np.asarray(desc).dtype.kind == "S" else np.asarray(desc)
        tiles = np.where(tiles == "F", ".", tiles)
    elif type(u).__name__ == "CliffWalkingEnv" and int(np.prod(u.shape)) == n:
        tiles = np.full(u.shape, ".", dtype="<U1")
        tiles[-1, 1:-1], tiles[-1, 0], tiles[-1, -1] = "C", "S", "G"
    else:
        return None
    rows, cols = tiles.shape
    cells = np.stack(np.divmod(np.arange(n), cols), axis=1).astype(np.int32)  # s = row * cols + col
    return Layout(tiles.astype("<U1"), cells)


def _identifying_kwargs(env, spec) -> dict:
    """The env's keyword arguments, less those given explicitly with the value the env's constructor
    takes without them (FrozenLake-v1 made with is_slippery=True is FrozenLake-v1)."""
    if spec is None:
        return {}
    kwargs = dict(spec.kwargs)
    try:
        registered = dict(gym.spec(spec.id).kwargs)
    except Exception:  # an env made from an EnvSpec that is not registered
        registered = {}
    try:
        params = inspect.signature(type(env.unwrapped).__init__).parameters
    except (TypeError, ValueError):
        return kwargs
    defaults = {k: p.default for k, p in params.items() if p.default is not inspect.Parameter.empty}
    return {k: v for k, v in kwargs.items() if k in registered or k not in defaults or defaults[k] != v}


def env_digest(env) -> str:
    """SHA-256 of what identifies a finite env: its id and keyword arguments, the sizes of its spaces
    and its grid layout (where it has one)."""
    spec = getattr(env, "spec", None)
    nstate, nactions, _, _ = check_spaces(env)
    layout = grid_layout(env)
    ident = {"env": env_name(env), "kwargs": _identifying_kwargs(env, spec), "nstate": nstate,
             "nactions": nactions, "tiles": layout.tiles.tolist() if layout is not None else None}
    return hashlib.sha256(json.dumps(ident, sort_keys=True, default=repr).encode()).hexdigest()
