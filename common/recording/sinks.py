"""Where a process writes what it did: its own MCAP (every published payload, byte for byte) and
its own Rerun .rrd (one recording id per run, sim time as the timeline), carrying the run's layout
(.blueprint), and with --viewer the same Rerun data live to a viewer (.live). Reading a run back is
zenav.common.recording.reader's; mending an unfinished recording, .recovery's.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import rerun as rr
from mcap.writer import CompressionType, Writer
from rerun import bindings

from zenav.common.protocol.clock import tick_to_s
from zenav.common.protocol.codec import schema_text
from zenav.common.protocol.topics import CLOCK_HZ
from zenav.common.recording.blueprint import COLORS, trail_entity

APP_ID = "zenav"
FLUSH_EVERY_S = 0.5  # [s] wall: bounds what a SIGKILL can lose
CUT_BACK_CHUNKS = 4  # chunks a failed MCAP may give up, newest first, to fit its footer on a full disk
FILE_FLUSH_S = 3.0  # [s] wall: longest wait on rerun's file writer (it may hang once a write failed)
LIVE_FLUSH_S = 2.0  # [s] wall: what a closing process gives a live viewer to take the rest
TRAIL_Z_M = 0.015  # [m] trails above the map and costmap layers, below the plan


class McapSink:
    """ROS 2 profile MCAP: ros2msg schemas, cdr channels, log_time = publish_time = sim time.

    A write that fails (the disk is full) stops the recording, not the process: the file is cut
    back to its last whole chunk and closed with a footer that has no summary, so MCAP readers
    read it linearly; `stopped` then says where it stopped and why.
    """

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
        self._file.flush()
        # [bytes] where the last few chunks known to be on disk end, the newest last: a failed write
        # cuts back to the newest, or further when the footer does not fit there
        self._wholes = [self._file.tell()]
        self.stopped: tuple[int, str] | None = None  # (log time [ns], reason) of a failed write

    def write(self, channel: str, msgtype: str, raw: bytes, log_ns: int) -> None:
        if self.stopped is not None:
            return
        try:
            self._write(channel, msgtype, raw, log_ns)
        except OSError as exc:
            self._stop(log_ns, exc)

    def _write(self, channel: str, msgtype: str, raw: bytes, log_ns: int) -> None:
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
            self._file.flush()
            self._wholes = [*self._wholes[-(CUT_BACK_CHUNKS - 1):], self._file.tell()]
            self._last_flush = now

    def close(self) -> None:
        if self._file.closed:
            return
        try:
            self._writer.finish()
            self._file.close()
        except OSError as exc:
            self._stop(self._last_ns(), exc)

    def _last_ns(self) -> int:
        return -1 if self.stopped is None else self.stopped[0]

    def _stop(self, log_ns: int, exc: OSError) -> None:
        """After a failed write: cut the file back to its last whole chunk and close it with a
        summary-less footer; when even that does not fit (other processes filled the disk to the
        last byte), one chunk further back, which frees the room."""
        self.stopped = (log_ns, exc.strerror or str(exc))
        try:
            self._file.close()
        except OSError:
            pass  # the buffered tail could not be written either: cut off below
        _close_cut(self.path, self._wholes)


def _close_cut(path: Path, sizes: list[int]) -> None:
    """Truncate an MCAP to the last of `sizes` (offsets after whole records) and end it with DataEnd,
    a Footer without a summary and the magic; when the disk has no room for those 30 bytes, the
    next size back is tried (a chunk given up for a file that reads). Left cut at the first size
    when none fits."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import DataEnd, Footer
    from mcap.writer import MCAP0_MAGIC

    builder = RecordBuilder()
    DataEnd(data_section_crc=0).write(builder)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    end = builder.end() + MCAP0_MAGIC
    for size in reversed(sizes):
        try:
            with open(path, "r+b") as f:
                f.truncate(size)
                f.seek(size)
                f.write(end)
                f.flush()
                os.fsync(f.fileno())  # the room is there now, not at a later write-back
            return
        except OSError:
            continue
    try:
        with open(path, "r+b") as f:
            f.truncate(sizes[0])
    except OSError:
        pass


FAILED: list = []  # streams whose file writer failed: held, so nothing waits on them again


