"""Scenario files read and checked: a built-in name or a path -> the TOML typed into the frozen
Scenario (config.py from_dict) and validated; every mistake is one ConfigError line naming the file,
the key and what was expected."""

from __future__ import annotations

import tomllib
from pathlib import Path

from zenav.common.errors import ConfigError
from zenav.common.scenario.config import from_dict, with_overrides
from zenav.common.scenario.params import (DEFAULT_NOISE_PROFILE, NOISE_PROFILES, Noise, PlannerParams,
                                          Scenario, Sensors)
from zenav.common.scenario.world import obstacle_footprints, point_in_obstacles, unreachable_goal
from zenav.models import SCENARIOS_DIR

# noise parameters that are sigmas, densities or counts: none may be negative
NON_NEGATIVE_NOISE = ("encoder_counts_per_rev", "encoder_sigma_rad", "slip_turn_sigma", "odom_xy_sigma_m",
                      "odom_yaw_sigma_rad", "odom_v_sigma_mps", "odom_w_sigma_radps", "gyro_sigma_radps",
                      "gyro_bias_walk_radps_sqrt_s", "accel_sigma_mps2", "accel_bias_walk_mps2_sqrt_s",
                      "lidar_range_sigma_m")


def builtin_names() -> list[str]:
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml"))


def resolve_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"scenario file {p} does not exist")
        return p
    builtin = SCENARIOS_DIR / f"{name_or_path}.toml"
    if not builtin.is_file():
        raise ConfigError(f"unknown scenario {name_or_path!r}; built-ins: {', '.join(builtin_names())} "
                          "(or give a path to a .toml file)")
    return builtin


def load(name_or_path: str, overrides: dict[str, object] | None = None) -> Scenario:
    """Load and validate a scenario; ConfigError (one line, naming file and key) when it is wrong."""
    path = resolve_path(name_or_path)
    where = path.name
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    data.pop("source", None)
    overrides = dict(overrides or {})
    noise = data.get("noise")
    if "noise.profile" in overrides:
        # the profile fills the parameters left out, so it is chosen before the table is built
        if not isinstance(noise, dict):
            noise = data["noise"] = {}
        noise["profile"] = overrides.pop("noise.profile")
    profile = noise.get("profile", DEFAULT_NOISE_PROFILE) if isinstance(noise, dict) else DEFAULT_NOISE_PROFILE
    if not isinstance(profile, str) or profile not in NOISE_PROFILES:
        raise ConfigError(f"{where}: noise.profile: expected one of {', '.join(NOISE_PROFILES)}, got {profile!r}")
    scenario = from_dict(Scenario, data, where)
    if overrides:
        scenario = with_overrides(scenario, overrides, "--set")
    scenario = with_overrides(scenario, {"source": str(path.resolve())}, where)
    validate(scenario, where)
    return scenario


def validate(s: Scenario, where: str) -> None:
    """Checks beyond types: sizes and choices, start and goals on the floor, not inside obstacles,
    and each goal reachable from the one before (world.py unreachable_goal). The first problem
    found raises ConfigError."""
    _check_values(s, where)
    _check_noise(s.noise, where)
    _check_sensors(s.sensors, where)
    _check_poses(s, where)
    i = unreachable_goal(s)
    if i is not None:
        before = "start" if i == 0 else f"goals[{i - 1}]"
        raise ConfigError(f"{where}: goals[{i}].pose: {s.goals[i].pose[:2]} cannot be reached from {before} "
                          f"by a robot of {2 * s.robot.inscribed_radius_m:.2f} m width; expected a goal "
                          "connected by free floor")


