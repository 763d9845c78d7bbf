"""Write engine_reference.npz: runs of the engine as it was before the compiled kernel.

Generated once from commit 9e5e629 (the numpy engine, before bblab.simulate.kernel):

    git archive 9e5e629 | tar -x -C /tmp/bblab-9e5e629
    PYTHONPATH=/tmp/bblab-9e5e629 python tests/data/make_engine_reference.py

``tests/test_kernel.py`` compares today's engine (compiled and numpy) with these runs. The cases
are named by :data:`CASES` (simulate keyword arguments), :data:`BATCH` and :data:`PLANT`; the
test file holds the same lists.
"""

import sys
from pathlib import Path

import numpy as np

from bblab import design, model
from bblab.simulate import Plant, simulate
from bblab.simulate.batch import monte_carlo
from bblab.simulate.blocks import Backlash, Friction
from bblab.simulate.sensors import Ping, TiltSensor

D2 = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])

#: name -> (simulate keyword arguments); every run 5 s at 100 Hz unless given
CASES = {
    "nonlinear_sat": dict(nonlinear=True, saturation_V=12.0),
    "nonlinear_sat_pwm_coulomb": dict(nonlinear=True, saturation_V=12.0, pwm=True,
                                      friction=Friction(0.01)),
    "every_block": dict(nonlinear=True, saturation_V=12.0, pwm=True, deadzone_V=0.1,
                        tilt=TiltSensor(adc_bits=10), ping=Ping(), velocity="difference",
                        alpha=0.5, friction=Friction(0.02, 0.04), backlash=Backlash(0.005),
                        delay=True, noise_x_m=1e-4, noise_theta_rad=2e-4, seed=3),
    "observer_integral": dict(nonlinear=True, velocity="observer", integral_gain=5.0,
                              noise_x_m=2e-4, seed=1),
    "linear_pwm_tilt": dict(pwm=True, tilt=TiltSensor(adc_bits=8), x0=[0.1, 0.0, 0.02, 0.0]),
    "linear_backlash": dict(backlash=Backlash(0.01), saturation_V=5.0),
    "load": dict(nonlinear=True, load=True, saturation_V=12.0),
    "falls_at_10Hz": dict(rate_hz=10.0, duration_s=15.0, nonlinear=True, saturation_V=12.0),
    "ping_hold": dict(reference=-0.4, x0=[-0.495, 0, 0, 0], ping=Ping(), duration_s=2.0),
    "substep_and_rate": dict(rate_hz=50.0, substep_s=3e-3, nonlinear=True, friction=Friction(0.03),
                             reference=lambda t: 0.05 * np.sin(2.0 * t)),
}

#: the Monte-Carlo: test_batch's blocks, 24 scenarios, 3 s
BATCH = dict(n=24, spread=0.15, seed=7, duration_s=3.0, nonlinear=True, saturation_V=12.0,
             pwm=True, friction=Friction(0.01, 0.02), backlash=Backlash(0.005),
             velocity="difference", alpha=0.3, deadzone_V=0.1)

#: a Monte-Carlo at 10 Hz, where some spools leave the beam and others do not
BATCH_FALLS = dict(n=16, spread=0.3, seed=4, rate_hz=15.0, duration_s=15.0, nonlinear=True,
                   saturation_V=12.0)

#: Plant stepped by hand (the simulated rig's path): options, 300 steps of 10 ms
PLANT = {
    "smooth": {},
    "linear": {"nonlinear": False},
    "friction": {"friction": Friction(0.02, 0.05)},
    "backlash": {"backlash": Backlash(0.01)},
    "load": {"load": True},
}


def plant_run(options):
    p = Plant(**options)
    p.reset([0.01, 0.02, 0.03, -0.5])
    return np.array([p.step(2.0 * np.sin(i / 20.0), 0.01) for i in range(300)])


def main(out):
    arrays = {}
    for name, kw in CASES.items():
        kw = {"duration_s": 5.0, **kw}
        r = simulate(D2, **kw)
        arrays[f"{name}/states"] = r.states
        arrays[f"{name}/control"] = r.control
        for k, v in r.measured.items():
            arrays[f"{name}/measured/{k}"] = v
    b = monte_carlo(D2, record=True, **BATCH)
    arrays["batch/x"] = b.x
    arrays["batch/control"] = b.control
    arrays["batch/fell"] = b.fell
    for k, v in b.metrics.items():
        arrays[f"batch/metrics/{k}"] = v
    b = monte_carlo(D2, **BATCH_FALLS)
    arrays["batch_falls/x"] = b.x
    arrays["batch_falls/fell"] = b.fell
    for name, kw in PLANT.items():
        arrays[f"plant/{name}"] = plant_run(kw)
    np.savez_compressed(out, **arrays)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("engine_reference.npz"))
