# rig/protocol.py - wire protocol v1: commands, replies, telemetry frames, CRC-8, conversions
"""The rig wire protocol, version 1, in Python: the one Python definition.

``firmware/PROTOCOL.md`` defines the protocol; this module implements it for the
host client (:mod:`bblab.rig.client`), the firmware port (:mod:`bblab.rig.firmware`)
and the simulated rig (:mod:`bblab.rig.simrig`), and ``tests/test_protocol.py`` checks
it against the shared ``firmware/test_vectors.json``.

* Telemetry: :class:`Frame` (integer wire fields), :meth:`Frame.encode`,
  :meth:`Frame.decode` (raises :class:`FrameError` with a ``reason``), :func:`crc8`,
  :class:`Flag`, and :meth:`Frame.si` for the values in SI units.
* Commands: :func:`parse_command` (the rig side's grammar and ranges, raising
  :class:`CommandError` with the reply code), :func:`format_number` and the line
  builders :func:`gains_line`, :func:`nbar_line` … (the host side).
* Replies: :func:`parse_reply`, :func:`parse_version`, :func:`parse_stat`.
* Conversions shared by firmware, simulated rig and host: :func:`adc_to_angle`,
  :func:`echo_to_position`, :func:`position_to_echo`, :func:`pwm_duty`.
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import asdict, dataclass, fields

import numpy as np

__all__ = [
    "ADC_MAX",
    "BANDWIDTH_FRACTION",
    "BAUDRATE",
    "BYTES_PER_S",
    "DEFAULTS",
    "ECHO_MIN_US",
    "ERR_TEXT",
    "FAULT_FLAGS",
    "FIRMWARE_VERSION",
    "FRAME_LEN",
    "INTEGER_KEYS",
    "MAX_LINE",
    "MODES",
    "PERIOD_S",
    "PERIOD_US",
    "PROTOCOL_VERSION",
    "PWM_PER_VOLT",
    "RANGES",
    "RATE_HZ",
    "READY_TIMEOUT_S",
    "SCALES",
    "SPEED_OF_SOUND_MM_PER_US",
    "TILT_MV_PER_G",
    "VREF_MV",
    "Command",
    "CommandError",
    "ErrorCode",
    "Flag",
    "Frame",
    "FrameError",
    "Reply",
    "adc_to_angle",
    "cal_line",
    "crc8",
    "echo_to_position",
    "echo_valid",
    "filt_line",
    "flag_names",
    "format_number",
    "gains_line",
    "lim_line",
    "mode_line",
    "nbar_line",
    "parse_command",
    "parse_number",
    "parse_reply",
    "parse_stat",
    "parse_version",
    "position_to_echo",
    "pwm_duty",
    "ref_line",
    "tel_line",
    "version_line",
    "volt_line",
]

PROTOCOL_VERSION = 1
"""Protocol version this module speaks."""
FIRMWARE_VERSION = "1.0.0"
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


class ErrorCode(enum.IntEnum):
    """Codes of ``ERR <code> <text>`` replies."""

    UNKNOWN = 1
    BAD_ARG = 2
    RANGE = 3
    TOO_LONG = 4
    STATE = 5


ERR_TEXT = {ErrorCode.UNKNOWN: "unknown command", ErrorCode.BAD_ARG: "bad argument",
            ErrorCode.RANGE: "out of range", ErrorCode.TOO_LONG: "line too long"}
"""Reply text of each code (code 5 carries ``not idle``, ``mode idle`` or ``armed``)."""


# --- CRC-8 and frames ------------------------------------------------------------------------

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


def _round_half_away(v):
    """Round to nearest, halves away from zero (as C's ``lround``)."""
    if not math.isfinite(v):
        return 32767 if v > 0 else -32768
    return math.floor(abs(v) + 0.5) * (1 if v >= 0 else -1)


# --- commands (rig side: grammar and ranges) ------------------------------------------------

MODES = ("IDLE", "CL", "OL")
"""Allowed ``MODE`` words."""

#: Defaults after reset, SI where the command is SI (the firmware's reset state).
DEFAULTS = {"K": (0.0, 0.0, 0.0, 0.0), "NBAR": 0.0, "REF": 0.0, "MODE": "IDLE", "VOLT": 0.0,
            "LIM V": 12.0, "LIM TH": 1.0, "LIM WDG": 250, "LIM ECHO": 6000,
            "CAL TILT": 2400, "CAL PING": 500, "FILT": 0.5, "TEL": 0}

#: Allowed ranges: key -> (low, low inclusive, high, high inclusive, unit).
RANGES = {
    "REF": (-0.5, True, 0.5, True, "m"),
    "LIM V": (0.0, False, 12.0, True, "V"),
    "LIM TH": (0.0, False, 1.5, True, "rad"),
    "LIM WDG": (20.0, True, 10000.0, True, "ms"),
    "LIM ECHO": (200.0, True, 18500.0, True, "us"),
    "CAL TILT": (0.0, True, 5000.0, True, "mV"),
    "CAL PING": (20.0, True, 3000.0, True, "mm"),
    "FILT": (0.0, True, 1.0, False, ""),
    "TEL": (0.0, True, 100.0, True, "periods"),
}

_NUMBER = re.compile(rb"[+-]?[0-9]+(?:\.[0-9]+)?\Z")
_INTEGER = re.compile(rb"[+-]?[0-9]+\Z")
INTEGER_KEYS = frozenset({"LIM WDG", "LIM ECHO", "CAL TILT", "CAL PING", "TEL"})
"""Commands whose argument is an integer, ``[+-]?[0-9]+`` (ms, µs, mV, mm, periods)."""
_NARGS = {b"VER": 0, b"HB": 0, b"START": 0, b"STOP": 0, b"STAT": 0, b"K": 4, b"NBAR": 1,
          b"REF": 1, b"MODE": 1, b"VOLT": 1, b"FILT": 1, b"TEL": 1, b"LIM": 2, b"CAL": 2}
_SUBKEYS = {b"LIM": (b"V", b"TH", b"WDG", b"ECHO"), b"CAL": (b"TILT", b"PING")}


class CommandError(ValueError):
    """A host line the rig refuses; ``code`` and ``text`` make its ``ERR`` reply.

    Attributes
    ----------
    code : ErrorCode
    text : str
    """

    def __init__(self, code, text=None):
        code = ErrorCode(code)
        self.code = code
        self.text = text if text is not None else ERR_TEXT[code]
        super().__init__(self.reply())

    def reply(self):
        """The reply line without its newline, e.g. ``"ERR 2 bad argument"``."""
        return f"ERR {int(self.code)} {self.text}"


@dataclass(frozen=True)
class Command:
    """A parsed host command.

    Attributes
    ----------
    key : str
        ``"K"``, ``"NBAR"``, ``"LIM V"``, ``"CAL TILT"``, ``"START"`` …
    args : tuple
        The values: floats, an int for ``TEL``, a mode word for ``MODE``.
    """

    key: str
    args: tuple = ()


def _pow10_f32(e):
    r = np.float32(1.0)
    for _ in range(e):
        r = r * _TEN_F32
    return r


_TEN_F32 = np.float32(10.0)


def parse_number(token):
    """Parse a protocol number, exactly ``[+-]?[0-9]+(\\.[0-9]+)?`` (no exponent), as the rig does.

    The value is what the firmware computes in 32-bit floats (``parser.h``): the first
    9 significant digits as an integer mantissa m, the rest dropped, then m·10^e by
    repeated single-precision multiplication. So host and rig agree to the bit.

    Parameters
    ----------
    token : bytes or str

    Returns
    -------
    float
        A value representable as a 32-bit float.

    Raises
    ------
    CommandError
        Code 2 (``bad argument``) for anything else.

    Examples
    --------
    >>> round(parse_number("-0.0075"), 7), parse_number("+12")
    (-0.0075, 12.0)
    >>> parse_number("0.5000000001")      # 9 significant digits kept: exactly 0.5
    0.5
    """
    if isinstance(token, str):
        token = token.encode("latin-1", "replace")
    if not _NUMBER.match(token):
        raise CommandError(ErrorCode.BAD_ARG)
    neg = token[:1] == b"-"
    whole, _, frac = token.lstrip(b"+-").partition(b".")
    mant = sig = exp10 = 0
    for d in whole:
        if sig < 9:
            mant = mant * 10 + d - 48
            sig += mant != 0
        else:
            exp10 += 1
    for d in frac:
        if sig < 9:
            mant = mant * 10 + d - 48
            sig += mant != 0
            exp10 -= 1
    v = np.float32(mant)
    if mant:
        if exp10 > 0:
            v = v * _pow10_f32(min(exp10, 29))
        elif exp10 < 0:
            v = v / _pow10_f32(min(-exp10, 38))
    return float(-v if neg else v)


def _in_range(key, v):
    lo, lo_inc, hi, hi_inc, _ = RANGES[key]
    if (v < lo or (v == lo and not lo_inc)) or (v > hi or (v == hi and not hi_inc)):
        raise CommandError(ErrorCode.RANGE)
    return v


def parse_command(line):
    """Parse one host line (terminator removed) the way the rig does.

    Grammar and range checks only; state checks (code 5) are the rig's
    (:class:`bblab.rig.firmware.Firmware`).

    Parameters
    ----------
    line : bytes or str
        One line without its terminator (``\\n``, or ``\\r\\n``: the rig's line reader,
        :class:`bblab.rig.firmware.LineReader`, drops the ``\\r``; any byte left is
        part of the line).

    Returns
    -------
    Command

    Raises
    ------
    CommandError
        Code 1 unknown keyword (also an empty line), 2 bad argument, 3 out of range,
        4 longer than :data:`MAX_LINE`.

    Examples
    --------
    >>> c = parse_command("K 13.9198 3.2479 0.6386 -0.0069")
    >>> c.key, [round(v, 4) for v in c.args]
    ('K', [13.9198, 3.2479, 0.6386, -0.0069])
    >>> parse_command("REF 0.6")
    Traceback (most recent call last):
    ...
    bblab.rig.protocol.CommandError: ERR 3 out of range
    """
    if isinstance(line, str):
        line = line.encode("latin-1", "replace")
    if len(line) > MAX_LINE:
        raise CommandError(ErrorCode.TOO_LONG)
    tokens = line.split(b" ")
    word = tokens[0]
    if word not in _NARGS:
        raise CommandError(ErrorCode.UNKNOWN)
    args = tokens[1:]
    if len(args) != _NARGS[word]:
        raise CommandError(ErrorCode.BAD_ARG)
    key = word.decode("ascii")
    if word in _SUBKEYS:
        if args[0] not in _SUBKEYS[word]:
            raise CommandError(ErrorCode.BAD_ARG)
        key = f"{key} {args[0].decode('ascii')}"
        args = args[1:]
    if word == b"MODE":
        if args[0] not in (b"IDLE", b"CL", b"OL"):
            raise CommandError(ErrorCode.BAD_ARG)
        return Command(key, (args[0].decode("ascii"),))
    if key in INTEGER_KEYS:
        if not _INTEGER.match(args[0]):
            raise CommandError(ErrorCode.BAD_ARG)
        v = int(args[0])
        _in_range(key, v)
        return Command(key, (v,))
    vals = tuple(parse_number(a) for a in args)
    if key in RANGES:
        _in_range(key, vals[0])
    return Command(key, vals)


def version_line(keyword="VER"):
    """``"<keyword> proto=1 fw=1.0.0"``: the ``READY`` and ``VER`` lines (no newline).

    Examples
    --------
    >>> version_line("READY")
    'READY proto=1 fw=1.0.0'
    """
    return f"{keyword} proto={PROTOCOL_VERSION} fw={FIRMWARE_VERSION}"


# --- commands (host side: line builders) ----------------------------------------------------

def format_number(value, digits=7, max_decimals=9):
    """A number as the protocol writes it: fixed point, no exponent, no trailing zeros.

    Parameters
    ----------
    value : float
        Finite.
    digits : int
        Significant digits (7 ≈ a 32-bit float's precision; the AVR's ``double``).
    max_decimals : int
        At most this many decimals (a smaller magnitude rounds towards 0).

    Returns
    -------
    str

    Raises
    ------
    ValueError
        ``value`` not finite.

    Examples
    --------
    >>> format_number(13.9198), format_number(-0.0069), format_number(1.5e-3), format_number(2.0)
    ('13.9198', '-0.0069', '0.0015', '2')
    """
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"value = {value!r} is out of range; allowed: finite")
    if v == 0:
        return "0"
    decimals = min(max_decimals, max(0, digits - 1 - math.floor(math.log10(abs(v)))))
    s = f"{v:.{decimals}f}"
    if "." in s:
        s = s.rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _fit(prefix, values, digits=7):
    # keep every gain's relative precision as long as possible (fewer significant digits
    # for all); only when even that cannot fit, round off the tiniest decimals
    for dec in range(9, -1, -1):
        for d in range(digits, 0, -1):
            line = " ".join([prefix, *(format_number(v, d, dec) for v in values)])
            if len(line) <= MAX_LINE:
                return line
    raise ValueError(f"{prefix} {list(values)} does not fit in {MAX_LINE} characters")


