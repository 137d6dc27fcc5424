"""Frames of Fetch-Reach worlds from their state: MuJoCo images from FetchReach-v4's default camera
where ``mujoco.Renderer`` starts (an OpenGL context), else :func:`sketch`, a NumPy drawing of the
gripper and the goal that needs no OpenGL."""

from __future__ import annotations

import warnings

import mujoco
import numpy as np

SKETCH_HALF_WIDTH = 0.3  # m: sketch windows span the goal centre +- this (target range 0.15 + margin)


def sketch(grip, goal, centre, threshold: float, height: int = 480, width: int = 480) -> np.ndarray:
    """A (height, width, 3) uint8 drawing of one world without OpenGL: the left half (width // 2
    columns) the top view (x to the right, y up), the next width // 2 columns the side view (x to the
    right, z up). In each, ``centre`` is at the middle and the scale is s = min(width // 2, height) /
    (2 * SKETCH_HALF_WIDTH) px / m (the shorter side spans centre +- SKETCH_HALF_WIDTH m): point p
    is at column (width // 2) / 2 + (p_x - centre_x) s, row height / 2 - (p_y or p_z - centre) s of
    its half. White background, a grey divider; the goal a red (255, 0, 0) disc of radius
    ``threshold`` (the success radius), the gripper a blue (0, 0, 255) disc of radius 0.01 m drawn
    over it; what falls outside is not drawn. grip, goal, centre: (3,) positions in m."""
    img = np.full((height, width, 3), 255, dtype=np.uint8)
    half = width // 2
    s = min(half, height) / (2 * SKETCH_HALF_WIDTH)
    v, u = np.mgrid[0:height, 0:half] + 0.5  # pixel centres
    grip, goal, centre = (np.asarray(x, dtype=np.float64) for x in (grip, goal, centre))
    for panel, axes in ((0, (0, 1)), (1, (0, 2))):
        view = img[:, panel * half:(panel + 1) * half]
        for point, radius, colour in ((goal, threshold, (255, 0, 0)), (grip, 0.01, (0, 0, 255))):
            pu = half / 2 + (point[axes[0]] - centre[axes[0]]) * s
            pv = height / 2 - (point[axes[1]] - centre[axes[1]]) * s
            view[(u - pu) ** 2 + (v - pv) ** 2 <= (radius * s) ** 2] = colour
    img[:, half - 1:half + 1] = 128  # the divider between the views
    return img


class WorldRenderer:
    """(height, width, 3) uint8 frames of worlds of the model ``mjm`` from their qpos, mocap pose,
    gripper position and goal. The first :meth:`frames` starts ``mujoco.Renderer``; where it cannot
    (no display, MUJOCO_GL unset or unusable) it warns once and every frame is a :func:`sketch`
    around ``centre`` with the success radius ``threshold``."""

    def __init__(self, mjm: mujoco.MjModel, height: int, width: int, centre, threshold: float):
        self.mjm, self.size = mjm, (int(height), int(width))
        self.centre, self.threshold = np.asarray(centre, dtype=np.float64), float(threshold)
        self.renderer = None  # mujoco.Renderer once started; False where it cannot start

    def frames(self, worlds, qpos, mocap_pos, mocap_quat, grip, goal) -> tuple:
        """Frames of the given world indices; qpos (nworld, nq), mocap_pos (nworld, nmocap, 3),
        mocap_quat (nworld, nmocap, 4), grip and goal (nworld, 3). MuJoCo frames show the red goal
        sphere (site target0) at each world's goal."""
        h, w = self.size
        if self.start() is False:
            return tuple(sketch(grip[i], goal[i], self.centre, self.threshold, h, w) for i in worlds)
        mjm, data = self.mjm, self.data
        target = mjm.site("target0").id
        out = []
        for i in worlds:
            data.qpos[:], data.mocap_pos[:], data.mocap_quat[:] = qpos[i], mocap_pos[i], mocap_quat[i]
            mujoco.mj_forward(mjm, data)
            # FetchReach-v4's _render_callback moves site target0 onto the goal; here its world
            # position is set after forward, leaving the model as it is
            data.site_xpos[target] = goal[i]
            self.renderer.update_scene(data, camera=self.camera)
            out.append(self.renderer.render())
        return tuple(out)

    def start(self):
        """The mujoco.Renderer (started on the first call), or False where it cannot start."""
        if self.renderer is None:
            h, w = self.size
            vis = self.mjm.vis.global_
            vis.offheight, vis.offwidth = max(vis.offheight, h), max(vis.offwidth, w)  # the offscreen buffer
            try:
                self.renderer = mujoco.Renderer(self.mjm, h, w)
            except Exception as e:  # no OpenGL context (no display, MUJOCO_GL unset or unusable)
                warnings.warn(f"mujoco.Renderer unavailable ({type(e).__name__}: {e}); render() draws "
                              "warp_sro.fetch.render.sketch frames instead (for MuJoCo images headless, set "
                              "MUJOCO_GL=egl before importing mujoco)", RuntimeWarning, stacklevel=5)
                self.renderer = False
                return False
            self.data = mujoco.MjData(self.mjm)
            cam = self.camera = mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(self.mjm, cam)
            # gymnasium-robotics' fetch DEFAULT_CAMERA_CONFIG
            cam.distance, cam.azimuth, cam.elevation = 2.5, 132.0, -14.0
            cam.lookat[:] = [1.3, 0.75, 0.55]
        return self.renderer

    def close(self):
        if self.renderer not in (None, False):
            self.renderer.close()
        self.renderer = None
