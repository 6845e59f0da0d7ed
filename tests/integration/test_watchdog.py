"""The sim's watchdog in a real realtime run: the controller is SIGKILLed while the robot cruises;
with no fresh cmd_vel the sim brakes within the deceleration limit, nothing is hit, the supervisor
restarts the controller and the run still reaches the goal with readable recordings."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from zenav.common.protocol import messages
from zenav.common.runtime.bus import Bus
from zenav.common.protocol.clock import DT_S, ns_to_tick
from zenav.common.protocol.codec import decode
from zenav.common.scenario.load import load
from zenav.common.recording.reader import read_mcap
from zenav.common.protocol.topics import TOPICS
from zenav.processes.sim.core import WATCHDOG_DECEL_SHARE
from zenav.common.runtime.spawn import free_port
from tests.integration.runs import assert_recordings_whole, corridor, rerun_cli, sigkill_the, wait_for_line

REPO = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, RERUN_ANALYTICS="0")
CRUISE_TICKS = 15  # [ticks] at cruise speed in a row before the kill (0.25 s: not a passing peak)
STOPPED_MPS = 0.02  # [m/s] ground-truth speed taken as standing still
# [ticks] beyond cmd_timeout_s + v / (the watchdog's deceleration): its easing off near standstill
# (~5 ticks), the wheel servo's lag (~1) and the sim running a few ticks ahead of the last stamp
STOP_SLACK_TICKS = 10
# Deceleration is measured as a central difference of ground-truth (signed, forward) speed over
# DECEL_HALF_WINDOW ticks each side (5 ticks, 83 ms): one-tick differences carry the chassis' pitch
# on its soft contacts (a one-tick peak ~1.4x the five-tick one). It must stay within the limit
# itself, no tolerance: the watchdog brakes at WATCHDOG_DECEL_SHARE of it to leave room for that pitch.
DECEL_HALF_WINDOW = 2
# [ticks] of braking the window before the restart's first command must hold at least (0.25 s): enough
# for the peak deceleration over 2 * DECEL_HALF_WINDOW + 1 ticks to reach the watchdog's rate
BRAKE_SEEN_TICKS = 15


class Tap:
    """What the bus carries, as the sim sees it: (wall time, raw) per topic; decoding happens on the
    test's thread so the callback never holds up a publisher (they block rather than drop)."""

    def __init__(self, bus: Bus, topic_names: list[str]):
        self.lock = threading.Lock()
        self.raw: dict[str, list[tuple[float, bytes]]] = {n: [] for n in topic_names}
        for n in topic_names:
            bus.subscribe(n, self._on(n))

    def _on(self, name: str):
        def on_payload(raw: bytes) -> None:
            with self.lock:
                self.raw[name].append((time.monotonic(), raw))
        return on_payload

    def take(self, name: str) -> list[tuple[float, bytes]]:
        with self.lock:
            return list(self.raw[name])


