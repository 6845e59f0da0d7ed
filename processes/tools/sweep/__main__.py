from zenav.processes.tools.sweep.cli import main

raise SystemExit(main())
