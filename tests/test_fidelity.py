"""One fidelity: the simulated rig and firmware in the loop run the same loop.

The agreement bound (bblab.rig.fidelity) is checked against an independent build of the
linearized loop (bblab.simulate.Plant's exact ZOH and a plain filtered-difference controller);
its quantization amplitudes against the sensors' datasheet resolutions. The FIL tests need
simavr and the AVR toolchain and are skipped with the reason otherwise.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from bblab import simulate
from bblab.rig import fidelity, fil
from bblab.rig import protocol as P
from bblab.rig.simlink import SimSerial
from bblab.rig.stream import Stream

# docs/report-claims.md: poles −6±6j, −20, −60 on the published model
K_REPORT = np.array([13.9274, 3.2497, 0.6386, -0.0069])
T = 0.01

MISSING = fil.missing_tools(sketch=True)
needs_fil = [pytest.mark.simavr, pytest.mark.toolchain,
             pytest.mark.skipif(bool(MISSING), reason="firmware-in-the-loop needs: "
                                + "; ".join(MISSING))]


@pytest.fixture(scope="module")
def elf(tmp_path_factory):
    if MISSING:
        pytest.skip("firmware-in-the-loop needs: " + "; ".join(MISSING))
    fil.build_harness()
    return fil.build_firmware(build_dir=tmp_path_factory.mktemp("fidelity_avr"))


# --- the bound ----------------------------------------------------------------------------------

def test_the_quantization_amplitudes_are_the_sensors_resolutions():
    q = fidelity.QUANT
    assert q["x"] == pytest.approx(2 * 344.424e-6 / 2, rel=1e-6)      # 2 µs at 1130 ft/s
    assert q["theta"] == pytest.approx(5.0 / 1023 / 2.0, rel=1e-9)    # 1 count, 2 V/g
    assert q["u"] == pytest.approx(12 / 255, rel=1e-12)               # 1 PWM count


def test_the_linear_loop_matches_an_independent_build():
    """A 0.1 mm PING error at period 0, through Plant(nonlinear=False) in two held pieces
    (the old PWM for 830 µs, then the new) and the firmware's filtered differences."""
    loop = fidelity.LinearLoop(K_REPORT, actuation_us=830)
    hx, hu = loop.impulse("x", 200)
    plant = simulate.Plant(nonlinear=False)
    e, a = 1e-4, 0.5
    x_prev = xm_prev = th_prev = vx = vt = u_prev = 0.0
    got_x, got_u = [], []
    for k in range(200):
        s = plant.state
        xm = x_prev + (e if k == 0 else 0.0)          # the echo of the period before
        thm = s[2]
        if k:
            vx = a * vx + (1 - a) * (xm - xm_prev) / T
            vt = a * vt + (1 - a) * (thm - th_prev) / T
        u = -(K_REPORT @ [xm, vx, thm, vt])
        got_x.append(xm)
        got_u.append(u)
        x_prev, xm_prev, th_prev = s[0], xm, thm
        plant.step(u_prev, 830e-6)
        plant.step(u, T - 830e-6)
        u_prev = u
    np.testing.assert_allclose(np.array(got_x) / e, hx, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.array(got_u) / e, hu, rtol=1e-6, atol=1e-6)


def test_the_bound_is_the_sum_of_its_terms():
    b = fidelity.agreement_bound(K_REPORT)
    for c, (gx, gu) in b.gains.items():
        scale = fidelity.QUANT[c] * (1.0 if c != "time" else 1.0)
        assert b.terms[c] == pytest.approx((gx * scale, gu * scale))
    assert b.x_m == pytest.approx(sum(t[0] for t in b.terms.values()))
    # the PING's rounding dominates: the filtered difference turns 0.34 mm into 50x more
    # velocity, and K's 3.25 V s/m into volts
    assert b.terms["x"][0] > b.terms["u"][0] > b.terms["theta"][0]
    assert 0 < b.rms_x_m < b.x_m / 10
    print("\nagreement bound for the report's K:\n" + b.summary())


# --- the two rigs -------------------------------------------------------------------------------

