"""What the summary needs from a run, read once and given as arrays.

`read_for_summary` reads the run folder once (through zenav.common.recording.reader: every
instance of every process, restarted ones included); the functions below turn its topics into
arrays for the figure functions. The mapper's maps are the exception: a run holds thousands of
them (about 1 GB on `long`), so `maps` streams them from the MCAP files one at a time. Ticks are
the 60 Hz clock's; poses (x [m], y [m], yaw [rad]).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from zenav.common.grid import GridSpec
from zenav.common.protocol import messages
from zenav.common.protocol.clock import ns_to_tick
from zenav.common.protocol.codec import decode
from zenav.common.protocol.topics import ESTIMATE_MODES
from zenav.common.recording.reader import Recording, instance_files, read_mcap, read_run

# what the figures use: ground truth, the estimates, every process's events, the plans, the
# mapper's correction (not the map, streamed by `maps`, nor the costmap, scans or commands: the
# biggest topics of a run)
SUMMARY_TOPICS = ("ground_truth/odom", "events", "plan", "map_odom",
                  *(f"estimate/{m}" for m in ESTIMATE_MODES))
POSE_COV = [0, 1, 5]  # x, y, yaw rows/columns of a 6 x 6 pose covariance


def read_for_summary(out: Path, namespace: str) -> Recording:
    """The run folder's SUMMARY_TOPICS of `namespace`, every process instance (empty when none)."""
    return read_run(out, topics=SUMMARY_TOPICS, namespace=namespace)


def _messages(rec: Recording, process: str, topic_name: str) -> Iterator[tuple[int, object]]:
    """(tick, decoded message) of one process's topic, in the order they were published."""
    msgtype = rec.msgtypes.get(topic_name)
    for tick, raws in rec.ticks(process, topic_name).items():
        for raw in raws:
            yield tick, decode(raw, msgtype)


def states(rec: Recording, process: str, topic_name: str) -> tuple[np.ndarray, np.ndarray]:
    """(ticks (N,), (N, 5) states x, y, yaw, v, w) of an Odometry topic."""
    ticks, values = [], []
    for tick, msg in _messages(rec, process, topic_name):
        ticks.append(tick)
        values.append(messages.odometry_state(msg))
    return np.array(ticks, dtype=np.int64), np.array(values).reshape(-1, 5)


@dataclass
class Estimates:
    """One estimator mode over a run: ticks (N,), states (N, 5), covariances (N, 3, 3) of x, y, yaw."""

    ticks: np.ndarray
    states: np.ndarray
    covs: np.ndarray

    def select(self, keep: np.ndarray) -> Estimates:
        return Estimates(self.ticks[keep], self.states[keep], self.covs[keep])


def estimates(rec: Recording, mode: str) -> Estimates:
    """The estimator's `estimate/<mode>` Odometry with its pose covariance."""
    ticks, values, covs = [], [], []
    for tick, msg in _messages(rec, "estimator", f"estimate/{mode}"):
        ticks.append(tick)
        values.append(messages.odometry_state(msg))
        covs.append(np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)[np.ix_(POSE_COV, POSE_COV)])
    return Estimates(np.array(ticks, dtype=np.int64), np.array(values).reshape(-1, 5),
                     np.array(covs).reshape(-1, 3, 3))


def plans(rec: Recording) -> list[tuple[int, np.ndarray]]:
    """(first tick, (M, 3) path) for each distinct non-empty plan, in order."""
    out: list[tuple[int, np.ndarray]] = []
    last = None
    for tick, msg in _messages(rec, "planner", "plan"):
        plan = messages.path_xyyaw(msg)
        if len(plan) and (last is None or plan.shape != last.shape or not np.array_equal(plan, last)):
            out.append((tick, plan))
            last = plan
    return out


def events(rec: Recording) -> list[dict]:
    """Every process's events, by stamp (processes in name order where stamps tie)."""
    out = []
    for process in sorted(rec.by_process):
        out += [messages.event_fields(msg) for _, msg in _messages(rec, process, "events")]
    return sorted(out, key=lambda e: e["t_ns"])


def corrections(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """(ticks (N,), (N, 3) map <- odom transforms) of the mapper's map_odom."""
    ticks, values = [], []
    for tick, msg in _messages(rec, "mapper", "map_odom"):
        ticks.append(tick)
        values.append(messages.transform_xyyaw(msg))
    return np.array(ticks, dtype=np.int64), np.array(values, dtype=float).reshape(-1, 3)


def maps(out: Path, namespace: str) -> Iterator[tuple[int, GridSpec, np.ndarray]]:
    """(tick, grid, (H, W) int8 array: 100 occupied, 0 free, -1 unknown) of each map the mapper
    published, every instance's in the order they ran, decoded one at a time from its MCAP files."""
    channel = f"/{namespace}/map"
    for path in instance_files(out, "mapper"):
        for _, msgtype, log_ns, raw in read_mcap(path, [channel]):
            msg = decode(raw, msgtype)
            yield ns_to_tick(log_ns), GridSpec.of_message(msg), messages.grid_array(msg)
