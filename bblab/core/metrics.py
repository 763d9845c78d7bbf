# metrics.py - step-response metrics (%OS, 2% settling, rise time, steady-state error, peak |u|)
"""Step-response metrics that agree with :func:`control.step_info`.

:func:`step_metrics` measures one response and calls ``control.step_info`` for the
overshoot, settling time and rise time, so the two agree by construction on the same
data; :func:`batch_step_metrics` is the same computation vectorised over many
responses (a Monte-Carlo batch), and ``tests/test_metrics.py`` checks it against
``control.step_info`` row by row.

Conventions (the same for both functions)
-----------------------------------------
* A step runs from ``y0 = y[0]`` to the reference ``r_final``; the metrics are those of
  ``y - y0`` (``control.step_info`` assumes the response starts at 0; for ``y0 = 0``
  nothing changes).
* Overshoot, settling and rise time are taken relative to the response's own final
  value (the last sample, as ``control.step_info`` does for time-series data), so a
  loop with a steady-state error still has a settling time.
* ``steady_state_error = (y_final - r_final) / (r_final - y0)``, a signed fraction of
  the step: negative when the response stops short. This is how the report signs its
  experimental "-16 % steady-state error".
* ``settled`` is True when the last 10 % of the record stays inside the band around
  the *reference*: the loop reached where it was asked to go.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["StepMetrics", "batch_step_metrics", "step_metrics"]


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response.

    Attributes
    ----------
    overshoot_pct : float
        Percent overshoot relative to the final value (%).
    settling_time_s : float
        Time after which the response stays within the band of its final value (s).
    rise_time_s : float
        10 %–90 % rise time (s).
    steady_state_error : float
        (y_final − r_final)/(r_final − y0), a signed fraction of the step (1).
    peak_control_V : float
        max |u| (V); NaN when no control signal was given.
    final_value : float
        The response's final value y_final (units of y).
    peak_time_s : float
        Time of the largest |y − y0| (s), as ``control.step_info``'s ``PeakTime``.
    settled : bool
        The last 10 % of the record stays within the band around ``r_final``.
    band : float
        The settling band as a fraction of the step (1).
    """

    overshoot_pct: float
    settling_time_s: float
    rise_time_s: float
    steady_state_error: float
    peak_control_V: float
    final_value: float
    peak_time_s: float
    settled: bool
    band: float = 0.02

    def to_dict(self):
        """The metrics as a plain dict of floats (and ``settled`` as bool)."""
        d = asdict(self)
        return {k: (bool(v) if k == "settled" else float(v)) for k, v in d.items()}


def _check_inputs(t, y, r_final, band):
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t has shape {t.shape}; allowed: a 1-D array of at least 2 times (s)")
    if y.shape[-1] != t.size:
        raise ValueError(f"y has {y.shape[-1]} samples but t has {t.size}; they must match")
    if not (0 < band < 1):
        raise ValueError(f"band = {band!r} is out of range; allowed: 0 < band < 1 (fraction)")
    if not np.isfinite(r_final).all():
        raise ValueError(f"r_final = {r_final!r} is out of range; allowed: finite")
    return t, y


