"""Protocol v1.2's controller modes through the rig client, on the simulated rig.

Integral action and the observer (``bblab.rig.modes``) with gains from ``bblab.design``; the
negotiation with an older rig; the checks before anything is sent; the Fig. 8 friction test
(the firmware-in-the-loop half is in ``tests/test_fil.py``); and the two points of
PROTOCOL.md the simulated rig now keeps: ``STAT maxus`` and the watchdog's reference point.

Pinned numbers come from PROTOCOL.md (the watchdog's 26th step, ``maxus`` 0, ranges), from
the report's plant and gains (the stiction band computed below) and from the friction fitted
to the report's Fig. 8 (``bblab.simulate.fit.FITTED``), never from the code under test.
"""
import numpy as np
import pytest

from bblab import design, model
from bblab.rig import ProtocolError, Rig, VersionMismatch
from bblab.rig import protocol as P
from bblab.rig.simrig import SimRig
from bblab.simulate.blocks import Friction
from bblab.simulate.fit import FITTED

PLAIN = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])      # the report's K
# the same poles and an integrator pole at -2 rad/s (bblab.design, augmented placement)
INTEGRAL = design.place_integral(model.linear(), [-6 + 6j, -6 - 6j, -20, -60, -2])
OBSERVER = design.discrete_observer(model.linear(), 100, np.exp(-np.array([30, 31, 32, 33]) / 100))
FIG8_FRICTION = Friction(FITTED.coulomb_m_s2, FITTED.static_m_s2)


def _rig(**kw):
    return Rig.connect("sim", log_dir=False, **kw)


def test_the_rig_says_it_has_the_modes_and_starts_in_the_v1_loop():
    with _rig() as rig:
        assert rig.minor == 2 and rig.has_modes
        c = rig.controller()
        assert (c.estimator, c.integral, c.integral_V) == ("FD", False, 0.0)


def test_an_older_rig_gets_no_v12_command():
    # a v1.0/v1.1 rig sends no minor= (PROTOCOL.md, Versions): the client refuses the modes
    # itself, before sending anything, and says to re-flash
    assert P.parse_hello("READY proto=1 fw=1.0.0").minor == 1
    with _rig() as rig:
        rig.minor = 1
        before = rig.stats()["rxerr"]
        for call in (lambda: rig.set_integral(5.0), lambda: rig.set_observer(OBSERVER),
                     lambda: rig.set_estimator("OBS"), rig.controller,
                     lambda: rig.set_design(INTEGRAL)):
            with pytest.raises(VersionMismatch, match="needs protocol 1.2.*flash"):
                call()
        rig.minor = 2
        assert rig.stats()["rxerr"] == before and rig.controller().estimator == "FD"


def test_bad_gains_are_refused_before_anything_is_sent():
    with _rig() as rig:
        cases = [
            (lambda: rig.set_integral(1e6), r"KI = 1000000.0 is out of range"),
            (lambda: rig.set_integral(5.0, limit_V=13), r"LIM I = 13 is out of range.*12"),
            (lambda: rig.set_observer(design.luenberger(model.linear(), [-30, -31, -32, -33])),
             r"observer.kind = 'luenberger' is not allowed; allowed: a discrete"),
            (lambda: rig.set_observer(design.discrete_observer(
                model.linear(), 50, np.exp(-np.array([30, 31, 32, 33]) / 50))),
             r"sample time = 0.02 s is not allowed; allowed: 0.01 s"),
            (lambda: rig.set_observer(Phi=np.eye(4) * 2e5, Gamma=np.zeros(4), L=np.ones((4, 2))),
             r"OBS PHI 0 0 = 200000.0 is out of range; allowed: -100000 ≤ value ≤ 100000"),
            (lambda: rig.set_observer(Phi=np.eye(3), Gamma=np.zeros(4), L=np.ones((4, 2))),
             r"PHI has shape \(3, 3\); allowed: \(4, 4\)"),
            (lambda: rig.set_observer(Phi=np.eye(4), Gamma=np.zeros(4), L=np.full((4, 2), np.nan)),
             r"L = .* is out of range; allowed: finite"),
            (lambda: rig.set_estimator("KALMAN"), r"estimator = 'KALMAN' is not allowed"),
            (lambda: rig.set_design([1e6, 0, 0, 0]), r"K = 1000000.0 is out of range"),
        ]
        for call, msg in cases:
            with pytest.raises(ValueError, match=msg):
                call()
        assert rig.stats()["rxerr"] == 0                    # not one line reached the rig
        c = rig.controller()
        assert (c.estimator, c.integral) == ("FD", False)


def test_the_loop_structure_is_fixed_while_armed_and_its_gains_are_not():
    with _rig() as rig:
        rig.set_observer(OBSERVER)
        rig.set_integral(2.0, limit_V=0.5)
        rig.set_design(PLAIN)
        rig.command("MODE CL")
        rig.command("START")
        for line in ("EST FD", "INT OFF", "OBS PHI 0 0 1", "MODE OL"):
            with pytest.raises(ProtocolError, match="ERR 5 armed"):
                rig.command(line)
        for line in ("KI 3", "LIM I 1", "K 13 3 0.6 0", "REF 0.01", "FILT 0.6"):
            assert rig.command(line).ok
        c = rig.controller()
        assert (c.estimator, c.integral) == ("OBS", True)
        rig.stop()


