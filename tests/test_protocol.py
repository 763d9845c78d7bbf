"""Protocol v1.2 in Python against the shared test vectors, and a fuzz of both parsers.

The vectors (``firmware/test_vectors.json``) are the lead's, written from PROTOCOL.md; the
firmware core's host tests check the same file, so the two ends agree byte for byte.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bblab.rig import protocol as P
from bblab.rig.firmware import Core

VECTORS = json.loads((Path(__file__).resolve().parents[1] / "firmware" / "test_vectors.json")
                     .read_text())
FUZZ = {"frames": 0, "lines": 0, "bad_lines": 0}


def test_versions_match_vectors():
    assert VECTORS["protocol"] == P.PROTOCOL_VERSION
    assert VECTORS["protocol_minor"] == P.PROTOCOL_MINOR == 2
    assert VECTORS["firmware"] == P.FIRMWARE_VERSION
    doc = (Path(__file__).resolve().parents[1] / "firmware" / "PROTOCOL.md").read_text()
    assert doc.startswith("# bblab rig wire protocol, version 1.2\n")


@pytest.mark.parametrize("v", VECTORS["hello"], ids=lambda v: v["line"])
def test_hello_vectors(v):
    h = P.parse_hello(v["line"])
    assert (h.keyword, h.protocol, h.firmware, h.sim, h.minor) == (
        v["keyword"], v["proto"], v["fw"], v["sim"], v["minor"])
    assert h.simulated is v["simulated"]
    # a v1 host reads the same versions from every line, the sim= field or not
    assert P.parse_version(v["line"]) == (v["proto"], v["fw"])
    assert P.parse_reply(v["line"]).kind == v["keyword"]


def _hello(keyword, sim):
    return next(v["line"] for v in VECTORS["hello"]
                if v["keyword"] == keyword and v["sim"] == sim and v["fw"] == VECTORS["firmware"]
                and "explicitly" not in v["from"])


@pytest.mark.parametrize("sim", [None, "port", "fil"])
def test_version_lines_build_the_hello_vectors(sim):
    for kw in ("READY", "VER"):
        assert P.version_line(kw, sim=sim) == _hello(kw, sim)


def test_the_firmware_port_says_it_is_a_real_rig():
    # the port is the firmware, byte for byte: no sim= field, as the flashed sketch
    core = Core()
    assert core.reset() == (_hello("READY", None) + "\n").encode()
    assert core.receive(b"VER\n", now_us=0) == (_hello("VER", None) + "\n").encode()


def test_the_simulated_rig_says_so_and_changes_nothing_else():
    from bblab.rig.simrig import SimRig

    rig = SimRig()
    assert rig.power_on() == (_hello("READY", "port") + "\n").encode()
    rig.take()
    for group in VECTORS["commands"]:          # every other reply is the firmware's
        rig.power_on()
        rig.take()
        for line, reply in group["lines"]:
            rig.receive(line.encode() + b"\n")
            want = _hello("VER", "port") if line == "VER" else reply
            assert rig.take() == want.encode() + b"\n", line


def test_tag_simulated_touches_only_ready_and_ver_lines():
    frame = VECTORS["frames"][1]["bytes"].encode()
    data = b"VER proto=1 fw=1.1.0 minor=2\nOK\nVERX 1\n" + frame + b"ERR 1 unknown command\nREADY proto=1"
    out = P.tag_simulated(data, "fil")
    assert out == (b"VER proto=1 fw=1.1.0 minor=2 sim=fil\nOK\nVERX 1\n" + frame +
                   b"ERR 1 unknown command\nREADY proto=1")   # an unfinished line is left


@pytest.mark.parametrize("v", VECTORS["crc8"], ids=lambda v: v["ascii"])
def test_crc8_vectors(v):
    assert P.crc8(v["ascii"].encode()) == v["crc"]


def test_crc8_check_value_is_smbus():
    # CRC-8/SMBUS catalogue check value (reveng): 0xF4
    assert P.crc8(b"123456789") == 0xF4


@pytest.mark.parametrize("v", VECTORS["frames"], ids=lambda v: str(v["fields"]["seq"]))
def test_frame_vectors_encode_and_decode(v):
    f = P.Frame(**v["fields"])
    assert f.encode() == v["bytes"].encode("ascii")
    assert P.Frame.decode(v["bytes"].encode("ascii")) == f


def test_frame_size_and_budget():
    for v in VECTORS["frames"]:
        assert len(v["bytes"]) == P.FRAME_LEN == 54
    # 54 B x 100 Hz over 11520 B/s (115200 baud, 10 bits a byte): PROTOCOL.md's 46.9 %
    assert P.BANDWIDTH_FRACTION == pytest.approx(0.469, abs=5e-4)
    assert P.BANDWIDTH_FRACTION <= 0.5
    assert P.FRAME_LEN <= 64


@pytest.mark.parametrize("group", VECTORS["commands"], ids=lambda g: g["group"])
def test_command_vectors_on_firmware_port(group):
    fw = Core()
    for line, reply in group["lines"]:
        assert fw.receive(line.encode() + b"\n", now_us=0) == reply.encode() + b"\n", line


def test_command_vectors_with_crlf():
    fw = Core()
    for line, reply in VECTORS["commands"][0]["lines"]:
        assert fw.receive(line.encode() + b"\r\n", now_us=0) == reply.encode() + b"\n"


def test_ready_and_ver_carry_the_same_content():
    ready = Core().reset().decode()
    assert ready == "READY proto=1 fw=1.1.0 minor=2\n"
    assert P.parse_version(ready) == (1, "1.1.0")
    assert P.parse_version(P.version_line("VER")) == (1, "1.1.0")
    assert P.parse_hello(ready).minor == P.PROTOCOL_MINOR == 2


def _run_session(events):
    """Replay a session vector on the port: every reply and every step's output as given."""
    core, now, frames = Core(), 0, []
    for ev in events:
        if ev[0] == "T":
            now = ev[1]
        elif ev[0] == "L":
            assert core.receive(ev[1].encode() + b"\n", now) == ev[2].encode() + b"\n", ev
        else:
            _, t, adc, echo, want = ev
            out = core.step(t, adc, echo)
            got = None if out.frame is None else out.frame.decode()
            assert (out.duty, out.reverse, got) == (want["duty"], want["reverse"], want["frame"]), ev
            if out.frame is not None:
                core.frame_sent()
                frames.append(P.Frame.decode(out.frame))
    return frames


