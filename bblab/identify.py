# identify.py - parameter identification from a logged run: least squares with confidence intervals
"""Identify the motor and the rolling gain from a logged run (report §II, done from data).

The report took every parameter from datasheets and geometry; this module fits them
to a log instead. A log (:class:`RunLog`, read by :func:`load_log`) holds, at the loop
rate, the applied voltage u (V), the measured spool position x (m) and the measured
beam angle θ (rad). :func:`load_log` reads a rig session log (what ``Rig.step_experiment``
writes to ``data/logs/``, on the real rig or the simulated one) as well as a plain CSV of
:data:`LOG_COLUMNS`; the shipped example :data:`EXAMPLE_LOG` is a session recorded on the
simulated rig.

The model is the one of :mod:`bblab.model`, written with the quantities a fit can see::

    θ̈ = (K_m·u − θ̇)/τ                 motor: time constant τ (s), gain K_m (rad/s per V)
    ẍ = a·sin θ  [+ a·x·θ̇²/g]         spool: rolling gain a (m/s² per rad)

(τ = 1/p and K_m = b/p in the notation of :class:`bblab.model.Coefficients`.) The
centripetal term in brackets (c = a/g in both model variants) is off by default, as in
the simulated rig, :mod:`bblab.fit` and ``bblab.simulate(..., centripetal=False)``: with
the published variant θ is the motor-shaft angle, and the term would be 187.68² too
large. A log whose plant kept it says so in its metadata (``"centripetal": true``, or the
simulated rig's ``plant_options``). Fitting the wrong spool equation biases a: on noise-free
data with the term absent from the plant but present in the fit, a comes out 1.2 % high.

The voltage u_k is the one the motor sees, held over [t_k, t_k+1) (zero-order hold);
θ_k and x_k are the plant's at t_k. A rig logs the *commanded* voltage (before the PWM)
and a PING position one period old (PROTOCOL.md: the echo is used in the next step);
:meth:`RunLog.from_result` maps the first through the PWM and shifts the second.

* :func:`fit_motor` fits τ, K_m and the initial angle and rate to θ alone. Between
  samples the motor is linear, so its response is computed exactly.
* :func:`fit_rolling_gain` then fits a to x along that motor trajectory, restarting
  the spool's integration every few seconds (multiple shooting), with the motor fit's
  uncertainty carried into the interval.

Both use :func:`scipy.optimize.least_squares` and report each parameter with its standard
error from the Jacobian, s²·(JᵀJ)⁻¹, and a Student-t confidence interval
(:class:`Estimate`, :class:`FitResult`). The intervals assume white Gaussian measurement
noise and a correct model; a log from the real rig (friction, backlash, sensor
offsets) will break that assumption, which is itself worth seeing.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize, stats

from .blocks import PWM_COUNTS_PER_VOLT, pwm_quantize
from .result import SimResult

__all__ = [
    "EXAMPLE_LOG",
    "LOGS_DIR",
    "LOG_COLUMNS",
    "SESSION_PHASES",
    "Estimate",
    "FitResult",
    "RunLog",
    "fit_motor",
    "fit_rolling_gain",
    "load_log",
    "motor_response",
    "plant_response",
    "true_values",
]

#: Columns of a log CSV, in order: time (s), reference (m), applied voltage (V),
#: measured spool position (m), measured beam angle (rad).
LOG_COLUMNS = ("t_s", "r_m", "u_V", "x_m", "theta_rad")

#: The folder of the shipped example logs (``data/logs``).
LOGS_DIR = Path(__file__).resolve().parent.parent / "data" / "logs"
#: The shipped SIMULATED closed-loop run: a session log recorded through the simulated rig
#: by ``data/logs/make_example_logs.py`` (report's second design, a −4 cm step).
EXAMPLE_LOG = LOGS_DIR / "simulated-rig-session-steps.csv"
#: Codes of the ``phase`` column of a rig session log, as :data:`bblab.rig.log.PHASES`
#: (this module sits below the rig and does not import it; tests/test_identify.py checks
#: that the two agree).
SESSION_PHASES = {"idle": 0, "settle": 1, "run": 2, "after": 3}

GRAVITY = 9.8  # m/s^2, the report's g (§II); a log's metadata may override it


@dataclass(frozen=True)
class RunLog:
    """A logged run at a fixed sample rate.

    Attributes
    ----------
    time : numpy.ndarray
        Sample times (s), uniformly spaced.
    reference : numpy.ndarray
        Reference position r (m).
    voltage : numpy.ndarray
        Voltage applied over [t_k, t_k+1) (V).
    position : numpy.ndarray
        Measured spool position x (m).
    angle : numpy.ndarray
        Measured beam angle θ (rad).
    metadata : dict
        The sidecar JSON (source, whether it is simulated, seed, true values ...).
    """

    time: np.ndarray
    reference: np.ndarray
    voltage: np.ndarray
    position: np.ndarray
    angle: np.ndarray
    metadata: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        arrays = {}
        for name in ("time", "reference", "voltage", "position", "angle"):
            a = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if not np.all(np.isfinite(a)):
                raise ValueError(f"log.{name} contains non-finite values; allowed: finite numbers")
            arrays[name] = a
            object.__setattr__(self, name, a)
        n = arrays["time"].size
        if n < 10:
            raise ValueError(f"log has {n} samples; allowed: at least 10")
        for name, a in arrays.items():
            if a.size != n:
                raise ValueError(f"log.{name} has {a.size} samples but log.time has {n}; "
                                 "they must match")
        dt = np.diff(arrays["time"])
        if not (np.all(dt > 0) and np.ptp(dt) <= 1e-6 * float(np.mean(dt)) + 1e-9):
            raise ValueError("log.time is not uniformly spaced and increasing; allowed: "
                             "a fixed sample period (s)")

    @property
    def period(self):
        """The sample period T (s)."""
        return float((self.time[-1] - self.time[0]) / (self.time.size - 1))

    @property
    def rate_hz(self):
        """The sample rate 1/T (Hz)."""
        return 1.0 / self.period

    @property
    def simulated(self):
        """True when the metadata says the run came from the simulated plant."""
        return bool(self.metadata.get("simulated", False))

    def __len__(self):
        return int(self.time.size)

    @classmethod
    def from_result(cls, result, *, pwm=None, position_delay=None, command_resolution_V=1e-3,
                    metadata=None):
        """A log from a :class:`bblab.result.SimResult`: a rig session or a simulation.

        Use it on a rig session (``rig.step_experiment(...)``, or a session log read back
        with ``bblab.rig.log.load_log``) or on a ``bblab.simulate.simulate`` result. The
        measured x and θ are taken from ``result.measured`` (``x_meas_m``,
        ``theta_meas_rad``), or from the true states when they are absent. Two facts of the
        rig are undone so that u_k, θ_k and x_k belong to the same sample:

        * the rig logs the commanded voltage, but the motor sees the PWM's
          ``round(u·255/12)/(255/12)`` V (:func:`bblab.blocks.pwm_quantize`). The wire
          rounds u to ``command_resolution_V``, so a command logged within that of a
          half-count boundary could have been applied as either level; each such sample
          takes the level whose motor response fits the measured θ better (a wrong count
          shifts θ by K_m·(12/255 V)·T ≈ 14 mrad for good, far above the tilt noise).
        * the firmware uses the PING echo one period after it was triggered
          (``firmware/PROTOCOL.md``), so the logged x_k is x(t_{k−1}); the log pairs
          x_{k+d} with t_k and drops the last d samples.

        Parameters
        ----------
        result : bblab.result.SimResult
            A run at a fixed rate (a rig session with dropped frames is not).
        pwm : bool, optional
            Map the logged voltage through the PWM. Default: True for a rig session
            (``result.meta`` has ``"protocol"``), False otherwise (``bblab.simulate``
            already logs the applied voltage, after its PWM block when it has one).
        position_delay : int, optional
            Samples by which the logged position lags (>= 0). Default: 1 for a rig
            session, 0 otherwise.
        command_resolution_V : float
            Resolution of the logged command (V), >= 0: 1 mV on the wire.
        metadata : dict, optional
            Extra metadata, merged over what is taken from ``result.meta`` (``source``,
            ``simulated``, ``gravity``, ``centripetal``, ``position_delay``, ``pwm``).

        Returns
        -------
        RunLog

        Raises
        ------
        TypeError
            ``result`` has no ``time``, ``control``, ``states``.
        ValueError
            A negative delay or resolution, or too few samples left.

        Examples
        --------
        >>> from bblab import design, model, simulate
        >>> d = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])
        >>> res = simulate.simulate(d, reference=0.02, duration_s=2.0, nonlinear=True,
        ...                         centripetal=False, pwm=True)
        >>> log = RunLog.from_result(res)
        >>> len(log), log.metadata["position_delay"], log.metadata["centripetal"]
        (201, 0, False)
        """
        for name in ("time", "control", "states"):
            if not hasattr(result, name):
                raise TypeError(f"result must be a bblab.result.SimResult (no .{name}), got "
                                f"{type(result).__name__}")
        meta_in = dict(getattr(result, "meta", None) or {})
        rig = "protocol" in meta_in
        pwm = rig if pwm is None else bool(pwm)
        d = (1 if rig else 0) if position_delay is None else position_delay
        if not (isinstance(d, (int, np.integer)) and d >= 0):
            raise ValueError(f"position_delay = {position_delay!r} is out of range; allowed: "
                             "an integer >= 0 (samples)")
        d = int(d)
        if not (command_resolution_V >= 0 and math.isfinite(command_resolution_V)):
            raise ValueError(f"command_resolution_V = {command_resolution_V!r} is out of range; "
                             "allowed: finite and >= 0 (V)")
        measured = getattr(result, "measured", None) or {}
        states = np.asarray(result.states, dtype=float)
        x = np.asarray(measured.get("x_meas_m", states[:, 0]), dtype=float)
        th = np.asarray(measured.get("theta_meas_rad", states[:, 2]), dtype=float)
        u = np.asarray(result.control, dtype=float)
        n = u.size - d
        if n < 10:
            raise ValueError(f"result has {u.size} samples, {n} after position_delay = {d}; "
                             "allowed: at least 10")
        meta = {"source": meta_in.get("source", "SimResult"),
                "simulated": bool(meta_in.get("source") in ("simulation", "sim rig")
                                  or "sim" in meta_in),
                "gravity": float(meta_in.get("gravity", GRAVITY)),
                "centripetal": _centripetal_of(meta_in),
                "position_delay": d, "pwm": pwm}
        meta.update(metadata or {})
        volt = pwm_quantize(u[:n]) if pwm else u[:n].copy()
        log = cls(result.time[:n], np.asarray(result.reference, dtype=float)[:n], volt,
                  x[d:d + n], th[:n], metadata=meta)
        if pwm and command_resolution_V > 0:
            log = _resolve_pwm(log, u[:n], command_resolution_V)
        return log


def _centripetal_of(meta):
    """Whether the plant behind a result's metadata kept the x·θ̇² term (default False)."""
    blocks = meta.get("blocks")
    if isinstance(blocks, dict) and "centripetal" in blocks:
        return bool(blocks.get("nonlinear", True)) and bool(blocks["centripetal"])
    opts = (meta.get("sim") or {}).get("plant_options") or {}
    if "centripetal" in opts:
        return str(opts["centripetal"]).strip().lower() == "true"
    return bool(meta.get("centripetal", False))


