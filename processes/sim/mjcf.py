"""The scenario's world as MuJoCo sees it: the robot (models/carter.xml) in a warehouse built from
the scenario's solids (common/scenario/world.py), with the robot at its start pose, its payload,
what is mounted on it, and its motors' torque limit (processes/sim/motor.py is their drive).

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

# What is mounted, as collision geoms on the chassis (massless: the robot's 53 kg includes them).
# The 3D LiDAR head: a Hesai XT32-class sensor, ~10 cm across and 7.6 cm high, centred on its mount;
# its mast a 5 cm tube from the chassis top up to the head.
LIDAR3D_HEAD_RADIUS_M = 0.05
LIDAR3D_HEAD_HALF_HEIGHT_M = 0.038
MAST_RADIUS_M = 0.025
# The front camera: a stereo head ~10 cm wide, 3 cm high and 2 cm deep, its lens at the `front`
# camera (0.37 m ahead of base_link, 5 mm proud of the chassis front).
CAMERA_HALF_SIZE_M = (0.01, 0.05, 0.015)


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
    _mount(spec, scenario)
    _limit_torques(spec, scenario.robot)
    spec.geom("chassis").mass += scenario.robot.payload_kg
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


def _mount(spec: mujoco.MjSpec, scenario) -> None:
    """Collision geoms for the sensors the scenario fits beyond the 2D LiDAR (in carter.xml): the 3D
    LiDAR's head and mast, the camera. They inherit the robot's group and contact bits."""
    chassis = spec.body("chassis")
    cyl, box = mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX
    rgba = [0.2, 0.2, 0.25, 1]
    l3 = scenario.sensors.lidar3d
    if l3 is not None:
        mx, my, mz = l3.mount_xyz_m
        chassis.add_geom(name="lidar3d", type=cyl, size=[LIDAR3D_HEAD_RADIUS_M, LIDAR3D_HEAD_HALF_HEIGHT_M, 0],
                         pos=[mx, my, mz], mass=0, rgba=rgba)
        top, bottom = mz - LIDAR3D_HEAD_HALF_HEIGHT_M, scenario.robot.height_m
        if top > bottom:
            chassis.add_geom(name="mast", type=cyl, size=[MAST_RADIUS_M, (top - bottom) / 2, 0],
                             pos=[mx, my, (top + bottom) / 2], mass=0, rgba=rgba)
    if scenario.sensors.camera is not None:
        cam = spec.camera("front").pos
        chassis.add_geom(name="camera", type=box, size=list(CAMERA_HALF_SIZE_M),
                         pos=[cam[0] - CAMERA_HALF_SIZE_M[0], cam[1], cam[2]], mass=0, rgba=rgba)


def wheel_inertia(model: mujoco.MjModel, side: str) -> float:
    """[kg m^2] the wheel's (`left` or `right`) inertia about its axle, armature included."""
    body, dof = model.body(f"wheel_{side}").id, model.joint(f"wheel_{side}").dofadr[0]
    return float(model.body_inertia[body][1] + model.dof_armature[dof])


def _limit_torques(spec: mujoco.MjSpec, robot) -> None:
    """The wheel motors' torque range: the drives' current limit (processes/sim/motor.py clips to it
    as well)."""
    for side in ("left", "right"):
        spec.actuator(f"wheel_{side}").ctrlrange = [-robot.motor_torque_limit_nm, robot.motor_torque_limit_nm]


def build_model(scenario) -> tuple[mujoco.MjModel, str]:
    """(MjModel, MJCF text) of the scenario's world with the robot at its start pose."""
    spec = build_spec(scenario)
    model = spec.compile()
    return model, spec.to_xml()
