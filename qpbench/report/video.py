"""``qpbench video``: closed-loop runs rendered off-screen by MuJoCo, one panel per backend.

:func:`make_video` runs each backend with :func:`qpbench.run`, then draws the
recorded joint angles: the arm and the tool (the model's geoms), the trocar
(a cyan sphere at r_rcm in a translucent disc, the body wall), the desired path (green line, with
the current
target as a green dot) and the tool tip's trace so far (red line), with the
time, the tip error |E_end| and the RCM error |E_rcm| written on each frame
and "HELD" where the backend failed and the robot held.  Two or more
backends are drawn side by side, with the same camera.  Frames are encoded
with imageio-ffmpeg's own ffmpeg (H.264, yuv420p) into an ``.mp4``, or with
Pillow into an ``.gif``, and the file is written atomically.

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
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from qpbench.model.problem import Problem
from qpbench.sim import harness

#: Output formats by suffix.
SUFFIXES = (".mp4", ".gif")
#: Status code of a failed (held) tick (``qpbench.sim.metrics.STATUS_NAMES``).
FAILED_STATUS = 2
#: Segments of the desired path and of the tip trace drawn, at most (the scene's extra geoms).
MAX_SEGMENTS = 250
#: Colours (RGBA): links, tool, trocar, desired path, tip trace.
LINK_RGBA = (1.0, 0.55, 0.1, 1.0)
TOOL_RGBA = (0.75, 0.75, 0.8, 1.0)
TROCAR_RGBA = (0.0, 0.75, 0.9, 0.9)
WALL_RGBA = (0.0, 0.75, 0.9, 0.35)
PATH_RGBA = (0.1, 0.7, 0.2, 1.0)
TRACE_RGBA = (0.9, 0.1, 0.1, 1.0)


#: Font scale of the text by panel height (pixels): the first whose height the panel reaches.
FONT_SCALES = (
    (400, mujoco.mjtFontScale.mjFONTSCALE_150),
    (240, mujoco.mjtFontScale.mjFONTSCALE_100),
    (0, mujoco.mjtFontScale.mjFONTSCALE_50),
)


class RenderingUnavailable(RuntimeError):
    """No OpenGL context for off-screen rendering could be created."""


@dataclass(frozen=True)
class Clip:
    """One backend's run as a video panel draws it (arrays of the run's ticks)."""

    name: str
    t: np.ndarray
    q: np.ndarray
    tip: np.ndarray
    X_d: np.ndarray
    tip_error_mm: np.ndarray
    rcm_error_mm: np.ndarray
    status: np.ndarray

    @classmethod
    def of(cls, name: str, series: dict[str, np.ndarray]) -> Clip:
        """The clip of a run's series (``qpbench.run(...).series``)."""
        keys = ("t", "q", "tip", "X_d", "tip_error_mm", "rcm_error_mm", "status")
        return cls(name, *(np.asarray(series[k]) for k in keys))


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
        self.mjr = mujoco.MjrContext(self.model, scale)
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


def frame_ticks(n_ticks: int, dt: float, fps: float, duration: float) -> np.ndarray:
    """The tick shown by each of the ``round(duration * fps)`` frames (frame f at t = f / fps)."""
    n_frames = int(round(duration * fps))  # noqa: RUF046 - duration may be a numpy float
    return np.minimum(np.round(np.arange(n_frames) / fps / dt).astype(int), n_ticks - 1)


def panel(renderer: PanelRenderer, clip: Clip, k: int, path_step: int) -> np.ndarray:
    """The panel of ``clip`` at tick ``k``.

    Robot, trocar, desired path, target, tip trace, errors.
    """
    rcm = renderer.problem.rcm

    def extras(scene: mujoco.MjvScene) -> None:
        add_sphere(scene, rcm, 0.007, TROCAR_RGBA)
        add_disc(scene, rcm, 0.04, WALL_RGBA)
        add_polyline(scene, clip.X_d[::path_step], PATH_RGBA, 5.0)
        add_sphere(scene, clip.X_d[k], 0.005, PATH_RGBA)
        add_polyline(
            scene, np.vstack([clip.tip[: k + 1 : path_step], clip.tip[k]]), TRACE_RGBA, 2.0
        )

    values = f"{clip.t[k]:.2f} s\n{clip.tip_error_mm[k]:.3g} mm\n{clip.rcm_error_mm[k]:.3g} mm"
    held = "HELD (solver failed)" if clip.status[k] == FAILED_STATUS else ""
    return renderer.render(
        clip.q[k], extras, ("time\ntip error\nRCM error", values), clip.name, held
    )


