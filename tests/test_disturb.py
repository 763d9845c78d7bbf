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


# --- on the rigs --------------------------------------------------------------------------------

from bblab.rig import fidelity, fil  # noqa: E402
from bblab.rig import protocol as P  # noqa: E402
from bblab.rig.disturbing import RigDisturbance  # noqa: E402
from bblab.rig.simrig import SimRig  # noqa: E402

MISSING = fil.missing_tools(sketch=True)
T_RIG = 0.01     # the rig's control period (PROTOCOL.md: 100 Hz)
RIG_BLOCKS = Blocks(nonlinear=True, centripetal=False, pwm=True, ping=Ping(), tilt=TiltSensor(),
                    velocity="difference", alpha=0.5, saturation_V=12.0)


@pytest.fixture(scope="module")
def elf(tmp_path_factory):
    if MISSING:
        pytest.skip("firmware-in-the-loop needs: " + "; ".join(MISSING))
    fil.build_harness()
    return fil.build_firmware(build_dir=tmp_path_factory.mktemp("disturb_avr"))


def test_the_run_clock_starts_at_the_first_armed_frame_after_start():
    d = RigDisturbance("kick:t=0.02,dv=0.1")
    assert d.frame(int(P.Flag.ARMED), 0.1) is False          # armed, but no START seen
    d.host(b"MODE CL\nSTA")
    d.host(b"RT\r\n")
    assert d.frame(0, 0.2) is False                           # not armed yet
    assert d.frame(int(P.Flag.ARMED), 0.3) is True and d.run_time(0.35) == pytest.approx(0.05)
    assert [d.kick(t) for t in (0.30, 0.31, 0.32, 0.33)] == [0.0, 0.0, 0.1, 0.0]
    d.host(b"START\n")                                        # a new run restarts it
    assert d.frame(int(P.Flag.ARMED), 1.0) is True and d.kick(1.02) == 0.1
    d.reset()
    assert d.run_time(1.0) is None and d.kick(2.0) == 0.0


def test_the_sim_rig_logs_the_spec_in_the_session_metadata(tmp_path):
    import json

    from bblab.rig import Rig

    spec = "kick:t=0.5,dv=0.05;seed=2"
    with Rig.connect("sim", log_dir=tmp_path, disturb=spec) as rig:
        rig.set_design(K_rig := [13.9274, 3.2497, 0.6386, -0.0069])
        rig.set_limits(angle_rad=1.5)
        run = rig.step_experiment(0.05, duration_s=1.0)
        meta = json.loads(rig.last_log.meta_path.read_text())
    want = D.Disturbances.parse(spec).to_dict()
    assert run.meta["sim"]["disturb"] == want and meta["sim"]["disturb"] == want
    assert K_rig == [13.9274, 3.2497, 0.6386, -0.0069]
    with pytest.raises(ValueError, match="kick.dv = 2.0 is out of range"):
        SimRig(disturb="kick:t=1,dv=2")


def test_a_deadband_on_the_sim_rig_is_its_deadzone():
    def frames(**kw):
        rig = SimRig(seed=1, **kw)
        rig.power_on()
        rig.receive(b"K 13.9 3.25 0.64 -0.007\nNBAR 13.9\nREF 0.05\nLIM TH 1.5\nLIM WDG 10000\n"
                    b"MODE CL\nTEL 1\nSTART\n")
        for _ in range(150):
            rig.advance(step_us=900)
        return rig.take()

    assert frames(disturb="deadband:V=0.3") == frames(deadzone_V=0.3)


def _x(frames):
    return np.array([f.x * 1e-4 for f in frames])