def _check(key, value):
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{key} = {value!r} is out of range; allowed: finite")
    if key in INTEGER_KEYS and v != int(v):
        raise ValueError(f"{key} = {value!r} is not allowed; allowed: an integer")
    if key in RANGES:
        lo, lo_inc, hi, hi_inc, unit = RANGES[key]
        if (v < lo or (v == lo and not lo_inc)) or (v > hi or (v == hi and not hi_inc)):
            raise ValueError(f"{key} = {value!r} is out of range; allowed: {lo} {'≤' if lo_inc else '<'}"
                             f" value {'≤' if hi_inc else '<'} {hi} ({unit})")
    return v


def gains_line(K):
    """``K k1 k2 k3 k4`` (V/m, V·s/m, V/rad, V·s/rad), fitted into 40 characters.

    Parameters
    ----------
    K : sequence of 4 float

    Returns
    -------
    str

    Raises
    ------
    ValueError
        Not four finite numbers.

    Examples
    --------
    >>> gains_line([13.9198, 3.2479, 0.6386, -0.0069])
    'K 13.9198 3.2479 0.6386 -0.0069'
    """
    K = [float(k) for k in K]
    if len(K) != 4:
        raise ValueError(f"K has {len(K)} entries; allowed: 4 (x, x_dot, theta, theta_dot)")
    return _fit("K", [_check("K", k) for k in K])


