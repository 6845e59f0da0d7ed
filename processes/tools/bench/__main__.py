from zenav.processes.tools.bench.cli import main

raise SystemExit(main())
