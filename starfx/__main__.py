from starfx.cli import main

raise SystemExit(main())
