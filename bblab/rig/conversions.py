# rig/conversions.py - sensor and actuator conversions shared by firmware port, simulated rig and host
"""Sensor and actuator conversions of protocol v1 (``firmware/PROTOCOL.md``).

The tilt ADC to a beam angle, the PING echo to a spool position and back, the echo
validity window and the voltage to PWM duty, as the firmware computes them; shared by
the firmware port (:mod:`bblab.rig.firmware`), the simulated rig (:mod:`bblab.rig.simrig`)
and the host.
"""

from __future__ import annotations

import math

__all__ = [
    "ADC_MAX",
    "ECHO_MIN_US",
    "PWM_PER_VOLT",
    "SPEED_OF_SOUND_MM_PER_US",
    "TILT_MV_PER_G",
    "VREF_MV",
    "adc_to_angle",
    "echo_to_position",
    "echo_valid",
    "position_to_echo",
    "pwm_duty",
]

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


def _round_half_away(v):
    """Round to nearest, halves away from zero (as C's ``lround``)."""
    if not math.isfinite(v):
        return 32767 if v > 0 else -32768
    return math.floor(abs(v) + 0.5) * (1 if v >= 0 else -1)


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
