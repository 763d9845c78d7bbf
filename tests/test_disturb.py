"""The disturbance and fault spec (bblab.simulate.disturb) and what it does in simulate().

Expected values come from independent computations: linear superposition through the exact
closed-loop path (a kick is the response from the state [0, dv, 0, 0]), the steady state of
u = Nbar·r − K·x̂ under a push or a tilt offset (solved by hand below), and the firmware's
ball-lost rule of PROTOCOL.md (an echo below 115 µs stops the motor in that period).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bblab import design, model, simulate
from bblab.simulate import disturb as D
from bblab.simulate.blocks import Blocks
from bblab.simulate.sensors import Ping, TiltSensor


@pytest.fixture(scope="module")
def des():
    return design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])


# --- the spec -----------------------------------------------------------------------------------

def test_text_and_json_round_trip():
    text = "kick:t=2,dv=0.05;push:t=1,a=0.02,dur=0.5;dropout:t=3,dur=0.02;" \
           "burst:t=1,dur=0.5,sigma=0.002;drift:rate=5;deadband:V=0.8;seed=7"
    d = D.Disturbances.parse(text)
    assert d.seed == 7 and len(d.items) == 6 and d.deadband_V == 0.8 and d.timed
    assert D.Disturbances.parse(str(d)) == d
    assert D.Disturbances.parse(d.to_json()) == d
    assert D.Disturbances.from_dict(json.loads(json.dumps(d.to_dict()))) == d
    assert D.Disturbances.parse(text, seed=3).seed == 3
    assert d.of("kick") == (D.Kick(2.0, 0.05),)
    assert math.isinf(D.Disturbances.parse("push:t=0,a=0.1").items[0].dur)
    assert not D.Disturbances.parse("") and not D.Disturbances.parse("deadband:V=1").timed


@pytest.mark.parametrize("text, words", [
    ("kick:t=2,dv=5", ["kick.dv", "5.0", "-1 … 1", "m/s"]),
    ("kick:t=-1,dv=0", ["kick.t", "-1.0", "0 … 3600", "(s)"]),
    ("burst:t=0,dur=0,sigma=0.001", ["burst.dur", "0.0", "> 0 and <= 60"]),
    ("burst:t=0,dur=1,sigma=1", ["burst.sigma", "1.0", "0 … 0.05", "(m)"]),
    ("drift:rate=nan", ["drift.rate", "nan", "-100 … 100", "mV/s"]),
    ("deadband:V=20", ["deadband.V", "20.0", "0 … 12", "(V)"]),
    ("kik:t=1", ["kind 'kik'", "kick, push, dropout, burst, drift, deadband"]),
    ("kick:t=1,dv=0.1,x=2", ["field 'x'", "t (s), dv (m/s)"]),
    ("kick:t=1", ["kick needs dv"]),
    ("kick:t=a,dv=1", ["kick.t", "'a'", "not a number"]),
    ("deadband:V=1;deadband:V=2", ["deadband", "twice"]),
    ("seed=-1", ["seed=N"]),
    ('{"items": [{"t": 1}]}', ["'kind'"]),
])
def test_bad_input_names_field_value_and_range(text, words):
    with pytest.raises(ValueError) as e:
        D.Disturbances.parse(text)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_the_schedule_on_the_period_grid():
    s = D.Disturbances.parse("kick:t=0.02,dv=0.1;push:t=0.015,a=0.3,dur=0.01;"
                             "dropout:t=0.025,dur=0.02;drift:t=0.1,rate=10,dur=1").schedule(0.01)
    # a kick lands at the first step boundary at or after its time, once
    assert [s.kick(None, 0.0), s.kick(0.0, 0.01), s.kick(0.01, 0.02), s.kick(0.02, 0.03)] == \
        [0.0, 0.0, 0.1, 0.0]
    assert [s.push(t) for t in (0.01, 0.015, 0.02, 0.025)] == [0.0, 0.3, 0.3, 0.0]
    # the dropout covers the periods k with 0.025 <= k·T < 0.045: k = 3, 4
    assert [s.ping(k)[0] for k in range(6)] == [False, False, False, True, True, False]
    assert s.tilt_offset_mv(0.05) == 0 and s.tilt_offset_mv(0.6) == pytest.approx(5.0)
    assert s.tilt_offset_mv(5.0) == pytest.approx(10.0)          # held after dur


def test_burst_noise_is_seeded_and_the_same_per_period():
    a = D.Disturbances.parse("burst:t=0.1,dur=0.2,sigma=0.001;seed=5").schedule()
    b = D.Disturbances.parse("burst:t=0.1,dur=0.2,sigma=0.001;seed=5").schedule()
    c = D.Disturbances.parse("burst:t=0.1,dur=0.2,sigma=0.001;seed=6").schedule()
    na = [a.ping(k)[1] for k in range(40)]
    assert na == [b.ping(k)[1] for k in range(40)]
    assert na != [c.ping(k)[1] for k in range(40)]
    on = np.array(na[10:30])
    assert all(v == 0 for v in na[:10] + na[30:]) and np.all(on != 0)
    assert 0.5e-3 < on.std() < 2e-3


# --- in simulate() ------------------------------------------------------------------------------

def test_a_kick_is_the_response_from_a_velocity_state(des):
    """Linear loop: the kicked run minus the plain run is the run from x0 = [0, dv, 0, 0]."""
    r = simulate.simulate(des, reference=0.05, duration_s=3.0)
    k = simulate.simulate(des, reference=0.05, duration_s=3.0, disturb="kick:t=1.5,dv=0.05")
    free = simulate.simulate(des, reference=0.0, duration_s=1.5, x0=[0, 0.05, 0, 0],
                             method="exact")
    assert k.meta["disturb"] == {"seed": 0, "items": [{"kind": "kick", "t": 1.5, "dv": 0.05}]}
    dx = k.x - r.x
    assert np.abs(dx[:150]).max() < 1e-15           # exact path vs loop: round-off
    np.testing.assert_allclose(dx[150:], free.x, atol=1e-12)


def test_a_push_and_a_tilt_offset_move_the_steady_state(des):
    """ẍ = A·θ + a and u = 0 at rest: θ = −a/A; then Nbar·r − K0·x − K2·θ_meas = 0."""
    K, A = np.asarray(des.K, float), simulate.plant_coefficients()["a"]
    push = simulate.simulate(des, reference=0.0, duration_s=6.0, disturb="push:t=0,a=0.02")
    assert push.x[-1] == pytest.approx(K[2] * 0.02 / (A * K[0]), rel=1e-3)
    assert push.theta[-1] == pytest.approx(-0.02 / A, rel=1e-3)
    # a 10 mV offset of the tilt sensor (drifting at 20 mV/s for 0.5 s): θ_meas = θ + asin(5 mV/V)
    tilt = simulate.simulate(des, reference=0.0, duration_s=6.0,
                             disturb="drift:t=0,rate=20,dur=0.5")
    d_th = math.asin(0.010 / TiltSensor().sensitivity_V_per_g)
    assert tilt.x[-1] == pytest.approx(-K[2] * d_th / K[0], rel=1e-3)
    assert abs(tilt.theta[-1]) < 1e-6          # the beam is level, the sensor is not


def test_a_dropout_trips_the_ball_lost_stop(des):
    blocks = Blocks(nonlinear=True, centripetal=False, ping=Ping(), tilt=TiltSensor(), pwm=True)
    r = simulate.simulate(des, reference=0.05, duration_s=2.0, blocks=blocks,
                          disturb="dropout:t=1.005,dur=0.03")
    assert (1.01, "fault", "BALL") in [(round(t, 3), n, d) for t, n, d in r.events]
    k = int(np.argmin(np.abs(r.time - 1.01)))
    assert np.any(r.control[:k] != 0) and np.all(r.control[k:] == 0)
    assert r.measured["echo_us"][k] == 0 and r.measured["echo_us"][k - 1] > 0


def test_a_burst_adds_the_schedules_noise_to_the_measurement(des):
    spec = "burst:t=0.5,dur=0.3,sigma=0.002;seed=2"
    r = simulate.simulate(des, reference=0.05, duration_s=1.0, disturb=spec)
    s = D.Disturbances.parse(spec).schedule()
    want = np.array([s.ping(k)[1] for k in range(r.time.size)])
    np.testing.assert_allclose(r.measured["x_meas_m"] - r.x, want, atol=1e-15)
    assert np.count_nonzero(want) == 30


def test_deadband_is_the_deadzone_block(des):
    a = simulate.simulate(des, reference=0.05, duration_s=2.0, disturb="deadband:V=0.4")
    b = simulate.simulate(des, reference=0.05, duration_s=2.0, deadzone_V=0.4)
    assert np.array_equal(a.x, b.x) and a.meta["disturb"]["items"][0] == {"kind": "deadband",
                                                                           "V": 0.4}


def test_exact_method_refuses_timed_disturbances(des):
    with pytest.raises(ValueError, match="method='exact'"):
        simulate.simulate(des, method="exact", disturb="kick:t=1,dv=0.1")
    with pytest.raises(ValueError, match="kick.dv"):
        simulate.simulate(des, disturb="kick:t=1,dv=3")
