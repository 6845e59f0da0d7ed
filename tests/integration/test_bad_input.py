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
from zenav.common.protocol.topics import TOPICS
from zenav.common.runtime.spawn import free_port
from tests.samples import sample

REPO = Path(__file__).resolve().parents[2]
FAR_FUTURE_NS = tick_to_ns(10**9)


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
                             "--quiet", "--listen", f"tcp/127.0.0.1:{port}"], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop = threading.Event()
    sent = {"n": 0}

    def fuzz() -> None:
        with Bus.open(connect=[f"tcp/127.0.0.1:{port}"], connect_timeout_s=60) as bus:
            pubs = {name: bus.publisher(name) for name in TOPICS}
            # "from the past" is tick 0: let the run get past it before the first send
            while not stop.is_set() and _size(out / "sim.mcap") < 50_000:
                time.sleep(0.1)
            corpora = {name: corpus(name, tick_to_ns(10**6)) for name in pubs}
            # a flood first: 3 s at 10x each scheduled topic's rate of messages
            # stamped in the past, then the whole corpus of every topic once a second
            stale = {name: encode(sample(name, 0), TOPICS[name].msgtype) for name in pubs
                     if TOPICS[name].period_ticks is not None}
            t_end = time.monotonic() + 3.0
            while not stop.is_set() and time.monotonic() < t_end:
                for name, raw in stale.items():
                    rate = TOPICS[name].rate_hz or 1.0
                    for _ in range(max(1, round(10 * rate / 10))):  # 10 rounds a second
                        pubs[name].put(raw)
                        sent["n"] += 1
                time.sleep(0.1)
            while not stop.is_set():
                for name, pub in pubs.items():
                    for _, raw in corpora[name]:
                        pub.put(raw)
                        sent["n"] += 1
                stop.wait(1.0)

    fuzzer = threading.Thread(target=fuzz, daemon=True)
    fuzzer.start()
    try:
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        stop.set()
        fuzzer.join(10)
    assert sent["n"] > 1000
    assert proc.returncode == 0, stdout + stderr
    assert "exited" not in stderr and "restart" not in stderr, stderr  # nobody crashed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0
    stats = summary["process_stats"]
    for name in ("sim", "estimator", "mapper", "planner", "controller"):
        assert sum(stats[name]["dropped"].values()) > 0, (name, stats[name])
    for path in out.glob("*.mcap"):  # nothing bad made it into a recording
        for _, msgtype, _, raw in read_mcap(path):
            assert messages.non_finite_field(decode(raw, msgtype), msgtype) is None or \
                msgtype == "sensor_msgs/msg/LaserScan"
    est = np.loadtxt(out / "trajectories" / "ekf.tum", ndmin=2)
    assert np.all(np.isfinite(est))


def test_the_corpus_covers_every_float_field_with_nan_and_inf():
    labels = [label for label, _ in corpus("estimate/ekf", tick_to_ns(5))]
    assert sum("non-finite pose.pose.position.x" == lb for lb in labels) == 3
    assert any(lb.startswith("non-finite twist.covariance") for lb in labels)
    # and every such payload is one the inbox rejects
    for label, raw in corpus("odom", tick_to_ns(5)):
        if label.startswith("non-finite"):
            msg = decode(raw, "nav_msgs/msg/Odometry")
            assert messages.non_finite_field(msg, "nav_msgs/msg/Odometry") is not None, label
