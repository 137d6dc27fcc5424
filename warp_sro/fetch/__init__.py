"""Deep Successor Options on batched Fetch-Reach (paper Sections 3.3 and 4.6, Figure 7).

``env`` (FetchReachVec: the mujoco_warp worlds, zero-copy torch views, same-step auto reset),
``gym`` (FetchReachEnv and FetchReachVectorEnv: the gymnasium-facing single env and NumPy vector
env), ``model`` (the MuJoCo model, FetchReach-v4's task constants and start state), ``render``
(frames of worlds), ``sf`` (successor features phi / psi by TD), ``subgoals`` (k-means on psi),
``ppo`` (option policies).

Importing this package registers ``ENV_ID`` with gymnasium (where gymnasium is installed):

- ``gymnasium.make("warp_sro/FetchReach-v4", device=...)``: one world, NumPy in and out
  (``warp_sro.fetch.gym.FetchReachEnv``, in ``TimeLimit(50)``);
- ``gymnasium.make_vec("warp_sro/FetchReach-v4", num_envs=N, device=...)``: N worlds with NumPy
  copies and NEXT_STEP auto reset, as gymnasium's vector wrappers expect
  (``warp_sro.fetch.gym.FetchReachVectorEnv``; ``autoreset_mode=AutoresetMode.SAME_STEP`` for
  same-step);
- ``gymnasium.make_vec(..., torch_views=True)``: the zero-copy opt-in, ``FetchReachVec`` itself
  (torch views of the Warp arrays that the next step overwrites; SAME_STEP), which the project's
  own successor-feature collection and PPO use.

``"warp_sro.fetch:warp_sro/FetchReach-v4"`` imports this package from within gymnasium, and
``gymnasium.register_envs(warp_sro.fetch)`` marks the import as used (gymnasium 1.x loads no
plugins by itself). Importing it does not import mujoco or torch: the registration names its entry
points as strings, which gymnasium imports at make / make_vec.
"""

ENV_ID = "warp_sro/FetchReach-v4"


def _register():
    try:
        import gymnasium
    except ImportError:  # gymnasium is optional for the package (gymnasium-robotics brings it)
        return
    if ENV_ID in gymnasium.registry:  # a module reload: gymnasium would warn about overriding
        return
    # max_episode_steps as FetchReach-v4 registers it: make wraps the single env in TimeLimit(50),
    # make_vec passes it to the vector constructor (the worlds truncate themselves).
    gymnasium.register(id=ENV_ID, entry_point="warp_sro.fetch.gym:FetchReachEnv",
                       vector_entry_point="warp_sro.fetch.gym:vector_env", max_episode_steps=50)


_register()
