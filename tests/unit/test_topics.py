"""common/protocol/topics.py: the static tick schedule."""

import pytest

from zenav.common.errors import ConfigError
from zenav.common.protocol.topics import (
    DEFAULT_DRIVE,
    DRIVE_MODES,
    ESTIMATE_MODES,
    PIPELINE_LAG,
    PLAN_LAG,
    PROCESSES,
    SCAN_PERIOD,
    TOPICS,
    Input,
    due_inputs,
    drive_estimate,
    inputs_of,
    map_corrected,
    published_by,
    runs_at,
    topic,
)

TICKS = range(0, 6 * SCAN_PERIOD + 1)
PLAN_PHASE = SCAN_PERIOD // 2


def test_every_tick_topics_are_due_at_every_tick_and_never_before_tick_0():
    for name in ("clock", "ground_truth/odom", "odom", "imu", "cmd_vel", "estimate/ekf",
                 "estimate/odom_only", "estimate/dead_reckoning"):
        t = topic(name)
        assert t.period_ticks == 1 and t.rate_hz == 60
        assert all(t.due(k) for k in TICKS)
        assert not t.due(-1)


def test_scan_map_and_costmap_are_due_only_at_multiples_of_the_scan_period():
    for name in ("scan", "points", "map", "costmap"):
        t = topic(name)
        assert [k for k in TICKS if t.due(k)] == list(range(0, TICKS[-1] + 1, SCAN_PERIOD))
        assert t.rate_hz == pytest.approx(10.0)


def test_plan_is_due_at_the_scan_rate_half_a_period_after_each_costmap():
    t = topic("plan")
    assert t.rate_hz == pytest.approx(10.0)
    assert [k for k in TICKS if t.due(k)] == list(range(PLAN_PHASE, TICKS[-1] + 1, SCAN_PERIOD))
    assert not t.due(PLAN_PHASE - SCAN_PERIOD)  # nothing before tick 0


def test_on_change_topics_are_never_due():
    for name in ("events", "goal_pose"):
        t = topic(name)
        assert t.period_ticks is None and t.rate_hz is None
        assert not any(t.due(k) for k in TICKS)


def test_topic_key_is_prefixed_by_the_namespace():
    assert topic("estimate/ekf").key() == "carter/estimate/ekf"
    assert topic("scan").key("robot2") == "robot2/scan"


def test_unknown_topic_raises_config_error_naming_it():
    with pytest.raises(ConfigError, match="unknown topic 'nope'"):
        topic("nope")


def test_runs_at_follows_each_process_outputs():
    for k in TICKS:
        assert runs_at("sim", k)
        assert runs_at("estimator", k)
        assert runs_at("controller", k)
        assert runs_at("mapper", k) == (k % SCAN_PERIOD == 0)
        assert runs_at("planner", k) == (k % SCAN_PERIOD == PLAN_PHASE)
    assert not runs_at("nobody", 0)


def test_inputs_of_each_process():
    def names(process, mode="ekf+map", **kw):
        return [(i.topic, i.lag, i.latched) for i in inputs_of(process, mode, **kw)]

    assert names("sim") == [("cmd_vel", 0, False)]
    assert names("estimator") == [("clock", 0, False), ("odom", 0, False), ("imu", 0, False),
                                  ("cmd_vel", 1, False)]
    assert names("mapper", "odom_only") == [("clock", 0, False), ("scan", 0, False),
                                            ("estimate/odom_only", 0, False)]
    assert names("mapper", points=True)[-1] == ("points", 0, False)
    assert names("planner", "dead_reckoning+map") == [
        ("clock", 0, False), ("costmap", PIPELINE_LAG, False), ("map_odom", PIPELINE_LAG, False),
        ("estimate/dead_reckoning", 0, False), ("goal_pose", 0, True)]
    assert names("controller") == [("clock", 0, False), ("estimate/ekf", 0, False),
                                   ("plan", PLAN_LAG, False), ("map_odom", PIPELINE_LAG, False),
                                   ("goal_pose", 0, True),
                                   ("scan", 0, False)]  # scan: the collision guard
    assert names("controller", points=True)[-1] == ("points", 0, False)


def test_the_drive_modes_are_each_estimate_blind_and_with_the_map_correction():
    assert DRIVE_MODES == ("ekf", "odom_only", "dead_reckoning", "ekf+map", "odom_only+map", "dead_reckoning+map")
    assert DEFAULT_DRIVE == "ekf+map"
    for mode in ESTIMATE_MODES:
        assert drive_estimate(mode) == mode and not map_corrected(mode)
        assert drive_estimate(mode + "+map") == mode and map_corrected(mode + "+map")


