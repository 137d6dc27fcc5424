"""Kernels of the batched gymnasium grid world (``warp_sro.envs.grid.GridWorldVectorEnv``): reset,
and one step of every world (primitive action or a whole option) with its reward, termination,
truncation and autoreset.

One step kernel serves both the plain env and ``VectorOptionsWrapper``: a choice c < 5 is a
primitive action, c = 5 + k runs option k until it stops (the plain env passes no options, K = 0).
The observation encoding is a launch argument rather than a specialisation: the branch is uniform
over the batch, and one compiled module serves every encoding.
"""

import warp as wp

from .constants import NUM_ACTIONS

wp.set_module_options({"enable_backward": False})

# Observation encodings (warp_sro.envs.grid.OBS_MODES).
OBS_INDEX = wp.constant(0)  # obs = s, the free-state index
OBS_ROWCOL = wp.constant(1)  # obs = (row, col) of s
OBS_ONEHOT = wp.constant(2)  # obs = e_s, one-hot over the free states


@wp.struct
class EnvTask:
    start: int  # fixed start state; -1: drawn per episode
    goal: int  # fixed goal state; -1: drawn per episode
    nstate: int
    max_steps: int  # the episode is truncated after this many primitive steps (0: never)
    goal_reward: float  # reward of the step that reaches the goal (SMDPConfig.goal_reward)
    step_reward: float  # reward of every other step
    same_step: int  # 1: SAME_STEP autoreset (reset in the step that ends the episode); 0: NEXT_STEP
    obs_mode: int  # OBS_INDEX, OBS_ROWCOL or OBS_ONEHOT


@wp.struct
class EnvWorlds:
    state: wp.array(dtype=wp.int32)  # (nworld,) current state s
    goal: wp.array(dtype=wp.int32)  # (nworld,) goal of the episode
    elapsed: wp.array(dtype=wp.int32)  # (nworld,) primitive steps taken in the episode
    done: wp.array(dtype=wp.int32)  # (nworld,) NEXT_STEP: the last step ended the episode
    rng: wp.array(dtype=wp.uint32)  # (nworld,) per-world stream for the start/goal draws


@wp.struct
class EnvOutputs:
    # int64 observations and goals, the dtype of gymnasium's Discrete / MultiDiscrete spaces, so that
    # the host's copy is a memcpy
    obs_index: wp.array(dtype=wp.int64)  # (nworld,) for OBS_INDEX, else (1,)
    obs_rowcol: wp.array2d(dtype=wp.int64)  # (nworld, 2) for OBS_ROWCOL, else (1, 2)
    obs_onehot: wp.array2d(dtype=float)  # (nworld, nstate) for OBS_ONEHOT, else (1, 1)
    goal: wp.array(dtype=wp.int64)  # (nworld,) the episode's goal (info["goal"])
    reward: wp.array(dtype=float)  # (nworld,) reward, or an option's discounted return
    terminated: wp.array(dtype=wp.bool)  # (nworld,)
    truncated: wp.array(dtype=wp.bool)  # (nworld,)
    final_state: wp.array(dtype=wp.int32)  # (nworld,) SAME_STEP: the last state of an episode that ended, else -1
    final_goal: wp.array(dtype=wp.int32)  # (nworld,) SAME_STEP: that episode's goal, else -1
    option_steps: wp.array(dtype=wp.int32)  # (nworld,) primitive steps this step took (0: a NEXT_STEP reset)
    bad_choice: wp.array(dtype=wp.int32)  # (1,) set to 1 when a choice is out of range (the host raises)


@wp.struct
class EnvOptions:
    policy: wp.array2d(dtype=wp.int32)  # (K, nstate) pi_k(s), an action < 5
    beta: wp.array2d(dtype=wp.int32)  # (K, nstate) 1 where option k terminates
    nopt: int  # K (0: primitive actions only)
    gamma: float  # discount of an option's return R = sum_j gamma^j r_{t+j}
    max_steps: int  # an option is cut after this many primitive steps


@wp.func
def draw_task(task: EnvTask, r: wp.uint32):
    # A new episode: start and goal fixed, or drawn uniformly from the free states with start != goal,
    # the second as (first + U{1, ..., n - 1}) mod n. Returns (start, goal, RNG state).
    s = task.start
    g = task.goal
    if s < 0 and g < 0:
        s = wp.randi(r, 0, task.nstate)
        g = (s + wp.randi(r, 1, task.nstate)) % task.nstate
    elif s < 0:
        s = (g + wp.randi(r, 1, task.nstate)) % task.nstate
    elif g < 0:
        g = (s + wp.randi(r, 1, task.nstate)) % task.nstate
    return s, g, r


