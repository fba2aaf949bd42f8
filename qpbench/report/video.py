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

The scene and its OpenGL context are :mod:`qpbench.report.scene`'s.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from qpbench.model.problem import Problem
from qpbench.sim import harness
from qpbench.report.scene import (
    MAX_SEGMENTS,
    gl_context,
    PanelRenderer, add_disc, add_polyline, add_sphere,
)  # fmt: skip


#: Output formats by suffix.
SUFFIXES = (".mp4", ".gif")
#: Largest panel side ``--size`` takes (pixels): the off-screen framebuffer of MuJoCo is a
#: renderbuffer, at most ``GL_MAX_RENDERBUFFER_SIZE`` a side, 8192 or more on common drivers
#: (Mesa llvmpipe, EGL on NVIDIA); beyond, ``mujoco.FatalError``.
MAX_PANEL_SIDE = 8192
#: Status code of a failed (held) tick (``qpbench.sim.metrics.STATUS_NAMES``).
FAILED_STATUS = 2
#: Colours (RGBA) of what a panel adds to the scene: trocar, body wall, desired path, tip trace.
TROCAR_RGBA = (0.0, 0.75, 0.9, 0.9)
WALL_RGBA = (0.0, 0.75, 0.9, 0.35)
PATH_RGBA = (0.1, 0.7, 0.2, 1.0)
TRACE_RGBA = (0.9, 0.1, 0.1, 1.0)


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
    if max(width, height) > MAX_PANEL_SIDE:
        raise ValueError(
            f"--size {text}: at most {MAX_PANEL_SIDE} pixels a side (the off-screen buffer's "
            "limit of common OpenGL drivers)"
        )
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
