from zenav.common.runtime.loop import run_and_exit
from zenav.processes.planner.shell import main

run_and_exit(main)
