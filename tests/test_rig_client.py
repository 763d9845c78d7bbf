"""The rig client end to end against the simulated rig (in-process, socket://, pty).

Pinned numbers come from the report (Nbar = K[0] removes the steady-state error, peak
motor voltage "around 1 V" for the 0.05 m step), from PROTOCOL.md (100 Hz, frame
layout) and from the simulated rig's own bookkeeping of the faults it injected.
"""
import contextlib
import json
import os
import time
import types

import numpy as np
import pytest
import serial
from served import SERVED_S

from bblab import design, model
from bblab.rig import (
    ProtocolError,
    Rig,
    RigDisconnected,
    RigNotFound,
    RigTimeout,
    VersionMismatch,
    ports,
)
from bblab.rig import protocol as P
from bblab.rig.log import load_log
from bblab.rig.simlink import SimSerial, SimServer
from bblab.rig.simrig import SimRig
from bblab.simulate.result import SimResult

DESIGN = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])


@pytest.fixture(autouse=True)
def _no_env_port(monkeypatch, tmp_path):
    monkeypatch.delenv("BBLAB_PORT", raising=False)
    monkeypatch.setenv("BBLAB_LOG_DIR", str(tmp_path / "logs"))


REAL_TIME = {"watchdog_ms": 10000, "stall_s": 10.0}
"""For the real-time links (socket, pty at 10x): the longest watchdog (1 s of wall time) and
stall time ride out a loaded machine's pauses; lockstep links need neither."""


def _step(rig, duration_s=1.5, *, watchdog_ms=None, **kw):
    rig.set_design(DESIGN)
    rig.set_limits(angle_rad=1.5, watchdog_ms=watchdog_ms)
    return rig.step_experiment(0.05, duration_s=duration_s, **kw)


def _check_step(res, duration_s):
    assert isinstance(res, SimResult)
    assert res.time[0] == 0.0 and res.time[-1] == pytest.approx(duration_s, abs=0.011)
    assert np.allclose(np.diff(res.time), 0.01)               # 100 Hz board time
    m = res.metrics
    # Nbar = K[0]: no steady-state error (report §III); 2 mm = PING noise and 2 % band
    assert m.final_value == pytest.approx(0.05, abs=2e-3)
    assert 0.3 < m.peak_control_V < 1.2                       # "around 1 V", well under 12 V
    assert np.all(res.reference == 0.05)
    assert not res.events


def test_sim_in_process_step(tmp_path):
    with Rig.connect("sim") as rig:
        assert (rig.protocol, rig.firmware) == (1, "1.1.0")
        res = _step(rig)
        assert rig.counts() == {"frames": 151, "dropped": 0, "corrupt": 0, "bad_lines": 0}
        stat = rig.stats()
        assert stat["frames"] == 151 and stat["ovr"] == 0 and stat["rxerr"] == 0
    _check_step(res, 1.5)
    assert res.meta["source"] == "sim rig" and res.meta["K"] == pytest.approx(DESIGN.K, rel=1e-5)
    assert rig.sim.core.armed is False and rig.sim.core.s.mode == "IDLE"   # STOP on close


def test_sim_over_socket_end_to_end():
    with SimServer(SimRig(seed=4), speedup=10) as srv:
        assert srv.url.startswith("socket://127.0.0.1:")
        with Rig.connect(srv.url, reply_timeout=SERVED_S) as rig:
            res = _step(rig, **REAL_TIME)
            assert rig.dropped == 0 and rig.corrupt == 0
        assert srv.connections == 1
    _check_step(res, 1.5)
    # the server says the rig is simulated (PROTOCOL.md v1.1 sim=port): labelled so
    assert res.meta["source"] == "sim rig" and res.meta["port"] == srv.url
    assert res.meta["simulated"] is True and rig.simulation == "port"


@pytest.mark.skipif(os.name != "posix", reason="pty is POSIX only")
def test_sim_over_pty_resets_on_each_open():
    with SimServer(SimRig(seed=5), speedup=10, pty=True) as srv:
        assert srv.url.startswith("/dev/")
        for _ in range(2):
            with Rig.connect(srv.url, reply_timeout=SERVED_S) as rig:
                _check_step(_step(rig, 1.0, **REAL_TIME), 1.0)
        assert srv.connections == 2