def _resolve_pwm(log, command, resolution):
    """The PWM level of each sample whose logged command is ambiguous, chosen by θ.

    A command within resolution/2 of a half-count boundary may have been applied as the
    count below or above it. The motor fit is repeated with those voltages free between
    the two levels (a wrong count leaves a step of K_m·(12/255 V)·T in θ, well above the
    tilt noise), and each is then snapped to the nearer level.
    """
    c = np.abs(command) * PWM_COUNTS_PER_VOLT
    frac = c - np.floor(c)
    amb = np.nonzero(np.abs(frac - 0.5) <= 0.5 * resolution * PWM_COUNTS_PER_VOLT + 1e-9)[0]
    amb = amb[amb < command.size - 1]          # the last voltage moves no logged θ
    if amb.size == 0:
        return log
    sgn = np.where(command[amb] < 0, -1.0, 1.0)
    lo_hi = np.sort(np.vstack([sgn * np.floor(c[amb]), sgn * (np.floor(c[amb]) + 1.0)]), axis=0)
    lo_hi = lo_hi / PWM_COUNTS_PER_VOLT
    volt = log.voltage.copy()
    m = fit_motor(log)
    T = log.period

    def resid(p):
        v = volt.copy()
        v[amb] = p[4:]
        return motor_response(p[0], p[1], v, T, p[2], p[3])[0] - log.angle

    x0 = np.concatenate([[m["tau"].value, m["gain"].value, m.nuisance["theta0"],
                          m.nuisance["omega0"]], volt[amb]])
    lower = np.concatenate([[1e-5, -np.inf, -np.inf, -np.inf], lo_hi[0]])
    upper = np.concatenate([[np.inf] * 4, lo_hi[1]])
    res = optimize.least_squares(resid, np.clip(x0, lower, upper), bounds=(lower, upper),
                                 x_scale="jac", xtol=1e-10, ftol=1e-10)
    snapped = np.where(np.abs(res.x[4:] - lo_hi[0]) <= np.abs(res.x[4:] - lo_hi[1]),
                       lo_hi[0], lo_hi[1])
    changed = int(np.count_nonzero(~np.isclose(snapped, volt[amb])))
    volt[amb] = snapped
    meta = dict(log.metadata, pwm_ambiguous=int(amb.size), pwm_resolved_by_angle=changed)
    return RunLog(log.time, log.reference, volt, log.position, log.angle, meta)