@wp.func
def encode(task: EnvTask, cells: wp.array2d(dtype=wp.int32), worldid: int, s_old: int, s: int, out: EnvOutputs):
    # The observation of s.
    if task.obs_mode == OBS_INDEX:
        out.obs_index[worldid] = wp.int64(s)
    elif task.obs_mode == OBS_ROWCOL:
        out.obs_rowcol[worldid, 0] = wp.int64(cells[s, 0])
        out.obs_rowcol[worldid, 1] = wp.int64(cells[s, 1])
    elif task.obs_mode == OBS_ONEHOT:
        out.obs_onehot[worldid, s_old] = 0.0  # the row held e_{s_old}
        out.obs_onehot[worldid, s] = 1.0


@wp.func
def begin_episode(task: EnvTask, cells: wp.array2d(dtype=wp.int32), worlds: EnvWorlds, out: EnvOutputs,
                  worldid: int, s_old: int, r: wp.uint32):
    s, g, r = draw_task(task, r)
    worlds.state[worldid] = s
    worlds.goal[worldid] = g
    worlds.elapsed[worldid] = 0
    worlds.done[worldid] = 0
    worlds.rng[worldid] = r
    out.goal[worldid] = wp.int64(g)
    encode(task, cells, worldid, s_old, s, out)


@wp.kernel
def _env_reset(
    # in:
    cells: wp.array2d(dtype=wp.int32),  # (nstate, 2)
    mask: wp.array(dtype=wp.int32),  # (nworld,) 1: reset this world
    task: EnvTask,
    # in/out:
    worlds: EnvWorlds,
    # out:
    out: EnvOutputs,
):
    worldid = wp.tid()
    if mask[worldid] == 1:
        begin_episode(task, cells, worlds, out, worldid, worlds.state[worldid], worlds.rng[worldid])
        out.final_state[worldid] = -1
        out.final_goal[worldid] = -1


@wp.kernel
def _env_step(
    # in:
    next_state: wp.array2d(dtype=wp.int32),  # (nstate, 5)
    cells: wp.array2d(dtype=wp.int32),  # (nstate, 2)
    choice: wp.array(dtype=wp.int64),  # (nworld,) c < 5: action; c = 5 + k: option k
    task: EnvTask,
    opts: EnvOptions,
    # in/out:
    worlds: EnvWorlds,
    # out:
    out: EnvOutputs,
):
    worldid = wp.tid()
    s = worlds.state[worldid]
    out.final_state[worldid] = -1
    out.final_goal[worldid] = -1
    if worlds.done[worldid] == 1:
        # NEXT_STEP: the step after an episode's end only resets (the choice is ignored).
        begin_episode(task, cells, worlds, out, worldid, s, worlds.rng[worldid])
        out.reward[worldid] = 0.0
        out.terminated[worldid] = False
        out.truncated[worldid] = False
        out.option_steps[worldid] = 0
    elif choice[worldid] < wp.int64(0) or choice[worldid] >= wp.int64(NUM_ACTIONS + opts.nopt):
        # an invalid choice: this world stays as it was, and the host raises
        out.bad_choice[0] = 1
        out.reward[worldid] = 0.0
        out.terminated[worldid] = False
        out.truncated[worldid] = False
        out.option_steps[worldid] = 0
    else:
        c = int(choice[worldid])
        o = c - NUM_ACTIONS  # the option, when c >= 5
        g = worlds.goal[worldid]
        t = worlds.elapsed[worldid]
        ret = float(0.0)
        disc = float(1.0)
        n = int(0)
        term = bool(False)
        trunc = bool(False)
        s_new = s
        going = bool(True)
        while going:
            a = c
            if o >= 0:
                a = opts.policy[o, s_new]
            s_new = next_state[s_new, a]
            t += 1
            n += 1
            term = s_new == g
            trunc = task.max_steps > 0 and t >= task.max_steps
            # R = sum_j gamma^j r_{t+j}; r = goal_reward on reaching the goal, step_reward otherwise
            ret += disc * wp.where(term, task.goal_reward, task.step_reward)
            disc *= opts.gamma
            # an option stops where beta_k(s') = 1 (read at s' after each step, as kernels/smdp.py
            # does), at its cap, or with the episode
            stop = opts.beta[wp.max(o, 0), s_new] == 1  # (K = 0: a (1, nstate) table, never read as an option)
            going = o >= 0 and not (term or trunc or stop) and n < opts.max_steps
        out.reward[worldid] = ret
        out.terminated[worldid] = term
        out.truncated[worldid] = trunc
        out.option_steps[worldid] = n
        if (term or trunc) and task.same_step == 1:
            out.final_state[worldid] = s_new
            out.final_goal[worldid] = g
            begin_episode(task, cells, worlds, out, worldid, s, worlds.rng[worldid])
        else:
            worlds.state[worldid] = s_new
            worlds.elapsed[worldid] = t
            worlds.done[worldid] = wp.where(term or trunc, 1, 0)
            encode(task, cells, worldid, s, s_new, out)