@pytest.mark.simavr
@pytest.mark.toolchain
def test_the_same_spec_does_the_same_in_simulate_the_sim_rig_and_fil(elf):
    """One spec, three loops: a kick at 1 s, a push from 2 s, a dropout at 4 s. Each run
    minus its own undisturbed run:

    * the kick's peak excursion: the two rigs within the agreement bound of each other;
      simulate() within 20 % of them (its loop has neither the rigs' one-period PING delay
      nor the 0.83 ms actuation delay, so it is better damped; 10-16 % measured);
    * the push's offset: A·sin θ + a = 0 and u = 0 at rest give Δx = K₂·asin(a/A)/K₀, which
      all three hold to the PWM's dead band, ±½ count/K₀ (1.7 mm), averaged over 0.5 s;
    * the dropout trips the ball-lost stop at the first period at or after 4.005 s in
      simulate(), one period later on the rigs (they use an echo one period late).
    """
    K, nbar = fil.default_gains()
    spec = "kick:t=1,dv=0.05;push:t=2,a=0.2,dur=1.5;dropout:t=4.005,dur=0.02"
    s0 = simulate.simulate(K, nbar, reference=0.05, duration_s=4.5, blocks=RIG_BLOCKS)
    s1 = simulate.simulate(K, nbar, reference=0.05, duration_s=4.5, blocks=RIG_BLOCKS,
                           disturb=spec)
    a0, b0, _ = fidelity.transcripts(K, nbar, seconds=4.5, elf=elf)
    a1, b1, _ = fidelity.transcripts(K, nbar, seconds=4.5, disturb=spec, elf=elf)
    bound = fidelity.agreement_bound(K)
    t = np.arange(400) * T_RIG
    runs = {"simulate": s1.x[:400] - s0.x[:400], "sim rig": _x(a1)[:400] - _x(a0)[:400],
            "fil": _x(b1)[:400] - _x(b0)[:400]}
    kick, push = (t >= 1.0) & (t < 2.0), (t >= 3.0) & (t < 3.5)
    peak = {k: d[kick].max() for k, d in runs.items()}
    offset = {k: d[push].mean() for k, d in runs.items()}
    A = simulate.plant_coefficients()["a"]
    want = K[2] * math.asin(0.2 / A) / K[0]
    print("\nkick peak (mm):", {k: round(1e3 * float(v), 2) for k, v in peak.items()},
          "\npush offset (mm):", {k: round(1e3 * float(v), 2) for k, v in offset.items()},
          f"(formula {1e3 * want:.2f})")
    for d in runs.values():
        assert np.abs(d[t < 1.0]).max() < 1e-12               # the same run until the kick
    assert abs(peak["sim rig"] - peak["fil"]) <= bound.x_m
    for k in ("sim rig", "fil"):
        assert abs(peak["simulate"] - peak[k]) <= 0.2 * peak[k]
    for v in offset.values():
        assert abs(v - want) <= 0.5 * (12 / 255) / K[0]
    assert (4.01, "fault", "BALL") in [(round(t_, 3), n, w) for t_, n, w in s1.events]
    for frames in (a1, b1):                                  # ARMED frames: the last is 4.01
        assert len(frames) == 402 and not (frames[-1].flags & int(P.FAULT_FLAGS))