@pytest.mark.simavr
@pytest.mark.toolchain
def test_sim_rig_and_fil_agree_within_the_quantization(elf):
    """A seeded 5 cm step with a burst of PING noise and a kick: the telemetry of the two
    stays within the worst-case bound at every frame, and within twice the quantizers' RMS
    over the run."""
    K, nbar = fil.default_gains()
    spec = "burst:t=0.5,dur=1,sigma=0.001;kick:t=1.8,dv=0.05;seed=4"
    a, b, fr = fidelity.transcripts(K, nbar, seconds=3.0, disturb=spec, elf=elf)
    n = min(len(a), len(b))
    assert n >= 299 and a[0].xd == 0 and b[0].xd == 0       # both start at the armed period
    bound = fidelity.agreement_bound(K)
    dx = np.array([(fb.x - fa.x) * 1e-4 for fa, fb in zip(a[:n], b[:n])])
    du = np.array([(fb.u - fa.u) * 1e-3 for fa, fb in zip(a[:n], b[:n])])
    xa = np.array([f.x * 1e-4 for f in a[:n]])
    xb = np.array([f.x * 1e-4 for f in b[:n]])
    print(f"\nsim rig vs FIL over {n} frames: max |dx| = {1e3 * np.abs(dx).max():.2f} mm, "
          f"RMS {1e3 * np.sqrt(np.mean(dx ** 2)):.2f} mm (bound {1e3 * bound.x_m:.1f}, RMS "
          f"{1e3 * bound.rms_x_m:.2f}); max |du| = {np.abs(du).max():.3f} V (bound "
          f"{bound.u_V:.3f}); peak x {1e3 * xa.max():.2f} / {1e3 * xb.max():.2f} mm")
    assert np.abs(dx).max() <= bound.x_m
    assert np.abs(du).max() <= bound.u_V
    assert np.sqrt(np.mean(dx ** 2)) <= 2 * bound.rms_x_m
    assert np.sqrt(np.mean(du ** 2)) <= 2 * bound.rms_u_V
    assert abs(xa.max() - xb.max()) <= 4 * bound.rms_x_m             # the overshoot
    # the firmware's own echo rounding: within 1.5 µs of the PING's width (the amplitude the
    # bound takes) but for the micros() timer's interrupt now and then
    h = fr.history()
    f_hz = fr.harness.freq_hz
    steps = [c for c, (_, f) in zip(fr.frame_steps, fr.frames) if f.flags & int(P.Flag.ARMED)]
    # frame k carries the echo of period k - 1's trigger: the width the harness had in the
    # lockstep step that contains that period's start
    at = np.searchsorted(h["t"], np.array(steps[:n - 1]) / f_hz)
    true = h["echo_us"][at]
    err = np.array([f.echo_us for f in b[1:n]]) - true
    assert np.mean(np.abs(err) <= 1.5) >= 0.95, np.percentile(np.abs(err), [50, 95, 100])


def _session(port, K, nbar, **kw):
    from bblab.rig import Rig

    with Rig.connect(port, log_dir=False, **kw) as rig:
        rig.set_design(K, nbar)
        rig.set_limits(angle_rad=1.5)
        res = rig.step_experiment(0.05, duration_s=1.5, stall_s=30)
        return res, rig.counts()


@pytest.mark.parametrize("port", ["sim", pytest.param("fil", marks=needs_fil)])
def test_a_host_slowed_3x_gets_the_same_session_in_lockstep(port, monkeypatch, request):
    K, nbar = fil.default_gains()
    kw = {"elf": request.getfixturevalue("elf")} if port == "fil" else {}
    reads = []
    real_read = SimSerial.read

    def counting(self, size=1):
        reads.append(1)
        return real_read(self, size)

    monkeypatch.setattr(SimSerial, "read", counting)
    t0 = time.perf_counter()
    a, ca = _session(port, K, nbar, **kw)
    wall = time.perf_counter() - t0
    pause = 2.0 * wall / max(1, len(reads))           # the host then takes 3x as long, at least

    def slow(self, size=1):
        time.sleep(pause)
        return real_read(self, size)

    monkeypatch.setattr(SimSerial, "read", slow)
    t0 = time.perf_counter()
    b, cb = _session(port, K, nbar, **kw)
    assert time.perf_counter() - t0 >= 2.5 * wall
    assert ca == cb and ca["dropped"] == 0 and not a.events and not b.events
    assert np.array_equal(a.states, b.states) and np.array_equal(a.control, b.control)


