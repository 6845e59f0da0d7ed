"""estimator: the study's three state-estimation modes, side by side on the same inputs.

Subscribes: clock, odom (wheel odometry), imu, cmd_vel (the command of the previous tick).
Publishes at every tick: estimate/ekf, estimate/odom_only, estimate/dead_reckoning
(nav_msgs/Odometry with covariance, stamped t_k).
The estimates are core.py's (dead reckoning, odometry only, the EKF of ekf.py). Gate rejections are
counted as drops; a sensor missing for `ekf.silent_after_s` is logged silent, and counted in
estimator.stats.json with the resets and the gyro bias.
"""

from __future__ import annotations

import json

from zenav.common.errors import MessageRejected
from zenav.common.protocol import messages
from zenav.common.protocol.clock import ns_to_tick, tick_to_ns
from zenav.common.protocol.topics import live_log_due
from zenav.common.runtime.atomic import replace_whole
from zenav.common.runtime.loop import run_process
from zenav.processes.estimator.core import EstimatorCore, checkpoint, odometry_covariances, resumed

CHECKPOINT_EVERY_TICKS = 60  # [ticks] how stale a restarted estimator's resume point can be


class Shell:
    def __init__(self, ctx):
        self.ctx = ctx
        self.core = EstimatorCore(ctx.scenario.ekf, ctx.scenario.start_pose)
        self.last_tick = {"odom": -1, "imu": -1}
        self.fresh = True
        self.handled = -1  # the last tick stepped
        self.checkpoint_tick = 0  # the last tick a checkpoint was written (or the start)

    def _input(self, inputs: dict, name: str, convert):
        """A message of this tick converted, or None (absent, repeated, unusable: counted, logged)."""
        msg = inputs.get(name)
        if msg is None:
            return None
        try:
            stamp = ns_to_tick(messages.stamp_ns(msg))
            value = convert(msg)
        except (MessageRejected, AttributeError) as exc:
            self.ctx.drops.drop(name, str(exc))
            return None
        if stamp <= self.last_tick.get(name, -1):  # realtime: nothing new since the last tick
            return None
        self.last_tick[name] = stamp
        return value

    def on_tick(self, tick: int, inputs: dict):
        ns = tick_to_ns(tick)
        odom = self._input(inputs, "odom", messages.odometry_state)
        gyro = self._input(inputs, "imu", messages.imu_gyro_z)
        cmd = self._input(inputs, "cmd_vel", messages.twist_vw)
        if self.fresh and tick > 0 and odom is not None:
            if self._rejoin(tick, odom):
                cmd = None  # the resumed dead reckoning is already moved up to this tick
        self.fresh = False
        if self.ctx.args.realtime and self.handled >= 0:
            # realtime hands over the newest clock: the ticks this process was late for are
            # predicted through without inputs, else the motion over them is lost
            for _ in range(tick - self.handled - 1):
                self.core.step(None, None, cmd)
        self.handled = tick
        states, report = self.core.step(odom, gyro, cmd)
        if odom is not None and tick - self.checkpoint_tick >= CHECKPOINT_EVERY_TICKS:
            self._save_checkpoint(tick, odom)
        self._report(tick, report)
        self.ctx.stats["ekf"] = self.core.stats()
        out = []
        for mode, (x, P) in states.items():
            pose_cov, twist_cov = odometry_covariances(P)
            out.append((f"estimate/{mode}", messages.odometry(ns, *x, pose_cov=pose_cov,
                                                              twist_cov=twist_cov)))
        if live_log_due(tick):
            self._log(states)
        return out

    def _checkpoint_path(self):
        out = self.ctx.args.out
        return None if out is None else out / "estimator.checkpoint.json"

    def _save_checkpoint(self, tick: int, odom) -> None:
        """Every CHECKPOINT_EVERY_TICKS: where a restarted instance resumes (written whole, then
        renamed, so a kill mid-write leaves the previous one)."""
        path = self._checkpoint_path()
        if path is None:
            return
        self.checkpoint_tick = tick
        body = {"recording_id": self.ctx.args.recording_id, "tick": tick, "state": checkpoint(self.core, odom)}
        try:
            replace_whole(path, lambda f: f.write(json.dumps(body).encode()))
        except OSError as exc:  # a full or read-only disk: the run goes on, a restart starts afresh
            self.ctx.drops.drop("checkpoint", f"not written: {exc}")

    def _rejoin(self, tick: int, odom) -> bool:
        """Restarted mid-run: the start pose is stale. Resume from this run's last checkpoint moved
        by the odometry since, so the estimates stay in their frame; without one, start afresh from
        the latest odometry (the map correction then no longer fits them)."""
        path = self._checkpoint_path()
        try:
            saved = json.loads(path.read_text()) if path is not None and path.exists() else None
            if saved is not None and saved["recording_id"] == self.ctx.args.recording_id:
                self.core = resumed(self.ctx.scenario.ekf, saved["state"], odom)
                self.ctx.log.warning("joined at tick %d: resumed every estimate from the checkpoint "
                                     "of tick %d, moved by the odometry since", tick, saved["tick"])
                return True
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
            self.ctx.log.warning("joined at tick %d: checkpoint unusable (%r)", tick, exc)
        self.core = EstimatorCore(self.ctx.scenario.ekf, tuple(odom[:3]))
        self.ctx.log.warning("joined at tick %d: re-initialised every estimate from the latest "
                             "odometry (%.2f, %.2f, %.2f)", tick, *odom[:3])
        return False

    def _report(self, tick: int, report) -> None:
        """Gate rejections as drops; silences, recoveries and resets logged."""
        log = self.ctx.log
        for sensor in report.rejected:
            self.ctx.drops.drop(f"gated_{sensor}", f"{sensor} innovation outside the "
                                f"{self.core.params.gate_probability} gate at tick {tick}")
        for sensor in report.went_silent:
            log.warning("%s silent for %.2f s at tick %d: EKF predicting without it", sensor,
                        self.core.params.silent_after_s, tick)
        for sensor in report.recovered:
            log.info("%s back at tick %d", sensor, tick)
        if report.reset:
            log.error("EKF reset at tick %d: %s", tick, report.reset)

    def _log(self, states: dict) -> None:
        for mode, (x, _) in states.items():
            self.ctx.rerun.trail(mode, x[0], x[1])
        self.ctx.rerun.scalars("metrics/ekf/gyro_bias", [self.core.bias_radps()])


def main(argv=None) -> int:
    return run_process("estimator", __doc__, Shell, argv)
