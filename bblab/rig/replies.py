# rig/replies.py - protocol v1.2 rig -> host text lines: READY/VER (minor=, sim=), OK, ERR, STAT, CTRL
"""Rig → host text lines of protocol v1.2 (``firmware/PROTOCOL.md``), everything but frames.

* Rig side: :func:`version_line` builds the ``READY`` and ``VER`` lines;
  :func:`tag_simulated` adds the v1.1 ``sim=`` field to them on a simulated rig's wire.
* Host side: :class:`Reply`, :func:`parse_reply`, :func:`parse_version`,
  :func:`parse_hello` (:class:`Hello`, with ``minor`` and ``sim``), :func:`parse_stat`,
  :func:`parse_control` (:class:`Control`).

Protocol v1.1 adds the optional ``sim=<kind>`` field to ``READY``/``VER``: a simulated rig
says what it is (:data:`SIM_KINDS`); the real firmware never sends it, so its absence means
a real rig. Protocol v1.2 adds ``minor=2``, which the firmware sends: it tells a host that
the controller-mode commands exist (no ``minor=``: a v1.0/v1.1 rig, which has none of them).
A v1 host reads ``key=value`` pairs and ignores both.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .link import FIRMWARE_VERSION, PROTOCOL_MINOR, PROTOCOL_VERSION

__all__ = [
    "SIM_KINDS",
    "Control",
    "Hello",
    "Reply",
    "parse_control",
    "parse_hello",
    "parse_reply",
    "parse_stat",
    "parse_version",
    "tag_simulated",
    "version_line",
]

#: Values of the v1.1 ``sim=`` field that bblab's simulated rigs send (a host takes any value
#: but ``0`` as simulated, so later kinds need no new host).
SIM_KINDS = {
    "port": "the simulated rig: the firmware's Python port against the simulated plant "
            "(bblab.rig.simrig)",
    "fil": "firmware in the loop: the compiled sketch in simavr against the simulated plant "
           "(bblab.rig.fil)",
}


def version_line(keyword="VER", sim=None):
    """``"<keyword> proto=1 fw=1.1.0 minor=2"``: the ``READY`` and ``VER`` lines (no newline).

    Parameters
    ----------
    keyword : {"VER", "READY"}
    sim : str, optional
        The v1.1 ``sim=`` field of a simulated rig (a key of :data:`SIM_KINDS`); None: a
        real rig's line, as the firmware sends it.

    Examples
    --------
    >>> version_line("READY")
    'READY proto=1 fw=1.1.0 minor=2'
    >>> version_line("VER", sim="port")
    'VER proto=1 fw=1.1.0 minor=2 sim=port'
    """
    line = f"{keyword} proto={PROTOCOL_VERSION} fw={FIRMWARE_VERSION} minor={PROTOCOL_MINOR}"
    return line if sim is None else f"{line} sim={sim}"


def tag_simulated(data, sim):
    """Add `` sim=<sim>`` to every ``READY``/``VER`` line of ``data`` (whole lines, bytes);
    ``sim=None`` leaves ``data`` as it is (a real rig's lines).

    What a simulated rig's server does to the firmware's output before the host sees it
    (the compiled firmware under simavr gets the same from ``fil_harness --sim-tag``).

    Examples
    --------
    >>> tag_simulated(b"VER proto=1 fw=1.1.0 minor=2\\nOK\\n", "port")
    b'VER proto=1 fw=1.1.0 minor=2 sim=port\\nOK\\n'
    """
    if sim is None or (b"VER " not in data and b"READY " not in data):
        return data
    tag = f" sim={sim}".encode("ascii")
    lines = data.split(b"\n")
    for i, line in enumerate(lines[:-1]):
        if line.startswith((b"VER ", b"READY ")):
            lines[i] = line + tag
    return b"\n".join(lines)


@dataclass(frozen=True)
class Reply:
    """A reply line from the rig.

    Attributes
    ----------
    kind : str
        ``"OK"``, ``"ERR"``, ``"VER"``, ``"READY"``, ``"STAT"``, ``"CTRL"`` or ``"OTHER"``.
    text : str
        The whole line, newline removed.
    code : int
        The ``ERR`` code (0 otherwise).
    message : str
        The ``ERR`` text ('' otherwise).
    values : dict
        ``key=value`` pairs of ``VER``/``READY``/``STAT``/``CTRL`` (values as str).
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
    if word in ("VER", "READY", "STAT", "CTRL"):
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
    >>> parse_version("READY proto=1 fw=1.1.0 minor=2")
    (1, '1.1.0')
    """
    v = parse_reply(line).values or {}
    proto = v.get("proto")
    return (int(proto) if proto is not None and proto.isdigit() else None), v.get("fw")


@dataclass(frozen=True)
class Hello:
    """A ``READY`` or ``VER`` line.

    Attributes
    ----------
    keyword : str
        ``"READY"`` or ``"VER"``.
    protocol : int or None
        The ``proto=`` field (the major version).
    firmware : str or None
        The ``fw=`` field.
    sim : str or None
        The v1.1 ``sim=`` field: what kind of simulation the rig is (:data:`SIM_KINDS`);
        None for a real rig (the field absent, or ``sim=0``).
    minor : int
        The v1.2 ``minor=`` field: the protocol's minor version; a line without it is from
        a v1.0/v1.1 rig, read as 1 (v1.1 added nothing a rig sends about itself).
    """

    keyword: str
    protocol: int | None
    firmware: str | None
    sim: str | None = None
    minor: int = 1

    @property
    def simulated(self):
        """Whether the rig says it is simulated."""
        return self.sim is not None


def parse_hello(line):
    """A ``READY``/``VER`` line with its v1.1 ``sim=`` field.

    Raises
    ------
    ValueError
        Not a ``READY`` or ``VER`` line.

    Examples
    --------
    >>> parse_hello("READY proto=1 fw=1.0.0")
    Hello(keyword='READY', protocol=1, firmware='1.0.0', sim=None, minor=1)
    >>> parse_hello("VER proto=1 fw=1.1.0 minor=2 sim=fil")
    Hello(keyword='VER', protocol=1, firmware='1.1.0', sim='fil', minor=2)
    """
    r = parse_reply(line)
    if r.kind not in ("READY", "VER"):
        raise ValueError(f"not a READY or VER line: {r.text!r}")
    proto, fw = parse_version(line)
    sim = r.values.get("sim")
    minor = r.values.get("minor", "")
    return Hello(r.kind, proto, fw, None if sim in (None, "0") else sim,
                 int(minor) if minor.isdigit() else 1)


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


@dataclass(frozen=True)
class Control:
    """The v1.2 ``CTRL`` reply: the controller's mode and its integral term.

    Attributes
    ----------
    estimator : str
        ``"FD"`` (filtered differences) or ``"OBS"`` (the observer).
    integral : bool
        Integral action on.
    integral_V : float
        The integral term u_I (V, the wire's mV).
    """

    estimator: str
    integral: bool
    integral_V: float


def parse_control(line):
    """The fields of a ``CTRL`` reply (v1.2).

    Raises
    ------
    ValueError
        Not a ``CTRL`` line with ``est``, ``int`` and ``ui``.

    Examples
    --------
    >>> parse_control("CTRL est=OBS int=ON ui=-125")
    Control(estimator='OBS', integral=True, integral_V=-0.125)
    """
    r = parse_reply(line)
    v = r.values
    ui = v.get("ui", "")
    if (r.kind != "CTRL" or v.get("est") not in ("FD", "OBS") or v.get("int") not in ("ON", "OFF")
            or not ui.lstrip("-").isdigit()):
        raise ValueError(f"not a CTRL line: {r.text!r}")
    return Control(v["est"], v["int"] == "ON", int(ui) / 1000.0)
