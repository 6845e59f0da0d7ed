"""Watching a run: what the supervisor hears on the bus (events, ground truth, liveliness and
readiness tokens), and the loop that waits for the end of the run.

The bus's callbacks feed a `Monitor` from their own threads; `watch` runs on the main thread until
an end event (arrived, collision, timeout), a crash the run cannot survive, or the stop event. The
wall clock comes from the caller (the shell passes time.monotonic), and the progress line is only
made here: the shell prints it.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

import numpy as np

from zenav.common.errors import CodecError, MessageRejected
from zenav.common.protocol import messages
from zenav.common.protocol.codec import decode
from zenav.common.protocol.topics import TOPICS

READY_TIMEOUT_S = 60.0  # [s] wall for every process to join the mesh and declare itself ready
STOP_GRACE_S = 10.0  # [s] wall a process gets to finish its recording after SIGINT
END_KINDS = ("collision", "arrived", "timeout")  # in this order: a collision outranks an arrival
PROGRESS_EVERY_S = 1.0  # [s] wall between progress lines
GT_KEPT = 8  # the newest ground-truth payloads kept for the next read of Monitor.gt


class Monitor:
    """What the supervisor learns from the bus while the run goes on (callback threads).

    drops: counts and logs undecodable messages (`drop(key, reason)`).
    """

    def __init__(self, drops):
        self.lock = threading.Lock()
        self.ended = threading.Event()
        self.events: list[dict] = []
        self.goal_index = 0  # the goal the robot is driving to, from the controller's waypoint events
        # ground truth comes 60 times a second and is read about once a second: the newest
        # GT_KEPT payloads are kept (a subscription that keeps the last few) and decoded when asked
        # for (gt), under a lock of its own (gt is read under `lock`)
        self._gt_lock = threading.Lock()
        self._gt: tuple[int, np.ndarray] | None = None
        self._gt_raws: deque[bytes] = deque(maxlen=GT_KEPT)
        self.drops = drops
        self.alive: set[str] = set()
        self.ready: set[str] = set()
        self.vanished: list[str] = []
        self._reported = 0  # how many of `vanished` were logged

    def on_event(self, raw: bytes) -> None:
        try:
            body = messages.event_fields(decode(raw, TOPICS["events"].msgtype))
        except (CodecError, MessageRejected) as exc:
            self.drops.drop("events", str(exc))
            return
        with self.lock:
            self.events.append(body)
            if body["kind"] == "waypoint" and isinstance(body.get("index"), int):
                self.goal_index = max(self.goal_index, body["index"])
        if body["kind"] in END_KINDS:
            self.ended.set()

    def on_gt(self, raw: bytes) -> None:
        with self._gt_lock:
            self._gt_raws.append(raw)

    @property
    def gt(self) -> tuple[int, np.ndarray] | None:
        """(stamp ns, odometry state) of the newest ground truth kept that decodes (each one that
        does not is counted and dropped), else the one found at the previous read, or None."""
        with self._gt_lock:
            while self._gt_raws:
                raw = self._gt_raws.pop()
                try:
                    msg = decode(raw, TOPICS["ground_truth/odom"].msgtype)
                    self._gt = (messages.stamp_ns(msg), messages.odometry_state(msg))
                except (CodecError, MessageRejected) as exc:
                    self.drops.drop("ground_truth/odom", str(exc))
                    continue
                self._gt_raws.clear()  # older than the one just decoded
            return self._gt

    def on_ready(self, name: str, ready: bool) -> None:
        with self.lock:
            (self.ready.add if ready else self.ready.discard)(name)

    def on_alive(self, name: str, alive: bool) -> None:
        with self.lock:
            if alive:
                self.alive.add(name)
            elif name in self.alive:
                self.alive.discard(name)
                self.vanished.append(name)

    def end_kind(self) -> str | None:
        """The end event heard, if any (waits up to 20 ms for one)."""
        if not self.ended.wait(0.02):
            return None
        with self.lock:
            kinds = [e["kind"] for e in self.events]
        return next((kind for kind in END_KINDS if kind in kinds), None)

    def newly_vanished(self) -> list[str]:
        """The processes whose liveliness token went away since the last call."""
        with self.lock:
            vanished, self._reported = self.vanished[self._reported:], len(self.vanished)
        return vanished

    def ready_among(self, names: set[str]) -> set[str]:
        with self.lock:
            return names & self.ready


def watch(monitor: Monitor, restarts, stop: threading.Event, log, clock: Callable[[], float],
          progress=None) -> str:
    """Until an end event: crashed processes restarted (`restarts`, see restart.py), a progress line
    now and then (`progress(gt, now)`, or none), vanished tokens logged. Returns the run's outcome.

    clock: the wall clock [s] (monotonic) that restarts are timed and progress lines spaced by."""
    last_print = 0.0
    while not stop.is_set():
        kind = monitor.end_kind()
        if kind is not None:
            return kind
        for name in monitor.newly_vanished():
            log.warning("%s vanished (its liveliness token is gone)", name)
        now = clock()
        outcome = restarts.check_exits(now)
        if outcome is not None:
            return outcome
        restarts.respawn_due(now)
        restarts.rejoin(monitor.ready_among(restarts.awaiting_ready))
        now = clock()
        if progress is not None and now - last_print > PROGRESS_EVERY_S:
            gt = monitor.gt
            if gt is not None:
                last_print = now
                progress(gt, now)
    return "interrupted"


def progress_line(gt: tuple[int, np.ndarray], goal_xy: tuple[float, float], now: float, wall0: float) -> str:
    """The progress line, printed over the last: sim time, position, distance to the last goal,
    speed-up (now and wall0 [s] on the wall clock)."""
    ns, s = gt
    t = ns / 1e9
    gx, gy = goal_xy
    return (f"\r  t={t:6.1f} s  pos=({s[0]:5.2f}, {s[1]:5.2f})  to goal {np.hypot(gx - s[0], gy - s[1]):5.2f} m"
            f"  {t / (now - wall0):5.1f}x real time")


def died_at_start(procs, restarts, log, now: float, last_line: Callable[[str], str]) -> bool:
    """While the run starts: True (and logged) when it cannot start. A process that exited with an
    error ends it, named with its error (`last_line(name)`: the last line of its log); one killed
    by a signal is restarted like any other (`restarts`, see restart.py), the sim excepted.

    now: the wall clock [s] (monotonic) restarts are timed by."""
    errored = [n for n, p in procs.items() if n not in restarts.pending and p.poll() is not None
               and p.returncode >= 0]
    for name in errored:
        log.error("%s exited during start-up (code %s): %s", name, procs[name].returncode,
                  last_line(name) or "see its .log in the run folder")
    if errored:
        return True
    if restarts.check_exits(now) is not None:
        return True
    restarts.respawn_due(now)
    return False
