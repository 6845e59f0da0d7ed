from zenav.common.runtime.loop import run_and_exit
from zenav.processes.controller.shell import main

run_and_exit(main)