def _timeline(fr, host):
    """The served loop's events and the host's reads and writes, by wall time, from 0.5 s of
    board time before the first WDG frame (or the last 2 s kept) to its end."""
    trace = list(fr.trace)
    wdg = [b for _, b, ev, d in trace if ev == "frame" and "WDG" in d]
    lo = (wdg[0] - 0.5) if wdg else (trace[-1][1] - 2.0 if trace else 0.0)
    rows = [(w, f"board {b:9.4f}  {ev:<9} {d}") for w, b, ev, d in trace if b >= lo]
    if not rows:
        return "(no served events)"
    w_lo, w_hi = rows[0][0], rows[-1][0]
    rows += [(w, f"{'':15} {ev:<9} {d}") for w, ev, d in host if w_lo <= w <= w_hi]
    rows.sort(key=lambda r: r[0])
    return "\n" + "\n".join(f"wall {w - w_lo:+9.4f}  {t}" for w, t in rows)


@pytest.mark.simavr
@pytest.mark.toolchain
def test_served_fil_keeps_lockstep_with_a_host_3x_slower_than_real_time(elf, monkeypatch):
    """Over the pty: a host that reads 3x slower than the telemetry comes slows board time
    to a third, loses no byte and trips no watchdog; its step agrees with a fast host's
    within the agreement bound (the heartbeats land a few µs apart in board time)."""
    K, nbar = fil.default_gains()
    bound = fidelity.agreement_bound(K)
    real_read = serial.Serial.read
    real_send = Stream._send_lines

    def run(slow):
        host = []                                         # (wall s, event, detail)

        def read(self, size=1):
            data = real_read(self, size)
            if data:
                host.append((time.monotonic(), "host-read", f"{len(data)} B"))
                if slow:
                    time.sleep(slow * len(data) / 5400.0)     # 5400 B/s of telemetry
            return data

        def send(self, lines, callback=None):
            host.append((time.monotonic(), "host-send", f"{lines} at board {self._board_us} µs"))
            return real_send(self, lines, callback)

        monkeypatch.setattr(serial.Serial, "read", read)
        monkeypatch.setattr(Stream, "_send_lines", send)
        with fil.FirmwareRig(elf, noise_x_m=0.0, noise_theta_rad=0.0, record=False) as fr:
            fr.start(speedup=1.0)
            t0, s0 = time.monotonic(), fr.time_s
            res, counts = _session(fr.port, K, nbar)
            rate = (fr.time_s - s0) / (time.monotonic() - t0)
            fr.stop()
            q = fr.harness.query()
        served = {k: getattr(fr, k) for k in ("host_waits", "host_wait_s", "watchdog_waits",
                                              "watchdog_expired", "lag_s")}
        ok = q["hostq_lost"] == 0 and q["dropped"] == 0 and counts["dropped"] == 0 and not res.events
        if not ok:
            print(f"served loop: {served}\nharness: {q}\nhost counts: {counts}\nevents: "
                  f"{res.events}\ntimeline:{_timeline(fr, host)}")
        assert ok, (counts, res.events, served, q)
        return res, rate

    fast, _ = run(0)
    slow, rate = run(3.0)
    assert rate < 0.5                                    # board time waited for the host
    n = min(fast.time.size, slow.time.size)
    assert n >= 150
    dx = np.abs(fast.states[:n, 0] - slow.states[:n, 0])
    print(f"\nserved FIL, host 3x slower: board at {rate:.2f}x real time; max |dx| "
          f"{1e3 * dx.max():.2f} mm (bound {1e3 * bound.x_m:.1f}), RMS "
          f"{1e3 * np.sqrt(np.mean(dx ** 2)):.2f} mm")
    assert dx.max() <= bound.x_m and np.sqrt(np.mean(dx ** 2)) <= 2 * bound.rms_x_m
    assert P.Flag.ARMED in P.Flag(int(slow.measured["flags"][-1]))


