from vcontroller.cli import main

raise SystemExit(main())
