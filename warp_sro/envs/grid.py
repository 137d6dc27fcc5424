"""The paper's grid worlds as gymnasium environments (paper Section 4.1).

``GridWorldEnv``: one world, ``gymnasium.make("warp_sro/GridWorld-v0", map="grid-1", ...)``.
``GridWorldVectorEnv``: N worlds stepped in one Warp launch on the CPU or a GPU,
``gymnasium.make_vec("warp_sro/GridWorld-v0", num_envs=N, device="cpu" | "cuda", ...)``.

The task is the one the project's SMDP evaluation learns (``warp_sro.tabular.smdp``, ``kernels/smdp.py``):
the 5 actions of ``warp_sro.tabular.gridworld.ACTIONS`` (0 no-op, 1 left, 2 right, 3 up, 4 down) with its
deterministic ``next_state`` table (a move into a wall stays put); reward ``goal_reward`` (+10,
``SMDPConfig.goal_reward``) on the step that reaches the goal, which terminates the episode, and
``step_reward`` (0) on every other step; episodes truncated after ``max_episode_steps`` (1000, the
learner's ``SMDPConfig.train_horizon``). Start and goal are fixed (a state index or a (row, col)
cell) or, where None, drawn per episode uniformly from the free cells with start != goal.
Observations: ``"index"`` the free-state index (``Discrete(nstate)``, row-major over the free
cells), ``"rowcol"`` the cell (``MultiDiscrete([rows, cols])``), ``"onehot"`` (``Box``, float32).
``info["goal"]`` is the goal's state index.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import warp as wp
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from warp_sro.base import device as _device
from warp_sro.base import memory
from warp_sro.base.config import INT32_MAX
from warp_sro.kernels import env as _k
from warp_sro.tabular.gridworld import NUM_ACTIONS, GridWorld, check_stream_seed, init_rng, load
from warp_sro.tabular.smdp import SMDPConfig

OBS_MODES = {"index": int(_k.OBS_INDEX), "rowcol": int(_k.OBS_ROWCOL), "onehot": int(_k.OBS_ONEHOT),
             "index+goal": int(_k.OBS_INDEX)}  # the goal's index beside the agent's (on the host)
# Named cells a start or goal may be given as: the paper's start and goal.
NAMED_CELLS = {"bottom-left": GridWorld.bottom_left, "top-right": GridWorld.top_right}
GOAL_REWARD = SMDPConfig.goal_reward  # +10 on reaching the goal
STEP_REWARD = 0.0
MAX_EPISODE_STEPS = SMDPConfig.train_horizon  # 1000
# Frame colours (RGB): wall, free cell, goal, agent.
COLORS = {"wall": (40, 40, 40), "free": (235, 235, 235), "goal": (60, 180, 75), "agent": (230, 25, 75)}
METADATA = {"render_modes": ["rgb_array"], "render_fps": 10}


def as_world(map) -> GridWorld:
    """A GridWorld from a map name (grid-1 ... grid-4, corridor, open-N), a map file, or itself."""
    return map if isinstance(map, GridWorld) else load(map if isinstance(map, (str, Path)) else str(map))


def cell_state(world: GridWorld, cell, what: str) -> int:
    """A state index from None (-1: drawn per episode), a state index, a free (row, col) cell, or a
    name of ``NAMED_CELLS`` ("top-right": the paper's goal, "bottom-left": its start)."""
    if cell is None:
        return -1
    if isinstance(cell, str):
        if cell not in NAMED_CELLS:
            raise ValueError(f"{what}={cell!r}: name one of {', '.join(NAMED_CELLS)}, or give a state index or a "
                             "(row, col) cell")
        return int(NAMED_CELLS[cell](world))
    if isinstance(cell, (int, np.integer)):
        if not 0 <= int(cell) < world.nstate:
            raise ValueError(f"{what}={cell} is not a state of {world.name}: a state index is 0..{world.nstate - 1} "
                             "(free cells in row-major order), or give a (row, col) cell")
        return int(cell)
    try:
        row, col = (int(x) for x in cell)
    except (TypeError, ValueError):
        raise ValueError(f"{what}={cell!r}: give None (drawn per episode), a state index or a (row, col) cell") from None
    try:
        return world.state_of(row, col)
    except ValueError as err:
        raise ValueError(f"{what}=({row}, {col}): {err}; choose a '.' cell of the map") from None


def task_states(world: GridWorld, start, goal) -> tuple[int, int]:
    s, g = cell_state(world, start, "start"), cell_state(world, goal, "goal")
    if world.nstate < 2:
        raise ValueError(f"{world.name} has one free cell: a start and a different goal need at least two")
    if s >= 0 and s == g:
        raise ValueError(f"start and goal are the same state ({s}) of {world.name}: give different cells")
    return s, g


def observation_space(world: GridWorld, obs: str) -> gym.Space:
    """The observation space of one world for an encoding in ``OBS_MODES``."""
    if obs not in OBS_MODES:
        raise ValueError(f"obs={obs!r}: choose one of {', '.join(OBS_MODES)}")
    if obs == "index":
        return gym.spaces.Discrete(world.nstate)
    if obs == "index+goal":
        return gym.spaces.MultiDiscrete([world.nstate, world.nstate])
    if obs == "rowcol":
        return gym.spaces.MultiDiscrete(list(world.shape))
    return gym.spaces.Box(0.0, 1.0, (world.nstate,), np.float32)


def encode(world: GridWorld, obs: str, states: np.ndarray, goals: np.ndarray | None = None) -> np.ndarray:
    """The observations (..., obs shape) of states (...,) on the host (fresh arrays); "index+goal"
    needs the goals (...,) too."""
    states = np.asarray(states)
    if obs == "index":
        return states.astype(np.int64)
    if obs == "index+goal":
        return np.stack([states, np.broadcast_to(goals, states.shape)], axis=-1).astype(np.int64)
    if obs == "rowcol":
        return world.cells[states].astype(np.int64)
    out = np.zeros((*states.shape, world.nstate), np.float32)
    np.put_along_axis(out, states[..., None].astype(np.int64), 1.0, axis=-1)
    return out


def map_image(world: GridWorld, cell_pixels: int) -> np.ndarray:
    """The map as an RGB image, ``cell_pixels`` pixels a cell: (rows * px, cols * px, 3) uint8."""
    base = np.where(world.free[..., None], COLORS["free"], COLORS["wall"]).astype(np.uint8)
    return np.repeat(np.repeat(base, cell_pixels, axis=0), cell_pixels, axis=1)


def draw(world: GridWorld, image: np.ndarray, state: int, goal: int, cell_pixels: int) -> np.ndarray:
    """A frame: the map image with the goal's cell filled and the agent a square inside its cell."""
    frame = image.copy()
    px, m = cell_pixels, cell_pixels // 4
    (gr, gc), (ar, ac) = world.cells[goal], world.cells[state]
    frame[gr * px:(gr + 1) * px, gc * px:(gc + 1) * px] = COLORS["goal"]
    frame[ar * px + m:(ar + 1) * px - m, ac * px + m:(ac + 1) * px - m] = COLORS["agent"]
    return frame


class GridWorldEnv(gym.Env):
    """One grid world (see the module docstring). The step is a look-up in the map's ``next_state``
    table on the host: a single world gains nothing from a device launch per step.

    Args: map (name, file or GridWorld); start, goal (None: drawn per episode; a state index or a
    (row, col) cell); obs ("index", "rowcol", "onehot"); render_mode (None or "rgb_array");
    goal_reward, step_reward; cell_pixels (frame pixels per cell); device: accepted so that
    ``make_vec(..., vectorization_mode="sync")`` takes the vector env's arguments, and ignored.
    The time limit is ``gymnasium.make``'s ``max_episode_steps`` (TimeLimit; 1000 by default).
    """

    metadata = METADATA

    def __init__(self, map="grid-1", start=None, goal=None, obs: str = "index", render_mode: str | None = None,
                 goal_reward: float = GOAL_REWARD, step_reward: float = STEP_REWARD, cell_pixels: int = 8,
                 device=None):
        self.world = as_world(map)
        self.fixed_start, self.fixed_goal = task_states(self.world, start, goal)
        self.obs_mode = obs
        self.observation_space = observation_space(self.world, obs)
        self.action_space = gym.spaces.Discrete(NUM_ACTIONS)
        if render_mode is not None and render_mode not in METADATA["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: choose None or 'rgb_array'")
        self.render_mode = render_mode
        self.goal_reward, self.step_reward = float(goal_reward), float(step_reward)
        self.cell_pixels = int(cell_pixels)
        self._image = map_image(self.world, self.cell_pixels)
        self.state, self.goal = 0, 1

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        n, s, g = self.world.nstate, self.fixed_start, self.fixed_goal
        # the kernel's draw: uniform start, goal = (start + U{1, ..., n - 1}) mod n
        if s < 0 and g < 0:
            s = int(self.np_random.integers(n))
            g = (s + int(self.np_random.integers(1, n))) % n
        elif s < 0:
            s = (g + int(self.np_random.integers(1, n))) % n
        elif g < 0:
            g = (s + int(self.np_random.integers(1, n))) % n
        self.state, self.goal = s, g
        return self._obs(), {"goal": self.goal}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not one of 0..{NUM_ACTIONS - 1} "
                             f"({', '.join(f'{i} {a}' for i, a in enumerate(('no-op', 'left', 'right', 'up', 'down')))})")
        self.state = int(self.world.next_state[self.state, int(action)])
        terminated = self.state == self.goal
        reward = self.goal_reward if terminated else self.step_reward
        return self._obs(), reward, terminated, False, {"goal": self.goal}

    def _obs(self):
        if self.obs_mode == "index":
            return np.int64(self.state)
        return encode(self.world, self.obs_mode, self.state, self.goal)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        return draw(self.world, self._image, self.state, self.goal, self.cell_pixels)


