"""Firmware core on the host: C++ unit tests, shared test vectors, fuzzing and safety stops.

The core (``firmware/bblab_rig/*.h``) is compiled with g++ and AddressSanitizer/UBSan into a
temporary folder. ``tests/firmware/test_core.cpp`` holds the C++ unit tests;
``tests/firmware/core_repl.cpp`` is a small stdin/stdout driver of the core through which these
tests send protocol lines, run control steps and encode frames (its header lists the
directives). Expected values come from ``firmware/PROTOCOL.md``, its test vectors and
independent computations here, never from the code under test.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parent.parent
CORE_DIR = ROOT / "firmware" / "bblab_rig"
TEST_SRC = ROOT / "tests" / "firmware"
VECTORS = json.loads((ROOT / "firmware" / "test_vectors.json").read_text(encoding="utf-8"))

CXX = shutil.which("g++")
CXXFLAGS = [
    "-std=c++17",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-Wdouble-promotion",
    "-Wconversion",
    "-fsanitize=address,undefined",
    "-fno-sanitize-recover=all",
    "-g",
    "-O1",
]

pytestmark = pytest.mark.skipif(CXX is None, reason="g++ not found: cannot build the host core")

FUZZ_EXAMPLES = 300
FUZZ_COUNTS = {"examples": 0, "lines": 0, "err": 0, "bytes": 0}


# --------------------------------------------------------------------------------------------
# Build and drive


@pytest.fixture(scope="module")
def binaries(tmp_path_factory):
    out = tmp_path_factory.mktemp("fwcore")
    jobs = {}
    for name in ("test_core", "core_repl"):
        cmd = [
            CXX,
            *CXXFLAGS,
            "-I",
            str(CORE_DIR),
            str(TEST_SRC / f"{name}.cpp"),
            "-o",
            str(out / name),
        ]
        jobs[name] = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
    for name, job in jobs.items():
        log, _ = job.communicate(timeout=120)
        assert job.returncode == 0, f"compiling {name} failed:\n{log}"
    return {name: out / name for name in jobs}


class Repl:
    """A running ``core_repl``: send directives, read the tagged output lines."""

    def __init__(self, exe):
        self.proc = subprocess.Popen(
            [str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE
        )
        self.sync = 0

    def run(self, *directives: str | bytes) -> list[bytes]:
        """Send directives, return every output line (bytes, without the final newline)."""
        self.sync += 1
        marker = f"# sync{self.sync}".encode()
        payload = b"".join((d.encode() if isinstance(d, str) else d) + b"\n" for d in directives)
        self.proc.stdin.write(payload + marker + b"\n")
        self.proc.stdin.flush()
        lines = []
        while True:
            line = self.proc.stdout.readline()
            if not line:
                err = self.proc.stderr.read().decode(errors="replace")
                raise AssertionError(f"core_repl died (exit {self.proc.wait()}):\n{err}")
            line = line.rstrip(b"\n")
            if line == marker:
                return lines
            lines.append(line)

    def replies(self, data: bytes) -> list[str]:
        """Feed raw bytes; return the reply lines."""
        out = self.run("X " + data.hex())
        assert all(line.startswith(b"R ") for line in out), out
        return [line[2:].decode("ascii") for line in out]

    def reply(self, line: str) -> str:
        (r,) = self.replies(line.encode() + b"\n")
        return r

    def step(self, t_us: int, adc: int, echo_us: int) -> dict:
        """One control step; returns its fields (and 'frame' bytes when one was due)."""
        out = self.run(f"S {t_us} {adc} {echo_us}")
        fields = dict(kv.split("=") for kv in out[0][2:].decode().split())
        res = {
            k: (float(v) if k in ("u", "x", "xd", "th", "thd", "ui") else int(v))
            for k, v in fields.items()
        }
        if len(out) > 1:
            assert out[1].startswith(b"F ")
            res["frame"] = out[1][2:] + b"\n"
        return res

    def close(self):
        self.proc.stdin.close()
        rc = self.proc.wait(timeout=30)
        err = self.proc.stderr.read().decode(errors="replace")
        self.proc.stdout.close()
        self.proc.stderr.close()
        assert rc == 0 and "runtime error" not in err and "Sanitizer" not in err, err


@pytest.fixture(scope="module")
def repl(binaries):
    r = Repl(binaries["core_repl"])
    yield r
    r.close()  # fails the last test if the sanitizers reported anything at exit


@pytest.fixture
def core(repl):
    repl.run("Z")
    return repl


# --------------------------------------------------------------------------------------------
# Independent reference computations (PROTOCOL.md "Conversions", "Telemetry")


def crc8(data: bytes) -> int:
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def decode_frame(frame: bytes) -> dict:
    assert len(frame) == 54 and frame[:1] == b"T" and frame[-4:-3] == b"*" and frame[-1:] == b"\n"
    assert int(frame[-3:-1], 16) == crc8(frame[:-4]), "CRC mismatch"
    widths = [
        ("seq", 4, False),
        ("t_us", 8, False),
        ("adc", 3, False),
        ("echo_us", 4, False),
        ("xm", 4, True),
        ("thm", 4, True),
        ("x", 4, True),
        ("xd", 4, True),
        ("th", 4, True),
        ("thd", 4, True),
        ("u", 4, True),
        ("flags", 2, False),
    ]
    pos, out = 1, {}
    for name, n, signed in widths:
        v = int(frame[pos : pos + n], 16)
        if signed and v >= 0x8000:
            v -= 0x10000
        out[name] = v
        pos += n
    return out


def round_half_away(v: float) -> int:
    return math.floor(abs(v) + 0.5) * (1 if v >= 0 else -1)


def x_of_echo(echo_us: int, cal_ping_mm: int = 500) -> float:
    return echo_us * 0.344424e-3 / 2 - cal_ping_mm / 1000  # m


def theta_of_adc(adc: int, cal_tilt_mv: int = 2400) -> float:
    s = (adc * 5000 / 1023 - cal_tilt_mv) / 2000
    return math.asin(min(1.0, max(-1.0, s)))  # rad


def duty_of(u: float) -> int:
    return min(255, math.floor(abs(u) * 255 / 12 + 0.5))


WDG, BALL, ANGLE, VLIM, OVR, ARMED, CL, OL = (1 << k for k in range(8))
GOOD_ECHO = 2903  # 499.9 mm from the PING: the beam centre
LEVEL_ADC = 491  # 2399.8 mV: level


# --------------------------------------------------------------------------------------------
# C++ unit tests and the shared vectors


def test_cpp_unit_tests_pass(binaries):
    res = subprocess.run(
        [str(binaries["test_core"])], check=False, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert re.fullmatch(r"all \d+ checks passed\n", res.stdout), res.stdout
    assert "runtime error" not in res.stderr


@pytest.mark.parametrize("vec", VECTORS["crc8"], ids=lambda v: v["ascii"])
def test_crc8_vectors(repl, vec):
    out = repl.run("C " + vec["ascii"].encode().hex())
    assert out == [f"C {vec['crc']}".encode()]


@pytest.mark.parametrize("vec", VECTORS["frames"], ids=lambda v: str(v["fields"]["seq"]))
def test_frame_vectors(repl, vec):
    f = vec["fields"]
    order = ["seq", "t_us", "adc", "echo_us", "xm", "thm", "x", "xd", "th", "thd", "u", "flags"]
    out = repl.run("F " + " ".join(str(f[k]) for k in order))
    assert out == [b"F " + vec["bytes"].encode().rstrip(b"\n")]
    assert len(vec["bytes"]) == 54


@pytest.mark.parametrize("group", VECTORS["commands"], ids=lambda g: g["group"])
def test_command_vectors(core, group):
    for line, expected in group["lines"]:
        assert core.replies(line.encode() + b"\n") == [expected], line


@pytest.mark.parametrize("group", VECTORS["sessions"], ids=lambda g: g["group"])
def test_session_vectors(core, group):
    for ev in group["events"]:
        if ev[0] == "T":
            core.run(f"T {ev[1]}")
        elif ev[0] == "L":
            assert core.replies(ev[1].encode() + b"\n") == [ev[2]], ev
        else:
            _, t, adc, echo, want = ev
            got = core.step(t, adc, echo)
            frame = got.get("frame")
            assert (got["duty"], bool(got["rev"])) == (want["duty"], want["reverse"]), ev
            assert frame == (None if want["frame"] is None else want["frame"].encode()), ev


def test_versions_agree_with_the_vectors(core):
    assert core.reply("VER") == (f"VER proto={VECTORS['protocol']} fw={VECTORS['firmware']} "
                                 f"minor={VECTORS['protocol_minor']}")
    header = (CORE_DIR / "protocol.h").read_text()
    assert f'#define BBLAB_FW_VERSION_STR "{VECTORS["firmware"]}"' in header
    assert f'#define BBLAB_PROTO_MINOR_STR "{VECTORS["protocol_minor"]}"' in header
    # protocol v1.1: the firmware is a real rig and never sends the sim= field
    real = [v["line"] for v in VECTORS["hello"] if v["keyword"] == "VER" and v["sim"] is None
            and v["fw"] == VECTORS["firmware"]]
    assert core.reply("VER") == real[0]
    assert not any("sim=" in p.read_text() for p in CORE_DIR.glob("*.h"))


def test_a_burst_of_lines_gets_replies_in_order(core):
    data = b"HB\nFOO\nREF 0.1\r\nREF 9\nVER\n"
    assert core.replies(data) == [
        "OK",
        "ERR 1 unknown command",
        "OK",
        "ERR 3 out of range",
        "VER proto=1 fw=1.1.0 minor=2",
    ]
    # bytes without their '\n' are held until it comes
    assert core.replies(b"H") == []
    assert core.replies(b"B\n") == ["OK"]


# --------------------------------------------------------------------------------------------
# Fuzz: random, truncated and corrupted lines. Oracle: the command table of PROTOCOL.md.

NUMBER = re.compile(rb"[+-]?[0-9]+(\.[0-9]+)?")
INTEGER = re.compile(rb"[+-]?[0-9]+")
GAIN = (-100000, True, 100000, True)  # v1.2: |K|, |NBAR|, |KI|, |OBS entry| <= 100 000
FLOAT_ARGS = {  # keyword -> (lo, lo_inclusive, hi, hi_inclusive)
    b"NBAR": GAIN,
    b"VOLT": (-12, True, 12, True),
    b"REF": (-0.5, True, 0.5, True),
    b"FILT": (0, True, 1, False),
    b"KI": GAIN,
}
LIM_ARGS = {
    b"V": ("f", 0, False, 12, True),
    b"TH": ("f", 0, False, 1.5, True),
    b"I": ("f", 0, False, 12, True),
    b"WDG": ("i", 20, True, 10000, True),
    b"ECHO": ("i", 200, True, 18500, True),
}
CAL_ARGS = {b"TILT": ("i", 0, True, 5000, True), b"PING": ("i", 20, True, 3000, True)}
ERR = {
    1: "ERR 1 unknown command",
    2: "ERR 2 bad argument",
    3: "ERR 3 out of range",
    4: "ERR 4 line too long",
}
AMBIGUOUS = "OK|ERR 3"  # a value within float rounding of a range bound


class Oracle:
    """Expected reply to each line for a rig that runs no control steps (so no faults)."""

    def __init__(self):
        self.mode, self.armed, self.rxerr = b"IDLE", False, 0
        self.est, self.integral, self.l_loaded = b"FD", False, False

    def range_reply(self, word: bytes, kind: str, lo, lo_inc, hi, hi_inc) -> str:
        if not (INTEGER if kind == "i" else NUMBER).fullmatch(word):
            return ERR[2]
        v = Fraction(word.decode())  # v1.2: the number as written, every digit
        ok = (v >= lo if lo_inc else v > lo) and (v <= hi if hi_inc else v < hi)
        # ... and the float32 the rig keeps: it may round a value onto an exclusive bound
        for bound, inc in ((lo, lo_inc), (hi, hi_inc)):
            if ok and not inc and abs(v - Fraction(bound)) <= Fraction(1, 10**6) * max(1, abs(bound)):
                return AMBIGUOUS
        return "OK" if ok else ERR[3]

    def obs_reply(self, args: list) -> str:
        # OBS PHI i j v | GAM i v | L i j v; indices are integers, then the value
        shapes = {b"PHI": (4, 4), b"GAM": (4,), b"L": (4, 2)}
        if not args or args[0] not in shapes or len(args) != 2 + len(shapes[args[0]]):
            return ERR[2]
        idx = args[1:-1]
        if not all(INTEGER.fullmatch(i) for i in idx) or not NUMBER.fullmatch(args[-1]):
            return ERR[2]
        if not all(0 <= int(i) < n for i, n in zip(idx, shapes[args[0]])):
            return ERR[3]
        r = self.range_reply(args[-1], "f", *GAIN)
        if r != "OK":
            return r
        if self.armed:
            return "ERR 5 armed"
        if args[0] == b"L" and Fraction(args[-1].decode()) != 0:
            self.l_loaded = True
        return "OK"

    def expect(self, line: bytes) -> str:
        if line.endswith(b"\r"):
            line = line[:-1]
        if len(line) > 40:
            return ERR[4]
        kw, *args = line.split(b" ")
        if kw in (b"VER", b"START", b"STOP", b"HB", b"STAT", b"CTRL"):
            if args:
                return ERR[2]
            if kw == b"VER":
                return "VER proto=1 fw=1.1.0 minor=2"
            if kw == b"STAT":
                return f"STAT ovr=0 maxus=0 rxerr={self.rxerr} frames=0"
            if kw == b"CTRL":
                return (f"CTRL est={self.est.decode()} int={'ON' if self.integral else 'OFF'} "
                        "ui=0")
            if kw == b"START":
                if self.armed:
                    return "ERR 5 not idle"
                if self.mode == b"IDLE":
                    return "ERR 5 mode idle"
                if self.est == b"OBS" and not self.l_loaded:
                    return "ERR 5 no observer"
                self.armed = True
            if kw == b"STOP":
                self.armed, self.mode = False, b"IDLE"
            return "OK"
        if kw == b"K":
            if len(args) != 4 or not all(NUMBER.fullmatch(a) for a in args):
                return ERR[2]
            replies = [self.range_reply(a, "f", *GAIN) for a in args]
            return ERR[3] if ERR[3] in replies else "OK"
        if kw in (b"EST", b"INT"):
            allowed = (b"FD", b"OBS") if kw == b"EST" else (b"OFF", b"ON")
            if len(args) != 1 or args[0] not in allowed:
                return ERR[2]
            if self.armed:
                return "ERR 5 armed"
            if kw == b"EST":
                self.est = args[0]
            else:
                self.integral = args[0] == b"ON"
            return "OK"
        if kw == b"OBS":
            return self.obs_reply(args)
        if kw in FLOAT_ARGS:
            if len(args) != 1:
                return ERR[2]
            rng = FLOAT_ARGS[kw]
            if rng is None:
                return "OK" if NUMBER.fullmatch(args[0]) else ERR[2]
            return self.range_reply(args[0], "f", *rng)
        if kw == b"TEL":
            return ERR[2] if len(args) != 1 else self.range_reply(args[0], "i", 0, True, 100, True)
        if kw == b"MODE":
            if len(args) != 1 or args[0] not in (b"IDLE", b"CL", b"OL"):
                return ERR[2]
            if self.armed:
                return "ERR 5 armed"
            self.mode = args[0]
            return "OK"
        if kw in (b"LIM", b"CAL"):
            table = LIM_ARGS if kw == b"LIM" else CAL_ARGS
            if len(args) != 2 or args[0] not in table:
                return ERR[2]
            return self.range_reply(args[1], *table[args[0]])
        return ERR[1]


VALID_WORDS = [
    b"VER",
    b"K",
    b"NBAR",
    b"REF",
    b"MODE",
    b"VOLT",
    b"LIM",
    b"CAL",
    b"FILT",
    b"TEL",
    b"START",
    b"STOP",
    b"HB",
    b"STAT",
    b"IDLE",
    b"CL",
    b"OL",
    b"V",
    b"TH",
    b"WDG",
    b"ECHO",
    b"TILT",
    b"PING",
    b"CTRL",
    b"EST",
    b"INT",
    b"KI",
    b"OBS",
    b"PHI",
    b"GAM",
    b"L",
    b"I",
    b"FD",
    b"ON",
]
numbers = st.one_of(
    st.integers(-20000, 20000).map(lambda i: str(i).encode()),
    st.decimals(-20, 20, allow_nan=False, allow_infinity=False, places=4).map(
        lambda d: str(d).encode()
    ),
    st.sampled_from(
        [
            b"0.5",
            b"-0.5",
            b"12",
            b"1.5",
            b"1",
            b"0",
            b"20",
            b"10000",
            b"18500",
            b"1e3",
            b".5",
            b"5.",
            b"-",
            b"+1",
            b"0.50000001",
            b"99999999999999999",
            b"100000",
            b"100000.00000000001",
            b"12.0000000000000000001",
            b"3",
            b"4",
        ]
    ),
)
words = st.one_of(st.sampled_from(VALID_WORDS), numbers, st.binary(max_size=6))
word_salad = st.lists(words, min_size=1, max_size=6).map(b" ".join)
modes = st.sampled_from([b"IDLE", b"CL", b"OL", b"cl", b"FAST"])
wellformed = st.one_of(
    st.sampled_from([b"VER", b"START", b"STOP", b"HB", b"STAT", b"CTRL"]),
    st.tuples(st.just(b"K"), numbers, numbers, numbers, numbers).map(b" ".join),
    st.tuples(st.sampled_from([b"NBAR", b"REF", b"VOLT", b"FILT", b"TEL", b"KI"]), numbers).map(
        b" ".join
    ),
    st.tuples(st.just(b"MODE"), modes).map(b" ".join),
    st.tuples(st.sampled_from([b"EST", b"INT"]), st.sampled_from([b"FD", b"OBS", b"ON", b"OFF"])).map(
        b" ".join
    ),
    st.tuples(st.just(b"OBS"), st.sampled_from([b"PHI", b"L"]), numbers, numbers, numbers).map(
        b" ".join
    ),
    st.tuples(st.just(b"OBS GAM"), numbers, numbers).map(b" ".join),
    st.tuples(st.just(b"LIM"), st.sampled_from([b"V", b"TH", b"WDG", b"ECHO", b"I", b"X"]),
              numbers).map(b" ".join),
    st.tuples(st.just(b"CAL"), st.sampled_from([b"TILT", b"PING", b"V"]), numbers).map(b" ".join),
)
commands = st.one_of(wellformed, word_salad)


@st.composite
def corrupted(draw):
    line = bytearray(draw(commands))
    for _ in range(draw(st.integers(0, 3))):
        op = draw(st.sampled_from(["truncate", "flip", "insert", "delete"]))
        i = draw(st.integers(0, max(0, len(line) - 1)))
        if op == "truncate":
            del line[i:]
        elif op == "flip" and line:
            line[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "insert":
            line.insert(i, draw(st.integers(0, 255)))
        elif op == "delete" and line:
            del line[i]
    return bytes(line)


chunks = st.one_of(
    wellformed,
    wellformed.map(lambda c: c + b"\r"),
    word_salad,
    corrupted(),
    st.binary(max_size=80),
    st.binary(min_size=41, max_size=120).map(lambda b: b.replace(b"\n", b"A")),
)


@settings(
    max_examples=FUZZ_EXAMPLES,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(parts=st.lists(chunks, min_size=1, max_size=6))
def test_fuzz_every_line_gets_one_reply_and_bad_ones_are_counted(repl, parts):
    repl.run("Z")
    data = b"\n".join(parts) + b"\n"
    oracle = Oracle()
    replies = repl.replies(data)
    lines = data.split(b"\n")[:-1]
    assert len(replies) == len(lines), (data, replies)  # exactly one reply per line
    for line, got in zip(lines, replies):
        want = oracle.expect(line)
        if want == AMBIGUOUS:
            assert got in ("OK", ERR[3]), (line, got)
            oracle.rxerr += got != "OK"
        else:
            assert got == want, (line, got, want)
            oracle.rxerr += got.startswith("ERR")
    n_err = sum(r.startswith("ERR") for r in replies)
    assert repl.reply("STAT") == f"STAT ovr=0 maxus=0 rxerr={n_err} frames=0"
    FUZZ_COUNTS["examples"] += 1
    FUZZ_COUNTS["lines"] += len(lines)
    FUZZ_COUNTS["err"] += n_err
    FUZZ_COUNTS["bytes"] += len(data)


def test_fuzz_ran_and_was_mostly_errors(repl):
    """Runs after the fuzz test (file order); also shows the counts with ``pytest -s``."""
    if FUZZ_COUNTS["examples"] == 0:
        pytest.skip("fuzz test not run in this session")
    print(
        f"\nfirmware core fuzz: {FUZZ_COUNTS['examples']} examples, {FUZZ_COUNTS['lines']} "
        f"lines, {FUZZ_COUNTS['bytes']} bytes, {FUZZ_COUNTS['err']} ERR replies"
    )
    assert FUZZ_COUNTS["examples"] == FUZZ_EXAMPLES
    assert 0 < FUZZ_COUNTS["err"] < FUZZ_COUNTS["lines"]


# --------------------------------------------------------------------------------------------
# Safety stops: each cuts the PWM to 0 in the period it trips.


def arm_open_loop(core, volt="1.5", t_us=0):
    core.run(f"T {t_us}")
    for line in ("MODE OL", f"VOLT {volt}", "START"):
        assert core.reply(line) == "OK"


def test_watchdog_trips_within_one_period_after_250_ms(core):
    arm_open_loop(core)  # last valid message at t = 0
    for k in range(1, 26):  # up to t = 250 ms: still running
        s = core.step(10_000 * k, LEVEL_ADC, GOOD_ECHO)
        assert s["duty"] == duty_of(1.5) == 32 and s["flags"] & ARMED, k
    s = core.step(260_000, LEVEL_ADC, GOOD_ECHO)  # first period past 250 ms
    assert (s["duty"], s["u"], s["fault"]) == (0, 0.0, WDG)
    assert s["flags"] & (WDG | ARMED | OL) == WDG | OL
    s = core.step(270_000, LEVEL_ADC, GOOD_ECHO)
    assert s["duty"] == 0 and s["flags"] & WDG  # latched


def test_watchdog_is_fed_by_valid_lines_only(core):
    arm_open_loop(core)
    core.run("T 200000")
    assert core.reply("FOO") == "ERR 1 unknown command"  # does not parse: no feed
    assert core.reply("REF 0.7") == "ERR 3 out of range"  # parses: feeds
    assert core.step(450_000, LEVEL_ADC, GOOD_ECHO)["fault"] == 0
    assert core.step(460_000, LEVEL_ADC, GOOD_ECHO)["fault"] == WDG
    # configurable
    core.run("Z", "T 0")
    assert core.reply("LIM WDG 1000") == "OK"
    arm_open_loop(core)
    assert core.step(1_000_000, LEVEL_ADC, GOOD_ECHO)["fault"] == 0
    assert core.step(1_010_000, LEVEL_ADC, GOOD_ECHO)["fault"] == WDG


@pytest.mark.parametrize(
    "echo, lost", [(0, True), (114, True), (115, False), (6000, False), (6001, True), (18500, True)]
)
def test_ball_lost_cuts_the_motor_in_the_same_period(core, echo, lost):
    arm_open_loop(core)
    assert core.step(10_000, LEVEL_ADC, GOOD_ECHO)["duty"] == 32
    s = core.step(20_000, LEVEL_ADC, echo)
    assert (s["duty"], s["fault"]) == ((0, BALL) if lost else (32, 0))
    assert bool(s["flags"] & ARMED) is not lost


def test_ball_window_follows_lim_echo(core):
    assert core.reply("LIM ECHO 18500") == "OK"
    arm_open_loop(core)
    assert core.step(10_000, LEVEL_ADC, 18500)["fault"] == 0


def test_angle_limit(core):
    assert core.reply("LIM TH 0.5") == "OK"
    ok_adc, bad_adc = 680, 690
    assert abs(theta_of_adc(ok_adc)) < 0.5 < abs(theta_of_adc(bad_adc))  # 0.4806, 0.5079
    arm_open_loop(core)
    s = core.step(10_000, ok_adc, GOOD_ECHO)
    assert s["duty"] == 32 and s["fault"] == 0
    assert s["th"] == pytest.approx(theta_of_adc(ok_adc), abs=1e-5)
    s = core.step(20_000, bad_adc, GOOD_ECHO)
    assert (s["duty"], s["fault"]) == (0, ANGLE)
    # negative side: 2400 - 0.5079*2000 mV
    core.run("Z")
    assert core.reply("LIM TH 0.5") == "OK"
    arm_open_loop(core)
    assert theta_of_adc(292) < -0.5
    assert core.step(10_000, 292, GOOD_ECHO)["fault"] == ANGLE


def test_voltage_limit_open_and_closed_loop(core):
    assert core.reply("LIM V 6") == "OK"
    arm_open_loop(core, volt="6")
    assert core.step(10_000, LEVEL_ADC, GOOD_ECHO)["duty"] == duty_of(6.0) == 128
    assert core.reply("VOLT -6.001") == "OK"
    s = core.step(20_000, LEVEL_ADC, GOOD_ECHO)
    assert (s["duty"], s["fault"], s["u"]) == (0, VLIM, 0.0)
    # closed loop: u = -K x = -100 V/m * (-0.2 m) = 20 V > 12 V
    core.run("Z")
    for line in ("K 100 0 0 0", "MODE CL", "START"):
        assert core.reply(line) == "OK"
    s = core.step(10_000, LEVEL_ADC, 1742)
    assert (s["duty"], s["fault"]) == (0, VLIM)
    assert s["flags"] & (VLIM | CL | ARMED) == VLIM | CL


def test_first_fault_wins_and_start_clears_it(core):
    assert core.reply("LIM V 6") == "OK"
    arm_open_loop(core, volt="10")  # would trip VLIM ...
    s = core.step(10_000, 1023, 0)  # ... but ball lost comes first, then angle
    assert s["fault"] == BALL and s["flags"] & 0x0F == BALL
    assert core.reply("START") == "OK"  # clears and re-arms
    assert core.reply("VOLT 1") == "OK"
    s = core.step(20_000, LEVEL_ADC, GOOD_ECHO)
    assert s["flags"] & 0x0F == 0 and s["duty"] == duty_of(1.0) == 21
    assert core.reply("STOP") == "OK"
    s = core.step(30_000, LEVEL_ADC, GOOD_ECHO)
    assert s["duty"] == 0 and s["flags"] == 0


def test_idle_never_drives_the_motor(core):
    for line in ("K 100 10 5 1", "NBAR 50", "REF 0.2", "VOLT 5"):
        assert core.reply(line) == "OK"
    for k, echo in enumerate((0, 1742, 20000)):
        s = core.step(10_000 * k, 1023, echo)
        assert (s["duty"], s["u"], s["fault"], s["flags"]) == (0, 0.0, 0, 0)


# --------------------------------------------------------------------------------------------
# Controller: u = Nbar r - K x^ with filtered-difference velocities, PWM rounding


def test_controller_matches_the_control_law(core):
    k = (13.9198, 3.2479, 0.6386, -0.0069)  # the vectors' gains (report Table)
    nbar, ref, alpha = 13.9198, -0.05, 0.7
    for line in (
        f"K {k[0]} {k[1]} {k[2]} {k[3]}",
        f"NBAR {nbar}",
        f"REF {ref}",
        f"FILT {alpha}",
        "TEL 1",
        "MODE CL",
        "START",
    ):
        assert core.reply(line) == "OK"
    # a spool rolling toward the PING while the beam tilts
    echoes = [2903 - 40 * i + (7 if i % 3 == 0 else 0) for i in range(12)]
    adcs = [491 + 3 * i - (2 if i % 4 == 0 else 0) for i in range(12)]
    xd = thd = 0.0
    x_prev = th_prev = None
    for i, (echo, adc) in enumerate(zip(echoes, adcs)):
        t = 10_000 * (i + 1)
        core.run(f"T {t}", "L HB")
        s = core.step(t, adc, echo)
        x, th = x_of_echo(echo), theta_of_adc(adc)
        if x_prev is not None:
            xd = alpha * xd + (1 - alpha) * (x - x_prev) / 0.01
            thd = alpha * thd + (1 - alpha) * (th - th_prev) / 0.01
        x_prev, th_prev = x, th
        u = nbar * ref - (k[0] * x + k[1] * xd + k[2] * th + k[3] * thd)
        assert s["fault"] == 0 and s["flags"] & ARMED
        assert s["xd"] == pytest.approx(xd, abs=2e-5) and s["thd"] == pytest.approx(thd, abs=2e-4)
        assert s["u"] == pytest.approx(u, abs=2e-5)
        frac = (abs(u) * 255 / 12) % 1
        if abs(frac - 0.5) > 1e-3:
            assert s["duty"] == duty_of(u), (i, u)
        assert s["rev"] == (u < 0)
        f = decode_frame(s["frame"])
        assert (f["seq"], f["t_us"], f["adc"], f["echo_us"]) == (i, t, adc, echo)
        assert f["xm"] == f["x"] and abs(f["xm"] - round_half_away(x * 1e4)) <= 1
        assert abs(f["thm"] - round_half_away(th * 1e4)) <= 1
        assert abs(f["xd"] - round_half_away(xd * 1e4)) <= 1
        assert abs(f["thd"] - round_half_away(thd * 1e3)) <= 1
        assert abs(f["u"] - round_half_away(u * 1e3)) <= 1
        assert f["flags"] == ARMED | CL
    # spool speed is real: about -40 us/period * 0.172 mm/us / 10 ms = -0.69 m/s
    assert xd == pytest.approx(-0.69, abs=0.1)


def test_velocity_restarts_at_zero_after_start(core):
    for line in ("K 0 1 0 0", "MODE CL"):
        assert core.reply(line) == "OK"
    core.step(10_000, LEVEL_ADC, 2000)
    core.step(20_000, LEVEL_ADC, 2100)  # idle: the estimate still runs
    assert core.reply("START") == "OK"
    s = core.step(30_000, LEVEL_ADC, 2200)
    assert s["xd"] == 0.0 and s["u"] == 0.0  # first step after START: v = 0
    s = core.step(40_000, LEVEL_ADC, 2300)
    v = 0.5 * 100 * 0.344424e-3 / 2 * 100  # (1 - a) * dx/T, dx = 100 us of echo
    assert s["xd"] == pytest.approx(v, rel=1e-5) and s["u"] == pytest.approx(-v, rel=1e-5)


def test_overrun_is_counted_and_flagged_in_the_next_frame(core):
    assert core.reply("TEL 1") == "OK"
    assert core.run("D 0") == [b"D 1"]
    core.step(0, LEVEL_ADC, GOOD_ECHO)
    core.run("E 12000")  # the step ran over its period
    assert core.run("D 10000") == [b"D 1"]
    f = decode_frame(core.step(10_000, LEVEL_ADC, GOOD_ECHO)["frame"])
    assert f["flags"] & OVR
    core.run("E 900")
    assert core.run("D 20000") == [b"D 1"]
    assert not decode_frame(core.step(20_000, LEVEL_ADC, GOOD_ECHO)["frame"])["flags"] & OVR
    core.run("E 900")
    assert core.run("D 40001") == [b"D 1"]  # started more than a period late
    assert decode_frame(core.step(40_001, LEVEL_ADC, GOOD_ECHO)["frame"])["flags"] & OVR
    core.run("E 900")
    assert core.reply("STAT") == "STAT ovr=2 maxus=12000 rxerr=0 frames=4"
