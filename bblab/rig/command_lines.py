# rig/command_lines.py - protocol v1.2 host -> rig commands, the host's side: the line builders
"""The host's side of the command lines of protocol v1.2 (``firmware/PROTOCOL.md``).

:func:`format_number` writes a number as the protocol reads it (fixed point, no exponent),
and the builders make one line each, checked against the command's range first (a clear
``ValueError`` naming the field, its value and the allowed range, before anything is sent):
:func:`gains_line`, :func:`nbar_line`, :func:`ref_line`, :func:`mode_line`,
:func:`volt_line`, :func:`lim_line`, :func:`cal_line`, :func:`filt_line`, :func:`tel_line`;
v1.2: :func:`ki_line`, :func:`est_line`, :func:`int_line`, :func:`obs_line` and
:func:`observer_lines` (the 28 lines of a discrete observer's Φ, Γ and L).

The rig's side, the grammar and ranges, is :mod:`bblab.rig.commands`.
"""

from __future__ import annotations

import math

import numpy as np

from .commands import ESTIMATORS, INTEGER_KEYS, MODES, OBSERVER_SHAPES, RANGES, outside
from .link import MAX_LINE

__all__ = [
    "cal_line",
    "est_line",
    "filt_line",
    "format_number",
    "gains_line",
    "int_line",
    "ki_line",
    "lim_line",
    "mode_line",
    "nbar_line",
    "obs_line",
    "observer_lines",
    "ref_line",
    "tel_line",
    "volt_line",
]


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


def _check(key, value, label=None):
    # the value as a float, or a ValueError naming the field (label, default the key), its
    # value and the allowed range
    label = key if label is None else label
    v = float(value)
    shown = value if isinstance(value, (int, str)) else v
    if not math.isfinite(v):
        raise ValueError(f"{label} = {shown!r} is out of range; allowed: finite")
    if key in INTEGER_KEYS and v != int(v):
        raise ValueError(f"{label} = {shown!r} is not allowed; allowed: an integer")
    if key in RANGES and outside(key, v):
        lo, lo_inc, hi, hi_inc, unit = RANGES[key]
        raise ValueError(f"{label} = {shown!r} is out of range; allowed: {lo:g} "
                         f"{'≤' if lo_inc else '<'} value {'≤' if hi_inc else '<'} {hi:g}"
                         + (f" ({unit})" if unit else ""))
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
    """``LIM V|TH|WDG|ECHO|I value`` (V, rad, ms, µs, V; ``I``, the integral term's bound, is v1.2).

    Examples
    --------
    >>> lim_line("WDG", 250)
    'LIM WDG 250'
    """
    if which not in ("V", "TH", "WDG", "ECHO", "I"):
        raise ValueError(f"limit = {which!r} is not allowed; allowed: ['V', 'TH', 'WDG', 'ECHO', "
                         "'I']")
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


# --- v1.2: controller modes ---------------------------------------------------------------------

def ki_line(ki):
    """``KI ki``: the integral gain (V per m·s; \\|ki\\| ≤ 100 000), v1.2.

    Examples
    --------
    >>> ki_line(12.5)
    'KI 12.5'
    """
    return _line("KI", ki)


def est_line(estimator):
    """``EST FD`` (filtered differences, the v1.0 loop) or ``EST OBS`` (the observer), v1.2.

    Examples
    --------
    >>> est_line("OBS")
    'EST OBS'
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator = {estimator!r} is not allowed; allowed: {list(ESTIMATORS)}")
    return f"EST {estimator}"


def int_line(on):
    """``INT ON`` or ``INT OFF``: integral action, v1.2.

    Examples
    --------
    >>> int_line(True)
    'INT ON'
    """
    return "INT ON" if on else "INT OFF"


def obs_line(name, index, value):
    """``OBS PHI i j v``, ``OBS GAM i v`` or ``OBS L i j v``: one entry of the observer, v1.2.

    The value is written with up to 9 significant digits, the rig's precision, as far as the
    40-character line allows; one too small for the line's decimals (\\|v\\| below about
    1e-27) is written rounded to the decimals that fit, down to 0.

    Parameters
    ----------
    name : {"PHI", "GAM", "L"}
    index : int or tuple of int
        The row (``GAM``) or (row, column).
    value : float

    Raises
    ------
    ValueError
        An unknown matrix, an index outside it, or a value out of range.

    Examples
    --------
    >>> obs_line("PHI", (0, 3), 2.266119e-07)
    'OBS PHI 0 3 0.0000002266119'
    >>> obs_line("GAM", 0, 3.7e-32), obs_line("L", (0, 1), -2.5e-26)
    ('OBS GAM 0 0', 'OBS L 0 1 -0.000000000000000000000000025')
    """
    if name not in OBSERVER_SHAPES:
        raise ValueError(f"matrix = {name!r} is not allowed; allowed: {list(OBSERVER_SHAPES)}")
    rows, cols = OBSERVER_SHAPES[name]
    idx = tuple(int(i) for i in np.atleast_1d(index))
    shape = (rows,) if cols == 1 else (rows, cols)
    if len(idx) != len(shape) or not all(0 <= i < n for i, n in zip(idx, shape)):
        raise ValueError(f"OBS {name} index = {index!r} is out of range; allowed: "
                         f"{' x '.join(str(n) for n in shape)} entries from 0")
    key = f"OBS {name}"
    prefix = " ".join([key, *map(str, idx)])
    v = _check(key, value, prefix)
    for d in range(9, 0, -1):
        line = f"{prefix} {format_number(v, d, 38)}"
        if len(line) <= MAX_LINE:
            return line
    # too small to write in fixed point within the line: the decimals that fit, so that a
    # value below about 1e-27 goes as 0 (the rig then skips the product)
    room = MAX_LINE - len(prefix) - 3 - (v < 0)
    return f"{prefix} {format_number(v, 9, room)}"


def observer_lines(Phi, Gamma, L):
    """The 28 ``OBS`` lines that load a discrete observer: every entry of Φ (4×4), Γ (4) and
    L (4×2), zeros included, so that nothing is left from an earlier one.

    Parameters
    ----------
    Phi : array_like, shape (4, 4)
        State transition over one period (the ZOH plant at 100 Hz).
    Gamma : array_like, shape (4,) or (4, 1)
        Input matrix over one period (per V).
    L : array_like, shape (4, 2)
        Current-estimator gain on (x, θ) errors.

    Returns
    -------
    list of str

    Raises
    ------
    ValueError
        A wrong shape, a non-finite entry or one out of range (\\|v\\| ≤ 100 000).

    Examples
    --------
    >>> lines = observer_lines(np.eye(4), np.zeros(4), np.zeros((4, 2)))
    >>> len(lines), lines[0], lines[4]
    (28, 'OBS PHI 0 0 1', 'OBS GAM 0 0')
    """
    mats = {"PHI": np.asarray(Phi, dtype=float), "GAM": np.asarray(Gamma, dtype=float).reshape(-1),
            "L": np.asarray(L, dtype=float)}
    for name, m in mats.items():
        rows, cols = OBSERVER_SHAPES[name]
        want = (rows,) if cols == 1 else (rows, cols)
        if m.shape != want:
            raise ValueError(f"{name} has shape {m.shape}; allowed: {want}")
    out = []
    for i in range(4):
        out += [obs_line("PHI", (i, j), mats["PHI"][i, j]) for j in range(4)]
        out.append(obs_line("GAM", i, mats["GAM"][i]))
        out += [obs_line("L", (i, j), mats["L"][i, j]) for j in range(2)]
    return out