def load_log(path, *, phases=("run",)):
    """Read a logged run: a rig session log, or a CSV of :data:`LOG_COLUMNS`, with its ``.json``.

    A rig session log (the ``session-…``/``simulated-session-…`` CSV that
    ``Rig.step_experiment`` writes, recognised by its ``time_s`` and ``phase`` columns) is
    read with :meth:`bblab.result.SimResult.from_csv`, as ``bblab.rig.log.load_log`` reads
    it: the rows of ``phases`` are kept, the ``.json`` beside it becomes the metadata, and
    :meth:`RunLog.from_result` turns it into a log (commanded voltage through the PWM,
    the PING's one-period delay undone). The JSON's keys (label, seed, true values …) are
    kept in ``metadata``, under those :meth:`RunLog.from_result` sets.

    Parameters
    ----------
    path : str or Path
        The CSV file; ``<same stem>.json`` next to it is read when present.
    phases : sequence of str
        For a session log: the phases to keep (keys of :data:`SESSION_PHASES`); the
        default is the recorded step alone, as ``bblab.rig.log.load_log``. Their rows must
        form one run at a fixed rate.

    Returns
    -------
    RunLog

    Raises
    ------
    ValueError
        A missing file, a missing column, a non-numeric value (naming row and column), an
        unknown phase, or no rows of the phases asked for.

    Examples
    --------
    >>> log = load_log(EXAMPLE_LOG)
    >>> log.simulated, round(log.rate_hz), len(log), log.metadata["position_delay"]
    (True, 100, 800, 1)
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"log file {path.name!r} does not exist")
    with path.open(newline="", encoding="utf-8") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ValueError(f"log file {path.name!r} is empty")
    header = [h.strip() for h in rows[0]]
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text(encoding="utf-8")) if meta_path.is_file() else {}
    if "time_s" in header and "phase" in header:
        return _load_session(path, meta, phases)
    missing = [c for c in LOG_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"log file {path.name!r} has no column {missing[0]!r}; "
                         f"required: {list(LOG_COLUMNS)} (or a rig session log)")
    idx = [header.index(c) for c in LOG_COLUMNS]
    data = np.empty((len(rows) - 1, len(LOG_COLUMNS)))
    for i, row in enumerate(rows[1:]):
        for j, k in enumerate(idx):
            try:
                data[i, j] = float(row[k])
            except (ValueError, IndexError):
                raise ValueError(f"log file {path.name!r}, row {i + 2}, column "
                                 f"{LOG_COLUMNS[j]!r}: not a number") from None
    return RunLog(*data.T, metadata=meta)


def _load_session(path, meta, phases):
    """A rig session log as a RunLog, through SimResult.from_csv and RunLog.from_result."""
    bad = [p for p in phases if p not in SESSION_PHASES]
    if bad or not phases:
        raise ValueError(f"phases = {tuple(phases)!r} is out of range; allowed: a non-empty "
                         f"selection of {list(SESSION_PHASES)}")
    try:
        res = SimResult.from_csv(path)
    except ValueError as e:
        raise ValueError(f"log file {path.name!r} is not a rig session log: {e}") from None
    keep = np.isin(res.measured["phase"], [SESSION_PHASES[p] for p in phases])
    if not np.any(keep):
        raise ValueError(f"log file {path.name!r} has no rows of phases {tuple(phases)!r}")
    run = SimResult(res.time[keep], res.states[keep], res.control[keep], res.reference[keep],
                    {k: v[keep] for k, v in res.measured.items()},
                    [tuple(e) for e in meta.get("events", [])], meta)
    log = RunLog.from_result(run)
    return RunLog(log.time, log.reference, log.voltage, log.position, log.angle,
                  metadata={**meta, **log.metadata})


def _check_motor(tau, gain):
    if not (math.isfinite(tau) and tau > 0):
        raise ValueError(f"tau = {tau!r} is out of range; allowed: finite and > 0 (s)")
    if not math.isfinite(gain):
        raise ValueError(f"gain = {gain!r} is out of range; allowed: finite (rad/s per V)")


def motor_response(tau, gain, voltage, period, theta0=0.0, omega0=0.0):
    """The exact sampled response of θ̈ = (K_m·u − θ̇)/τ to a zero-order-held voltage.

    Over one sample, with e = exp(−T/τ) and w = K_m·u_k::

        ω_{k+1} = w + (ω_k − w)·e
        θ_{k+1} = θ_k + w·T + (ω_k − w)·τ·(1 − e)

    Parameters
    ----------
    tau : float
        Motor time constant τ (s), > 0.
    gain : float
        Motor gain K_m (rad/s per V).
    voltage : array_like, shape (n,)
        u_k applied over [t_k, t_k+1) (V).
    period : float
        Sample period T (s).
    theta0, omega0 : float
        θ (rad) and θ̇ (rad/s) at t_0.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        θ_k (rad) and θ̇_k (rad/s) at the n sample times.

    Raises
    ------
    ValueError
        A non-positive τ or period.

    Examples
    --------
    >>> th, om = motor_response(0.01, 30.0, [1.0] * 201, 0.005)
    >>> round(float(om[-1]), 4), round(float(th[-1]), 4)
    (30.0, 29.7)
    """
    _check_motor(float(tau), float(gain))
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"period = {period!r} is out of range; allowed: finite and > 0 (s)")
    u = np.asarray(voltage, dtype=float).reshape(-1)
    e = math.exp(-period / tau)
    w = gain * u
    n = u.size
    # ω is a first-order recursion: ω_k = e^k ω_0 + Σ_j e^(k-1-j) (1-e) w_j; solve it with
    # scipy.signal.lfilter (exact, vectorised), then θ from its increments.
    from scipy.signal import lfilter

    om = np.empty(n)
    om[0] = omega0
    if n > 1:
        zi = np.array([e * omega0])
        om[1:] = lfilter([1.0 - e], [1.0, -e], w[:-1], zi=zi)[0]
    dth = w[:-1] * period + (om[:-1] - w[:-1]) * tau * (1.0 - e)
    th = np.concatenate([[theta0], theta0 + np.cumsum(dth)])
    return th, om


def plant_response(tau, gain, rolling_gain, voltage, period, x0=(0.0, 0.0, 0.0, 0.0), *,
                   gravity=GRAVITY, substeps=4, centripetal=False):
    """The sampled response of the full plant (motor exact, spool by RK4 substeps).

    ẍ = a·sin θ (+ a·x·θ̇²/g with ``centripetal``) is integrated with ``substeps`` RK4 steps per sample along
    the exact motor trajectory θ(t), θ̇(t) (which is known in closed form between samples).

    Parameters
    ----------
    tau, gain : float
        Motor time constant (s) and gain (rad/s per V).
    rolling_gain : float
        a (m/s² per rad).
    voltage : array_like, shape (n,)
        ZOH voltage (V).
    period : float
        Sample period (s).
    x0 : sequence of 4 float
        Initial (x, ẋ, θ, θ̇) (m, m/s, rad, rad/s).
    gravity : float
        g (m/s²).
    substeps : int
        RK4 steps per sample (>= 1).
    centripetal : bool
        Include the x·θ̇² term (as :func:`bblab.model.nonlinear_rhs` does; the simulated
        rig leaves it out for the published variant).

    Returns
    -------
    numpy.ndarray, shape (4, n)
        x, ẋ, θ, θ̇ at the sample times.

    Examples
    --------
    >>> y = plant_response(0.0086, 30.1, 1.7748, [0.0] * 101, 0.01, (0.0, 0.0, 0.1, 0.0))
    >>> round(float(y[0, -1]), 4)       # x = a sin(0.1) t²/2 at t = 1 s
    0.0886
    """
    x0 = [float(v) for v in x0]
    th, om, sin_th, om2 = _stage_signals(tau, gain, voltage, period, x0[2], x0[3], substeps)
    a = float(rolling_gain)
    c = a / gravity if centripetal else 0.0
    xv = _spool_rk4(a * sin_th, c * om2, th.size, substeps, period / substeps,
                    [(x0[0], x0[1], 1.0)], {0})
    return np.vstack([xv, th, om])


@dataclass(frozen=True)
class Estimate:
    """One fitted parameter.

    Attributes
    ----------
    name : str
    value : float
        The least-squares estimate (in ``unit``).
    std_error : float
        Its standard error from the Jacobian (in ``unit``).
    ci_low, ci_high : float
        The confidence interval (in ``unit``).
    level : float
        Confidence level of the interval (e.g. 0.95).
    unit : str
    """

    name: str
    value: float
    std_error: float
    ci_low: float
    ci_high: float
    level: float
    unit: str

    def contains(self, value):
        """Whether ``value`` lies inside the confidence interval."""
        return bool(self.ci_low <= float(value) <= self.ci_high)

    @property
    def half_width(self):
        """Half the interval's width (in ``unit``)."""
        return 0.5 * (self.ci_high - self.ci_low)

    def __str__(self):
        return (f"{self.name} = {self.value:.5g} ± {self.half_width:.2g} {self.unit} "
                f"({self.level:.0%} CI [{self.ci_low:.5g}, {self.ci_high:.5g}])")


