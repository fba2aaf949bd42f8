"""``qpbench video``: decode what it wrote (frame count, size, content), the renderer, bad input.

Off-screen rendering needs an OpenGL context (EGL with Mesa on a CPU).
Without one these tests are skipped with the reason, unless
``QPBENCH_REQUIRE_EGL=1`` (set by ``.ci/run``), which makes them fail.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from click.testing import CliRunner

from qpbench.report import scene, video
from qpbench.cli import cli

FPS, DURATION, PANEL = 5, 2.0, (200, 150)


@pytest.fixture(scope="module", autouse=True)
def rendering():
    try:
        scene.gl_context(16, 16).free()
    except scene.RenderingUnavailable as exc:
        if os.environ.get("QPBENCH_REQUIRE_EGL") == "1":
            pytest.fail(f"QPBENCH_REQUIRE_EGL=1 but {exc}")
        pytest.skip(str(exc))


def decode(path):
    """``(meta, frames)`` of a video file, by imageio-ffmpeg's reader."""
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    return meta, [np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in reader]


def robot_mask(image):
    """Pixels of the arm's links (:data:`scene.LINK_RGBA`, orange, shaded)."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return (r > 120) & (r > g + 40) & (g > b + 20)


def invoke(*args):
    return CliRunner().invoke(cli, list(args))


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    out = tmp_path_factory.mktemp("video") / "two.mp4"
    result = invoke(
        "video",
        "sinusoid",
        "--solvers",
        "daqp-native,rnn",
        "--plant",
        "kinematic",
        "--duration",
        str(DURATION),
        "--fps",
        str(FPS),
        "--size",
        "x".join(map(str, PANEL)),
        "--out",
        str(out),
    )
    assert result.exit_code == 0, result.output
    return out


def test_video_has_the_frames_size_and_content_asked_for(clip):
    meta, frames = decode(clip)
    width, height = PANEL
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert meta["size"] == (2 * width, height)  # two panels side by side
    assert len(frames) == round(DURATION * FPS)
    for frame in frames:
        assert frame.std() > 20  # not blank
        for panel in (frame[:, :width], frame[:, width:]):
            assert robot_mask(panel).sum() > 0.01 * width * height  # each panel shows the arm
    first, last = robot_mask(frames[0][:, :width]), robot_mask(frames[-1][:, :width])
    assert np.count_nonzero(first ^ last) > 20  # the robot moved


def test_renderer_draws_the_robot_where_q_puts_it(sinusoid):
    renderer = scene.PanelRenderer(sinusoid, 320, 240)
    try:
        at_q0 = renderer.render(sinusoid.q0)
        q = sinusoid.q0.copy()
        q[0] += 0.5  # the whole arm turns about the base
        turned = renderer.render(q)
        again = renderer.render(sinusoid.q0)
    finally:
        renderer.close()
    assert at_q0.shape == (240, 320, 3) and at_q0.dtype == np.uint8
    assert np.array_equal(at_q0, again)
    moved = robot_mask(at_q0) ^ robot_mask(turned)
    assert moved.sum() > 0.2 * robot_mask(at_q0).sum()


def test_scene_gets_the_trocar_path_target_and_trace(sinusoid):
    renderer = scene.PanelRenderer(sinusoid, 64, 48)
    try:
        counts = []
        n = 50
        track = np.tile(sinusoid.rcm, (n, 1)) + np.linspace(0, 0.02, n)[:, None]
        clip = video.Clip(
            "x",
            np.arange(n) * 1e-3,
            np.tile(sinusoid.q0, (n, 1)),
            track,
            track,
            np.zeros(n),
            np.zeros(n),
            np.zeros(n),
        )

        def count(drawn):
            counts.append(drawn.ngeom)

        renderer.render(sinusoid.q0, count)
        before = counts[-1]
        video.panel(renderer, clip, 10, 1)
        mjv_scene = renderer.scene
        # trocar sphere + wall disc + 49 path segments + target + 10 trace segments (ticks 0..10,
        # then tick 10 again)
        assert mjv_scene.ngeom - before == 2 + (n - 1) + 1 + 11
    finally:
        renderer.close()


def test_frame_ticks_follow_real_time():
    ticks = video.frame_ticks(n_ticks=5000, dt=1e-3, fps=30, duration=5.0)
    assert len(ticks) == 150 and ticks[0] == 0 and ticks[1] == 33 and ticks[-1] == 4967
    assert video.frame_ticks(10, 1e-3, 30, 1.0)[-1] == 9  # never past the run


def test_gif_output(tmp_path):
    from PIL import Image

    out = tmp_path / "clip.gif"
    result = invoke(
        "video",
        "sinusoid",
        "--solver",
        "daqp-native",
        "--plant",
        "kinematic",
        "--duration",
        "0.4",
        "--fps",
        "10",
        "--size",
        "96x72",
        "--out",
        str(out),
    )
    assert result.exit_code == 0, result.output
    with Image.open(out) as gif:
        assert gif.n_frames == 4 and gif.size == (96, 72)
    assert not list(tmp_path.glob(".*"))  # no temporary file left


BAD = [
    (["--solver", "magic"], "unknown backend 'magic'"),
    ([], "give --solver NAME or --solvers A,B"),
    (["--solver", "daqp-native", "--out", "video.avi"], "must end in .mp4 or .gif"),
    (["--solver", "daqp-native", "--duration", "-1"], "Invalid value for '--duration'"),
    (["--solver", "daqp-native", "--duration", "0.01"], "gives no frame"),
    (["--solver", "daqp-native", "--size", "161x120"], "must be even"),
    (["--solver", "daqp-native", "--size", "big"], "expected WIDTHxHEIGHT"),
]


@pytest.mark.parametrize("args,message", BAD, ids=[" ".join(a) or "no solver" for a, _ in BAD])
def test_bad_input_is_one_line(args, message, tmp_path):
    result = invoke("video", "sinusoid", *args)
    assert result.exit_code == 2, result.output
    assert message in result.output.strip().splitlines()[-1] and "Traceback" not in result.output


def test_unwritable_out_is_refused_before_running(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    result = invoke(
        "video", "sinusoid", "--solver", "daqp-native", "--out", str(blocker / "clip.mp4")
    )
    assert result.exit_code == 2 and f"{blocker / 'clip.mp4'}: {blocker} is a file" in result.output
    result = invoke("video", "sinusoid", "--solver", "daqp-native", "--out", str(tmp_path))
    assert result.exit_code == 2 and "is a directory" in result.output