def test_deterministic_seeded_run():
    def run(seed):
        with Rig.connect("sim", seed=seed) as rig:
            return _step(rig, 1.0)
    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a.states, b.states) and np.array_equal(a.control, b.control)
    assert np.array_equal(a.measured["adc"], b.measured["adc"])
    assert not np.array_equal(a.measured["echo_us"], c.measured["echo_us"])


def test_log_on_disk_matches_the_result(tmp_path):
    with Rig.connect("sim", seed=3) as rig:
        res = _step(rig, 1.0)
        path = rig.last_log.path
    assert path.parent == tmp_path / "logs" and path.name.startswith("simulated-session-")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["firmware"] == "1.1.0" and meta["seed"] == 3
    assert meta["K"] == pytest.approx(DESIGN.K, rel=1e-5) and meta["Nbar"] == pytest.approx(
        DESIGN.Nbar, rel=1e-5)
    assert meta["start_time"] < meta["end_time"] and meta["status"] == "ok"
    back = load_log(path)
    assert np.array_equal(back.time, res.time) and np.array_equal(back.states, res.states)
    assert np.array_equal(back.control, res.control)
    # every frame received is in the log, in order
    seq = load_log(path, phases=None).measured["seq"]
    assert np.array_equal(seq, np.arange(seq.size))


LINK_LOST = ("the link to the rig on {port} broke (cable pulled, board reset or port closed). "
             "The rig's watchdog stops the motor within its LIM WDG ({wdg} ms).")


@pytest.mark.parametrize("fault", ["disconnect=0.5", "disconnect_after=50"])
def test_disconnect_mid_experiment_is_clear_and_the_log_is_complete(fault):
    # lockstep: board time 0.5 s after power-on is the 50th frame (0 … 0.49 s), as is the
    # 50th frame sent
    with Rig.connect("sim", faults=fault) as rig:
        rig.set_design(DESIGN)
        rig.set_limits(angle_rad=1.5)
        with pytest.raises(RigDisconnected) as e:
            rig.step_experiment(0.05, duration_s=3.0)
        path = rig.last_log.path if rig.last_log else rig._log.path
        received = rig.frames
    assert str(e.value) == (LINK_LOST.format(port="sim", wdg=250) + " Recorded 50 frames up to "
                            f"run time 0.49 s; the log holds every frame received: {path}")
    assert received == 50
    back = load_log(path, phases=None)
    assert back.time.size == received
    assert np.array_equal(back.measured["seq"], np.arange(50))
    assert json.loads(path.with_suffix(".json").read_text())["status"].startswith("error")


def test_disconnect_over_socket_keeps_every_frame_received():
    # the link drops after the 40th frame: a frame count, not wall time, so the connect and
    # the set-up finish first however loaded the machine is, and the host gets all 40
    with (SimServer(SimRig(faults="disconnect_after=40"), speedup=10) as srv,
          Rig.connect(srv.url, reply_timeout=SERVED_S) as rig):
        rig.set_design(DESIGN)
        rig.set_limits(angle_rad=1.5, watchdog_ms=10000)
        with pytest.raises(RigDisconnected) as e:
            rig.step_experiment(0.05, duration_s=3.0, stall_s=10.0)
        received, path = rig.frames, rig._log.path
    # whatever Linux said (EOF: "socket disconnected", or "Connection reset by peer")
    assert str(e.value).startswith(LINK_LOST.format(port=srv.url, wdg=10000) +
                                   " Recorded 40 frames up to run time 0.39 s;")
    assert received == 40
    back = load_log(path, phases=None)
    assert back.time.size == received
    assert np.array_equal(back.measured["seq"], np.arange(received))
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["status"].startswith("error") and meta["rows"] == 40


class _BreakingPort(SimSerial):
    """The in-process sim, whose read or write then raises what an OS reports for a dropped link."""

    read_error = write_error = None

    def read(self, size=1):
        if self.read_error is not None:
            raise self.read_error
        return super().read(size)

    def write(self, data):
        if self.write_error is not None:
            raise self.write_error
        return super().write(data)


