from zenav.processes.supervisor.shell import cli

raise SystemExit(cli())