def render_frames(
    problem: Problem,
    clips: Sequence[Clip],
    fps: float,
    duration: float,
    width: int,
    height: int,
    progress: Callable[[float], None] | None = None,
) -> Iterator[np.ndarray]:
    """The video's frames: the clips' panels side by side.

    height x (len(clips) width) x 3, uint8.
    """
    renderer = PanelRenderer(problem, width, height)
    try:
        n = min(len(c.t) for c in clips)
        ticks = frame_ticks(n, problem.dt, fps, duration)
        path_step = max(1, n // MAX_SEGMENTS)
        for f, k in enumerate(ticks):
            yield np.hstack([panel(renderer, clip, int(k), path_step) for clip in clips])
            if progress is not None:
                progress((f + 1) / len(ticks))
    finally:
        renderer.close()


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``: a panel's width and height in pixels, even, at least 16."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(
            f"--size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 640x480"
        ) from None
    if width % 2 or height % 2 or width < 16 or height < 16:
        raise ValueError(f"--size {text}: width and height must be even and at least 16 pixels")
    return width, height


def check_output(path: Path) -> Path:
    """``path`` if a video can be written there (suffix, folder): else ``ValueError`` naming it."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise ValueError(f"--out {path}: the file name must end in {' or '.join(SUFFIXES)}")
    if path.is_dir():
        raise ValueError(f"--out {path}: is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out {path}: cannot create its folder ({exc.strerror})") from None
    if not os.access(path.parent, os.W_OK):
        raise ValueError(f"--out {path}: folder {path.parent} is not writable")
    return path


def write_video(path: Path, frames: Iterator[np.ndarray], fps: float) -> Path:
    """Encode ``frames`` into ``path``, atomically.

    ``.mp4``: H.264 yuv420p by imageio-ffmpeg; ``.gif``: Pillow.
    """
    path = check_output(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        (_write_gif if path.suffix.lower() == ".gif" else _write_mp4)(Path(tmp), frames, fps)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _write_mp4(path: Path, frames: Iterator[np.ndarray], fps: float) -> None:
    import imageio_ffmpeg

    writer = None
    try:
        for frame in frames:
            if writer is None:
                height, width = frame.shape[:2]
                writer = imageio_ffmpeg.write_frames(
                    str(path),
                    (width, height),
                    fps=fps,
                    codec="libx264",
                    pix_fmt_in="rgb24",
                    pix_fmt_out="yuv420p",
                    quality=7,
                    macro_block_size=2,
                    ffmpeg_log_level="error",
                )
                writer.send(None)
            writer.send(np.ascontiguousarray(frame))
    finally:
        if writer is not None:
            writer.close()


def _write_gif(path: Path, frames: Iterator[np.ndarray], fps: float) -> None:
    from PIL import Image

    images = [
        Image.fromarray(frame).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
        for frame in frames
    ]
    images[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=round(1000 / fps),
        loop=0,
        optimize=True,
    )


def make_video(
    problem: Problem,
    backends: Sequence[str],
    out: Path,
    duration: float | None = None,
    plant: str = "dynamic",
    fps: float = 30.0,
    size: tuple[int, int] = (640, 480),
    progress: Callable[[str, float], None] | None = None,
) -> Path:
    """Run every backend on ``problem`` and write the video of the runs to ``out``; return its path.

    Parameters
    ----------
    problem
        A loaded scenario.
    backends
        Backend names; one panel each, in this order.
    out
        ``.mp4`` or ``.gif`` file (checked before anything runs).
    duration
        Seconds simulated and shown (real time); the scenario's by default.
    plant, fps, size
        The plant of the runs; frames per second; panel width and height in
        pixels (even numbers).
    progress
        Called with a stage (``"<backend>"`` while it runs, ``"rendering"``) and the fraction done.
    """
    out = check_output(out)
    duration = problem.duration if duration is None else float(duration)
    width, height = parse_size(f"{size[0]}x{size[1]}")
    if fps <= 0 or round(duration * fps) < 1:
        raise ValueError(f"--duration {duration:g} s at {fps:g} frames per second gives no frame")
    gl_context(16, 16).free()  # fail here, before the runs, if there is no OpenGL
    clips = []
    for name in backends:
        stage = (lambda f, name=name: progress(name, f)) if progress else None
        result = harness.run(problem, name, plant=plant, duration=duration, progress=stage)
        clips.append(Clip.of(name, result.series))
    frames = render_frames(
        problem,
        clips,
        fps,
        duration,
        width,
        height,
        (lambda f: progress("rendering", f)) if progress else None,
    )
    return write_video(out, frames, fps)
