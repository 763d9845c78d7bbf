# engine.py - the vectorised sampled-data engine: sensors, estimator, control law, actuator chain, plant
"""The loop a microcontroller runs, for n scenarios at once (the report's Simulink diagram).

Sample k, at t_k = k/f_s: the sensors read the state, the controller computes
u = Nbar·r − K·x̂ (+ Ki·∫(r − x)), the actuator chain (saturation → PWM → deadzone)
shapes it, and the plant (:mod:`bblab.simulate.plant`) runs with it held until t_{k+1} (one
sample later with ``delay=True``).

:func:`run_loop` is the engine behind both :func:`bblab.simulate.simulate` (one scenario)
and :func:`bblab.simulate.batch.monte_carlo` (a Monte-Carlo of many). It runs the compiled
kernel of :mod:`bblab.simulate.kernel` (one machine-code loop per scenario, the scenarios
split between threads) when numba is there, else the same loop in numpy (one Python loop over
samples, numpy arrays over scenarios); the two agree to round-off
(``tests/test_kernel.py``). The private helpers above it check and prepare a
run's inputs for both of those front ends: every number must be finite (NaN and infinity
raise ValueError naming the argument), and a run must fit the memory budget.

Memory budget
-------------
A run's arrays grow as scenarios × samples, so a typo (``n=1_000_000_000``, or a duration
of 1e308 s) would try to allocate terabytes.  :func:`check_memory` estimates the bytes a
run needs from :data:`BYTES_PER_SCENARIO_SAMPLE` and refuses, BEFORE allocating, a run
beyond the budget: ``memory_budget=`` of :func:`run_loop`, :func:`bblab.simulate.simulate`
and :func:`bblab.simulate.batch.monte_carlo` (``--memory-budget`` on the command line),
else the environment variable ``BBLAB_MEMORY_BUDGET``, else
:data:`MEMORY_BUDGET_DEFAULT` (2 GiB).
"""

from __future__ import annotations

import math
import os
import re

import numpy as np

from . import kernel as _kernel
from .blocks import Blocks, deadzone, pwm_quantize, saturate
from .plant import _Dynamics, _linear
from .sensors import TiltSensor

__all__ = [
    "BYTES_PER_SCENARIO",
    "BYTES_PER_SCENARIO_SAMPLE",
    "MEMORY_BUDGET_DEFAULT",
    "MEMORY_BUDGET_ENV",
    "check_memory",
    "estimate_bytes",
    "memory_budget",
    "parse_size",
    "run_loop",
]


# --- the memory budget ------------------------------------------------------------------------

#: Default memory budget of one run (bytes): 2 GiB, a quarter of a small laptop.
MEMORY_BUDGET_DEFAULT = 2 * 1024**3

#: Environment variable that sets the budget (``"8GiB"``, ``"512M"``, ``"3e9"``).
MEMORY_BUDGET_ENV = "BBLAB_MEMORY_BUDGET"

#: Peak bytes per scenario and sample, by ``record``.  Measured with tracemalloc (peak of
#: traced memory, numpy's arrays included) over monte_carlo and simulate runs:
#:
#: * ``record=False`` (what ``bblab simulate --batch`` uses): the x array, 8 B, and nothing
#:   else that grows with n·N (the kernel keeps a scenario's state in registers, the peak |u|
#:   is taken on the way, and the step metrics work a block of rows at a time,
#:   :data:`METRICS_BLOCK_BYTES`): 8.9 B at n = 1000, N = 501 (the per-scenario arrays
#:   included);
#: * ``record=True`` (and every :func:`bblab.simulate.simulate` run, n = 1): 121 B
#:   (+ the 4 states, 32 B, and 5 measured signals, 40 B), 138.6 B with every block on
#:   (3 more signals); one simulate run measured 88 B (exact) to 152 B per sample.
#:
#: The figures used round these up: 10 B (25 % above x alone) and 192 B (26 % above).
BYTES_PER_SCENARIO_SAMPLE = {False: 10, True: 192}

#: Peak bytes per scenario independent of the length (sampled coefficients, the plant's
#: state, the kernel's per-scenario rows): measured 437-449 B with the kernel, 65 B (linear)
#: to 462 B (every block on) with the numpy engine; rounded up.
BYTES_PER_SCENARIO = 512

