"""A recording left unfinished by a killed process, made whole: MCAP rewritten from the records that
reached the disk, .rrd given its footer by the `rerun` CLI. The supervisor runs these before it reads
a run back.
"""

from __future__ import annotations

from pathlib import Path

from mcap.writer import CompressionType, Writer


def mcap_is_complete(path: Path) -> bool:
    """True when the file ends with MCAP's footer and magic (it was finished cleanly)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            make_reader(f).get_summary()
        return True
    except Exception:  # mcap raises several types for a truncated file  # noqa: BLE001
        return False


def recover_mcap(path: Path) -> int:
    """Rewrite an unfinished MCAP (its writer was killed) from every record that made it to disk;
    returns the number of messages kept. The original is kept beside it as `<name>.partial`.
    OSError when the rewrite does not fit on the disk: the original is then left as it was."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except Exception:  # the truncated tail: everything before it is kept  # noqa: BLE001
            pass
    partial = path.with_suffix(".partial")
    path.rename(partial)
    try:
        kept = _rewrite(path, schemas, channels, messages)
    except OSError:
        path.unlink(missing_ok=True)
        partial.rename(path)
        raise
    return kept


def _rewrite(path: Path, schemas: dict, channels: dict, messages: list) -> int:
    """A new MCAP at `path` of the records read back; the number of messages written."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="zenav (recovered)")
        sid_map, cid_map = {}, {}
        for s in schemas.values():
            sid_map[s.id] = w.register_schema(s.name, s.encoding, s.data)
        for c in channels.values():
            if c.schema_id in sid_map:
                cid_map[c.id] = w.register_channel(c.topic, c.message_encoding, sid_map[c.schema_id],
                                                   c.metadata)
        kept = 0
        for m in messages:
            if m.channel_id in cid_map:
                w.add_message(cid_map[m.channel_id], log_time=m.log_time, data=m.data,
                              publish_time=m.publish_time, sequence=m.sequence)
                kept += 1
        w.finish()
    return kept


def recover_rrd(path: Path) -> bool:
    """Give a footer-less .rrd (its writer was killed) a footer, with the `rerun` CLI's merge; the
    original is kept as `<name>.partial.rrd`. False when the CLI could not do it."""
    import shutil
    import subprocess
    import sys

    path = Path(path)
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if exe is None:
        return False
    partial = path.with_suffix(".partial.rrd")
    path.rename(partial)
    done = subprocess.run([exe, "rrd", "merge", str(partial), "-o", str(path)], capture_output=True)
    if done.returncode != 0:
        partial.rename(path)
        return False
    return True


def rrd_is_complete(path: Path) -> bool:
    import shutil
    import subprocess
    import sys

    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if exe is None:
        return True
    return subprocess.run([exe, "rrd", "verify", str(path)], capture_output=True).returncode == 0
