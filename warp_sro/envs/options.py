"""Options as extra actions of an env (paper Section 3.1's options, used as the SMDP learner of
Section 4.4 uses them): ``OptionsWrapper`` for one env with state-index observations,
``VectorOptionsWrapper`` for ``GridWorldVectorEnv`` (the options run inside its step kernel), and
``successor_options``, the Successor Options of a map straight from the project's pipeline.

Choice c < n_actions is the env's primitive action; c = n_actions + k runs option k: from s it
takes a = pi_k(s), observes s', adds gamma^j r_{t+j} to the return, and stops where
beta_k(s') = 1, after ``max_option_steps`` primitive steps (default nstate, as
``SMDPConfig.max_option_steps``) or when the episode ends. The step returns
R = sum_{j < tau} gamma^j r_{t+j}, with ``info["option_steps"]`` = tau (bootstrap with gamma^tau),
``info["option"]`` = k (-1 for a primitive action) and ``info["env_reward"]`` = sum_{j < tau}
r_{t+j}, what the env itself paid over those steps.

What an episode's statistics mean depends on where ``RecordEpisodeStatistics`` sits. Inside
(``OptionsWrapper(RecordEpisodeStatistics(env), ...)``) it sees the env's own steps: ``r`` is the
env's return and ``l`` its primitive steps, the numbers to compare with agents without options.
Outside it sees the agent's decisions: ``r`` sums the options' discounted returns (below the env's
when options run several steps) and ``l`` counts decisions. Put it inside for the env's score;
``info["env_reward"]`` and ``info["option_steps"]`` give the same per decision.

An option chosen where beta_k(s) = 1 (outside its initiation set): the project's SMDP learner never
offers it there (``SMDPConfig.option_choice = "initiation"``); were it run, its kernel
(``kernels/smdp.py``) would take one step of pi_k(s) and then read beta at s' only, and so do these
wrappers: one step of pi_k(s), then on while beta_k(s') = 0. ``info["action_mask"]`` (single env)
and ``action_mask()`` say where each option may be chosen (beta_k(s) = 0), for agents that mask.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from warp_sro.envs.grid import GridWorldVectorEnv, as_world
from warp_sro.tabular.discovery import discover
from warp_sro.tabular.gridworld import NUM_ACTIONS
from warp_sro.tabular.kmeans import find_subgoals
from warp_sro.tabular.options import OptionConfig, Options, exact_options, subgoal_potential
from warp_sro.tabular.smdp import SMDPConfig
from warp_sro.tabular.sr import SRConfig, exact_sr

GAMMA = SMDPConfig.gamma  # 0.99, the SMDP learner's discount


def _is_int(x) -> bool:
    """An integer (Python's, NumPy's, or a 0-d integer array), not a bool, float or text."""
    x = x.item() if isinstance(x, np.ndarray) and x.ndim == 0 else x
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def option_arrays(policy, beta=None, nstate: int | None = None, n_actions: int = NUM_ACTIONS,
                  world: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """K options as (policy, beta), both (K, nstate) int32, checked.

    ``policy``: a (K, nstate) array of actions with ``beta`` (K, nstate) of 0/1 (1 where the option
    terminates); or (nworld, K, nstate) arrays and ``world``; or, with beta None, an object with
    ``.policy`` and ``.beta`` (``warp_sro.tabular.options.Options``, ``warp_sro.tabular.evaluate.OptionSet``).
    ``nstate``: the env's states, which the options must cover."""
    if beta is None:
        if not (hasattr(policy, "policy") and hasattr(policy, "beta")):
            raise TypeError("give policy and beta arrays (K, nstate), or an object with .policy and .beta "
                            "(warp_sro.tabular.options.Options, warp_sro.tabular.evaluate.OptionSet)")
        policy, beta = policy.policy, policy.beta
    policy, beta = np.asarray(policy), np.asarray(beta)
    if policy.shape != beta.shape:
        raise ValueError(f"policy {policy.shape} and beta {beta.shape} must have the same shape (K, nstate)")
    if policy.ndim == 3:
        if not 0 <= world < policy.shape[0]:
            raise ValueError(f"world={world}: the option sets hold {policy.shape[0]} world(s), 0..{policy.shape[0] - 1}")
        policy, beta = policy[world], beta[world]
    if policy.ndim != 2:
        raise ValueError(f"options must be (K, nstate) or (nworld, K, nstate) arrays, got shape {policy.shape}")
    if nstate is not None and policy.shape[1] != nstate:
        raise ValueError(f"the {policy.shape[0]} options are over {policy.shape[1]} states but the env has {nstate}: "
                         "build the options on the env's own map (warp_sro.envs.successor_options(map))")
    if policy.size and (policy.min() < 0 or policy.max() >= n_actions):
        raise ValueError(f"option policies must be actions 0..{n_actions - 1}, got {policy.min()}..{policy.max()}")
    if not np.isin(beta, (0, 1)).all():
        raise ValueError("option terminations beta must be 0 (the option goes on) or 1 (it stops)")
    return policy.astype(np.int32), beta.astype(np.int32)