@dataclass(frozen=True)
class FitResult:
    """The result of a least-squares identification.

    Attributes
    ----------
    estimates : dict of str -> Estimate
        The physical parameters (``tau`` and ``gain``, or ``rolling_gain``).
    nuisance : dict of str -> float
        Fitted initial conditions.
    covariance : numpy.ndarray
        Covariance of all fitted quantities, in the order of ``names``.
    names : tuple of str
    noise : dict of str -> float
        Residual standard deviation per channel (rad for ``angle``, m for ``position``).
    n_samples : int
        Number of residuals.
    dof : int
        Degrees of freedom (residuals minus parameters).
    predicted : dict of str -> numpy.ndarray
        The fitted model's θ (and x) at the sample times.
    success : bool
        Whether the optimizer converged.
    """

    estimates: dict
    nuisance: dict
    covariance: np.ndarray = field(repr=False)
    names: tuple
    noise: dict
    n_samples: int
    dof: int
    predicted: dict = field(repr=False)
    success: bool

    def __getitem__(self, name):
        return self.estimates[name]

    @property
    def motor_pole(self):
        """p = 1/τ (1/s)."""
        return 1.0 / self.estimates["tau"].value

    @property
    def input_gain(self):
        """b = K_m/τ (rad/s² per V)."""
        return self.estimates["gain"].value / self.estimates["tau"].value

    def table(self, digits=5):
        """The estimates as fixed-precision lines, one per parameter (deterministic text)."""
        lines = []
        for e in self.estimates.values():
            lines.append(f"{e.name:<13} {e.value:.{digits}g} {e.unit}  ±{e.half_width:.2g}  "
                         f"[{e.ci_low:.{digits}g}, {e.ci_high:.{digits}g}] ({e.level:.0%} CI)")
        return "\n".join(lines)


