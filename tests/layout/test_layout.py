"""The house rules a reader relies on: cores never load the runtime nor read the clock, the
environment or global random state; one import name, small files."""

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MAX_FILE_LINES = 400
MAX_FUNCTION_LINES = 60
RUNTIME_LIBRARIES = ("zenoh", "rerun", "mcap")
SHELL_FILES = ("shell.py", "__main__.py")
# modules of common/ that make up the wire, the robotics and the scenario: no runtime there either
PURE_COMMON = ("protocol", "scenario", "errors.py", "geometry.py", "grid.py", "footprint.py",
               "goals.py", "drive_pose.py")


def _module(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return "zenav." + ".".join(p for p in parts if p != "__init__")


def _core_files() -> list[Path]:
    cores = [p for p in (REPO / "processes").glob("*/*.py")
             if p.parent.name != "tools" and p.name not in SHELL_FILES]
    common = [p for name in PURE_COMMON for p in
              ((REPO / "common" / name).glob("*.py") if (REPO / "common" / name).is_dir()
               else [REPO / "common" / name])]
    return sorted(cores + common)


def _core_modules() -> list[str]:
    return sorted(_module(p) for p in _core_files())


def _code_files() -> list[Path]:
    return sorted(p for top in ("common", "processes") for p in (REPO / top).rglob("*.py"))


@pytest.mark.parametrize("module", _core_modules())
def test_a_core_module_loads_no_bus_viewer_or_recorder(module):
    code = (f"import sys, {module}\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {RUNTIME_LIBRARIES!r}))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", f"{module} imported {r.stdout.strip()}"


# What a core may not touch (STYLE.md: no wall clock, environment variables or global random state
# inside; time and randomness come in as arguments): clocks, the environment, the stdlib's and
# numpy's global random state, OMPL's process-global seed and log level. Names are matched after resolving imports (`import numpy as np`,
# `from time import monotonic`, `from datetime import datetime`), any use, not only a call.
CLOCKS = {f"time.{f}" for f in ("time", "time_ns", "monotonic", "monotonic_ns", "perf_counter",
                                 "perf_counter_ns", "process_time", "process_time_ns", "thread_time",
                                 "thread_time_ns")}
NOW = {"datetime.datetime.now", "datetime.datetime.utcnow", "datetime.datetime.today", "datetime.date.today"}
ENVIRONMENT = {"os.environ", "os.environb", "os.getenv", "os.getenvb"}
OMPL_GLOBALS = {"ompl.util.RNG.setSeed", "ompl.util.setLogLevel"}  # the planner's shell sets them, once
NUMPY_RANDOM_OK = {"default_rng", "Generator"}  # a seeded generator made or passed in, and its type
STDLIB_RANDOM_OK = {"Random"}
# The known exceptions, (file, name): why each is sound. A listed exception no longer found fails.
IMPURE_ALLOWED = {
    # The query's safety cap, solve_time_s, is this thread's CPU time, not a clock reading: it only
    # ends a pathological query (the validity-check budget ends every normal one, so lockstep runs
    # repeat), and load on the machine cannot cut a query short as a wall-time cap would.
    ("processes/planner/ompl_query.py", "time.thread_time"),
}


def _aliases(tree: ast.Module) -> dict[str, str]:
    """{local name: the dotted name it is bound to} of a module's imports."""
    names = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                names[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            for a in node.names:
                names[a.asname or a.name] = f"{node.module}.{a.name}"
    return names


def _dotted(node: ast.expr, aliases: dict[str, str]) -> str | None:
    """`np.random.normal` -> "numpy.random.normal" (imports resolved); None for anything but a
    chain of names from an import (a local variable named `random` is not the module)."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name) or node.id not in aliases:
        return None
    return ".".join([aliases.get(node.id, node.id)] + parts[::-1])


def _impure(name: str) -> str | None:
    """The forbidden name `name` is or starts with, or None."""
    parts = name.split(".")
    for forbidden in CLOCKS | NOW | ENVIRONMENT | OMPL_GLOBALS:
        if parts[:forbidden.count(".") + 1] == forbidden.split("."):
            return forbidden
    if parts[:2] == ["numpy", "random"] and len(parts) > 2 and parts[2] not in NUMPY_RANDOM_OK:
        return ".".join(parts[:3])
    if parts[0] == "random" and len(parts) > 1 and parts[1] not in STDLIB_RANDOM_OK:
        return ".".join(parts[:2])
    return None


def _impure_uses(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    aliases = _aliases(tree)
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Attribute, ast.Name)) and isinstance(node.ctx, ast.Load):
            name = _dotted(node, aliases)
            if name is not None and (what := _impure(name)) is not None:
                found.add(what)
    return found


def test_a_core_reads_no_clock_environment_or_global_random_state():
    found = {(str(p.relative_to(REPO)), name) for p in _core_files() for name in _impure_uses(p)}
    assert found - IMPURE_ALLOWED == set()
    assert IMPURE_ALLOWED - found == set(), "an allowed exception is gone: take it off the list"


@pytest.mark.parametrize("source,expected", [
    ("import time\ntime.monotonic()", {"time.monotonic"}),
    ("from time import perf_counter as pc\npc()", {"time.perf_counter"}),
    ("from datetime import datetime\ndatetime.now()", {"datetime.datetime.now"}),
    ("import os\nos.environ.get('X')", {"os.environ"}),
    ("import numpy as np\nnp.random.normal()", {"numpy.random.normal"}),
    ("from numpy import random\nrandom.seed(1)", {"numpy.random.seed"}),
    ("import random\nrandom.random()", {"random.random"}),
    ("from ompl import util as ou\nou.RNG.setSeed(1)", {"ompl.util.RNG.setSeed"}),
    ("import numpy as np\ndef f(rng: np.random.Generator):\n    return np.random.default_rng(rng)", set()),
    ("import math\nmath.cos(time)", set()),
    ("def f(random):\n    return random.normal()", set()),
])
def test_the_purity_check_sees_through_imports(tmp_path, source, expected):
    path = tmp_path / "m.py"
    path.write_text(source)
    assert _impure_uses(path) == expected


def test_everything_lives_under_one_import_name():
    r = subprocess.run([sys.executable, "-c", "import zenav.common.protocol.codec; import common"],
                       capture_output=True, text=True, timeout=60, cwd="/")
    assert "No module named 'common'" in r.stderr, r.stderr


def test_every_package_folder_is_listed_in_pyproject():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {_module(p) for top in ("common", "processes", "models") for p in (REPO / top).rglob("__init__.py")}
    found.add("zenav.models.scenarios")  # data only: the built-in scenario files
    assert listed == found


def test_no_file_is_a_house_of_many_rooms():
    long = {str(p.relative_to(REPO)): n for p in _code_files()
            if (n := p.read_text().count("\n")) > MAX_FILE_LINES}
    assert long == {}


def test_no_function_does_several_jobs():
    long = {}
    for p in _code_files():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long[f"{p.relative_to(REPO)}:{node.name}"] = n
    assert long == {}


def test_code_cites_nothing_outside_the_repository():
    files = _code_files() + sorted((REPO / "models").rglob("*.xml")) + sorted((REPO / "models").rglob("*.toml"))
    cites = [str(p.relative_to(REPO)) for p in files if any(c in p.read_text() for c in ("DESIGN.md", "shared/"))]
    assert cites == []