def gt_from_mcap(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(ticks, (x, y, yaw, v, w) per tick) of the sim's ground truth, one row per tick."""
    rows = {}
    msgtype = TOPICS["ground_truth/odom"].msgtype
    for topic, _, log_ns, raw in read_mcap(path):
        if topic.endswith("/ground_truth/odom"):
            rows.setdefault(ns_to_tick(log_ns), messages.odometry_state(decode(raw, msgtype)))
    ticks = np.array(sorted(rows))
    return ticks, np.array([rows[k] for k in ticks])


def test_the_watchdog_stops_the_robot_within_the_decel_limit_when_the_controller_is_killed(tmp_path):
    robot = load(corridor(tmp_path)).robot
    cruise = load(corridor(tmp_path)).controller.cruise_speed_mps
    out = tmp_path / "watchdog"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "zenav.processes.supervisor", "run", "--realtime",
                             "--scenario", str(corridor(tmp_path)), "--listen", endpoint, "--out", str(out), "--quiet"],
                            cwd=REPO, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for_line(out / "sim.log", "all processes ready", 120), "the run did not start"
        with Bus.open(connect=[endpoint]) as bus:
            tap = Tap(bus, ["ground_truth/odom", "cmd_vel"])
            # wait until the robot cruises: ground-truth speed near cruise for CRUISE_TICKS in a row
            deadline, seen, run_len = time.monotonic() + 90, 0, 0
            while run_len < CRUISE_TICKS:
                assert time.monotonic() < deadline and proc.poll() is None, "the robot never cruised"
                gt = tap.take("ground_truth/odom")
                for _, raw in gt[seen:]:
                    v = messages.odometry_state(decode(raw, TOPICS["ground_truth/odom"].msgtype))[3]
                    run_len = run_len + 1 if v >= 0.95 * cruise else 0
                seen = len(gt)
                time.sleep(0.02)
            sigkill_the("controller", out)
            killed_at = time.monotonic()
            time.sleep(0.3)  # what was in flight at the kill lands
            before = [ns_to_tick(messages.stamp_ns(decode(raw, TOPICS["cmd_vel"].msgtype)))
                      for wall, raw in tap.take("cmd_vel") if wall <= killed_at + 0.3]
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert "controller vanished" in stderr and "restart 1/3" in stderr, stderr
    assert proc.returncode == 0, stdout + stderr
    last_cmd = max(before)

    # the stop is the watchdog's alone until the restarted controller's first command; a restart can
    # come before the robot stands still (the controller is up ~1.2 s after its kill), so up to that
    # command the speed must stay under the watchdog's braking envelope, and must have stopped by its
    # bound where the window reaches that far
    restarted = sorted(ns_to_tick(log_ns) for topic, _, log_ns, _ in read_mcap(out / "controller.1.mcap")
                       if topic.endswith("/cmd_vel"))
    assert restarted, "the restarted controller sent no cmd_vel"
    ticks, gt = gt_from_mcap(out / "sim.mcap")
    assert np.all(np.diff(ticks) == 1), "the sim's ground truth has gaps"
    idx = {int(k): i for i, k in enumerate(ticks)}
    timeout_ticks = int(round(robot.cmd_timeout_s / DT_S))
    v_brake = float(np.max(np.abs(gt[idx[last_cmd]:idx[last_cmd + timeout_ticks] + 1, 3])))
    assert v_brake >= 0.9 * cruise, f"not cruising when the commands stopped ({v_brake:.2f} m/s)"
    window = gt[idx[last_cmd]:idx[restarted[0]]]
    watchdog_decel = WATCHDOG_DECEL_SHARE * robot.max_linear_decel_mps2
    bound_ticks = timeout_ticks + int(np.ceil(v_brake / watchdog_decel / DT_S)) + STOP_SLACK_TICKS
    assert len(window) >= timeout_ticks + BRAKE_SEEN_TICKS, \
        f"the controller was back {len(window)} ticks after its last cmd_vel: too soon to see the watchdog brake"
    # the sim cruises through the timeout's tick and the wheels lag a tick: the envelope falls from
    # the top speed before the watchdog's slack is over
    late = np.arange(len(window)) - timeout_ticks - STOP_SLACK_TICKS
    v_top = float(np.max(np.abs(window[:timeout_ticks + STOP_SLACK_TICKS + 1, 3])))
    envelope = np.maximum(2 * STOPPED_MPS, v_top - watchdog_decel * DT_S * np.clip(late, 0, None))
    over = np.flatnonzero(np.abs(window[:, 3]) > envelope)
    assert not len(over), (f"{abs(window[over[0], 3]):.3f} m/s {over[0]} ticks after the last cmd_vel, "
                           f"above the watchdog's braking envelope ({envelope[over[0]]:.3f})")
    still = np.flatnonzero(np.abs(window[:, 3]) < STOPPED_MPS)
    if len(window) > bound_ticks:
        assert len(still), f"the robot never stopped (min speed {np.abs(window[:, 3]).min():.3f})"
    stop_ticks = int(still[0]) if len(still) else None
    if stop_ticks is not None:
        assert stop_ticks <= bound_ticks, f"stopped {stop_ticks} ticks after the last cmd_vel (bound {bound_ticks})"
        assert np.all(np.abs(window[stop_ticks:, 3]) < 2 * STOPPED_MPS), "the robot crept on after stopping"
    stop_m = float(np.hypot(*(window[-1 if stop_ticks is None else stop_ticks, :2] - window[0, :2])))

    # deceleration over the watchdog's window, from ground-truth speed (a central difference)
    v = window[:, 3] * np.sign(window[0, 3])
    n = DECEL_HALF_WINDOW
    decel = -(v[2 * n:] - v[:-2 * n]) / (2 * n * DT_S)
    peak = float(decel.max())
    stopped = (f"stopped after {stop_ticks} ticks ({stop_ticks * DT_S:.3f} s" if stop_ticks is not None else
               f"at {abs(window[-1, 3]):.3f} m/s after {len(window)} ticks ({len(window) * DT_S:.3f} s")
    print(f"watchdog: last cmd_vel tick {last_cmd}, v {v_brake:.3f} m/s, {stopped}, "
          f"bound {bound_ticks * DT_S:.3f} s) and {stop_m:.3f} m; peak decel "
          f"{peak:.3f} m/s^2 (limit {robot.max_linear_decel_mps2}); restart's first cmd_vel tick {restarted[0]}")
    assert peak <= robot.max_linear_decel_mps2, f"braked at {peak:.2f} m/s^2"
    assert peak >= 0.9 * watchdog_decel, f"the watchdog hardly braked ({peak:.2f} m/s^2)"

    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] is True and summary["collisions"] == 0
    sim_events = [messages.event_fields(decode(raw, TOPICS["events"].msgtype))["kind"]
                  for topic, _, _, raw in read_mcap(out / "sim.mcap") if topic.endswith("/events")]
    assert "collision" not in sim_events
    assert json.loads((out / "sim.stats.json").read_text())["stale_commands"] >= timeout_ticks

    # every recording is whole, decodes, and passes rerun's check (the killed controller's recovered)
    assert "controller.mcap" in summary["recovered_recordings"]
    mcaps = sorted(out.glob("*.mcap"))
    assert {p.stem for p in mcaps} >= {"sim", "estimator", "mapper", "planner", "controller", "controller.1"}
    assert_recordings_whole(out)
    for path in mcaps:  # and rerun's own MCAP check
        check = subprocess.run([rerun_cli(), "mcap", "check", str(path)], capture_output=True, text=True)
        assert check.returncode == 0, check.stdout + check.stderr