#: Bytes of the step-metric temporaries of a batch without ``record`` (one block of rows of
#: :func:`bblab.core.metrics.batch_step_metrics`, ~5 temporaries of 2**13 elements; rounded up).
METRICS_BLOCK_BYTES = 40 * 2**13

_SIZE = re.compile(r"^\s*([0-9.eE+]+)\s*(?:([kKmMgGtT])(?:i?B)?|B)?\s*$")


def parse_size(text):
    """A memory size in bytes: a number, optionally with K, M, G or T (powers of 1024).

    Parameters
    ----------
    text : str or float
        ``"2GiB"``, ``"2G"``, ``"512MiB"``, ``"1.5e9"``, ``3e9`` ...

    Returns
    -------
    int
        Bytes, > 0.

    Raises
    ------
    ValueError
        Text that is not a size, or a size that is not finite and > 0.

    Examples
    --------
    >>> parse_size("2GiB"), parse_size("512M"), parse_size("1e6")
    (2147483648, 536870912, 1000000)
    """
    allowed = "a finite size > 0: bytes, or a number with K, M, G or T (KiB .. TiB), e.g. 8GiB"
    if isinstance(text, (int, float, np.integer, np.floating)) and not isinstance(text, bool):
        value, unit = float(text), ""
    else:
        m = _SIZE.match(str(text))
        if not m:
            raise ValueError(f"memory budget = {text!r} is not a size; allowed: {allowed}")
        try:
            value = float(m.group(1))
        except ValueError:
            raise ValueError(
                f"memory budget = {text!r} is not a size; allowed: {allowed}"
            ) from None
        unit = (m.group(2) or "").upper()
    size = value * 1024 ** ("KMGT".index(unit) + 1 if unit else 0)
    if not (math.isfinite(size) and size >= 1):
        raise ValueError(f"memory budget = {text!r} is out of range; allowed: {allowed}")
    return int(size)


def memory_budget(budget=None):
    """The budget in bytes: ``budget`` if given, else ``$BBLAB_MEMORY_BUDGET``, else 2 GiB.

    Examples
    --------
    >>> memory_budget("1GiB")
    1073741824
    """
    if budget is not None:
        return parse_size(budget)
    env = os.environ.get(MEMORY_BUDGET_ENV, "").strip()
    if not env:
        return MEMORY_BUDGET_DEFAULT
    try:
        return parse_size(env)
    except ValueError as e:
        raise ValueError(f"{MEMORY_BUDGET_ENV}: {e}") from None


def estimate_bytes(n, n_samples, record=False):
    """Estimated peak bytes of a run of n scenarios and N samples (may be inf).

    Examples
    --------
    >>> estimate_bytes(1000, 301)
    3849680
    """
    fixed = 0
    if not record:  # one block of metric rows, at least one row long
        blocks = math.ceil(n_samples / 2**13) if math.isfinite(n_samples) else math.inf
        fixed = METRICS_BLOCK_BYTES * max(1, blocks)
    return n * (n_samples * BYTES_PER_SCENARIO_SAMPLE[bool(record)] + BYTES_PER_SCENARIO) + fixed


def _size_text(b):
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if b < 1024 or unit == "PiB":
            return f"{b:.0f} B" if unit == "B" else f"{b:.3g} {unit}"
        b /= 1024.0
    return ""  # pragma: no cover


