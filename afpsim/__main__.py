"""``python -m afpsim`` runs the command line."""

from afpsim.app.cli import main

raise SystemExit(main())
