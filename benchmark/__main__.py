from resbench.cli import main

raise SystemExit(main())