#: (name, unit) of the physical parameters.
_UNITS = {"tau": "s", "gain": "rad/s/V", "rolling_gain": "m/s^2/rad"}


def _estimates(names, x, cov, dof, level, physical):
    q = float(stats.t.ppf(0.5 * (1.0 + level), dof))
    out = {}
    for i, name in enumerate(names):
        if name in physical:
            se = float(math.sqrt(max(cov[i, i], 0.0)))
            out[name] = Estimate(name, float(x[i]), se, float(x[i] - q * se), float(x[i] + q * se),
                                 float(level), _UNITS[name])
    return out


def _covariance(res, n_params):
    J = res.jac
    dof = res.fun.size - n_params
    s2 = float(2.0 * res.cost / dof)
    # pseudo-inverse through the SVD: robust when a nuisance direction is weak
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    tol = np.finfo(float).eps * max(J.shape) * sv[0]
    sv = sv[sv > tol]
    vt = vt[: sv.size]
    return (vt.T / sv**2) @ vt * s2, dof


def _check_log(log):
    if not isinstance(log, RunLog):
        raise TypeError(f"log must be a bblab.identify.RunLog, got {type(log).__name__}")
    return log


def _check_level(level):
    if not (0.0 < level < 1.0):
        raise ValueError(f"level = {level!r} is out of range; allowed: 0 < level < 1")


