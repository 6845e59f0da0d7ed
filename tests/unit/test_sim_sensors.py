"""processes/sim/core.py, the sim's view of the world: the 3D LiDAR sees raised forks the 2D LiDAR
cannot, contacts become one event per touch naming the geom, the camera renders or says why not."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from zenav.common.scenario.load import load
from zenav.common.scenario.world import solids
from zenav.processes.sim.core import SimCore

REPO = Path(__file__).resolve().parents[2]


def clean(name: str, **overrides) -> SimCore:
    return SimCore(load(name, {"noise.profile": "none", **overrides}), np.random.default_rng(0))


def world_points(core: SimCore, pts: np.ndarray) -> np.ndarray:
    d = core.data
    R = d.xmat[core._chassis].reshape(3, 3)
    return pts @ R.T + d.xpos[core._chassis]


def inside(sol, p: np.ndarray, margin: float) -> np.ndarray:
    c, s = math.cos(sol.yaw), math.sin(sol.yaw)
    dx, dy = p[:, 0] - sol.center[0], p[:, 1] - sol.center[1]
    u, v = c * dx + s * dy, -s * dx + c * dy
    return ((np.abs(u) <= sol.half[0] + margin) & (np.abs(v) <= sol.half[1] + margin)
            & (np.abs(p[:, 2] - sol.center[2]) <= sol.half[2] + margin))


def test_the_3d_lidar_sees_raised_forks_that_the_2d_lidar_misses():
    core = clean("forks_3d")
    for _ in range(150):  # 2 m closer: the forks' 5 cm edge then spans a few of the 1 deg rings
        core.step(0.8, 0.0)
    assert not core.collisions
    frame = core.sense(True)
    pts = world_points(core, frame.points)
    sol = solids(core.scenario)
    forks = [s for s in sol if "fork_" in s.name]
    on_forks = np.zeros(len(pts), bool)
    for f in forks:
        on_forks |= inside(f, pts, 1e-3)
    assert on_forks.sum() >= 5
    # every return lies on some obstacle's surface or a wall (rays see group 1 only, not the floor)
    on_any = np.zeros(len(pts), bool)
    for s in sol:
        on_any |= inside(s, pts, 1e-3)
    assert on_any.all() and pts[:, 2].min() > 0.0
    # the 2D scan, in the same pose, reports nothing at the forks: its beams toward them pass under
    angles = core.scan_angles
    ranges = frame.scan
    x0 = core.data.site_xpos[core._lidar_site]
    ends = np.column_stack((x0[0] + np.where(np.isfinite(ranges), ranges, 0) * np.cos(angles),
                            x0[1] + np.where(np.isfinite(ranges), ranges, 0) * np.sin(angles),
                            np.full(len(angles), x0[2])))
    for f in forks:
        assert not inside(f, ends, 0.01).any()


def test_the_3d_cloud_is_in_base_link_and_follows_the_robot():
    core = clean("forks_3d")
    a = core.sense(True).points
    for _ in range(120):
        core.step(0.0, 1.0)
    b = core.sense(True).points
    mount = np.asarray(core.scenario.sensors.lidar3d.mount_xyz_m)
    r = core.scenario.sensors.lidar3d
    for pts in (a, b):
        dist = np.linalg.norm(pts - mount, axis=1)
        assert np.all((dist >= r.range_min_m) & (dist <= r.range_max_m))
    assert not np.allclose(a.mean(0), b.mean(0), atol=0.05)  # turning the robot turns the cloud
    assert clean("forks").sense(True).points is None  # not fitted: nothing published


def test_driving_into_raised_forks_is_one_collision_event_naming_the_fork():
    core = clean("forks")
    hits = []
    for _ in range(60 * 20):
        hits += core.step(0.8, 0.0)
    assert hits and all("fork" in h for h in hits[:1])
    assert len(hits) == len(set(hits))  # pushing on for seconds: still one event per geom
    assert [n for _, n in core.collisions] == hits


def test_a_touch_after_letting_go_is_a_new_event_and_the_floor_never_is():
    core = clean("study")
    events = []
    for _ in range(600):  # into the pallets ahead, then back off, then into them again
        events += core.step(1.0, 0.0)
    first = list(events)
    assert first == ["wall_east"]  # between the two pallets, onto the far wall
    for _ in range(120):
        events += core.step(-0.5, 0.0)
    for _ in range(300):
        events += core.step(1.0, 0.0)
    assert len(events) > len(first)
    assert "floor" not in events


def test_camera_renders_or_says_why_not_once():
    code = ("import numpy as np\n"
            "from zenav.common.scenario.load import load\n"
            "from zenav.processes.sim.core import SimCore\n"
            "c = SimCore(load('study', {'noise.profile': 'none', 'sensors.camera': {'width': 64, 'height': 48}}),"
            " np.random.default_rng(0))\n"
            "f = c.sense(True)\n"
            "print('IMAGE', None if f.image is None else (f.image.shape, int(f.image.std() > 1)))\n"
            "print('ERROR', c.camera_error)\n"
            "print('AGAIN', c.render() is None)\n")
    out = {}
    for gl in ("egl", "disable"):
        env = dict(os.environ, MUJOCO_GL=gl)
        r = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        out[gl] = dict(line.split(" ", 1) for line in r.stdout.splitlines())
    # with GL disabled there is no image, a reason, and no second attempt
    assert out["disable"]["IMAGE"] == "None" and out["disable"]["ERROR"] != "None"
    assert out["disable"]["AGAIN"] == "True"
    # with EGL: an image of the configured size with something in it, or the reason there is none
    egl = out["egl"]
    assert egl["IMAGE"] == "((48, 64, 3), 1)" or (egl["IMAGE"] == "None" and egl["ERROR"] != "None")