def check_memory(n, n_samples, *, record=False, budget=None):
    """Refuse, before allocating, a run whose estimated memory is beyond the budget.

    Parameters
    ----------
    n : int
        Scenarios.
    n_samples : int or float
        Samples per scenario (a float, possibly inf, before it is known to fit).
    record : bool
        Whether every signal is kept (:data:`BYTES_PER_SCENARIO_SAMPLE`).
    budget : int, float or str, optional
        Bytes or a size text; default :func:`memory_budget`.

    Returns
    -------
    float
        The estimate (bytes).

    Raises
    ------
    ValueError
        Stating the estimate, the budget and how to raise it.

    Examples
    --------
    >>> check_memory(10**9, 301, budget="2GiB")
    Traceback (most recent call last):
    ...
    ValueError: the run needs about 3.2 TiB (1000000000 scenarios x 301 samples x 10 B + 512 B per scenario), beyond the memory budget of 2 GiB; allowed: runs within the budget: use fewer scenarios, a shorter duration or a lower rate, or raise the budget with memory_budget= (bblab simulate --memory-budget SIZE) or the environment variable BBLAB_MEMORY_BUDGET=SIZE, e.g. 8GiB
    """
    limit = memory_budget(budget)
    need = estimate_bytes(float(n), float(n_samples), record)
    if not need <= limit:
        per = BYTES_PER_SCENARIO_SAMPLE[bool(record)]
        shown_n = f"{n_samples:.0f}" if math.isfinite(n_samples) else "inf"
        about = f"about {_size_text(need)}" if math.isfinite(need) else "unbounded memory"
        raise ValueError(
            f"the run needs {about} ({n} scenario{'' if n == 1 else 's'} x {shown_n} samples x "
            f"{per} B + {BYTES_PER_SCENARIO} B per scenario), beyond the memory budget of "
            f"{_size_text(float(limit))}; allowed: runs within the budget: use fewer scenarios, "
            "a shorter duration or a lower rate, or raise the budget with memory_budget= "
            f"(bblab simulate --memory-budget SIZE) or the environment variable "
            f"{MEMORY_BUDGET_ENV}=SIZE, e.g. 8GiB"
        )
    return need


# --- a run's inputs, checked (shared by simulate and batch.monte_carlo) -----------------------


def _gains(K, Nbar):
    """K and Nbar from a StateFeedback (its own Nbar unless one is given), or as given."""
    if hasattr(K, "K") and hasattr(K, "Nbar"):
        Nbar = K.Nbar if Nbar is None else Nbar
        K = K.K
    return K, Nbar


def _finite_array(name, value, unit, shape_text=None):
    """``value`` as a float array; ValueError naming ``name`` if it is not numbers or not finite."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} = {value!r} is not numbers; allowed: {shape_text or 'finite numbers'} ({unit})"
        ) from None
    if not np.isfinite(a).all():
        shown = (
            a.tolist()
            if a.size <= 8
            else f"array with {int(np.sum(~np.isfinite(a)))} non-finite values"
        )
        raise ValueError(
            f"{name} = {shown} is not finite; allowed: {shape_text or 'finite numbers'} ({unit})"
        )
    return a


def _blocks(rate_hz, duration_s, blocks, block_options, substep_s=1e-3):
    """Check the rate, the duration and the substep; the blocks with ``block_options`` applied."""
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz = {rate_hz!r} is out of range; allowed: finite and > 0 (Hz)")
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError(
            f"duration_s = {duration_s!r} is out of range; allowed: finite and > 0 (s)"
        )
    if not duration_s * rate_hz >= 1:
        raise ValueError(
            f"duration_s = {duration_s!r} is out of range; allowed: at least one sample period, "
            f"duration_s >= 1/rate_hz = {1 / rate_hz:g} (s)"
        )
    if not (substep_s > 0 and math.isfinite(substep_s)):
        raise ValueError(f"substep_s = {substep_s!r} is out of range; allowed: finite and > 0 (s)")
    blocks = Blocks() if blocks is None else blocks
    try:
        blocks = blocks.replace(**block_options) if block_options else blocks
    except TypeError as e:
        raise ValueError(f"unknown block option: {e}") from None
    # Blocks checks the ranges; these must also be finite (an infinite limit is no limit)
    for name, v, unit in (
        ("integral_gain", blocks.integral_gain, "V per m s"),
        ("saturation_V", blocks.saturation_V, "V"),
        ("beam_half_length_m", blocks.beam_half_length_m, "m"),
    ):
        if v is not None:
            _finite_array(name, v, unit, "a finite number")
    return blocks


def _seed(seed):
    """``numpy.random.default_rng(seed)``, with a ValueError naming ``seed`` if it is refused."""
    if isinstance(seed, (bool, float, np.floating)):
        raise ValueError(f"seed = {seed!r} is not allowed; allowed: an integer >= 0")
    try:
        return np.random.default_rng(seed)
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"seed = {seed!r} is not allowed; allowed: an integer >= 0 ({e})"
        ) from None


def _sample_count(duration_s, rate_hz):
    """N = round(duration_s·rate_hz) + 1 (inf when the product overflows)."""
    periods = duration_s * rate_hz
    return round(periods) + 1 if math.isfinite(periods) else math.inf


def _samples(reference, duration_s, rate_hz):
    """The sample times (s), N = round(duration_s·rate_hz) + 1, and the reference on them (m)."""
    t = np.arange(_sample_count(duration_s, rate_hz)) / rate_hz
    return t, _reference_array(reference, t)


def _scenario_count(K, x0, coeffs, overrides, reference):
    """The number of scenarios n that the inputs' shapes imply (as :func:`run_loop`)."""
    return int(
        max(
            np.atleast_2d(np.asarray(K, float)).shape[0],
            np.asarray(x0, float).reshape(-1, 4).shape[0],
            *(np.size(v) for v in (coeffs or {}).values()),
            *(np.size(v) for v in (overrides or {}).values()),
            np.shape(reference)[0] if not callable(reference) and np.ndim(reference) > 1 else 1,
        )
    )


