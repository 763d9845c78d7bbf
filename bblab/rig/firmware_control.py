# rig/firmware_control.py - the firmware's signal path: sensor counts, estimator, control law, PWM
"""The firmware's signal path in Python: ``convert.h`` and ``controller.h``.

Part of the port of the firmware core (:mod:`bblab.rig.firmware`): sensor counts to SI
(:func:`tilt_angle`, :func:`echo_to_x`), the state estimate by filtered differences (the v1.0
loop) or by the v1.2 discrete observer, the state-feedback law, integral action with its
clamp, the PWM mapping and the wire's rounding. Arithmetic is in 32-bit floats
(``numpy.float32``) in the C++ order, so the port and the compiled core agree to the bit.
``asinf`` comes from the C library when ctypes finds one, else from ``math.asin`` rounded to
32 bits.

* :class:`Estimator`: ``update`` (filtered differences), ``predict``/``observe``/``applied``
  (the observer, current form).
* :class:`ObserverGains`: Φ, Γ and L as the rig keeps them (which entries are 0 or 1).
* :func:`control_law`, :func:`integrate`, :func:`pwm_duty`, :func:`applied_voltage`,
  :func:`round_i16`.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math

import numpy as np

__all__ = [
    "Estimator",
    "ObserverGains",
    "applied_voltage",
    "control_law",
    "echo_to_x",
    "f32",
    "integrate",
    "pwm_duty",
    "round_i16",
    "tilt_angle",
]

f32 = np.float32
_ADC_MV_PER_COUNT = f32(5000.0) / f32(1023.0)
_TILT_PER_MV = f32(1.0) / f32(2000.0)
_PING_M_PER_US = f32(0.344424e-3) / f32(2.0)
_PWM_PER_VOLT = f32(255.0) / f32(12.0)
_VOLT_PER_PWM = f32(12.0) / f32(255.0)
_PERIOD_HZ = f32(100.0)
_HALF = f32(0.5)
_ZERO = f32(0.0)


def _load_asinf():
    name = ctypes.util.find_library("m")
    if name:
        try:
            fn = ctypes.CDLL(name).asinf
            fn.restype, fn.argtypes = ctypes.c_float, [ctypes.c_float]
            return lambda s: f32(fn(float(s)))
        except (OSError, AttributeError):  # pragma: no cover - platform without libm
            pass
    return lambda s: f32(math.asin(float(s)))  # pragma: no cover


_asinf = _load_asinf()



def tilt_angle(adc, level_mv):
    """Beam angle (rad, float32) from ADC counts: asin(clamp((V − level)/2000 mV, −1, 1)).

    Examples
    --------
    >>> round(float(tilt_angle(491, f32(2400))), 6)
    -9.8e-05
    """
    s = (f32(adc) * _ADC_MV_PER_COUNT - f32(level_mv)) * _TILT_PER_MV
    s = f32(1.0) if s > 1.0 else f32(-1.0) if s < -1.0 else s
    return _asinf(s)


def echo_to_x(echo_us, ping_to_centre_m):
    """Spool position (m, float32) from a PING echo (µs): echo·c/2 − CAL_PING.

    Examples
    --------
    >>> round(float(echo_to_x(2903, f32(500) * f32(1e-3))), 6)
    -6.9e-05
    """
    return f32(echo_us) * _PING_M_PER_US - f32(ping_to_centre_m)


def round_i16(v):
    """Round to nearest, halves away from zero, clamp to int16; NaN → 0 (as ``round_i16``).

    Examples
    --------
    >>> round_i16(f32(2.5)), round_i16(f32(-2.5)), round_i16(f32(1e6)), round_i16(f32("nan"))
    (3, -3, 32767, 0)
    """
    if math.isnan(v):
        return 0
    if v >= 32767.0:
        return 32767
    if v <= -32768.0:
        return -32768
    t = int(v)
    frac = v - f32(t)
    if frac >= _HALF:
        t += 1
    elif frac <= -_HALF:
        t -= 1
    return max(-32768, min(32767, t))


def pwm_duty(u):
    """PWM duty min(255, round(\\|u\\|·255/12)), halves up; NaN → 0.

    Examples
    --------
    >>> pwm_duty(f32(0.75)), pwm_duty(f32(-6.0)), pwm_duty(f32(20.0))
    (16, 128, 255)
    """
    a = abs(f32(u)) * _PWM_PER_VOLT
    if not a < 254.5:
        return 0 if math.isnan(a) else 255
    t = int(a)
    return t + 1 if a - f32(t) >= _HALF else t


def applied_voltage(duty, reverse):
    """The voltage a PWM duty applies, ±duty·12/255 (V, float32): the observer's input.

    Examples
    --------
    >>> round(float(applied_voltage(255, True)), 6)
    -12.0
    """
    ua = f32(duty) * _VOLT_PER_PWM
    return -ua if reverse else ua


class ObserverGains:
    """The observer's Φ (4×4), Γ (4) and L (4×2) as the rig keeps them (``ObserverGains``).

    All zero after reset; :meth:`set` changes one entry (``OBS PHI/GAM/L``). Products with an
    entry that is 0 are skipped and with one that is 1 are not multiplied, as on the rig.

    Examples
    --------
    >>> g = ObserverGains()
    >>> g.loaded()
    False
    >>> g.set("L", (3, 1), 91.9); g.loaded()
    True
    """

    def __init__(self):
        self.phi = [[_ZERO] * 4 for _ in range(4)]
        self.gam = [_ZERO] * 4
        self.l = [[_ZERO] * 2 for _ in range(4)]  # noqa: E741 - the observer gain's name

    def set(self, name, index, value):
        """Set entry ``index`` (row, or (row, col)) of ``"PHI"``, ``"GAM"`` or ``"L"``."""
        v = f32(value)
        if name == "PHI":
            self.phi[index[0]][index[1]] = v
        elif name == "GAM":
            self.gam[index if isinstance(index, int) else index[0]] = v
        else:
            self.l[index[0]][index[1]] = v

    def loaded(self):
        """Whether some entry of L is nonzero (``START`` with ``EST OBS`` needs one)."""
        return any(v != 0.0 for row in self.l for v in row)

    def matrices(self):
        """``(Phi, Gamma, L)`` as float64 arrays (what the rig holds, for hosts and tests)."""
        return (np.array(self.phi, dtype=float), np.array(self.gam, dtype=float),
                np.array(self.l, dtype=float))


class Estimator:
    """The state estimate x̂ = (x, ẋ, θ, θ̇) (``controller.h``), in m, m/s, rad, rad/s.

    Filtered differences (:meth:`update`, ``EST FD``): positions as measured, velocities
    v_k = α·v_{k−1} + (1 − α)·(p_k − p_{k−1})/T, v = 0 on the first update after
    :meth:`restart`. The observer (:meth:`observe`, ``EST OBS``), current form:
    x̄_k = Φ x̂_{k−1} + Γ u_{k−1} (:meth:`predict`), then x̂_k = x̄_k + L (y_k − C x̄_k),
    y = (x, θ); on the first update after :meth:`restart`, x̂ = (x_m, 0, θ_m, 0).

    Examples
    --------
    >>> e = Estimator()
    >>> for p in (0.0, 0.01, 0.02):
    ...     e.update(f32(p), f32(0.0), f32(0.5))
    >>> round(float(e.xd), 4)
    0.75
    """

    def __init__(self):
        self.restart()

    def restart(self):
        """The next update starts afresh."""
        self._fresh = True
        self._predicted = False
        self.x = self.xd = self.th = self.thd = _ZERO
        self._xb = [_ZERO] * 4
        self._u_prev = _ZERO

    def update(self, x_m, th_m, alpha):
        """One period of filtered differences with measured x (m), θ (rad) and α."""
        if self._fresh:
            self.xd = self.thd = _ZERO
            self._fresh = False
        else:
            b = (f32(1.0) - alpha) * _PERIOD_HZ
            self.xd = alpha * self.xd + b * (x_m - self.x)
            self.thd = alpha * self.thd + b * (th_m - self.th)
        self.x, self.th = f32(x_m), f32(th_m)

    def predict(self, g):
        """The observer's prediction x̄ for this period (done by :meth:`observe` if not yet)."""
        if self._fresh or self._predicted:
            return
        xh = (self.x, self.xd, self.th, self.thd)
        for i in range(4):
            acc, any_ = _ZERO, False
            for j in range(4):
                p = g.phi[i][j]
                if p == 0.0:
                    continue
                t = xh[j] if p == 1.0 else p * xh[j]
                acc = acc + t if any_ else t
                any_ = True
            if g.gam[i] != 0.0:
                t = g.gam[i] * self._u_prev
                acc = acc + t if any_ else t
            self._xb[i] = acc
        self._predicted = True

    def observe(self, x_m, th_m, g):
        """One period of the observer with measured x (m) and θ (rad), gains ``g``."""
        if self._fresh:
            self.x, self.xd, self.th, self.thd = f32(x_m), _ZERO, f32(th_m), _ZERO
            self._fresh = False
            return
        self.predict(g)
        self._predicted = False
        xb = self._xb
        e0, e1 = f32(x_m) - xb[0], f32(th_m) - xb[2]
        out = []
        for i in range(4):
            acc = xb[i]
            if g.l[i][0] != 0.0:
                acc = acc + g.l[i][0] * e0
            if g.l[i][1] != 0.0:
                acc = acc + g.l[i][1] * e1
            out.append(acc)
        self.x, self.xd, self.th, self.thd = out

    def applied(self, u):
        """The voltage applied in this period (V): the observer's next input."""
        self._u_prev = f32(u)


def control_law(k, nbar, ref_m, e):
    """u = Nbar·r − (k₁x̂ + k₂ẋ̂ + k₃θ̂ + k₄θ̇̂) in volts (float32, the C++ order).

    Examples
    --------
    >>> e = Estimator(); e.update(f32(0.0), f32(0.0), f32(0.5))
    >>> round(float(control_law([f32(13.9198)] * 4, f32(13.9198), f32(0.05), e)), 4)
    0.696
    """
    return nbar * ref_m - (k[0] * e.x + k[1] * e.xd + k[2] * e.th + k[3] * e.thd)


def integrate(u_i, ki_t, ref_m, x_m, i_lim):
    """The integral term after a driven step: u_I + KI·T·(r − x_m), held within ±LIM I (V).

    Examples
    --------
    >>> float(integrate(f32(2.99), f32(0.1), f32(0.05), f32(-0.5), f32(3.0)))
    3.0
    """
    v = u_i + ki_t * (ref_m - x_m)
    if abs(v) <= i_lim:
        return v
    return -i_lim if np.signbit(v) else i_lim