@pytest.mark.parametrize("group", VECTORS["sessions"], ids=lambda g: g["group"])
def test_session_vectors_on_firmware_port(group):
    _run_session(group["events"])


def _session(name):
    return next(g["events"] for g in VECTORS["sessions"] if g["group"] == name)


def test_session_vectors_pin_the_spec():
    # PROTOCOL.md "seq": TEL 2 from step 0 -> frames at steps 1 (seq 0); TEL 0 -> none; TEL 1
    # -> steps 5, 6 (seq 1, 2); TEL 3 -> step 9 (seq 3): +1 a frame, counted from TEL
    ev = _session("telemetry seq")
    steps = [e for e in ev if e[0] == "S"]
    sent = [(e[1] // P.PERIOD_US, P.Frame.decode(e[4]["frame"].encode()).seq) for e in steps
            if e[4]["frame"]]
    assert sent == [(1, 0), (5, 1), (6, 2), (9, 3)]
    # watchdog: the last message at 5 ms; the 250 ms bound is passed first at the 260 ms step
    ev = _session("watchdog")
    driven = [e[1] for e in ev if e[0] == "S" and e[4]["duty"] > 0]
    stop = next(e for e in ev if e[0] == "S" and e[4]["duty"] == 0)
    assert max(driven) == 250_000 and stop[1] == 260_000
    assert P.Flag.WDG in P.Flag(P.Frame.decode(stop[4]["frame"].encode()).flags)
    # integral action: u = Nbar r - K x + u_I, u_I += KI T (r - x) after each driven step, held
    # at LIM I = 30 mV (independent arithmetic, the wire's mV)
    ev = _session("integral action")
    x = 2903 * 0.344424e-3 / 2 - 0.5
    plain = 10 * 0.05 - 10 * x
    u = [P.Frame.decode(e[4]["frame"].encode()).u for e in ev if e[0] == "S"]
    want = [round(1e3 * (plain + min(0.03, k * 20 * 0.01 * (0.05 - x)))) for k in range(5)]
    assert u == want
    assert ev[-1] == ["L", "CTRL", "CTRL est=FD int=ON ui=30"]
    # the observer: float64 of the same equations, to the wire's resolution
    ev = _session("observer")
    Phi = np.eye(4)
    Phi[0, 1] = Phi[2, 3] = 0.01
    L = np.zeros((4, 2))
    L[0, 0], L[1, 0], L[2, 1], L[3, 1] = 0.5, 10, 0.5, 10
    frames = [P.Frame.decode(e[4]["frame"].encode()) for e in ev if e[0] == "S"]
    xhat = None
    for f in frames:
        y = np.array([P.echo_to_position(f.echo_us), P.adc_to_angle(f.adc)])
        if xhat is None:
            xhat = np.array([y[0], 0.0, y[1], 0.0])
        else:
            xb = Phi @ xhat
            xhat = xb + L @ (y - xb[[0, 2]])
        assert abs(f.x - 1e4 * xhat[0]) <= 1 and abs(f.xd - 1e4 * xhat[1]) <= 1, f
    assert frames[-1].xd > 0.7 * 1e4 * 3 * 0.344424e-3 / 2 / 0.01    # towards the slope


def test_frame_decode_errors_have_reasons():
    good = VECTORS["frames"][1]["bytes"].encode()
    with pytest.raises(P.FrameError) as e:
        P.Frame.decode(good[:-5])
    assert e.value.reason == "length"
    with pytest.raises(P.FrameError) as e:
        P.Frame.decode(good.lower())
    assert e.value.reason == "format"
    bad = bytearray(good)
    bad[5] = ord("9") if bad[5] != ord("9") else ord("8")
    with pytest.raises(P.FrameError) as e:
        P.Frame.decode(bytes(bad))
    assert e.value.reason == "crc"


def test_si_conversions_pinned():
    # 0.1 mm, 0.1 mrad, 0.1 mm/s, mrad/s, mV per count (PROTOCOL.md layout)
    si = P.Frame(**VECTORS["frames"][1]["fields"]).si()
    assert si["t_s"] == pytest.approx(0.01)
    assert si["xm"] == pytest.approx(-0.2)
    assert si["xd"] == pytest.approx(0.0153)
    assert si["thm"] == pytest.approx(-0.0017)
    assert si["thd"] == pytest.approx(-0.005)
    assert si["u"] == pytest.approx(0.75)
    assert P.flag_names(si["flags"]) == ["ARMED", "CL"]


def test_from_si_rounds_and_clamps():
    f = P.Frame.from_si(seq=0, t_us=0, adc=0, echo_us=0, xm=-0.00005, thm=0.00005, x=10.0,
                        xd=-10.0, th=0.0, thd=0.0005, u=-0.0005, flags=0)
    assert (f.xm, f.thm, f.x, f.xd, f.thd, f.u) == (-1, 1, 32767, -32768, 1, -1)


def test_sensor_conversions_against_the_report():
    # a level sensor reads 2.4 V (report §II); 2 V/g (SCA100T-D02)
    adc_level = round(2400 / 5000 * 1023)
    assert abs(P.adc_to_angle(adc_level)) < 0.003
    # 30 degrees: 2.4 V + 2 V * sin(30 deg) = 3.4 V
    assert P.adc_to_angle(round(3400 / 5000 * 1023)) == pytest.approx(math.radians(30), abs=0.004)
    # PING: 1130 ft/s; an echo of 2 x 0.5 m / c = 2903.4 us puts the spool at the centre
    c = 1130 * 0.3048
    assert P.position_to_echo(0.0) == pytest.approx(1.0 / c * 1e6)
    assert P.echo_to_position(P.position_to_echo(0.123)) == pytest.approx(0.123)
    assert not P.echo_valid(114) and P.echo_valid(115) and not P.echo_valid(6001)


def test_pwm_is_255_over_12_counts_per_volt():
    assert P.pwm_duty(12.0) == (255, False)
    assert P.pwm_duty(-6.0) == (128, True)     # 127.5 rounds away from zero
    assert P.pwm_duty(100.0) == (255, False)
    assert P.pwm_duty(0.0) == (0, False)


def test_line_builders_fit_and_round_trip():
    assert P.gains_line([13.9198, 3.2479, 0.6386, -0.0069]) == "K 13.9198 3.2479 0.6386 -0.0069"
    line = P.gains_line([-1234.56789, 0.000123456, 98765.4321, -3.3333333])
    assert len(line) <= P.MAX_LINE
    cmd = P.parse_command(line)
    assert cmd.args == pytest.approx([-1234.56789, 0.000123456, 98765.4321, -3.3333333], rel=1e-4)
    # the rig keeps 9 significant digits in a 32-bit float (parser.h)
    assert P.parse_number("0.5000000001") == 0.5
    assert P.parse_number("123456789012") == pytest.approx(123456789000.0, rel=1e-7)
    with pytest.raises(ValueError, match="REF = 0.6 is out of range"):
        P.ref_line(0.6)
    with pytest.raises(ValueError, match="K has 3 entries"):
        P.gains_line([1, 2, 3])
    with pytest.raises(ValueError, match="finite"):
        P.nbar_line(float("nan"))
    assert P.ref_line(1e-133) == "REF 0"
    assert P.gains_line([100, 1e-9, 1e-9, 1e-9]) == "K 100 0 0 0"   # below 1e-8: negligible
    assert P.lim_line("WDG", 250.0) == "LIM WDG 250"
    with pytest.raises(ValueError, match="LIM WDG = 250.5 is not allowed; allowed: an integer"):
        P.lim_line("WDG", 250.5)
    assert P.parse_command(P.cal_line("PING", 500)) == P.Command("CAL PING", (500,))


def test_number_grammar():
    for ok in ("12", "-0.0075", "+3", "007.50"):
        P.parse_number(ok)
    for bad in ("1.5e-3", "", "-", ".", "0.", ".5", "-.5", "1,5", "0x10", "1 ", "inf", "nan",
                "--1"):
        with pytest.raises(P.CommandError):
            P.parse_number(bad)


def test_reply_parsing():
    assert P.parse_reply(b"OK\n").kind == "OK"
    r = P.parse_reply("ERR 5 not idle")
    assert (r.kind, r.code, r.message, r.ok) == ("ERR", 5, "not idle", False)
    assert P.parse_stat("STAT ovr=1 maxus=2 rxerr=3 frames=4") == {
        "ovr": 1, "maxus": 2, "rxerr": 3, "frames": 4}
    with pytest.raises(ValueError, match="not a STAT line"):
        P.parse_stat("STAT ovr=1")


# --- fuzz ------------------------------------------------------------------------------------

SIGNED = st.integers(-40000, 40000)
FIELDS = st.fixed_dictionaries({
    "seq": st.integers(0, 0xFFFF), "t_us": st.integers(0, 0xFFFFFFFF),
    "adc": st.integers(0, 1023), "echo_us": st.integers(0, 0xFFFF),
    "xm": SIGNED, "thm": SIGNED, "x": SIGNED, "xd": SIGNED, "th": SIGNED, "thd": SIGNED,
    "u": SIGNED, "flags": st.integers(0, 255)})


@settings(max_examples=400, deadline=None)
@given(FIELDS)
def test_fuzz_frame_round_trip(fields):
    FUZZ["frames"] += 1
    f = P.Frame(**fields)
    g = P.Frame.decode(f.encode())
    for k, v in fields.items():
        want = max(-32768, min(32767, v)) if k in P.SCALES else v
        assert getattr(g, k) == want


@settings(max_examples=600, deadline=None)
@given(FIELDS, st.data())
def test_fuzz_corrupted_or_truncated_frames_are_rejected(fields, data):
    FUZZ["frames"] += 1
    raw = bytearray(P.Frame(**fields).encode())
    how = data.draw(st.sampled_from(["byte", "truncate", "insert", "bit"]))
    if how == "byte":
        i = data.draw(st.integers(0, len(raw) - 2))
        raw[i] = data.draw(st.integers(0, 255).filter(lambda b: b != raw[i]))
    elif how == "bit":
        i = data.draw(st.integers(0, len(raw) - 2))
        raw[i] ^= 1 << data.draw(st.integers(0, 7))
    elif how == "truncate":
        raw = raw[:data.draw(st.integers(0, len(raw) - 2))] + b"\n"
    else:
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i:i] = bytes([data.draw(st.integers(0, 255))])
    with pytest.raises(P.FrameError):
        P.Frame.decode(bytes(raw))


