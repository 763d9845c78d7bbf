# rig/replies.py - protocol v1 rig -> host text lines: READY/VER, OK, ERR and STAT
"""Rig → host text lines of protocol v1 (``firmware/PROTOCOL.md``), everything but frames.

* Rig side: :func:`version_line` builds the ``READY`` and ``VER`` lines.
* Host side: :class:`Reply`, :func:`parse_reply`, :func:`parse_version`, :func:`parse_stat`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .link import FIRMWARE_VERSION, PROTOCOL_VERSION

__all__ = [
    "Reply",
    "parse_reply",
    "parse_stat",
    "parse_version",
    "version_line",
]


def version_line(keyword="VER"):
    """``"<keyword> proto=1 fw=1.0.0"``: the ``READY`` and ``VER`` lines (no newline).

    Examples
    --------
    >>> version_line("READY")
    'READY proto=1 fw=1.0.0'
    """
    return f"{keyword} proto={PROTOCOL_VERSION} fw={FIRMWARE_VERSION}"


@dataclass(frozen=True)
class Reply:
    """A reply line from the rig.

    Attributes
    ----------
    kind : str
        ``"OK"``, ``"ERR"``, ``"VER"``, ``"READY"``, ``"STAT"`` or ``"OTHER"``.
    text : str
        The whole line, newline removed.
    code : int
        The ``ERR`` code (0 otherwise).
    message : str
        The ``ERR`` text ('' otherwise).
    values : dict
        ``key=value`` pairs of ``VER``/``READY``/``STAT`` (values as str).
    """

    kind: str
    text: str
    code: int = 0
    message: str = ""
    values: dict = None

    @property
    def ok(self):
        """Whether the command was accepted (anything but ``ERR``)."""
        return self.kind != "ERR"


_KV = re.compile(r"(\w+)=(\S+)")


def parse_reply(line):
    """Classify and parse one non-frame line from the rig.

    Parameters
    ----------
    line : bytes or str
        Newline optional.

    Returns
    -------
    Reply

    Examples
    --------
    >>> r = parse_reply(b"ERR 3 out of range\\n")
    >>> r.kind, r.code, r.message
    ('ERR', 3, 'out of range')
    >>> parse_reply("VER proto=1 fw=1.0.0").values
    {'proto': '1', 'fw': '1.0.0'}
    """
    if isinstance(line, bytes):
        line = line.decode("ascii", "replace")
    text = line.rstrip("\r\n")
    word, _, rest = text.partition(" ")
    if word == "OK" and not rest:
        return Reply("OK", text, values={})
    if word == "ERR":
        code, _, msg = rest.partition(" ")
        return Reply("ERR", text, int(code) if code.isdigit() else -1, msg, {})
    if word in ("VER", "READY", "STAT"):
        return Reply(word, text, values=dict(_KV.findall(rest)))
    return Reply("OTHER", text, values={})


def parse_version(line):
    """Protocol and firmware versions from a ``READY`` or ``VER`` line.

    Returns
    -------
    (int or None, str or None)
        ``(proto, fw)``; None where the line lacks the field.

    Examples
    --------
    >>> parse_version("READY proto=1 fw=1.0.0")
    (1, '1.0.0')
    """
    v = parse_reply(line).values or {}
    proto = v.get("proto")
    return (int(proto) if proto is not None and proto.isdigit() else None), v.get("fw")


def parse_stat(line):
    """The counters of a ``STAT`` reply as ints.

    Raises
    ------
    ValueError
        The line is not a ``STAT`` line with the four counters.

    Examples
    --------
    >>> parse_stat("STAT ovr=0 maxus=812 rxerr=2 frames=300")
    {'ovr': 0, 'maxus': 812, 'rxerr': 2, 'frames': 300}
    """
    r = parse_reply(line)
    keys = ("ovr", "maxus", "rxerr", "frames")
    if r.kind != "STAT" or not all(k in r.values and r.values[k].isdigit() for k in keys):
        raise ValueError(f"not a STAT line: {r.text!r}")
    return {k: int(r.values[k]) for k in keys}
