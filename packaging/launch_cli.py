"""Entry script of the bundled ``magcal`` command line."""

from magcal.cli import main

raise SystemExit(main())