@settings(max_examples=600, deadline=None)
@given(st.binary(max_size=80))
def test_fuzz_random_bytes_never_crash_the_frame_decoder(raw):
    FUZZ["frames"] += 1
    try:
        P.Frame.decode(raw)
    except P.FrameError as e:
        assert e.reason in ("length", "format", "crc")


VALID = st.one_of(
    st.sampled_from(["VER", "HB", "STAT", "MODE IDLE", "TEL 0", "FILT 0.5", "LIM V 12",
                     "REF -0.05", "NBAR 13.9198", "K 13.9198 3.2479 0.6386 -0.0069",
                     "CAL TILT 2400", "LIM WDG 250", "VOLT 0", "CTRL", "EST OBS", "EST FD",
                     "INT ON", "INT OFF", "KI 12.5", "LIM I 2", "OBS PHI 3 3 0.3133496",
                     "OBS GAM 2 0.1229766", "OBS L 3 1 91.91216"]),
    st.floats(-0.5, 0.5).map(lambda r: P.ref_line(r)),
    st.lists(st.floats(-1e4, 1e4), min_size=4, max_size=4).map(P.gains_line),
    st.tuples(st.sampled_from(["PHI", "GAM", "L"]), st.integers(0, 3), st.integers(0, 1),
              st.floats(-1e5, 1e5)).map(lambda t: P.obs_line(t[0], t[1] if t[0] == "GAM"
                                                              else (t[1], t[2]), t[3])),
)
GARBAGE = st.one_of(
    st.binary(max_size=60).map(lambda b: b.replace(b"\n", b"")),
    st.text(alphabet="KREFMODLIMVTHWDGSAP 0123456789.-+e\r", max_size=45).map(str.encode),
    st.text(alphabet="OBSPHIGAMLKESTCRNFDT 0123456789.-", max_size=42).map(str.encode),
)


