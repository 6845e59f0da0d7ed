"""Scenarios as data: the frozen dataclasses a scenario file (load.py) is read into.

Everything a run depends on is here: the warehouse layout, the robot's start and goals, the
sensors, the noise, and each process's parameters with their defaults. The MJCF world is generated
from it (processes/sim/mjcf.py); nobody hand-edits XML to make a new layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


# ---- robot (the study's parameters) ------------------------------------------------------------
@dataclass(frozen=True)
class RobotParams:
    wheel_separation_m: float = 0.413
    wheel_radius_m: float = 0.14
    max_linear_speed_mps: float = 2.0
    max_angular_speed_radps: float = 3.0
    max_linear_accel_mps2: float = 2.0
    max_linear_decel_mps2: float = 2.0
    max_angular_accel_radps2: float = 2.68
    length_m: float = 0.730
    width_m: float = 0.499
    height_m: float = 0.280
    mass_kg: float = 53.0  # [kg] empty (RMP Lite 220 sheet); models/carter.xml's masses add up to it
    payload_kg: float = 0.0  # [kg] carried, added to the chassis (the RMP Lite 220's standard load: 50 kg)
    cmd_timeout_s: float = 0.5  # [s] sim time without a fresh cmd_vel before the watchdog brakes
    # Each wheel's hub motor and its drive (processes/sim/motor.py): a PI speed loop on the wheel's
    # measured speed, tuned on the empty robot for a critically damped closed loop with both poles
    # at -1 / motor_time_constant_s. [s] assumed: tens of ms is what AMR hub-motor speed loops give.
    motor_time_constant_s: float = 0.05
    # [N m] per wheel, the drive's current limit: 103 kg (53 kg + the 50 kg standard load) at
    # 2 m/s^2 plus castor drag needs ~15.5 N m on a 0.14 m wheel; 20 N m (280 W at 2 m/s) is within
    # the peak of the RMP Lite 220's 11-inch hub motors (assumed; the sheet gives no torque).
    motor_torque_limit_nm: float = 20.0
    # the two speed loops' gains differ: the left wheel turns at (1 - g/2), the right at (1 + g/2)
    # of its reference (assumed: 0.5 %, the order of the left/right asymmetry UMBmark finds in
    # uncalibrated differential drives). Only the commands do not see it: the encoders do.
    motor_gain_mismatch: float = 0.005

    @property
    def inscribed_radius_m(self) -> float:
        return self.width_m / 2.0

    @property
    def circumscribed_radius_m(self) -> float:
        return math.hypot(self.length_m / 2.0, self.width_m / 2.0)


# ---- world --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Box:
    """A static box obstacle standing on the floor: shelving row, pallet stack, wall piece."""

    center: tuple[float, float]
    size: tuple[float, float]  # [m] along x, y before yaw
    height_m: float = 2.0
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class Forklift:
    pose: tuple[float, float, float]  # x [m], y [m], yaw [deg]; forks point along +x of the pose
    fork_height_m: float = 0.17  # [m] underside of the forks above the floor


@dataclass(frozen=True)
class World:
    size_m: tuple[float, float]  # [m] the floor spans [0, x] x [0, y], walled around
    wall_height_m: float = 2.5
    shelves: tuple[Box, ...] = ()
    pallets: tuple[Box, ...] = ()
    boxes: tuple[Box, ...] = ()
    forklifts: tuple[Forklift, ...] = ()


# ---- sensors and noise --------------------------------------------------------------------------
@dataclass(frozen=True)
class Lidar2D:
    beams: int = 271
    fov_deg: float = 270.0
    range_min_m: float = 0.1
    range_max_m: float = 20.0
    mount_xyz_m: tuple[float, float, float] = (0.30, 0.0, 0.20)  # base_from_lidar


@dataclass(frozen=True)
class Lidar3D:
    """A spinning multi-ring LiDAR (the Nova Carter's Hesai XT32 is 32 rings, -16..+15 deg),
    published as `points` at the scan rate. Rays see obstacles (geom group 1), not the floor: the
    cloud needs no ground removal downstream."""

    rings: int = 32
    vertical_fov_deg: tuple[float, float] = (-16.0, 15.0)  # [deg] lowest and highest ring
    horizontal_samples: int = 360  # per ring, over 360 deg
    range_min_m: float = 0.1
    range_max_m: float = 20.0
    mount_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.45)  # base_from_lidar3d, on a mast


@dataclass(frozen=True)
class Camera:
    """The front camera (models/carter.xml `front`), rendered offscreen at the scan rate (10 Hz)."""

    width: int = 320
    height: int = 240


@dataclass(frozen=True)
class Sensors:
    """What is fitted: the 2D LiDAR always; a 3D LiDAR and a camera only when their table is given."""

    lidar2d: Lidar2D = field(default_factory=Lidar2D)
    lidar3d: Lidar3D | None = None
    camera: Camera | None = None


# Each profile's parameter values; a scenario's [noise] table overrides any of them.
NOISE_PROFILES: dict[str, dict[str, object]] = {
    "none": dict(
        odom_from="encoders", encoder_counts_per_rev=0, encoder_sigma_rad=0.0,
        wheel_radius_error_left=0.0, wheel_radius_error_right=0.0, slip_turn_fraction=0.0,
        slip_turn_sigma=0.0, odom_xy_sigma_m=0.0, odom_yaw_sigma_rad=0.0, odom_v_sigma_mps=0.0,
        odom_w_sigma_radps=0.0, gyro_sigma_radps=0.0, gyro_bias_radps=0.0, gyro_bias_walk_radps_sqrt_s=0.0,
        accel_sigma_mps2=0.0, accel_bias_mps2=0.0, accel_bias_walk_mps2_sqrt_s=0.0,
        lidar_range_sigma_m=0.0, lidar_dropout_prob=0.0),
    # The study's simulation: white noise on the odometry pose and twist (its odometry-only errors,
    # mean 0.067 m / RMS 0.077 m in position and RMS 0.020 rad in heading, are what sigma 0.05 m per
    # axis and 0.02 rad give), white gyro and accelerometer noise, a clean LiDAR.
    "study": dict(
        odom_from="ground_truth", encoder_counts_per_rev=0, encoder_sigma_rad=0.0,
        wheel_radius_error_left=0.0, wheel_radius_error_right=0.0, slip_turn_fraction=0.0,
        slip_turn_sigma=0.0, odom_xy_sigma_m=0.05, odom_yaw_sigma_rad=0.02, odom_v_sigma_mps=0.02,
        odom_w_sigma_radps=0.02, gyro_sigma_radps=0.01, gyro_bias_radps=0.0, gyro_bias_walk_radps_sqrt_s=0.0,
        accel_sigma_mps2=0.05, accel_bias_mps2=0.0, accel_bias_walk_mps2_sqrt_s=0.0,
        lidar_range_sigma_m=0.0, lidar_dropout_prob=0.0),
    # What a calibrated AMR's wheel odometry and a MEMS IMU do: 4096-count encoders, wheel radii off
    # by 0.05 % either way (0.1 % left-right: what UMBmark calibration leaves), a gyro bias of
    # 0.001 rad/s that random-walks, a biased accelerometer, and a LiDAR with 1 cm range noise and
    # 1 % dropouts. No synthetic slip: the encoders read the wheels' real rotation, so the physics'
    # slip (models/carter.xml, processes/sim/motor.py) is in the odometry already.
    "realistic": dict(
        odom_from="encoders", encoder_counts_per_rev=4096, encoder_sigma_rad=0.0,
        wheel_radius_error_left=0.0005, wheel_radius_error_right=-0.0005, slip_turn_fraction=0.0,
        slip_turn_sigma=0.0, odom_xy_sigma_m=0.0, odom_yaw_sigma_rad=0.0, odom_v_sigma_mps=0.0,
        odom_w_sigma_radps=0.0, gyro_sigma_radps=0.01, gyro_bias_radps=0.001,
        gyro_bias_walk_radps_sqrt_s=1e-4, accel_sigma_mps2=0.05, accel_bias_mps2=0.02,
        accel_bias_walk_mps2_sqrt_s=1e-3, lidar_range_sigma_m=0.01, lidar_dropout_prob=0.01),
}
DEFAULT_NOISE_PROFILE = "realistic"


@dataclass(frozen=True)
class Noise:
    """Sensor noise by profile (NOISE_PROFILES); every parameter left out takes the profile's value.

    The models are in processes/sim/noise.py. Sigmas are 1 sigma; `_walk_..._sqrt_s` are random-walk
    densities (the bias spreads by that times sqrt(seconds))."""

    profile: str = DEFAULT_NOISE_PROFILE  # study | realistic | none
    odom_from: str | None = None  # encoders: dead-reckoned wheels; ground_truth: true pose + white noise
    encoder_counts_per_rev: int | None = None  # 0 = exact angles
    encoder_sigma_rad: float | None = None  # [rad] white, per tick per wheel increment
    wheel_radius_error_left: float | None = None  # fraction: the wheel is R (1 + e); all else assumes R
    wheel_radius_error_right: float | None = None
    slip_turn_fraction: float | None = None  # fraction of the yaw increment over-reported
    slip_turn_sigma: float | None = None  # its white part, per tick
    odom_xy_sigma_m: float | None = None  # [m] ground_truth odometry only
    odom_yaw_sigma_rad: float | None = None
    odom_v_sigma_mps: float | None = None
    odom_w_sigma_radps: float | None = None
    gyro_sigma_radps: float | None = None
    gyro_bias_radps: float | None = None  # [rad/s] initial bias, every axis
    gyro_bias_walk_radps_sqrt_s: float | None = None  # [rad/s/sqrt(s)]
    accel_sigma_mps2: float | None = None
    accel_bias_mps2: float | None = None  # [m/s^2] initial bias, every axis
    accel_bias_walk_mps2_sqrt_s: float | None = None
    lidar_range_sigma_m: float | None = None  # [m] 2D and 3D LiDAR
    lidar_dropout_prob: float | None = None  # per beam

    def __post_init__(self):
        if self.profile not in NOISE_PROFILES:
            raise ValueError(f"profile: expected one of {', '.join(NOISE_PROFILES)}, got {self.profile!r}")
        for name, value in NOISE_PROFILES[self.profile].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)


# ---- process parameters -------------------------------------------------------------------------
@dataclass(frozen=True)
class EkfParams:
    """The EKF over [x, y, yaw, v, w, b_g] (processes/estimator/ekf.py).

    Process noise: continuous white-noise densities (the discrete Q of a step is density * dt).
    Measurement noise: 1 sigma. Defaults tuned so the EKF's average NEES against ground truth lies in
    its 95 % band on the built-in scenarios (tests/unit/test_evaluation_nees.py, `zenav compare`)."""

    odom_mode: str = "velocity"  # velocity: fuse odometry's (v, w); pose: also its (x, y, yaw), as the study
    q_xy_m2ps: float = 1e-6  # [m^2/s] pose random walk beyond the rates: the unicycle's idealisation
    q_xy_per_m_m2pm: float = 1e-4  # [m^2/m] and per metre driven: wheel slip, radius errors
    q_yaw_rad2ps: float = 1e-6  # [rad^2/s]
    q_v_m2ps3: float = 4.0  # [m^2/s^3] acceleration as white noise (robot: up to 2 m/s^2)
    q_w_rad2ps3: float = 4.0  # [rad^2/s^3]
    q_bias_rad2ps3: float = 1e-8  # [rad^2/s^3] gyro bias random walk (realistic: (1e-4 rad/s/sqrt(s))^2)
    odom_xy_sigma_m: float = 0.05  # [m] pose mode only
    odom_yaw_sigma_rad: float = 0.02  # [rad] pose mode only
    odom_v_sigma_mps: float = 0.02  # [m/s]
    # odometry's yaw rate carries the wheels' radius mismatch, a systematic error a white R cannot
    # describe: it is trusted far less than the gyro (whose bias the filter tracks)
    odom_w_sigma_radps: float = 0.1  # [rad/s]
    # [rad/s] with both encoders still (v = w = 0 exactly): the chassis is not turning; 0: off
    odom_w_sigma_at_rest_radps: float = 0.002
    # yaw-rate error per unit yaw rate: scrub on turns (the motor and contact model slips < 0.01 %
    # of an on-the-spot turn; 1 % allows for floors less even than the sim's)
    odom_w_sigma_per_radps: float = 0.01
    odom_w_sigma_per_mps: float = 0.1  # [rad/m] per unit speed (unequal wheel radii); at rest it is exact
    gyro_sigma_radps: float = 0.01  # [rad/s]
    init_xy_sigma_m: float = 0.002  # the start pose is known
    init_yaw_sigma_rad: float = 0.005
    init_v_sigma_mps: float = 0.01  # the robot starts at rest
    init_w_sigma_radps: float = 0.01
    init_bias_sigma_radps: float = 0.002  # [rad/s] a MEMS gyro's turn-on bias
    gate_probability: float = 0.9999  # an innovation less likely than this under S is an outlier
    silent_after_s: float = 0.25  # [s] without a fused measurement before a sensor is flagged silent


@dataclass(frozen=True)
class MapperParams:
    resolution_m: float = 0.05
    l_hit: float = 0.85  # log-odds added at a beam end
    l_miss: float = -0.4  # log-odds added along a beam
    l_min: float = -2.0
    l_max: float = 3.5
    occupied_threshold: float = 0.65  # probability above which a cell is lethal
    inflation_radius_m: float = 0.9
    cost_scaling: float = 5.0  # [1/m] exp decay of cost beyond the inscribed radius
    # [m] a return's end point is pushed this far on along its ray, so a hit on a face marks the
    # cell behind the face (the obstacle's), not the free one in front; half a cell
    hit_offset_m: float = 0.025
    # [m] in the map's layer a beam clears no cell whose stretch of it is centred within
    # clear_margin_m / sin(incidence) of the surface it returned from (capped at clear_margin_max_m):
    # a grazing beam, with the pose a few mm off, would otherwise clear the surface's first row of
    # cells. The scan matcher scores against a layer of its own without the margin, which clears a
    # surface that went in a little off (docs/physics.md, "Localisation"); 0: one layer, no margin
    clear_margin_m: float = 0.02
    clear_margin_max_m: float = 0.5
    floor_clearance_m: float = 0.05  # [m] 3D returns below this height are the floor: ignored
    # [m] 3D returns up to this far above the robot's top still mark (the chassis pitches, the
    # sensor is noisy, and a surface just above the top is the face of what the robot would hit)
    top_margin_m: float = 0.05
    voxel_height_m: float = 0.05  # [m] height of one slice of the 3D voxel layer
    points_max_range_m: float = 5.0  # [m] 3D returns farther than this (horizontally) are not used
    # scan-to-map matching (processes/mapper/scan_match.py): each scan's pose is searched within a
    # window of the estimate plus the correction so far; match_window_m = 0: off. The window is
    # match_window_m / match_window_rad, grown by the motion since the last accepted match (the
    # drift rates below) and by match_cov_sigmas standard deviations of the growth of the
    # estimator's covariance over it, up to match_max_window_m / match_max_window_rad
    match_window_m: float = 0.06
    match_window_rad: float = 0.02
    match_max_window_m: float = 0.3
    match_max_window_rad: float = 0.12
    match_drift_m_per_m: float = 0.05  # [m/m] position drift per metre driven
    match_drift_rad_per_m: float = 0.01  # [rad/m] heading drift per metre driven
    match_drift_rad_per_rad: float = 0.05  # [rad/rad] heading drift per radian turned (slip on a spot turn)
    match_cov_sigmas: float = 3.0
    match_field_sigma_m: float = 0.05  # [m] the likelihood field's Gaussian of the distance to an obstacle
    match_field_reach_m: float = 0.3  # [m] the field is 0 beyond this
    match_max_returns: int = 160  # returns scored, evenly picked
    match_min_returns: int = 30  # fewer returns than this near mapped obstacles: no matching
    match_min_support: float = 0.3  # share of returns that must land near mapped obstacles
    # prior on the move: at a move of one window, this share of a full score per scored return. On
    # x-y only by default: it keeps a fit from sliding along a uniform aisle, while any wall fixes
    # the heading; a pull toward the estimate's heading held odometry's heading error after a turn
    # (slip) in the fit, and the map was built on along it a cell off (docs/physics.md)
    match_prior_weight: float = 0.05
    match_prior_yaw_weight: float = 0.0
    # the covariance weights each candidate by exp((score - best) / this) (score: mean likelihood)
    match_cov_temperature: float = 0.01
    match_min_score: float = 0.5  # mean likelihood at the fit below this: not confident, rejected
    match_max_sigma_m: float = 0.02  # [m] an x-y direction is constrained when its sd is within this
    match_max_sigma_rad: float = 0.01  # [rad] the heading likewise
    match_early_scans: int = 10  # while fewer scans are in the map, one that cannot be matched is trusted
    # share of each scan's best fit taken into the correction, in x-y and in the heading. The
    # heading is what a match fixes best (every wall); taken part way, the correction trailed
    # odometry's heading drift through a new aisle and the map was built on along it. x-y along an
    # aisle is fixed only near its ends, and there a fit scatters by a centimetre: averaged over
    # more scans, less of that is left in the correction when the aisle stops fixing it.
    match_gain: float = 0.25
    match_yaw_gain: float = 1.0
    # a map_server YAML (common/mapfile.py; `zenav run --map`): localise against that map with
    # mapping off; "" maps as the robot goes
    prior_map: str = ""


@dataclass(frozen=True)
class PlannerParams:
    """OMPL (or grid A*) over the costmap with the rotated rectangular footprint."""

    PLANNERS = ("rrtconnect", "rrtstar", "informedrrtstar", "bitstar", "astar")
    MOTION_MODELS = ("se2", "reeds_shepp", "dubins")

    planner: str = "rrtconnect"  # one of PLANNERS (rrtstar, bitstar: optimise ClearanceObjective); astar: the study's grid baseline
    motion_model: str = "se2"  # se2: turns on the spot (Nova Carter); reeds_shepp, dubins: turning radius
    turning_radius_m: float = 0.8  # [m] reeds_shepp and dubins only
    clearance_m: float = 0.15  # [m] the footprint never plans closer than this to a lethal cell
    preferred_clearance_m: float = 0.35  # [m] tried first; clearance_m only where no such path exists
    blocked_clearance_m: float = 0.05  # [m] the rest of the plan closer than this on a new costmap: replan
    # the optimising planners' objective: each motion costs its length times
    # 1 + clearance_cost_weight * exp(-(clearance - clearance_m) / clearance_cost_scale_m) at its
    # midpoint, so a path pays for running close to obstacles; 0: path length alone
    clearance_cost_weight: float = 2.0
    clearance_cost_scale_m: float = 0.2
    replan_off_plan_m: float = 0.3  # [m] the estimate this far from the plan: replan
    check_budget: int = 20000  # validity checks one query may spend (deterministic stop; optimising planners use all)
    solve_time_s: float = 3.0  # [s] cap on one query's CPU time (a safety net; check_budget normally ends it)
    simplify: bool = True  # vertex reduction (and, for reeds_shepp and dubins, B-spline smoothing) after the planner
    waypoint_spacing_m: float = 0.1


@dataclass(frozen=True)
class ControllerParams:
    """Regulated pure pursuit (Nav2's RPP) with a collision guard on the scan (and 3D points)."""

    cruise_speed_mps: float = 0.8
    lookahead_m: float = 0.35  # [m] shortest lookahead; it grows with speed up to max_lookahead_m
    lookahead_time_s: float = 0.6  # [s] lookahead = clip(|v| * lookahead_time_s, lookahead_m, max_lookahead_m)
    max_lookahead_m: float = 0.8
    rotate_in_place_rad: float = 0.5  # heading error to the carrot above which the robot turns on the spot
    regulated_min_radius_m: float = 0.9  # [m] curves tighter than this are driven proportionally slower
    min_regulated_speed_mps: float = 0.15  # floor of curvature and proximity regulation
    proximity_clearance_m: float = 0.30  # [m] plan clearance below which speed scales down with it
    approach_distance_m: float = 0.5  # [m] to the goal (or a stop point), speed scales down with distance
    corner_stop_rad: float = 0.3  # [rad] a plan corner sharper than this is a stop point: stop, turn, go on
    min_approach_speed_mps: float = 0.04
    goal_tolerance_m: float = 0.05
    goal_yaw_tolerance_rad: float = 0.05
    heading_gain: float = 2.5
    guard_margin_m: float = 0.05  # [m] the collision guard's footprint grows by this on every side
    guard_stop_gap_m: float = 0.10  # [m] the guard stops this far short of the first return on the arc
    guard_horizon_m: float = 2.0  # [m] of commanded arc the guard looks along


@dataclass(frozen=True)
class Goal:
    pose: tuple[float, float, float]  # x [m], y [m], yaw [deg]


@dataclass(frozen=True)
class Scenario:
    name: str
    world: World
    start: tuple[float, float, float]  # x [m], y [m], yaw [deg]
    goals: tuple[Goal, ...]
    description: str = ""
    seed: int = 0
    time_limit_s: float = 120.0
    goal_reached_m: float = 0.25  # [m] ground truth within this of the goal counts as reached
    # [m] an intermediate goal is passed once the drive estimate is this close (common/goals.py)
    waypoint_radius_m: float = 0.2  # below goal_reached_m: passing a goal counts as reaching it
    robot: RobotParams = field(default_factory=RobotParams)
    sensors: Sensors = field(default_factory=Sensors)
    noise: Noise = field(default_factory=Noise)
    ekf: EkfParams = field(default_factory=EkfParams)
    mapper: MapperParams = field(default_factory=MapperParams)
    planner: PlannerParams = field(default_factory=PlannerParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    source: str = ""  # the file it came from (filled by load)

    @property
    def start_pose(self) -> tuple[float, float, float]:
        return self.start[0], self.start[1], math.radians(self.start[2])

    @property
    def goal_poses(self) -> list[tuple[float, float, float]]:
        return [(g.pose[0], g.pose[1], math.radians(g.pose[2])) for g in self.goals]
