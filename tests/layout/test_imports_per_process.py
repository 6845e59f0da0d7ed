"""Each process loads only the heavy libraries it uses: six interpreters each holding every one of
MuJoCo, OMPL and SciPy's statistics cost hundreds of MB together. Rerun, zenoh and MCAP are loaded by
all (every process records and talks on the bus), so they are not listed here.

What a process has loaded when its main() starts: what `python -m zenav.processes.NAME` imports
(the runtime loop and the shell, or the command line for the supervisor) plus loading a scenario,
which every process does first (and which checks that the goals can be reached).
"""

import json
import os
import subprocess
import sys

import pytest

# process -> (modules its start loads, heavy modules it must not load)
PROCESSES = {
    "sim": (("zenav.common.runtime.loop", "zenav.processes.sim.shell"),
            ("scipy", "ompl")),
    "estimator": (("zenav.common.runtime.loop", "zenav.processes.estimator.shell"),
                  ("mujoco", "ompl", "scipy.stats", "scipy.ndimage", "scipy.optimize")),
    "mapper": (("zenav.common.runtime.loop", "zenav.processes.mapper.shell"),
               ("mujoco", "ompl", "scipy.stats", "scipy.optimize")),
    "planner": (("zenav.common.runtime.loop", "zenav.processes.planner.shell"),
                ("mujoco", "scipy.stats", "scipy.optimize")),
    "controller": (("zenav.common.runtime.loop", "zenav.processes.controller.shell"),
                   ("mujoco", "ompl", "scipy")),
    "supervisor": (("zenav.processes.cli", "zenav.processes.supervisor.shell"),
                   ("mujoco", "ompl", "scipy")),
}
# used by none of the processes while they run (maps, plots and tools load them on their own)
NOBODY = ("matplotlib", "yaml")


def _loaded(modules: tuple[str, ...], heavy: tuple[str, ...]) -> list[str]:
    code = (f"import sys, json\n"
            + "".join(f"import {m}\n" for m in modules)
            + "from zenav.common.scenario.load import load\n"
            + "load('default')\n"
            + f"print(json.dumps(sorted(h for h in {heavy!r} if h in sys.modules)))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/",
                       env=dict(os.environ, RERUN_ANALYTICS="0"))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", sorted(PROCESSES))
def test_a_process_loads_only_the_heavy_libraries_it_uses(name):
    modules, heavy = PROCESSES[name]
    assert _loaded(modules, heavy + NOBODY) == [], f"the {name} process loads these at start"
