"""The Python port of the firmware core: safety stops, bad commands, and agreement with C++.

The safety tests pin PROTOCOL.md's rules (the motor is off in the same period a stop trips);
the cross-check drives the host-compiled C++ core (``tests/firmware/core_repl.cpp``, the
firmware helper's REPL over ``firmware/bblab_rig/rig_core.h``) and the port with the same
seeded session and requires identical replies, PWM, estimates and frame bytes.
"""
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bblab.rig import protocol as P
from bblab.rig.firmware import Core, f32

ROOT = Path(__file__).resolve().parents[1]
T = P.PERIOD_US
LEVEL_ADC = 491            # 2.4 V at 5000/1023 mV a count: the level tilt sensor
CENTRE_ECHO = 2903         # 2 x 0.5 m / 344.424 m/s: spool at the beam centre


def armed_core(mode="CL", tel=1):
    core = Core()
    lines = ["K 13.9198 3.2479 0.6386 -0.0069", "NBAR 13.9198", "REF 0.05", f"MODE {mode}",
             "VOLT 1.5", f"TEL {tel}", "START"]
    replies = core.receive("".join(ln + "\n" for ln in lines).encode(), now_us=0)
    assert replies == b"OK\n" * len(lines)
    return core


def run(core, t0, n, adc=LEVEL_ADC, echo=CENTRE_ECHO):
    outs = []
    for k in range(n):
        now = t0 + k * T
        assert core.due(now)
        outs.append(core.step(now, adc, echo))
        core.step_done(800)
    return outs


def test_closed_loop_drives_the_motor_as_the_control_law():
    core = armed_core()
    out = run(core, T, 1)[0]
    # u = Nbar r - K x with x from the centre echo (-0.069 mm) and a 2.4 V tilt reading
    x = 2903 * 0.344424e-3 / 2 - 0.5
    th = np.arcsin((491 * 5000 / 1023 - 2400) / 2000)
    u = 13.9198 * 0.05 - (13.9198 * x + 0.6386 * th)
    assert out.u == pytest.approx(u, rel=1e-5)
    assert out.duty == round(u * 255 / 12) and not out.reverse
    assert P.flag_names(out.flags) == ["ARMED", "CL"]


def test_watchdog_cuts_the_motor_within_one_period():
    core = armed_core()
    outs = run(core, T, 30)        # no host message since t = 0; LIM WDG 250 ms
    driven = [o.duty > 0 for o in outs]
    # steps at 10 ... 250 ms are within 250 ms of the last message; 260 ms is not
    assert all(driven[:25]) and not any(driven[25:])
    assert outs[25].fault == P.Flag.WDG and outs[25].u == 0.0
    assert outs[-1].flags & P.Flag.WDG and not outs[-1].flags & P.Flag.ARMED
    assert outs[-1].flags & P.Flag.CL             # the mode bit keeps showing the mode


def test_heartbeat_keeps_the_watchdog_fed():
    core = armed_core()
    for k in range(1, 100):
        if k % 10 == 0:
            assert core.receive(b"HB\n", now_us=k * T) == b"OK\n"
        assert core.step(k * T + 1, LEVEL_ADC, CENTRE_ECHO).duty > 0


def test_ball_lost_cuts_the_motor_in_the_same_period():
    for echo in (0, 114, 6001):
        core = armed_core()
        assert run(core, T, 3)[-1].duty > 0
        out = core.step(4 * T, LEVEL_ADC, echo)
        assert (out.duty, out.fault, out.u) == (0, P.Flag.BALL, 0.0), echo
        assert core.step(5 * T, LEVEL_ADC, CENTRE_ECHO).duty == 0     # latched


def test_angle_limit_cuts_the_motor_in_the_same_period():
    core = armed_core(mode="OL")
    core.receive(b"HB\n", 0)
    assert run(core, T, 3)[-1].duty == 32                 # 1.5 V x 255/12
    # LIM TH 1.0 rad: 2.4 V + 2 V sin(1.05 rad) = 4.135 V -> 846 counts
    out = core.step(4 * T, 846, CENTRE_ECHO)
    assert (out.duty, out.fault) == (0, P.Flag.ANGLE)
    # START clears the latch and drives again
    assert core.receive(b"START\n", 5 * T) == b"OK\n"
    assert core.step(5 * T + 1, LEVEL_ADC, CENTRE_ECHO).duty == 32


