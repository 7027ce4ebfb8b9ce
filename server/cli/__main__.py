"""``python -m server.cli``: the same command line as the ``exoconsole`` script."""

from server.cli.main import main

raise SystemExit(main())