def nbar_line(nbar):
    """``NBAR n`` (V/m).

    Examples
    --------
    >>> nbar_line(13.9198)
    'NBAR 13.9198'
    """
    return _fit("NBAR", [_check("NBAR", nbar)])


def ref_line(r):
    """``REF r`` (m from the beam centre, \\|r\\| ≤ 0.5).

    Examples
    --------
    >>> ref_line(0.05)
    'REF 0.05'
    """
    return _fit("REF", [_check("REF", r)])


def mode_line(mode):
    """``MODE m`` with m one of :data:`MODES`.

    Examples
    --------
    >>> mode_line("CL")
    'MODE CL'
    """
    if mode not in MODES:
        raise ValueError(f"mode = {mode!r} is not allowed; allowed: {list(MODES)}")
    return f"MODE {mode}"


def volt_line(v):
    """``VOLT v`` (V), the open-loop voltage.

    Examples
    --------
    >>> volt_line(-1.5)
    'VOLT -1.5'
    """
    return _fit("VOLT", [_check("VOLT", v)])


def lim_line(which, value):
    """``LIM V|TH|WDG|ECHO value`` (V, rad, ms, µs).

    Examples
    --------
    >>> lim_line("WDG", 250)
    'LIM WDG 250'
    """
    if which not in ("V", "TH", "WDG", "ECHO"):
        raise ValueError(f"limit = {which!r} is not allowed; allowed: ['V', 'TH', 'WDG', 'ECHO']")
    key = f"LIM {which}"
    if key in INTEGER_KEYS:
        return f"{key} {int(_check(key, value))}"
    return _fit(key, [_check(key, value)])