def _mutate(line, data):
    b = bytearray(line.encode())
    op = data.draw(st.sampled_from(["truncate", "replace", "insert", "double-space"]))
    i = data.draw(st.integers(0, max(0, len(b) - 1)))
    if op == "truncate":
        b = b[:i]
    elif op == "replace" and b:
        b[i] = data.draw(st.integers(0, 255).filter(lambda c: c != 0x0A))
    elif op == "insert":
        b[i:i] = bytes([data.draw(st.integers(0, 255).filter(lambda c: c != 0x0A))])
    else:
        b = b.replace(b" ", b"  ", 1)
    return bytes(b)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(VALID.map(str.encode), GARBAGE,
                          st.tuples(VALID, st.data()).map(lambda t: _mutate(*t))),
                min_size=1, max_size=12),
       st.integers(1, 7))
def test_fuzz_command_parser(lines, chunk):
    """Random, truncated and corrupted lines: one reply each, every ERR counted, rig runs on."""
    fw = Core()
    stream = b"".join(ln + b"\n" for ln in lines)
    replies = b""
    for i in range(0, len(stream), chunk):            # arbitrary read boundaries
        replies += fw.receive(stream[i:i + chunk], now_us=0)
    out = replies.split(b"\n")[:-1]
    assert len(out) == len(lines)                      # exactly one reply per line, in order
    n_err = 0
    for line, reply in zip(lines, out):
        r = P.parse_reply(reply)
        assert r.kind in ("OK", "ERR", "VER", "STAT", "CTRL")
        stripped = line[:-1] if line.endswith(b"\r") else line
        try:
            P.parse_command(stripped)
            grammar_ok = True
        except P.CommandError as e:
            grammar_ok = False
            assert r.kind == "ERR" and r.code == e.code
        if grammar_ok and line.split(b" ")[0] not in (b"START", b"MODE", b"EST", b"INT", b"OBS"):
            assert r.kind != "ERR", line
        if len(stripped) > P.MAX_LINE:
            assert reply == b"ERR 4 line too long"
        n_err += r.kind == "ERR"
    FUZZ["lines"] += len(lines)
    FUZZ["bad_lines"] += n_err
    assert fw.stats.rxerr == n_err                           # every ERR is counted
    # the rig keeps running: a valid command is still answered and the loop still steps
    assert fw.receive(b"VER\n", now_us=0) == b"VER proto=1 fw=1.1.0 minor=2\n"
    fw.receive(b"STOP\nTEL 1\nEST FD\n", now_us=0)
    frame = P.Frame.decode(fw.step(10_000, 491, 2903).frame)
    assert (frame.seq, frame.echo_us, frame.xm) == (0, 2903, -1)


def test_fuzz_counts_reported(capsys):
    # runs last in this module (pytest keeps file order): the counts of the fuzz above
    with capsys.disabled():
        print(f"\nfuzz: {FUZZ['frames']} frames, {FUZZ['lines']} command lines "
              f"({FUZZ['bad_lines']} answered ERR)")
    assert FUZZ["lines"] == 0 or FUZZ["bad_lines"] > 0
