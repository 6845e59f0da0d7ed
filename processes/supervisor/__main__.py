from zenav.processes.cli import main

raise SystemExit(main())
