"""Sim time: tick k is t_k = k/60 s, carried in stamps as integer nanoseconds so k round-trips exactly."""

from __future__ import annotations

from zenav.common.protocol.topics import CLOCK_HZ

NS_PER_S = 1_000_000_000
DT_S = 1.0 / CLOCK_HZ  # [s] one tick


def tick_to_ns(tick: int) -> int:
    return tick * NS_PER_S // CLOCK_HZ


def tick_to_s(tick: int) -> float:
    return tick / CLOCK_HZ


def ns_to_tick(ns: int) -> int:
    """Inverse of tick_to_ns (floor division loses < 1 ns, so rounding recovers k)."""
    return round(ns * CLOCK_HZ / NS_PER_S)


def stamp_to_ns(sec: int, nanosec: int) -> int:
    return int(sec) * NS_PER_S + int(nanosec)


def ns_to_stamp(ns: int) -> tuple[int, int]:
    return ns // NS_PER_S, ns % NS_PER_S
