"""common/recording/blueprint.py, live.py and the Rerun sink's viewer side: the layout every recording
carries, the trails, and how --viewer names (or fails to find) a viewer."""

import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rerun.blueprint as rrb

from zenav.common.errors import ZenavError
from zenav.common.recording import live
from zenav.common.recording.blueprint import COLORS, COSTMAP, MAP, layout, trail_entity
from zenav.common.recording.sinks import RerunSink
from zenav.common.runtime.spawn import free_port

RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent))


def entities_of(rrd: Path) -> dict[str, int]:
    """{entity path: chunks} of an .rrd, recording and blueprint stores together, by `rerun rrd stats`."""
    out = subprocess.run([RERUN, "rrd", "stats", str(rrd)], capture_output=True, text=True, check=True).stdout
    section = out.split("Num chunks per entity", 1)[1].split("\n\n", 1)[0]
    rows = [line.rsplit(": ", 1) for line in section.splitlines() if line.startswith("/")]
    return {path: int(n) for path, n in rows}


def test_the_layout_is_one_large_top_down_view_beside_one_plot_per_quantity():
    bp = layout((14.0, 10.0))
    main, plots = bp.root_container.contents
    assert isinstance(main, rrb.Spatial3DView) and main.origin == "/world"
    assert isinstance(plots, rrb.Vertical)
    origins = [v.origin for v in plots.contents if isinstance(v, rrb.TimeSeriesView)]
    assert origins == ["/metrics/position_error", "/metrics/heading_error", "/metrics/cmd_vel",
                       "/metrics/planner"]
    assert bp.root_container.column_shares[0] > 2 * bp.root_container.column_shares[1]
    # the eye looks down on the floor's centre from above it
    eye = main.properties["EyeControls3D"]
    (px, py, pz), = eye.position.as_arrow_array().to_pylist()
    (tx, ty, tz), = eye.look_target.as_arrow_array().to_pylist()
    assert (tx, ty, tz) == (7.0, 5.0, 0.0)
    assert abs(px - tx) < 0.01 * pz and abs(py - ty) < 0.02 * pz and pz > 14.0
    # the costmap is its own layer, hidden until switched on; trails show their whole history
    overrides = main.visualizer_overrides
    assert isinstance(overrides[COSTMAP], rrb.EntityBehavior)
    assert all(isinstance(overrides[trail_entity(s)], rrb.VisibleTimeRanges) for s in COLORS)


def test_a_recording_carries_the_layout_and_a_trail_is_one_segment_per_step(tmp_path):
    path = tmp_path / "sim.rrd"
    sink = RerunSink(path, "rid", layout((14.0, 10.0)))
    for k, (x, y) in enumerate([(1.0, 1.0), (1.5, 1.0), (2.0, 1.5)]):
        sink.set_tick(k)
        sink.trail("ground_truth", x, y)
        sink.trail("ekf", x + 0.1, y)
    sink.close()
    entities = entities_of(path)
    assert any(p.startswith("/view/") for p in entities)  # the blueprint travels in the file
    assert f"/{trail_entity('ground_truth')}" in entities and f"/{trail_entity('ekf')}" in entities
    assert MAP == "world/map" and COSTMAP == "world/costmap"
    assert set(COLORS) == {"ground_truth", "ekf", "odom_only", "dead_reckoning", "drive"}


def test_a_trail_logs_nothing_for_its_first_point_then_the_segment_from_the_last():
    sink = RerunSink.__new__(RerunSink)
    logged = []
    sink._trail_ends = {}
    sink.log = lambda entity, archetype, static=False: logged.append((entity, archetype))
    sink.trail("drive", 1.0, 2.0)
    assert logged == []
    sink.trail("drive", 1.5, 2.0)
    (entity, strip), = logged
    assert entity == "world/trail/drive"
    pts = strip.strips.as_arrow_array().to_pylist()[0]
    assert [p[:2] for p in pts] == [[1.0, 2.0], [1.5, 2.0]]


@pytest.mark.parametrize("address, url", [
    ("rerun+http://10.0.0.2:9876/proxy", "rerun+http://10.0.0.2:9876/proxy"),
    ("viewer-host:9000", "rerun+http://viewer-host:9000/proxy"),
    ("9100", "rerun+http://127.0.0.1:9100/proxy"),
])
def test_viewer_addresses_are_grpc_urls(address, url):
    assert live.viewer_url(address) == url


@pytest.mark.parametrize("address", ["http://host:9876", "rerun+http://host/proxy", "a b", "host:port"])
def test_a_malformed_viewer_address_is_one_clear_error(address):
    with pytest.raises(ZenavError, match="expected a Rerun gRPC URL"):
        live.viewer_url(address)


def test_no_viewer_flag_is_no_viewer_and_with_no_record_it_is_refused():
    assert live.resolve_viewer(None) is None
    with pytest.raises(ZenavError, match="--no-record"):
        live.resolve_viewer("", no_record=True)


def test_a_named_viewer_that_does_not_answer_is_refused_in_a_few_seconds(monkeypatch):
    monkeypatch.setattr(live, "REACH_TIMEOUT_S", 0.5)
    t0 = time.monotonic()
    with pytest.raises(ZenavError, match="nothing answers at rerun\\+http://127.0.0.1:"):
        live.resolve_viewer(str(free_port()))
    assert time.monotonic() - t0 < 5


def test_spawning_a_viewer_without_a_display_is_one_clear_error(monkeypatch):
    monkeypatch.setattr(live, "DEFAULT_PORT", free_port())  # nothing runs there to join
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ZenavError, match="no display to open a Rerun viewer on"):
        live.resolve_viewer("")


def test_the_default_viewer_is_joined_when_one_already_listens(monkeypatch):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        monkeypatch.setattr(live, "DEFAULT_PORT", s.getsockname()[1])
        monkeypatch.delenv("DISPLAY", raising=False)  # no viewer is started: none is needed
        monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
        assert live.resolve_viewer("") == f"rerun+http://127.0.0.1:{s.getsockname()[1]}/proxy"
