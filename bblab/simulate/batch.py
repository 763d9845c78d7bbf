# batch.py - vectorised Monte-Carlo of the sampled-data loop under parameter uncertainty
"""Many closed-loop runs at once.

:func:`monte_carlo` draws n plants whose coefficients (rolling gain a, motor pole p, input
gain b) are each scaled by an independent factor uniform in [1 − spread, 1 + spread],
runs them all through :func:`bblab.simulate.engine.run_loop` as one numpy batch (one Python
loop over samples, arrays over scenarios), and measures each step with
:func:`bblab.core.metrics.batch_step_metrics`. ``BatchResult.summary()`` is the JSON summary
``bblab simulate --batch`` prints: the settled fraction and percentiles of overshoot,
settling time and peak |u|.

The centripetal coefficient c = a/g scales with a; a load gain (``load=True``) scales
with b.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.metrics import batch_step_metrics
from .engine import (
    _blocks,
    _finite_array,
    _gains,
    _observer,
    _sample_count,
    _samples,
    _scenario_count,
    _seed,
    check_memory,
    run_loop,
)
from .plant import plant_coefficients

__all__ = ["BatchResult", "monte_carlo", "sample_coefficients"]


def sample_coefficients(
    n, spread=0.1, seed=0, params=None, variant="published", *, load=False, centripetal=True
):
    """Draw n plant-coefficient sets around the nominal ones.

    Parameters
    ----------
    n : int
        Number of scenarios, ≥ 1.
    spread : float
        Relative half-width of the uniform spread, 0 ≤ spread < 1.
    seed : int
        RNG seed.
    params, variant, load, centripetal
        The nominal plant (:func:`bblab.simulate.plant.plant_coefficients`).

    Returns
    -------
    dict of numpy.ndarray
        ``a, c, p, b, lam``, each of shape (n,).

    Raises
    ------
    ValueError
        n < 1 or spread outside [0, 1).

    Examples
    --------
    >>> co = sample_coefficients(1000, 0.1, seed=1)
    >>> bool(np.all(np.abs(co["a"] / 1.77484 - 1) <= 0.1 + 1e-4))
    True
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n = {n!r} is out of range; allowed: integer >= 1 (scenarios)")
    if isinstance(spread, bool) or not (0.0 <= spread < 1.0):
        raise ValueError(
            f"spread = {spread!r} is out of range; allowed: 0 <= spread < 1 (fraction)"
        )
    nom = plant_coefficients(params, variant, load=load, centripetal=centripetal)
    rng = _seed(seed)
    fa, fp, fb = (1.0 + spread * rng.uniform(-1.0, 1.0, n) for _ in range(3))
    return {
        "a": nom["a"] * fa,
        "c": nom["c"] * fa,
        "p": nom["p"] * fp,
        "b": nom["b"] * fb,
        "lam": nom["lam"] * fb,
    }


@dataclass
class BatchResult:
    """The result of a Monte-Carlo batch.

    Attributes
    ----------
    time : numpy.ndarray, shape (N,)
        Sample times (s).
    x : numpy.ndarray, shape (n, N)
        True spool positions (m).
    control : numpy.ndarray, shape (n, N), or None
        Motor voltages (V); None unless ``record=True`` (the metrics have the peak |u|).
    reference : numpy.ndarray, shape (N,)
        The reference (m).
    fell : numpy.ndarray of bool, shape (n,)
        Which spools left the beam; a run ends there (its x is held from then on, its
        voltage is 0), as a run of its own does.
    coefficients : dict of numpy.ndarray
        The sampled plant coefficients.
    metrics : dict of numpy.ndarray
        :func:`bblab.core.metrics.batch_step_metrics` of each run (NaN where the spool fell).
    meta : dict
        Settings (n, spread, seed, rate, blocks).
    """

    time: np.ndarray
    x: np.ndarray
    control: np.ndarray
    reference: np.ndarray
    fell: np.ndarray
    coefficients: dict
    metrics: dict
    meta: dict = field(default_factory=dict)

    @property
    def n(self):
        return self.x.shape[0]

    def summary(self, percentiles=(5, 50, 95)):
        """A JSON-ready summary: settled fraction and percentiles of OS, Ts and peak |u|.

        Percentiles are over the runs that did not fall (NaN when none is left).

        Returns
        -------
        dict
        """
        ok = ~self.fell
        out = {
            "n": int(self.n),
            "settled_fraction": float(np.mean(self.metrics["settled"])),
            "fell_fraction": float(np.mean(self.fell)),
        }
        for key in ("overshoot_pct", "settling_time_s", "peak_control_V"):
            v = self.metrics[key][ok]
            v = v[np.isfinite(v)]
            out[key] = {
                f"p{p:g}": (float(np.percentile(v, p)) if v.size else float("nan"))
                for p in percentiles
            }
        out.update(
            {k: self.meta[k] for k in ("spread", "seed", "rate_hz", "duration_s") if k in self.meta}
        )
        return out


