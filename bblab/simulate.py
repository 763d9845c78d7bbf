# simulate.py - the sampled-data closed-loop engine (the report's Simulink diagram, and past it)
"""The Simulink-equivalent engine: a controller running at f_s with a zero-order hold,
and the plant in continuous time between samples.

* :class:`Plant` is the continuous plant alone, advanced one held input at a time
  (exact ZOH for the linear plant, fixed RK4 substeps for the nonlinear one or when
  friction/backlash are on). The simulated rig drives it from the firmware port
  :class:`bblab.blocks.DiscreteController`.
* :func:`simulate` runs a whole loop with the blocks of :class:`bblab.blocks.Blocks`
  (each off unless asked for) and returns a :class:`bblab.result.SimResult`.
* :func:`step_metrics` / :class:`StepMetrics` (from :mod:`bblab.metrics`) and
  :class:`SimResult` (from :mod:`bblab.result`) are re-exported here for the rig client.
* :func:`run_loop` is the vectorised engine behind both :func:`simulate` (one scenario)
  and :mod:`bblab.batch` (a Monte-Carlo of many).

With ideal blocks and the linear plant, :func:`simulate` iterates the closed-loop matrix
of :func:`bblab.sampled.sampled_loop` (fast enough for a live slider) and equals the
ZOH-discretised solution of python-control to round-off; ``method="loop"`` forces the
general engine, which agrees with it as well (both are tested).

Sample k, at t_k = k/f_s: the sensors read the state, the controller computes
u = Nbar·r − K·x̂ (+ Ki·∫(r − x)), the actuator chain (saturation → PWM → deadzone)
shapes it, and the plant runs with it held until t_{k+1} (one sample later with
``delay=True``).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from . import model as _model
from .blocks import Blocks, deadzone, pwm_quantize, saturate
from .metrics import StepMetrics, step_metrics
from .result import SimResult

__all__ = [
    "Plant",
    "SimResult",
    "StepMetrics",
    "plant_coefficients",
    "run_loop",
    "simulate",
    "step_metrics",
]


_LINEAR_CACHE = {}


def _linear(params, variant):
    """model.linear, cached for the shipped parameter sets (a slider calls simulate often)."""
    if params is None or isinstance(params, str):
        key = (params, variant)
        if key not in _LINEAR_CACHE:
            _LINEAR_CACHE[key] = _model.linear(params, variant)
        return _LINEAR_CACHE[key]
    return _model.linear(params, variant)


def _zoh(params, variant, rate_hz):
    """The ZOH plant at a rate, cached like :func:`_linear`."""
    if params is None or isinstance(params, str):
        key = ("zoh", params, variant, float(rate_hz))
        if key not in _LINEAR_CACHE:
            from .design import discretize

            _LINEAR_CACHE[key] = discretize(_linear(params, variant), rate_hz)
        return _LINEAR_CACHE[key]
    return None


def plant_coefficients(params=None, variant="published", *, load=False, centripetal=True):
    """The plant's coefficients as a dict of floats: a, c, p, b, lam (see :mod:`bblab.model`).

    ``centripetal=False`` sets c = 0 (ẍ = a·sin θ only, as report-claims.md's nonlinear check).

    Examples
    --------
    >>> round(plant_coefficients()["a"], 4)
    1.7748
    """
    c = _model.coefficients(params, variant, load=load)
    return {
        "a": c.rolling_gain,
        "c": c.centripetal if centripetal else 0.0,
        "p": c.motor_pole,
        "b": c.input_gain,
        "lam": c.load_gain,
    }


class _Dynamics:
    """n plants at once: state as four arrays x, v, th (motor side), om; beam angle thb."""

    def __init__(
        self,
        coeffs,
        n,
        *,
        nonlinear,
        friction=None,
        backlash_rad=None,
        substep_s=1e-3,
        beam_half_length_m=0.5,
        beam_ends=True,
    ):
        self.n = int(n)
        self.co = {
            k: np.broadcast_to(np.asarray(v, dtype=float), (self.n,)).copy()
            for k, v in coeffs.items()
        }
        self.nonlinear = bool(nonlinear)
        if friction is not None:
            mu_c, mu_s, v_eps = friction
            self.mu_c = np.broadcast_to(np.asarray(mu_c, float), (self.n,)).copy()
            self.mu_s = np.broadcast_to(np.asarray(mu_s, float), (self.n,)).copy()
            self.v_eps = float(v_eps)
            self.friction = True
        else:
            self.friction = False
        if backlash_rad is not None:
            self.half = np.broadcast_to(np.asarray(backlash_rad, float), (self.n,)).copy() / 2
            self.backlash = True
        else:
            self.backlash = False
        if not (substep_s > 0):
            raise ValueError(f"substep_s = {substep_s!r} is out of range; allowed: > 0 (s)")
        self.substep_s = float(substep_s)
        self.L = float(beam_half_length_m)
        self.beam_ends = bool(beam_ends)
        self.exact = not (self.nonlinear or self.friction or self.backlash)
        self._zoh = {}
        self.reset(np.zeros((self.n, 4)))

    def reset(self, x0):
        x0 = np.broadcast_to(np.asarray(x0, dtype=float), (self.n, 4))
        self.x, self.v, self.th, self.om = (x0[:, i].copy() for i in range(4))
        self.thb = self.th.copy()
        self.fallen = np.zeros(self.n, dtype=bool)

    # beam angle and rate as the ball and the tilt sensor see them
    def beam(self):
        if not self.backlash:
            return self.th, self.om
        d = self.th - self.thb
        engaged = ((d >= self.half * (1 - 1e-12)) & (self.om > 0)) | (
            (d <= -self.half * (1 - 1e-12)) & (self.om < 0)
        )
        return self.thb, np.where(engaged, self.om, 0.0)

    def state(self):
        thb, wb = self.beam()
        return np.column_stack([self.x, self.v, thb, wb])

    def _zoh_matrices(self, dt):
        key = round(dt, 15)
        if key not in self._zoh:
            if len(self._zoh) > 64:  # a caller with jittering periods (firmware in the loop)
                self._zoh.clear()
            a, p, b, lam = self.co["a"], self.co["p"], self.co["b"], self.co["lam"]
            M = np.zeros((self.n, 5, 5))
            M[:, 0, 1] = 1.0
            M[:, 1, 2] = a
            M[:, 2, 3] = 1.0
            M[:, 3, 0] = -lam
            M[:, 3, 3] = -p
            M[:, 3, 4] = b
            E = scipy.linalg.expm(M * dt)
            self._zoh[key] = (E[:, :4, :4], E[:, :4, 4])
        return self._zoh[key]

    def _drive(self, x, thb, wb):
        a, c = self.co["a"], self.co["c"]
        if self.nonlinear:
            return a * np.sin(thb) + c * x * wb * wb
        return a * thb

    def _rhs(self, x, v, th, om, u, fric, frozen, thb0):
        if self.backlash:
            thb = np.clip(thb0, th - self.half, th + self.half)
            d = th - thb
            at_edge = np.abs(d) >= self.half * (1 - 1e-12)
            engaged = at_edge & (d * om > 0)
            wb = np.where(engaged, om, 0.0)
            load_on = at_edge
        else:
            thb, wb, load_on = th, om, None
        acc = self._drive(x, thb, wb) + fric
        if frozen is not None:
            acc = np.where(frozen, 0.0, acc)
            v = np.where(frozen, 0.0, v)
        lam = self.co["lam"]
        alpha = -self.co["p"] * om + self.co["b"] * u
        if np.any(lam):
            load = lam * x * (np.cos(thb) if self.nonlinear else 1.0)
            alpha = alpha - (load if load_on is None else np.where(load_on, load, 0.0))
        return v, acc, om, alpha

    def _rk4(self, u, h):
        x, v, th, om = self.x, self.v, self.th, self.om
        frozen = self.fallen if self.fallen.any() else None
        fric = 0.0
        sgn = None
        if self.friction:
            thb, wb = self.beam()
            drive = self._drive(x, thb, wb)
            moving = np.abs(v) > self.v_eps
            stick = ~moving & (np.abs(drive) <= self.mu_s)
            sgn = np.where(moving, np.sign(v), np.sign(drive))
            fric = np.where(stick, 0.0, -self.mu_c * sgn)
            frozen = stick if frozen is None else (stick | frozen)
            v = np.where(stick, 0.0, v)
        thb0 = self.thb
        k1 = self._rhs(x, v, th, om, u, fric, frozen, thb0)
        h2 = h / 2
        k2 = self._rhs(
            x + h2 * k1[0], v + h2 * k1[1], th + h2 * k1[2], om + h2 * k1[3], u, fric, frozen, thb0
        )
        k3 = self._rhs(
            x + h2 * k2[0], v + h2 * k2[1], th + h2 * k2[2], om + h2 * k2[3], u, fric, frozen, thb0
        )
        k4 = self._rhs(
            x + h * k3[0], v + h * k3[1], th + h * k3[2], om + h * k3[3], u, fric, frozen, thb0
        )
        h6 = h / 6
        self.x = x + h6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        vn = v + h6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        if sgn is not None:
            # friction cannot reverse the motion within a substep: the spool stops
            vn = np.where(vn * sgn < 0, 0.0, vn)
        if frozen is not None:
            vn = np.where(frozen, 0.0, vn)
        self.v = vn
        self.th = th + h6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        self.om = om + h6 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        if self.backlash:
            self.thb = np.clip(self.thb, self.th - self.half, self.th + self.half)

    def _motor_tables(self, dt):
        # exp(-p·τ) and its integrals on the RK4 stage times τ_j = j·h/2, j = 0 … 2m
        key = ("motor", round(dt, 15))
        if key not in self._zoh:
            if len(self._zoh) > 64:  # a caller with jittering periods (firmware in the loop)
                self._zoh.clear()
            m = max(1, math.ceil(dt / self.substep_s - 1e-9))
            tau = np.arange(2 * m + 1)[:, None] * (dt / m / 2)
            p = self.co["p"][None, :]
            E = np.exp(-p * tau)
            G1 = (1.0 - E) / p
            G2 = (tau - G1) / p
            self._zoh[key] = (m, dt / m, E, G1, G2)
        return self._zoh[key]

    def _split(self, u, dt):
        """The motor (linear under a held voltage, no load) solved exactly at the RK4 stage
        times; the spool integrated with fixed RK4 substeps driven by those beam angles."""
        m, h, E, G1, G2 = self._motor_tables(dt)
        bu = self.co["b"] * u
        om_j = self.om * E + bu * G1
        th_j = self.th + self.om * G1 + bu * G2
        if self.backlash:
            thb_j = np.empty_like(th_j)
            wb_j = np.empty_like(om_j)
            prev = self.thb
            lo, hi = th_j - self.half, th_j + self.half
            for j in range(th_j.shape[0]):
                prev = np.minimum(np.maximum(prev, lo[j]), hi[j])
                d = th_j[j] - prev
                engaged = (np.abs(d) >= self.half * (1 - 1e-12)) & (d * om_j[j] > 0)
                wb_j[j] = np.where(engaged, om_j[j], 0.0)
                thb_j[j] = prev
        else:
            thb_j, wb_j = th_j, om_j
        a = self.co["a"]
        if self.nonlinear:
            S = a * np.sin(thb_j)
            W = self.co["c"] * wb_j * wb_j
        else:
            S = a * thb_j
            W = None
        x, v = self.x, self.v
        h2, h6, hh2, hh6 = h / 2, h / 6, h * h / 2, h * h / 6
        h2h2 = h2 * h2
        fallen = self.fallen if self.fallen.any() else None
        neg_mu_c = -self.mu_c if self.friction else None
        for i in range(m):
            # RK4 for x'' = S(t) + W(t)·x (+ friction), written out for fewer temporaries:
            # identical to the textbook stages k1…k4 of the first-order system.
            j0, j1, j2 = 2 * i, 2 * i + 1, 2 * i + 2
            if W is None:
                S0, S1, S2 = S[j0], S[j1], S[j2]
            else:
                S0, S1, S2, W0, W1, W2 = S[j0], S[j1], S[j2], W[j0], W[j1], W[j2]
            frozen = fallen
            if self.friction:
                a0 = S0 if W is None else S0 + W0 * x
                moving = np.abs(v) > self.v_eps
                stick = ~moving & (np.abs(a0) <= self.mu_s)
                sgn = np.sign(np.where(moving, v, a0))
                fric = np.where(stick, 0.0, neg_mu_c * sgn)
                frozen = stick if frozen is None else (stick | frozen)
                v = np.where(stick, 0.0, v)
                S0, S1, S2 = S0 + fric, S1 + fric, S2 + fric
            hv = h * v
            if W is None:
                k1, k2, k4 = S0, S1, S2
                k3 = k2
            else:
                k1 = S0 + W0 * x
                y2 = x + 0.5 * hv
                k2 = S1 + W1 * y2
                k3 = S1 + W1 * (y2 + h2h2 * k1)
                k4 = S2 + W2 * (x + hv + hh2 * k2)
            xn = x + hv + hh6 * (k1 + k2 + k3)
            vn = v + h6 * (k1 + 2.0 * (k2 + k3) + k4)
            if self.friction:
                vn = np.where(vn * sgn < 0, 0.0, vn)
            if frozen is not None:
                xn = np.where(frozen, x, xn)
                vn = np.where(frozen, 0.0, vn)
            x, v = xn, vn
        self.x, self.v = x, v
        self.th, self.om = th_j[-1].copy(), om_j[-1].copy()
        self.thb = thb_j[-1].copy() if self.backlash else self.th

    def advance(self, u, dt):
        """Advance all plants by dt under held voltages u; returns the newly fallen mask."""
        u = np.broadcast_to(np.asarray(u, dtype=float), (self.n,))
        if self.exact:
            Phi, Gam = self._zoh_matrices(dt)
            s = np.column_stack([self.x, self.v, self.th, self.om])
            s = np.einsum("nij,nj->ni", Phi, s) + Gam * u[:, None]
            if self.fallen.any():
                s[self.fallen, 0] = self.x[self.fallen]
                s[self.fallen, 1] = 0.0
            self.x, self.v, self.th, self.om = s[:, 0], s[:, 1], s[:, 2], s[:, 3]
            self.thb = self.th
        elif not np.any(self.co["lam"]):
            self._split(u, dt)
        else:
            m = max(1, math.ceil(dt / self.substep_s - 1e-9))
            h = dt / m
            for _ in range(m):
                self._rk4(u, h)
        if not self.beam_ends:
            return np.zeros(self.n, dtype=bool)
        newly = ~self.fallen & (np.abs(self.x) > self.L)
        if newly.any():
            self.fallen |= newly
            self.v = np.where(self.fallen, 0.0, self.v)
        return newly


class Plant:
    """The continuous ball-and-beam plant, advanced one held input at a time.

    Parameters
    ----------
    params : Params or str or dict, optional
        Parameter set (default the report's).
    variant : {"published", "corrected"}
        Model variant (:mod:`bblab.model`).
    nonlinear : bool
        sin θ and x·θ̇² (and the load torque with ``load``); False: Eq. 7, exact ZOH steps.
    friction : bblab.blocks.Friction, optional
        Coulomb and stiction on the spool.
    backlash : bblab.blocks.Backlash, optional
        Gear play between the motor shaft and the beam.
    load : bool
        The spool's weight as a load torque.
    substep_s : float
        RK4 substep (s), used unless the plant is linear without friction/backlash.
    beam_half_length_m : float
        The spool leaves the beam beyond ±this (m); then it stays where it fell.
    centripetal : bool
        Keep the x·θ̇² term of the nonlinear plant.

    Examples
    --------
    >>> p = Plant(nonlinear=True)
    >>> p.reset([0.0, 0.0, 0.1, 0.0])
    >>> s = p.step(0.0, 0.01)
    >>> round(float(s[1]), 5), p.off_beam
    (0.00177, False)
    """

    def __init__(
        self,
        params=None,
        variant="published",
        *,
        nonlinear=True,
        friction=None,
        backlash=None,
        load=False,
        substep_s=1e-3,
        beam_half_length_m=0.5,
        centripetal=True,
    ):
        self.coefficients = plant_coefficients(params, variant, load=load, centripetal=centripetal)
        fr = (
            None
            if friction is None
            else (friction.coulomb_m_s2, friction.static_m_s2, friction.stick_velocity_m_s)
        )
        bl = None if backlash is None else backlash.width_rad
        self._dyn = _Dynamics(
            self.coefficients,
            1,
            nonlinear=nonlinear,
            friction=fr,
            backlash_rad=bl,
            substep_s=substep_s,
            beam_half_length_m=beam_half_length_m,
        )
        self.time = 0.0

    def reset(self, x0=None):
        """Put the plant at rest in ``x0`` = [x, x_dot, theta, theta_dot] (default all zero)."""
        self._dyn.reset(np.zeros(4) if x0 is None else np.asarray(x0, dtype=float).reshape(1, 4))
        self.time = 0.0

    def step(self, u_volts, dt_s):
        """Advance by ``dt_s`` with the motor voltage held at ``u_volts``.

        Parameters
        ----------
        u_volts : float
            Motor voltage (V), applied as given (clip it yourself).
        dt_s : float
            Duration (s), > 0.

        Returns
        -------
        numpy.ndarray, shape (4,)
            A copy of the true state [x, x_dot, theta, theta_dot] (θ is the beam angle).

        Raises
        ------
        ValueError
            A non-positive or non-finite ``dt_s``, or a non-finite voltage.
        """
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s = {dt_s!r} is out of range; allowed: finite and > 0 (s)")
        if not math.isfinite(u_volts):
            raise ValueError(f"u_volts = {u_volts!r} is out of range; allowed: finite (V)")
        d = self._dyn
        if d.nonlinear and not (d.friction or d.backlash or d.fallen[0] or d.co["lam"][0]):
            self._smooth(float(u_volts), float(dt_s))
        else:
            d.advance(float(u_volts), float(dt_s))
        self.time += dt_s
        return self.state

    def _smooth(self, u, dt):
        # _Dynamics._split for one plant without friction, backlash or load, in plain floats:
        # a period costs tens of microseconds instead of a millisecond of numpy overhead.
        d = self._dyn
        a, c, p, b = (float(d.co[k][0]) for k in ("a", "c", "p", "b"))
        sin, exp = math.sin, math.exp
        x, v, th, om = float(d.x[0]), float(d.v[0]), float(d.th[0]), float(d.om[0])
        m = max(1, math.ceil(dt / d.substep_s - 1e-9))
        h = dt / m
        h2, h6 = h / 2, h / 6
        bu = b * u

        def motor(tau):
            e = exp(-p * tau)
            g1 = (1.0 - e) / p
            w = om * e + bu * g1
            return th + om * g1 + bu * (tau - g1) / p, c * w * w

        stages = [motor(j * h2) for j in range(2 * m + 1)]
        S = [a * sin(t) for t, _ in stages]
        W = [w for _, w in stages]
        for i in range(m):
            j0, j1, j2 = 2 * i, 2 * i + 1, 2 * i + 2
            a1 = S[j0] + W[j0] * x
            x2, v2 = x + h2 * v, v + h2 * a1
            a2 = S[j1] + W[j1] * x2
            x3, v3 = x + h2 * v2, v + h2 * a2
            a3 = S[j1] + W[j1] * x3
            x4, v4 = x + h * v3, v + h * a3
            a4 = S[j2] + W[j2] * x4
            x, v = x + h6 * (v + 2 * v2 + 2 * v3 + v4), v + h6 * (a1 + 2 * a2 + 2 * a3 + a4)
        e = exp(-p * dt)
        g1 = (1.0 - e) / p
        d.x[0], d.v[0] = x, v
        d.th[0] = th + om * g1 + bu * (dt - g1) / p
        d.om[0] = om * e + bu * g1
        d.thb[0] = d.th[0]
        if d.beam_ends and abs(x) > d.L:
            d.fallen[0] = True
            d.v[0] = 0.0

    @property
    def state(self):
        """The true state [x, x_dot, theta, theta_dot] (copy)."""
        return self._dyn.state()[0].copy()

    @property
    def motor_angle(self):
        """Motor-side angle (rad); differs from the beam angle only with backlash."""
        return float(self._dyn.th[0])

    @property
    def off_beam(self):
        """Whether the spool has passed |x| > the beam's half length."""
        return bool(self._dyn.fallen[0])


# --- the loop ---------------------------------------------------------------------------------


def _reference_array(reference, t):
    if callable(reference):
        r = np.asarray(reference(t), dtype=float)
    else:
        r = np.asarray(reference, dtype=float)
    if r.ndim == 0:
        r = np.full(t.size, float(r))
    if r.shape[-1] != t.size:
        raise ValueError(
            f"reference has {r.shape[-1]} samples; allowed: a number, a callable r(t), "
            f"or {t.size} samples (duration_s*rate_hz + 1)"
        )
    if not np.isfinite(r).all():
        raise ValueError("reference contains non-finite values; allowed: finite positions (m)")
    return r


def _default_observer(params, variant, rate_hz):
    from .estimators import discrete_observer

    return discrete_observer(
        _linear(params, variant), rate_hz, np.exp(np.array([-40.0, -42.0, -44.0, -46.0]) / rate_hz)
    )


def run_loop(
    K,
    Nbar,
    *,
    coeffs,
    blocks,
    rate_hz,
    n_samples,
    reference,
    x0,
    rng,
    substep_s=1e-3,
    observer=None,
    overrides=None,
    record=True,
):
    """The vectorised sampled-data engine: n scenarios at once.

    Parameters
    ----------
    K : array_like, shape (4,) or (n, 4)
        State-feedback gains (V per state unit).
    Nbar : float or array_like, shape (n,)
        Reference gains (V/m).
    coeffs : dict
        Plant coefficients ``a, c, p, b, lam``, each a float or an (n,) array.
    blocks : bblab.blocks.Blocks
    rate_hz : float
        Controller rate (Hz).
    n_samples : int
        Number of samples N (times 0, T, …, (N−1)T).
    reference : numpy.ndarray, shape (N,) or (n, N)
        Reference (m).
    x0 : array_like, shape (4,) or (n, 4)
        Initial true states.
    rng : numpy.random.Generator
        For sensor noise.
    substep_s : float
        RK4 substep (s).
    observer : bblab.estimators.Observer, optional
        Discrete estimator (``velocity="observer"``).
    overrides : dict, optional
        Per-scenario arrays replacing block scalars: ``deadzone_V``, ``coulomb_m_s2``,
        ``static_m_s2``, ``backlash_rad``.
    record : bool
        Keep every sample of every signal (False: only x, u and the fall flags, for speed).

    Returns
    -------
    dict
        ``states`` (n, N, 4), ``control`` (n, N), measured signals (n, N) each,
        ``fell_index`` (n,) sample index of the fall or −1, ``reference`` (n, N).

    Examples
    --------
    >>> import numpy as np
    >>> from bblab.blocks import Blocks
    >>> out = run_loop([13.93, 3.25, 0.639, -0.0069], 13.93, coeffs=plant_coefficients(),
    ...                blocks=Blocks(), rate_hz=100, n_samples=301, reference=np.full(301, 0.05),
    ...                x0=np.zeros(4), rng=np.random.default_rng(0))
    >>> round(float(out["states"][0, -1, 0]), 4)
    0.05
    """
    b = blocks
    ov = overrides or {}
    T = 1.0 / rate_hz
    N = int(n_samples)
    n = int(
        max(
            np.atleast_2d(np.asarray(K, float)).shape[0],
            np.asarray(x0, float).reshape(-1, 4).shape[0],
            *(np.size(v) for v in coeffs.values()),
            *(np.size(v) for v in ov.values()),
            np.atleast_2d(reference).shape[0],
        )
    )
    K = np.broadcast_to(np.asarray(K, dtype=float).reshape(-1, 4), (n, 4))
    Nbar = np.broadcast_to(np.asarray(Nbar, dtype=float), (n,))
    r_all = np.broadcast_to(np.asarray(reference, dtype=float), (n, N))
    fr = None
    if b.friction is not None or "coulomb_m_s2" in ov:
        f = b.friction
        mu_c = ov.get("coulomb_m_s2", 0.0 if f is None else f.coulomb_m_s2)
        mu_s = ov.get("static_m_s2", mu_c if f is None else f.static_m_s2)
        fr = (mu_c, np.maximum(mu_s, mu_c), 1e-4 if f is None else f.stick_velocity_m_s)
    bl = ov.get("backlash_rad", None if b.backlash is None else b.backlash.width_rad)
    dz = np.broadcast_to(np.asarray(ov.get("deadzone_V", b.deadzone_V), float), (n,))
    use_dz = bool(np.any(dz > 0))
    dyn = _Dynamics(
        coeffs,
        n,
        nonlinear=b.nonlinear,
        friction=fr,
        backlash_rad=bl,
        substep_s=substep_s,
        beam_half_length_m=b.beam_half_length_m,
        beam_ends=b.beam_ends,
    )
    dyn.reset(np.broadcast_to(np.asarray(x0, dtype=float), (n, 4)))

    states = np.empty((n, N, 4)) if record else None
    xs = np.empty((n, N))
    us = np.empty((n, N))
    keys = ["x_meas_m", "theta_meas_rad", "x_dot_est_m_s", "theta_dot_est_rad_s", "u_cmd_V"]
    if b.ping is not None:
        keys.append("echo_us")
    if b.tilt is not None:
        keys.append("tilt_counts")
    if b.backlash is not None or "backlash_rad" in ov:
        keys.append("theta_motor_rad")
    meas = {k: np.empty((n, N)) for k in keys} if record else {}
    fell_index = np.full(n, -1)

    alpha = b.alpha
    x_prev = th_prev = vx = vt = None
    held_x = None
    u_prev = np.zeros(n)
    integ = np.zeros(n)
    if b.velocity == "observer":
        Phi, Gam = observer.sys.A, observer.sys.B[:, 0]
        Lg, Cm = observer.L, observer.C
        xbar = None
    sx, sth = b.noise_x_m, b.noise_theta_rad
    for k in range(N):
        s = dyn.state()
        if record:
            states[:, k] = s
        xs[:, k] = s[:, 0]
        xt = s[:, 0] + (rng.normal(0.0, sx, n) if sx else 0.0)
        tht = s[:, 2] + (rng.normal(0.0, sth, n) if sth else 0.0)
        if b.ping is not None:
            echo = b.ping.echo_us(xt)
            ok = b.ping.valid(echo)
            xm = np.where(ok, b.ping.position(echo), xt if held_x is None else held_x)
            held_x = xm
        else:
            xm = xt
        if b.tilt is not None:
            cnt = b.tilt.counts(tht)
            thm = b.tilt.angle(cnt)
        else:
            thm = tht
        if b.velocity == "true":
            fx, fv, ft, fw = xm, s[:, 1], thm, s[:, 3]
        elif b.velocity == "difference":
            if x_prev is None:
                vx, vt = np.zeros(n), np.zeros(n)
            else:
                vx = alpha * vx + (1 - alpha) * (xm - x_prev) / T
                vt = alpha * vt + (1 - alpha) * (thm - th_prev) / T
            x_prev, th_prev = xm, thm
            fx, fv, ft, fw = xm, vx, thm, vt
        else:
            y = np.column_stack([xm, thm])
            if xbar is None:
                xbar = np.column_stack([xm, np.zeros(n), thm, np.zeros(n)])
            xhat = xbar + (y - xbar @ Cm.T) @ Lg.T
            fx, fv, ft, fw = xhat[:, 0], xhat[:, 1], xhat[:, 2], xhat[:, 3]
        r = r_all[:, k]
        ucmd = Nbar * r - (K[:, 0] * fx + K[:, 1] * fv + K[:, 2] * ft + K[:, 3] * fw)
        if b.integral_gain:
            ucmd = ucmd + b.integral_gain * integ
            integ = integ + T * (r - xm)
        if b.delay:
            u_ctl, u_prev = u_prev, ucmd
        else:
            u_ctl = ucmd
        if b.saturation_V is not None:
            u_ctl = saturate(u_ctl, b.saturation_V)
        if b.pwm:
            u_ctl = pwm_quantize(u_ctl)
        u_mot = deadzone(u_ctl, dz) if use_dz else u_ctl
        us[:, k] = u_mot
        if record:
            meas["x_meas_m"][:, k] = xm
            meas["theta_meas_rad"][:, k] = thm
            meas["x_dot_est_m_s"][:, k] = fv
            meas["theta_dot_est_rad_s"][:, k] = fw
            meas["u_cmd_V"][:, k] = ucmd
            if b.ping is not None:
                meas["echo_us"][:, k] = echo
            if b.tilt is not None:
                meas["tilt_counts"][:, k] = cnt
            if "theta_motor_rad" in meas:
                meas["theta_motor_rad"][:, k] = dyn.th
        if b.velocity == "observer":
            xbar = xhat @ Phi.T + np.outer(u_ctl, Gam)
        if k < N - 1:
            newly = dyn.advance(u_mot, T)
            if newly.any():
                fell_index[newly] = k + 1
            if dyn.fallen.all():
                # everything fell: fill the rest with the frozen state and stop integrating
                s = dyn.state()
                if record:
                    states[:, k + 1 :] = s[:, None, :]
                    for sig in meas.values():
                        sig[:, k + 1 :] = sig[:, k : k + 1]
                xs[:, k + 1 :] = s[:, :1]
                us[:, k + 1 :] = 0.0
                break
    return {
        "states": states,
        "x": xs,
        "control": us,
        "measured": meas,
        "fell_index": fell_index,
        "reference": r_all,
    }


def simulate(
    K,
    Nbar=None,
    *,
    reference=0.05,
    duration_s=3.0,
    rate_hz=100.0,
    x0=None,
    params=None,
    variant="published",
    blocks=None,
    seed=0,
    substep_s=1e-3,
    method="auto",
    **block_options,
):
    """Simulate the sampled-data closed loop.

    Parameters
    ----------
    K : array_like, shape (4,), or bblab.design.StateFeedback
        State-feedback gain (V/m, V s/m, V/rad, V s/rad); a StateFeedback also gives Nbar.
    Nbar : float, optional
        Reference gain (V/m); default the StateFeedback's, else K[0] (the report's rule).
    reference : float, array_like or callable
        A step to this value at t = 0 (m), N samples, or r(t) evaluated on the sample times.
    duration_s : float
        Length of the run (s); N = round(duration_s·rate_hz) + 1 samples.
    rate_hz : float
        Controller rate (Hz); the report ran 100 Hz (10 Hz with serial prints).
    x0 : array_like, shape (4,), optional
        Initial true state (default at rest at the centre).
    params, variant
        Plant parameters and model variant (:mod:`bblab.model`).
    blocks : bblab.blocks.Blocks, optional
        The blocks; keyword options (e.g. ``nonlinear=True, pwm=True``) change fields of it.
    seed : int
        Seed of the sensor-noise generator.
    substep_s : float
        RK4 substep (s) for the nonlinear plant, friction or backlash.
    method : {"auto", "loop", "exact"}
        ``"exact"`` iterates the linear closed-loop matrix (ideal blocks only); ``"loop"``
        runs the general engine; ``"auto"`` picks ``"exact"`` when the blocks allow it.
    **block_options
        Fields of :class:`bblab.blocks.Blocks`.

    Returns
    -------
    bblab.result.SimResult
        Truncated at the sample where the spool left the beam (event ``"off_beam"``).

    Raises
    ------
    ValueError
        Bad rate, duration, gains, reference, block option, or ``method="exact"`` with
        non-ideal blocks.

    Examples
    --------
    >>> from bblab import design, model
    >>> d = design.place(model.linear(), [-6+6j, -6-6j, -20, -60])
    >>> r = simulate(d, reference=0.05, duration_s=3.0)
    >>> round(r.metrics.overshoot_pct, 1), round(r.metrics.settling_time_s, 2)
    (3.4, 0.76)
    >>> simulate(d, rate_hz=10, duration_s=10.0, reference=0.05).fell
    True
    """
    if hasattr(K, "K") and hasattr(K, "Nbar"):
        Nbar = K.Nbar if Nbar is None else Nbar
        K = K.K
    K = np.asarray(K, dtype=float).reshape(-1)
    if K.size != 4 or not np.isfinite(K).all():
        raise ValueError(f"K = {K.tolist()} is out of range; allowed: 4 finite gains")
    Nbar = float(K[0] if Nbar is None else Nbar)
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz = {rate_hz!r} is out of range; allowed: finite and > 0 (Hz)")
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError(
            f"duration_s = {duration_s!r} is out of range; allowed: finite and > 0 (s)"
        )
    blocks = Blocks() if blocks is None else blocks
    try:
        blocks = blocks.replace(**block_options) if block_options else blocks
    except TypeError as e:
        raise ValueError(f"unknown block option: {e}") from None
    N = round(duration_s * rate_hz) + 1
    t = np.arange(N) / rate_hz
    r = _reference_array(reference, t)
    x0 = np.zeros(4) if x0 is None else np.asarray(x0, dtype=float).reshape(4)
    if method not in ("auto", "loop", "exact"):
        raise ValueError(f"method = {method!r} is not allowed; allowed: ['auto', 'loop', 'exact']")
    observer = blocks.observer
    if blocks.velocity == "observer" and observer is None:
        observer = _default_observer(params, variant, rate_hz)
    if method == "exact" and not blocks.ideal:
        raise ValueError(
            "method='exact' needs ideal blocks (linear plant, no actuator/sensor effects)"
        )
    meta = {
        "rate_hz": float(rate_hz),
        "K": K.tolist(),
        "Nbar": Nbar,
        "variant": variant,
        "seed": seed,
        "blocks": blocks.to_dict(),
        "source": "simulation",
    }
    meta["blocks"] = {
        k: (v if not hasattr(v, "__dataclass_fields__") else str(v))
        for k, v in meta["blocks"].items()
    }
    if method == "exact" or (method == "auto" and blocks.ideal):
        res = _exact(K, Nbar, blocks, rate_hz, t, r, x0, params, variant, observer)
        meta["method"] = "exact"
    else:
        co = plant_coefficients(params, variant, load=blocks.load, centripetal=blocks.centripetal)
        out = run_loop(
            K,
            Nbar,
            coeffs=co,
            blocks=blocks,
            rate_hz=rate_hz,
            n_samples=N,
            reference=r,
            x0=x0,
            rng=np.random.default_rng(seed),
            substep_s=substep_s,
            observer=observer,
        )
        meas = {k: v[0] for k, v in out["measured"].items()}
        res = (out["states"][0], out["control"][0], meas, int(out["fell_index"][0]))
        meta["method"] = "loop"
    states, u, meas, fell = res
    events = []
    if fell >= 0:
        events.append((float(t[fell]), "off_beam", f"x = {states[fell, 0]:+.3f} m"))
        sl = slice(0, fell + 1)
        t, states, u, r = t[sl], states[sl], u[sl], r[sl]
        meas = {k: v[sl] for k, v in meas.items()}
    return SimResult(t, states, u, r, meas, events, meta)


def _exact(K, Nbar, blocks, rate_hz, t, r, x0, params, variant, observer):
    from .sampled import sampled_loop

    loop = sampled_loop(
        _linear(params, variant),
        K,
        rate_hz,
        Nbar=Nbar,
        velocity=blocks.velocity,
        alpha=blocks.alpha,
        delay=blocks.delay,
        observer=observer,
        integral_gain=blocks.integral_gain,
        sysd=_zoh(params, variant, rate_hz),
    )
    A, B = loop.A, loop.B
    N = t.size
    Z = np.empty((N, A.shape[0]))
    z = loop.initial(x0)
    AT = A.T
    for k in range(N):
        Z[k] = z
        z = z @ AT + B * r[k]
    u = Z @ loop.Cu + loop.Du * r
    states = Z[:, :4]
    fell = -1
    if blocks.beam_ends:
        out = np.nonzero(np.abs(states[:, 0]) > blocks.beam_half_length_m)[0]
        if out.size:
            fell = int(out[0])
    meas = {"x_meas_m": states[:, 0], "theta_meas_rad": states[:, 2]}
    return states, u, meas, fell