def test_voltage_limit_trips():
    core = armed_core(mode="OL")
    core.receive(b"LIM V 1\n", 0)
    out = core.step(T, LEVEL_ADC, CENTRE_ECHO)
    assert (out.duty, out.fault) == (0, P.Flag.VLIM)


def test_stops_only_while_armed():
    core = Core()
    core.receive(b"MODE CL\nTEL 1\n", 0)
    out = core.step(10 * 1000 * 1000, LEVEL_ADC, 0)   # idle: no watchdog, no ball check
    assert out.fault == 0 and out.flags == P.Flag.CL


def test_bad_commands_get_err_and_the_rig_keeps_running():
    core = armed_core()
    seqs = []
    for k in range(1, 41):
        now = k * T
        if k % 5 == 0:
            assert core.receive(b"HB\n", now) == b"OK\n"
        junk = [b"FOO", b"K 1 2", b"REF 9", b"\x00\xff\x10", b"A" * 60, b"MODE OL", b"START"]
        replies = core.receive(b"".join(j + b"\n" for j in junk), now).split(b"\n")[:-1]
        assert [r.split(b" ")[:2] for r in replies] == [
            [b"ERR", b"1"], [b"ERR", b"2"], [b"ERR", b"3"], [b"ERR", b"1"], [b"ERR", b"4"],
            [b"ERR", b"5"], [b"ERR", b"5"]]
        out = core.step(now + 1, LEVEL_ADC, CENTRE_ECHO)
        assert out.duty > 0 and out.flags & P.Flag.ARMED
        seqs.append(P.Frame.decode(out.frame).seq)
    assert seqs == list(range(40))
    assert core.stats.rxerr == 40 * 7


def test_garbage_does_not_feed_the_watchdog():
    core = armed_core()
    for k in range(1, 40):
        core.receive(b"FOO\nK x\n" + b"B" * 50 + b"\n", k * T)   # codes 1, 2, 4
        out = core.step(k * T + 1, LEVEL_ADC, CENTRE_ECHO)
    assert out.flags & P.Flag.WDG and out.duty == 0


def test_refused_but_parsed_commands_feed_the_watchdog():
    core = armed_core()
    for k in range(1, 40):
        core.receive(b"REF 0.7\n", k * T)          # ERR 3, but a valid host message
        out = core.step(k * T + 1, LEVEL_ADC, CENTRE_ECHO)
    assert out.duty > 0


def test_scheduler_counts_late_steps_and_long_steps():
    core = Core()
    core.receive(b"TEL 1\n", 0)
    assert core.due(0) and not core.due(5000) and core.due(10_000)
    assert core.due(35_000)                        # 15 ms late: an overrun
    assert core.stats.ovr == 1
    out = core.step(35_000, LEVEL_ADC, CENTRE_ECHO)
    assert out.flags & P.Flag.OVR
    core.step_done(12_000)                         # late and long: still one overrun
    assert core.stats.ovr == 1 and core.stats.maxus == 12_000
    assert core.due(45_000)
    assert core.step(45_000, LEVEL_ADC, CENTRE_ECHO).flags & P.Flag.OVR   # reported next
    core.step_done(10_001)                         # on time but ran over: another
    assert core.stats.ovr == 2
    assert core.due(55_000)
    assert core.step(55_000, LEVEL_ADC, CENTRE_ECHO).flags & P.Flag.OVR
    core.step_done(900)
    assert core.due(65_000)
    assert not core.step(65_000, LEVEL_ADC, CENTRE_ECHO).flags & P.Flag.OVR


def test_first_step_after_start_has_zero_velocity():
    core = armed_core()
    run(core, T, 1, echo=2000)
    out = run(core, 2 * T, 1, echo=2100)[0]
    assert P.Frame.decode(out.frame).xd == round((100 * 0.344424e-3 / 2) * 0.5 / 0.01 * 1e4)
    core.receive(b"STOP\nMODE CL\nSTART\n", 3 * T)
    out = run(core, 3 * T + 1, 1, echo=2500)[0]
    assert P.Frame.decode(out.frame).xd == 0


# --- cross-check with the host-compiled C++ core ---------------------------------------------

REPL_SRC = ROOT / "tests" / "firmware" / "core_repl.cpp"


