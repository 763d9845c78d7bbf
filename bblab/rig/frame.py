# rig/frame.py - protocol v1 telemetry: the frame codec, its CRC-8 and the status flags
"""Telemetry frames of protocol v1 (``firmware/PROTOCOL.md``): layout, CRC-8 and flags.

* :class:`Frame` (integer wire fields), :meth:`Frame.encode`, :meth:`Frame.decode`
  (raises :class:`FrameError` with a ``reason``), :meth:`Frame.from_si` and
  :meth:`Frame.si` for the values in SI units; :data:`SCALES`.
* :func:`crc8`, the frame checksum.
* :class:`Flag`, :data:`FAULT_FLAGS` and :func:`flag_names`, the status byte.
"""

from __future__ import annotations

import enum
from dataclasses import asdict, dataclass, fields

from .conversions import _round_half_away
from .link import FRAME_LEN

__all__ = [
    "FAULT_FLAGS",
    "SCALES",
    "Flag",
    "Frame",
    "FrameError",
    "crc8",
    "flag_names",
]


class Flag(enum.IntFlag):
    """Status bits of a telemetry frame (bit 0 least significant)."""

    WDG = 1 << 0
    BALL = 1 << 1
    ANGLE = 1 << 2
    VLIM = 1 << 3
    OVR = 1 << 4
    ARMED = 1 << 5
    CL = 1 << 6
    OL = 1 << 7


FAULT_FLAGS = Flag.WDG | Flag.BALL | Flag.ANGLE | Flag.VLIM
"""The latched fault bits (0-3)."""


def flag_names(flags):
    """Names of the bits set in a flags byte, lowest bit first.

    Parameters
    ----------
    flags : int
        Flags byte (0 … 255).

    Returns
    -------
    list of str

    Examples
    --------
    >>> flag_names(0x62)
    ['BALL', 'ARMED', 'CL']
    """
    return [f.name for f in Flag if int(flags) & f.value]


def _crc_table():
    table = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ 0x07) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc8(data):
    """CRC-8/SMBUS: polynomial 0x07, initial 0, no reflection, no final XOR.

    Parameters
    ----------
    data : bytes or str
        The bytes (a str is encoded as ASCII).

    Returns
    -------
    int
        The checksum (0 … 255).

    Examples
    --------
    >>> hex(crc8(b"123456789"))
    '0xf4'
    """
    if isinstance(data, str):
        data = data.encode("ascii")
    c = 0
    for b in data:
        c = _CRC_TABLE[c ^ b]
    return c


#: field name -> (hex chars, signed, scale: wire counts per SI unit, SI unit)
_LAYOUT = (
    ("seq", 4, False, 1, ""),
    ("t_us", 8, False, 1, "us"),
    ("adc", 3, False, 1, "counts"),
    ("echo_us", 4, False, 1, "us"),
    ("xm", 4, True, 1e4, "m"),
    ("thm", 4, True, 1e4, "rad"),
    ("x", 4, True, 1e4, "m"),
    ("xd", 4, True, 1e4, "m/s"),
    ("th", 4, True, 1e4, "rad"),
    ("thd", 4, True, 1e3, "rad/s"),
    ("u", 4, True, 1e3, "V"),
    ("flags", 2, False, 1, ""),
)
SCALES = {name: scale for name, _, signed, scale, _ in _LAYOUT if signed}
"""Wire counts per SI unit of each scaled field (0.1 mm, 0.1 mrad, mrad/s, mV)."""
_BODY_LEN = 1 + sum(w for _, w, *_ in _LAYOUT)   # 50: "T" .. last flags char
_HEX = frozenset(b"0123456789ABCDEF")


class FrameError(ValueError):
    """A telemetry line that is not a valid frame.

    Attributes
    ----------
    reason : str
        ``"length"``, ``"format"`` or ``"crc"``.
    """

    def __init__(self, reason, message):
        super().__init__(message)
        self.reason = reason


def _clamp16(v):
    return -32768 if v < -32768 else min(v, 32767)