def test_integral_design_goes_whole_and_the_observer_is_what_the_rig_holds():
    with _rig() as rig:
        rig.set_design(INTEGRAL, integral_limit_V=0.5)
        # four gains in 40 characters: 5 to 7 significant digits each
        np.testing.assert_allclose(rig.K, INTEGRAL.K, rtol=1e-4)
        assert rig.Nbar == rig.K[0]
        assert rig.settings["KI"] == pytest.approx(INTEGRAL.Ki, rel=1e-6)
        assert rig.settings["LIM I"] == 0.5 and rig.settings["INT"] == "ON"
        rig.set_observer(OBSERVER)
        Phi, Gam, L = rig.sim.core.s.obs.matrices()             # the port's copy: the rig's
        np.testing.assert_allclose(Phi, OBSERVER.sys.A, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(Gam, OBSERVER.sys.B[:, 0], rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(L, OBSERVER.L, rtol=1e-6, atol=1e-12)


def _settled_step(r, design_, *, observer=None, seconds=8.0, seed=0, **rig_kw):
    with _rig(seed=seed, **rig_kw) as rig:
        rig.set_limits(angle_rad=1.5)
        rig.set_design(design_, integral_limit_V=0.5 if hasattr(design_, "Ki") else None)
        if observer is not None:
            rig.set_observer(observer)
        res = rig.step_experiment(r, duration_s=seconds)
        return res, float(rig.sim.plant.state[0]) - r


def test_integral_action_removes_the_fig8_friction_error_on_the_sim_rig():
    """With the spool friction fitted to the report's Fig. 8 (Coulomb 0.065, static
    0.146 m/s²), the plain loop sticks short of a 2 cm step; integral action in the firmware
    takes the spool to within 1 mm."""
    # independent: the spool sticks while |A[1,2] θ| <= static friction; at rest the motor
    # holds u = K0 e - K2 θ = 0, so the plain loop can stop anywhere with |e| <= band
    A = model.linear().A
    band = FITTED.static_m_s2 / A[1, 2] * PLAIN.K[2] / PLAIN.K[0]
    assert 3.5e-3 < band < 4.0e-3
    for seed in (0, 1, 2):
        _, e_plain = _settled_step(0.02, PLAIN, seed=seed,
                                   plant_options={"friction": FIG8_FRICTION})
        res, e_int = _settled_step(0.02, INTEGRAL, seed=seed,
                                   plant_options={"friction": FIG8_FRICTION})
        assert 1.2e-3 < abs(e_plain) <= band, e_plain              # it keeps its error
        assert abs(e_int) < 1e-3, e_int                             # integral action: gone
        assert not res.events
    # without friction the plain loop has none to keep (the report's Nbar = K0)
    _, e_free = _settled_step(0.02, PLAIN)
    assert abs(e_free) < 0.5e-3


def test_observer_estimates_are_quieter_than_filtered_differences_under_ping_noise():
    """Settled at a 2 cm step with 0.5 mm of PING noise: the observer's dx/dt is several times
    quieter than the filtered difference's, and the loop still holds the step."""
    noisy = {"noise_x_m": 0.5e-3}
    fd, _ = _settled_step(0.02, PLAIN, seconds=4.0, **noisy)
    obs, e = _settled_step(0.02, PLAIN, observer=OBSERVER, seconds=4.0, **noisy)
    late = fd.time > 2.0
    sd_fd, sd_obs = np.std(fd.states[late, 1]), np.std(obs.states[late, 1])
    # filtered difference: (1 - a)/T * sqrt(2) * 0.5 mm ~ 35 mm/s white; the observer filters
    assert sd_fd > 0.02 and sd_obs < sd_fd / 3, (sd_fd, sd_obs)
    assert abs(e) < 2e-3 and not obs.events


def test_sim_rig_stat_maxus_is_zero_whatever_the_host():
    # PROTOCOL.md STAT: the simulated rig computes its steps in no board time
    with _rig() as rig:
        rig.set_design(PLAIN)
        rig.set_limits(angle_rad=1.5)
        rig.step_experiment(0.02, duration_s=0.5)
        st = rig.stats()
        assert st["maxus"] == 0 and st["ovr"] == 0 and st["frames"] > 40


def test_sim_rig_watchdog_stops_at_the_26th_step_after_the_last_message():
    # PROTOCOL.md Safety: the first step that starts more than LIM WDG = 250 ms after the
    # message; steps every 10 ms, the message between two steps: the 26th step after it
    rig = SimRig(seed=0)
    rig.power_on()
    for _ in range(3):
        rig.advance()
    # a slow open-loop drive (the beam turns about 0.4 rad in 0.26 s), after the 3rd step
    rig.receive(b"MODE OL\nVOLT 0.05\nLIM TH 1.5\nTEL 1\nSTART\n")
    assert rig.take().endswith(b"OK\nOK\nOK\nOK\nOK\n")
    duties = []
    for _ in range(40):
        rig.advance()
        f = P.Frame.decode(rig.take())
        duties.append((f.u, f.flags))
    driven = [u != 0 for u, _ in duties]
    assert all(driven[:25]) and not any(driven[25:])              # off at the 26th step
    assert duties[25][1] & P.Flag.WDG
