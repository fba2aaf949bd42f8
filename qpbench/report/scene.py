"""The MuJoCo scene of a video panel: the arm, the trocar, lines and text, rendered off-screen.

OpenGL context.  ``mujoco.Renderer`` takes its OpenGL backend from the
``MUJOCO_GL`` variable as it was when ``mujoco`` was first imported, which
qpbench does early (the plant); set after that, it has no effect, and the
default (GLFW) needs a display.  :class:`PanelRenderer` therefore creates
its context itself (:func:`gl_context`): EGL, which renders headless on the
CPU with Mesa (or on a GPU), unless ``MUJOCO_GL`` names ``osmesa`` or
``glfw``; and it renders with MuJoCo's own calls (``mjv_updateScene``,
``mjr_render``, ``mjr_readPixels``), which is what ``mujoco.Renderer`` does.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import mujoco
import numpy as np

from qpbench.model.problem import Problem


#: Segments of the desired path and of the tip trace drawn, at most (the scene's extra geoms).
MAX_SEGMENTS = 250
#: Colours (RGBA): links and tool (the panel's own, in :mod:`qpbench.report.video`).
LINK_RGBA = (1.0, 0.55, 0.1, 1.0)

TOOL_RGBA = (0.75, 0.75, 0.8, 1.0)

#: Font scale of the text by panel height (pixels): the first whose height the panel reaches.
FONT_SCALES = (
    (400, mujoco.mjtFontScale.mjFONTSCALE_150),
    (240, mujoco.mjtFontScale.mjFONTSCALE_100),
    (0, mujoco.mjtFontScale.mjFONTSCALE_50),
)


class RenderingUnavailable(RuntimeError):
    """No OpenGL context for off-screen rendering could be created."""


def gl_context(width: int, height: int) -> Any:
    """An OpenGL context for off-screen rendering.

    EGL, or what ``MUJOCO_GL`` names (``osmesa``, ``glfw``).

    Raises :class:`RenderingUnavailable` with the reason if it cannot be made.
    """
    backend = os.environ.get("MUJOCO_GL", "egl").strip().lower() or "egl"
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        elif backend == "glfw":
            from mujoco.glfw import GLContext
        else:
            raise RenderingUnavailable(
                f"MUJOCO_GL={backend!r}: qpbench video renders with egl, osmesa or glfw"
            )
        return GLContext(width, height)
    except RenderingUnavailable:
        raise
    except Exception as exc:  # noqa: BLE001 - ImportError, OSError, EGL/GLFW errors: all mean "no context"
        raise RenderingUnavailable(
            f"no OpenGL context ({backend}): {type(exc).__name__}: {exc}"
        ) from None


def scene_model(problem: Problem, width: int, height: int) -> mujoco.MjModel:
    """The robot of ``problem`` as MuJoCo shows it, with a chequered floor and a light.

    The URDF read as the plant reads it (``fusestatic`` off: the tool is a
    body); links coloured :data:`LINK_RGBA`, the tool :data:`TOOL_RGBA`; the
    off-screen buffer sized for ``width`` x ``height`` panels.
    """
    spec = mujoco.MjSpec.from_file(str(problem.robot_file))
    spec.add_texture(
        name="tiles",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.95, 0.95, 0.95],
        rgb2=[0.82, 0.82, 0.85],
        width=256,
        height=256,
    )
    floor = spec.add_material(name="floor", texrepeat=[8, 8])
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "tiles"
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[1.5, 1.5, 0.05],
        material="floor",
        contype=0,
        conaffinity=0,
    )
    spec.worldbody.add_light(
        pos=[0.5, -0.5, 2.5], dir=[-0.2, 0.2, -1.0], diffuse=[0.6, 0.6, 0.6], castshadow=False
    )
    model = spec.compile()
    model.vis.global_.offwidth, model.vis.global_.offheight = width, height
    model.vis.headlight.ambient[:], model.vis.headlight.diffuse[:] = 0.45, 0.5
    tool = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "tool")
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != 0:  # the floor stays as its material makes it
            model.geom_rgba[g] = TOOL_RGBA if model.geom_bodyid[g] == tool else LINK_RGBA
    return model


def sky_gradient(width: int, height: int) -> np.ndarray:
    """A light-blue vertical gradient, painted where nothing was drawn.

    Bottom row first (OpenGL's order).

    MuJoCo's skybox would do it, but costs several times a frame's
    rendering on a CPU (Mesa llvmpipe); so do shadows and reflections, which are off.
    """
    bottom, top = np.array([0.93, 0.95, 0.98]), np.array([0.55, 0.65, 0.8])
    rows = np.linspace(0.0, 1.0, height)[:, None] * (top - bottom) + bottom
    return np.ascontiguousarray(
        np.broadcast_to((255 * rows)[:, None, :], (height, width, 3)).astype(np.uint8)
    )


def default_camera(problem: Problem) -> mujoco.MjvCamera:
    """A free camera on the arm and the trocar, from the front left, a little above."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = 0.5 * (np.asarray(problem.rcm) + np.array([0.0, 0.0, 0.6]))
    camera.distance, camera.azimuth, camera.elevation = 1.45, 150.0, -15.0
    return camera


def close_up_camera(problem: Problem) -> mujoco.MjvCamera:
    """A free camera close to the desired path (its centre), from above the front.

    It shows the tracking itself.
    """
    X_d = np.array([problem.target(t)[0] for t in np.linspace(0.0, problem.duration, 50)])
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = 0.5 * (X_d.min(axis=0) + X_d.max(axis=0))
    camera.distance = max(0.08, 2.2 * float(np.ptp(X_d, axis=0).max()))
    camera.azimuth, camera.elevation = 150.0, -55.0
    return camera


class PanelRenderer:
    """Renders the robot at given joint angles, with the extra geoms of a clip, into an RGB array.

    Parameters
    ----------
    problem
        The scenario (robot model, trocar).
    width, height
        Panel size in pixels (even: H.264 in yuv420p needs it).
    """

    def __init__(self, problem: Problem, width: int, height: int) -> None:
        self.problem, self.width, self.height = problem, width, height
        self.model = scene_model(problem, width, height)
        self.data = mujoco.MjData(self.model)
        self.context = gl_context(width, height)
        self.context.make_current()
        self.scene = mujoco.MjvScene(self.model, maxgeom=self.model.ngeom + 2 * MAX_SEGMENTS + 16)
        self.option, self.camera, self.close_up = (
            mujoco.MjvOption(),
            default_camera(problem),
            close_up_camera(problem),
        )
        scale = next(s for h, s in FONT_SCALES if height >= h)
        try:
            self.mjr = mujoco.MjrContext(self.model, scale)
        except mujoco.FatalError as exc:  # a panel the driver's off-screen buffer cannot hold
            raise RenderingUnavailable(f"{width}x{height} pixels: {exc}") from None
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.mjr)
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self.pixels, self.depth = (
            np.empty((height, width, 3), dtype=np.uint8),
            np.empty((height, width), np.float32),
        )
        self.sky = sky_gradient(width, height)

    def render(
        self,
        q: np.ndarray,
        extras: Callable[[mujoco.MjvScene], None] | None = None,
        text: tuple[str, str] | None = None,
        title: str = "",
        alert: str = "",
    ) -> np.ndarray:
        """One image (height x width x 3, uint8) of the robot at ``q``, with a close-up of the tip.

        ``extras`` adds geoms to the scene after MuJoCo's (called once per
        view); the close-up (:func:`close_up_camera`) fills the lower right
        third.  ``text`` is a (labels, values) overlay at the top left,
        ``title`` is written at the bottom left and ``alert`` in red above it.
        """
        self.context.make_current()
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        inset = mujoco.MjrRect(self.width - self.width // 3, 0, self.width // 3, self.height // 3)
        for camera, rect in ((self.camera, self.rect), (self.close_up, inset)):
            mujoco.mjv_updateScene(
                self.model,
                self.data,
                self.option,
                None,
                camera,
                mujoco.mjtCatBit.mjCAT_ALL,
                self.scene,
            )
            if extras is not None:
                extras(self.scene)
            mujoco.mjr_render(rect, self.scene, self.mjr)
        # Nothing drawn (depth 1) is sky; painted here, before the text, which writes no depth.
        mujoco.mjr_readPixels(self.pixels, self.depth, self.rect, self.mjr)
        np.copyto(self.pixels, self.sky, where=(self.depth >= 1.0)[:, :, None])
        mujoco.mjr_drawPixels(self.pixels.reshape(-1), None, self.rect, self.mjr)
        mujoco.mjr_overlay(
            mujoco.mjtFont.mjFONT_NORMAL,
            mujoco.mjtGridPos.mjGRID_BOTTOMLEFT,
            inset,
            "close-up",
            "",
            self.mjr,
        )
        if text:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_NORMAL,
                mujoco.mjtGridPos.mjGRID_TOPLEFT,
                self.rect,
                *text,
                self.mjr,
            )
        if title:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_BIG,
                mujoco.mjtGridPos.mjGRID_BOTTOMLEFT,
                self.rect,
                title,
                "",
                self.mjr,
            )
        if alert:
            mujoco.mjr_text(mujoco.mjtFont.mjFONT_BIG, alert, self.mjr, 0.02, 0.8, 1.0, 0.1, 0.1)
        mujoco.mjr_readPixels(self.pixels, None, self.rect, self.mjr)
        return np.flipud(self.pixels).copy()

    def close(self) -> None:
        """Free the OpenGL resources."""
        self.mjr.free()
        self.context.free()


