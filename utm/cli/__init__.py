"""The ``utm`` command.  Each sub-command group lives in its own module here."""

from utm.cli.main import app, main

__all__ = ["app", "main"]
