# loop.py - one sampled-data closed-loop run (the report's Simulink diagram, and past it)
"""The Simulink-equivalent simulation: a controller running at f_s with a zero-order hold,
and the plant in continuous time between samples.

* :func:`simulate` runs one loop with the blocks of :class:`bblab.simulate.blocks.Blocks` (each off
  unless asked for) and returns a :class:`bblab.simulate.result.SimResult`.
* :class:`Plant` and :func:`plant_coefficients` (from :mod:`bblab.simulate.plant`), :func:`run_loop`
  (from :mod:`bblab.simulate.engine`, the vectorised engine behind both :func:`simulate` and
  :mod:`bblab.simulate.batch`), :func:`step_metrics` / :class:`StepMetrics` (from
  :mod:`bblab.core.metrics`) and :class:`SimResult` (from :mod:`bblab.simulate.result`) are re-exported
  here for the rig and its client.

With ideal blocks and the linear plant, :func:`simulate` iterates the closed-loop matrix
of :func:`bblab.design.sampled.sampled_loop` (fast enough for a live slider) and equals the
ZOH-discretised solution of python-control to round-off; ``method="loop"`` forces the
general engine, which agrees with it as well (both are tested).
"""

from __future__ import annotations

import numpy as np

from ..core.metrics import StepMetrics, step_metrics
from .engine import (
    _blocks,
    _finite_array,
    _gains,
    _observer,
    _sample_count,
    _samples,
    _seed,
    check_memory,
    run_loop,
)
from .plant import Plant, _linear, _zoh, plant_coefficients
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
    memory_budget=None,
    disturb=None,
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
    blocks : bblab.simulate.blocks.Blocks, optional
        The blocks; keyword options (e.g. ``nonlinear=True, pwm=True``) change fields of it.
    seed : int
        Seed of the sensor-noise generator.
    substep_s : float
        RK4 substep (s) for the nonlinear plant, friction or backlash.
    method : {"auto", "loop", "exact"}
        ``"exact"`` iterates the linear closed-loop matrix (ideal blocks only); ``"loop"``
        runs the general engine; ``"auto"`` picks ``"exact"`` when the blocks allow it.
    memory_budget : int, float or str, optional
        Refuse a run estimated beyond this many bytes, before allocating
        (:func:`bblab.simulate.engine.check_memory`); default ``$BBLAB_MEMORY_BUDGET`` or 2 GiB.
    disturb : bblab.simulate.disturb.Disturbances or str or dict, optional
        Disturbances and faults (:mod:`bblab.simulate.disturb`): ``"kick:t=2,dv=0.05"``,
        a push, PING dropout and noise bursts, tilt drift, a motor deadband; the same spec
        means the same on the simulated rig and in firmware in the loop. Timed items run the
        numpy engine (no compiled kernel: 0.04–0.2 s for 5 s of run). It goes in
        ``meta["disturb"]``.
    **block_options
        Fields of :class:`bblab.simulate.blocks.Blocks`.

    Returns
    -------
    bblab.simulate.result.SimResult
        Truncated at the sample where the spool left the beam (event ``"off_beam"``). A
        dropout trips the ball-lost stop as the firmware does: the event
        ``(t, "fault", "BALL")`` and the motor off from that sample on.

    Raises
    ------
    ValueError
        Bad rate, duration, substep, seed, gains, reference, initial state or block option
        (NaN and infinity are refused everywhere, naming the argument), a run beyond the
        memory budget, ``method="exact"`` with non-ideal blocks or timed disturbances, or a
        disturbance field out of range (naming it).

    Examples
    --------
    >>> from bblab import design, model
    >>> d = design.place(model.linear(), [-6+6j, -6-6j, -20, -60])
    >>> r = simulate(d, reference=0.05, duration_s=3.0)
    >>> round(r.metrics.overshoot_pct, 1), round(r.metrics.settling_time_s, 2)
    (3.4, 0.76)
    >>> simulate(d, rate_hz=10, duration_s=10.0, reference=0.05).fell
    True
    >>> kicked = simulate(d, reference=0.05, duration_s=3.0, disturb="kick:t=1.5,dv=0.05")
    >>> round(float(np.max(kicked.x - r.x)) * 1e3, 1)     # the kick's largest excursion, mm
    4.5
    """
    from .disturb import as_disturbances

    dist = as_disturbances(disturb)
    K, Nbar = _gains(K, Nbar)
    K = _finite_array("K", K, "V/m, V s/m, V/rad, V s/rad", "4 finite gains").reshape(-1)
    if K.size != 4:
        raise ValueError(f"K = {K.tolist()} is out of range; allowed: 4 finite gains")
    Nbar = float(K[0] if Nbar is None else _finite_array("Nbar", Nbar, "V/m", "a finite number"))
    blocks = _blocks(rate_hz, duration_s, blocks, block_options, substep_s)
    if dist.deadband_V:
        blocks = blocks.replace(deadzone_V=blocks.deadzone_V + dist.deadband_V)
    rng = _seed(seed)
    x0 = (
        np.zeros(4)
        if x0 is None
        else _finite_array("x0", x0, "m, m/s, rad, rad/s", "4 finite numbers")
    )
    if x0.size != 4:
        raise ValueError(
            f"x0 = {x0.tolist()} has {x0.size} values; allowed: 4 finite numbers "
            "(m, m/s, rad, rad/s)"
        )
    x0 = x0.reshape(4)
    if method not in ("auto", "loop", "exact"):
        raise ValueError(f"method = {method!r} is not allowed; allowed: ['auto', 'loop', 'exact']")
    check_memory(1, _sample_count(duration_s, rate_hz), record=True, budget=memory_budget)
    t, r = _samples(reference, duration_s, rate_hz)
    observer = _observer(blocks, params, variant, rate_hz)
    if method == "exact" and not blocks.ideal:
        raise ValueError(
            "method='exact' needs ideal blocks (linear plant, no actuator/sensor effects)"
        )
    if method == "exact" and dist.timed:
        raise ValueError(f"method='exact' is not allowed with disturb = {str(dist)!r}; "
                         "allowed: 'auto' or 'loop'")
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
    if dist:
        meta["disturb"] = dist.to_dict()
    stop = -1
    if method == "exact" or (method == "auto" and blocks.ideal and not dist.timed):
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
            n_samples=t.size,
            reference=r,
            x0=x0,
            rng=rng,
            substep_s=substep_s,
            observer=observer,
            memory_budget=memory_budget,
            disturb=dist.schedule(1.0 / rate_hz) if dist.timed else None,
        )
        meas = {k: v[0] for k, v in out["measured"].items()}
        res = (out["states"][0], out["control"][0], meas, int(out["fell_index"][0]))
        stop = int(out["stop_index"][0])
        meta["method"] = "loop"
    states, u, meas, fell = res
    events = []
    if stop >= 0 and (fell < 0 or stop < fell):
        events.append((float(t[stop]), "fault", "BALL"))
    if fell >= 0:
        events.append((float(t[fell]), "off_beam", f"x = {states[fell, 0]:+.3f} m"))
        sl = slice(0, fell + 1)
        t, states, u, r = t[sl], states[sl], u[sl], r[sl]
        meas = {k: v[sl] for k, v in meas.items()}
    return SimResult(t, states, u, r, meas, events, meta)


def _exact(K, Nbar, blocks, rate_hz, t, r, x0, params, variant, observer):
    from ..design.sampled import sampled_loop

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
