"""A run folder read back: every process's MCAP by topic and tick, compared message by message.

What replay, `zenav diff` and the determinism checks share: load a run folder's `<process>.mcap`
files into {topic: {tick: [payload bytes]}}, hash them, and find where two recordings diverge,
first as bytes (exact), then, where bytes differ, by decoding both and walking the message fields
(so a divergence names `pose.pose.position.x`, the recorded and the replayed value, and floats may
be compared with a tolerance).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zenav.common.protocol.clock import ns_to_tick
from zenav.common.protocol.codec import decode
from zenav.common.errors import ConfigError
from zenav.common.recording.sinks import read_mcap

RUN_PROCESSES = ("sim", "estimator", "mapper", "planner", "controller", "supervisor")


@dataclass
class Recording:
    """A run folder's messages: (process, topic) -> {tick: [raw payloads in publish order]}."""

    path: Path
    namespace: str
    msgtypes: dict[str, str] = field(default_factory=dict)  # topic -> ROS 2 type
    by_process: dict[str, dict[str, dict[int, list[bytes]]]] = field(default_factory=dict)

    def topics(self, processes=None) -> dict[str, dict[int, list[bytes]]]:
        """{topic: {tick: [raw]}} over the given processes (all when None)."""
        out: dict[str, dict[int, list[bytes]]] = {}
        for proc, topics in self.by_process.items():
            if processes is not None and proc not in processes:
                continue
            for name, ticks in topics.items():
                merged = out.setdefault(name, {})
                for k, raws in ticks.items():
                    merged.setdefault(k, []).extend(raws)
        return out

    def last_tick(self, topic_name: str) -> int:
        ticks = self.topics().get(topic_name, {})
        return max(ticks) if ticks else -1

    def scenario(self) -> dict:
        p = self.path / "scenario.json"
        if not p.is_file():
            raise ConfigError(f"{self.path}: no scenario.json; is this a zenav run folder?")
        return json.loads(p.read_text())

    def scenario_toml(self) -> str:
        """The recorded scenario as a scenario file (what `--scenario FILE` loads), without the
        record of where it came from."""
        return to_toml({k: v for k, v in self.scenario().items() if k != "source"})


def load_run(path: Path, processes=RUN_PROCESSES) -> Recording:
    """Read every `<process>.mcap` of a run folder (missing ones are skipped)."""
    path = Path(path)
    if not path.is_dir():
        raise ConfigError(f"{path}: not a folder; expected a run folder (zenav run --out DIR)")
    rec = Recording(path, "")
    found = False
    for proc in processes:
        f = path / f"{proc}.mcap"
        if not f.is_file():
            continue
        found = True
        topics = rec.by_process.setdefault(proc, {})
        for channel, msgtype, log_ns, raw in read_mcap(f):
            ns, _, name = channel.lstrip("/").partition("/")
            rec.namespace = rec.namespace or ns
            rec.msgtypes[name] = msgtype
            topics.setdefault(name, {}).setdefault(ns_to_tick(log_ns), []).append(bytes(raw))
    if not found:
        raise ConfigError(f"{path}: no <process>.mcap files; expected a zenav run folder")
    return rec


def topic_hashes(ticks: dict[int, list[bytes]]) -> str:
    """One sha256 over a topic's (tick, payload) sequence: equal iff every payload at every tick is."""
    h = hashlib.sha256()
    for k in sorted(ticks):
        for raw in ticks[k]:
            h.update(k.to_bytes(8, "little", signed=True))
            h.update(len(raw).to_bytes(8, "little"))
            h.update(raw)
    return h.hexdigest()


# ---- field-level comparison ---------------------------------------------------------------------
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


# ---- scenario.json -> TOML, so processes can be started on a recorded scenario -------------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()
                               if x is not None) + "}"
    raise ConfigError(f"scenario.json: cannot write {v!r} as TOML")


def to_toml(data: dict) -> str:
    """A resolved scenario dict (scenario.json) as TOML that zenav.common.scenario.params.load reads back equal."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items()
             if v is not None and not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items() if vv is not None]
    return "\n".join(lines) + "\n"
