"""Firmware in the loop: the reference sketch's real .elf in simavr against the simulated plant.

Needs simavr, libsimavr-dev, libelf-dev, a C compiler and the AVR toolchain
(gcc-avr avr-libc arduino-core-avr); skipped with the reason otherwise. The sketch is built
into a temporary folder with ``firmware/Makefile`` (``bblab.rig.fil.build_firmware``).

Numbers pinned here come from PROTOCOL.md (100 Hz, 250 ms watchdog, 115 µs … LIM ECHO echo
window, READY/VER text, A2 tilt pin), from the report (poles −6±6j, −20, −60; K of
docs/report-claims.md), and from the host-compiled core's Python port (bblab.rig.firmware),
never from the harness under test.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from served import SERVED_S

from bblab.rig import fil
from bblab.rig import protocol as P
from bblab.rig.firmware import Core

MISSING = fil.missing_tools(sketch=True)

pytestmark = [
    pytest.mark.simavr,
    pytest.mark.toolchain,
    pytest.mark.skipif(bool(MISSING), reason="firmware-in-the-loop needs: " + "; ".join(MISSING)),
]

FREQ = 16_000_000
PERIOD_CYCLES = FREQ // 100                      # PROTOCOL.md: 100 Hz
# docs/report-claims.md: poles −6±6j, −20, −60 → K = [13.9198 3.2479 0.6386 −0.0069]; bblab.design
# gives 13.9274 (A[1,2] = 1.7748, not the report's printed 1.7758): use the design's.
K_REPORT = np.array([13.9198, 3.2479, 0.6386, -0.0069])


@pytest.fixture(scope="module")
def elf(tmp_path_factory):
    fil.build_harness()
    return fil.build_firmware(build_dir=tmp_path_factory.mktemp("fil_avr"))


@pytest.fixture(scope="module")
def gains():
    K, nbar = fil.default_gains()
    np.testing.assert_allclose(K, K_REPORT, rtol=2e-3, atol=1e-4)
    return K, nbar


def scripted(elf, **kw):
    return fil.FirmwareRig(elf, pty=False, **kw)


def first(frames, pred):
    return next(((c, f) for c, f in frames if pred(f)), (None, None))


def first_step(fr, pred):
    """The cycle at which the control step of the first frame with ``pred`` began, and the
    frame (its bytes leave after the step's echo is timed, a few ms later)."""
    return next(((s, f) for s, (_, f) in zip(fr.frame_steps, fr.frames) if pred(f)),
                (None, None))


def duty_at(fr, cycle):
    """The harness's PWM duty at the end of the lockstep step that ended at ``cycle``."""
    h = fr.history()
    i = int(np.searchsorted(h["t"], cycle / FREQ))
    assert h["t"][i] == cycle / FREQ
    return int(h["duty"][i])


# --- the harness itself ------------------------------------------------------------------------

def test_pins_come_from_the_sketch_header():
    pins = fil.sketch_pins()
    # PROTOCOL.md: the tilt sensor on A2; pins.h: R3 shield PWM D3, DIR D12, BRAKE D9, PING D7
    assert pins == {"tilt": 2, "ping": 7, "pwm": 3, "dir": 12, "brake": 9, "probe": 6,
                    "baud": P.BAUDRATE}
    ardumoto = fil.sketch_pins(extra_flags="-DBBLAB_SHIELD=BBLAB_SHIELD_ARDUMOTO")
    assert ardumoto["dir"] == 2 and ardumoto["brake"] == -1 and ardumoto["pwm"] == 3


def test_harness_lines_and_bad_input(elf):
    with fil.Harness(elf, pty=False, tap=True) as h:
        assert h.freq_hz == FREQ and h.pty is None
        out = b""
        for _ in range(20):
            r = h.step(2400.0, 2903, 1000)
            out += r.tx
        # PROTOCOL.md handshake: the firmware's own banner says nothing of a simulation
        assert out.startswith(b"READY proto=1 fw=1.1.0 minor=2\n")
        assert 20 * 16_000 <= r.cycle <= 20 * 16_000 + 4   # 20 ms; an instruction may overrun
        assert r.duty == 0 and not r.reverse
        assert r.triggers == 2   # 100 Hz: a step at boot and one 10 ms later, a trigger each
        with pytest.raises(fil.HarnessError, match="tilt_mV"):
            h.step(-5, 2903, 1000)
        with pytest.raises(fil.HarnessError, match="refused"):
            h._send("Y")
            h._readline()
        h.step(2400.0, 2903, 1000)   # still answering
    with pytest.raises(FileNotFoundError, match="does not exist"):
        fil.Harness(elf.parent / "nope.elf")
    with pytest.raises(ValueError, match="harness option"):
        fil.Harness(elf, pins={"led": 13})


def test_sensor_inputs_reach_the_firmware(elf):
    # Open loop at VOLT 1.5 (PROTOCOL.md: duty = round(1.5*255/12) = 32); the frame's raw
    # fields carry what the harness put on A2 and the PING pin.
    with scripted(elf, plant=_FrozenPlant(), record=True) as fr:
        fr.tilt_override_mv = 3000.0
        fr.echo_override = 3500
        fr.wait_ready()
        for line in ("MODE OL", "VOLT -1.5", "TEL 1", "START"):
            assert fr.command(line) == "OK"
        fr.advance(0.05)
        c, f = fr.frames[-1]
        assert f.adc == 3000 * 1024 // 5000     # datasheet: floor(V·1024/VREF) = 614
        assert abs(f.echo_us - 3500) <= 8           # interrupt latency: a few µs
        assert f.u == -1500 and P.Flag.ARMED in P.Flag(f.flags)
        assert duty_at(fr, c) == 32
        assert fr.history()["reverse"][-1] == 1     # DIR high for u < 0


@pytest.mark.parametrize("tag, want", [("fil", " sim=fil"), (None, "")])
def test_the_harness_marks_the_board_simulated_not_the_firmware(elf, tag, want):
    # PROTOCOL.md v1.1: the serving layer adds sim= to READY and VER; every other byte is
    # the firmware's
    with scripted(elf, sim_tag=tag, record=False) as fr:
        assert fr.wait_ready() == "READY proto=1 fw=1.1.0 minor=2" + want
        assert fr.command("VER") == "VER proto=1 fw=1.1.0 minor=2" + want
        assert fr.command("VERX") == "ERR 1 unknown command"
        assert fr.command("TEL 1") == "OK"
        fr.advance(0.05)
        assert fr.bad_frames == 0 and len(fr.frames) >= 4
    with pytest.raises(fil.HarnessError, match="--sim-tag = Bad! is not allowed"):
        fil.Harness(elf, pty=False, sim_tag="Bad!")


class _FrozenPlant:
    """A plant that ignores the motor: for tests of the I/O alone."""

    off_beam = False

    def __init__(self):
        self.state = np.zeros(4)

    def reset(self, x0=None):
        self.state = np.zeros(4) if x0 is None else np.asarray(x0, float)

    def step(self, u, dt):
        return self.state


# --- closed loop -------------------------------------------------------------------------------

def test_closed_loop_step_settles(elf, gains):
    K, nbar = gains
    ref = 0.02
    with scripted(elf) as fr:
        fil.arm_closed_loop(fr, K, nbar, extra=("LIM WDG 10000", "LIM TH 1.5"))
        fr.advance(0.3)
        t0 = fr.time_s
        assert fr.command(P.ref_line(ref)) == "OK"
        fr.advance(2.5)
        h = fr.history()
        t, x = h["t"] - t0, h["x"]
        faults = [f for _, f in fr.frames if f.flags & int(P.FAULT_FLAGS)]
    assert not faults
    # the design settles in ~0.7 s (σ = 6 1/s); give it 2 s, then the spool stays within 5 %
    # of the step (±1 mm: the PING's µs steps and interrupt jitter are ~0.2 mm)
    late = t > 2.0
    assert np.all(np.abs(x[late] - ref) < 0.05 * ref), np.abs(x[late] - ref).max()
    assert abs(np.mean(x[late]) - ref) < 0.5e-3
    assert x[t > 0].max() < 2 * ref                 # no wild overshoot


@pytest.mark.parametrize("mode", fil.MODES)
def test_firmware_matches_python_port(elf, gains, mode):
    """Same sensor sequence → same frames, byte for byte, and the same PWM duty, in every
    controller mode (protocol v1.2: integral action, the observer, both)."""
    K, nbar = gains
    lines = [P.gains_line(K), P.nbar_line(nbar), P.ref_line(0.02), "LIM WDG 10000",
             "LIM TH 1.5", *fil.mode_lines(mode), "MODE CL", P.tel_line(1), "START"]
    with scripted(elf) as fr:
        fr.wait_ready()
        for line in lines:
            assert fr.command(line) == "OK"
        fr.advance(1.5)
        frames = [(c, f) for c, f in fr.frames if f.flags & int(P.Flag.ARMED)]
        duties = [duty_at(fr, c) for c, _ in frames]
        assert fr.bad_frames == 0
    assert len(frames) >= 140
    seqs = [f.seq for _, f in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "a frame was skipped"
    f0 = frames[0][1]
    assert f0.xd == 0 and f0.thd == 0                # the first step after START

    core = Core()
    core.receive(("\n".join(lines) + "\n").encode("ascii"), now_us=f0.t_us)
    core.seq = f0.seq
    du_v, dduty, same = [], [], 0
    for (_, f), duty in zip(frames, duties):
        out = core.step(f.t_us, f.adc, f.echo_us)
        ref = P.Frame.decode(out.frame)
        du_v.append(abs(ref.u - f.u) * 1e-3)
        dduty.append(abs(out.duty - duty))
        same += out.frame == f.encode()
    print(f"\nfirmware vs Python port ({mode}) over {len(frames)} steps: max |du| = "
          f"{max(du_v):.3f} V, max |d duty| = {max(dduty)} PWM counts, identical frames "
          f"{same}/{len(frames)}")
    assert max(du_v) <= 1e-3       # the wire's 1 mV
    assert max(dduty) <= 1         # one PWM count (a rounding tie)
    assert same >= len(frames) - 2


def test_lockstep_runs_are_deterministic(elf, gains):
    K, nbar = gains

    def run():
        with scripted(elf, record=False) as fr:
            fil.arm_closed_loop(fr, K, nbar, ref=0.01, extra=("LIM WDG 10000",))
            fr.advance(0.6)
            return [f.encode() for _, f in fr.frames]

    a, b = run(), run()
    assert len(a) > 50 and a == b


# --- safety ------------------------------------------------------------------------------------

def test_watchdog_stops_the_motor(elf, gains):
    K, nbar = gains
    with scripted(elf) as fr:
        fil.arm_closed_loop(fr, K, nbar, ref=0.01, extra=("LIM TH 1.5",))   # LIM WDG 250
        for _ in range(5):                          # a host that keeps talking: armed
            fr.advance(0.1)
            assert fr.command("HB") == "OK"
        last_rx = fr.harness.query()["last_rx_cycle"]
        fr.advance(0.5)                             # then silence
        c_trip, f_trip = first_step(fr, lambda f: f.flags & int(P.Flag.WDG))
        assert f_trip is not None, "no WDG flag after 0.5 s of silence"
        before = [f for c, (_, f) in zip(fr.frame_steps, fr.frames) if c < c_trip]
        assert P.Flag.ARMED in P.Flag(before[-1].flags)
        assert not f_trip.flags & int(P.Flag.ARMED) and f_trip.u == 0
        silent = (c_trip - last_rx) / FREQ
        # PROTOCOL.md: off in the first period after 250 ms without a valid message
        assert 0.250 < silent <= 0.250 + 0.010, silent
        h = fr.history()
        assert np.all(h["duty"][h["t"] >= c_trip / FREQ] == 0)
        print(f"\nwatchdog: motor off {1e3 * silent:.1f} ms after the host's last byte")


@pytest.mark.parametrize("echo_us", [0, 7000])   # no echo; beyond LIM ECHO 6000
def test_ball_lost_stops_the_motor(elf, gains, echo_us):
    K, nbar = gains
    with scripted(elf) as fr:
        fil.arm_closed_loop(fr, K, nbar, ref=0.01, extra=("LIM WDG 10000", "LIM TH 1.5"))
        fr.advance(0.4)
        assert not any(f.flags & int(P.FAULT_FLAGS) for _, f in fr.frames)
        t_lost = fr.harness.cycle
        fr.echo_override = echo_us
        fr.advance(0.1)
        c_trip, f_trip = first_step(fr, lambda f: f.flags & int(P.Flag.BALL))
        assert f_trip is not None
        assert f_trip.echo_us == (0 if echo_us == 0 else pytest.approx(echo_us, abs=8))
        # the echo of the trigger after t_lost (≤ 1 period later) is used one step later, and
        # the frame is whole once its 54 bytes are on the wire (4.7 ms at 115200 baud; a frame
        # is stamped with the 1 ms harness step its '\n' came in): ≤ 2 periods + 4.7 + 2 ms
        assert (c_trip - t_lost) / FREQ <= 0.020 + 54 * 10 / P.BAUDRATE + 0.002
        assert not f_trip.flags & int(P.Flag.ARMED) and f_trip.u == 0
        h = fr.history()
        assert np.all(h["duty"][h["t"] >= c_trip / FREQ] == 0)


# --- timing ------------------------------------------------------------------------------------

@pytest.mark.parametrize("mode", fil.MODES)
def test_control_step_cycles_and_cpu_load(elf, mode):
    t = fil.measure_timing(elf, seconds=1.0, mode=mode)
    print(f"\n{mode}: " + t.summary())
    assert 99 <= t.steps <= 101
    assert abs(t.period_cycles - PERIOD_CYCLES) < 200          # the 100 Hz schedule
    assert 1_000 < t.mean_cycles <= t.max_cycles <= t.worst_cycles < PERIOD_CYCLES
    assert t.cpu_load == pytest.approx(t.mean_cycles / t.period_cycles, rel=0.02)
    # the firmware's own micros() timing of its longest step (STAT maxus, 4 µs ticks) agrees
    # with the probe pin's cycle count
    assert abs(t.maxus - t.worst_cycles / 16) <= 12, (t.maxus, t.worst_cycles / 16)
    assert t.overruns == 0
    assert t.realtime_factor > 0 and t.avr_realtime_factor > 0
    assert t.within_goal, f"control step {t.worst_ms:.3f} ms > the issue's 1 ms goal"
    # the frame's text (firmware 1.1.0: after the motor output) was timed on its own: 54 bytes
    # of hex and CRC, a few dozen cycles a byte
    assert 500 < t.report_mean_cycles <= t.report_max_cycles < 4000


# --- serving on the pty ------------------------------------------------------------------------

def test_pty_speaks_the_protocol_and_resets_on_open(elf):
    serial = pytest.importorskip("serial")
    with fil.FirmwareRig(elf, record=False) as fr:
        assert fr.port.startswith("/dev/")
        fr.start(speedup=None)
        time.sleep(0.2)                 # the board boots and prints READY to nobody
        banner = b"READY proto=1 fw=1.1.0 minor=2 sim=fil\n"
        with serial.Serial(fr.port, P.BAUDRATE, timeout=5.0) as s:
            # fresh: opening reset it; the harness marks it simulated (PROTOCOL.md v1.1). The
            # banner comes whole, or cut (or not at all) when pyserial's open flushed the input
            # while it arrived: PROTOCOL.md's clients then ask VER, as this one does
            first = s.readline()
            assert banner.endswith(first), first
            s.timeout = SERVED_S
            s.write(b"VER\nFOO\n")
            lines = [s.readline()]
            while lines[-1] and banner.endswith(lines[-1]) and len(lines) < 3:
                lines.append(s.readline())         # a banner that came after the 5 s above
            assert lines[-1] == b"VER proto=1 fw=1.1.0 minor=2 sim=fil\n", lines
            assert s.readline() == b"ERR 1 unknown command\n"
        fr.stop()
        assert fr.harness.query()["resets"] == 1


def test_each_run_has_its_own_link_and_none_makes_the_shared_one(elf, tmp_path):
    """uart_pty_connect() would point the fixed /tmp/simavr-uart0 at every run's pty (one name
    for all the runs on a machine); the harness wires the pty itself, and --link makes a link
    of the run's own, gone at exit."""
    src = (fil.firmware_dir() / "fil" / "fil_harness.c").read_text()
    calls = [ln for ln in src.splitlines() if "uart_pty_connect(" in ln
             and not ln.lstrip().startswith(("*", "/*", "//"))]
    assert calls == []
    links = [tmp_path / "a" / "uart0", tmp_path / "b" / "uart0"]
    for ln in links:
        ln.parent.mkdir()
    with fil.FirmwareRig(elf, record=False, link=links[0]) as a, \
            fil.FirmwareRig(elf, record=False, link=links[1]) as b:
        assert a.port != b.port
        assert [str(ln.readlink()) for ln in links] == [a.port, b.port]
    assert not any(ln.exists() or ln.is_symlink() for ln in links)


def test_a_host_that_pauses_loses_no_byte_of_the_pty(elf):
    """6 s of telemetry (about 32 kB) while the host reads nothing: more than the pty's kernel
    buffer and uart_pty's FIFO hold; the harness's backlog keeps it, in order."""
    serial = pytest.importorskip("serial")
    with fil.FirmwareRig(elf, record=False) as fr, serial.Serial(fr.port, P.BAUDRATE,
                                                                 timeout=0) as s:
        fr.advance(0.05)                   # opening the pty reset the board: it boots
        s.write(b"TEL 1\n")
        fr.advance(6.0)
        assert fr.harness.query()["hostq"] > 0       # the backlog is in use
        s.write(b"TEL 0\n")
        data, deadline = b"", time.monotonic() + SERVED_S
        # read while stepping (the backlog drains per step) until the reply to TEL 0, the last
        # thing the sketch sends: counting quiet reads instead would end early when uart_pty's
        # thread is starved on a loaded host with bytes still in its FIFO
        while data.count(b"\nOK\n") < 2 and time.monotonic() < deadline:
            fr.advance(0.01)
            data += s.read(1 << 16)
        q = fr.harness.query()
        tapped = [f.encode() for _, f in fr.frames]
    assert q["hostq_lost"] == 0
    lines = data.split(b"\n")
    assert lines[-1] == b""
    frames = [ln + b"\n" for ln in lines[:-1] if ln.startswith(b"T")]
    others = [ln for ln in lines[:-1] if not ln.startswith(b"T")]
    assert others == [b"READY proto=1 fw=1.1.0 minor=2 sim=fil", b"OK", b"OK"]
    assert len(frames) >= 590 and frames == tapped     # every frame the AVR sent, in order
    seq = [P.Frame.decode(f).seq for f in frames]
    assert seq == list(range(seq[0], seq[0] + len(seq)))


def test_rig_client_step_over_the_pty(elf, gains):
    client = pytest.importorskip("bblab.rig.client")
    K, nbar = gains
    with fil.FirmwareRig(elf) as fr:
        # paced to the wall clock, at half its rate: a host that pauses on a loaded machine
        # then does not back the sketch's serial output up until it skips frames
        fr.start(speedup=0.5)
        with client.Rig.connect(fr.port, log_dir=False) as rig:
            assert (rig.protocol, rig.firmware, rig.simulation) == (1, "1.1.0", "fil")
            assert not rig.lockstep                  # the pty runs on the wall clock
            rig.set_design(K, nbar)
            # wall time on a loaded machine: a watchdog and a stall time that ride out pauses
            rig.set_limits(angle_rad=1.5, watchdog_ms=2000)
            res = rig.step_experiment(reference=0.02, duration_s=2.0, stall_s=10.0)
            seen = f"counts {rig.counts()}, events {res.events}, lag {fr.lag_s:.2f} s"
        fr.stop()
        h = fr.history()
        # the run ends with STOP at the last armed frame; the plant drifts after it for as long
        # as the host takes to close (wall time), so its truth is taken up to that frame
        t_end = max(c for c, f in fr.frames if f.flags & int(P.Flag.ARMED)) / FREQ
    assert res.meta["simulated"] is True and res.meta["source"] == "firmware in the loop"
    t = np.asarray(res.time)
    x_hat = res.states[:, 0]
    assert t[-1] >= 1.9, seen
    late = t > 1.5
    assert late.sum() >= 40, seen                              # most of the last 0.5 s
    assert abs(np.mean(x_hat[late]) - 0.02) < 1e-3, seen       # the firmware's estimate
    last = (h["t"] > t_end - 0.3) & (h["t"] <= t_end)
    assert last.sum() >= 290                                   # 0.3 s of 1 ms steps
    assert abs(np.mean(h["x"][last]) - 0.02) < 1e-3            # the plant's truth


def test_rig_client_over_fil_in_lockstep_is_repeatable_whatever_the_host_speed(elf, gains,
                                                                               monkeypatch,
                                                                               tmp_path):
    """``Rig.connect("fil")``: the AVR and the plant advance only as the client reads, so a
    session is the same bytes however slow or loaded the host (here: 2 ms more per read)."""
    from bblab.rig.simlink import SimSerial

    client = pytest.importorskip("bblab.rig.client")
    K, nbar = gains

    def session():
        with client.Rig.connect("fil", elf=elf, log_dir=tmp_path) as rig:
            assert (rig.protocol, rig.firmware, rig.simulation, rig.lockstep) == (1, "1.1.0",
                                                                                 "fil", True)
            rig.set_design(K, nbar)
            rig.set_limits(angle_rad=1.5)         # the watchdog stays at 250 ms (board time)
            res = rig.step_experiment(reference=0.02, duration_s=2.0)
            return res, rig.counts(), rig.stats()

    a, counts, stats = session()
    real_read = SimSerial.read

    def slow_read(self, size=1):
        time.sleep(0.002)
        return real_read(self, size)

    monkeypatch.setattr(SimSerial, "read", slow_read)
    b, counts_b, stats_b = session()
    for k in ("seq", "adc", "echo_us", "flags"):
        assert np.array_equal(a.measured[k], b.measured[k]), k
    assert np.array_equal(a.states, b.states) and np.array_equal(a.control, b.control)
    assert counts == counts_b == {"frames": counts["frames"], "dropped": 0, "corrupt": 0,
                                  "bad_lines": 0}
    assert stats == stats_b and stats["ovr"] == 0 and stats["rxerr"] == 0
    assert not a.events                               # no fault: the watchdog was fed
    t, x_hat = a.time, a.states[:, 0]
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.0, abs=0.011)
    assert np.all(np.diff(a.measured["seq"]) == 1)    # every frame, in order
    assert abs(np.mean(x_hat[t > 1.5]) - 0.02) < 1e-3    # settled on the 2 cm step
    assert a.meta["simulated"] is True and a.meta["source"] == "firmware in the loop"
    assert Path(a.meta["log"]).name.startswith("simulated-session-")


def test_serve_prints_the_pty_and_stops(elf):
    serial = pytest.importorskip("serial")
    out = []
    th = threading.Thread(target=lambda: out.append(fil.serve(elf, duration_s=1.5,
                                                              print_fn=out.append)))
    th.start()
    deadline = time.monotonic() + 10
    while not out and time.monotonic() < deadline:
        time.sleep(0.02)
    assert out and str(out[0]).startswith("/dev/")
    with serial.Serial(out[0], P.BAUDRATE, timeout=SERVED_S) as s:
        assert s.readline().startswith(b"READY proto=1")
    th.join(10)
    assert out[-1] == 0
    msgs = []
    assert fil.serve(elf.parent / "missing.elf", print_fn=msgs.append) == 2
    assert "missing.elf" in msgs[0]


def _children(pid):
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(c) for c in f.read().split()]