class RerunSink:
    """A Rerun recording stream saved to `path`; all processes of a run share `recording_id`. With
    `viewer` (a gRPC URL) a second stream of the same recording sends the same data live, so the file
    is written exactly as without it and a viewer that goes away costs the file nothing."""

    def __init__(self, path: Path, recording_id: str, blueprint=None, viewer: str | None = None):
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
        with _layout(blueprint) as storage:
            bindings.save(path=str(path), default_blueprint=storage, recording=self.rec.to_native())
        self._streams = [self.rec]
        self.live = None
        if viewer:
            self.live = rr.RecordingStream(APP_ID, recording_id=recording_id)
            with _layout(blueprint) as storage:
                bindings.connect_grpc(url=viewer, default_blueprint=storage,
                                      recording=self.live.to_native())
            self._streams.append(self.live)
        self._last_flush = time.monotonic()
        self.stopped: str | None = None  # why rerun's file writer gave up (the disk is full)
        self._trail_ends: dict[str, list[float]] = {}

    def set_tick(self, tick: int) -> None:
        for s in self._streams:
            s.set_time("tick", sequence=tick)
            s.set_time("sim_time", duration=tick_to_s(tick))

    def log(self, entity: str, archetype, static: bool = False) -> None:
        for s in self._streams:
            s.log(entity, archetype, static=static)
        now = time.monotonic()
        if now - self._last_flush > FLUSH_EVERY_S and self.stopped is None and self.rec is not None:
            self._last_flush = now
            self._flush_file()

    def _flush_file(self) -> None:
        """Wait for the file writer to take what was logged. When it has failed (the disk is full)
        the recording stops, not the process: rerun may then never answer a flush or disconnect of
        that stream (nor the clean-up of it, seen on a full tmpfs), so the wait is bounded and the
        stream is held, never waited on again."""
        try:
            self.rec.flush(timeout_sec=FILE_FLUSH_S)  # the file only: the live stream drains alone
        except RuntimeError as exc:  # its writer thread stopped, or does not answer
            self.stopped = str(exc)
            FAILED.append(self.rec)
            self._streams = [s for s in self._streams if s is not self.rec]

    def text(self, entity: str, line: str, level: str = "INFO") -> None:
        self.log(entity, rr.TextLog(line, level=level))

    def scalars(self, entity: str, values) -> None:
        self.log(entity, rr.Scalars(np.atleast_1d(np.asarray(values, dtype=np.float64))))

    def series(self, entity: str, ticks: np.ndarray, values: np.ndarray) -> None:
        """A whole time series at once (columnar), on the tick and sim_time timelines."""
        if len(ticks) == 0:
            return
        ticks = np.asarray(ticks, dtype=np.int64)
        for s in self._streams:
            s.send_columns(entity, indexes=[rr.TimeColumn("tick", sequence=ticks),
                                            rr.TimeColumn("sim_time", duration=ticks / CLOCK_HZ)],
                           columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))

    def points(self, entity: str, xyz, radii=0.03, colors=None, labels=None) -> None:
        self.log(entity, rr.Points3D(xyz, radii=radii, colors=colors, labels=labels))

    def path(self, entity: str, xyz, color=(255, 200, 0), radius=0.03) -> None:
        self.log(entity, rr.LineStrips3D([xyz], colors=[color], radii=radius))

    def trail(self, source: str, x: float, y: float, radius: float = 0.02) -> None:
        """One more segment of a pose source's trail (ground_truth, an estimate, drive) in the
        top-down view, which shows every segment up to the time cursor."""
        end = [float(x), float(y), TRAIL_Z_M]
        last = self._trail_ends.get(source)
        self._trail_ends[source] = end
        if last is not None:
            self.log(trail_entity(source), rr.LineStrips3D([[last, end]], colors=[COLORS[source]],
                                                           radii=radius))

    def floor_image(self, entity: str, pixels: np.ndarray, origin_xy, resolution_m: float,
                    z: float = 0.0) -> None:
        """A north-up grey picture of the floor (row 0 the north edge, e.g. a map) laid on the
        ground plane, its south-west corner at origin_xy, one pixel resolution_m wide."""
        h, w = pixels.shape
        x0, y0 = origin_xy
        x1, y1 = x0 + w * resolution_m, y0 + h * resolution_m
        self.log(entity, rr.Mesh3D(
            vertex_positions=[[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]],
            triangle_indices=[[0, 1, 2], [0, 2, 3]], vertex_texcoords=[[0, 1], [1, 1], [1, 0], [0, 0]],
            albedo_texture=np.repeat(pixels[:, :, None], 3, axis=2)))

    def series_names(self, entity: str, names: list[str]) -> None:
        self.log(entity, rr.SeriesLines(names=names), static=True)

    def pose(self, entity: str, x: float, y: float, yaw: float) -> None:
        self.log(entity, rr.Transform3D(translation=[x, y, 0.0],
                                        quaternion=[0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]))

    def boxes(self, entity: str, centers, half_sizes, yaws=None, colors=None, labels=None,
              static: bool = False) -> None:
        quats = None if yaws is None else [[0.0, 0.0, np.sin(a / 2), np.cos(a / 2)] for a in yaws]
        self.log(entity, rr.Boxes3D(centers=centers, half_sizes=half_sizes, quaternions=quats,
                                    colors=colors, labels=labels, show_labels=False,
                                    fill_mode="Solid"), static=static)

    def arrow(self, entity: str, origin, vector, color, static: bool = False) -> None:
        self.log(entity, rr.Arrows3D(origins=[origin], vectors=[vector], colors=[color]), static=static)

    def world_frame(self, entity: str = "world") -> None:
        self.log(entity, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def close(self) -> None:
        """Finish the file (its footer) and the live stream, then let rerun free both: it keeps
        every stream made from Python, disconnected, with its threads and what it was sent, until
        told to drop those nobody holds, and a process that runs many recordings (the supervisor
        called in-process, tests) would otherwise grow by each one."""
        if self.rec is None:
            return
        if self.stopped is None:
            self._flush_file()
        if self.stopped is None:
            try:
                self.rec.disconnect()  # writes the .rrd footer
            except RuntimeError as exc:  # the disk is full: the file ends where its writer stopped
                self.stopped = str(exc)
        if self.live is not None:
            try:
                self.live.flush(timeout_sec=LIVE_FLUSH_S)
            except RuntimeError:
                pass  # the viewer went away: the file has everything
            self.live.disconnect()
        self.rec = self.live = None
        self._streams = []  # what is logged after close goes nowhere
        if not FAILED:  # rerun's clean-up flushes every stream, a failed one too
            bindings.flush_and_cleanup_orphaned_recordings()


@contextmanager
def _layout(blueprint):
    """The layout as the in-memory blueprint a sink is opened with (what `save` and `connect_grpc`
    build from `default_blueprint`), its stream disconnected once the sink has taken it. Left to
    rerun, that stream's memory sink holds the stream itself, so it is never freed: two threads
    and the layout per recording for the life of the process."""
    if blueprint is None:
        yield None
        return
    stream = rr.RecordingStream._from_native(bindings.new_blueprint(
        application_id=APP_ID, make_default=False, make_thread_default=False, default_enabled=True))
    try:
        stream.set_time("blueprint", sequence=0)
        blueprint.to_blueprint()._log_to_stream(stream)
        yield stream.memory_recording().storage
    finally:
        stream.disconnect()


class HeldRerun:
    """A process's Rerun logging, held back while a tick is handled: what the shell logs during its
    on_tick is done, in order, once the tick's messages are out (release), so the processes
    downstream, and the sim behind them, never wait on Rerun. Outside hold()..release() every call
    goes straight through."""

    def __init__(self, sink):
        self.sink = sink
        self._held: list | None = None

    def hold(self) -> None:
        self._held = []

    def release(self) -> None:
        held, self._held = self._held, None
        for name, args, kwargs in held or ():
            getattr(self.sink, name)(*args, **kwargs)

    def __getattr__(self, name: str):
        attr = getattr(self.sink, name)
        if not callable(attr) or name == "close":
            return attr

        def call(*args, **kwargs):
            if self._held is None:
                return attr(*args, **kwargs)
            self._held.append((name, args, kwargs))
            return None

        return call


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
