"""Successor Options for your own agent: the paper's grid worlds as gymnasium environments, and
options as extra actions of any env.

``grid``: ``GridWorldEnv`` (one world) and ``GridWorldVectorEnv`` (N worlds, one Warp launch a
step, CPU or GPU), registered as ``ENV_ID``; ``options``: ``OptionsWrapper``,
``VectorOptionsWrapper`` and ``successor_options`` (options of a map straight from the pipeline).

    import gymnasium, warp_sro.envs
    env = gymnasium.make("warp_sro/GridWorld-v0", map="grid-1")
    envs = gymnasium.make_vec("warp_sro/GridWorld-v0", num_envs=4096, device="cuda")

Importing this package registers ``ENV_ID``. gymnasium 1.x has no plugin entry points (the
``gymnasium.envs`` entry-point group of gym 0.26 was removed in gymnasium 1.0), so without the
import name the module in the id: ``gymnasium.make("warp_sro.envs:warp_sro/GridWorld-v0")``.
"""

import gymnasium

from warp_sro.envs.grid import GridWorldEnv, GridWorldVectorEnv
from warp_sro.envs.options import OptionsWrapper, VectorOptionsWrapper, option_arrays, successor_options

ENV_ID = "warp_sro/GridWorld-v0"  # the paper's task: a fixed goal (the map's top-right cell), random starts
GOALS_ID = "warp_sro/GridWorldGoals-v0"  # a goal drawn per episode, in the observation (agent, goal)

__all__ = ["ENV_ID", "GOALS_ID", "GridWorldEnv", "GridWorldVectorEnv", "OptionsWrapper", "VectorOptionsWrapper", "option_arrays",
           "successor_options"]


def _register():
    if ENV_ID in gymnasium.registry:  # a module reload: gymnasium would warn about overriding
        return
    # max_episode_steps: TimeLimit for gymnasium.make; make_vec passes it to GridWorldVectorEnv, which
    # truncates in its kernel. 1000 is the SMDP learner's training horizon (SMDPConfig.train_horizon).
    # The default task is one an agent can learn from what it observes: the goal is fixed (the
    # paper's, the map's top-right free cell) and the observation is the agent's state, which the
    # options wrappers read. A goal drawn per episode is a goal-conditioned task: its id puts the goal
    # in the observation, MultiDiscrete([nstate, nstate]) = (agent, goal).
    common = dict(entry_point="warp_sro.envs.grid:GridWorldEnv", vector_entry_point="warp_sro.envs.grid:GridWorldVectorEnv",
                  max_episode_steps=1000)
    gymnasium.register(id=ENV_ID, kwargs={"goal": "top-right"}, **common)
    if GOALS_ID not in gymnasium.registry:
        gymnasium.register(id=GOALS_ID, kwargs={"obs": "index+goal"}, **common)


_register()