def fit_motor(log, tau0=0.01, gain0=30.0, *, level=0.95):
    """Fit the motor's time constant and gain to the logged beam angle.

    Minimises Σ (θ_meas − θ_model)² over τ, K_m, θ(0), θ̇(0), with θ_model from
    :func:`motor_response` driven by the logged voltage.

    Parameters
    ----------
    log : RunLog
    tau0 : float
        Starting guess for τ (s), > 0. The datasheet gives J_sys·R/K_t² ≈ 0.0086 s.
    gain0 : float
        Starting guess for K_m (rad/s per V). The datasheet gives 1/K_t ≈ 30 rad/s per V.
    level : float
        Confidence level of the intervals.

    Returns
    -------
    FitResult
        ``estimates["tau"]``, ``estimates["gain"]``; ``nuisance`` θ0, ω0.

    Raises
    ------
    TypeError
        ``log`` is not a :class:`RunLog`.
    ValueError
        A bad starting guess or level.

    Examples
    --------
    >>> log = load_log(EXAMPLE_LOG)
    >>> fit = fit_motor(log)
    >>> fit["tau"].contains(log.metadata["true"]["tau_s"])
    True
    """
    log = _check_log(log)
    _check_motor(float(tau0), float(gain0))
    _check_level(level)
    T = log.period
    th_meas = log.angle

    def resid(p):
        th, _ = motor_response(p[0], p[1], log.voltage, T, p[2], p[3])
        return th - th_meas

    x0 = np.array([tau0, gain0, th_meas[0], 0.0])
    lower = np.array([1e-5, -np.inf, -np.inf, -np.inf])
    res = optimize.least_squares(resid, x0, bounds=(lower, np.inf), x_scale="jac",
                                 xtol=1e-12, ftol=1e-12, gtol=1e-12)
    names = ("tau", "gain", "theta0", "omega0")
    cov, dof = _covariance(res, len(names))
    th, _ = motor_response(res.x[0], res.x[1], log.voltage, T, res.x[2], res.x[3])
    noise = {"angle": float(np.std(th - th_meas, ddof=len(names)))}
    return FitResult(_estimates(names, res.x, cov, dof, level, ("tau", "gain")),
                     {"theta0": float(res.x[2]), "omega0": float(res.x[3])}, cov, names, noise,
                     int(res.fun.size), int(dof), {"angle": th}, bool(res.success))


def _stage_signals(tau, gain, voltage, period, theta0, omega0, substeps):
    """θ, θ̇ at the samples, and sin θ, θ̇² at every RK4 stage time (offsets 0, h/2, h of
    each substep), all along the exact motor trajectory."""
    th, om = motor_response(tau, gain, voltage, period, theta0, omega0)
    u = np.asarray(voltage, dtype=float).reshape(-1)
    h = period / substeps
    offs = (np.arange(substeps)[:, None] * h + np.array([0.0, 0.5 * h, h])[None, :]).ravel()
    e = np.exp(-offs / tau)
    w = gain * u[:-1, None]
    d = om[:-1, None] - w
    th_s = th[:-1, None] + w * offs + d * tau * (1.0 - e)
    om_s = w + d * e
    return th, om, np.sin(th_s).reshape(-1), (om_s**2).reshape(-1)