OS_REPORTS = {
    "eof-socket": serial.SerialException("socket disconnected"),
    "eof-tty": serial.SerialException("device reports readiness to read but returned no data "
                                      "(device disconnected or multiple access on port?)"),
    "econnreset": ConnectionResetError(104, "Connection reset by peer"),
    "econnreset-pyserial": serial.SerialException("read failed: [Errno 104] Connection reset "
                                                  "by peer"),
    "epipe": BrokenPipeError(32, "Broken pipe"),
    "eio": OSError(5, "Input/output error"),
    "eof": EOFError(),
    "closed": serial.PortNotOpenError(),
}


@pytest.mark.parametrize("where", ["read", "write"])
@pytest.mark.parametrize("report", OS_REPORTS.values(), ids=OS_REPORTS.keys())
def test_every_os_report_of_a_dropped_link_is_one_rig_disconnected(report, where):
    port = _BreakingPort(SimRig(), timeout=0.02)
    rig = Rig(port, "COM7")
    try:
        rig.set_limits(watchdog_ms=400)
        setattr(port, f"{where}_error", report)
        with pytest.raises(RigDisconnected) as e:
            for _ in range(200):          # the reader meets a read error within a read or two
                rig.command("HB")
                time.sleep(0.005)
        assert str(e.value) == LINK_LOST.format(port="COM7", wdg=400)
        assert e.value.reason == (str(report) or type(report).__name__)
        with pytest.raises(RigDisconnected):      # the rig stays disconnected
            rig.command("VER")
    finally:
        rig.close()


def test_dropped_and_corrupt_frames_are_counted():
    with Rig.connect("sim", seed=11, faults="drop=0.05,corrupt=0.05") as rig:
        res = _step(rig, 2.0)
        injected = (rig.sim.dropped, rig.sim.corrupted)
        counts = rig.counts()
    assert injected[0] > 3 and injected[1] > 3
    assert (counts["dropped"], counts["corrupt"]) == injected
    kinds = [e[1] for e in res.events]
    assert kinds.count("corrupt") == injected[1]
    assert res.time.size + injected[0] + injected[1] in (201, 202)   # the last may be lost
    assert res.meta["counts"]["dropped"] == injected[0]


def test_autodetect_with_faked_list_ports(monkeypatch):
    with SimServer(SimRig(), speedup=10) as srv:
        opened = []
        real_open = ports.open_port

        def spy(port, **kw):
            opened.append(port)
            return real_open(port, **kw)

        fake = [types.SimpleNamespace(device="socket://127.0.0.1:9", vid=0x1234, pid=0x5678,
                                      description="a GPS"),
                types.SimpleNamespace(device=srv.url, vid=0x2341, pid=0x0043,
                                      description="Arduino Uno")]
        monkeypatch.setattr(serial.tools.list_ports, "comports", lambda: fake)
        monkeypatch.setattr(ports, "open_port", spy)
        assert [p.device for p in ports.find_ports()] == [srv.url]
        with Rig.connect() as rig:
            assert rig.port == srv.url
        assert opened == [srv.url]            # the unknown-id port is never opened


def test_autodetect_finds_nothing(monkeypatch):
    fake = [types.SimpleNamespace(device="/dev/ttyS0", vid=None, pid=None, description="n/a")]
    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda: fake)
    with pytest.raises(RigNotFound, match=r"no rig found.*/dev/ttyS0.*2341:0043.*Rig.connect\('sim'\)"):
        Rig.connect()


def test_env_var_names_the_port(monkeypatch):
    monkeypatch.setenv("BBLAB_PORT", "sim")
    with Rig.connect() as rig:
        assert rig.port == "sim" and rig.sim is not None


def test_known_usb_ids_are_data():
    ids = {(u.vid, u.pid) for u in ports.KNOWN_USB_IDS}
    assert ids == {(0x2341, 0x0043), (0x2341, 0x0001), (0x2A03, 0x0043), (0x1A86, 0x7523),
                   (0x0403, 0x6001)}


def test_version_mismatch_says_how_to_reflash():
    ser = serial.serial_for_url("loop://", timeout=0.02)
    ser.write(b"garbage from the bootloader\nREADY proto=2 fw=2.0.0\n")
    with pytest.raises(VersionMismatch, match=r"protocol 2.*speaks protocol 1.*[Rr]e-flash.*"
                                              r"firmware/README.md"):
        Rig(ser, "loop://")
    assert not ser.is_open


