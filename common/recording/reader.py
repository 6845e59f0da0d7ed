"""A run folder read back: every process's MCAP files, by topic and tick.

The one reader of a recording, shared by replay, `zenav diff`, the determinism checks and the
summary. A process that the supervisor restarted leaves one file per instance (`mapper.mcap`,
`mapper.1.mcap`, `mapper.2.mcap`, ...); they are read in the order the instances ran, so a topic's
ticks hold what every instance published. Messages stay raw bytes: {topic: {tick: [payloads in
publish order]}}; whoever needs fields decodes them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from zenav.common.errors import ConfigError
from zenav.common.protocol.clock import ns_to_tick

RUN_PROCESSES = ("sim", "estimator", "mapper", "planner", "controller", "supervisor")


def read_mcap(path: Path, topics: list[str] | None = None):
    """Yield (channel topic, schema name, log_time ns, raw bytes) of every message, in log order."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
            yield channel.topic, schema.name, message.log_time, message.data


def instance_files(run: Path, process: str) -> list[Path]:
    """A process's MCAP and those of its restarted instances (`estimator.mcap`, `estimator.1.mcap`,
    ...), in the order they ran; missing ones are left out."""
    first = Path(run) / f"{process}.mcap"
    more = sorted(Path(run).glob(f"{process}.*.mcap"), key=lambda p: int(p.suffixes[-2][1:]))
    return ([first] if first.exists() else []) + more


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

    def ticks(self, process: str, topic_name: str) -> dict[int, list[bytes]]:
        """{tick: [raw]} of one process's topic ({} when it published none)."""
        return self.by_process.get(process, {}).get(topic_name, {})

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


def read_run(path: Path, processes=RUN_PROCESSES, topics=None, namespace: str | None = None) -> Recording:
    """Every instance file of each of `processes` in a run folder (none is an empty Recording).

    topics: the topic names to keep (all when None); namespace: only that robot's channels (any
    when None; the first one seen names the Recording).
    """
    path = Path(path)
    rec = Recording(path, namespace or "")
    wanted = None if topics is None else set(topics)
    channels = None if wanted is None or namespace is None else [f"/{namespace}/{t}" for t in topics]
    for proc in processes:
        for f in instance_files(path, proc):
            by_topic = rec.by_process.setdefault(proc, {})
            for channel, msgtype, log_ns, raw in read_mcap(f, channels):
                ns, _, name = channel.lstrip("/").partition("/")
                if wanted is not None and name not in wanted:
                    continue
                if namespace is not None and ns != namespace:
                    continue
                rec.namespace = rec.namespace or ns
                rec.msgtypes[name] = msgtype
                by_topic.setdefault(name, {}).setdefault(ns_to_tick(log_ns), []).append(bytes(raw))
    return rec


def load_run(path: Path, processes=RUN_PROCESSES) -> Recording:
    """Read a run folder that must hold recordings: every message of every instance of `processes`."""
    path = Path(path)
    if not path.is_dir():
        raise ConfigError(f"{path}: not a folder; expected a run folder (zenav run --out DIR)")
    rec = read_run(path, processes)
    if not rec.by_process:
        raise ConfigError(f"{path}: no <process>.mcap files; expected a zenav run folder")
    return rec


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
    """A resolved scenario dict (scenario.json) as TOML that zenav.common.scenario.load.load reads back equal."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items()
             if v is not None and not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items() if vv is not None]
    return "\n".join(lines) + "\n"