def _gone(pid, within_s=30.0):
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().split(")")[-1].split()[0] == "Z":     # a zombie has ended
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_ending_rig_serve_firmware_ends_its_harness(elf, sig):
    """A harness left running keeps a core busy: ``kill`` (SIGTERM) ends the server as Ctrl-C
    does, and even SIGKILL of the server ends the harness (the kernel's parent-death signal)."""
    import signal
    import subprocess

    proc = subprocess.Popen([sys.executable, "-m", "bblab", "rig", "serve", "--firmware", str(elf)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().startswith("/dev/")
        harness = _children(proc.pid)
        assert len(harness) == 1
        proc.send_signal(getattr(signal, sig))
        proc.wait(60)
        assert _gone(harness[0]), f"the harness {harness[0]} still runs after {sig} of its server"
    finally:
        proc.kill()
        proc.wait(60)          # a loaded host: the server stops its harness first


def test_cli_rig_serve_firmware(elf):
    """``bblab rig serve --firmware ELF`` prints the pty first; the client talks to the real sketch."""
    import subprocess
    import sys

    serial = pytest.importorskip("serial")
    proc = subprocess.Popen([sys.executable, "-m", "bblab", "rig", "serve", "--firmware", str(elf)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/"), port + proc.stderr.read()
        with serial.Serial(port, P.BAUDRATE, timeout=SERVED_S) as s:
            # opening resets the board; pyserial may flush part of READY as it opens (the
            # client rides this out the same way: it asks VER). Served FIL runs paced to the
            # wall clock, slower than real time on a loaded host: read until the reply comes.
            time.sleep(0.5)
            s.write(b"VER\n")
            lines = [s.readline()]
            while lines[-1] and not lines[-1].startswith(b"VER") and len(lines) < 4:
                lines.append(s.readline())
            assert b"VER proto=1 fw=1.1.0 minor=2 sim=fil\n" in lines, lines
    finally:
        proc.terminate()
        proc.wait(60)          # a loaded host: the server stops its harness first
    r = subprocess.run([sys.executable, "-m", "bblab", "rig", "serve", "--firmware", str(elf),
                        "--fault", "drop=0.1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--fault" in r.stderr
    r = subprocess.run([sys.executable, "-m", "bblab", "rig", "serve", "--firmware", str(elf),
                        "--disturb", "burst:t=1,dur=0.5,sigma=0.5"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "disturbance burst.sigma = 0.5 is out of range" in r.stdout


# --- protocol v1.2: integral action and the observer on the real binary ------------------------

def _fil_step(elf, design_, r, seconds, *, observer=None, plant=None, limit_V=0.5):
    from bblab.rig.client import Rig

    with Rig.connect("fil", elf=elf, log_dir=False, plant=plant) as rig:
        assert rig.has_modes and rig.firmware == "1.1.0"
        rig.set_limits(angle_rad=1.5)
        rig.set_design(design_, integral_limit_V=limit_V if hasattr(design_, "Ki") else None)
        if observer is not None:
            rig.set_observer(observer)
        mode = rig.controller()
        res = rig.step_experiment(r, duration_s=seconds)
        stats = rig.stats()
        return res, float(rig.sim.fr.plant.state[0]) - r, mode, stats


def test_integral_action_removes_the_fig8_friction_error_in_fil(elf):
    """The firmware's integral action, in simavr, against the spool friction fitted to the
    report's Fig. 8 (tests/test_rig_modes.py does the same on the simulated rig): the plain
    loop sticks short of a 2 cm step, integral action takes the spool to within 1 mm."""
    from bblab import design, model
    from bblab.simulate import Plant
    from bblab.simulate.blocks import Friction
    from bblab.simulate.fit import FITTED

    fr = Friction(FITTED.coulomb_m_s2, FITTED.static_m_s2)
    plain = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])
    integral = design.place_integral(model.linear(), [-6 + 6j, -6 - 6j, -20, -60, -2])
    # independent: the spool sticks while |A[1,2] θ| <= static friction, and at rest the
    # motor holds u = K0 e - K2 θ = 0: the plain loop can stop anywhere with |e| <= band
    band = FITTED.static_m_s2 / model.linear().A[1, 2] * plain.K[2] / plain.K[0]

    def plant():
        return Plant(nonlinear=True, friction=fr, centripetal=False)

    _, e_plain, mode, _ = _fil_step(elf, plain, 0.02, 8.0, plant=plant())
    assert (mode.estimator, mode.integral) == ("FD", False)
    res, e_int, mode, stats = _fil_step(elf, integral, 0.02, 8.0, plant=plant())
    assert (mode.estimator, mode.integral) == ("FD", True)
    print(f"\nFig. 8 friction, 2 cm step in FIL: plain loop stops {1e3 * e_plain:+.2f} mm off, "
          f"with integral action {1e3 * e_int:+.2f} mm; overshoot {res.metrics.overshoot_pct:.1f} %")
    assert 1.0e-3 <= abs(e_plain) <= band, e_plain           # it keeps an error: >= 1 mm
    assert abs(e_int) < 1e-3, e_int
    assert not res.events and stats["ovr"] == 0 and stats["maxus"] <= 1000


def test_integral_action_and_the_observer_run_together_in_fil(elf):
    """Every mode on: the firmware's observer and integral action close the loop on the
    plant; the step settles and the step stays within 1 ms (STAT maxus)."""
    from bblab import design, model

    integral = design.place_integral(model.linear(), [-6 + 6j, -6 - 6j, -20, -60, -2])
    obs = design.discrete_observer(model.linear(), 100, np.exp(-np.arange(30, 34) / 100))
    res, e, mode, stats = _fil_step(elf, integral, 0.02, 4.0, observer=obs)
    assert (mode.estimator, mode.integral) == ("OBS", True)
    t = res.time
    late = t > 3.0
    print(f"\nintegral action + observer in FIL, 2 cm step: final error {1e3 * e:+.2f} mm, "
          f"overshoot {res.metrics.overshoot_pct:.1f} %, STAT maxus {stats['maxus']} us")
    assert abs(e) < 1e-3
    # the frames carry the observer's estimates: x^ follows the measurement, within the
    # PING's resolution, and dx^/dt settles to zero
    assert np.max(np.abs(res.states[late, 0] - res.measured["x_meas_m"][late])) < 1e-3
    assert np.max(np.abs(res.states[late, 1])) < 0.01
    assert not res.events and stats["ovr"] == 0 and stats["maxus"] <= 1000
