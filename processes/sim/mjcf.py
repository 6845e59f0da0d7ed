"""The scenario's world as MuJoCo sees it: the robot (models/carter.xml) in a warehouse built from
the scenario's solids (common/scenario/world.py), with the robot at its start pose.

Geom groups say what each geom is, so the LiDAR rays can be told to see obstacles only.
"""

from __future__ import annotations

import math

import mujoco

from zenav.common.scenario.world import solids
from zenav.models import MODELS_DIR

FLOOR_GROUP = 0
OBSTACLE_GROUP = 1  # what LiDAR rays see
ROBOT_GROUP = 2  # set in models/carter.xml


def build_spec(scenario) -> mujoco.MjSpec:
    """MjSpec of the robot (models/carter.xml) in the scenario's warehouse."""
    spec = mujoco.MjSpec.from_file(str(MODELS_DIR / "carter.xml"))
    spec.modelname = f"zenav_{scenario.name}"
    sx, sy = scenario.world.size_m
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    world = spec.worldbody
    world.add_light(name="sun", pos=[sx / 2, sy / 2, 8.0], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[sx, sy, 0.1],
                   pos=[sx / 2, sy / 2, 0.0], rgba=[0.9, 0.9, 0.88, 1], group=FLOOR_GROUP)
    for sol in solids(scenario):
        world.add_geom(name=sol.name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(sol.half),
                       pos=list(sol.center), quat=[math.cos(sol.yaw / 2), 0, 0, math.sin(sol.yaw / 2)],
                       rgba=list(sol.rgba), group=OBSTACLE_GROUP)
    _scale_wheels(spec, scenario)
    x, y, yaw = scenario.start_pose
    chassis = spec.body("chassis")
    chassis.pos = [x, y, 0.0]
    chassis.quat = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    return spec


def _scale_wheels(spec: mujoco.MjSpec, scenario) -> None:
    """A wheel-radius error is a property of the wheel: the real wheel rolls R (1 + e) per radian,
    while the drive's command conversion and the odometry both assume the nominal R."""
    r = scenario.robot.wheel_radius_m
    for side, e in (("left", scenario.noise.wheel_radius_error_left),
                    ("right", scenario.noise.wheel_radius_error_right)):
        if e:
            geom = spec.geom(f"wheel_{side}")
            geom.size = [r * (1 + e), geom.size[1], r * (1 + e)]
            body = spec.body(f"wheel_{side}")
            body.pos = [body.pos[0], body.pos[1], r * (1 + e)]


def build_model(scenario) -> tuple[mujoco.MjModel, str]:
    """(MjModel, MJCF text) of the scenario's world with the robot at its start pose."""
    spec = build_spec(scenario)
    model = spec.compile()
    return model, spec.to_xml()
