"""Two recordings compared message by message: what replay, `zenav diff` and the determinism checks share.

Payloads are compared first as bytes (exact); where bytes differ, both are decoded and their fields
walked, so a divergence names `pose.pose.position.x`, the recorded and the replayed value, and
floats may be compared with a tolerance. Topics are {tick: [payload bytes]}, as
zenav.common.recording.reader gives them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from zenav.common.protocol.codec import decode


def topic_hashes(ticks: dict[int, list[bytes]]) -> str:
    """One sha256 over a topic's (tick, payload) sequence: equal iff every payload at every tick is."""
    h = hashlib.sha256()
    for k in sorted(ticks):
        for raw in ticks[k]:
            h.update(k.to_bytes(8, "little", signed=True))
            h.update(len(raw).to_bytes(8, "little"))
            h.update(raw)
    return h.hexdigest()


@dataclass
class FieldDiff:
    path: str  # dotted field path, e.g. pose.pose.position.x or data[1234]
    a: object
    b: object


def _close(a: float, b: float, tol: float) -> bool:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return True
    return tol > 0 and abs(a - b) <= tol


def field_diff(a, b, tol: float = 0.0, path: str = "") -> FieldDiff | None:
    """The first field where two decoded messages differ (floats within `tol` count as equal)."""
    if dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b):
        for f in dataclasses.fields(a):
            if f.name.startswith("__"):
                continue
            d = field_diff(getattr(a, f.name), getattr(b, f.name, None), tol, f"{path}.{f.name}".lstrip("."))
            if d:
                return d
        return None
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape:
            return FieldDiff(f"{path}.shape", a.shape, b.shape)
        if a.dtype.kind == "f":
            same = (a == b) | (np.isnan(a) & np.isnan(b))
            if tol > 0:
                same |= np.abs(a.astype(float) - b.astype(float)) <= tol
        else:
            same = a == b
        bad = np.flatnonzero(~np.asarray(same).ravel())
        if len(bad):
            i = int(bad[0])
            return FieldDiff(f"{path}[{i}] ({len(bad)} of {a.size} differ)", a.ravel()[i].item(),
                             b.ravel()[i].item())
        return None
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return FieldDiff(f"{path}.len", len(a), len(b))
        for i, (x, y) in enumerate(zip(a, b)):
            d = field_diff(x, y, tol, f"{path}[{i}]")
            if d:
                return d
        return None
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            d = field_diff(a.get(key), b.get(key), tol, f"{path}.{key}")
            if d:
                return d
        return None
    if isinstance(a, str) and isinstance(b, str) and a != b:
        try:  # events: JSON in a String; walk it so the diff names the key
            ja, jb = json.loads(a), json.loads(b)
        except json.JSONDecodeError:
            return FieldDiff(path, a, b)
        return field_diff(ja, jb, tol, path) or FieldDiff(path, a, b)
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        return None if _close(float(a), float(b), tol) else FieldDiff(path, a, b)
    return None if a == b else FieldDiff(path, a, b)


@dataclass
class Divergence:
    topic: str
    tick: int
    what: str  # "payload", "missing in {b}", "extra in {b} (not in {a})"
    field: FieldDiff | None = None

    def line(self, a_name: str = "recorded", b_name: str = "replayed") -> str:
        head = f"{self.topic} at tick {self.tick} (t={self.tick / 60:.3f} s)"
        if self.field is not None:
            return (f"{head}: field {self.field.path}: {a_name} {self.field.a!r} vs "
                    f"{b_name} {self.field.b!r}")
        return f"{head}: {self.what.format(a=a_name, b=b_name)}"


@dataclass
class TopicReport:
    topic: str
    compared: int = 0  # messages present in both
    identical: int = 0  # byte for byte
    within_tolerance: int = 0  # bytes differ, fields within the tolerance
    missing: int = 0  # in A, not in B
    extra: int = 0  # in B, not in A
    first: Divergence | None = None

    @property
    def ok(self) -> bool:
        return self.first is None


def compare_topic(name: str, msgtype: str, a: dict[int, list[bytes]], b: dict[int, list[bytes]],
                  tol: float = 0.0, last_tick: int | None = None) -> TopicReport:
    """Tick by tick, A (recorded) against B (replayed) up to `last_tick` (all when None)."""
    rep = TopicReport(name)
    ticks = sorted(set(a) | set(b))
    if last_tick is not None:
        ticks = [k for k in ticks if k <= last_tick]
    for k in ticks:
        ra, rb = a.get(k, []), b.get(k, [])
        for i in range(max(len(ra), len(rb))):
            if i >= len(rb):
                rep.missing += 1
                rep.first = rep.first or Divergence(name, k, "missing in {b}")
                continue
            if i >= len(ra):
                rep.extra += 1
                rep.first = rep.first or Divergence(name, k, "extra in {b} (not in {a})")
                continue
            rep.compared += 1
            if ra[i] == rb[i]:
                rep.identical += 1
                continue
            d = field_diff(decode(ra[i], msgtype), decode(rb[i], msgtype), tol)
            if d is None and tol > 0:
                rep.within_tolerance += 1
                continue
            rep.first = rep.first or Divergence(name, k, "payload", d or FieldDiff("(bytes)", len(ra[i]),
                                                                                   len(rb[i])))
    return rep


def first_divergence(reports: list[TopicReport]) -> Divergence | None:
    """The earliest divergence over all topics (by tick, then by topic name)."""
    firsts = [r.first for r in reports if r.first is not None]
    return min(firsts, key=lambda d: (d.tick, d.topic)) if firsts else None
