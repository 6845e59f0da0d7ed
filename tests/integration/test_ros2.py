"""A ROS 2 peer that zenav did not write joins a run through an rmw_zenoh router and drives the robot.

The peer is zenoh-ros2-sdk (ROBOTIS' pure-Python rmw_zenoh client), given the Jazzy message
definitions locally (rosbags writes the .msg texts; there is no network here). `zenav run --ros2`
links the run to a router-mode zenoh session; `--external controller` leaves the controller's job
to the peer: it discovers the run's topics by their ROS 2 names and types, receives decoded
/carter/odom and /carter/scan, and publishes TwistStamped on /carter/cmd_vel stamped with each
/clock tick (what an rmw_zenoh node with use_sim_time does), and the robot moves in ground truth.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from zenav.common.protocol.clock import ns_to_tick, tick_to_ns
from zenav.common.protocol.codec import TYPESTORE
from zenav.common.runtime.spawn import free_port

import zenoh_ros2_sdk as sdk  # the ROS 2 peer: pip install 'zenav[test]' (scripts/test.sh does)

REPO = Path(__file__).resolve().parents[2]
TYPES = ("rosgraph_msgs/msg/Clock", "nav_msgs/msg/Odometry", "sensor_msgs/msg/LaserScan",
         "geometry_msgs/msg/TwistStamped")
SPEED_MPS = 0.25
MOVED_M = 0.3  # ground truth must move this far under the peer's commands


def write_msg_files(root: Path) -> None:
    """Each type's .msg text and its dependencies', as <pkg>/msg/<Name>.msg under root."""
    sep = "\n" + "=" * 80 + "\n"
    for msgtype in TYPES:
        blocks = TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0].split(sep)
        texts = {msgtype: blocks[0]}
        for block in blocks[1:]:
            head, _, body = block.partition("\n")
            pkg, name = head.removeprefix("MSG: ").split("/")
            texts[f"{pkg}/msg/{name}"] = body
        for name, text in texts.items():
            path = root / f"{name}.msg"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text.rstrip("\n") + "\n")


def router(port: int) -> zenoh.Session:
    """A zenoh router as rmw_zenoh's rmw_zenohd runs it: router mode, no multicast, gossip on."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(conf)


class Peer:
    """The ROS 2 side: subscriptions that keep what they hear, and a cmd_vel publisher paced by /clock."""

    def __init__(self, port: int):
        kw = dict(router_ip="127.0.0.1", router_port=port, node_name="external_controller")
        self.heard: dict[str, list] = {"odom": [], "scan": [], "ground_truth/odom": []}
        self.lock = threading.Lock()
        self.cmd = sdk.ROS2Publisher("/carter/cmd_vel", "geometry_msgs/msg/TwistStamped", **kw)
        store = self.cmd.session_mgr.store.types
        self.Header, self.Twist, self.Vector3 = (store[t] for t in (
            "std_msgs/msg/Header", "geometry_msgs/msg/Twist", "geometry_msgs/msg/Vector3"))
        self.subs = [sdk.ROS2Subscriber("/carter/clock", "rosgraph_msgs/msg/Clock", self.on_clock, **kw)]
        for name, msgtype in (("odom", "nav_msgs/msg/Odometry"), ("scan", "sensor_msgs/msg/LaserScan"),
                              ("ground_truth/odom", "nav_msgs/msg/Odometry")):
            self.subs.append(sdk.ROS2Subscriber(f"/carter/{name}", msgtype, self.keep(name), **kw))

    def keep(self, name: str):
        def on_msg(msg) -> None:
            with self.lock:
                self.heard[name].append(msg)
        return on_msg

    def on_clock(self, msg) -> None:
        # lockstep: the sim steps once it holds cmd_vel stamped with the tick's time
        self.cmd.publish(header=self.Header(stamp=msg.clock, frame_id="base_link"),
                         twist=self.Twist(linear=self.Vector3(x=SPEED_MPS, y=0.0, z=0.0),
                                          angular=self.Vector3(x=0.0, y=0.0, z=0.0)))

    def moved_m(self) -> float:
        with self.lock:
            gt = self.heard["ground_truth/odom"]
            if len(gt) < 2:
                return 0.0
            a, b = gt[0].pose.pose.position, gt[-1].pose.pose.position
        return ((b.x - a.x) ** 2 + (b.y - a.y) ** 2) ** 0.5

    def close(self) -> None:
        for s in [*self.subs, self.cmd]:
            s.close()
        self.cmd.session_mgr.close()


