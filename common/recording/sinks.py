"""Where a process writes what it did: its own MCAP (every published payload, byte for byte) and
its own Rerun .rrd (one recording id per run, sim time as the timeline). Reading a run back is
zenav.common.recording.reader's; mending an unfinished recording, .recovery's.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import rerun as rr
from mcap.writer import CompressionType, Writer

from zenav.common.protocol.clock import tick_to_s
from zenav.common.protocol.codec import schema_text
from zenav.common.protocol.topics import CLOCK_HZ

APP_ID = "zenav"
FLUSH_EVERY_S = 0.5  # [s] wall: bounds what a SIGKILL can lose


class McapSink:
    """ROS 2 profile MCAP: ros2msg schemas, cdr channels, log_time = publish_time = sim time."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._file = open(self.path, "wb")
        # Small chunks, flushed often: a killed process leaves a file whose chunks all decode.
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="zenav")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self.count = 0

    def write(self, channel: str, msgtype: str, raw: bytes, log_ns: int) -> None:
        cid = self._channels.get(channel)
        if cid is None:
            sid = self._schemas.get(msgtype)
            if sid is None:
                sid = self._writer.register_schema(msgtype, "ros2msg", schema_text(msgtype).encode())
                self._schemas[msgtype] = sid
            cid = self._writer.register_channel(channel, "cdr", sid)
            self._channels[channel] = cid
        self._writer.add_message(cid, log_time=log_ns, data=raw, publish_time=log_ns,
                                 sequence=self.count)
        self.count += 1
        now = time.monotonic()
        if now - self._last_flush > FLUSH_EVERY_S:
            self._writer.flush()  # closes the chunk in progress: what a SIGKILL loses is bounded
            self._last_flush = now

    def close(self) -> None:
        if self._file.closed:
            return
        self._writer.finish()
        self._file.close()


class RerunSink:
    """A Rerun recording stream saved to `path`; all processes of a run share `recording_id`."""

    def __init__(self, path: Path, recording_id: str, blueprint=None):
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
        self.rec.save(str(path), default_blueprint=blueprint)
        self._last_flush = time.monotonic()

    def set_tick(self, tick: int) -> None:
        self.rec.set_time("tick", sequence=tick)
        self.rec.set_time("sim_time", duration=tick_to_s(tick))

    def log(self, entity: str, archetype, static: bool = False) -> None:
        self.rec.log(entity, archetype, static=static)
        now = time.monotonic()
        if now - self._last_flush > FLUSH_EVERY_S:
            self.rec.flush()
            self._last_flush = now

    def text(self, entity: str, line: str, level: str = "INFO") -> None:
        self.log(entity, rr.TextLog(line, level=level))

    def scalars(self, entity: str, values) -> None:
        self.log(entity, rr.Scalars(np.atleast_1d(np.asarray(values, dtype=np.float64))))

    def series(self, entity: str, ticks: np.ndarray, values: np.ndarray) -> None:
        """A whole time series at once (columnar), on the tick and sim_time timelines."""
        if len(ticks) == 0:
            return
        ticks = np.asarray(ticks, dtype=np.int64)
        self.rec.send_columns(entity, indexes=[rr.TimeColumn("tick", sequence=ticks),
                                               rr.TimeColumn("sim_time", duration=ticks / CLOCK_HZ)],
                              columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))

    def points(self, entity: str, xyz, radii=0.03, colors=None, labels=None) -> None:
        self.log(entity, rr.Points3D(xyz, radii=radii, colors=colors, labels=labels))

    def points2d(self, entity: str, xy, radii=1.0, colors=None) -> None:
        """2D points, e.g. a scan in a map image's pixel coordinates, drawn over that image."""
        self.log(entity, rr.Points2D(xy, radii=radii, colors=colors))

    def path(self, entity: str, xyz, color=(255, 200, 0), radius=0.03) -> None:
        self.log(entity, rr.LineStrips3D([xyz], colors=[color], radii=radius))

    def pose(self, entity: str, x: float, y: float, yaw: float) -> None:
        self.log(entity, rr.Transform3D(translation=[x, y, 0.0],
                                        quaternion=[0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]))

    def image(self, entity: str, pixels: np.ndarray) -> None:
        self.log(entity, rr.Image(pixels))

    def boxes(self, entity: str, centers, half_sizes, yaws=None, colors=None, labels=None,
              static: bool = False) -> None:
        quats = None if yaws is None else [[0.0, 0.0, np.sin(a / 2), np.cos(a / 2)] for a in yaws]
        self.log(entity, rr.Boxes3D(centers=centers, half_sizes=half_sizes, quaternions=quats,
                                    colors=colors, labels=labels, show_labels=False,
                                    fill_mode="Solid"), static=static)

    def world_frame(self, entity: str = "world") -> None:
        self.log(entity, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()  # writes the .rrd footer


class NullRerun:
    """Do-nothing stand-in when recording is off, so nodes log unconditionally."""

    def __getattr__(self, name: str):
        if not hasattr(RerunSink, name):
            raise AttributeError(name)
        return _noop


def _noop(*args, **kwargs) -> None:
    return None


class NullMcap:
    count = 0

    def write(self, channel: str, msgtype: str, raw: bytes, log_ns: int) -> None: ...
    def close(self) -> None: ...


def blueprint():
    """The viewer layout of a run: 3D world, map and costmap, error plots, logs."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="world"),
            rrb.Vertical(
                rrb.Horizontal(rrb.Spatial2DView(origin="/map/occupancy", name="map"),
                               rrb.Spatial2DView(origin="/map/costmap", name="costmap")),
                rrb.TimeSeriesView(origin="/metrics", name="errors"),
                rrb.TextLogView(origin="/logs", name="logs"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
