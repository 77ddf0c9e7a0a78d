"""The systemd notification protocol (sd_notify(3)), written out: one datagram to ``$NOTIFY_SOCKET``."""

from __future__ import annotations

import os
import socket


def notify(*fields: str) -> bool:
    """Send ``KEY=VALUE`` fields (``READY=1``, ``STATUS=...``, ``WATCHDOG=1``, ``STOPPING=1``).

    Returns ``False`` when not started by systemd (no ``NOTIFY_SOCKET``) or when the socket is gone:
    notifications are advisory and never take the daemon down.
    """
    addr = os.environ.get("NOTIFY_SOCKET")
    if not addr or not fields:
        return False
    if addr[0] == "@":  # abstract namespace
        addr = "\0" + addr[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as s:
            s.connect(addr)
            s.sendall("\n".join(fields).encode())
    except OSError:
        return False
    return True


def watchdog_interval() -> float | None:
    """Seconds between ``WATCHDOG=1`` pings (half of ``WATCHDOG_USEC``), or ``None`` without a watchdog."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and pid.isdigit() and int(pid) != os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 2e6 if value > 0 else None


def status_text(text: str) -> str:
    """A ``STATUS=`` field: one line, as ``systemctl status`` shows it."""
    return "STATUS=" + " ".join(text.split())
