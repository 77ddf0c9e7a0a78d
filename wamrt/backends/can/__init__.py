"""CAN transport: python-can buses from config, an in-process bus hub, a socketcand server, bus load.

- :mod:`.hub`: :class:`CanHub`, one CAN bus in this process that participants attach to.
- :mod:`.socketcand`: :class:`SocketcandServer` (asyncio) and :class:`ThreadedSocketcandServer`, serving
  hubs to python-can's ``socketcand`` interface and the ``can.logger`` / ``can.player`` tools.
- :mod:`.accounting`: bits per frame, the bit-budget limiter, bus-load counters.
- :mod:`.transport`: :func:`open_bus` for any python-can interface; :func:`vcan_available`.
- :mod:`.recording`: :class:`HubRecorder`, a hub's traffic to a candump / ASC / BLF file.
"""

from .accounting import (
    BitBudget,
    BusLoad,
    LoadSnapshot,
    frame_bits,
    nominal_bits,
    transmit_complete,
    worst_case_bits,
)
from .hub import Attachment, CanHub
from .recording import HubRecorder
from .socketcand import SocketcandServer, ThreadedSocketcandServer
from .transport import open_bus, vcan_available, vcan_status

__all__ = [
    "Attachment",
    "BitBudget",
    "BusLoad",
    "CanHub",
    "HubRecorder",
    "LoadSnapshot",
    "SocketcandServer",
    "ThreadedSocketcandServer",
    "frame_bits",
    "nominal_bits",
    "open_bus",
    "transmit_complete",
    "vcan_available",
    "vcan_status",
    "worst_case_bits",
]
