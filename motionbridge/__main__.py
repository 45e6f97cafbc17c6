from motionbridge.cli import main

raise SystemExit(main())
