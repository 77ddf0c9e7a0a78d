"""Subcommands of the ``wamrt`` command line that live outside :mod:`wamrt.cli` (one module per group)."""
