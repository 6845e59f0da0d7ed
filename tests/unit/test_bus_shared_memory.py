"""zenoh's shared memory is off unless a scenario fits sensors whose payloads gain from it (a 3D
LiDAR, a camera): for the default robot's scans and maps it costs ~17 MB a peer and saves nothing."""

from __future__ import annotations

from zenav.common.runtime.bus import session_config
from zenav.common.runtime.loop import wants_shared_memory
from zenav.common.scenario.load import load


def test_the_session_has_shared_memory_only_when_asked():
    assert session_config().get_json("transport/shared_memory/enabled") == "false"
    assert session_config(shared_memory=True).get_json("transport/shared_memory/enabled") == "true"


def test_only_a_scenario_with_large_payloads_asks_for_it():
    assert not wants_shared_memory(load("default"))
    assert wants_shared_memory(load("forks_3d"))