class OptionsWrapper(gym.Wrapper):
    """A single env with ``Discrete`` actions and state-index observations (``Discrete(nstate)``,
    e.g. ``GridWorldEnv(obs="index")``), its action space extended to ``Discrete(n_actions + K)``
    (see the module docstring). Observation wrappers go outside this one."""

    def __init__(self, env: gym.Env, policy, beta=None, gamma: float = GAMMA, max_option_steps: int | None = None,
                 world: int = 0):
        super().__init__(env)
        if not isinstance(env.observation_space, gym.spaces.Discrete):
            raise TypeError(f"OptionsWrapper reads the state from the observation, a Discrete(nstate) index; got "
                            f"{env.observation_space}: make the env with obs='index' and put observation wrappers "
                            "outside the OptionsWrapper")
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise TypeError(f"OptionsWrapper extends a Discrete action space, got {env.action_space}")
        self.n_actions = int(env.action_space.n)
        self.action_start = int(env.action_space.start)  # Discrete(n, start=a): actions a..a+n-1
        nstate = int(env.observation_space.n)
        self.state_start = int(env.observation_space.start)  # Discrete(n, start=s0): state index = obs - s0
        self.nstate = nstate
        self.policy, self.beta = option_arrays(policy, beta, nstate, self.n_actions, world)
        self.nopt = int(self.policy.shape[0])
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma={gamma}: the discount of an option's return is in (0, 1]")
        self.gamma = float(gamma)
        if max_option_steps is not None and (not _is_int(max_option_steps) or int(max_option_steps) < 1):
            raise ValueError(f"max_option_steps={max_option_steps!r}: at least 1 step (None: nstate, {nstate})")
        self.max_option_steps = int(max_option_steps if max_option_steps is not None else nstate)
        self.action_space = gym.spaces.Discrete(self.n_actions + self.nopt, start=self.action_start)
        self._s = 0

    def _state(self, obs) -> int:
        """The state index of an observation of the env's Discrete(nstate, start) space."""
        if not _is_int(obs) or not 0 <= int(obs) - self.state_start < self.nstate:
            raise ValueError(f"observation {obs!r} is not in the env's observation space "
                             f"{self.env.observation_space} (states {self.state_start}..{self.state_start + self.nstate - 1})")
        return int(obs) - self.state_start

    def action_mask(self, state: int | None = None) -> np.ndarray:
        """(n_actions + K,) bool: every action, and the options that may start at ``state``
        (default: the current state), beta_k(s) = 0."""
        s = self._s if state is None else self._state(state)
        return np.concatenate([np.ones(self.n_actions, bool), self.beta[:, s] == 0])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._s = self._state(obs)
        return obs, {**info, "action_mask": self.action_mask()}

    def step(self, action):
        a0, n = self.action_start, self.n_actions
        if not _is_int(action) or not 0 <= int(action) - a0 < n + self.nopt:
            raise ValueError(f"action {action!r}: an integer; {a0}..{a0 + n - 1} are the env's actions, "
                             f"{a0 + n}..{a0 + n + self.nopt - 1} the {self.nopt} options")
        c = int(action) - a0
        if c < self.n_actions:
            obs, reward, terminated, truncated, info = self.env.step(c + a0)
            ret, total, tau, k = float(reward), float(reward), 1, -1
        else:
            k = c - self.n_actions
            ret, total, disc, tau = 0.0, 0.0, 1.0, 0
            while True:
                obs, reward, terminated, truncated, info = self.env.step(int(self.policy[k, self._s]) + a0)
                self._s = self._state(obs)
                ret += disc * float(reward)  # R = sum_j gamma^j r_{t+j}
                total += float(reward)  # what the env paid
                disc *= self.gamma
                tau += 1
                if terminated or truncated or self.beta[k, self._s] == 1 or tau >= self.max_option_steps:
                    break
        self._s = self._state(obs)
        return obs, ret, terminated, truncated, {**info, "option": k, "option_steps": tau, "env_reward": total,
                                                 "action_mask": self.action_mask()}