@pytest.mark.simavr
@pytest.mark.toolchain
def test_a_burst_is_the_same_noise_on_both_rigs(elf):
    """The PING of period k measures x + the schedule's noise of period k, on either rig, to
    the echo's rounding (½ µs simulated, 1.5 µs by the firmware's timer) and the frame's
    0.1 mm."""
    K, nbar = fil.default_gains()
    spec = "burst:t=0.2,dur=0.5,sigma=0.002;seed=9"
    sched = D.Disturbances.parse(spec).schedule()
    noise = np.array([sched.ping(k)[1] for k in range(100)])
    res = 0.172212e-3
    # the simulated rig: record the plant's x at each period
    rig = SimRig(noise_x_m=0, noise_theta_rad=0, disturb=spec, actuation_us=830)
    rig.power_on()
    rig.receive(("\n".join([P.gains_line(K), P.nbar_line(nbar), P.ref_line(0.05), "LIM TH 1.5",
                            "LIM WDG 10000", "MODE CL", P.tel_line(1), "START"]) + "\n").encode())
    xs, out = [], bytearray()
    for _ in range(100):
        xs.append(rig.plant.state[0])
        rig.advance(step_us=900)
        out += rig.take()
    frames = [P.Frame.decode(ln + b"\n") for ln in bytes(out).split(b"\n") if ln.startswith(b"T")]
    xm = np.array([f.xm * 1e-4 for f in frames])[1:100]      # frame k: x of period k - 1
    err = xm - (np.array(xs[:99]) + noise[:99])
    assert np.abs(err).max() <= 0.5 * res + 0.5e-4 + 1e-9
    assert np.count_nonzero(noise) == 50
    # firmware in the loop: the plant's x at each trigger, from its history
    _, b, fr = fidelity.transcripts(K, nbar, seconds=1.2, disturb=spec, elf=elf)
    h = fr.history()
    steps = [c for c, (_, f) in zip(fr.frame_steps, fr.frames) if f.flags & int(P.Flag.ARMED)]
    at = np.searchsorted(h["t"], np.array(steps[:99]) / fr.harness.freq_hz)
    xm = np.array([f.xm * 1e-4 for f in b[1:100]])
    err = xm - (h["x"][at] + noise[:99])
    assert np.mean(np.abs(err) <= 1.5 * res + 0.5e-4) >= 0.95, np.abs(err).max()


@pytest.mark.simavr
@pytest.mark.toolchain
def test_drift_and_deadband_do_the_same_in_all_three(elf):
    """A 200 mV drift of the tilt sensor (100 mV/s for 2 s) reads as θ + asin(0.1); at rest
    u = 0 gives Δx = −K₂·asin(0.1)/K₀, to the PWM's dead band. A 1.2 V deadband is more than
    the step's first command (K₀·5 cm = 0.70 V) and what the PING's rounding adds to it
    through the velocity filter (a 5 µs echo error: 0.14 V): the spool never moves, in any of
    the three."""
    K, nbar = fil.default_gains()
    drift = "drift:t=0.5,rate=100,dur=2"
    want = -K[2] * math.asin(0.1) / K[0]
    s0 = simulate.simulate(K, nbar, reference=0.05, duration_s=4.0, blocks=RIG_BLOCKS)
    s1 = simulate.simulate(K, nbar, reference=0.05, duration_s=4.0, blocks=RIG_BLOCKS,
                           disturb=drift)
    a0, b0, _ = fidelity.transcripts(K, nbar, seconds=4.0, elf=elf)
    a1, b1, _ = fidelity.transcripts(K, nbar, seconds=4.0, disturb=drift, elf=elf)
    t = np.arange(390) * T_RIG
    late = (t >= 3.0) & (t < 3.9)
    for name, d in (("simulate", s1.x[:390] - s0.x[:390]), ("sim rig", _x(a1)[:390] - _x(a0)[:390]),
                    ("fil", _x(b1)[:390] - _x(b0)[:390])):
        assert abs(d[late].mean() - want) <= 0.5 * (12 / 255) / K[0], (name, d[late].mean(), want)
        assert np.abs(d[t < 0.5]).max() < 1e-12
    band = "deadband:V=1.2"
    s = simulate.simulate(K, nbar, reference=0.05, duration_s=2.0, blocks=RIG_BLOCKS, disturb=band)
    a, b, fr = fidelity.transcripts(K, nbar, seconds=2.0, disturb=band, elf=elf)
    assert np.all(s.control == 0) and np.abs(s.x).max() == 0
    assert np.abs(_x(a)).max() <= 2e-4                      # the PING's rounding, no motion
    h = fr.history()                                         # the firmware's truth (its frames
    assert np.all(h["u"] == 0) and np.all(h["x"] == 0)       # show its timer's echo errors)
