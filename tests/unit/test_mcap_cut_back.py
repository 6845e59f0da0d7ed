"""A recording whose write failed on a full disk is cut back to its last whole chunk and given a
footer; when not even the footer fits there (the disk full to its last byte: other processes
took it), it gives up a chunk more and still ends as a readable MCAP."""

from __future__ import annotations

import builtins
import errno

import mcap.reader
import numpy as np

import zenav.common.recording.sinks as sinks


def recorded(tmp_path, monkeypatch, n: int = 5):
    monkeypatch.setattr(sinks, "FLUSH_EVERY_S", 0.0)  # a chunk on disk after every message
    sink = sinks.McapSink(tmp_path / "x.mcap")
    rng = np.random.default_rng(0)
    for k in range(n):
        sink.write("/carter/x", "std_msgs/msg/String", rng.bytes(2000), k * 1000)
    sink._file.flush()
    return sink


def log_times(path) -> list[int]:
    with open(path, "rb") as f:
        assert f.read()[-8:] == b"\x89MCAP0\r\n"
    with open(path, "rb") as f:
        return [m.log_time for _, _, m in mcap.reader.make_reader(f).iter_messages(log_time_order=False)]


def test_the_footer_goes_after_the_last_whole_chunk_when_it_fits(tmp_path, monkeypatch):
    sink = recorded(tmp_path, monkeypatch)
    sink._stop(4000, OSError(errno.ENOSPC, "No space left on device"))
    assert log_times(tmp_path / "x.mcap") == [0, 1000, 2000, 3000, 4000]


def test_a_chunk_is_given_up_when_the_footer_does_not_fit_after_the_last(tmp_path, monkeypatch):
    sink = recorded(tmp_path, monkeypatch)
    last = sink._wholes[-1]
    real_open = builtins.open

    class FullAt:
        """The file as a full disk gives it: writing at the last chunk's end fails."""

        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, data):
            if self.f.tell() >= last:
                raise OSError(errno.ENOSPC, "No space left on device")
            return self.f.write(data)

        def __getattr__(self, name):
            return getattr(self.f, name)

    monkeypatch.setattr(builtins, "open", lambda p, mode="r", *a, **k: FullAt(real_open(p, mode, *a, **k))
                        if str(p).endswith("x.mcap") and mode == "r+b" else real_open(p, mode, *a, **k))
    sink._stop(4000, OSError(errno.ENOSPC, "No space left on device"))
    monkeypatch.setattr(builtins, "open", real_open)
    assert log_times(tmp_path / "x.mcap") == [0, 1000, 2000, 3000]  # the last chunk given up
