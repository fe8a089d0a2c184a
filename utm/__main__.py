"""``python -m utm`` is the ``utm`` command."""

from utm.cli import main

main()