def _spool_rk4(forcing, stiffness, n, substeps, h, initial, restarts):
    """RK4 of ẍ = f·F(t) + S(t)·x for several initial states at once, restarted at samples.

    ``forcing`` F and ``stiffness`` S are given at every stage time (3 per substep, as
    :func:`_stage_signals` lays them out); ``initial`` is a list of (x₀, ẋ₀, f), f = 1 for
    the forced equation and 0 for a free one; at every sample index in ``restarts`` the
    states start again from ``initial``. Returns x and ẋ of each state at the n samples,
    shape (2·len(initial), n), rows x, ẋ of the first state, then of the second, ...
    """
    F = np.asarray(forcing, dtype=float).tolist()  # Python floats: fast scalar arithmetic
    S = np.asarray(stiffness, dtype=float).tolist()
    init = [float(c) for x, v, _ in initial for c in (x, v)]
    pairs = [(2 * j, float(f)) for j, (_, _, f) in enumerate(initial)]
    rows = []
    st = init
    i = 0
    for k in range(n):
        if k in restarts:
            st = init
        rows.append(st)
        if k == n - 1:
            break
        for _ in range(substeps):
            f0, f1, f2 = F[i], F[i + 1], F[i + 2]
            s0, s1, s2 = S[i], S[i + 1], S[i + 2]
            new = []
            for j, fj in pairs:
                x, v = st[j], st[j + 1]
                k1x, k1v = v, fj * f0 + s0 * x
                xm, vm = x + 0.5 * h * k1x, v + 0.5 * h * k1v
                k2x, k2v = vm, fj * f1 + s1 * xm
                xm, vm = x + 0.5 * h * k2x, v + 0.5 * h * k2v
                k3x, k3v = vm, fj * f1 + s1 * xm
                xe, ve = x + h * k3x, v + h * k3v
                k4x, k4v = ve, fj * f2 + s2 * xe
                new.append(x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x))
                new.append(v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))
            st = new
            i += 3
    return np.array(rows).T


def _segments(n, seg):
    """Segment start indices: every ``seg`` samples, a tail under 10 samples joins the last."""
    starts = list(range(0, n, seg))
    if len(starts) > 1 and n - starts[-1] < 10:
        starts.pop()
    return starts


def _spool_basis(a, sin_th, om2, n, starts, substeps, period, gravity):
    """ψ, φ₁, φ₂ of ẍ = a sin θ + (a/g) θ̇² x at the samples, restarted at ``starts``
    (``gravity`` None: no centripetal term).

    ψ is the forced response from rest, φ₁ and φ₂ the free responses to x = 1 and ẋ = 1,
    so on each segment x = ψ + x₀ φ₁ + v₀ φ₂ (the equation is linear in x).
    """
    stiffness = a / gravity * om2 if gravity is not None else np.zeros_like(om2)
    xv = _spool_rk4(a * sin_th, stiffness, n, substeps, period / substeps,
                    [(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)], set(starts))
    return xv[0::2]


def _projected(a, signals, x_meas, starts, substeps, period, gravity):
    """Residual of x after the best x₀, v₀ on every segment (variable projection)."""
    n = x_meas.size
    B = _spool_basis(a, signals[0], signals[1], n, starts, substeps, period, gravity)
    r = np.empty(n)
    fit = np.empty(n)
    for start, stop in zip(starts, list(starts[1:]) + [n]):
        sl = slice(start, stop)
        y = x_meas[sl] - B[0, sl]
        M = np.column_stack([B[1, sl], B[2, sl]])
        c, *_ = np.linalg.lstsq(M, y, rcond=None)
        r[sl] = y - M @ c
        fit[sl] = B[0, sl] + M @ c
    return r, fit


def _solve_rolling_gain(signals, x_meas, starts, substeps, period, gravity, a0, bounds):
    res = optimize.least_squares(
        lambda p: _projected(p[0], signals, x_meas, starts, substeps, period, gravity)[0],
        [a0], bounds=([bounds[0]], [bounds[1]]), xtol=1e-12, ftol=1e-12, gtol=1e-12)
    return float(res.x[0]), bool(res.success), res.jac[:, 0]


