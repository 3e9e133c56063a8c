"""``python -m cobl`` = the ``cobl`` command."""

from cobl.cli import main

raise SystemExit(main())
