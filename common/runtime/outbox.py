"""The outbox: publishes encoded messages and records the very same bytes into the MCAP."""

from __future__ import annotations

from zenav.common.protocol.codec import encode
from zenav.common.protocol.topics import TOPICS
from zenav.common.runtime.bus import Bus


class Outbox:
    """Publishes encoded messages and records the very same bytes into the process's MCAP."""

    def __init__(self, bus: Bus, topic_names: list[str], mcap):
        self.bus, self.mcap = bus, mcap
        self._pubs = {n: bus.publisher(n) for n in topic_names}
        self._last: list[tuple[object, bytes]] = []
        self._unrecorded: list[tuple[str, str, bytes, int]] = []
        self.published = 0

    def publish(self, topic_name: str, msg, ns: int, defer: bool = False) -> bytes:
        """Encode, put, and record the bytes; `defer`: record them at the next record() instead,
        so that a tick's messages are all out before its MCAP writes (which nobody waits for)."""
        msgtype = TOPICS[topic_name].msgtype
        raw = encode(msg, msgtype)
        pub = self._pubs[topic_name]
        pub.put(raw)
        self._last.append((pub, raw))
        self._unrecorded.append(("/" + self.bus.key(topic_name), msgtype, raw, ns))
        self.published += 1
        if not defer:
            self.record()
        return raw

    def record(self) -> None:
        """Write what was published since the last record() into the MCAP, in publishing order."""
        for channel, msgtype, raw, ns in self._unrecorded:
            self.mcap.write(channel, msgtype, raw, ns)
        self._unrecorded.clear()

    def new_tick(self) -> None:
        self._last = []

    def resend(self) -> int:
        for pub, raw in self._last:
            pub.put(raw)
        return len(self._last)
