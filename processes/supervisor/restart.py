"""Restart policy: a crashed process downstream of the sim is restarted and rejoins the run.

The sim owns the physics, so the run cannot outlive it; any other process gets MAX_RESTARTS tries,
the first RESTART_BACKOFF_S after its crash and each later one twice as long after the one before.
A restarted process rejoins at the current tick; once it is ready again, the current goal is sent
on goal_pose, so a restarted planner or controller resumes there and not at the first goal.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from zenav.processes.supervisor.run import goal_payload

RESTARTABLE = ("estimator", "mapper", "planner", "controller")
MAX_RESTARTS = 3
RESTART_BACKOFF_S = 0.5  # [s] before the first restart, doubling after each


class Restarts:
    """The local processes' exits, their restarts (bounded, with back-off) and their rejoining.

    procs: name -> Popen of the local processes, updated in place with each restart.
    respawn(name, instance): starts a process again, its instance the number of the restart.
    rejoined(): called once restarted processes are ready again (re-sends the goal).
    """

    def __init__(self, procs: dict, respawn: Callable, rejoined: Callable[[], None], log):
        self.procs, self.respawn, self.rejoined, self.log = procs, respawn, rejoined, log
        self.count: Counter[str] = Counter()  # restarts so far, per process
        self.pending: dict[str, float] = {}  # process -> wall time of its restart
        self.awaiting_ready: set[str] = set()

    def check_exits(self, now: float) -> str | None:
        """Schedule a restart for each process that exited; the run's outcome when one cannot be."""
        for name, p in self.procs.items():
            if name in self.pending or p.poll() is None:
                continue
            if name not in RESTARTABLE:
                self.log.error("%s exited (code %s): the run cannot go on without it", name, p.returncode)
                return f"{name} crashed"
            if self.count[name] >= MAX_RESTARTS:
                self.log.error("%s crashed %d times (last code %s): giving up", name, self.count[name] + 1,
                               p.returncode)
                return f"{name} crashed repeatedly"
            delay = RESTART_BACKOFF_S * 2 ** self.count[name]
            self.count[name] += 1
            self.pending[name] = now + delay
            self.log.warning("%s exited (code %s); restart %d/%d in %.1f s", name, p.returncode,
                             self.count[name], MAX_RESTARTS, delay)
        return None

    def respawn_due(self, now: float) -> None:
        for name, at in list(self.pending.items()):
            if now >= at:
                self.procs[name] = self.respawn(name, self.count[name])
                self.awaiting_ready.add(name)
                del self.pending[name]

    def rejoin(self, back: set[str]) -> None:
        """back: the restarted processes that are ready again."""
        if back:
            self.awaiting_ready -= back
            self.rejoined()
            self.log.info("%s rejoined; goal re-sent", ", ".join(sorted(back)))


def goal_resender(monitor, goal_pub, scenario, log) -> Callable[[], None]:
    """What a rejoin calls: the goal the robot is driving to (from the controller's waypoint
    events) on goal_pose again."""

    def resend_goal() -> None:
        with monitor.lock:
            index = monitor.goal_index
        goal_pub.put(goal_payload(scenario, index))
        if index:
            log.info("goal_pose re-sent: goal %d of %d", index + 1, len(scenario.goal_poses))

    return resend_goal
