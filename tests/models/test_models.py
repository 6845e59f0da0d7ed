"""tests/models: every MJCF compiles, steps a second without MuJoCo warnings, has the names code expects."""

import math

import mujoco
import numpy as np
import pytest

from zenav.common.scenario import params as sc
from zenav.common.scenario.load import builtin_names, load
from zenav.common.scenario.world import solids
from zenav.processes.sim.mjcf import OBSTACLE_GROUP, ROBOT_GROUP, build_model
from zenav.models import MODELS_DIR

ROBOT_BODIES = ("chassis", "wheel_left", "wheel_right")
ROBOT_GEOMS = ("chassis", "wheel_left", "wheel_right", "caster_front", "caster_rear", "lidar")
SENSORS = {"gyro": mujoco.mjtSensor.mjSENS_GYRO, "accel": mujoco.mjtSensor.mjSENS_ACCELEROMETER,
           "encoder_left": mujoco.mjtSensor.mjSENS_JOINTPOS, "encoder_right": mujoco.mjtSensor.mjSENS_JOINTPOS}
SITES = ("imu", "lidar")
ACTUATORS = ("wheel_left", "wheel_right")
JOINTS = ("root", "wheel_left", "wheel_right")
SCENARIOS = builtin_names()


def step_one_second(model, ctrl=(0.0, 0.0)) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    data.ctrl[:] = ctrl
    for _ in range(int(round(1.0 / model.opt.timestep))):
        mujoco.mj_step(model, data)
    return data


def assert_no_warnings(data):
    counts = {mujoco.mjtWarning(i).name: int(data.warning[i].number) for i in range(len(data.warning))}
    assert not any(counts.values()), {k: v for k, v in counts.items() if v}


def assert_robot_names(model):
    for name in ROBOT_BODIES:
        assert model.body(name).id >= 0
    for name in ROBOT_GEOMS:
        assert model.geom_group[model.geom(name).id] == ROBOT_GROUP
    for name in JOINTS:
        assert model.joint(name).id >= 0
    assert model.jnt_type[model.joint("root").id] == mujoco.mjtJoint.mjJNT_FREE
    for name, kind in SENSORS.items():
        assert model.sensor_type[model.sensor(name).id] == kind
    for name in SITES:
        assert model.site_bodyid[model.site(name).id] == model.body("chassis").id
    for name in ACTUATORS:
        act = model.actuator(name)
        assert model.actuator_trntype[act.id] == mujoco.mjtTrn.mjTRN_JOINT
        assert act.trnid[0] == model.joint(name).id
    assert model.nu == len(ACTUATORS)
    assert model.camera("front").id >= 0


def test_the_robot_model_compiles_and_has_the_names_code_expects():
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "carter.xml"))
    assert_robot_names(model)
    assert model.body_subtreemass[model.body("chassis").id] == pytest.approx(sc.RobotParams().mass_kg)


def test_the_robot_model_steps_a_second_without_warnings():
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "carter.xml"))
    data = step_one_second(model, ctrl=(5.0, 5.0))
    assert_no_warnings(data)
    assert np.all(np.isfinite(data.qpos))


def test_the_robot_geometry_matches_the_study():
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "carter.xml"))
    robot = sc.RobotParams()
    chassis = model.geom("chassis")
    assert 2 * model.geom_size[chassis.id][:2] == pytest.approx([robot.length_m, robot.width_m])
    top = model.geom_pos[chassis.id][2] + model.geom_size[chassis.id][2]
    assert top == pytest.approx(robot.height_m)
    left = model.body_pos[model.body("wheel_left").id]
    right = model.body_pos[model.body("wheel_right").id]
    assert left[1] - right[1] == pytest.approx(robot.wheel_separation_m)
    assert left[2] == pytest.approx(robot.wheel_radius_m)
    assert model.geom_size[model.geom("wheel_left").id][0] == pytest.approx(robot.wheel_radius_m)
    assert model.site_pos[model.site("lidar").id] == pytest.approx(sc.Lidar2D().mount_xyz_m)


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_world_compiles_and_steps_a_second_without_warnings(name):
    scenario = load(name)
    model, xml = build_model(scenario)
    assert xml.lstrip().startswith("<mujoco")
    data = step_one_second(model)
    assert_no_warnings(data)
    assert np.all(np.isfinite(data.qpos))
    # the robot stays on the floor where the scenario put it
    assert data.qpos[:2] == pytest.approx(scenario.start_pose[:2], abs=0.01)
    assert abs(data.qpos[2]) < 0.01
    data = step_one_second(model, ctrl=(3.0, -3.0))  # and turning on the spot
    assert_no_warnings(data)


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_world_has_the_names_code_expects(name):
    scenario = load(name)
    model, _ = build_model(scenario)
    assert_robot_names(model)
    floor = model.geom("floor")
    assert model.geom_type[floor.id] == mujoco.mjtGeom.mjGEOM_PLANE
    for sol in solids(scenario):
        g = model.geom(sol.name)
        assert model.geom_group[g.id] == OBSTACLE_GROUP
        assert model.geom_size[g.id] == pytest.approx(sol.half)
        assert model.geom_pos[g.id] == pytest.approx(sol.center)
    chassis = model.body("chassis").id
    x, y, yaw = scenario.start_pose
    assert model.body_pos[chassis][:2] == pytest.approx([x, y])
    assert model.body_quat[chassis] == pytest.approx([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)], abs=1e-12)


@pytest.mark.parametrize("name", SCENARIOS)
def test_what_a_scenario_mounts_collides_with_obstacles_unseen_by_the_robots_rays(name):
    scenario = load(name)
    model, _ = build_model(scenario)
    mounted = ["lidar"] + (["lidar3d", "mast"] if scenario.sensors.lidar3d is not None else []) \
        + (["camera"] if scenario.sensors.camera is not None else [])
    present = {model.geom(i).name for i in range(model.ngeom)}
    assert not {"lidar3d", "mast", "camera"} - set(mounted) & present  # only what is fitted
    for name in mounted:
        g = model.geom(name).id
        assert model.geom_bodyid[g] == model.body("chassis").id
        assert model.geom_group[g] == ROBOT_GROUP and model.geom_contype[g] and model.geom_conaffinity[g]
    if scenario.sensors.lidar3d is not None:
        # the mast reaches from the chassis top to the head, the head is centred on the mount
        mast, head = model.geom("mast").id, model.geom("lidar3d").id
        z_mount = scenario.sensors.lidar3d.mount_xyz_m[2]
        assert model.geom_pos[head][2] == pytest.approx(z_mount)
        assert model.geom_pos[mast][2] - model.geom_size[mast][1] == pytest.approx(scenario.robot.height_m)
        assert model.geom_pos[mast][2] + model.geom_size[mast][1] == pytest.approx(z_mount - model.geom_size[head][1])


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_world_round_trips_through_its_mjcf_text(name):
    model, xml = build_model(load(name))
    again = mujoco.MjModel.from_xml_string(xml)
    assert (again.ngeom, again.nbody, again.nsensor, again.nu) == (model.ngeom, model.nbody, model.nsensor, model.nu)
    assert_robot_names(again)
