"""The versions of the libraries that shape a run's numbers, recorded with it and checked against.

A golden recording replays byte for byte only on the library versions it was made with (a new
MuJoCo moves the simulation in the last digits), so a run notes them in summary.json and a
divergence can say which ones moved since.
"""

from __future__ import annotations

from importlib import metadata

# distribution names (what pip installs), in the order they are reported
LIBRARIES = ("mujoco", "numpy", "scipy", "ompl", "eclipse-zenoh", "rerun-sdk", "rosbags", "mcap")


def library_versions() -> dict[str, str | None]:
    """{distribution: installed version} of LIBRARIES; None for one that is not installed."""
    out: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def version_drift(recorded: dict | None, running: dict | None = None) -> str:
    """One line on how the libraries a recording was made with differ from the running ones.

    recorded: a summary.json's "versions" (None when it has none); running: library_versions()
    when None. "" when none differs.
    """
    if not recorded:
        return "the recording records no versions (made before summary.json noted them)"
    running = library_versions() if running is None else running
    moved = [f"{name} {recorded.get(name)}, running {running.get(name)}"
             for name in sorted(set(recorded) | set(running), key=_order)
             if recorded.get(name) != running.get(name)]
    return f"recorded with {'; '.join(moved)}" if moved else ""


def _order(name: str) -> tuple[int, str]:
    return (LIBRARIES.index(name) if name in LIBRARIES else len(LIBRARIES), name)
