"""Entry script of the bundled desktop app (PyInstaller needs a file, not an entry point)."""

from magcal_studio.__main__ import main

raise SystemExit(main())
