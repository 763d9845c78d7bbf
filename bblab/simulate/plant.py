# plant.py - the continuous ball-and-beam plant: coefficients, exact ZOH or RK4 substeps, friction, backlash
"""The continuous plant between two samples of the loop.

* :func:`plant_coefficients`: a, c, p, b and λ of :mod:`bblab.model` as plain floats.
* :class:`Plant`: one plant, advanced one held input at a time; the simulated rig
  (:mod:`bblab.rig.simrig`) drives it from the firmware port :mod:`bblab.rig.firmware`
  (float32, byte-identical with the C++ core), and :class:`bblab.simulate.blocks.DiscreteController`
  (the same control law in float64) drives it in the tests against the engine.
* ``_Dynamics`` (private): n plants at once, the state as arrays, which the numpy engine of
  :func:`bblab.simulate.engine.run_loop` advances for a whole Monte-Carlo batch. A period is an
  exact ZOH step for the linear plant; with the nonlinear plant, friction or backlash the
  motor (linear under a held voltage) is solved exactly and the spool is integrated with
  fixed RK4 substeps. The spool stays where it fell once it leaves the beam.

With numba, :class:`Plant` steps through the compiled kernel (:mod:`bblab.simulate.kernel`),
the same code that runs :func:`bblab.simulate.simulate` and the batch, in a few microseconds;
without it, the numpy code above (or its scalar form for the smooth plant).

Both are reachable as ``bblab.simulate.<name>``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .. import model as _model
from . import kernel as _kernel

__all__ = ["Plant", "plant_coefficients"]


_LINEAR_CACHE = {}


def _plant_key(params):
    """The cache key of a shipped set's name: the default and "published" name the active
    plant (a student's variant, :mod:`bblab.model.active`), so it is part of the key."""
    if params is None or params == "published":
        return ("published", _model.active.plant_key())
    return (params, None)


def _linear(params, variant):
    """model.linear, cached for the shipped parameter sets (a slider calls simulate often)."""
    if params is None or isinstance(params, str):
        key = (_plant_key(params), variant)
        if key not in _LINEAR_CACHE:
            _LINEAR_CACHE[key] = _model.linear(params, variant)
        return _LINEAR_CACHE[key]
    return _model.linear(params, variant)


def _zoh(params, variant, rate_hz):
    """The ZOH plant at a rate, cached like :func:`_linear`."""
    if params is None or isinstance(params, str):
        key = ("zoh", _plant_key(params), variant, float(rate_hz))
        if key not in _LINEAR_CACHE:
            from ..design.placement import discretize, single_threaded

            with single_threaded():
                _LINEAR_CACHE[key] = discretize(_linear(params, variant), rate_hz)
        return _LINEAR_CACHE[key]
    return None


def plant_coefficients(params=None, variant="published", *, load=False, centripetal=True):
    """The plant's coefficients as a dict of floats: a, c, p, b, lam (see :mod:`bblab.model`).

    ``centripetal=False`` sets c = 0 (ẍ = a·sin θ only, as docs/report-claims.md's nonlinear check).

    Examples
    --------
    >>> round(plant_coefficients()["a"], 4)
    1.7748
    """
    shipped = params is None or (isinstance(params, str) and not params.endswith(".json")
                                 and "/" not in params and "\\" not in params)
    if shipped:  # a shipped set (a name, not a file the user may edit): read it once
        key = ("coefficients", _plant_key(params), variant, bool(load))  # the active plant too
        if key not in _LINEAR_CACHE:
            _LINEAR_CACHE[key] = _model.coefficients(params, variant, load=load)
        c = _LINEAR_CACHE[key]
    else:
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
        #: an extra acceleration of the spool (m/s², per plant): a disturbance's push
        self.push = np.zeros(self.n)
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
            from ..design.placement import single_threaded

            with single_threaded():  # n small matrices: no use for BLAS threads
                E = scipy.linalg.expm(M * dt)
            self._zoh[key] = (E[:, :4, :4], E[:, :4, 4])
        return self._zoh[key]

    def _push_gamma(self, dt):
        """∫ exp(A·τ) dτ · e_v over a held period: how a push (m/s²) moves the linear state."""
        key = ("push", round(dt, 15))
        if key not in self._zoh:
            a, p, lam = self.co["a"], self.co["p"], self.co["lam"]
            M = np.zeros((self.n, 5, 5))
            M[:, 0, 1] = 1.0
            M[:, 1, 2] = a
            M[:, 2, 3] = 1.0
            M[:, 3, 0] = -lam
            M[:, 3, 3] = -p
            M[:, 1, 4] = 1.0
            from ..design.placement import single_threaded

            with single_threaded():
                self._zoh[key] = scipy.linalg.expm(M * dt)[:, :4, 4]
        return self._zoh[key]

    def _drive(self, x, thb, wb):
        a, c = self.co["a"], self.co["c"]
        if self.nonlinear:
            return a * np.sin(thb) + c * x * wb * wb + self.push
        return a * thb + self.push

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
            S = a * np.sin(thb_j) + self.push
            W = self.co["c"] * wb_j * wb_j
        else:
            S = a * thb_j + self.push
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
            if np.any(self.push):
                s = s + self._push_gamma(dt) * self.push[:, None]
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
    friction : bblab.simulate.blocks.Friction, optional
        Coulomb and stiction on the spool.
    backlash : bblab.simulate.blocks.Backlash, optional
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
        self._st = np.zeros(_kernel.N_ST)
        self._kernel_args = {}

    def reset(self, x0=None):
        """Put the plant at rest in ``x0`` = [x, x_dot, theta, theta_dot] (default all zero)."""
        self._dyn.reset(np.zeros(4) if x0 is None else np.asarray(x0, dtype=float).reshape(1, 4))
        self.time = 0.0

    def step(self, u_volts, dt_s, push=0.0):
        """Advance by ``dt_s`` with the motor voltage held at ``u_volts``.

        Parameters
        ----------
        u_volts : float
            Motor voltage (V), applied as given (clip it yourself).
        dt_s : float
            Duration (s), > 0.
        push : float
            An extra acceleration of the spool over the step (m/s²): a disturbance's
            constant push (:class:`bblab.simulate.disturb.Push`); 0: none.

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
        if not math.isfinite(push):
            raise ValueError(f"push = {push!r} is out of range; allowed: finite (m/s^2)")
        d = self._dyn
        smooth = d.nonlinear and not (d.friction or d.backlash or d.fallen[0] or d.co["lam"][0])
        if not push and (d.exact or not d.co["lam"][0]) and _kernel.enabled():
            self._compiled(float(u_volts), float(dt_s))
        elif smooth:
            self._smooth(float(u_volts), float(dt_s), float(push))
        else:
            d.push[0] = float(push)    # the compiled kernel has no push: numpy for this step
            try:
                d.advance(float(u_volts), float(dt_s))
            finally:
                d.push[0] = 0.0
        self.time += dt_s
        return self.state

    def kick(self, dv_m_s):
        """A ball kick: add ``dv_m_s`` (m/s) to the spool's velocity now (not once it fell).

        Examples
        --------
        >>> p = Plant()
        >>> p.kick(0.05); round(float(p.state[1]), 3)
        0.05
        """
        if not math.isfinite(dv_m_s):
            raise ValueError(f"dv_m_s = {dv_m_s!r} is out of range; allowed: finite (m/s)")
        d = self._dyn
        if not d.fallen[0]:
            d.v[0] += float(dv_m_s)

    def _compiled(self, u, dt):
        # one period in the compiled kernel (bblab.simulate.kernel), the same code as run_loop's
        d = self._dyn
        key = round(dt, 15)
        args = self._kernel_args.get(key)
        if args is None:
            if len(self._kernel_args) > 64:  # jittering periods (firmware in the loop)
                self._kernel_args.clear()
            m = max(1, math.ceil(dt / d.substep_s - 1e-9))
            co = np.zeros(_kernel.N_CO)
            for col, name in ((_kernel.C_A, "a"), (_kernel.C_C, "c"), (_kernel.C_P, "p"),
                              (_kernel.C_B, "b"), (_kernel.C_LAM, "lam")):
                co[col] = d.co[name][0]
            if d.friction:
                co[_kernel.C_MUC], co[_kernel.C_MUS] = d.mu_c[0], d.mu_s[0]
            if d.backlash:
                co[_kernel.C_HALF] = d.half[0]
            tabs = np.zeros((1, 3, 2 * m + 1))
            zoh = np.zeros(20)
            if d.exact:
                Phi, Gam = d._zoh_matrices(dt)
                zoh[:16], zoh[16:] = Phi[0].reshape(16), Gam[0]
            else:
                _kernel.compiled()["motor_table"](float(co[_kernel.C_P]), dt, m, tabs[0])
            args = (co, tabs, zoh, np.zeros(1), np.ones(1, dtype=bool), np.empty((1, 2 * m + 1)),
                    np.empty((1, 2 * m + 1)), dt, m, d.exact, d.nonlinear, d.friction,
                    d.backlash, d.v_eps if d.friction else 0.0)
            self._kernel_args[key] = args
        st = self._st
        st[0], st[1], st[2], st[3], st[4] = d.x[0], d.v[0], d.th[0], d.om[0], d.thb[0]
        st[5] = 1.0 if d.fallen[0] else 0.0
        _kernel.compiled()["plant_step"](st, *args[:7], u, *args[7:])
        d.x[0], d.v[0], d.th[0], d.om[0], d.thb[0] = st[0], st[1], st[2], st[3], st[4]
        if d.beam_ends and not d.fallen[0] and abs(st[0]) > d.L:
            d.fallen[0] = True
            d.v[0] = 0.0

    def _smooth(self, u, dt, push=0.0):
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
        S = [a * sin(t) + push for t, _ in stages]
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