def endpoints(port: int, topic: str) -> tuple[set, set]:
    """(publishing nodes, subscribing nodes) of a topic, as (namespace, name) pairs."""
    info = sdk.get_topic_info(topic, router_ip="127.0.0.1", router_port=port, timeout=1.0, verbose=True)
    if info is None:
        return set(), set()
    return ({(e.node_namespace, e.node_name) for e in info.publishers},
            {(e.node_namespace, e.node_name) for e in info.subscribers})


def discovered(port: int, seen: dict) -> bool:
    """The run's topics by their ROS 2 names and types, and its processes as nodes in /carter."""
    seen["types"] = dict(sdk.get_topic_names_and_types(router_ip="127.0.0.1", router_port=port, timeout=1.0))
    for topic in ("odom", "scan", "cmd_vel"):
        seen[topic] = endpoints(port, f"/carter/{topic}")
    sim = ("/carter", "sim")
    return (seen["types"].get("/carter/odom") == ["nav_msgs/msg/Odometry"]
            and seen["types"].get("/carter/scan") == ["sensor_msgs/msg/LaserScan"]
            and seen["types"].get("/carter/cmd_vel") == ["geometry_msgs/msg/TwistStamped"]
            and sim in seen["odom"][0] and sim in seen["scan"][0]
            and {sim, ("/carter", "estimator")} <= seen["cmd_vel"][1]
            and ("/carter", "mapper") in seen["scan"][1])


def wait_for(cond, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.1)
    return cond()


def test_ros2_peer_discovers_receives_and_drives(tmp_path):
    write_msg_files(tmp_path / "msgs")
    sdk.get_registry(str(tmp_path / "msgs"))
    port = free_port()
    rtr = router(port)
    peer = Peer(port)
    log = tmp_path / "run.log"
    with log.open("w") as out:  # the child keeps its copy
        run = subprocess.Popen(
            [sys.executable, "-m", "zenav.processes.supervisor", "run", "--scenario", "study", "--external",
             "controller", "--ros2", f"tcp/127.0.0.1:{port}", "--out", str(tmp_path / "run"), "--quiet",
             "--no-record"],
            cwd=REPO, env=dict(os.environ, RERUN_ANALYTICS="0"), stdout=out, stderr=subprocess.STDOUT)
    tail = lambda: log.read_text()[-3000:]  # noqa: E731
    try:
        # discovery, as `ros2 topic list -t` and `ros2 topic info -v` do it, from the graph's liveliness
        # tokens (asked again until complete: the processes take seconds to start on a busy machine)
        seen: dict = {}
        assert wait_for(lambda: discovered(port, seen), 90), f"discovered only {seen}\n{tail()}"
        assert wait_for(lambda: peer.moved_m() > MOVED_M, 90), f"ground truth moved only {peer.moved_m():.3f} m\n{tail()}"
        with peer.lock:
            odom, scan = peer.heard["odom"][-1], peer.heard["scan"][-1]
        assert odom.child_frame_id == "base_link" and odom.twist.twist.linear.x > 0.1  # the wheels turn
        assert scan.header.frame_id == "lidar" and len(scan.ranges) > 100 and scan.range_max > scan.range_min > 0
        # lockstep: the odometry the peer heard is stamped on the 60 Hz tick grid
        ns = odom.header.stamp.sec * 10**9 + odom.header.stamp.nanosec
        assert tick_to_ns(ns_to_tick(ns)) == ns
    finally:
        run.send_signal(signal.SIGINT)
        try:
            run.wait(timeout=60)
        except subprocess.TimeoutExpired:
            run.kill()
            run.wait()
        peer.close()
        rtr.close()
    assert run.returncode in (0, 1), tail()  # stopped by us: not at the goal, but no crash
