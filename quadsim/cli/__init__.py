"""The ``quadsim`` command line. The only place that prints for the user and chooses exit
statuses; every command's work is a library function that returns data."""

from quadsim.cli.app import main

__all__ = ["main"]