def cal_line(which, value):
    """``CAL TILT mv`` or ``CAL PING mm``.

    Examples
    --------
    >>> cal_line("TILT", 2400)
    'CAL TILT 2400'
    """
    if which not in ("TILT", "PING"):
        raise ValueError(f"calibration = {which!r} is not allowed; allowed: ['TILT', 'PING']")
    return f"CAL {which} {int(_check(f'CAL {which}', value))}"


def filt_line(alpha):
    """``FILT a``, the velocity filter coefficient (0 ≤ a < 1).

    Examples
    --------
    >>> filt_line(0.5)
    'FILT 0.5'
    """
    return _fit("FILT", [_check("FILT", alpha)])


def tel_line(n):
    """``TEL n``: a frame every n-th period (0 = off).

    Examples
    --------
    >>> tel_line(1)
    'TEL 1'
    """
    return f"TEL {int(_check('TEL', n))}"


# --- replies (host side) ---------------------------------------------------------------------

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


# --- conversions -----------------------------------------------------------------------------

ADC_MAX = 1023
"""Full-scale tilt ADC reading (10 bit)."""
VREF_MV = 5000.0
"""ADC reference (mV)."""
TILT_MV_PER_G = 2000.0
"""SCA100T-D02 sensitivity (mV/g)."""
SPEED_OF_SOUND_MM_PER_US = 0.344424
"""1130 ft/s (mm/µs), the PING datasheet's figure."""
ECHO_MIN_US = 115
"""Shortest valid PING echo (µs)."""
PWM_PER_VOLT = 255.0 / 12.0
"""PWM counts per volt (the report's 255/12)."""


