"""Deep Successor Options on batched Fetch-Reach (paper Sections 3.3 and 4.6, Figure 7).

``env`` (FetchReachVec: mujoco_warp worlds as a gymnasium-style vector env), ``sf`` (successor
features phi / psi by TD), ``subgoals`` (k-means on psi), ``ppo`` (option policies), ``cli``.
Importing this package does not import mujoco or torch; the modules do.
"""
