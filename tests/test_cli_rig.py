"""`bblab rig ports | serve | step | diagnose`."""
import json
import os
import socket
import subprocess
import sys
import types

import pytest
import serial
from served import SERVED_S

from bblab.cli import main
from bblab.rig import Rig


@pytest.fixture(autouse=True)
def _env(monkeypatch, tmp_path):
    monkeypatch.delenv("BBLAB_PORT", raising=False)
    monkeypatch.setenv("BBLAB_LOG_DIR", str(tmp_path / "logs"))


def test_ports_marks_known_usb_ids(monkeypatch, capsys):
    fake = [types.SimpleNamespace(device="/dev/ttyACM0", vid=0x2341, pid=0x0043, description="x"),
            types.SimpleNamespace(device="/dev/ttyUSB7", vid=0x10C4, pid=0xEA60, description="CP210x")]
    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda: fake)
    assert main(["rig", "ports"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("* /dev/ttyACM0") and "2341:0043 (Arduino Uno R3)" in out[0]
    assert out[1].startswith("  /dev/ttyUSB7") and "CP210x" in out[1]




def _serve(*extra):
    proc = subprocess.Popen([sys.executable, "-m", "bblab", "rig", "serve", "--speedup", "10",
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    url = proc.stdout.readline().strip()
    return proc, url


@pytest.mark.parametrize("pty", [False, True], ids=["socket", "pty"])
def test_serve_prints_a_url_that_speaks_the_protocol(pty):
    if pty and os.name != "posix":
        pytest.skip("pty is POSIX only")
    proc, url = _serve("--seed", "3", *(["--pty"] if pty else []))
    try:
        assert url.startswith("/dev/") if pty else url.startswith("socket://127.0.0.1:")
        with Rig.connect(url, reply_timeout=SERVED_S) as rig:
            assert rig.firmware == "1.1.0"
            rig.set_design([13.9274, 3.2497, 0.6386, -0.0069])
            rig.set_limits(angle_rad=1.5, watchdog_ms=10000)   # 1 s wall at 10x: CI pauses
            res = rig.step_experiment(0.05, duration_s=1.0, stall_s=10.0)
        assert res.metrics.final_value == pytest.approx(0.05, abs=2e-3)
    finally:
        proc.terminate()
        proc.wait(timeout=60)


def test_serve_with_faults_counts_them():
    proc, url = _serve("--seed", "1", "--fault", "drop=0.1,corrupt=0.1")
    try:
        with Rig.connect(url, reply_timeout=SERVED_S) as rig:
            rig.record(1.0, stall_s=10.0)
            assert rig.dropped > 0 and rig.corrupt > 0
    finally:
        proc.terminate()
        proc.wait(timeout=60)


def test_serve_with_a_disturbance_trips_at_its_run_time():
    """``--disturb``: a PING dropout 0.3 s into the step trips the ball-lost stop then (the run
    clock starts at the step's first frame; the rig uses the echo one period late)."""
    proc, url = _serve("--disturb", "dropout:t=0.3,dur=0.05")
    try:
        with Rig.connect(url) as rig:
            rig.set_design([13.9274, 3.2497, 0.6386, -0.0069])
            rig.set_limits(angle_rad=1.5, watchdog_ms=10000)
            res = rig.step_experiment(0.05, duration_s=0.6, stall_s=10.0)
        faults = [(t, d) for t, name, d in res.events if name == "fault"]
        assert faults and faults[0][1] == "BALL" and 0.30 <= faults[0][0] <= 0.32, res.events
    finally:
        proc.terminate()
        err = proc.communicate(timeout=10)[1]
    assert "disturbances (run clock: t = 0 at the first ARMED frame after START): " \
           "dropout:t=0.3,dur=0.05" in err


def test_step_json(capsys):
    assert main(["rig", "step", "--duration", "1.5", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["port"] == "sim" and d["samples"] == 151
    # the default design is the report's: poles -6±6j, -20, -60 (K ≈ [13.92 3.25 0.6386 -0.0069])
    assert d["K"][2] == pytest.approx(0.6386, abs=1e-4) and d["K"][3] == pytest.approx(-0.0069, abs=1e-4)
    assert d["metrics"]["final_value"] == pytest.approx(0.05, abs=2e-3)
    assert d["counts"] == {"frames": 151, "dropped": 0, "corrupt": 0, "bad_lines": 0}


def test_step_text_and_csv(tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert main(["rig", "step", "--duration", "1", "--gains", "13.9198", "3.2479", "0.6386",
                 "-0.0069", "--csv", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("step to +0.050 m on sim: 101 samples") and "overshoot" in text
    assert out.read_text().count("\n") > 100


def test_diagnose(capsys):
    assert main(["rig", "diagnose"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("rig on sim: OK")
    assert "loop_rate_hz: 100.0" in out and "overruns: 0" in out and "firmware: 1.1.0" in out


def test_diagnose_problem_exits_1(monkeypatch, capsys):
    monkeypatch.setattr(serial.tools.list_ports, "comports", list)
    assert main(["rig", "diagnose", "--port", "socket://127.0.0.1:1"]) == 1
    assert "PROBLEM" in capsys.readouterr().out


@pytest.mark.parametrize("port", ["99999", "65536", "-1"])
def test_serve_tcp_port_out_of_range_exits_2(port, capsys):
    assert main(["rig", "serve", "--tcp-port", port]) == 2
    err = capsys.readouterr().err
    assert err == (f"bblab rig: error: --tcp-port = {port} is out of range; allowed: "
                   "1 … 65535, or 0 for any free port\n")


def test_serve_tcp_port_in_use_exits_2(capsys):
    with socket.create_server(("127.0.0.1", 0)) as busy:
        port = busy.getsockname()[1]
        assert main(["rig", "serve", "--tcp-port", str(port)]) == 2
    err = capsys.readouterr().err
    assert err == (f"bblab rig: error: --tcp-port = {port} is in use (another program listens "
                   "on it); allowed: a free port, 1 … 65535, or 0 for any free port\n")


def test_serve_bad_tcp_port_from_the_shell_is_one_line_without_traceback():
    with socket.create_server(("127.0.0.1", 0)) as busy:
        for port in ("99999", str(busy.getsockname()[1])):
            r = subprocess.run([sys.executable, "-m", "bblab", "rig", "serve", "--tcp-port", port],
                               capture_output=True, text=True, timeout=60)
            assert r.returncode == 2 and r.stdout == ""
            assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
            assert r.stderr.startswith(f"bblab rig: error: --tcp-port = {port} is ")


@pytest.mark.parametrize("argv, field", [
    (["rig", "serve", "--fault", "drop=2"], "faults.drop = 2.0 is out of range"),
    (["rig", "serve", "--fault", "boom=1"], "fault 'boom=1' is not allowed"),
    (["rig", "serve", "--speedup", "0"], "--speedup = 0.0 is out of range"),
    (["rig", "serve", "--disturb", "kick:t=1,dv=5"],
     "disturbance kick.dv = 5.0 is out of range; allowed: -1 … 1 (m/s)"),
    (["rig", "serve", "--disturb", "kick:dv=0.1"], "disturbance kick needs t"),
    (["rig", "step", "--poles", "a", "b", "c", "d"], "--poles"),
    (["rig", "step", "--reference", "0.7"], "REF = 0.7 is out of range"),
])
def test_bad_input_exits_2(argv, field, capsys):
    assert main(argv) == 2
    assert field in capsys.readouterr().err