@dataclass(frozen=True)
class Frame:
    """One telemetry frame in wire units (integers), as in PROTOCOL.md's layout.

    Attributes
    ----------
    seq : int
        Frame counter (uint16, wraps).
    t_us : int
        Board time at the start of the control step (µs, uint32).
    adc : int
        Raw tilt-sensor ADC (counts, 10 bit).
    echo_us : int
        Raw PING echo, round trip (µs); 0 = no echo this period.
    xm, x : int
        Measured and estimated spool position (0.1 mm, int16).
    thm, th : int
        Measured and estimated beam angle (0.1 mrad, int16).
    xd : int
        Estimated spool velocity (0.1 mm/s, int16).
    thd : int
        Estimated beam angular velocity (mrad/s, int16).
    u : int
        Commanded control voltage (mV, int16).
    flags : int
        :class:`Flag` bits.
    """

    seq: int
    t_us: int
    adc: int
    echo_us: int
    xm: int
    thm: int
    x: int
    xd: int
    th: int
    thd: int
    u: int
    flags: int

    def encode(self):
        """The frame's bytes, ``\\n`` included (54 bytes).

        seq and t wrap (mod 2¹⁶, 2³²); signed fields are clamped to int16.

        Returns
        -------
        bytes

        Raises
        ------
        ValueError
            adc, echo_us or flags outside their unsigned range.

        Examples
        --------
        >>> Frame(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).encode()
        b'T0000000000000000000000000000000000000000000000000*AD\\n'
        """
        parts = ["T"]
        for name, width, signed, _, _ in _LAYOUT:
            v = int(getattr(self, name))
            if signed:
                v = _clamp16(v) & 0xFFFF
            elif name in ("seq", "t_us"):
                v &= (1 << (4 * width)) - 1
            elif not 0 <= v < (1 << (4 * width)):
                raise ValueError(f"frame.{name} = {v} is out of range; "
                                 f"allowed: 0 … {(1 << (4 * width)) - 1}")
            parts.append(f"{v:0{width}X}")
        body = "".join(parts).encode("ascii")
        return body + b"*%02X\n" % crc8(body)

    @classmethod
    def decode(cls, line):
        """Parse one frame line (with or without its ``\\n``).

        Parameters
        ----------
        line : bytes or str

        Returns
        -------
        Frame

        Raises
        ------
        FrameError
            ``reason`` ``"length"`` (not 53 characters before ``\\n``), ``"format"``
            (no ``T``/``*``, or a character that is not upper-case hex) or ``"crc"``.

        Examples
        --------
        >>> f = Frame.decode(b"T0001000027101EB06CEF830FFEFF8300099FFEFFFFB02EE60*A1\\n")
        >>> f.seq, f.xm, f.u, flag_names(f.flags)
        (1, -2000, 750, ['ARMED', 'CL'])
        """
        if isinstance(line, str):
            line = line.encode("latin-1", "replace")
        if line.endswith(b"\n"):
            line = line[:-1]
        if len(line) != FRAME_LEN - 1:
            raise FrameError("length", f"frame has {len(line)} characters; a frame has {FRAME_LEN - 1} "
                             "before its newline")
        if line[:1] != b"T" or line[_BODY_LEN:_BODY_LEN + 1] != b"*":
            raise FrameError("format", "frame does not start with 'T' or has no '*' before its CRC")
        hexpart = line[1:_BODY_LEN] + line[_BODY_LEN + 1:]
        if not _HEX.issuperset(hexpart):
            raise FrameError("format", "frame has a character that is not upper-case hex")
        body = line[:_BODY_LEN]
        want = int(line[_BODY_LEN + 1:], 16)
        got = crc8(body)
        if want != got:
            raise FrameError("crc", f"frame CRC is {want:02X}, computed {got:02X}")
        vals, pos = {}, 1
        for name, width, signed, _, _ in _LAYOUT:
            v = int(line[pos:pos + width], 16)
            if signed and v >= 0x8000:
                v -= 0x10000
            vals[name] = v
            pos += width
        return cls(**vals)

    @classmethod
    def from_si(cls, *, seq, t_us, adc, echo_us, xm, thm, x, xd, th, thd, u, flags):
        """A frame from SI values (m, rad, m/s, rad/s, V), rounded and clamped to wire units.

        Examples
        --------
        >>> Frame.from_si(seq=1, t_us=0, adc=0, echo_us=0, xm=-0.2, thm=0, x=0, xd=0, th=0,
        ...               thd=0, u=0.75, flags=0).u
        750
        """
        si = {"xm": xm, "thm": thm, "x": x, "xd": xd, "th": th, "thd": thd, "u": u}
        wire = {k: _clamp16(_round_half_away(v * SCALES[k])) for k, v in si.items()}
        return cls(seq=int(seq), t_us=int(t_us), adc=int(adc), echo_us=int(echo_us),
                   flags=int(flags), **wire)

    def si(self):
        """The frame's values in SI units.

        Returns
        -------
        dict
            ``seq``, ``t_s`` (s), ``adc`` (counts), ``echo_us`` (µs), ``xm``, ``x`` (m),
            ``thm``, ``th`` (rad), ``xd`` (m/s), ``thd`` (rad/s), ``u`` (V), ``flags``.

        Examples
        --------
        >>> Frame(1, 10000, 0, 0, -2000, 0, 0, 0, 0, 0, 750, 0).si()["xm"]
        -0.2
        """
        d = asdict(self)
        out = {"seq": d["seq"], "t_s": d["t_us"] * 1e-6, "adc": d["adc"], "echo_us": d["echo_us"]}
        for k, scale in SCALES.items():
            out[k] = d[k] / scale
        out["flags"] = d["flags"]
        return out

    @staticmethod
    def field_names():
        """The wire field names, in frame order."""
        return tuple(f.name for f in fields(Frame))