class VectorOptionsWrapper(gym.vector.VectorWrapper):
    """``GridWorldVectorEnv`` with K options as extra actions (``MultiDiscrete`` of 5 + K per
    world): one launch a step, in which every world runs its own action or option to its end (see
    the module docstring). Wrap the GridWorldVectorEnv itself; other vector wrappers go outside.
    info["option"] (-1: an action or a NEXT_STEP reset), info["option_steps"] and info["env_reward"]
    (the env's own reward over those steps) are (N,) arrays."""

    def __init__(self, env: GridWorldVectorEnv, policy, beta=None, gamma: float = GAMMA,
                 max_option_steps: int | None = None, world: int = 0):
        if not isinstance(env, GridWorldVectorEnv):
            raise TypeError(f"VectorOptionsWrapper runs the options inside GridWorldVectorEnv's kernel: wrap the "
                            f"env that gymnasium.make_vec('warp_sro/GridWorld-v0', ...) returns, got {type(env).__name__} "
                            "(put other vector wrappers outside this one)")
        super().__init__(env)
        self.policy, self.beta = option_arrays(policy, beta, env.world.nstate, NUM_ACTIONS, world)
        self.nopt = int(self.policy.shape[0])
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma={gamma}: the discount of an option's return is in (0, 1]")
        if max_option_steps is not None and int(max_option_steps) < 1:
            raise ValueError(f"max_option_steps={max_option_steps}: at least 1 step")
        self.gamma = float(gamma)
        self.device_options = env.device_options(self.policy, self.beta, gamma, max_option_steps)
        self.single_action_space = gym.spaces.Discrete(NUM_ACTIONS + self.nopt)
        self.action_space = batch_space(self.single_action_space, env.num_envs)

    def action_mask(self) -> np.ndarray:
        """(N, 5 + K) bool: every action, and where each option may start (beta_k(s) = 0)."""
        s = self.env.worlds.state.numpy()
        return np.concatenate([np.ones((len(s), NUM_ACTIONS), bool), (self.beta[:, s] == 0).T], axis=1)

    def step(self, actions):
        obs, ret, terminated, truncated, info = self.env.step_options(actions, self.device_options)
        if isinstance(info.get("option_steps"), np.ndarray):
            a = np.asarray(actions)
            info["option"] = np.where((a >= NUM_ACTIONS) & (info["option_steps"] > 0), a - NUM_ACTIONS, -1)
            info["_option"] = np.ones(self.num_envs, bool)
            # what the env paid over the option's steps: step_reward a step, goal_reward on the last if it
            # reached the goal (the kernel returns the discounted sum)
            n, term = info["option_steps"].astype(np.float64), np.asarray(terminated)
            task = self.env.task
            info["env_reward"] = (task.step_reward * (n - term) + task.goal_reward * term).astype(np.float32)
            info["_env_reward"] = np.ones(self.num_envs, bool)
        return obs, ret, terminated, truncated, info


def successor_options(map="grid-1", k: int = 4, seed: int = 0, sr: str = "learnt", device="cpu") -> Options:
    """The k Successor Options of a map (one world): ``Options`` with policy and beta (1, k, nstate)
    for the wrappers, and the sub-goals' SR rows as ``potential``.

    sr="learnt": the paper's pipeline (``warp_sro.tabular.discovery.discover``: SR by TD, k-means++ sub-goals,
    options by Q-learning, at the project's defaults; a few seconds on a CPU). sr="exact": the exact
    SR (I - gamma P)^-1, the same k-means++, and value-iteration options (``options.exact_options``)."""
    world = as_world(map)
    if sr == "learnt":
        return discover(world, k, seed=seed, device=device, peers=(), progress=False).options
    if sr != "exact":
        raise ValueError(f"sr={sr!r}: choose 'learnt' (the pipeline) or 'exact' (exact SR and value iteration)")
    psi = exact_sr(world, SRConfig.gamma).astype(np.float32)[None]
    goals = find_subgoals(psi, k, seed=seed, device=device)
    return exact_options(world, subgoal_potential(psi, goals.states), OptionConfig.gamma)