def step_metrics(t, y, r_final, u=None, band=0.02, *, y0=None):
    """Step metrics of one response, agreeing with ``control.step_info``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time points (s), increasing.
    y : array_like, shape (N,)
        The response (e.g. spool position, m).
    r_final : float
        The reference the step goes to (units of y).
    u : array_like, shape (N,), optional
        The control signal (V); gives ``peak_control_V``.
    band : float
        Settling band as a fraction of the step (default 0.02, the 2 % band).
    y0 : float, optional
        Start of the step (default ``y[0]``).

    Returns
    -------
    StepMetrics
        All fields NaN (and ``settled`` False) when y is not finite (a diverged run).

    Raises
    ------
    ValueError
        Mismatched lengths, a band outside (0, 1), or a zero-size step.

    Examples
    --------
    >>> import control, numpy as np
    >>> t = np.linspace(0, 20, 20001)
    >>> y = control.step_response(control.tf([1], [1, 1, 1]), t).outputs
    >>> m = step_metrics(t, y, 1.0)
    >>> round(m.overshoot_pct, 2), round(m.settling_time_s, 2)
    (16.3, 8.08)
    """
    t, y = _check_inputs(t, y, r_final, band)
    y = y.reshape(-1)
    y0 = float(y[0]) if y0 is None else float(y0)
    step = float(r_final) - y0
    if step == 0.0:
        raise ValueError(
            f"r_final = {r_final!r} equals the initial value; the step size must be non-zero"
        )
    peak_u = float(np.max(np.abs(u))) if u is not None else float("nan")
    if not np.isfinite(y).all():
        nan = float("nan")
        return StepMetrics(nan, nan, nan, nan, peak_u, nan, nan, False, band)
    yy = y - y0
    yfinal = float(yy[-1])
    if yfinal == 0.0:
        # step_info treats a zero final value as "not given"; nothing moved.
        nan = float("nan")
        return StepMetrics(nan, nan, nan, -1.0, peak_u, y0, nan, False, band)
    import control  # here: the batch metrics and importing this module need numpy only

    info = control.step_info(yy, t, final_output=yfinal, SettlingTimeThreshold=band)
    tail = y[int(0.9 * (y.size - 1)) :]
    settled = bool(np.all(np.abs(tail - r_final) <= band * abs(step)))
    return StepMetrics(
        overshoot_pct=float(info["Overshoot"]),
        settling_time_s=float(info["SettlingTime"]),
        rise_time_s=float(info["RiseTime"]),
        steady_state_error=(yfinal - step) / step,
        peak_control_V=peak_u,
        final_value=yfinal + y0,
        peak_time_s=float(info["PeakTime"]),
        settled=settled,
        band=band,
    )


#: Elements of y (rows × samples) that :func:`batch_step_metrics` handles at a time: its
#: temporaries stay near a megabyte, whatever the size of the batch (twice 1 << 13: a 1,000-run
#: batch 2 ms faster, its memory peak unchanged).
_BLOCK_ELEMENTS = 1 << 14


