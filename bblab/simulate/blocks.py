# blocks.py - the loop's blocks: actuator chain, friction, backlash, velocity filter, firmware controller
"""The blocks of the sampled-data loop (the report's Figure 4, and what the rig added).

Actuator chain (applied in this order, each off unless asked for)
    :func:`saturate` (±12 V), :func:`pwm_quantize` (255/12 counts per volt, as the
    firmware converts volts to an ``analogWrite`` duty), :func:`deadzone` (the motor's
    minimum voltage, §IV: "The motor requires a certain minimum voltage in order to turn
    the shaft"; subtractive like Simulink's Dead Zone block).
Mechanics
    :class:`Friction` (Coulomb and stiction on the spool, as an acceleration) and
    :class:`Backlash` (gear play between motor shaft and beam); the plant in
    :mod:`bblab.simulate.plant` integrates them.
Controller
    :class:`FilteredDifference` (the firmware's velocity estimate,
    v[k] = α·v[k−1] + (1−α)·(p[k] − p[k−1])/T) and :class:`DiscreteController`, a Python
    port of the firmware's loop (state feedback + Nbar, PWM quantization, clip) that the
    simulated rig runs.
Configuration
    :class:`Blocks`, the whole loop's block settings as data.

Every function works on scalars and numpy arrays (a Monte-Carlo batch).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .sensors import Ping, TiltSensor

__all__ = [
    "PWM_COUNTS_PER_VOLT",
    "PWM_MAX_COUNTS",
    "Backlash",
    "Blocks",
    "DiscreteController",
    "FilteredDifference",
    "Friction",
    "deadzone",
    "pwm_counts",
    "pwm_quantize",
    "saturate",
]

#: The firmware's volts-to-PWM conversion (§IV): 255 counts per 12 V.
PWM_COUNTS_PER_VOLT = 255.0 / 12.0
#: Full-scale PWM count (8-bit ``analogWrite``).
PWM_MAX_COUNTS = 255


def _nonneg(name, value, unit):
    v = float(value)
    if not (np.isfinite(v) and v >= 0):
        raise ValueError(f"{name} = {value!r} is out of range; allowed: finite and >= 0 ({unit})")
    return v


def saturate(u, limit_V=12.0):
    """Clip a voltage to ±``limit_V``.

    Parameters
    ----------
    u : float or array_like
        Voltage (V).
    limit_V : float
        Limit (V), > 0.

    Returns
    -------
    float or numpy.ndarray

    Examples
    --------
    >>> float(saturate(15.0)), float(saturate(-3.0))
    (12.0, -3.0)
    """
    return np.clip(u, -limit_V, limit_V)


def pwm_counts(u, counts_per_volt=PWM_COUNTS_PER_VOLT, max_counts=PWM_MAX_COUNTS):
    """The signed PWM count for a voltage: round(u·255/12) (halves away from zero), clipped.

    Parameters
    ----------
    u : float or array_like
        Voltage (V).
    counts_per_volt : float
        Conversion (counts/V).
    max_counts : int
        Full scale (counts).

    Returns
    -------
    numpy.ndarray of float
        Integer-valued counts in [−max_counts, max_counts].

    Examples
    --------
    >>> float(pwm_counts(0.75)), float(pwm_counts(-20.0))
    (16.0, -255.0)
    """
    c = np.asarray(u, dtype=float) * counts_per_volt
    c = np.sign(c) * np.floor(np.abs(c) + 0.5)
    return np.clip(c, -max_counts, max_counts)


def pwm_quantize(u, counts_per_volt=PWM_COUNTS_PER_VOLT, max_counts=PWM_MAX_COUNTS):
    """The voltage the motor gets after PWM quantization: pwm_counts(u)/counts_per_volt (V).

    Examples
    --------
    >>> round(float(pwm_quantize(0.75)), 4)
    0.7529
    """
    return pwm_counts(u, counts_per_volt, max_counts) / counts_per_volt


def deadzone(u, width_V):
    """Motor deadzone: 0 for |u| ≤ width, else u − sign(u)·width (V).

    Parameters
    ----------
    u : float or array_like
        Voltage (V).
    width_V : float
        Minimum voltage that turns the shaft (V), ≥ 0.

    Returns
    -------
    float or numpy.ndarray

    Examples
    --------
    >>> float(deadzone(0.3, 0.5)), float(deadzone(-2.0, 0.5))
    (0.0, -1.5)
    """
    u = np.asarray(u, dtype=float)
    return np.sign(u) * np.maximum(np.abs(u) - width_V, 0.0)


@dataclass(frozen=True)
class Friction:
    """Coulomb and static friction on the spool, as accelerations.

    While the spool rolls, friction decelerates it by ``coulomb_m_s2``. At rest (|v| below
    ``stick_velocity_m_s``) it stays put while the driving acceleration a·sin θ stays
    within ``static_m_s2``: with the published a = 1.7748 m/s², 0.05 m/s² of stiction holds
    the spool until the beam tilts more than about 1.6°.

    Parameters
    ----------
    coulomb_m_s2 : float
        Kinetic friction (m/s²), ≥ 0.
    static_m_s2 : float, optional
        Breakaway level (m/s²), ≥ coulomb; default equal to it.
    stick_velocity_m_s : float
        Speed under which the spool counts as at rest (m/s), > 0.

    Raises
    ------
    ValueError
        A negative level, or static below Coulomb.

    Examples
    --------
    >>> f = Friction(0.02, 0.05)
    >>> round(float(np.degrees(f.breakaway_angle(1.7748))), 2)
    1.61
    """

    coulomb_m_s2: float = 0.0
    static_m_s2: float | None = None
    stick_velocity_m_s: float = 1e-4

    def __post_init__(self):
        c = _nonneg("friction.coulomb_m_s2", self.coulomb_m_s2, "m/s^2")
        s = (
            c
            if self.static_m_s2 is None
            else _nonneg("friction.static_m_s2", self.static_m_s2, "m/s^2")
        )
        if s < c:
            raise ValueError(
                f"friction.static_m_s2 = {s!r} is out of range; allowed: >= coulomb_m_s2 = {c!r} (m/s^2)"
            )
        v = float(self.stick_velocity_m_s)
        if not (np.isfinite(v) and v > 0):
            raise ValueError(
                f"friction.stick_velocity_m_s = {v!r} is out of range; allowed: finite and > 0 (m/s)"
            )
        object.__setattr__(self, "coulomb_m_s2", c)
        object.__setattr__(self, "static_m_s2", s)

    def breakaway_angle(self, rolling_gain):
        """The beam angle below which a resting spool stays put, asin(static/a) (rad)."""
        return float(np.arcsin(min(1.0, self.static_m_s2 / rolling_gain)))


@dataclass(frozen=True)
class Backlash:
    """Gear backlash: the beam follows the motor shaft only after taking up the play.

    A play (hysteresis) operator: the beam angle stays put while the motor angle moves
    inside a dead band of total width ``width_rad`` around it.

    Parameters
    ----------
    width_rad : float
        Total play at the beam (rad), ≥ 0.

    Examples
    --------
    >>> b = Backlash(np.radians(2.0))
    >>> round(float(np.degrees(b.play(np.radians(5.0), 0.0))), 3)
    4.0
    """

    width_rad: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "width_rad", _nonneg("backlash.width_rad", self.width_rad, "rad"))

    def play(self, theta_motor, theta_beam):
        """The new beam angle for a motor angle, given the previous beam angle (rad)."""
        h = self.width_rad / 2
        return np.clip(theta_beam, theta_motor - h, theta_motor + h)


class FilteredDifference:
    """The firmware's velocity estimate, v[k] = α·v[k−1] + (1−α)·(p[k] − p[k−1])/T.

    The first call has no previous sample and returns 0 (the firmware starts at rest).

    Parameters
    ----------
    rate_hz : float
        Sample rate (Hz).
    alpha : float
        Filter coefficient, 0 ≤ α < 1 (0: backward difference).

    Examples
    --------
    >>> f = FilteredDifference(100, 0.5)
    >>> [round(float(f(p)), 3) for p in (0.0, 0.01, 0.02)]
    [0.0, 0.5, 0.75]
    """

    def __init__(self, rate_hz=100.0, alpha=0.0):
        if not (rate_hz > 0 and np.isfinite(rate_hz)):
            raise ValueError(f"rate_hz = {rate_hz!r} is out of range; allowed: finite and > 0 (Hz)")
        if not (0.0 <= alpha < 1.0):
            raise ValueError(f"alpha = {alpha!r} is out of range; allowed: 0 <= alpha < 1")
        self.T = 1.0 / rate_hz
        self.alpha = float(alpha)
        self.reset()

    def reset(self):
        """Forget the previous sample."""
        self.prev = None
        self.v = None

    def __call__(self, p):
        p = np.asarray(p, dtype=float)
        if self.prev is None:
            self.prev, self.v = p.copy(), np.zeros_like(p)
            return self.v.copy()
        self.v = self.alpha * self.v + (1 - self.alpha) * (p - self.prev) / self.T
        self.prev = p.copy()
        return self.v.copy()


class DiscreteController:
    """The firmware's control loop in Python: u = Nbar·r − K·[x, v_x, θ, v_θ].

    Velocities come from :class:`FilteredDifference`; the voltage is clipped to
    ±``v_limit`` and, with ``pwm=True``, quantized to 255/12 counts per volt, as the
    Arduino sketch does before ``analogWrite``. Call :meth:`step` once per period, e.g. to
    drive a :class:`bblab.simulate.plant.Plant` by hand. (The simulated rig runs the float32,
    byte-exact port :mod:`bblab.rig.firmware` instead; this one is float64 and agrees with
    :func:`bblab.simulate.simulate`'s loop to 1e-12 V.)

    Parameters
    ----------
    K : array_like, shape (4,)
        Gain (V/m, V s/m, V/rad, V s/rad).
    Nbar : float, optional
        Reference gain (V/m); default K[0].
    rate_hz : float
        Loop rate (Hz).
    alpha : float
        Velocity filter coefficient.
    v_limit : float
        Output clip (V).
    pwm : bool
        Quantize the output to PWM counts.
    integral_gain : float
        Ki (V per m·s) on ∫(r − x) dt; 0 is the report's controller.

    Attributes
    ----------
    counts : int
        The last signed PWM count (what ``analogWrite`` gets, with the sign as direction).

    Examples
    --------
    >>> c = DiscreteController([13.9274, 3.2497, 0.6386, -0.0069])
    >>> round(c.step(0.0, 0.0, 0.05), 4), c.counts
    (0.7059, 15)
    """

    def __init__(
        self, K, Nbar=None, rate_hz=100.0, alpha=0.5, v_limit=12.0, pwm=True, integral_gain=0.0
    ):
        K = np.asarray(K, dtype=float).reshape(-1)
        if K.size != 4 or not np.isfinite(K).all():
            raise ValueError(f"K = {K.tolist()} is out of range; allowed: 4 finite gains")
        self.K = K
        self.Nbar = float(K[0] if Nbar is None else Nbar)
        if not (np.isfinite(v_limit) and v_limit > 0):
            raise ValueError(f"v_limit = {v_limit!r} is out of range; allowed: finite and > 0 (V)")
        if not np.isfinite(integral_gain):
            raise ValueError(f"integral_gain = {integral_gain!r} is out of range; allowed: finite "
                             "(V/(m s))")
        self.v_limit = float(v_limit)
        self.pwm = bool(pwm)
        self.rate_hz = float(rate_hz)
        self.integral_gain = float(integral_gain)
        self._vx = FilteredDifference(rate_hz, alpha)
        self._vt = FilteredDifference(rate_hz, alpha)
        self.reset()

    def reset(self):
        """Start afresh (velocity filters and integrator cleared)."""
        self._vx.reset()
        self._vt.reset()
        self.integral = 0.0
        self.counts = 0
        self.velocities = (0.0, 0.0)

    def step(self, x_meas, theta_meas, r):
        """One control period: measurements in, motor voltage out.

        Parameters
        ----------
        x_meas : float
            Measured spool position (m).
        theta_meas : float
            Measured beam angle (rad).
        r : float
            Reference position (m).

        Returns
        -------
        float
            The voltage commanded to the motor (V), after the clip and PWM quantization.
        """
        vx = float(self._vx(x_meas))
        vt = float(self._vt(theta_meas))
        self.velocities = (vx, vt)
        u = self.Nbar * r - (
            self.K[0] * x_meas + self.K[1] * vx + self.K[2] * theta_meas + self.K[3] * vt
        )
        u += self.integral_gain * self.integral
        self.integral += (r - x_meas) / self.rate_hz
        u = float(saturate(u, self.v_limit))
        if self.pwm:
            c = pwm_counts(u)
            self.counts = int(c)
            return float(c / PWM_COUNTS_PER_VOLT)
        self.counts = int(pwm_counts(u))
        return u


@dataclass(frozen=True)
class Blocks:
    """Which blocks the simulated loop has; each is off unless asked for.

    Attributes
    ----------
    nonlinear : bool
        sin θ and x·θ̇² (and the load torque if ``load``); off: the linear Eq. 7 plant.
    load : bool
        The spool's weight as a load torque on the motor.
    centripetal : bool
        Keep the x·θ̇² term when ``nonlinear`` (False: ẍ = a·sin θ, as docs/report-claims.md's
        nonlinear check, which gives 3.65 % overshoot at 100 Hz).
    saturation_V : float or None
        Clip the command to ±saturation_V (V), e.g. 12.
    pwm : bool
        PWM quantization, 255/12 counts per volt.
    deadzone_V : float
        Motor deadzone (V).
    tilt : TiltSensor or None
        Read θ through the tilt sensor's ADC and asin.
    ping : Ping or None
        Read x through the PING's µs echo (the last valid reading is held when there is no echo).
    velocity : {"true", "difference", "observer"}
        Velocity source: the true state, the firmware's filtered differences, or an observer.
    alpha : float
        Filtered-difference coefficient.
    observer : bblab.design.estimators.Observer or None
        A discrete current estimator at the loop rate (``velocity="observer"``); default:
        poles at exp(s·T) for s = −40, −42, −44, −46 1/s.
    noise_x_m, noise_theta_rad : float
        Standard deviation of white sensor noise (m, rad), seeded.
    delay : bool
        One-sample computation delay.
    friction : Friction or None
    backlash : Backlash or None
    beam_ends : bool
        Stop a run (event ``"off_beam"``) when |x| > ``beam_half_length_m``.
    beam_half_length_m : float
        Half the beam's length (m).
    integral_gain : float
        Ki (V per m·s); 0 is the report's controller.

    Examples
    --------
    >>> Blocks().ideal, Blocks(pwm=True).ideal
    (True, False)
    """

    nonlinear: bool = False
    load: bool = False
    centripetal: bool = True
    saturation_V: float | None = None
    pwm: bool = False
    deadzone_V: float = 0.0
    tilt: TiltSensor | None = None
    ping: Ping | None = None
    velocity: str = "true"
    alpha: float = 0.0
    observer: object = field(default=None, repr=False)
    noise_x_m: float = 0.0
    noise_theta_rad: float = 0.0
    delay: bool = False
    friction: Friction | None = None
    backlash: Backlash | None = None
    beam_ends: bool = True
    beam_half_length_m: float = 0.5
    integral_gain: float = 0.0

    def __post_init__(self):
        if self.velocity not in ("true", "difference", "observer"):
            raise ValueError(
                f"velocity = {self.velocity!r} is not allowed; allowed: ['true', 'difference', 'observer']"
            )
        if not (0.0 <= self.alpha < 1.0):
            raise ValueError(f"alpha = {self.alpha!r} is out of range; allowed: 0 <= alpha < 1")
        if self.saturation_V is not None and not (np.isfinite(self.saturation_V)
                                                  and self.saturation_V > 0):
            raise ValueError(
                f"saturation_V = {self.saturation_V!r} is out of range; allowed: finite and > 0 "
                "(V), or None for no saturation"
            )
        if not np.isfinite(self.integral_gain):
            raise ValueError(f"integral_gain = {self.integral_gain!r} is out of range; allowed: "
                             "finite (V/(m s))")
        _nonneg("deadzone_V", self.deadzone_V, "V")
        _nonneg("noise_x_m", self.noise_x_m, "m")
        _nonneg("noise_theta_rad", self.noise_theta_rad, "rad")
        if not (self.beam_half_length_m > 0):
            raise ValueError(
                f"beam_half_length_m = {self.beam_half_length_m!r} is out of range; allowed: > 0 (m)"
            )

    @property
    def ideal(self):
        """True when the loop is linear: linear plant, no actuator or sensor effects."""
        return (
            not self.nonlinear
            and self.saturation_V is None
            and not self.pwm
            and self.deadzone_V == 0
            and self.tilt is None
            and self.ping is None
            and self.noise_x_m == 0
            and self.noise_theta_rad == 0
            and self.friction is None
            and self.backlash is None
            and not self.load
        )

    def replace(self, **changes):
        """A copy with some blocks changed."""
        return replace(self, **changes)

    def to_dict(self):
        """The settings as plain values (observer omitted)."""
        d = asdict(self)
        d.pop("observer")
        return d
