"""``python -m afpsim`` runs the command line."""

from afpsim.cli import main

raise SystemExit(main())
