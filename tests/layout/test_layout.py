"""The house rules a reader relies on: cores never load the runtime, one import name, small files."""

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


def _core_modules() -> list[str]:
    cores = [p for p in (REPO / "processes").glob("*/*.py")
             if p.parent.name != "tools" and p.name not in SHELL_FILES]
    common = [p for name in PURE_COMMON for p in
              ((REPO / "common" / name).glob("*.py") if (REPO / "common" / name).is_dir()
               else [REPO / "common" / name])]
    return sorted(_module(p) for p in cores + common)


def _code_files() -> list[Path]:
    return sorted(p for top in ("common", "processes") for p in (REPO / top).rglob("*.py"))


@pytest.mark.parametrize("module", _core_modules())
def test_a_core_module_loads_no_bus_viewer_or_recorder(module):
    code = (f"import sys, {module}\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {RUNTIME_LIBRARIES!r}))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", f"{module} imported {r.stdout.strip()}"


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
