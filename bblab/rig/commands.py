# rig/commands.py - protocol v1 host -> rig commands: grammar, ranges and error codes, both sides
"""Host → rig command lines of protocol v1 (``firmware/PROTOCOL.md``), both sides.

* Rig side: :func:`parse_command` and :func:`parse_number` (the firmware's grammar,
  ranges and 32-bit number parsing, raising :class:`CommandError` with the reply code).
* Host side: :func:`format_number` and the line builders :func:`gains_line`,
  :func:`nbar_line`, :func:`ref_line`, :func:`mode_line`, :func:`volt_line`,
  :func:`lim_line`, :func:`cal_line`, :func:`filt_line`, :func:`tel_line`.
* Shared data: :data:`RANGES`, :data:`INTEGER_KEYS`, :data:`DEFAULTS`, :data:`MODES`,
  :class:`ErrorCode` and :data:`ERR_TEXT`.
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass

import numpy as np

from .link import MAX_LINE

__all__ = [
    "DEFAULTS",
    "ERR_TEXT",
    "INTEGER_KEYS",
    "MODES",
    "RANGES",
    "Command",
    "CommandError",
    "ErrorCode",
    "cal_line",
    "filt_line",
    "format_number",
    "gains_line",
    "lim_line",
    "mode_line",
    "nbar_line",
    "parse_command",
    "parse_number",
    "ref_line",
    "tel_line",
    "volt_line",
]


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


def _outside(key, v):
    # whether v breaks RANGES[key], each bound inclusive or not as the table says
    lo, lo_inc, hi, hi_inc, _ = RANGES[key]
    return (v < lo or (v == lo and not lo_inc)) or (v > hi or (v == hi and not hi_inc))


def _in_range(key, v):
    if _outside(key, v):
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
    bblab.rig.commands.CommandError: ERR 3 out of range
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
    if key in RANGES and _outside(key, v):
        lo, lo_inc, hi, hi_inc, unit = RANGES[key]
        raise ValueError(f"{key} = {value!r} is out of range; allowed: {lo} {'≤' if lo_inc else '<'}"
                         f" value {'≤' if hi_inc else '<'} {hi} ({unit})")
    return v


def _line(key, value):
    # "<key> <value>" for a one-value command: an integer key's value as an int, any other
    # fitted into MAX_LINE; the value checked against the command's range first
    v = _check(key, value)
    if key in INTEGER_KEYS:
        return f"{key} {int(v)}"
    return _fit(key, [v])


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
    return _line("NBAR", nbar)


def ref_line(r):
    """``REF r`` (m from the beam centre, \\|r\\| ≤ 0.5).

    Examples
    --------
    >>> ref_line(0.05)
    'REF 0.05'
    """
    return _line("REF", r)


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
    return _line("VOLT", v)


def lim_line(which, value):
    """``LIM V|TH|WDG|ECHO value`` (V, rad, ms, µs).

    Examples
    --------
    >>> lim_line("WDG", 250)
    'LIM WDG 250'
    """
    if which not in ("V", "TH", "WDG", "ECHO"):
        raise ValueError(f"limit = {which!r} is not allowed; allowed: ['V', 'TH', 'WDG', 'ECHO']")
    return _line(f"LIM {which}", value)


def cal_line(which, value):
    """``CAL TILT mv`` or ``CAL PING mm``.

    Examples
    --------
    >>> cal_line("TILT", 2400)
    'CAL TILT 2400'
    """
    if which not in ("TILT", "PING"):
        raise ValueError(f"calibration = {which!r} is not allowed; allowed: ['TILT', 'PING']")
    return _line(f"CAL {which}", value)


def filt_line(alpha):
    """``FILT a``, the velocity filter coefficient (0 ≤ a < 1).

    Examples
    --------
    >>> filt_line(0.5)
    'FILT 0.5'
    """
    return _line("FILT", alpha)


def tel_line(n):
    """``TEL n``: a frame every n-th period (0 = off).

    Examples
    --------
    >>> tel_line(1)
    'TEL 1'
    """
    return _line("TEL", n)
