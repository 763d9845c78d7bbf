# rig/link.py - protocol v1.2 link constants: versions, serial speed, loop period, line and frame sizes
"""The numbers both ends of the rig link agree on (``firmware/PROTOCOL.md``, version 1.2).

Versions, the serial speed, the control period and the sizes of host lines and
telemetry frames, and the share of the link the telemetry takes at 100 Hz.

Examples
--------
>>> from bblab.rig.link import BANDWIDTH_FRACTION, FRAME_LEN, RATE_HZ
>>> FRAME_LEN, RATE_HZ, round(BANDWIDTH_FRACTION, 3)
(54, 100, 0.469)
"""

from __future__ import annotations

__all__ = [
    "BANDWIDTH_FRACTION",
    "BAUDRATE",
    "BYTES_PER_S",
    "FIRMWARE_VERSION",
    "FRAME_LEN",
    "HOST_AHEAD_BYTES",
    "MAX_LINE",
    "PERIOD_S",
    "PERIOD_US",
    "PROTOCOL_MINOR",
    "PROTOCOL_VERSION",
    "RATE_HZ",
    "READY_TIMEOUT_S",
    "WATCHDOG_GRACE_S",
    "check_speedup",
]

import math

PROTOCOL_VERSION = 1
"""Protocol (major) version this module speaks: the ``proto=`` of ``READY``/``VER``."""
PROTOCOL_MINOR = 2
"""Minor version of PROTOCOL.md this module speaks (1.1: the optional ``sim=`` field; 1.2:
controller modes, and ``minor=`` on ``READY``/``VER``). A minor version only adds: fields a
host of the same major version ignores, and commands a host sends only to a rig whose
``minor=`` says it has them."""
FIRMWARE_VERSION = "1.1.0"
"""Firmware version of the reference sketch (and of the firmware port)."""
BAUDRATE = 115200
"""Serial speed, 8N1 (baud)."""
PERIOD_US = 10_000
"""Control period (µs)."""
PERIOD_S = PERIOD_US * 1e-6
"""Control period T (s)."""
RATE_HZ = 100
"""Loop rate (Hz)."""
MAX_LINE = 40
"""Longest host → rig line, terminator excluded (characters)."""
FRAME_LEN = 54
"""Telemetry frame length including ``\\n`` (bytes)."""
READY_TIMEOUT_S = 3.0
"""How long the host waits for ``READY`` after opening the port (s)."""
BYTES_PER_S = BAUDRATE / 10
"""Link capacity at 8N1: 10 bits per byte (B/s)."""
BANDWIDTH_FRACTION = FRAME_LEN * RATE_HZ / BYTES_PER_S
"""Share of the link used by telemetry at 100 Hz (0.469)."""

# -- serving a simulated board to a host process (a pty or a socket) ---------------------------
HOST_AHEAD_BYTES = 256
"""A served board waits while its host has this many bytes or more to read (5 frames, 50 ms
of board time): a slow or paused host slows the board, never loses bytes."""
WATCHDOG_GRACE_S = 2.0
"""Served in lockstep, a board also waits, at most this long (wall s), for a host whose next
message is due before the firmware's watchdog trips (``LIM WDG``): a slow host then does not
trip it, one that has stopped talking does, after the wait."""


def check_speedup(speedup):
    """Refuse a served simulated rig's ``speedup`` (simulated s per wall s) unless finite and > 0.

    Raises
    ------
    ValueError
        Naming the value and the allowed range.

    Examples
    --------
    >>> check_speedup(10.0)
    >>> check_speedup(0)
    Traceback (most recent call last):
    ...
    ValueError: speedup = 0 is out of range; allowed: finite and > 0
    """
    if not (speedup > 0 and math.isfinite(speedup)):
        raise ValueError(f"speedup = {speedup!r} is out of range; allowed: finite and > 0")
