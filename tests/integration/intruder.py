"""A peer that holds a valid certificate of the wrong process and forges `cmd_vel`: on each clock
tick k it publishes cmd_vel stamped k, k+1 and k+2 (reverse and spin), ahead of the controller's.
Without access control the sim would keep the first of each and drive by it.

`python intruder.py CONNECT LISTEN CERT KEY CA`: prints `linked` once on the bus, and on SIGINT {"clocks": N, "sent": M}."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from zenav.common.protocol import messages
from zenav.common.protocol.clock import ns_to_tick, tick_to_ns
from zenav.common.protocol.codec import decode, encode
from zenav.common.protocol.topics import TOPICS
from zenav.common.runtime.bus import Bus
from zenav.common.runtime.security import Link, Tls
from zenav.common.runtime.signals import stop_on_signals

FORGED_V_MPS, FORGED_W_RADPS = -0.4, 2.5


def main(connect: str, listen: str, cert: str, key: str, ca: str) -> None:
    stop = stop_on_signals()
    bus = Bus.open([connect], [listen], connect_timeout_s=30.0, link=Link(Tls(Path(cert), Path(key), Path(ca))))
    print("linked", flush=True)
    pub = bus.publisher("cmd_vel")
    counts = {"clocks": 0, "sent": 0}

    def on_clock(raw: bytes) -> None:
        k = ns_to_tick(messages.stamp_ns(decode(raw, TOPICS["clock"].msgtype)))
        counts["clocks"] += 1
        for tick in (k, k + 1, k + 2):
            pub.put(encode(messages.twist_stamped(tick_to_ns(tick), FORGED_V_MPS, FORGED_W_RADPS),
                           TOPICS["cmd_vel"].msgtype))
            counts["sent"] += 1

    bus.subscribe("clock", on_clock)
    stop.wait()
    bus.close()
    print(json.dumps(counts), flush=True)


if __name__ == "__main__":
    main(*sys.argv[1:6])