def fit_rolling_gain(log, motor=None, rolling_gain0=1.8, *, segment_s=2.0, level=0.95,
                     substeps=2, gravity=None, bounds=(0.1, 20.0), centripetal=None):
    """Fit the rolling gain a to the logged spool position, given the motor fit.

    The beam angle θ(t) is taken from the motor model fitted by :func:`fit_motor`
    (noise-free, known between samples). The spool equation ẍ = a·sin θ (+ a·x·θ̇²/g
    with ``centripetal``) is linear in x, so on each segment of ``segment_s`` seconds the position is
    x = ψ_a + x₀·φ₁ + v₀·φ₂; for every trial a the segment's x₀, v₀ come from linear least
    squares (variable projection) and a minimises the remaining sum of squares.

    Restarting every segment (multiple shooting) keeps a small error in θ from growing
    through the double integration for the whole run.

    The variance combines the fit's own, s²/|∂r/∂a|² (the Jacobian of the projected
    residual), with the motor fit's
    uncertainty propagated through ∂a/∂(τ, K_m, θ₀, θ̇₀) (the two channels have
    independent noise, so the two parts add).

    Parameters
    ----------
    log : RunLog
    motor : FitResult, optional
        A :func:`fit_motor` result for this log (fitted here if omitted).
    rolling_gain0 : float
        Starting guess for a (m/s² per rad); Eq. 7 prints 1.7758.
    segment_s : float
        Segment length (s), at least 10 samples.
    level : float
        Confidence level.
    substeps : int
        RK4 substeps per sample (2 at 100 Hz integrates to about 1e-5 of a).
    gravity : float, optional
        g (m/s²); default the log's metadata ``gravity`` or 9.8.
    bounds : (float, float)
        Search interval for a (m/s² per rad).
    centripetal : bool, optional
        Include the x·θ̇² term; default the log's metadata ``centripetal``, else False
        (the simulated rig and :mod:`bblab.fit` leave it out for the published variant).
        It must match the plant: the wrong choice biases a.

    Returns
    -------
    FitResult
        ``estimates["rolling_gain"]``; ``predicted["position"]``; ``noise["position"]``;
        ``nuisance["segments"]``, the number of segments.

    Raises
    ------
    TypeError
        ``log`` is not a :class:`RunLog`.
    ValueError
        A segment shorter than 10 samples, a bad level or bounds.

    Examples
    --------
    >>> log = load_log(EXAMPLE_LOG)
    >>> fit = fit_rolling_gain(log)
    >>> fit["rolling_gain"].contains(log.metadata["true"]["rolling_gain"])
    True
    """
    log = _check_log(log)
    _check_level(level)
    if not (0 < bounds[0] < bounds[1] and math.isfinite(bounds[1])):
        raise ValueError(f"bounds = {bounds!r} is out of range; allowed: 0 < low < high "
                         "(m/s^2 per rad)")
    T = log.period
    seg = round(segment_s / T)
    if seg < 10:
        raise ValueError(f"segment_s = {segment_s!r} is out of range; allowed: at least 10 "
                         f"samples (>= {10 * T:g} s)")
    g = float(gravity if gravity is not None else log.metadata.get("gravity", GRAVITY))
    if centripetal is None:
        centripetal = bool(log.metadata.get("centripetal", False))
    g = g if centripetal else None      # _spool_basis: no x·θ̇² term
    if motor is None:
        motor = fit_motor(log, level=level)
    mp = np.array([motor["tau"].value, motor["gain"].value, motor.nuisance["theta0"],
                   motor.nuisance["omega0"]])
    x_meas = log.position
    starts = _segments(x_meas.size, seg)

    if not (bounds[0] < rolling_gain0 < bounds[1]):
        raise ValueError(f"rolling_gain0 = {rolling_gain0!r} is out of range; allowed: inside "
                         f"bounds {bounds!r} (m/s^2 per rad)")

    def solve(p, a0):
        sig = _stage_signals(p[0], p[1], log.voltage, T, p[2], p[3], substeps)[2:]
        return _solve_rolling_gain(sig, x_meas, starts, substeps, T, g, a0, bounds), sig

    (a, ok, jac), sig = solve(mp, rolling_gain0)
    r, fit = _projected(a, sig, x_meas, starts, substeps, T, g)
    n_seg = len(starts)
    dof = x_meas.size - 1 - 2 * n_seg
    s2 = float(r @ r) / dof
    var_own = s2 / float(jac @ jac)
    # the motor fit's uncertainty, propagated by central differences of the re-solved a
    grad = np.zeros(4)
    steps = np.sqrt(np.maximum(np.diag(motor.covariance), 0.0))
    for i in range(4):
        if steps[i] == 0:
            continue
        hi, lo = mp.copy(), mp.copy()
        hi[i] += steps[i]
        lo[i] -= steps[i]
        grad[i] = (solve(hi, a)[0][0] - solve(lo, a)[0][0]) / (2.0 * steps[i])
    var_motor = float(grad @ motor.covariance @ grad)
    cov = np.array([[var_own + var_motor]])
    est = _estimates(("rolling_gain",), [a], cov, dof, level, ("rolling_gain",))
    return FitResult(est, {"segments": n_seg}, cov, ("rolling_gain",),
                     {"position": float(math.sqrt(s2))}, int(x_meas.size), int(dof),
                     {"position": fit, "angle": motor.predicted["angle"]}, ok)


def true_values(params=None, variant="published"):
    """τ, K_m and a that :mod:`bblab.model` implies for a parameter set: what a fit should find.

    Parameters
    ----------
    params : Params or str, optional
        Default ``"published"``.
    variant : {"published", "corrected"}

    Returns
    -------
    dict
        ``tau_s`` (s), ``gain_rad_per_s_per_V`` (rad/s per V), ``rolling_gain`` (m/s² per rad).

    Examples
    --------
    >>> v = true_values()
    >>> round(v["tau_s"] * 1e3, 3), round(v["gain_rad_per_s_per_V"], 2), round(v["rolling_gain"], 4)
    (8.617, 30.12, 1.7748)
    """
    from . import model

    c = model.coefficients(params, variant)
    return {"tau_s": 1.0 / c.motor_pole, "gain_rad_per_s_per_V": c.input_gain / c.motor_pole,
            "rolling_gain": c.rolling_gain}