def test_no_ready_and_no_ver_times_out():
    ser = serial.serial_for_url("loop://", timeout=0.02)     # echoes "VER" back: not a reply
    with pytest.raises(RigTimeout, match="no READY.*no answer to VER"):
        Rig(ser, "loop://", ready_timeout=0.1)


def test_rig_that_did_not_reset_answers_ver():
    port = SimSerial(SimRig(), timeout=0.02)
    assert port.readline().startswith(b"READY")              # READY already gone
    with Rig(port, "sim", ready_timeout=0.1) as rig:
        assert rig.firmware == "1.1.0"


def test_bad_commands_raise_protocol_error_and_the_rig_keeps_running():
    with Rig.connect("sim") as rig:
        with pytest.raises(ProtocolError, match=r"refused 'REF 0.7': ERR 3 out of range") as e:
            rig.command("REF 0.7")
        assert e.value.code == 3
        with pytest.raises(ProtocolError, match="ERR 1"):
            rig.command("FLY")
        assert rig.version() == (1, "1.1.0")
        assert rig.stats()["rxerr"] == 2
        _check_step(_step(rig, 1.0), 1.0)


def test_input_errors_name_the_field():
    with Rig.connect("sim") as rig:
        with pytest.raises(ValueError, match="K has 5 entries"):
            rig.set_design([1, 2, 3, 4, 5])
        with pytest.raises(ValueError, match="REF = 0.6 is out of range"):
            rig.step_experiment(0.6)
        with pytest.raises(ValueError, match="duration_s = -1 is out of range"):
            rig.step_experiment(0.05, duration_s=-1)


def test_keyboard_interrupt_stops_the_motor(monkeypatch):
    from bblab.rig import liveplot

    def interrupt(self, *a, **k):
        raise KeyboardInterrupt       # Ctrl-C while the step runs (the plot runs on the main thread)

    monkeypatch.setattr(liveplot.LivePlot, "update", interrupt)
    with Rig.connect("sim") as rig:
        rig.set_design(DESIGN)
        rig.set_limits(angle_rad=1.5)
        with pytest.raises(KeyboardInterrupt):
            rig.step_experiment(0.05, duration_s=60.0, live=True)
        core = rig.sim.core
        assert not core.armed and core.s.mode == "IDLE"      # STOP went out at once
        assert 0 < rig.frames < 6001                         # mid-run
        assert rig.version() == (1, "1.1.0")                 # and the link still works


def test_settle_then_step_and_live_plot_headless():
    with Rig.connect("sim", seed=2) as rig:
        rig.set_design(DESIGN)
        rig.set_limits(angle_rad=1.5)
        res = rig.step_experiment(0.02, duration_s=1.5, start=0.0, settle_s=0.5, live=True)
    assert res.reference[0] == 0.02 and res.x[0] == pytest.approx(0.0, abs=1.5e-3)
    assert res.metrics.final_value == pytest.approx(0.02, abs=2e-3)
    assert not res.events


def test_record_idle_telemetry_runs_at_100_hz():
    with Rig.connect("sim") as rig:
        frames = rig.record(0.5)
    t = np.array([f.t_us for f in frames])
    assert len(frames) == 51 and np.all(np.diff(t) == P.PERIOD_US)
    assert all(not f.flags & P.Flag.ARMED for f in frames)
    assert all(P.echo_valid(f.echo_us) for f in frames)


def test_simulated_logs_are_labelled_simulated(tmp_path):
    """data/ holds only honestly labelled logs: a simulated run says so in its name and metadata."""
    from bblab.rig.log import RunLog

    sim = RunLog(tmp_path, meta={"source": "sim rig", "simulated": True})
    real = RunLog(tmp_path, meta={"source": "sim rig"})    # the name is not guessed from it
    sim.close(status="ok")
    real.close(status="ok")
    assert sim.path.name.startswith("simulated-session-")
    assert json.loads(sim.meta_path.read_text())["simulated"] is True
    assert real.path.name.startswith("session-")
    assert json.loads(real.meta_path.read_text())["simulated"] is False


