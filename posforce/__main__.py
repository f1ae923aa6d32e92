"""``python -m posforce``: the command-line interface."""

from . import cli

cli.PROGRAM = True
raise SystemExit(cli.main())
