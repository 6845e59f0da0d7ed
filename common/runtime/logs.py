"""Logging: one format for every process, rate-limited drops, garbage-collector pauses."""

from __future__ import annotations

import logging
import sys
import time


class RateLimitedLog:
    """Per-message problems: count every one, print at most one line per key per `every_s`."""

    def __init__(self, log: logging.Logger, every_s: float = 2.0):
        self.log, self.every_s = log, every_s
        self.counts: dict[str, int] = {}
        self._last: dict[str, float] = {}

    def drop(self, key: str, reason: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.monotonic()
        if now - self._last.get(key, -1e9) >= self.every_s:
            self._last[key] = now
            self.log.warning("dropped %s (%d so far): %s", key, self.counts[key], reason)


def setup_logging(name: str) -> logging.Logger:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format=f"%(asctime)s {name:>10} %(levelname)s %(message)s", datefmt="%H:%M:%S")
    return logging.getLogger(name)


class GcPauses:
    """The garbage collector's pauses in this process (gc.callbacks): how many, the longest, and
    how many over 10 ms, so a late tick can be told from a collection."""

    def __init__(self):
        self.started: float | None = None
        self.count, self.over_10ms, self.max_s, self.total_s = 0, 0, 0.0, 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start":
            self.started = time.perf_counter()
        elif self.started is not None:
            d = time.perf_counter() - self.started
            self.count += 1
            self.over_10ms += int(d > 0.010)
            self.max_s, self.total_s = max(self.max_s, d), self.total_s + d

    def figures(self) -> dict:
        return {"collections": self.count, "over_10ms": self.over_10ms, "max_ms": 1e3 * self.max_s,
                "total_ms": 1e3 * self.total_s}


GC_PAUSES = GcPauses()
