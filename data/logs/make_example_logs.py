#!/usr/bin/env python3
# data/logs/make_example_logs.py - generate the shipped SIMULATED example log (seeded, reproducible)
"""Generate ``simulated-closed-loop-steps.csv`` and its ``.json`` metadata.

The run is SIMULATED: nothing here was measured on a real rig. It is the nonlinear
plant of :func:`bblab.model.nonlinear_rhs` (variant ``published``, the report's
parameters) under the report's second state-feedback design, run the way the rig's
firmware runs it:

* 100 Hz loop; u = Nbar·r − K·x̂ + d, with K = [13.9198, 3.2479, 0.6386, −0.0069]
  (§III, poles −6±6j, −20, −60) and Nbar = K[0];
* x̂ from the measured positions, velocities by the firmware's filtered difference
  v_k = α v_{k−1} + (1−α)(p_k − p_{k−1})/T with α = 0.5;
* d: an optional binary dither (off here: the measurement noise fed back through K
  already excites the motor enough for identification);
* u clipped to ±12 V and quantized to the PWM's 255/12 counts per volt (§IV); the log
  records the voltage actually applied, held over the sample (zero-order hold);
* the plant integrated with ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10) over
  each sample;
* measurement noise: white Gaussian, 1.0 mm on x and 2.0 mrad on θ (assumed; the
  PING and the SCA100T's 10-bit reading are of this order), seeded.

The plant keeps the centripetal term x·θ̇²·a/g of :func:`bblab.model.nonlinear_rhs`
(unlike the simulated rig, which drops it for the published variant); the metadata says
so (``"centripetal": true``) and :func:`bblab.identify.fit_rolling_gain` fits it then.

The reference steps 0 → +2 cm (t = 0.5 s) → 0 (3 s) → −2 cm (5.5 s) → 0 (8 s), 10 s in all.

Run from the repository root::

    python data/logs/make_example_logs.py

It overwrites the two files; the numbers are the same on every run (seeded RNG).
``tests/test_identify.py`` checks that they match the shipped files.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

HERE = Path(__file__).resolve().parent

#: The report's second design (§III), as it would be typed into the firmware.
K_REPORT = (13.9198, 3.2479, 0.6386, -0.0069)
NAME = "simulated-closed-loop-steps"


def reference_profile(t):
    """The reference r(t) (m): 0, +0.02 from 0.5 s, 0 from 3 s, −0.02 from 5.5 s, 0 from 8 s."""
    t = np.asarray(t, dtype=float)
    r = np.zeros_like(t)
    r[(t >= 0.5) & (t < 3.0)] = 0.02
    r[(t >= 5.5) & (t < 8.0)] = -0.02
    return r


def simulate_closed_loop(seed=20240607, duration_s=10.0, rate_hz=100.0, *, params="published",
                         variant="published", K=K_REPORT, alpha=0.5, dither_V=0.0,
                         noise_x_m=1.0e-3, noise_theta_rad=2.0e-3):
    """Simulate one logged closed-loop run of the rig (see the module docstring).

    Parameters
    ----------
    seed : int
        Seed of the dither and the measurement noise.
    duration_s : float
        Length of the run (s).
    rate_hz : float
        Loop and logging rate (Hz).
    params : str
        Parameter set of the simulated plant.
    variant : str
        Model variant of the simulated plant.
    K : sequence of 4 float
        State-feedback gain (V/m, V s/m, V/rad, V s/rad); Nbar = K[0].
    alpha : float
        Velocity filter coefficient.
    dither_V : float
        Amplitude of the binary dither (V).
    noise_x_m, noise_theta_rad : float
        Standard deviations of the measurement noise (m, rad).

    Returns
    -------
    (dict of numpy.ndarray, dict)
        The log columns (``t_s``, ``r_m``, ``u_V``, ``x_m``, ``theta_rad``) and the metadata.
    """
    from bblab import identify, model
    from bblab import params as bparams

    rng = np.random.default_rng(seed)
    T = 1.0 / rate_hz
    n = round(duration_s * rate_hz) + 1
    t = np.arange(n) * T
    r = reference_profile(t)
    f = model.nonlinear_rhs(params, variant)
    K = np.asarray(K, dtype=float)
    nbar = float(K[0])
    # the dither holds each level for 2 samples (a 50 Hz-wide binary sequence)
    dither = dither_V * np.repeat(rng.choice([-1.0, 1.0], size=n // 2 + 1), 2)[:n]
    noise_x = rng.normal(0.0, noise_x_m, n)
    noise_th = rng.normal(0.0, noise_theta_rad, n)

    state = np.zeros(4)
    xs = np.empty((n, 4))
    u_log = np.empty(n)
    xm_log = np.empty(n)
    thm_log = np.empty(n)
    prev = None
    vel = np.zeros(2)
    for k in range(n):
        xs[k] = state
        xm, thm = state[0] + noise_x[k], state[2] + noise_th[k]
        xm_log[k], thm_log[k] = xm, thm
        if prev is not None:
            vel = alpha * vel + (1.0 - alpha) * (np.array([xm, thm]) - prev) / T
        prev = np.array([xm, thm])
        xhat = np.array([xm, vel[0], thm, vel[1]])
        u = nbar * r[k] - float(K @ xhat) + dither[k]
        u = float(np.clip(u, -12.0, 12.0))
        u = round(u * 255.0 / 12.0) * 12.0 / 255.0      # PWM counts, applied voltage
        u_log[k] = u
        if k < n - 1:
            sol = solve_ivp(lambda _t, y, u=u: f(y, u), (0.0, T), state, method="DOP853",
                            rtol=1e-10, atol=1e-13)
            state = sol.y[:, -1]

    p = bparams.load(params)
    truth = identify.true_values(params, variant)
    columns = {"t_s": t, "r_m": r, "u_V": u_log, "x_m": xm_log, "theta_rad": thm_log}
    meta = {
        "simulated": True,
        "label": "SIMULATED: generated by data/logs/make_example_logs.py from the simulated "
                 "plant; not a measurement from a real rig",
        "generator": "data/logs/make_example_logs.py",
        "seed": int(seed),
        "plant": f"bblab.model.nonlinear_rhs(params={params!r}, variant={variant!r}), "
                 "solve_ivp DOP853 rtol 1e-10 over each sample",
        "parameter_set": params,
        "variant": variant,
        "gravity": p.gravity,
        # the plant keeps nonlinear_rhs's x·θ̇² term; bblab.identify reads this flag
        "centripetal": True,
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "columns": {"t_s": "time (s)", "r_m": "reference position (m)",
                    "u_V": "voltage applied over [t_k, t_k+1), after the 12 V clip and PWM "
                           "quantization (V)",
                    "x_m": "measured spool position, true + noise (m)",
                    "theta_rad": "measured beam angle, true + noise (rad)"},
        "controller": {"K": [float(v) for v in K], "Nbar": nbar,
                       "source": "report §III, poles -6+-6j, -20, -60",
                       "velocity": f"filtered difference, alpha = {alpha}",
                       "dither_V": dither_V, "dither": "binary +-dither_V, 2 samples per level"},
        "reference": "0 m, +0.02 m from 0.5 s, 0 m from 3 s, -0.02 m from 5.5 s, 0 m from 8 s",
        "noise": {"x_m_std": noise_x_m, "theta_rad_std": noise_theta_rad,
                  "kind": "white Gaussian (assumed)"},
        "true": {"tau_s": truth["tau_s"], "gain_rad_per_s_per_V": truth["gain_rad_per_s_per_V"],
                 "rolling_gain": truth["rolling_gain"],
                 "note": "tau = 1/p = J_sys R / K_t^2, gain = b/p = 1/K_t, rolling gain "
                         "a = m g / (m + J/l^2), from bblab.model.coefficients"},
        "true_state_max_abs": {name: float(np.max(np.abs(xs[:, i])))
                               for i, name in enumerate(model.STATE_NAMES)},
    }
    return columns, meta


def write(columns, meta, folder=HERE, name=NAME):
    """Write ``<name>.csv`` (fixed precision) and ``<name>.json``; return the CSV path."""
    folder = Path(folder)
    csv_path = folder / f"{name}.csv"
    lines = ["# SIMULATED run (not a real rig); metadata in " + f"{name}.json",
             ",".join(columns)]
    fmts = {"t_s": "{:.2f}", "r_m": "{:.4f}", "u_V": "{:.6f}", "x_m": "{:.7f}",
            "theta_rad": "{:.7f}"}
    for row in zip(*columns.values()):
        lines.append(",".join(fmts[c].format(v) for c, v in zip(columns, row)))
    csv_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    (folder / f"{name}.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return csv_path


def main(argv=None):
    columns, meta = simulate_closed_loop()
    path = write(columns, meta)
    print(f"wrote {path.name} ({len(columns['t_s'])} samples, SIMULATED)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