def monte_carlo(
    K,
    Nbar=None,
    *,
    n=1000,
    spread=0.1,
    seed=0,
    reference=0.05,
    duration_s=5.0,
    rate_hz=100.0,
    x0=None,
    params=None,
    variant="published",
    blocks=None,
    substep_s=1e-3,
    coefficients=None,
    overrides=None,
    record=False,
    memory_budget=None,
    **block_options,
):
    """Run n closed loops with uncertain plant coefficients as one vectorised batch.

    Parameters
    ----------
    K : array_like, shape (4,) or (n, 4), or bblab.design.StateFeedback
        Gains (per scenario if 2-D).
    Nbar : float or array_like, optional
        Reference gain (default the StateFeedback's, else K[0]).
    n : int
        Number of scenarios.
    spread : float
        Relative uniform spread of a, p and b (see :func:`sample_coefficients`).
    seed : int
        Seed for the coefficients and for sensor noise.
    reference, duration_s, rate_hz, x0, params, variant, blocks, substep_s, **block_options
        As :func:`bblab.simulate.simulate`.
    coefficients : dict, optional
        Use these coefficient arrays instead of sampling them.
    overrides : dict, optional
        Per-scenario block values (``deadzone_V``, ``coulomb_m_s2``, ``static_m_s2``,
        ``backlash_rad``), see :func:`bblab.simulate.engine.run_loop`.
    record : bool
        Keep the voltages, the states and every measured signal (memory: n × N per signal);
        without it only x is kept (8 B per scenario and sample).
    memory_budget : int, float or str, optional
        Refuse a batch estimated beyond this many bytes, before allocating anything
        (:func:`bblab.simulate.engine.check_memory`: n × N × 10 B + 512 B per scenario,
        192 B per sample with ``record``); default ``$BBLAB_MEMORY_BUDGET`` or 2 GiB.

    Returns
    -------
    BatchResult

    Raises
    ------
    ValueError
        Bad n, spread, seed, rate, duration, substep, gains, initial state, coefficients or
        block option (NaN and infinity are refused, naming the argument), or a batch
        beyond the memory budget.

    Examples
    --------
    >>> from bblab import design, model
    >>> d = design.place(model.linear(), [-6+6j, -6-6j, -20, -60])
    >>> b = monte_carlo(d, n=50, spread=0.1, seed=1, duration_s=3.0, nonlinear=True, saturation_V=12)
    >>> b.summary()["settled_fraction"]
    1.0
    """
    K, Nbar = _gains(K, Nbar)
    K = _finite_array("K", K, "V/m, V s/m, V/rad, V s/rad", "(4,) or (n, 4) finite gains")
    if K.ndim not in (1, 2) or K.shape[-1] != 4:
        raise ValueError(f"K has shape {K.shape}; allowed: (4,) or (n, 4) finite gains")
    Nbar = K.reshape(-1, 4)[:, 0] if Nbar is None else _finite_array("Nbar", Nbar, "V/m")
    blocks = _blocks(rate_hz, duration_s, blocks, block_options, substep_s)
    x0 = (
        np.zeros(4)
        if x0 is None
        else _finite_array("x0", x0, "m, m/s, rad, rad/s", "(4,) or (n, 4) finite numbers")
    )
    if x0.size % 4 or x0.ndim > 2 or x0.shape[-1] != 4:
        raise ValueError(
            f"x0 has shape {x0.shape}; allowed: (4,) or (n, 4) finite numbers (m, m/s, rad, rad/s)"
        )
    scenarios = _scenario_count(K, x0, coefficients, overrides, reference)
    if coefficients is None:
        if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1):
            raise ValueError(f"n = {n!r} is out of range; allowed: integer >= 1 (scenarios)")
        scenarios = max(scenarios, int(n))
    # before anything of size n or N is allocated (the coefficients, the time grid)
    check_memory(scenarios, _sample_count(duration_s, rate_hz), record=record, budget=memory_budget)
    _seed(seed)
    if coefficients is None:
        coefficients = sample_coefficients(
            n, spread, seed, params, variant, load=blocks.load, centripetal=blocks.centripetal
        )
    t, r = _samples(reference, duration_s, rate_hz)
    observer = _observer(blocks, params, variant, rate_hz)
    out = run_loop(
        K,
        Nbar,
        coeffs=coefficients,
        blocks=blocks,
        rate_hz=rate_hz,
        n_samples=t.size,
        reference=r,
        x0=x0,
        rng=_seed(seed),
        substep_s=substep_s,
        observer=observer,
        overrides=overrides,
        record=record,
        memory_budget=memory_budget,
    )
    x, u = out["x"], out["control"]
    fell = out["fell_index"] >= 0
    m = batch_step_metrics(t, x, r[-1], peak_control=out["peak_control"], exclude=fell)
    meta = {
        "n": int(x.shape[0]),
        "spread": float(spread),
        "seed": int(seed),
        "rate_hz": float(rate_hz),
        "duration_s": float(duration_s),
        "blocks": blocks.to_dict(),
    }
    res = BatchResult(t, x, u, r, fell, coefficients, m, meta)
    if record:
        res.measured = out["measured"]
        res.states = out["states"]
    return res