def _reference_array(reference, t):
    if callable(reference):
        r = np.asarray(reference(t), dtype=float)
    else:
        r = np.asarray(reference, dtype=float)
    if r.ndim == 0:
        if not np.isfinite(r):
            raise ValueError(
                f"reference = {float(r)!r} is not finite; allowed: a finite position (m)"
            )
        r = np.full(t.size, float(r))
    if r.shape[-1] != t.size:
        raise ValueError(
            f"reference has {r.shape[-1]} samples; allowed: a number, a callable r(t), "
            f"or {t.size} samples (duration_s*rate_hz + 1)"
        )
    if not np.isfinite(r).all():
        raise ValueError("reference contains non-finite values; allowed: finite positions (m)")
    return r


def _observer(blocks, params, variant, rate_hz):
    """The blocks' observer, or the default one when ``velocity="observer"`` names none."""
    if blocks.velocity == "observer" and blocks.observer is None:
        return _default_observer(params, variant, rate_hz)
    return blocks.observer


def _default_observer(params, variant, rate_hz):
    from ..design.estimators import discrete_observer

    return discrete_observer(
        _linear(params, variant), rate_hz, np.exp(np.array([-40.0, -42.0, -44.0, -46.0]) / rate_hz)
    )


# --- the loop ---------------------------------------------------------------------------------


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
    memory_budget=None,
    disturb=None,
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
    blocks : bblab.simulate.blocks.Blocks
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
    observer : bblab.design.estimators.Observer, optional
        Discrete estimator (``velocity="observer"``).
    overrides : dict, optional
        Per-scenario arrays replacing block scalars: ``deadzone_V``, ``coulomb_m_s2``,
        ``static_m_s2``, ``backlash_rad``.
    record : bool
        Keep every sample of every signal (False: only x, the peak |u| and the fall flags:
        8 B per scenario and sample).
    memory_budget : int, float or str, optional
        Refuse a run estimated beyond this many bytes (see :func:`check_memory`); default
        ``$BBLAB_MEMORY_BUDGET`` or 2 GiB.
    disturb : bblab.simulate.disturb.Schedule, optional
        Timed disturbances (kicks and pushes on the plant, PING dropout and noise bursts,
        tilt offset drift) at the sample times k·T; a dropout trips the firmware's ball-lost
        stop (motor off from that sample on). Runs the numpy engine (the compiled kernel has
        no disturbance inputs). The deadband goes in ``blocks.deadzone_V``.

    Returns
    -------
    dict
        ``states`` (n, N, 4), ``x`` (n, N), ``control`` (n, N), ``measured`` signals (n, N)
        each (``states``, ``control`` and ``measured`` None or empty without ``record``),
        ``peak_control`` (n,) max |u| (V), ``fell_index`` (n,) sample index of the fall or −1,
        ``reference`` (n, N), ``stop_index`` (n,) sample index of a ball-lost stop or −1. A scenario whose spool left the beam at sample f ends there, as
        a run of its own does: its state from f on and its signals from f − 1 on are held,
        and its voltage is 0.

    Raises
    ------
    ValueError
        A rate, substep, gain, initial state or coefficient that is not finite, n_samples
        below 1, or a run beyond the memory budget (checked before anything is allocated).

    Examples
    --------
    >>> import numpy as np
    >>> from bblab.simulate.blocks import Blocks
    >>> from bblab.simulate.plant import plant_coefficients
    >>> out = run_loop([13.93, 3.25, 0.639, -0.0069], 13.93, coeffs=plant_coefficients(),
    ...                blocks=Blocks(), rate_hz=100, n_samples=301, reference=np.full(301, 0.05),
    ...                x0=np.zeros(4), rng=np.random.default_rng(0))
    >>> round(float(out["states"][0, -1, 0]), 4)
    0.05
    """
    b = blocks
    ov = overrides or {}
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz = {rate_hz!r} is out of range; allowed: finite and > 0 (Hz)")
    if not (isinstance(n_samples, (int, np.integer)) and n_samples >= 1):
        raise ValueError(f"n_samples = {n_samples!r} is out of range; allowed: integer >= 1")
    if not (substep_s > 0 and math.isfinite(substep_s)):
        raise ValueError(f"substep_s = {substep_s!r} is out of range; allowed: finite and > 0 (s)")
    for name, v, unit in (
        ("K", K, "V per state unit"),
        ("Nbar", Nbar, "V/m"),
        ("x0", x0, "m, m/s, rad, rad/s"),
    ):
        _finite_array(name, v, unit)
    for group, d in (("coeffs", coeffs), ("overrides", ov)):
        for k, v in d.items():
            _finite_array(f"{group}[{k!r}]", v, "plant or block units")
    T = 1.0 / rate_hz
    N = int(n_samples)
    n = _scenario_count(K, x0, coeffs, ov, reference)
    check_memory(n, N, record=record, budget=memory_budget)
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

    keys = ["x_meas_m", "theta_meas_rad", "x_dot_est_m_s", "theta_dot_est_rad_s", "u_cmd_V"]
    if b.ping is not None:
        keys.append("echo_us")
    if b.tilt is not None:
        keys.append("tilt_counts")
    if b.backlash is not None or "backlash_rad" in ov:
        keys.append("theta_motor_rad")
    # the compiled kernel has no load torque (lam, load=True) off the exact linear plant
    compiled = ((dyn.exact or not np.any(dyn.co["lam"])) and _kernel.enabled()
                and disturb is None)
    stop_index = np.full(n, -1)
    if compiled:
        states, xs, us, meas, fell_index, peak = _run_compiled(
            dyn, K, Nbar, dz, use_dz, b, T, N, r_all, np.ndim(reference) > 1, rng, observer,
            record, keys)
    else:
        states, xs, us, meas, fell_index, peak = _run_numpy(
            dyn, K, Nbar, dz, use_dz, b, T, N, r_all, np.ndim(reference) > 1, rng, observer,
            record, keys, disturb, stop_index)
    return {
        "states": states,
        "x": xs,
        "control": us,
        "measured": meas,
        "fell_index": fell_index,
        "peak_control": peak,
        "reference": r_all,
        "stop_index": stop_index,
    }


def _run_compiled(dyn, K, Nbar, dz, use_dz, b, T, N, r_all, per_scenario_ref, rng, observer,
                  record, keys):
    """The loop in :mod:`bblab.simulate.kernel`, one compiled loop per scenario."""
    k = _kernel
    n = dyn.n
    ip = np.zeros(k.N_INT, dtype=np.int64)
    fp = np.zeros(k.N_FLOAT)
    ip[k.I_MODE] = k.MODE_EXACT if dyn.exact else k.MODE_SPLIT
    ip[k.I_NONLIN], ip[k.I_FRIC], ip[k.I_BACKLASH] = dyn.nonlinear, dyn.friction, dyn.backlash
    ip[k.I_BEAM_ENDS] = dyn.beam_ends
    ip[k.I_SUB] = max(1, math.ceil(T / dyn.substep_s - 1e-9))
    ip[k.I_VEL] = {"true": k.VEL_TRUE, "difference": k.VEL_DIFF, "observer": k.VEL_OBS}[b.velocity]
    ip[k.I_DELAY], ip[k.I_SAT], ip[k.I_PWM] = b.delay, b.saturation_V is not None, b.pwm
    ip[k.I_DZ], ip[k.I_PING], ip[k.I_TILT] = use_dz, b.ping is not None, b.tilt is not None
    sx, sth = b.noise_x_m, b.noise_theta_rad
    ip[k.I_NX], ip[k.I_NTH] = bool(sx), bool(sth)
    ip[k.I_RECORD] = ip[k.I_KEEP_U] = record
    ip[k.I_INTEG] = bool(b.integral_gain)
    fp[k.F_T], fp[k.F_L], fp[k.F_ALPHA] = T, dyn.L, b.alpha
    fp[k.F_VEPS] = dyn.v_eps if dyn.friction else 0.0
    fp[k.F_IG] = b.integral_gain or 0.0
    fp[k.F_SAT] = b.saturation_V or 0.0
    fp[k.F_SX], fp[k.F_STH] = sx, sth
    if b.ping is not None:
        pg = b.ping
        fp[k.F_D0], fp[k.F_CS] = pg.ping_to_center_m, pg.speed_of_sound_m_s
        fp[k.F_RMIN], fp[k.F_RMAX] = pg.min_range_m, pg.max_range_m
    if b.tilt is not None:
        tl = b.tilt
        fp[k.F_TOFF], fp[k.F_TSENS], fp[k.F_TVREF] = tl.offset_V, tl.sensitivity_V_per_g, tl.vref_V
        ip[k.I_TILT_FS] = tl.full_scale
    slot = {name: g for g, name in enumerate(keys)}
    ip[k.I_S_ECHO] = slot.get("echo_us", -1)
    ip[k.I_S_TILT] = slot.get("tilt_counts", -1)
    ip[k.I_S_MOTOR] = slot.get("theta_motor_rad", -1)
    co = np.zeros((n, k.N_CO))
    for col, name in ((k.C_A, "a"), (k.C_C, "c"), (k.C_P, "p"), (k.C_B, "b"), (k.C_LAM, "lam")):
        co[:, col] = dyn.co[name]
    if dyn.friction:
        co[:, k.C_MUC], co[:, k.C_MUS] = dyn.mu_c, dyn.mu_s
    if dyn.backlash:
        co[:, k.C_HALF] = dyn.half
    co[:, k.C_DZ], co[:, k.C_NBAR], co[:, k.C_K : k.C_K + 4] = dz, Nbar, K
    st = np.zeros((n, k.N_ST))
    st[:, k.S_X], st[:, k.S_V], st[:, k.S_TH], st[:, k.S_OM] = dyn.x, dyn.v, dyn.th, dyn.om
    st[:, k.S_THB] = dyn.thb
    cs = np.zeros((n, k.N_CS))
    if dyn.exact:
        Phi, Gam = dyn._zoh_matrices(T)
        zoh = np.ascontiguousarray(np.concatenate([Phi.reshape(n, 16), Gam], axis=1))
    else:
        zoh = np.zeros((1, 20))
    # a writable C array (a read-only view would be another compiled signature)
    ref = np.array(r_all if per_scenario_ref else r_all[:1], dtype=float, order="C")
    obs = np.zeros(36)
    if b.velocity == "observer":
        obs[:16] = np.asarray(observer.sys.A, float).reshape(16)
        obs[16:20] = np.asarray(observer.sys.B, float)[:, 0]
        obs[20:28] = np.asarray(observer.L, float).reshape(8)
        obs[28:36] = np.asarray(observer.C, float).reshape(8)
    xs = np.empty((n, N))
    us = np.empty((n, N)) if record else np.empty((0, 0))
    states = np.empty((n, N, 4)) if record else np.empty((0, 0, 4))
    meas = np.empty((len(keys), n, N)) if record else np.empty((0, 0, 0))
    fell = np.full(n, -1, dtype=np.int64)
    nch = int(bool(sx)) + int(bool(sth))
    # blocks of samples: the sensor noise is drawn a block at a time, in the order the numpy
    # engine draws it, and a long batch returns to Python now and then (Ctrl-C works there)
    chunk = _NOISE_BLOCK if nch else max(_NOISE_BLOCK, _SCENARIO_SAMPLES_PER_CALL // n)
    noise = np.zeros((1, 1, 1))
    for k0 in range(0, N, chunk):
        k1 = min(N, k0 + chunk)
        if nch:
            noise = rng.standard_normal((k1 - k0, nch, n))
        k.run(k0, k1, N, ip, fp, co, zoh, st, cs, ref, noise, obs, xs, us, states, meas, fell)
    measured = {name: meas[g] for g, name in enumerate(keys)} if record else {}
    return (states if record else None, xs, us if record else None, measured, fell,
            cs[:, k.Q_PEAK].copy())


#: Samples per block of pre-drawn sensor noise (bounds its memory to 16 samples per scenario).
_NOISE_BLOCK = 16
#: Scenario-samples per call of the kernel (about a second of compute at most).
_SCENARIO_SAMPLES_PER_CALL = 4_000_000


def _run_numpy(dyn, K, Nbar, dz, use_dz, b, T, N, r_all, per_scenario_ref, rng, observer,
               record, keys, disturb=None, stop_index=None):
    """The loop in numpy: one Python loop over samples, arrays over scenarios (and the
    disturbances of :mod:`bblab.simulate.disturb`, sample by sample)."""
    n = dyn.n
    states = np.empty((n, N, 4)) if record else None
    xs = np.empty((n, N))
    us = np.empty((n, N)) if record else None
    meas = {k: np.empty((n, N)) for k in keys} if record else {}
    fell_index = np.full(n, -1)
    peak = np.zeros(n)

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
    dist = disturb
    stopped = np.zeros(n, dtype=bool)
    t_prev = None
    for k in range(N):
        lost, off_v = False, 0.0
        if dist is not None:
            tk = k * T
            dv = dist.kick(t_prev, tk)
            t_prev = tk
            if dv:
                dyn.v = np.where(dyn.fallen, dyn.v, dyn.v + dv)
            lost, extra_x = dist.ping(k)
            off_v = dist.tilt_offset_mv(tk) * 1e-3
        s = dyn.state()
        if record:
            states[:, k] = s
        xs[:, k] = s[:, 0]
        xt = s[:, 0] + (rng.normal(0.0, sx, n) if sx else 0.0)
        tht = s[:, 2] + (rng.normal(0.0, sth, n) if sth else 0.0)
        if dist is not None:
            xt = xt + extra_x
        if b.ping is not None:
            echo = b.ping.echo_us(xt)
            if lost:
                echo = np.zeros_like(echo)
            ok = b.ping.valid(echo)
            xm = np.where(ok, b.ping.position(echo), xt if held_x is None else held_x)
            held_x = xm
        elif lost:
            xm = xt if held_x is None else held_x
        else:
            xm = held_x = xt
        if b.tilt is not None:
            cnt = b.tilt.counts(tht, offset_V=off_v)
            thm = b.tilt.angle(cnt)
        elif off_v:
            sens = TiltSensor().sensitivity_V_per_g
            thm = np.arcsin(np.clip(np.sin(tht) + off_v / sens, -1.0, 1.0))
        else:
            thm = tht
        if lost:   # the firmware's ball-lost stop: motor off from this period on
            stop_index[~stopped & (fell_index < 0)] = k
            stopped[:] = True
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
        if stopped.any():
            u_mot = np.where(stopped, 0.0, u_mot)
        if record:
            us[:, k] = u_mot
        # a scenario's record ends where its spool left the beam (see the end)
        np.maximum(peak, np.where(fell_index < 0, np.abs(u_mot), 0.0), out=peak)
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
            if dist is not None:
                dyn.push[:] = dist.push(k * T)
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
                if record:
                    us[:, k + 1 :] = 0.0
                break
    # a spool that left the beam at sample f ends its run there, as a run of its own does
    # (and as the compiled kernel does): the state from f on and the signals from f - 1 on
    # are held, the voltage is 0
    for i in np.nonzero(fell_index >= 0)[0]:
        f = fell_index[i]
        xs[i, f:] = xs[i, f]
        if record:
            states[i, f:] = states[i, f]
            us[i, f:] = 0.0
            for sig in meas.values():
                sig[i, f:] = sig[i, f - 1]
    return states, xs, us, meas, fell_index, peak

