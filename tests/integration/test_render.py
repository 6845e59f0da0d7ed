"""processes/tools/render.py: a recording rendered by Rerun's web viewer in headless Chromium is a
PNG of the layout with the recording drawn in it; scripts/test.sh installs
Debian's Chromium where it is missing."""

import io
import subprocess
import sys

import numpy as np

from tests.integration.runs import ENV, REPO
from zenav.common.recording.blueprint import layout
from zenav.common.recording.sinks import RerunSink


def png_pixels(data: bytes) -> np.ndarray:
    from PIL import Image  # matplotlib's dependency

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def test_a_recording_renders_to_a_png_of_the_layout_with_its_data(tmp_path):
    sink = RerunSink(tmp_path / "sim.rrd", "render-test", layout((10.0, 10.0)))
    sink.world_frame()
    sink.set_tick(0)
    img = np.full((200, 200), 255, np.uint8)
    img[90:110, 20:180] = 0  # a wall across the middle of the map
    sink.floor_image("world/map", img, (0.0, 0.0), 0.05)
    for k in range(30):
        sink.set_tick(k)
        sink.trail("ekf", 1.0 + 0.25 * k, 2.0)
    sink.close()
    out = tmp_path / "shot.png"
    done = subprocess.run([sys.executable, "-m", "zenav.processes.tools.render", str(tmp_path), "--out",
                           str(out), "--size", "800,500", "--wait-s", "90"], cwd=REPO, env=ENV,
                          capture_output=True, text=True, timeout=200)
    assert done.returncode == 0, done.stderr
    px = png_pixels(out.read_bytes())
    assert px.shape[:2] == (500, 800)
    view = px[60:440, 20:540].astype(int)  # the top-down view, left of the plots
    black = (view.max(axis=2) < 30).mean()  # the viewer's own background is light
    green = ((view[..., 1] > 150) & (view[..., 0] < 100) & (view[..., 2] < 100)).sum()
    assert black > 0.02, "the map's wall is not drawn"
    assert green > 30, "the EKF trail is not drawn"


def test_a_folder_without_recordings_is_one_line_and_exit_1(tmp_path):
    done = subprocess.run([sys.executable, "-m", "zenav.processes.tools.render", str(tmp_path)],
                          cwd=REPO, env=ENV, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert done.stderr.strip() == f"render: no .rrd recording in {tmp_path}"