@pytest.mark.parametrize("mode", ESTIMATE_MODES)
def test_blind_modes_drive_without_map_odom_and_the_mapper_maps_with_the_same_estimate(mode):
    """Blind: the planner and controller never wait for map_odom (lockstep does not hold them for
    the mapper's correction); +map: both wait for the one of PIPELINE_LAG ticks ago. Either way the
    mapper maps with the mode's estimate, and only the planner and controller schedules differ."""
    estimate = f"estimate/{mode}"
    for process in ("planner", "controller"):
        blind = inputs_of(process, mode)
        corrected = inputs_of(process, mode + "+map")
        assert "map_odom" not in [i.topic for i in blind]
        assert [i for i in corrected if i.topic == "map_odom"] == [Input("map_odom", lag=PIPELINE_LAG)]
        assert [i for i in corrected if i.topic != "map_odom"] == blind
        assert estimate in [i.topic for i in blind]
    for process in ("sim", "estimator", "mapper"):
        assert inputs_of(process, mode) == inputs_of(process, mode + "+map")
    assert Input(estimate, at_stamp_of="scan") in inputs_of("mapper", mode)
    # at the planner's tick a blind controller waits for nothing the mapper publishes
    assert due_inputs(inputs_of("controller", mode), PLAN_PHASE) == ["clock", estimate]
    assert due_inputs(inputs_of("controller", mode + "+map"), PLAN_PHASE) == ["clock", estimate, "map_odom"]


@pytest.mark.parametrize("mode", DRIVE_MODES)
def test_every_input_is_published_by_another_process_and_due_when_its_reader_runs(mode):
    for process in PROCESSES:
        for i in inputs_of(process, mode, points=True):
            assert i.topic in TOPICS
            assert TOPICS[i.topic].publisher != process
            if i.latched or all(runs_at(process, k) for k in TICKS):
                continue
            # a scan-rate reader's inputs land on the ticks it runs, lag included
            for k in TICKS:
                if runs_at(process, k) and k >= i.lag:
                    assert TOPICS[i.topic].due(k - i.lag), (process, i.topic, k)


def test_estimator_waits_for_the_previous_tick_cmd_vel_except_at_tick_0():
    inputs = inputs_of("estimator")
    assert due_inputs(inputs, 0) == ["clock", "odom", "imu"]
    assert due_inputs(inputs, 1) == ["clock", "odom", "imu", "cmd_vel"]


def test_due_inputs_applies_the_lag_to_the_topic_schedule():
    inputs = [Input("scan", lag=2)]
    assert [k for k in TICKS if due_inputs(inputs, k)] == [
        k for k in TICKS if k >= 2 and (k - 2) % SCAN_PERIOD == 0]


def test_planner_waits_for_the_costmap_of_pipeline_lag_ticks_before():
    inputs = inputs_of("planner")
    assert due_inputs(inputs, PLAN_PHASE) == ["clock", "costmap", "map_odom", "estimate/ekf"]
    assert due_inputs(inputs, SCAN_PERIOD) == ["clock", "estimate/ekf"]


def test_controller_waits_for_the_plan_only_plan_lag_ticks_after_each_plan():
    inputs = inputs_of("controller")
    plan_ticks = [k for k in TICKS if "plan" in due_inputs(inputs, k)]
    assert plan_ticks == [k + PLAN_LAG for k in TICKS
                          if topic("plan").due(k) and k + PLAN_LAG <= TICKS[-1]]
    assert due_inputs(inputs, 1) == ["clock", "estimate/ekf"]
    assert due_inputs(inputs, SCAN_PERIOD) == ["clock", "estimate/ekf", "scan"]
    # the plan of k-6 and the map correction of the same costmap tick the planner used (k-3), on the
    # planner's ticks: the plan's budget is a whole planner period
    assert PLAN_LAG == SCAN_PERIOD
    assert due_inputs(inputs, PLAN_PHASE + SCAN_PERIOD) == ["clock", "estimate/ekf", "plan", "map_odom"]


def test_mapper_waits_for_the_scan_only_on_scan_ticks():
    assert due_inputs(inputs_of("mapper"), SCAN_PERIOD) == ["clock", "scan", "estimate/ekf"]
    assert due_inputs(inputs_of("mapper"), SCAN_PERIOD + 1) == ["clock", "estimate/ekf"]


def test_due_inputs_skips_inputs_stamped_before_the_process_joined():
    inputs = inputs_of("estimator")
    assert due_inputs(inputs, 10, since=10) == ["clock", "odom", "imu"]
    assert due_inputs(inputs, 11, since=10) == ["clock", "odom", "imu", "cmd_vel"]


def test_latched_inputs_are_never_due():
    for k in TICKS:
        assert "goal_pose" not in due_inputs(inputs_of("planner"), k)
        assert "goal_pose" not in due_inputs(inputs_of("controller"), k)


def test_unknown_process_raises_config_error():
    with pytest.raises(ConfigError, match="unknown process 'navigator'"):
        inputs_of("navigator")


def test_unknown_drive_with_raises_config_error_listing_the_modes():
    with pytest.raises(ConfigError, match="--drive-with 'gps'.*ekf, odom_only, dead_reckoning, ekf\\+map"):
        inputs_of("controller", "gps")
    with pytest.raises(ConfigError, match="--drive-with 'gps\\+map'"):
        drive_estimate("gps+map")


def test_each_process_publishes_something():
    for process in PROCESSES:
        assert published_by(process)
