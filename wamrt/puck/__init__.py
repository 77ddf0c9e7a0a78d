"""Barrett's puck protocol over CAN: identifiers, property tables, frame codecs, units, pendant state.

Shared by the WAM driver (the host's view of a puck) and the emulator (the puck itself): both sides use
the same property tables and codecs, so they cannot drift apart. Byte layouts: ``docs/puck-protocol.md``
(section numbers are cited in the docstrings).
"""