def add_sphere(
    scene: mujoco.MjvScene, centre: np.ndarray, radius: float, rgba: Sequence[float]
) -> None:
    """Append a sphere to ``scene`` (if it has room)."""
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        mujoco.mjtGeom.mjGEOM_SPHERE,
        np.full(3, radius),
        np.asarray(centre, dtype=float),
        np.eye(3).ravel(),
        np.asarray(rgba, dtype=np.float32),
    )
    scene.ngeom += 1


def add_disc(
    scene: mujoco.MjvScene, centre: np.ndarray, radius: float, rgba: Sequence[float]
) -> None:
    """Append a thin horizontal disc to ``scene`` (if it has room).

    The disc is the body wall around the trocar.
    """
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        np.array([radius, radius, 0.001]),
        np.asarray(centre, dtype=float),
        np.eye(3).ravel(),
        np.asarray(rgba, dtype=np.float32),
    )
    scene.ngeom += 1


def add_polyline(
    scene: mujoco.MjvScene, points: np.ndarray, rgba: Sequence[float], width: float = 3.0
) -> None:
    """Append line segments joining consecutive ``points`` (n x 3) to ``scene``, as room allows."""
    colour = np.asarray(rgba, dtype=np.float32)
    for start, end in zip(points[:-1], points[1:]):
        if scene.ngeom >= scene.maxgeom:
            return
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(
            geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), colour
        )
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, width, start, end)
        scene.ngeom += 1
