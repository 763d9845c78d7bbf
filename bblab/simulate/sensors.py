# sensors.py - the rig's sensors: SCA100T-D02 tilt sensor behind an ADC, and the PING))) range finder
"""The two sensors of the report's rig, as the firmware sees them.

:class:`TiltSensor`
    The VTI SCA100T-D02 inclinometer (App. 6): V = offset + sensitivity·sin θ, ratiometric
    to 5 V, read by the Arduino ADC (10-bit; the report resolved it to 8 bits, "1/256").
    The firmware inverts it with asin (Eq. 8). The report measured the level offset as
    2.4 V (the datasheet's nominal is Vdd/2 = 2.5 V); the sensitivity is 2 V/g.
:class:`Ping`
    The Parallax PING))) (App. 5): an echo pulse whose width is the round-trip time of a
    40 kHz burst, 115 µs to 18.5 ms, range 2 cm to 3 m, speed of sound 1130 ft/s. It sits
    at the beam end, 0.5 m from the centre: distance d = x + 0.5 m.

Every method works on scalars and on numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import constants

__all__ = ["SPEED_OF_SOUND_M_S", "Ping", "TiltSensor"]

#: The PING datasheet's speed of sound, 1130 ft/s, in m/s (344.424).
SPEED_OF_SOUND_M_S = 1130.0 * constants.foot


def _positive(name, value, unit):
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {value!r} is out of range; allowed: finite and > 0 ({unit})")
    return v


def _round_half_up(x):
    return np.floor(np.asarray(x, dtype=float) + 0.5)


def _int_out(a):
    a = np.asarray(a)
    return int(a) if a.ndim == 0 else a.astype(np.int64)


def _float_out(a):
    return float(a) if a.ndim == 0 else a


@dataclass(frozen=True)
class TiltSensor:
    """SCA100T-D02 inclinometer read through an ADC.

    Parameters
    ----------
    offset_V : float
        Output at 0° (V); the report measured 2.4 V.
    sensitivity_V_per_g : float
        Output per g (V/g); 2 V/g for the -D02 (±90°).
    adc_bits : int
        ADC resolution (bits), 1…16: the Arduino's 10, or the report's 8.
    vref_V : float
        ADC reference (V), the 5 V supply (the sensor is ratiometric).

    Raises
    ------
    ValueError
        A non-positive voltage, or bits outside 1…16.

    Examples
    --------
    >>> s = TiltSensor()
    >>> round(float(s.volts(0.0)), 3), s.counts(0.0)
    (2.4, 491)
    >>> round(float(np.degrees(s.angle(s.counts(np.radians(10.0))))), 2)
    9.99
    """

    offset_V: float = 2.4
    sensitivity_V_per_g: float = 2.0
    adc_bits: int = 10
    vref_V: float = 5.0

    def __post_init__(self):
        _positive("tilt.offset_V", self.offset_V, "V")
        _positive("tilt.sensitivity_V_per_g", self.sensitivity_V_per_g, "V/g")
        _positive("tilt.vref_V", self.vref_V, "V")
        if not (isinstance(self.adc_bits, (int, np.integer)) and 1 <= self.adc_bits <= 16):
            raise ValueError(
                f"tilt.adc_bits = {self.adc_bits!r} is out of range; allowed: integer 1..16 (bits)"
            )

    @property
    def full_scale(self):
        """Largest ADC count, 2^bits − 1."""
        return 2 ** int(self.adc_bits) - 1

    @property
    def resolution_rad(self):
        """Angle of one ADC count near level (rad)."""
        return float(np.arcsin(self.vref_V / self.full_scale / self.sensitivity_V_per_g))

    def volts(self, theta_rad):
        """Sensor output (V) at beam angle ``theta_rad`` (rad).

        Parameters
        ----------
        theta_rad : float or array_like
            Beam angle (rad).

        Returns
        -------
        float or numpy.ndarray
            offset + sensitivity·sin θ (V).
        """
        return self.offset_V + self.sensitivity_V_per_g * np.sin(theta_rad)

    def counts(self, theta_rad, offset_V=0.0):
        """ADC reading at angle ``theta_rad``: clip(round(V/vref·(2^bits − 1)), 0, 2^bits − 1).

        Parameters
        ----------
        theta_rad : float or array_like
            Beam angle (rad).
        offset_V : float or array_like
            A drift of the sensor's output added to V (V), e.g. a disturbance's
            :class:`bblab.simulate.disturb.Drift`.

        Returns
        -------
        int or numpy.ndarray of int64
        """
        v = self.volts(theta_rad)
        if np.any(offset_V):
            v = v + offset_V
        c = _round_half_up(v / self.vref_V * self.full_scale)
        return _int_out(np.clip(c, 0, self.full_scale))

    def angle(self, counts):
        """The firmware's angle from an ADC reading (Eq. 8): asin((V − offset)/sensitivity).

        Parameters
        ----------
        counts : int or array_like
            ADC reading(s).

        Returns
        -------
        float or numpy.ndarray
            Angle (rad), the asin argument clipped to [−1, 1].
        """
        v = np.asarray(counts, dtype=float) / self.full_scale * self.vref_V
        return _float_out(
            np.arcsin(np.clip((v - self.offset_V) / self.sensitivity_V_per_g, -1.0, 1.0))
        )

    def measure(self, theta_rad):
        """What the firmware gets for a true angle: ``angle(counts(theta_rad))`` (rad)."""
        return self.angle(self.counts(theta_rad))


@dataclass(frozen=True)
class Ping:
    """Parallax PING))) ultrasonic range finder at the beam end.

    Parameters
    ----------
    ping_to_center_m : float
        Distance from the sensor to the beam centre, d0 (m); position x = d − d0.
    speed_of_sound_m_s : float
        c (m/s); the datasheet's 1130 ft/s = 344.424 m/s.
    min_range_m, max_range_m : float
        Range limits (m), 2 cm and 3 m; outside them there is no echo.

    Raises
    ------
    ValueError
        A non-positive value, or min_range_m ≥ max_range_m.

    Examples
    --------
    >>> p = Ping()
    >>> p.echo_us(0.0)
    2903
    >>> round(float(p.position(p.echo_us(0.05))), 4), p.valid(p.echo_us(0.05))
    (0.05, True)
    >>> p.echo_us(-0.49), p.valid(0)
    (0, False)
    """

    ping_to_center_m: float = 0.5
    speed_of_sound_m_s: float = SPEED_OF_SOUND_M_S
    min_range_m: float = 0.02
    max_range_m: float = 3.0

    #: Shortest and longest echo pulse in the datasheet (µs).
    MIN_ECHO_US = 115
    MAX_ECHO_US = 18500

    def __post_init__(self):
        _positive("ping.ping_to_center_m", self.ping_to_center_m, "m")
        _positive("ping.speed_of_sound_m_s", self.speed_of_sound_m_s, "m/s")
        _positive("ping.min_range_m", self.min_range_m, "m")
        _positive("ping.max_range_m", self.max_range_m, "m")
        if not self.min_range_m < self.max_range_m:
            raise ValueError(
                f"ping.min_range_m = {self.min_range_m!r} is out of range; allowed: "
                f"< max_range_m = {self.max_range_m!r} (m)"
            )

    @property
    def resolution_m(self):
        """Position change of one microsecond of echo (m)."""
        return self.speed_of_sound_m_s * 1e-6 / 2

    def echo_us(self, x_m):
        """Round-trip echo time (integer µs) for spool position ``x_m``; 0 means no echo.

        Parameters
        ----------
        x_m : float or array_like
            Spool position from the beam centre (m).

        Returns
        -------
        int or numpy.ndarray of int64
            round(2·(x + d0)/c·1e6), or 0 when the distance is outside the range.
        """
        d = np.asarray(x_m, dtype=float) + self.ping_to_center_m
        us = _round_half_up(2.0 * d / self.speed_of_sound_m_s * 1e6)
        ok = (d >= self.min_range_m) & (d <= self.max_range_m)
        return _int_out(np.where(ok, us, 0))

    def echo_time_us(self, x_m):
        """The round-trip time itself (µs, not rounded) for position ``x_m``; 0 means no echo.

        What the PING puts on its line; the firmware's timer rounds it (firmware in the loop
        hands this to the simulated chip).

        Examples
        --------
        >>> round(Ping().echo_time_us(0.0), 3)
        2903.398
        """
        d = np.asarray(x_m, dtype=float) + self.ping_to_center_m
        us = 2.0 * d / self.speed_of_sound_m_s * 1e6
        ok = (d >= self.min_range_m) & (d <= self.max_range_m)
        return _float_out(np.where(ok, us, 0.0))

    def position(self, echo_us):
        """Spool position (m) from an echo time: c·echo·1e-6/2 − d0.

        Parameters
        ----------
        echo_us : int or array_like
            Round-trip time (µs). Check :meth:`valid` first; 0 (no echo) gives −d0.

        Returns
        -------
        float or numpy.ndarray
        """
        return _float_out(
            self.speed_of_sound_m_s * np.asarray(echo_us, dtype=float) * 1e-6 / 2
            - self.ping_to_center_m
        )

    def valid(self, echo_us):
        """Whether an echo time is inside the datasheet's 115 µs … 18.5 ms.

        Returns
        -------
        bool or numpy.ndarray of bool
        """
        e = np.asarray(echo_us)
        ok = (e >= self.MIN_ECHO_US) & (e <= self.MAX_ECHO_US)
        return bool(ok) if ok.ndim == 0 else ok