def _check_values(s: Scenario, where: str) -> None:
    sx, sy = s.world.size_m
    if sx <= 0 or sy <= 0:
        raise ConfigError(f"{where}: world.size_m: expected two positive numbers, got {s.world.size_m}")
    if not s.goals:
        raise ConfigError(f"{where}: goals: expected at least one [[goals]] entry")
    if s.time_limit_s <= 0:
        raise ConfigError(f"{where}: time_limit_s: expected a positive number, got {s.time_limit_s}")
    r = s.robot
    if r.payload_kg < 0 or r.motor_time_constant_s <= 0 or r.motor_torque_limit_nm <= 0:
        raise ConfigError(f"{where}: robot: expected payload_kg >= 0, motor_time_constant_s > 0 and "
                          f"motor_torque_limit_nm > 0, got {r.payload_kg}, {r.motor_time_constant_s}, "
                          f"{r.motor_torque_limit_nm}")
    if not 0 <= r.motor_gain_mismatch < 1:
        raise ConfigError(f"{where}: robot.motor_gain_mismatch: expected 0 <= g < 1, got {r.motor_gain_mismatch}")
    gains = {k: getattr(s.mapper, k) for k in ("match_gain", "match_yaw_gain")}
    if any(not 0 < g <= 1 for g in gains.values()):
        raise ConfigError(f"{where}: mapper: expected 0 < gain <= 1, got {gains}")
    if s.ekf.odom_mode not in ("velocity", "pose"):
        raise ConfigError(f"{where}: ekf.odom_mode: expected velocity or pose, got {s.ekf.odom_mode!r}")
    if s.planner.planner not in PlannerParams.PLANNERS:
        raise ConfigError(f"{where}: planner.planner: expected {', '.join(PlannerParams.PLANNERS)}, "
                          f"got {s.planner.planner!r}")
    if s.planner.motion_model not in PlannerParams.MOTION_MODELS:
        raise ConfigError(f"{where}: planner.motion_model: expected "
                          f"{', '.join(PlannerParams.MOTION_MODELS)}, got {s.planner.motion_model!r}")


def _check_noise(noise: Noise, where: str) -> None:
    if noise.odom_from not in ("encoders", "ground_truth"):
        raise ConfigError(f"{where}: noise.odom_from: expected encoders or ground_truth, got {noise.odom_from!r}")
    if not 0.0 <= noise.lidar_dropout_prob < 1.0:
        raise ConfigError(f"{where}: noise.lidar_dropout_prob: expected 0 <= p < 1, got {noise.lidar_dropout_prob}")
    negative = [k for k in NON_NEGATIVE_NOISE if getattr(noise, k) < 0]
    if negative:
        raise ConfigError(f"{where}: noise.{negative[0]}: expected a number >= 0, got {getattr(noise, negative[0])}")


def _check_sensors(sensors: Sensors, where: str) -> None:
    l3 = sensors.lidar3d
    if l3 is not None and (l3.rings < 1 or l3.horizontal_samples < 1 or l3.vertical_fov_deg[0] > l3.vertical_fov_deg[1]):
        raise ConfigError(f"{where}: sensors.lidar3d: expected rings >= 1, horizontal_samples >= 1 and "
                          f"vertical_fov_deg [low, high], got {l3.rings}, {l3.horizontal_samples}, {l3.vertical_fov_deg}")
    cam = sensors.camera
    if cam is not None and not (16 <= cam.width <= 640 and 16 <= cam.height <= 480):
        raise ConfigError(f"{where}: sensors.camera: expected 16..640 x 16..480 pixels, got {cam.width} x {cam.height}")


def _check_poses(s: Scenario, where: str) -> None:
    """The start and every goal on the floor, at least the robot's half width from walls and obstacles."""
    sx, sy = s.world.size_m
    footprints = obstacle_footprints(s)
    margin = s.robot.inscribed_radius_m
    named = [("start", s.start)] + [(f"goals[{i}].pose", g.pose) for i, g in enumerate(s.goals)]
    for key, (x, y, _) in named:
        if not (margin <= x <= sx - margin and margin <= y <= sy - margin):
            raise ConfigError(f"{where}: {key}: ({x}, {y}) is off the map; expected within "
                              f"[{margin:.2f}, {sx - margin:.2f}] x [{margin:.2f}, {sy - margin:.2f}]")
        hit = point_in_obstacles(footprints, x, y, margin)
        if hit:
            raise ConfigError(f"{where}: {key}: ({x}, {y}) is inside or within {margin:.2f} m of {hit}; "
                              "expected a pose in free space")
