"""common/recording/reader.py: a run folder read back, restarted instances included; the recorded
scenario as a scenario file."""

from __future__ import annotations

import json

import numpy as np

from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import encode
from zenav.common.recording.reader import instance_files, load_run, read_run, to_toml
from zenav.common.recording.sinks import McapSink
from zenav.common.scenario.config import from_dict
from zenav.common.scenario.load import load
from zenav.common.scenario.params import Scenario

ODOM = "nav_msgs/msg/Odometry"


def write_mcap(path, channel: str, ticks) -> None:
    sink = McapSink(path)
    for k in ticks:
        sink.write(channel, ODOM, encode(messages.odometry(tick_to_ns(k), float(k), 0.0, 0.0, 0.0, 0.0), ODOM),
                   tick_to_ns(k))
    sink.close()


def test_instance_files_come_in_the_order_the_instances_ran(tmp_path):
    for name in ("estimator.mcap", "estimator.10.mcap", "estimator.2.mcap", "estimator.1.mcap", "mapper.1.mcap"):
        (tmp_path / name).touch()
    assert [p.name for p in instance_files(tmp_path, "estimator")] == [
        "estimator.mcap", "estimator.1.mcap", "estimator.2.mcap", "estimator.10.mcap"]
    assert [p.name for p in instance_files(tmp_path, "mapper")] == ["mapper.1.mcap"]


def test_a_restarted_process_is_read_from_every_instance_file(tmp_path):
    write_mcap(tmp_path / "estimator.mcap", "/carter/estimate/ekf", range(0, 5))
    write_mcap(tmp_path / "estimator.1.mcap", "/carter/estimate/ekf", range(5, 9))
    rec = load_run(tmp_path)
    ticks = rec.ticks("estimator", "estimate/ekf")
    assert list(ticks) == list(range(9)) and rec.namespace == "carter"
    assert rec.msgtypes["estimate/ekf"] == ODOM and rec.last_tick("estimate/ekf") == 8


def test_read_run_keeps_only_the_topics_and_the_namespace_asked_for(tmp_path):
    write_mcap(tmp_path / "sim.mcap", "/carter/odom", range(3))
    write_mcap(tmp_path / "sim.1.mcap", "/other/odom", range(3, 5))
    write_mcap(tmp_path / "estimator.mcap", "/carter/estimate/ekf", range(3))
    rec = read_run(tmp_path, topics=("odom",), namespace="carter")
    assert set(rec.topics()) == {"odom"} and list(rec.ticks("sim", "odom")) == [0, 1, 2]
    assert read_run(tmp_path / "nothing-here").by_process == {}


def test_a_recorded_scenario_written_as_toml_loads_back_equal(tmp_path):
    from zenav.common.scenario.config import to_dict

    # what the supervisor writes as scenario.json, with overrides that exercise nested tables
    data = json.loads(json.dumps(to_dict(load("default", {"seed": 5, "ekf.q_v_m2ps3": 3.5}))))
    data.pop("source")
    path = tmp_path / "scenario.toml"
    path.write_text(to_toml(data))
    loaded = load(str(path))
    assert from_dict(Scenario, {**data, "source": loaded.source}, "scenario.json") == loaded
    assert np.isclose(loaded.time_limit_s, data["time_limit_s"])