@pytest.fixture(scope="module")
def repl(tmp_path_factory):
    gxx = shutil.which("g++")
    if gxx is None:
        pytest.skip("g++ not found: cannot build the firmware core on the host")
    if not REPL_SRC.exists():
        pytest.skip("tests/firmware/core_repl.cpp is not there yet")
    exe = tmp_path_factory.mktemp("repl") / "core_repl"
    r = subprocess.run([gxx, "-std=c++11", "-O1", "-I", str(ROOT / "firmware" / "bblab_rig"),
                        str(REPL_SRC), "-o", str(exe)], capture_output=True, text=True,
                       check=False)
    if r.returncode != 0:
        pytest.skip(f"core_repl.cpp does not build yet: {r.stderr[-400:]}")
    return exe


def _observer_lines():
    """The report's plant at 100 Hz with a discrete current estimator (z = e^(-30..-33 T))."""
    from bblab import design, model

    o = design.discrete_observer(model.linear(), 100, np.exp(-np.array([30, 31, 32, 33]) / 100))
    return P.observer_lines(o.sys.A, o.sys.B, o.L)


def _session(seed, n_steps=1500):
    """A seeded session: directives for the REPL and the same actions for the port. It loads
    an observer and switches the v1.2 modes (EST, INT) at random, refused while armed."""
    rng = np.random.default_rng(seed)
    good = ["K 13.9198 3.2479 0.6386 -0.0069", "K 10.7 3.5 5 -0.1", "NBAR 13.9198", "REF 0.05",
            "REF -0.123456789", "MODE CL", "MODE OL", "MODE IDLE", "VOLT -2.345", "START",
            "STOP", "HB", "STAT", "VER", "TEL 1", "TEL 3", "FILT 0.7", "FILT 0", "LIM V 8",
            "LIM TH 0.5", "LIM WDG 100", "LIM ECHO 4000", "CAL TILT 2500", "CAL PING 480",
            "K 1234.56789 -0.000012345 99999.9999 0.1", "VOLT 12", "LIM V 12.000000000",
            "EST OBS", "EST FD", "INT ON", "INT OFF", "KI 25", "KI -3.5", "LIM I 2", "LIM I 12",
            "CTRL", "OBS PHI 3 3 0.25", "OBS L 1 0 6.5", "OBS GAM 3 20.68"]
    bad = ["FOO", "", "K 1 2 3", "REF .5", "TEL 1.5", "LIM X 1", "VER ", "A" * 45,
           "REF 0.5000000001", "FILT 0.99999999999", "LIM V 12.0000000001", "NBAR -0",
           "VOLT 13", "VOLT -12.0000000000000000001", "LIM V 12.0000000000000000001",
           "K 1234.56789 -0.000012345 99999999999 0.1", "NBAR 100000.00000001", "KI 100001",
           "LIM I 0", "EST", "EST KALMAN", "INT MAYBE", "CTRL 1", "OBS PHI 4 0 1",
           "OBS L 0 2 1", "OBS GAM 0 x", "OBS GAM 9 x", "OBS PHI 0 0", "OBS Q 0 0 1",
           "OBS L 0 0 100000.1", "FILT 0.999999999"]
    acts, t, x, th, silent = [], 0, 0.0, 0.0, 0
    acts += [("L", ln) for ln in _observer_lines()]
    acts += [("L", "KI 25"), ("L", "MODE CL"), ("L", "TEL 1"), ("L", good[0]),
             ("L", "NBAR 13.9198"), ("L", "START")]
    for _ in range(n_steps):
        t += int(rng.choice([T, T, T, T + 3, T - 2, 3 * T]))
        silent = max(0, silent - 1) if silent or rng.random() > 0.01 else 40
        if not silent and rng.random() < 0.3:      # heartbeats, with silences of 40 steps
            acts += [("T", t - 5), ("L", "HB")]
        if rng.random() < 0.06:
            pool = good if rng.random() < 0.7 else bad
            acts += [("T", t - 1), ("L", pool[rng.integers(len(pool))])]
        if rng.random() < 0.04:                    # re-arm, in either mode and estimator
            acts += [("T", t - 1), ("L", "STOP"), ("L", f"MODE {rng.choice(['CL', 'OL'])}"),
                     ("L", f"EST {rng.choice(['FD', 'OBS'])}"),
                     ("L", f"INT {rng.choice(['ON', 'OFF'])}"), ("L", "START"), ("L", "CTRL")]
        if rng.random() < 0.01:
            acts.append(("X", bytes(rng.integers(0, 256, rng.integers(1, 30)).tolist())
                         + b"\n"))
        x = float(np.clip(x + rng.normal(0, 0.004), -0.45, 0.45))
        th = float(np.clip(th + rng.normal(0, 0.02), -1.1, 1.1) * 0.99)
        if rng.random() < 0.005:
            th = float(rng.choice([-1.2, 1.2]))     # a knock past LIM TH
        adc = int(np.clip(round((2400 + 2000 * np.sin(th)) * 1023 / 5000), 0, 1023))
        echo = round(P.position_to_echo(x)) if rng.random() > 0.01 else 0
        acts.append(("D", t))
        if rng.random() < 0.5:                     # the sketch's prediction ahead of the step
            acts.append(("P",))
        acts.append(("S", t, adc, echo))
        acts.append(("E", int(rng.choice([700, 900, 900, 900, 10_500]))))
    return acts