@pytest.mark.simavr
@pytest.mark.toolchain
def test_served_fil_waits_for_a_slow_heartbeat_but_not_for_a_silent_host(elf):
    """Armed with the 250 ms watchdog, a host that reads every frame but sends its heartbeat
    only every 0.4 s of wall time: board time waits for it, so the watchdog never trips. A host
    that stops sending trips it once the wait (WATCHDOG_GRACE_S of wall time) is over."""
    from bblab.rig.fil_rig import WATCHDOG_GRACE_S

    K, nbar = fil.default_gains()
    setup = [P.gains_line(K), P.nbar_line(nbar), P.ref_line(0.02), "LIM TH 1.5", "MODE CL",
             P.tel_line(1), "START"]
    with fil.FirmwareRig(elf, record=False) as fr:
        fr.start(speedup=1.0)
        with serial.Serial(fr.port, P.BAUDRATE, timeout=0.05) as s:
            time.sleep(0.3)
            s.write(("\n".join(setup) + "\n").encode())
            buf, t_hb, t0 = b"", time.monotonic(), time.monotonic()
            while time.monotonic() - t0 < 2.0:            # heartbeats 0.4 s apart (wall)
                buf += s.read(4096)
                if time.monotonic() - t_hb > 0.4:
                    s.write(b"HB\n")
                    t_hb = time.monotonic()
            frames = [P.Frame.decode(ln + b"\n") for ln in buf.split(b"\n")[:-1] if ln.startswith(b"T")]
            assert len(frames) > 50 and not any(f.flags & int(P.Flag.WDG) for f in frames)
            assert P.Flag.ARMED in P.Flag(frames[-1].flags)
            buf, t0 = b"", time.monotonic()                # then silence
            while time.monotonic() - t0 < WATCHDOG_GRACE_S + 1.5:
                buf += s.read(4096)
            frames = [P.Frame.decode(ln + b"\n") for ln in buf.split(b"\n")[:-1] if ln.startswith(b"T")]
        fr.stop()
    assert any(f.flags & int(P.Flag.WDG) for f in frames)


def _read_for(s, seconds, until=None):
    buf, t0 = b"", time.monotonic()
    while time.monotonic() - t0 < seconds:
        buf += s.read(4096)
        if until is not None and until in buf:
            break
    return buf


@pytest.mark.simavr
@pytest.mark.toolchain
def test_served_fil_holds_for_bytes_its_host_has_not_read_that_no_queue_counts(elf):
    """A pty's bytes reach the host's side from a kernel worker, late on a loaded machine: for
    a while the host cannot read them and FIONREAD does not count them. A host that throws its
    input away unread (tcflush) leaves the same; the board holds after HOST_AHEAD_BYTES all the
    same (bytes sent since the host's last read), still answers a command, and runs on once the
    host reads. Counting only the queues, board time ran on at the pace (about 1 s here)."""
    from bblab.rig.link import FRAME_LEN, HOST_AHEAD_BYTES

    with fil.FirmwareRig(elf, record=False) as fr:
        fr.start(speedup=1.0)
        with serial.Serial(fr.port, P.BAUDRATE, timeout=0.05) as s:
            assert b"READY" in _read_for(s, 10.0, until=b"\n")
            s.write(b"TEL 1\n")
            assert b"OK\n" in _read_for(s, 10.0, until=b"OK\n")
            t0, w0 = fr.time_s, time.monotonic()
            while time.monotonic() - w0 < 1.0:              # a host that never reads
                s.reset_input_buffer()
                time.sleep(0.02)
            held = fr.time_s - t0
            ahead = (HOST_AHEAD_BYTES // FRAME_LEN + 2) * P.PERIOD_S
            assert held <= ahead, f"board time ran {held:.3f} s while its host read nothing"
            s.reset_input_buffer()
            s.write(b"VER\n")                               # a command still gets its reply
            assert b"VER " in _read_for(s, 10.0, until=b"VER ")
            t1 = fr.time_s
            frames = _read_for(s, 0.5).count(b"\nT")        # reading, it runs on
        fr.stop()
    assert fr.time_s - t1 >= 0.2 and frames >= 20
