# rig/commands.py - protocol v1.2 host -> rig commands, the rig's side: grammar, ranges, error codes
"""Host → rig command lines of protocol v1.2 (``firmware/PROTOCOL.md``), as the rig reads them.

* :func:`parse_command` and :func:`parse_number`: the firmware's grammar, its ranges (checked
  on the number as written, exactly, and on the 32-bit float the rig keeps) and its number
  parsing, raising :class:`CommandError` with the reply code.
* Shared data: :data:`RANGES`, :data:`INTEGER_KEYS`, :data:`DEFAULTS`, :data:`MODES`,
  :data:`ESTIMATORS`, :data:`OBSERVER_SHAPES`, :data:`V12_KEYS`, :class:`ErrorCode` and
  :data:`ERR_TEXT`.

The host's side, the line builders, is :mod:`bblab.rig.command_lines`.
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from .link import MAX_LINE

__all__ = [
    "DEFAULTS",
    "ERR_TEXT",
    "ESTIMATORS",
    "INTEGER_KEYS",
    "MODES",
    "OBSERVER_SHAPES",
    "RANGES",
    "V12_KEYS",
    "Command",
    "CommandError",
    "ErrorCode",
    "outside",
    "parse_command",
    "parse_number",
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
"""Reply text of each code (code 5 carries ``not idle``, ``mode idle``, ``armed`` or
``no observer``)."""

MODES = ("IDLE", "CL", "OL")
"""Allowed ``MODE`` words."""
ESTIMATORS = ("FD", "OBS")
"""Allowed ``EST`` words (v1.2): filtered differences (the v1.0 loop) or the observer."""
INTEGRAL = ("OFF", "ON")
"""Allowed ``INT`` words (v1.2)."""

#: Shape of each observer matrix a ``OBS`` line sets one entry of (v1.2): rows, columns.
OBSERVER_SHAPES = {"PHI": (4, 4), "GAM": (4, 1), "L": (4, 2)}

#: Defaults after reset, SI where the command is SI (the firmware's reset state). The v1.2
#: keys: ``EST``, ``INT``, ``KI``, ``LIM I``; the observer's matrices are all zero.
DEFAULTS = {"K": (0.0, 0.0, 0.0, 0.0), "NBAR": 0.0, "REF": 0.0, "MODE": "IDLE", "VOLT": 0.0,
            "LIM V": 12.0, "LIM TH": 1.0, "LIM WDG": 250, "LIM ECHO": 6000,
            "CAL TILT": 2400, "CAL PING": 500, "FILT": 0.5, "TEL": 0,
            "EST": "FD", "INT": "OFF", "KI": 0.0, "LIM I": 3.0}

GAIN_LIMIT = 100_000.0
"""Bound of every gain-like number (K, NBAR, KI, the observer's entries): \\|v\\| ≤ 100 000."""

#: Allowed ranges: key -> (low, low inclusive, high, high inclusive, unit). Numbers are checked
#: as written (exactly, every digit) and as the 32-bit float the rig keeps.
RANGES = {
    "K": (-GAIN_LIMIT, True, GAIN_LIMIT, True, "V per state unit"),
    "NBAR": (-GAIN_LIMIT, True, GAIN_LIMIT, True, "V/m"),
    "REF": (-0.5, True, 0.5, True, "m"),
    "VOLT": (-12.0, True, 12.0, True, "V"),
    "LIM V": (0.0, False, 12.0, True, "V"),
    "LIM TH": (0.0, False, 1.5, True, "rad"),
    "LIM WDG": (20.0, True, 10000.0, True, "ms"),
    "LIM ECHO": (200.0, True, 18500.0, True, "us"),
    "CAL TILT": (0.0, True, 5000.0, True, "mV"),
    "CAL PING": (20.0, True, 3000.0, True, "mm"),
    "FILT": (0.0, True, 1.0, False, ""),
    "TEL": (0.0, True, 100.0, True, "periods"),
    "KI": (-GAIN_LIMIT, True, GAIN_LIMIT, True, "V/(m s)"),
    "LIM I": (0.0, False, 12.0, True, "V"),
    "OBS PHI": (-GAIN_LIMIT, True, GAIN_LIMIT, True, ""),
    "OBS GAM": (-GAIN_LIMIT, True, GAIN_LIMIT, True, "state unit per V"),
    "OBS L": (-GAIN_LIMIT, True, GAIN_LIMIT, True, "state unit per output unit"),
}

#: The keys protocol v1.2 added (a rig reporting no ``minor=`` ≥ 2 answers them ``ERR 1``).
V12_KEYS = frozenset({"CTRL", "EST", "INT", "KI", "LIM I", "OBS PHI", "OBS GAM", "OBS L"})

_NUMBER = re.compile(rb"[+-]?[0-9]+(?:\.[0-9]+)?\Z")
_INTEGER = re.compile(rb"[+-]?[0-9]+\Z")
INTEGER_KEYS = frozenset({"LIM WDG", "LIM ECHO", "CAL TILT", "CAL PING", "TEL"})
"""Commands whose argument is an integer, ``[+-]?[0-9]+`` (ms, µs, mV, mm, periods)."""
_PLAIN = (b"VER", b"HB", b"START", b"STOP", b"STAT", b"CTRL")
_ONE = (b"NBAR", b"REF", b"VOLT", b"FILT", b"KI")
_CHOICES = {b"MODE": MODES, b"EST": ESTIMATORS, b"INT": INTEGRAL}
_SUBKEYS = {b"LIM": (b"V", b"TH", b"I", b"WDG", b"ECHO"), b"CAL": (b"TILT", b"PING")}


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
        ``"K"``, ``"NBAR"``, ``"LIM V"``, ``"CAL TILT"``, ``"START"``, ``"OBS PHI"`` …
    args : tuple
        The values: floats, an int for the integer commands, a word for ``MODE``, ``EST``
        and ``INT``; for ``OBS`` the indices (ints) and then the value.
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

    The value is what the firmware computes in 32-bit floats (``number.h``): the first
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


def outside(key, value):
    """Whether ``value`` breaks :data:`RANGES` ``[key]``, each bound inclusive or not as the
    table says.

    Parameters
    ----------
    key : str
    value : float or fractions.Fraction
        Compared exactly (a Fraction: the number as written).

    Examples
    --------
    >>> from fractions import Fraction
    >>> outside("LIM V", 12.0), outside("LIM V", Fraction("12.0000000000000000001"))
    (False, True)
    """
    lo, lo_inc, hi, hi_inc, _ = RANGES[key]
    lo, hi = Fraction(lo), Fraction(hi)
    v = Fraction(value)
    return (v < lo or (v == lo and not lo_inc)) or (v > hi or (v == hi and not hi_inc))


def _number_in_range(key, token):
    # the rig's value, refused (code 3) unless both the number as written and the float the
    # rig keeps are within RANGES[key]
    v = parse_number(token)
    written = Fraction(token.decode("ascii"))
    if outside(key, written) or outside(key, v):
        raise CommandError(ErrorCode.RANGE)
    return v


def _index(token, n):
    # an OBS index: an integer (code 2 otherwise), 0 <= i < n (code 3 otherwise)
    if not _INTEGER.match(token):
        raise CommandError(ErrorCode.BAD_ARG)
    i = int(token)
    return i, (0 <= i < n)


def _parse_obs(args):
    if not args or args[0] not in (b"PHI", b"GAM", b"L"):
        raise CommandError(ErrorCode.BAD_ARG)
    name = args[0].decode("ascii")
    rows, cols = OBSERVER_SHAPES[name]
    shape = (rows,) if cols == 1 else (rows, cols)
    if len(args) != 2 + len(shape):
        raise CommandError(ErrorCode.BAD_ARG)
    idx = [_index(t, n) for t, n in zip(args[1:-1], shape)]    # syntax first, in order
    key = f"OBS {name}"
    v = parse_number(args[-1])
    if not all(ok for _, ok in idx):
        raise CommandError(ErrorCode.RANGE)
    v = _number_in_range(key, args[-1])
    return Command(key, (*(i for i, _ in idx), v))


def parse_command(line):
    """Parse one host line (terminator removed) the way the rig does.

    Grammar and range checks only; state checks (code 5) are the rig's
    (:class:`bblab.rig.firmware.Core`). Among several faults of one line the first in this
    order decides: too long (4), unknown keyword (1), wrong word count or an unknown
    sub-keyword (2), a word that is not a number of its kind (2, every word checked before
    any range), out of range (3).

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
    >>> parse_command("OBS L 3 1 91.91216")
    Command(key='OBS L', args=(3, 1, 91.91216278076172))
    >>> parse_command("LIM V 12.0000000000000000001")
    Traceback (most recent call last):
    ...
    bblab.rig.commands.CommandError: ERR 3 out of range
    """
    if isinstance(line, str):
        line = line.encode("latin-1", "replace")
    if len(line) > MAX_LINE:
        raise CommandError(ErrorCode.TOO_LONG)
    word, *args = line.split(b" ")
    if word in _PLAIN:
        if args:
            raise CommandError(ErrorCode.BAD_ARG)
        return Command(word.decode("ascii"))
    if word == b"K" or word in _ONE:
        n = 4 if word == b"K" else 1
        key = word.decode("ascii")
        if len(args) != n:
            raise CommandError(ErrorCode.BAD_ARG)
        for a in args:
            parse_number(a)
        return Command(key, tuple(_number_in_range(key, a) for a in args))
    if word == b"TEL":
        if len(args) != 1:
            raise CommandError(ErrorCode.BAD_ARG)
        return Command("TEL", (_integer_in_range("TEL", args[0]),))
    if word in _CHOICES:
        words = _CHOICES[word]
        if len(args) != 1 or args[0].decode("latin-1") not in words:
            raise CommandError(ErrorCode.BAD_ARG)
        return Command(word.decode("ascii"), (args[0].decode("ascii"),))
    if word in _SUBKEYS:
        if len(args) != 2 or args[0] not in _SUBKEYS[word]:
            raise CommandError(ErrorCode.BAD_ARG)
        key = f"{word.decode('ascii')} {args[0].decode('ascii')}"
        if key in INTEGER_KEYS:
            return Command(key, (_integer_in_range(key, args[1]),))
        return Command(key, (_number_in_range(key, args[1]),))
    if word == b"OBS":
        return _parse_obs(args)
    raise CommandError(ErrorCode.UNKNOWN)


def _integer_in_range(key, token):
    if not _INTEGER.match(token):
        raise CommandError(ErrorCode.BAD_ARG)
    v = int(token)
    if outside(key, v):
        raise CommandError(ErrorCode.RANGE)
    return v