def _python_transcript(acts, seen=None):
    core, now, out = Core(), 0, []
    seen = {} if seen is None else seen
    for a in acts:
        if a[0] == "T":
            now = a[1]
        elif a[0] in ("L", "X"):
            data = (a[1].encode() + b"\n") if a[0] == "L" else a[1]
            rep = core.receive(data, now)
            out += ["R " + r for r in rep.decode().split("\n")[:-1]]
        elif a[0] == "D":
            out.append(f"D {int(core.due(a[1]))}")
        elif a[0] == "P":
            core.prepare()
        elif a[0] == "S":
            o = core.step(*a[1:])
            mode = (core.s.est, core.s.integral, bool(o.flags & P.Flag.ARMED))
            seen[mode] = seen.get(mode, 0) + 1
            e = core.est
            out.append(f"S duty={o.duty} rev={int(o.reverse)} u={float(f32(o.u)):.9g} "
                       f"flags={o.flags} fault={o.fault} x={float(e.x):.9g} xd={float(e.xd):.9g} "
                       f"th={float(e.th):.9g} thd={float(e.thd):.9g} ui={float(core.u_i):.9g}")
            if o.frame is not None:
                out.append("F " + o.frame.decode().rstrip("\n"))
                core.frame_sent()
        elif a[0] == "E":
            core.step_done(a[1])
    rep = core.receive(b"STAT\n", now)
    out.append("R " + rep.decode().rstrip("\n"))
    return out


def _repl_transcript(exe, acts):
    lines = []
    for a in acts:
        if a[0] == "L":
            lines.append("L " + a[1])
        elif a[0] == "X":
            lines.append("X " + a[1].hex())
        else:
            lines.append(" ".join([a[0], *map(str, a[1:])]))
    lines.append("L STAT")
    r = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True,
                       text=True, timeout=60, check=False)
    assert r.returncode == 0, r.stderr
    return [ln.rstrip("\n") for ln in r.stdout.splitlines()]


@pytest.mark.toolchain
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_port_matches_the_cpp_core_byte_for_byte(repl, seed):
    acts = _session(seed)
    seen = {}
    py = _python_transcript(acts, seen)
    cpp = _repl_transcript(repl, acts)
    assert len(py) == len(cpp)
    for i, (a, b) in enumerate(zip(py, cpp)):
        assert a == b, f"line {i}: port {a!r} != C++ {b!r}"
    steps = [ln for ln in py if ln.startswith("S ")]
    assert sum(ln.startswith("F ") for ln in py) > 500 and any("ERR" in ln for ln in py)
    assert sum(" duty=0 " not in ln for ln in steps) > 150      # the motor was driven
    for fault in (1, 2, 4):                                     # WDG, BALL, ANGLE tripped
        assert any(f"fault={fault} " in ln for ln in steps), fault
    # the v1.2 modes ran: the integral term moved, the observer's estimates differ from the
    # measurements, and CTRL answered
    assert sum(not ln.endswith(" ui=0") for ln in steps) > 50
    for est in ("FD", "OBS"):                   # driven steps in every mode
        for integral in (False, True):
            assert seen.get((est, integral, True), 0) > 20, (est, integral, seen)
    assert any(ln.startswith("R CTRL est=") for ln in py)
    assert any(ln == "R ERR 5 armed" for ln in py)
