"""``python -m wamrt`` is the ``wamrt`` command."""

from wamrt.cli import entry

entry()