def adc_to_angle(adc, cal_tilt_mv=2400.0):
    """Beam angle from a tilt ADC reading: asin((V − CAL_TILT)/2 V/g).

    Parameters
    ----------
    adc : int
        ADC counts (0 … 1023).
    cal_tilt_mv : float
        Sensor output when level (mV).

    Returns
    -------
    float
        θ (rad), clamped to ±π/2.

    Examples
    --------
    >>> round(adc_to_angle(512), 4)
    0.0512
    """
    v_mv = adc * VREF_MV / ADC_MAX
    s = (v_mv - cal_tilt_mv) / TILT_MV_PER_G
    return math.asin(-1.0 if s < -1.0 else min(s, 1.0))


def echo_to_position(echo_us, cal_ping_mm=500.0):
    """Spool position from a PING echo: x = echo·c/2 − CAL_PING.

    Parameters
    ----------
    echo_us : float
        Round-trip echo (µs).
    cal_ping_mm : float
        PING to beam centre (mm).

    Returns
    -------
    float
        x (m).

    Examples
    --------
    >>> round(echo_to_position(2903) * 1e3, 3)
    -0.069
    """
    return (echo_us * SPEED_OF_SOUND_MM_PER_US / 2.0 - cal_ping_mm) * 1e-3


def position_to_echo(x_m, cal_ping_mm=500.0):
    """The echo (µs, float) a spool at x (m) returns; the inverse of :func:`echo_to_position`.

    Examples
    --------
    >>> round(position_to_echo(0.0), 1)
    2903.4
    """
    return 2.0 * (x_m * 1e3 + cal_ping_mm) / SPEED_OF_SOUND_MM_PER_US


def echo_valid(echo_us, lim_echo_us=6000):
    """Whether an echo is a valid reading: 115 µs ≤ echo ≤ ``LIM ECHO`` (0 = none).

    Examples
    --------
    >>> echo_valid(2903), echo_valid(0), echo_valid(7000)
    (True, False, False)
    """
    return ECHO_MIN_US <= echo_us <= lim_echo_us


def pwm_duty(u_volts):
    """PWM duty and direction for a voltage: min(255, round(\\|u\\|·255/12)).

    Parameters
    ----------
    u_volts : float

    Returns
    -------
    (int, bool)
        Duty (0 … 255) and the direction pin (True for u < 0).

    Examples
    --------
    >>> pwm_duty(0.75), pwm_duty(-12.5)
    ((16, False), (255, True))
    """
    duty = _round_half_away(abs(u_volts) * PWM_PER_VOLT)
    return min(255, duty), u_volts < 0
