"""Bad input on every topic of a real run: garbage, truncated CDR, the wrong type, NaN and +-inf in
every float field, stamps from the past and the future, and a flood at 10x the topic's rate. Each
is counted and dropped; no process crashes; the run reaches its goal; the EKF stays finite.

A well-formed message with a plausible stamp cannot be told from real data (zenoh carries no
authentication here), so the fuzzer never sends one: those would be the run's inputs, not bad ones.
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import decode, encode
from zenav.common.recording.reader import read_mcap
from zenav.common.protocol.topics import DEFAULT_DRIVE, TOPICS, inputs_of
from zenav.common.runtime.logs import RateLimitedLog
from zenav.common.runtime.spawn import free_port
from tests.integration.runs import corridor, pids_of
from tests.samples import sample

REPO = Path(__file__).resolve().parents[2]
FAR_FUTURE_NS = tick_to_ns(10**9)
PROCESSES = ("sim", "estimator", "mapper", "planner", "controller")
LOG_EVERY_S = RateLimitedLog(None).every_s  # [s] at most one "dropped" line per topic this often
FORGED_V_MPS = -0.8  # a late, well-formed copy of each cmd_vel: full speed backwards
FORGE_LATE_S = 0.01  # [s] wall: how long after the real cmd_vel its copy goes out


def non_finite_variants(msg, msgtype: str):
    """Copies of msg with one float field (or the first element of a float array) set to NaN,
    +inf or -inf, for every float field the type has (recursively)."""
    out = []

    def walk(path: list, mtype: str):
        for name, kind, sub in messages._float_fields(mtype):
            here = path + [name]
            if kind in ("scalar", "array"):
                for bad in (np.nan, np.inf, -np.inf):
                    m = copy.deepcopy(msg)
                    parent = m
                    for step in here[:-1]:
                        parent = parent[step] if isinstance(step, int) else getattr(parent, step)
                    if kind == "scalar":
                        setattr(parent, name, bad)
                    else:
                        arr = np.array(getattr(parent, name))
                        if arr.size == 0:
                            continue
                        arr.flat[0] = bad
                        setattr(parent, name, arr)
                    out.append((".".join(map(str, here)), m))
            elif kind == "msg":
                walk(here, sub)
            else:  # a sequence of messages: the first element stands for all
                walk(here + [0], sub)

    walk([], msgtype)
    return out


def corpus(topic_name: str, now_ns: int) -> list[tuple[str, bytes]]:
    t = TOPICS[topic_name].msgtype
    good = encode(sample(topic_name, now_ns), t)
    other = "geometry_msgs/msg/TwistStamped" if t != "geometry_msgs/msg/TwistStamped" else "sensor_msgs/msg/Imu"
    wrong = encode(sample("cmd_vel" if other.endswith("TwistStamped") else "imu", now_ns), other)
    items = [("empty", b""), ("garbage", b"garbage bytes on the bus"), ("random", os.urandom(96)),
             ("truncated", good[: len(good) // 2]), ("wrong type", wrong)]
    if TOPICS[topic_name].period_ticks is not None:
        # (a well-formed goal or event is a real one whatever its stamp: not bad input)
        items.append(("from the future", encode(sample(topic_name, FAR_FUTURE_NS), t)))
        items.append(("from the past", encode(sample(topic_name, 0), t)))
    if t != "std_msgs/msg/String":
        for label, m in non_finite_variants(sample(topic_name, now_ns), t):
            items.append((f"non-finite {label}", encode(m, t)))
    return items


def _size(path: Path) -> int:
    return path.stat().st_size if path.exists() else 0


def test_bad_input_on_every_topic_is_dropped_and_the_run_carries_on(tmp_path):
    from zenav.common.runtime.bus import Bus

    port = free_port()
    out = tmp_path / "fuzz"
    env = dict(os.environ, RERUN_ANALYTICS="0")
    proc = subprocess.Popen([sys.executable, "-m", "zenav.processes.supervisor", "run", "--out", str(out),
                             "--quiet", "--listen", f"tcp/127.0.0.1:{port}", "--scenario", str(corridor(tmp_path, round_trip=True))], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop = threading.Event()
    sent = {"n": 0, "rounds": 0}  # rounds: whole corpora sent while every process was up

    def fuzz() -> None:
        with Bus.open(connect=[f"tcp/127.0.0.1:{port}"], connect_timeout_s=60) as bus:
            pubs = {name: bus.publisher(name) for name in TOPICS}
            # "from the past" is tick 0: let the run get past it before the first send
            while not stop.is_set() and _size(out / "sim.mcap") < 50_000:
                time.sleep(0.1)
            corpora = {name: corpus(name, tick_to_ns(10**6)) for name in pubs}
            # a flood first: 2 s at 10x each scheduled topic's rate of messages
            # stamped in the past, then the whole corpus of every topic five times a second
            stale = {name: encode(sample(name, 0), TOPICS[name].msgtype) for name in pubs
                     if TOPICS[name].period_ticks is not None}
            t_end = time.monotonic() + 2.0
            while not stop.is_set() and time.monotonic() < t_end:
                for name, raw in stale.items():
                    rate = TOPICS[name].rate_hz or 1.0
                    for _ in range(max(1, round(10 * rate / 10))):  # 10 rounds a second
                        pubs[name].put(raw)
                        sent["n"] += 1
                time.sleep(0.1)
            while not stop.is_set():
                up = len(pids_of(f"zenav.processes.({'|'.join(PROCESSES)}) .*{out}")) == len(PROCESSES)
                for name, pub in pubs.items():
                    for _, raw in corpora[name]:
                        pub.put(raw)
                        sent["n"] += 1
                if up and len(pids_of(f"zenav.processes.({'|'.join(PROCESSES)}) .*{out}")) == len(PROCESSES):
                    sent["rounds"] += 1
                stop.wait(0.2)

    def forge() -> None:
        """FORGE_LATE_S after each real cmd_vel, a well-formed copy for the same tick that would
        drive the robot backwards: the first valid message per topic and tick wins, so it never
        does. (A copy that races the real one, within a millisecond, can come first: on an open bus
        nothing tells them apart; TLS with access control, docs/security.md, refuses the forger.)"""
        import queue

        copies: queue.Queue[tuple[float, bytes]] = queue.Queue()  # (when it goes out, payload)
        copied: set[int] = set()  # stamps copied once: the session hears its own copies too

        def on_cmd(raw: bytes) -> None:  # never blocks the bus: the copy goes out from this thread
            try:  # the fuzzer's cmd_vel comes by too: only the controller's real ones are copied
                msg = decode(raw, TOPICS["cmd_vel"].msgtype)
                stamp = messages.stamp_ns(msg)
            except Exception:  # noqa: BLE001
                return
            if not messages.non_finite_field(msg, TOPICS["cmd_vel"].msgtype) and stamp < tick_to_ns(10**5) \
                    and stamp not in copied:
                copied.add(stamp)
                copies.put((time.monotonic() + FORGE_LATE_S,
                            encode(messages.twist_stamped(stamp, FORGED_V_MPS, 0.0), TOPICS["cmd_vel"].msgtype)))

        with Bus.open(connect=[f"tcp/127.0.0.1:{port}"], connect_timeout_s=60) as bus:
            pub = bus.publisher("cmd_vel")
            bus.subscribe("cmd_vel", on_cmd)
            while not stop.is_set():
                try:
                    due, raw = copies.get(timeout=0.1)
                except queue.Empty:
                    continue
                time.sleep(max(0.0, due - time.monotonic()))
                pub.put(raw)
                sent["forged"] = sent.get("forged", 0) + 1

    threads = [threading.Thread(target=fuzz, daemon=True), threading.Thread(target=forge, daemon=True)]
    for t in threads:
        t.start()
    try:
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        stop.set()
        for t in threads:
            t.join(10)
    assert sent["n"] > 1000
    assert proc.returncode == 0, stdout + stderr
    assert "exited" not in stderr and "restart" not in stderr, stderr  # nobody crashed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0
    stats = summary["process_stats"]
    assert sent["rounds"] >= 3, sent
    for name in PROCESSES:
        dropped = stats[name]["dropped"]
        assert json.loads((out / f"{name}.stats.json").read_text())["dropped"] == dropped
        # counted per topic: at least the empty payload and every non-finite variant of each round
        # (garbage that happens to decode, stamps from the past and re-sends are not all counted)
        for topic in sorted({i.topic for i in inputs_of(name, DEFAULT_DRIVE)}):
            always_bad = 1 + sum(label.startswith("non-finite") for label, _ in corpus(topic, 0))
            floor = (sent["rounds"] - 1) * always_bad
            assert dropped.get(topic, 0) >= floor, (name, topic, dropped, floor)
        assert_rate_limited(out / f"{name}.log", dropped)
    # the forged copies never won: ground truth never went backwards
    assert sent.get("forged", 0) > 100, sent
    v = np.array([messages.odometry_state(decode(raw, msgtype))[3] for topic, msgtype, _, raw
                  in read_mcap(out / "sim.mcap") if topic.endswith("/ground_truth/odom")])
    assert v.min() > -0.05, f"a forged cmd_vel drove the robot backwards ({v.min():.2f} m/s)"
    for path in out.glob("*.mcap"):  # nothing bad made it into a recording
        for _, msgtype, _, raw in read_mcap(path):
            assert messages.non_finite_field(decode(raw, msgtype), msgtype) is None or \
                msgtype == "sensor_msgs/msg/LaserScan"
    est = np.loadtxt(out / "trajectories" / "ekf.tum", ndmin=2)
    assert np.all(np.isfinite(est))


def assert_rate_limited(log: Path, dropped: dict[str, int]) -> None:
    """At most one "dropped <topic>" line per LOG_EVERY_S per topic (by the log's whole-second
    stamps), many drops behind each line."""
    import datetime as dt

    def seconds(line: str) -> int:
        t = dt.datetime.strptime(line[:8], "%H:%M:%S")
        return t.hour * 3600 + t.minute * 60 + t.second

    lines = log.read_text(errors="replace").splitlines()
    stamped = [ln for ln in lines if ln[:2].isdigit()]
    span = seconds(stamped[-1]) - seconds(stamped[0])
    for topic, count in dropped.items():
        at = [seconds(ln) for ln in lines if f" dropped {topic} (" in ln]
        assert at, (log.name, topic)
        # whole-second stamps: two lines LOG_EVERY_S apart can print as one second less
        assert all(b - a >= LOG_EVERY_S - 1 for a, b in zip(at, at[1:])), (log.name, topic, at)
        assert len(at) <= span / LOG_EVERY_S + 2 and (count < 20 or len(at) < count / 5), (topic, len(at), count)


def test_the_corpus_covers_every_float_field_with_nan_and_inf():
    labels = [label for label, _ in corpus("estimate/ekf", tick_to_ns(5))]
    assert sum("non-finite pose.pose.position.x" == lb for lb in labels) == 3
    assert any(lb.startswith("non-finite twist.covariance") for lb in labels)
    # and every such payload is one the inbox rejects
    for label, raw in corpus("odom", tick_to_ns(5)):
        if label.startswith("non-finite"):
            msg = decode(raw, "nav_msgs/msg/Odometry")
            assert messages.non_finite_field(msg, "nav_msgs/msg/Odometry") is not None, label