class _PassesForReal(SimRig):
    """A simulated rig that does not say so: what the client sees of a real Uno's lines."""

    sim_kind = None


def _served(kind):
    if kind == "sim":
        return None
    if kind == "pty" and os.name != "posix":
        pytest.skip("pty is POSIX only")
    rig = _PassesForReal(seed=1) if kind == "real" else SimRig(seed=1)
    return SimServer(rig, speedup=10, pty=kind == "pty")


@pytest.mark.parametrize("kind, simulated", [("sim", True), ("socket", True), ("pty", True),
                                             ("real", False)])
def test_the_rig_says_whether_it_is_simulated_over_every_transport(kind, simulated, tmp_path):
    srv = _served(kind)
    with srv or contextlib.nullcontext():
        with Rig.connect(srv.url if srv else "sim", log_dir=tmp_path,
                         reply_timeout=SERVED_S) as rig:
            assert rig.simulated is simulated
            assert rig.simulation == ("port" if simulated else None)
            rig.record(0.1, stall_s=10.0)
            path = rig.last_log.path if rig.last_log else rig._log.path
    assert path.name.startswith("simulated-session-" if simulated else "session-")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["simulated"] is simulated
    assert meta["source"] == ("sim rig" if simulated else "rig")


# --- lockstep: timeouts count board time ------------------------------------------------------

class _Board:
    """A minimal board of bblab.rig.simlink: ``READY`` at power-on; each host line is answered
    ``OK`` after ``reply_s`` of board time (never, with None); each period takes ``wall_s``."""

    def __init__(self, reply_s=None, wall_s=0.0):
        self.reply_s, self.wall_s = reply_s, wall_s
        self.outbox, self.powered, self.disconnected, self.now_us = bytearray(), False, False, 0
        self.asked = []

    def power_on(self):
        self.powered, self.now_us, self.asked = True, 0, []
        self.outbox[:] = P.version_line("READY", sim="test").encode() + b"\n"

    def power_off(self):
        self.powered = False

    @property
    def owes_output(self):
        return self.reply_s is not None and bool(self.asked)

    def receive(self, data):
        self.asked += [self.now_us] * data.count(b"\n")

    def take(self, n=None):
        n = len(self.outbox) if n is None else min(n, len(self.outbox))
        out = bytes(self.outbox[:n])
        del self.outbox[:n]
        return out

    def advance(self):
        time.sleep(self.wall_s)
        self.now_us += P.PERIOD_US
        while self.asked and self.now_us - self.asked[0] >= self.reply_s * 1e6:
            self.asked.pop(0)
            self.outbox += b"OK\n"


def test_lockstep_reply_timeouts_count_board_time_not_wall_time():
    # a reply 0.5 s of board time late, on a board 2x slower than real time (1 s of wall time
    # per reply): a 0.8 s timeout in board time waits for it, one in wall time would not
    board = _Board(reply_s=0.5, wall_s=0.02)
    t0 = time.monotonic()
    with Rig(SimSerial(board, timeout=0.02), "slow", reply_timeout=0.8, log_dir=False) as rig:
        assert rig.lockstep and rig.simulation == "test"
        assert rig.command("HB").kind == "OK"
        # STOP, TEL 0, and for a v1.2 rig EST FD, INT OFF (a known state), then HB: 0.5 s each
        assert rig._clock() == pytest.approx(2.5, abs=0.02)
        with pytest.raises(RigTimeout, match=r"to 'HB' within 0.3 s of board time"):
            rig.command("HB", timeout=0.3)
        board.asked.clear()
        board.reply_s = None                                     # close() gets no replies
    assert time.monotonic() - t0 > 1.5 * 2                     # it really was slow


def test_lockstep_board_that_owes_nothing_times_out_at_once_instead_of_hanging():
    # board time never advances on a board that owes nothing: waiting for it is pointless
    import threading

    out = []

    def connect():
        try:
            Rig(SimSerial(_Board(reply_s=None), timeout=0.02), "mute", log_dir=False)
        except RigTimeout as e:
            out.append(str(e))

    th = threading.Thread(target=connect, daemon=True)
    th.start()
    th.join(60)
    assert not th.is_alive(), "the client hung on a quiet lockstep board"
    assert out == ["no reply from mute to 'STOP' within 2 s of board time"]