# Bytes a world of the vector env holds, beside its observations (three copies: the device's, the
# host's and the final observation): its state, RNG, counters, rewards and flags.
WORLD_BYTES = 64


def check_worlds(num_envs: int, space: gym.Space, device):
    """Refuse, before allocating, more worlds than the memory holds (naming how many fit)."""
    per = WORLD_BYTES + 3 * int(np.prod(space.shape or (1,))) * np.dtype(space.dtype or np.int64).itemsize
    have = memory.host_available() if not device.is_cuda else min(memory.host_available(), memory.device_available(device))
    if num_envs * per > have:
        raise ValueError(f"num_envs={num_envs:,}: {memory.size(num_envs * per)} for the worlds, but "
                         f"{memory.size(have)} are free on {device}; at most about {have // per:,} worlds fit")


class GridWorldVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` grid worlds on ``device`` (default "cpu"), every step one Warp launch
    (``kernels/env.py``: step, reward, termination, truncation and autoreset, with a per-world RNG
    stream for drawn starts and goals).

    autoreset_mode: NEXT_STEP (default, gymnasium's: the step after an episode's end resets that
    world, with reward 0 and the action ignored) or SAME_STEP (the step that ends an episode
    resets it and returns the reset observation, the last one in ``info["final_obs"]`` and its info
    in ``info["final_info"]``, masked by ``"_final_obs"``, ``"_final_info"``, as gymnasium 1.x).
    max_episode_steps: truncation after that many steps in an episode (None or 0: never).
    copy: True (default) returns NumPy arrays that no later step overwrites (obs int64 for
    "index"/"rowcol", float32 for "onehot"; reward float32). copy=False (opt-in, for code that
    owns the buffers) returns the env's Warp arrays on its device, overwritten by the next step or
    reset, and takes actions as an int64 Warp array on that device too (a world given an action out
    of range stays put, unreported): no host copy at all. gymnasium's wrappers need copy=True.
    ``reset(seed=s)`` seeds world i's stream as ``rand_init(s, i)``; ``options={"reset_mask": m}``
    resets only the worlds where the bool mask m is True.
    """

    def __init__(self, num_envs: int = 1, map="grid-1", start=None, goal=None, obs: str = "index",
                 max_episode_steps: int | None = MAX_EPISODE_STEPS, device="cpu",
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, copy: bool = True,
                 render_mode: str | None = None, goal_reward: float = GOAL_REWARD,
                 step_reward: float = STEP_REWARD, cell_pixels: int = 8):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs={num_envs}: at least 1 world")
        mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode={mode}: GridWorldVectorEnv resets by itself, NEXT_STEP or SAME_STEP")
        if max_episode_steps is not None and not 0 <= int(max_episode_steps) <= INT32_MAX:
            raise ValueError(f"max_episode_steps={max_episode_steps}: a positive number of steps up to {INT32_MAX:,} "
                             "(the kernel counts steps in int32), or None (no limit)")
        self.world = world = as_world(map)
        self.num_envs = n = int(num_envs)
        self.device = _device.get(device)
        self.copy = bool(copy)
        self.autoreset_mode = mode
        self.metadata = {**METADATA, "autoreset_mode": mode}
        if render_mode is not None and render_mode not in METADATA["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: choose None or 'rgb_array'")
        self.render_mode = render_mode
        self.obs_mode = obs
        self.single_observation_space = observation_space(world, obs)
        if obs == "index+goal" and not copy:
            raise ValueError("obs='index+goal' joins the goal to the observation on the host: it needs copy=True "
                             "(with copy=False read obs='index' and info['goal'], both device arrays)")
        check_worlds(n, self.single_observation_space, self.device)
        obs = "index" if obs == "index+goal" else obs  # the kernel writes the index
        self.single_action_space = gym.spaces.Discrete(NUM_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.cell_pixels = int(cell_pixels)
        self._image = map_image(world, self.cell_pixels)

        start_s, goal_s = task_states(world, start, goal)
        self.task = task = _k.EnvTask()
        task.start, task.goal, task.nstate = start_s, goal_s, world.nstate
        task.max_steps = int(max_episode_steps or 0)
        task.goal_reward, task.step_reward = float(goal_reward), float(step_reward)
        task.same_step = int(mode == AutoresetMode.SAME_STEP)
        task.obs_mode = OBS_MODES[obs]

        dev = self.device
        self.table = world.device_table(dev)
        self.cells = wp.array(world.cells, dtype=wp.int32, device=dev)
        self.worlds = w = _k.EnvWorlds()
        w.state, w.goal = wp.zeros(n, dtype=wp.int32, device=dev), wp.zeros(n, dtype=wp.int32, device=dev)
        w.elapsed, w.done = wp.zeros(n, dtype=wp.int32, device=dev), wp.zeros(n, dtype=wp.int32, device=dev)
        w.rng = wp.zeros(n, dtype=wp.uint32, device=dev)
        self.out = o = _k.EnvOutputs()
        o.obs_index = wp.zeros(n if obs == "index" else 1, dtype=wp.int64, device=dev)
        o.obs_rowcol = wp.zeros((n, 2) if obs == "rowcol" else (1, 2), dtype=wp.int64, device=dev)
        o.obs_onehot = wp.zeros((n, world.nstate) if obs == "onehot" else (1, 1), dtype=float, device=dev)
        o.reward = wp.zeros(n, dtype=float, device=dev)
        o.terminated, o.truncated = wp.zeros(n, dtype=wp.bool, device=dev), wp.zeros(n, dtype=wp.bool, device=dev)
        o.final_state, o.final_goal = wp.full(n, -1, dtype=wp.int32, device=dev), wp.full(n, -1, dtype=wp.int32, device=dev)
        o.option_steps = wp.zeros(n, dtype=wp.int32, device=dev)
        o.goal, o.bad_choice = wp.zeros(n, dtype=wp.int64, device=dev), wp.zeros(1, dtype=wp.int32, device=dev)
        self.obs_buffer = {"index": o.obs_index, "rowcol": o.obs_rowcol, "onehot": o.obs_onehot}[obs]
        self.choice = wp.zeros(n, dtype=wp.int64, device=dev)
        self.reset_mask = wp.ones(n, dtype=wp.int32, device=dev)
        # Host mirrors: on the CPU the device arrays themselves (NumPy views); on a GPU pinned buffers.
        names = ("choice", "reset_mask", "obs", "goal", "reward", "terminated", "truncated", "final_state",
                 "final_goal", "option_steps", "bad_choice")
        arrays = (self.choice, self.reset_mask, self.obs_buffer, o.goal, o.reward, o.terminated, o.truncated,
                  o.final_state, o.final_goal, o.option_steps, o.bad_choice)
        self._dev = dict(zip(names, arrays))
        self._host = self._dev if dev.is_cpu else {k: wp.empty(a.shape, a.dtype, device="cpu", pinned=True)
                                                    for k, a in self._dev.items()}
        self._np = {k: a.numpy() for k, a in self._host.items()}
        self.no_options = self.device_options(np.zeros((0, world.nstate), np.int32), np.ones((0, world.nstate), np.int32))
        self._launches = {}
        self._seeded = False
        self._every = np.ones(n, bool)

    # --- options (used by warp_sro.envs.options.VectorOptionsWrapper)
    def device_options(self, policy: np.ndarray, beta: np.ndarray, gamma: float = 1.0,
                       max_option_steps: int | None = None) -> _k.EnvOptions:
        """K options (policy, beta: (K, nstate) int32, checked by the caller) as the step kernel reads
        them; an option's return is discounted by ``gamma``, and it is cut after ``max_option_steps``
        primitive steps (None: nstate, as ``SMDPConfig.max_option_steps``)."""
        K = int(policy.shape[0])
        opts = _k.EnvOptions()
        pad = lambda a, fill: a if K else np.full((1, self.world.nstate), fill, np.int32)
        opts.policy = wp.array(pad(np.asarray(policy, np.int32), 0), dtype=wp.int32, device=self.device)
        opts.beta = wp.array(pad(np.asarray(beta, np.int32), 1), dtype=wp.int32, device=self.device)
        opts.nopt, opts.gamma = K, float(gamma)
        opts.max_steps = int(max_option_steps or self.world.nstate)
        return opts

    def step(self, actions):
        return self.step_options(actions, self.no_options)

    def step_options(self, choices, options: _k.EnvOptions):
        """One step of every world: choice c < 5 an action, c = 5 + k option k of ``options``
        (``device_options``) run to its end. With options, info["option_steps"] holds the primitive
        steps taken (0 on a NEXT_STEP reset); the reward is the discounted return sum_j gamma^j r_{t+j}.
        A world given a choice out of range stays as it was, and (copy=True) ValueError is raised."""
        if isinstance(choices, wp.array):
            if choices.shape != (self.num_envs,) or choices.dtype != wp.int64 or choices.device != self.device:
                raise ValueError(f"Warp actions must be int64 ({self.num_envs},) on {self.device}, "
                                 f"got {choices.dtype.__name__} {choices.shape} on {choices.device}")
            wp.copy(self.choice, choices)
        else:
            a = np.asarray(choices)
            if a.shape != (self.num_envs,) or a.dtype.kind not in "iub":
                raise ValueError(f"actions must be integers of shape ({self.num_envs},), got {a.dtype} {a.shape}")
            if not self.copy and not self.device.is_cpu:
                wp.synchronize_device(self.device)  # the last step's upload may still read the pinned buffer
            self._np["choice"][:] = a  # the range is checked in the kernel (see below)
            self._upload("choice")
        self.launch(options)
        return self._outputs(step=True, options=options.nopt > 0, nchoice=NUM_ACTIONS + options.nopt)

    def launch(self, options: _k.EnvOptions | None = None):
        """The step kernel alone: every world steps on the actions already in ``self.choice`` (int64,
        on the device), the outputs stay in ``self.out``; no check, no copy (a recorded launch, whose
        arguments were packed once)."""
        options = options if options is not None else self.no_options
        key = id(options)
        if key not in self._launches:
            cmd = wp.launch(_k._env_step, dim=self.num_envs,
                            inputs=[self.table, self.cells, self.choice, self.task, options],
                            outputs=[self.worlds, self.out], device=self.device, record_cmd=True)
            self._launches[key] = (options, cmd)
        self._launches[key][1].launch()

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """seed: one int seeds every world (world i's stream is rand_init(seed, i)); a list of n ints
        (gymnasium's per-env seeds) seeds world i alone with seeds[i] (its stream rand_init(seeds[i],
        0): the same seed gives the same episodes in any world), None entries drawn."""
        n = self.num_envs
        if isinstance(seed, (list, tuple, np.ndarray)):
            return self._reset_each(list(seed), options)
        super().reset(seed=seed)
        mask = np.ones(n, bool)
        if options and "reset_mask" in options:
            mask = options["reset_mask"]
            if not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool NumPy array of shape ({n},)")
        if seed is not None or not self._seeded:
            if seed is not None and not isinstance(seed, (int, np.integer)):
                raise ValueError(f"seed={seed!r}: one int seeds every world (world i's stream is rand_init(seed, i))")
            if seed is not None:
                check_stream_seed(seed)
            stream = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
            fresh = init_rng(stream, (n,), self.device)
            if mask.all():
                wp.copy(self.worlds.rng, fresh)
            else:
                self.worlds.rng.assign(np.where(mask, fresh.numpy(), self.worlds.rng.numpy()))
            self._seeded = True
        self._np["reset_mask"][:] = mask
        self._upload("reset_mask")
        wp.launch(_k._env_reset, dim=n, inputs=[self.cells, self.reset_mask, self.task], outputs=[self.worlds, self.out],
                  device=self.device)
        obs, _, _, _, info = self._outputs(step=False)
        return obs, info

    def _reset_each(self, seeds: list, options: dict | None):
        n = self.num_envs
        if len(seeds) != n:
            raise ValueError(f"seed: a list seeds each world, so it needs {n} entries (one per world), got {len(seeds)}; "
                             "or give one int for every world")
        bad = [s for s in seeds if s is not None and not isinstance(s, (int, np.integer))]
        if bad:
            raise ValueError(f"seed: the list's entries are ints (or None: drawn), got {bad[0]!r}")
        first = next((int(s) for s in seeds if s is not None), None)
        super().reset(seed=first)  # the host's own draws (None entries) follow the first seed
        drawn = [int(s) if s is not None else int(self.np_random.integers(2**31 - 1)) for s in seeds]
        for s in drawn:
            check_stream_seed(s)
        states = {s: init_rng(s, (1,), "cpu").numpy()[0] for s in set(drawn)}  # rand_init(seed, 0) per world
        self.worlds.rng.assign(np.array([states[s] for s in drawn], dtype=np.uint32))
        self._seeded = True
        return self.reset(seed=None, options=options)

    def _upload(self, name: str):
        if not self.device.is_cpu:
            wp.copy(self._dev[name], self._host[name])

    def _download(self, names):
        if not self.device.is_cpu:
            for k in names:
                wp.copy(self._host[k], self._dev[k])
            wp.synchronize_device(self.device)

    def _outputs(self, step: bool, options: bool = False, nchoice: int = NUM_ACTIONS):
        same = step and self.autoreset_mode == AutoresetMode.SAME_STEP
        if not self.copy:
            info = {"goal": self.out.goal, "option_steps": self.out.option_steps}
            if same:
                info.update(final_state=self.out.final_state, final_goal=self.out.final_goal)
            return self.obs_buffer, self.out.reward, self.out.terminated, self.out.truncated, info
        names = ["obs", "goal", "reward", "terminated", "truncated"] + (["option_steps"] if options else []) + (
            ["final_state", "final_goal"] if same else []) + (["bad_choice"] if step else [])
        self._download(names)
        h = self._np
        if step and h["bad_choice"][0]:
            self.out.bad_choice.zero_()
            h["bad_choice"][0] = 0
            a = self.choice.numpy()
            bad = np.flatnonzero((a < 0) | (a >= nchoice))
            raise ValueError(f"action {a[bad[0]]} of world {bad[0]} is out of range: the actions are 0..{nchoice - 1} "
                             f"({len(bad)} world(s) given one stayed as they were; the others stepped)")
        info = {"goal": h["goal"].copy(), "_goal": self._every.copy()}
        if options:
            info.update(option_steps=h["option_steps"].copy(), _option_steps=self._every.copy())
        terminated, truncated = h["terminated"].copy(), h["truncated"].copy()
        if same:
            ended = terminated | truncated
            if ended.any():
                final = np.full(self.num_envs, None, dtype=object)
                idx = np.flatnonzero(ended)
                final_obs = encode(self.world, self.obs_mode, h["final_state"][idx], h["final_goal"][idx])
                for j, i in enumerate(idx):
                    final[i] = final_obs[j]
                final_goal = np.where(ended, h["final_goal"], 0).astype(np.int64)
                info.update(final_obs=final, _final_obs=ended,
                            final_info={"goal": final_goal, "_goal": ended.copy()}, _final_info=ended.copy())
        obs = h["obs"].copy()
        if self.obs_mode == "index+goal":
            obs = encode(self.world, "index+goal", obs, h["goal"])
        return obs, h["reward"].copy(), terminated, truncated, info

    def render(self):
        """A frame (H, W, 3) uint8 of every world (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        state, goal = self.worlds.state.numpy(), self.worlds.goal.numpy()
        return tuple(draw(self.world, self._image, int(s), int(g), self.cell_pixels) for s, g in zip(state, goal))
