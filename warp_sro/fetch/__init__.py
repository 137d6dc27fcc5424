"""Deep Successor Options on batched Fetch-Reach (paper Sections 3.3 and 4.6, Figure 7).

``env`` (FetchReachVec: mujoco_warp worlds as a gymnasium vector env), ``model`` (the MuJoCo
model, FetchReach-v4's task constants and start state), ``render`` (frames of worlds), ``sf``
(successor features phi / psi by TD), ``subgoals`` (k-means on psi), ``ppo`` (option policies).

Importing this package registers ``ENV_ID`` with gymnasium (where gymnasium is installed), so that
``gymnasium.make_vec("warp_sro/FetchReach-v4", num_envs=N, device=...)`` builds a FetchReachVec;
``gymnasium.make_vec("warp_sro.fetch:warp_sro/FetchReach-v4", ...)`` imports this package itself.
Importing it does not import mujoco or torch: the registration names its entry point as a string,
which gymnasium imports at make_vec.
"""

ENV_ID = "warp_sro/FetchReach-v4"


def _register():
    try:
        import gymnasium
    except ImportError:  # gymnasium is optional for the package (gymnasium-robotics brings it)
        return
    if ENV_ID in gymnasium.registry:  # a module reload: gymnasium would warn about overriding
        return
    # vector_entry_point only: the worlds are batched on one device, there is no single-env class.
    # max_episode_steps as FetchReach-v4 registers it; make_vec passes it to the constructor.
    gymnasium.register(id=ENV_ID, vector_entry_point="warp_sro.fetch.env:FetchReachVec", max_episode_steps=50)


_register()