def batch_step_metrics(t, y, r_final, u=None, band=0.02, *, y0=None, peak_control=None,
                       exclude=None):
    """:func:`step_metrics` for many responses at once (vectorised, same conventions).

    The rows are measured a block at a time, so the memory beyond ``y`` itself stays small
    (about a megabyte) for a batch of any size.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time points (s).
    y : array_like, shape (n, N)
        n responses.
    r_final : float or array_like, shape (n,)
        The reference each step goes to.
    u : array_like, shape (n, N), optional
        Control signals (V).
    band : float
        Settling band, fraction of the step.
    y0 : float or array_like, shape (n,), optional
        Start of each step (default ``y[:, 0]``).
    peak_control : array_like, shape (n,), optional
        max |u| of each row (V), when the signals themselves were not kept (instead of ``u``).
    exclude : array_like of bool, shape (n,), optional
        Rows measured as if their response were not finite (a spool that left the beam):
        NaN, ``settled`` False; their ``peak_control_V`` is kept.

    Returns
    -------
    dict of numpy.ndarray
        Keys as the fields of :class:`StepMetrics`, each of shape (n,); rows whose
        response is not finite are NaN (``settled`` False).

    Raises
    ------
    ValueError
        Mismatched shapes or a band outside (0, 1).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 1, 101)
    >>> y = np.vstack([1 - np.exp(-10 * t), 2 * (1 - np.exp(-5 * t))])
    >>> m = batch_step_metrics(t, y, [1.0, 2.0])
    >>> np.round(m["settling_time_s"], 2).tolist()
    [0.4, 0.73]
    """
    t, y = _check_inputs(t, y, np.asarray(r_final, dtype=float), band)
    y = np.atleast_2d(y)
    n, N = y.shape
    r = np.broadcast_to(np.asarray(r_final, dtype=float), (n,))
    y0 = y[:, 0] if y0 is None else np.broadcast_to(np.asarray(y0, dtype=float), (n,))
    if peak_control is not None:
        peak_u = np.broadcast_to(np.asarray(peak_control, dtype=float), (n,)).copy()
    elif u is not None:
        peak_u = np.max(np.abs(np.atleast_2d(u)), axis=1).astype(float)
    else:
        peak_u = np.full(n, np.nan)
    keys = ("overshoot_pct", "settling_time_s", "rise_time_s", "steady_state_error",
            "final_value", "peak_time_s")
    out = {k: np.full(n, np.nan) for k in keys}
    settled = np.zeros(n, dtype=bool)
    skip = None if exclude is None else np.broadcast_to(np.asarray(exclude, dtype=bool), (n,))
    rows = max(1, _BLOCK_ELEMENTS // N)
    for i in range(0, n, rows):
        sl = slice(i, min(n, i + rows))
        block = _block_metrics(t, y[sl], r[sl], y0[sl], band,
                               None if skip is None else skip[sl])
        for k in keys:
            out[k][sl] = block[k]
        settled[sl] = block["settled"]
    return {
        "overshoot_pct": out["overshoot_pct"],
        "settling_time_s": out["settling_time_s"],
        "rise_time_s": out["rise_time_s"],
        "steady_state_error": out["steady_state_error"],
        "peak_control_V": peak_u,
        "final_value": out["final_value"],
        "peak_time_s": out["peak_time_s"],
        "settled": settled,
        "band": np.full(n, float(band)),
    }


def _block_metrics(t, y, r, y0, band, skip):
    """The metrics of a block of rows (see :func:`batch_step_metrics`)."""
    n, N = y.shape
    step = r - y0
    ok = np.isfinite(y).all(axis=1) & (step != 0)
    if skip is not None:
        ok &= ~skip
    yy = y - y0[:, None]
    yy[~ok] = 0.0
    inf = yy[:, -1].copy()
    ok &= inf != 0
    inf_safe = np.where(ok, inf, 1.0)
    sgn = np.sign(inf_safe)
    # ys = sgn·yy: the response turned positive (as step_info)
    ys = yy
    ys *= sgn[:, None]
    ainf = np.abs(inf_safe)
    # rise time: first crossings of 10 % and 90 % of the final value (as step_info)
    lo = np.argmax(ys >= 0.1 * ainf[:, None], axis=1)
    hi = np.argmax(ys >= 0.9 * ainf[:, None], axis=1)
    rise = t[hi] - t[lo]
    # overshoot and peak time
    y_os = ys.max(axis=1)
    peak_time = t[np.argmax(np.abs(ys), axis=1)]
    dy = np.abs(y_os) - ainf
    overshoot = np.where(dy > 0, np.abs(100.0 * dy / inf_safe), 0.0)
    # settling: one past the last sample outside the band, |yy/inf − 1| >= band
    ys /= ainf[:, None]
    ys -= 1.0
    np.abs(ys, out=ys)
    outside = ys >= band
    last_out = np.where(outside.any(axis=1), N - 1 - np.argmax(outside[:, ::-1], axis=1), -1)
    settled_idx = last_out + 1
    settling = np.where(settled_idx < N, t[np.minimum(settled_idx, N - 1)], np.nan)
    tail = y[:, int(0.9 * (N - 1)) :]
    with np.errstate(invalid="ignore"):
        settled = np.all(np.abs(tail - r[:, None]) <= band * np.abs(step)[:, None], axis=1)
    nan = np.nan
    step_safe = np.where(ok, step, 1.0)
    return {
        "overshoot_pct": np.where(ok, overshoot, nan),
        "settling_time_s": np.where(ok, settling, nan),
        "rise_time_s": np.where(ok, rise, nan),
        "steady_state_error": np.where(ok, (inf - step_safe) / step_safe, nan),
        "final_value": np.where(ok, inf + y0, nan),
        "peak_time_s": np.where(ok, peak_time, nan),
        "settled": ok & settled,
    }
