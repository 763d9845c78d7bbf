# rig/fil.py - firmware in the loop: the compiled Uno sketch in simavr against the simulated plant
"""Firmware in the loop: the rig's real ``.elf`` in simavr, driving :class:`bblab.simulate.Plant`.

The C harness ``firmware/fil/fil_harness.c`` runs the unmodified Uno binary in simavr and
bridges its UART to a pty; this module builds it, starts it and closes the loop in
lockstep, one step of at most 1 ms at a time:

    plant state → tilt mV, PING echo µs ─► harness (AVR runs n µs) ─► PWM duty, DIR ─► volts → plant

* :class:`Harness`: the harness process and its line protocol (``firmware/fil/README.md``).
* :class:`FirmwareRig`: harness + plant + sensors. Either serve it (:meth:`~FirmwareRig.start`,
  then ``bblab.rig.Rig.connect(fr.port)`` on the pty, paced to real time), or script it
  deterministically (:meth:`~FirmwareRig.command`, :meth:`~FirmwareRig.advance`).
* :func:`measure_timing`: cycles per control step, CPU load of the 100 Hz loop and the
  simulation speed relative to real time, from a closed-loop run.
* :func:`serve`: ``bblab rig serve --firmware bblab_rig.elf``.
* :func:`build_harness`, :func:`build_firmware`, :func:`sketch_pins`, :func:`missing_tools`.

POSIX only (a pty); needs ``simavr libsimavr-dev libelf-dev`` and a C compiler, and
``gcc-avr avr-libc arduino-core-avr`` to build a sketch.
"""

from __future__ import annotations

import math
import os
import select
import shutil
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import sensors as _sensors
from .. import simulate as _simulate
from . import protocol as P

__all__ = [
    "STEP_US",
    "FilUnavailable",
    "FirmwareRig",
    "Harness",
    "HarnessError",
    "HarnessStep",
    "StepTiming",
    "arm_closed_loop",
    "build_firmware",
    "build_harness",
    "default_gains",
    "firmware_dir",
    "measure_timing",
    "missing_tools",
    "serve",
    "sketch_pins",
]

STEP_US = 1000
"""Lockstep step (µs): the plant and the AVR exchange inputs and outputs every 1 ms."""


class FilUnavailable(RuntimeError):
    """simavr, its headers, a C compiler, the AVR toolchain or the firmware sources are missing."""


class HarnessError(RuntimeError):
    """The harness process failed, refused a line, or stopped answering."""


def firmware_dir():
    """The repository's ``firmware/`` folder (``$BBLAB_FIRMWARE_DIR`` overrides it).

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> firmware_dir().name
    'firmware'
    """
    env = os.environ.get("BBLAB_FIRMWARE_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "firmware"


def missing_tools(*, sketch=True):
    """What firmware-in-the-loop lacks on this machine, as readable strings ([] = nothing).

    Parameters
    ----------
    sketch : bool
        Also check the AVR toolchain needed to build a sketch.

    Returns
    -------
    list of str

    Examples
    --------
    >>> isinstance(missing_tools(), list)
    True
    """
    out = []
    if os.name != "posix":
        out.append("a POSIX system (the harness serves a pty)")
    for tool in ("make", "cc"):
        if shutil.which(tool) is None:
            out.append(f"{tool} (apt install build-essential)")
    inc = Path("/usr/include/simavr")
    if not (inc / "sim_avr.h").exists() and not _pkg_config_ok():
        out.append("simavr headers (apt install simavr libsimavr-dev libelf-dev)")
    if not (firmware_dir() / "fil" / "fil_harness.c").exists():
        out.append(f"the harness source {firmware_dir() / 'fil' / 'fil_harness.c'}")
    if sketch:
        for tool in ("avr-g++", "avr-gcc"):
            if shutil.which(tool) is None:
                out.append(f"{tool} (apt install gcc-avr avr-libc)")
        if not Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino").is_dir():
            out.append("the Arduino AVR core (apt install arduino-core-avr)")
    return out


def _pkg_config_ok():
    if shutil.which("pkg-config") is None:
        return False
    return subprocess.run(["pkg-config", "--exists", "simavr", "simavrparts"], check=False).returncode == 0


def _make(args, what):
    try:
        r = subprocess.run(["make", *args], check=False, capture_output=True, text=True,
                           timeout=600)
    except FileNotFoundError as e:
        raise FilUnavailable(f"cannot build {what}: make is not installed") from e
    if r.returncode != 0:
        tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-15:])
        raise FilUnavailable(f"building {what} failed (make {' '.join(args)}):\n{tail}")
    return r.stdout


def build_harness(*, force=False):
    """Build ``firmware/fil/build/fil_harness`` if it is missing or older than its sources.

    Parameters
    ----------
    force : bool
        Rebuild even when up to date.

    Returns
    -------
    pathlib.Path
        The harness executable.

    Raises
    ------
    FilUnavailable
        A tool or header is missing, or the build failed (the message has the compiler's
        last lines).

    Examples
    --------
    >>> build_harness().name                         # doctest: +SKIP
    'fil_harness'
    """
    missing = missing_tools(sketch=False)
    if missing:
        raise FilUnavailable("firmware-in-the-loop needs: " + "; ".join(missing))
    d = firmware_dir() / "fil"
    _make(["-C", str(d), *(["-B"] if force else [])], "the simavr harness")
    return d / "build" / "fil_harness"


def build_firmware(sketch=None, *, build_dir=None, extra_flags=""):
    """Compile an Uno sketch with ``firmware/Makefile`` (avr-g++ and Debian's Arduino core).

    Parameters
    ----------
    sketch : str or Path, optional
        Sketch folder holding ``<folder name>.ino`` (default ``firmware/bblab_rig``).
    build_dir : str or Path, optional
        Output folder (default ``firmware/build``).
    extra_flags : str
        Extra compiler flags, e.g. ``"-DBBLAB_SHIELD=BBLAB_SHIELD_ARDUMOTO"``.

    Returns
    -------
    pathlib.Path
        The ``.elf`` (``<build_dir>/<folder name>.elf``).

    Raises
    ------
    FilUnavailable
        The toolchain is missing, the sketch folder has no ``.ino``, the build failed or
        the sketch is over its flash/RAM budget.

    Examples
    --------
    >>> build_firmware("~/my_rig").name              # doctest: +SKIP
    'my_rig.elf'
    """
    fw = firmware_dir()
    sk = Path(sketch).expanduser().resolve() if sketch is not None else fw / "bblab_rig"
    if not (sk / f"{sk.name}.ino").exists():
        raise FilUnavailable(f"sketch = {str(sk)!r} has no {sk.name}.ino; a sketch folder holds "
                             "<folder name>.ino")
    missing = missing_tools(sketch=True)
    if missing:
        raise FilUnavailable("building a sketch needs: " + "; ".join(missing))
    bd = Path(build_dir).expanduser().resolve() if build_dir is not None else fw / "build"
    args = ["-C", str(fw), f"SKETCH={sk}", f"BUILD={bd}"]
    if extra_flags:
        args.append(f"EXTRA_FLAGS={extra_flags}")
    _make(args, f"the sketch {sk.name}")
    return bd / f"{sk.name}.elf"


_PIN_MACROS = {"tilt": "BBLAB_TILT_ADC", "ping": "BBLAB_PIN_PING", "pwm": "BBLAB_PIN_PWM",
               "dir": "BBLAB_PIN_DIR", "brake": "BBLAB_PIN_BRAKE", "probe": "BBLAB_PIN_PROBE",
               "baud": "BBLAB_BAUD"}


def sketch_pins(sketch=None, *, extra_flags=""):
    """The harness pin options from a sketch's ``pins.h``, evaluated by the C preprocessor.

    Parameters
    ----------
    sketch : str or Path, optional
        Sketch folder (default ``firmware/bblab_rig``); without a ``pins.h`` the harness's
        defaults (the reference pinout) apply and this returns ``{}``.
    extra_flags : str
        The flags the sketch is built with (a shield choice changes the pins).

    Returns
    -------
    dict
        Harness option → Arduino pin number (``"tilt"``: ADC channel; -1 = none).

    Examples
    --------
    >>> sketch_pins().get("ping", 7)
    7
    """
    sk = Path(sketch).expanduser() if sketch is not None else firmware_dir() / "bblab_rig"
    hdr = sk / "pins.h"
    if not hdr.exists() or shutil.which("cc") is None:
        return {}
    r = subprocess.run(["cc", "-E", "-dM", "-x", "c", *extra_flags.split(), str(hdr)],
                       check=False, capture_output=True, text=True)
    if r.returncode != 0:
        raise FilUnavailable(f"cannot read the pins of {hdr}: {r.stderr.strip()}")
    defs = {}
    for line in r.stdout.splitlines():
        parts = line.split(None, 2)
        if len(parts) == 3 and parts[0] == "#define":
            defs[parts[1]] = parts[2].strip()
    out = {}
    for opt, macro in _PIN_MACROS.items():
        if macro in defs:
            try:
                out[opt] = int(defs[macro].strip("()").replace(" ", ""), 0)
            except ValueError:
                pass
    return out


# --- the harness process ------------------------------------------------------------------------

@dataclass(frozen=True)
class HarnessStep:
    """The harness's answer to one step.

    Attributes
    ----------
    duty : int
        Motor PWM duty (0 … 255).
    reverse : bool
        Direction pin (high: negative voltage).
    cycle : int
        AVR cycles since reset.
    rx_bytes, tx_bytes : int
        Bytes delivered to / sent by the AVR's UART so far.
    triggers : int
        PING trigger pulses so far.
    tx : bytes
        Bytes the AVR sent during this step (with ``tap``; else b"").

    Examples
    --------
    >>> HarnessStep(32, False, 16000, 0, 23, 1).duty
    32
    """

    duty: int
    reverse: bool
    cycle: int
    rx_bytes: int
    tx_bytes: int
    triggers: int
    tx: bytes = b""


class Harness:
    """The ``fil_harness`` process running one ``.elf``.

    Parameters
    ----------
    elf : str or Path
        The Uno firmware.
    pins : dict, optional
        Harness pin options (:func:`sketch_pins`); default the reference pinout.
    pty : bool
        Bridge the UART to a pty (:attr:`pty`); False: only :meth:`write` reaches it.
    tap : bool
        Return the bytes the AVR sends in :attr:`HarnessStep.tx`.
    step_symbol : str, optional
        Also time every call of this firmware function (``Q`` field ``step_*``).
    timeout_s : float
        Longest wait for an answer (s).

    Raises
    ------
    FilUnavailable
        The harness cannot be built.
    HarnessError
        It did not start (bad ``.elf``, bad pin).

    Examples
    --------
    >>> with Harness("firmware/build/bblab_rig.elf", tap=True) as h:   # doctest: +SKIP
    ...     r = h.step(2400.0, 2903, 1000)
    ...     print(h.pty, r.duty)
    /dev/pts/3 0
    """

    def __init__(self, elf, *, pins=None, pty=True, tap=False, step_symbol=None, timeout_s=10.0):
        elf = Path(elf).expanduser()
        if not elf.is_file():
            raise FileNotFoundError(f"elf = {str(elf)!r} does not exist; build it with "
                                    "bblab.rig.fil.build_firmware() or `make -C firmware`")
        exe = build_harness()
        cmd = [str(exe)]
        for k, v in (pins or {}).items():
            if k not in _PIN_MACROS:
                raise ValueError(f"pins[{k!r}] is not a harness option; allowed: {sorted(_PIN_MACROS)}")
            cmd += [f"--{k}", str(int(v))]
        if not pty:
            cmd.append("--no-pty")
        if tap:
            cmd.append("--tap")
        if step_symbol:
            cmd += ["--step-symbol", step_symbol]
        cmd.append(str(elf))
        self.timeout_s = float(timeout_s)
        self.tap = bool(tap)
        self._err = tempfile.TemporaryFile()  # noqa: SIM115 - closed in close()
        self._buf = bytearray()
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=self._err, bufsize=0)
        head = self._readline().split()
        if len(head) < 2 or head[0] != "FIL":
            raise HarnessError(f"the harness did not start: {' '.join(head)} {self.stderr()}")
        info = dict(w.split("=", 1) for w in head[2:] if "=" in w)
        self.freq_hz = int(info.get("freq", 16000000))
        self.pty = None if info.get("pty", "-") == "-" else info["pty"]
        self.cycle = 0

    def stderr(self):
        """What the harness and simavr printed on stderr so far (str)."""
        self._err.seek(0)
        return self._err.read().decode("utf-8", "replace").strip()

    def _readline(self):
        fd = self._proc.stdout.fileno()
        deadline = time.monotonic() + self.timeout_s
        while (i := self._buf.find(b"\n")) < 0:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise HarnessError(f"the harness gave no answer within {self.timeout_s} s")
            chunk = os.read(fd, 65536)
            if not chunk:
                raise HarnessError(f"the harness exited (code {self._proc.wait()}): {self.stderr()}")
            self._buf += chunk
        line = self._buf[:i].decode("ascii", "replace")
        del self._buf[:i + 1]
        if line.startswith("ERR"):
            raise HarnessError(f"the harness refused a line: {line}")
        return line

    def _send(self, line):
        try:
            self._proc.stdin.write(line.encode("ascii") + b"\n")
        except (BrokenPipeError, ValueError, OSError) as e:
            raise HarnessError(f"the harness is gone: {self.stderr()}") from e

    def step(self, tilt_mv, echo_us, n_us=STEP_US):
        """Set the sensor inputs and run the AVR ``n_us`` µs.

        Parameters
        ----------
        tilt_mv : float
            Tilt-sensor output on the tilt ADC pin (mV, 0 … 5000).
        echo_us : int
            Width of the PING echo that answers the next trigger (µs; 0 = no echo).
        n_us : int
            Simulated time to run (µs, ≥ 1; keep ≤ 1000 for lockstep).

        Returns
        -------
        HarnessStep
        """
        self._send(f"S {float(tilt_mv):.1f} {int(echo_us)} {int(n_us)}")
        line = self._readline()
        tx = b""
        if line.startswith("X "):
            tx = bytes.fromhex(line[2:])
            line = self._readline()
        w = line.split()
        if w[0] != "P" or len(w) != 7:
            raise HarnessError(f"unexpected harness answer {line!r}")
        self.cycle = int(w[3])
        return HarnessStep(int(w[1]), w[2] == "1", int(w[3]), int(w[4]), int(w[5]), int(w[6]), tx)

    def write(self, data):
        """Queue host bytes on the simulated serial wire (they arrive at 115200 baud)."""
        data = data.encode("ascii") if isinstance(data, str) else bytes(data)
        for i in range(0, len(data), 2048):
            self._send("W " + data[i:i + 2048].hex().upper())
            self._readline()

    def query(self):
        """The harness counters and timing measurements (``Q``) as a dict of ints."""
        self._send("Q")
        line = self._readline()
        return {k: int(v) for k, v in (w.split("=", 1) for w in line.split()[1:])}

    def zero(self):
        """Restart the timing measurements (``Z``)."""
        self._send("Z")
        self._readline()

    def close(self):
        """Stop the harness (idempotent)."""
        if self._proc.poll() is None:
            try:
                self._send("X")
                self._proc.wait(timeout=5)
            except (HarnessError, subprocess.TimeoutExpired):
                self._proc.kill()
                self._proc.wait()
        for f in (self._proc.stdin, self._proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        self._err.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --- the firmware against the plant -------------------------------------------------------------

class FirmwareRig:
    """The rig's firmware in simavr, in lockstep with :class:`bblab.simulate.Plant`.

    Every :data:`STEP_US` the plant's state becomes the sensor inputs (tilt-sensor mV from
    :class:`bblab.sensors.TiltSensor`, PING echo µs from :class:`bblab.sensors.Ping`, none
    once the spool is off the beam), the AVR runs that long, and the motor's PWM duty and
    direction become the plant's voltage, ±duty/255 · ``supply_v``, held for the next step.

    Parameters
    ----------
    elf : str or Path, optional
        The Uno firmware (default ``firmware/build/bblab_rig.elf``, built if missing).
    seed : int
        Seed of the sensor-noise generator (``numpy.random.default_rng``).
    x0 : sequence of 4 float, optional
        Initial plant state [x (m), ẋ (m/s), θ (rad), θ̇ (rad/s)]; default at rest at 0.
    plant : bblab.simulate.Plant, optional
        Default ``Plant(params, variant)``, nonlinear.
    params, variant
        For the default plant.
    tilt : bblab.sensors.TiltSensor, optional
    ping : bblab.sensors.Ping, optional
    supply_v : float
        Motor supply (V): full duty applies this voltage (the report's 12 V).
    tilt_noise_mv : float
        Standard deviation of Gaussian noise on the tilt-sensor output (mV), default 0.
    pins : dict, optional
        Harness pin options (default: the reference sketch's ``pins.h``).
    pty : bool
        Serve the UART on a pty (:attr:`port`).
    record : bool
        Keep the per-step history (:meth:`history`).

    Raises
    ------
    ValueError
        A non-positive ``supply_v`` or a negative ``tilt_noise_mv``.
    FilUnavailable
        simavr or the toolchain is missing.

    Examples
    --------
    >>> with FirmwareRig() as fr:                       # doctest: +SKIP
    ...     print(fr.command("VER"))
    ...     fr.advance(0.5)
    VER proto=1 fw=1.0.0
    """

    def __init__(self, elf=None, *, seed=0, x0=None, plant=None, params=None, variant="published",
                 tilt=None, ping=None, supply_v=12.0, tilt_noise_mv=0.0, pins=None, pty=True,
                 record=True):
        if not (math.isfinite(supply_v) and supply_v > 0):
            raise ValueError(f"supply_v = {supply_v!r} is out of range; allowed: finite and > 0 (V)")
        if not (math.isfinite(tilt_noise_mv) and tilt_noise_mv >= 0):
            raise ValueError(f"tilt_noise_mv = {tilt_noise_mv!r} is out of range; allowed: finite "
                             "and >= 0 (mV)")
        if elf is None:
            elf = firmware_dir() / "build" / "bblab_rig.elf"
            if not elf.exists():
                elf = build_firmware()
        self.elf = Path(elf)
        self.plant = plant if plant is not None else _simulate.Plant(params, variant, nonlinear=True)
        self.plant.reset(x0)
        self.tilt = tilt if tilt is not None else _sensors.TiltSensor()
        self.ping = ping if ping is not None else _sensors.Ping()
        self.supply_v = float(supply_v)
        self.tilt_noise_mv = float(tilt_noise_mv)
        self.rng = np.random.default_rng(seed)
        self.record = bool(record)
        self.echo_override = None     # int µs: replaces the PING echo (fault injection)
        self.tilt_override_mv = None  # float mV: replaces the tilt output
        self.lines = []               # (cycle, bytes) of every non-frame line the AVR sent
        self.frames = []              # (cycle, Frame) of every valid frame
        self.bad_frames = 0
        self._rxbuf = bytearray()
        self._hist = []
        self._u = 0.0
        self._lock = threading.RLock()
        self._thread = None
        self._stop = threading.Event()
        self.lag_s = 0.0
        self.harness = Harness(self.elf, pins=sketch_pins() if pins is None else pins, pty=pty,
                               tap=True)
        self.error = None

    # -- properties -----------------------------------------------------------------------------
    @property
    def port(self):
        """The pty to open with ``bblab.rig.Rig.connect`` or pyserial (str, or None)."""
        return self.harness.pty

    @property
    def time_s(self):
        """Simulated time since the AVR's reset (s)."""
        return self.harness.cycle / self.harness.freq_hz

    @property
    def u_volts(self):
        """The voltage the motor gets now (V)."""
        return self._u

    # -- one step ---------------------------------------------------------------------------------
    def _sensors(self):
        s = self.plant.state
        if self.tilt_override_mv is not None:
            mv = float(self.tilt_override_mv)
        else:
            mv = 1000.0 * float(self.tilt.volts(s[2]))
            if self.tilt_noise_mv:
                mv += self.tilt_noise_mv * float(self.rng.standard_normal())
        mv = min(5000.0, max(0.0, mv))
        if self.echo_override is not None:
            echo = int(self.echo_override)
        else:
            echo = 0 if self.plant.off_beam else int(self.ping.echo_us(s[0]))
        return s, mv, echo

    def step(self, n_us=STEP_US):
        """One lockstep step of ``n_us`` µs: sensors → AVR → motor → plant.

        Returns
        -------
        HarnessStep
        """
        with self._lock:
            s, mv, echo = self._sensors()
            r = self.harness.step(mv, echo, n_us)
            self._u = (-1.0 if r.reverse else 1.0) * r.duty / 255.0 * self.supply_v
            self.plant.step(self._u, n_us * 1e-6)
            if r.tx:
                self._take_tx(r.tx, r.cycle)
            if self.record:
                self._hist.append((r.cycle, *s, mv, echo, r.duty, r.reverse, self._u))
            return r

    def _take_tx(self, data, cycle):
        self._rxbuf += data
        while (i := self._rxbuf.find(b"\n")) >= 0:
            line = bytes(self._rxbuf[:i + 1])
            del self._rxbuf[:i + 1]
            if line.startswith(b"T"):
                try:
                    self.frames.append((cycle, P.Frame.decode(line)))
                except P.FrameError:
                    self.bad_frames += 1
            else:
                self.lines.append((cycle, line.rstrip(b"\r\n")))

    def advance(self, seconds):
        """Run the loop for ``seconds`` of simulated time, as fast as possible (no pacing).

        Raises
        ------
        RuntimeError
            The loop is being served (:meth:`start`).
        """
        if self._thread is not None:
            raise RuntimeError("the rig is being served (start()); stop() it before advance()")
        for _ in range(max(0, round(seconds * 1e6 / STEP_US))):
            self.step()

    def command(self, line, timeout_s=0.5):
        """Send one command line on the simulated wire and run until its reply (scripted use).

        Parameters
        ----------
        line : str
            A protocol command, without its newline.
        timeout_s : float
            Simulated time to wait for the reply (s).

        Returns
        -------
        str
            The reply line.

        Raises
        ------
        HarnessError
            No reply within ``timeout_s``.
        """
        n = len(self.lines)
        self.harness.write(line.encode("ascii") + b"\n")
        for _ in range(max(1, round(timeout_s * 1e6 / STEP_US))):
            self.step()
            for _, reply in self.lines[n:]:
                if not reply.startswith(b"READY"):
                    return reply.decode("ascii", "replace")
        raise HarnessError(f"no reply to {line!r} within {timeout_s} s of simulated time")

    def wait_ready(self, timeout_s=3.0):
        """Run until the sketch's ``READY`` line (simulated time); return it."""
        for _ in range(max(1, round(timeout_s * 1e6 / STEP_US))):
            for _, line in self.lines:
                if line.startswith(b"READY"):
                    return line.decode("ascii")
            self.step()
        raise HarnessError(f"no READY within {timeout_s} s of simulated time")

    def history(self):
        """The recorded steps as a dict of numpy arrays.

        Returns
        -------
        dict
            ``t`` (s, end of step), ``x`` (m), ``x_dot`` (m/s), ``theta`` (rad),
            ``theta_dot`` (rad/s): the plant's true state at the start of the step;
            ``tilt_mv``, ``echo_us``: the sensor inputs; ``duty``, ``reverse``, ``u`` (V):
            the motor output at the end of the step.
        """
        with self._lock:
            h = np.array(self._hist, dtype=float).reshape(-1, 10)
        names = ("t", "x", "x_dot", "theta", "theta_dot", "tilt_mv", "echo_us", "duty", "reverse", "u")
        out = {name: h[:, i].copy() for i, name in enumerate(names)}
        out["t"] /= self.harness.freq_hz
        return out

    # -- serving ----------------------------------------------------------------------------------
    def start(self, speedup=None):
        """Serve: run the loop on a background thread, paced to ``speedup`` × real time.

        Parameters
        ----------
        speedup : float, optional
            Simulated seconds per wall-clock second; None = 1 (real time, as the hardware,
            so a host's timing and the firmware watchdog mean what they mean on the rig);
            ``math.inf`` = unpaced, as fast as simavr runs.

        Raises
        ------
        ValueError
            A non-positive speedup.
        """
        speedup = 1.0 if speedup is None else float(speedup)
        if not speedup > 0:
            raise ValueError(f"speedup = {speedup!r} is out of range; allowed: > 0")
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, args=(speedup,), daemon=True,
                                        name="bblab-fil")
        self._thread.start()

    def _serve(self, speedup):
        t0_sim, t0_wall = self.time_s, time.monotonic()
        try:
            while not self._stop.is_set():
                self.step()
                if math.isfinite(speedup):
                    ahead = (self.time_s - t0_sim) / speedup - (time.monotonic() - t0_wall)
                    if ahead > 0.002:
                        time.sleep(ahead)
                    self.lag_s = max(self.lag_s, -ahead)
        except Exception as e:   # noqa: BLE001 - reported to the caller by stop()/error
            self.error = e

    def stop(self):
        """Stop serving (the harness keeps its state); re-raise an error of the loop."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
        if self.error is not None:
            e, self.error = self.error, None
            raise HarnessError(f"the firmware loop failed: {e}") from e

    def close(self):
        """Stop serving and end the harness."""
        try:
            self.stop()
        finally:
            self.harness.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --- measurements -------------------------------------------------------------------------------

@dataclass(frozen=True)
class StepTiming:
    """How long the firmware's control step takes, measured in simavr.

    The step is timed by the sketch's timing probe pin (high for the whole step, pin D6 in
    the reference pinout), cycle-exact, including the interrupts that hit it.

    Attributes
    ----------
    steps : int
        Control steps measured.
    mean_cycles, max_cycles : float, int
        Cycles per control step (16 per µs) in the measured span (closed loop, settled).
    worst_cycles : int
        The longest step of the whole run, arming and command handling included.
    freq_hz : int
        AVR clock (Hz).
    period_cycles : float
        Mean cycles between PING triggers (160 000 at 100 Hz).
    cpu_load : float
        Fraction of all cycles spent inside control steps (0 … 1).
    trigger_to_frame_cycles : float
        Mean cycles from the PING trigger to the first byte of that step's frame.
    maxus : int
        The firmware's own ``STAT maxus`` (µs, micros() resolution 4 µs).
    overruns : int
        The firmware's ``STAT ovr``.
    realtime_factor : float
        Simulated seconds per wall-clock second of the whole loop (AVR + plant + pipes).
    avr_realtime_factor : float
        The same for simavr alone (10 ms lockstep steps, plant held).

    Examples
    --------
    >>> t = StepTiming(100, 13400.0, 13700, 15000, 16_000_000, 160000.0, 0.084, 13600.0, 940, 0,
    ...                3.0, 5.0)
    >>> round(t.mean_ms, 3), t.within_goal
    (0.838, True)
    """

    steps: int
    mean_cycles: float
    max_cycles: int
    worst_cycles: int
    freq_hz: int
    period_cycles: float
    cpu_load: float
    trigger_to_frame_cycles: float
    maxus: int
    overruns: int
    realtime_factor: float
    avr_realtime_factor: float

    GOAL_US = 1000
    """The issue's goal: one control step in at most 1 ms."""

    @property
    def mean_ms(self):
        """Mean control step (ms)."""
        return 1e3 * self.mean_cycles / self.freq_hz

    @property
    def max_ms(self):
        """Longest control step (ms)."""
        return 1e3 * self.max_cycles / self.freq_hz

    @property
    def worst_ms(self):
        """Longest control step of the whole run (ms)."""
        return 1e3 * self.worst_cycles / self.freq_hz

    @property
    def within_goal(self):
        """Whether the longest step of the whole run is at most :attr:`GOAL_US`."""
        return self.worst_cycles <= self.GOAL_US * self.freq_hz / 1e6

    def summary(self):
        """A few lines for a log or a notebook (str)."""
        return (f"control step: {self.mean_cycles:.0f} cycles mean ({self.mean_ms:.3f} ms), "
                f"{self.max_cycles} max ({self.max_ms:.3f} ms) over {self.steps} settled steps; "
                f"worst of the run {self.worst_cycles} ({self.worst_ms:.3f} ms); "
                f"goal <= {self.GOAL_US / 1000:g} ms: {'met' if self.within_goal else 'MISSED'}\n"
                f"CPU load of the 100 Hz loop: {100 * self.cpu_load:.1f} % "
                f"(period {self.period_cycles:.0f} cycles); firmware STAT maxus={self.maxus} "
                f"ovr={self.overruns}\n"
                f"trigger to frame: {self.trigger_to_frame_cycles:.0f} cycles; simulation speed: "
                f"{self.realtime_factor:.2f}x real time in the loop, "
                f"{self.avr_realtime_factor:.2f}x for simavr alone")


def _design_lines(K, nbar, ref):
    return [P.gains_line(K), P.nbar_line(nbar), P.ref_line(ref)]


def default_gains():
    """K and Nbar of the report's second design: poles −6±6j, −20, −60 on the published model.

    Returns
    -------
    (numpy.ndarray, float)
        K (V/m, V·s/m, V/rad, V·s/rad) and Nbar (V/m).

    Examples
    --------
    >>> K, nbar = default_gains()
    >>> [round(float(k), 2) for k in K], round(nbar, 2)
    ([13.93, 3.25, 0.64, -0.01], 13.93)
    """
    from .. import design, model  # lazy: design pulls in python-control

    d = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])
    return np.asarray(d.K, dtype=float), float(d.Nbar)


def arm_closed_loop(fr, K=None, nbar=None, *, ref=0.0, tel=1, extra=()):
    """Configure and start closed-loop control on a scripted :class:`FirmwareRig`.

    Parameters
    ----------
    fr : FirmwareRig
    K : sequence of 4 float, optional
        Gains (default :func:`default_gains`).
    nbar : float, optional
        Reference gain (default K[0] with the default gains).
    ref : float
        Reference (m).
    tel : int
        Telemetry every ``tel``-th period.
    extra : sequence of str
        More command lines, sent before ``START`` (e.g. ``"LIM WDG 10000"``).

    Raises
    ------
    HarnessError
        A command was refused (the reply is in the message).

    Examples
    --------
    >>> with FirmwareRig(pty=False) as fr:             # doctest: +SKIP
    ...     arm_closed_loop(fr, ref=0.02, extra=["LIM WDG 10000"])
    ...     fr.advance(2.0)
    """
    if K is None:
        K, dn = default_gains()
        nbar = dn if nbar is None else nbar
    if nbar is None:
        raise ValueError("nbar = None is not allowed with explicit K; allowed: a float (V/m)")
    fr.wait_ready()
    for line in [*_design_lines(K, nbar, ref), *extra, "MODE CL", P.tel_line(tel), "START"]:
        reply = fr.command(line)
        if reply != "OK":
            raise HarnessError(f"{line!r} was refused: {reply}")


def measure_timing(elf=None, *, K=None, nbar=None, ref=0.02, seconds=2.0, seed=0):
    """Measure the control step in cycles, the loop's CPU load and the simulation speed.

    Runs the firmware closed-loop against the plant (telemetry every period, the worst
    case), lets it settle 0.5 s, then measures over ``seconds`` of simulated time.

    Parameters
    ----------
    elf : str or Path, optional
        Default the reference sketch.
    K, nbar : optional
        Gains (default :func:`default_gains`).
    ref : float
        Reference (m).
    seconds : float
        Measured span (s of simulated time), > 0.
    seed : int

    Returns
    -------
    StepTiming

    Raises
    ------
    ValueError
        ``seconds`` not > 0.
    HarnessError
        The sketch has no timing probe pin (no step was timed).

    Examples
    --------
    >>> print(measure_timing().summary())              # doctest: +SKIP
    control step: 13370 cycles mean (0.836 ms), 13717 max (0.857 ms) over 200 steps; ...
    """
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds = {seconds!r} is out of range; allowed: finite and > 0 (s)")
    with FirmwareRig(elf, seed=seed, pty=False, record=False) as fr:
        arm_closed_loop(fr, K, nbar, ref=ref, extra=("LIM WDG 10000", "LIM TH 1.5"))
        fr.advance(0.5)
        h = fr.harness
        q0 = h.query()
        h.zero()
        t0 = time.perf_counter()
        fr.advance(seconds)
        wall = time.perf_counter() - t0
        q = h.query()
        stat = P.parse_stat(fr.command("STAT"))
        t0 = time.perf_counter()   # simavr alone: 10 ms lockstep steps, inputs held
        n = max(1, round(seconds * 100))
        for _ in range(n):
            h.step(2400.0, 2903, 10_000)
        avr_wall = time.perf_counter() - t0
    if q["probe_n"] == 0:
        raise HarnessError("no control step was timed: the sketch has no timing probe pin "
                           "(pins.h BBLAB_PIN_PROBE, held high during the step)")
    return StepTiming(
        steps=q["probe_n"], mean_cycles=q["probe_sum"] / q["probe_n"], max_cycles=q["probe_max"],
        worst_cycles=max(q0["probe_max"], q["probe_max"]), freq_hz=q["freq"], period_cycles=q["period_sum"] / max(1, q["period_n"]),
        cpu_load=q["probe_sum"] / q["since_z"],
        trigger_to_frame_cycles=q["trigtx_sum"] / max(1, q["trigtx_n"]),
        maxus=stat["maxus"], overruns=stat["ovr"], realtime_factor=seconds / wall,
        avr_realtime_factor=n * 0.01 / avr_wall)


# --- serving ------------------------------------------------------------------------------------

def serve(elf, *, seed=0, speedup=None, print_fn=print, duration_s=None, pins=None):
    """``bblab rig serve --firmware ELF``: serve the real firmware, against the plant, on a pty.

    Builds the harness if needed, starts the firmware in lockstep with the simulated plant
    and prints the pty to connect to (``bblab.rig.Rig.connect(path)``, or any serial
    terminal at 115200 baud). Opening the pty resets the simulated Uno, as the DTR
    auto-reset does, so the host sees ``READY``. Runs until Ctrl-C (or ``duration_s``).

    Parameters
    ----------
    elf : str or Path
        The sketch's ``.elf`` (``make -C firmware SKETCH=...``).
    seed : int
        Sensor-noise seed.
    speedup : float, optional
        Simulated seconds per wall-clock second; None = real time.
    print_fn : callable
        Where the lines go (the first is the pty path alone).
    duration_s : float, optional
        Stop after this long (wall-clock s); None = until Ctrl-C.
    pins : dict, optional
        Harness pin options (default: the reference sketch's ``pins.h``).

    Returns
    -------
    int
        Exit code: 0, 1 when the loop failed, 2 for bad input or a missing tool.

    Examples
    --------
    >>> serve("firmware/build/bblab_rig.elf")          # doctest: +SKIP
    /dev/pts/4
    firmware in the loop: bblab_rig.elf in simavr (16 MHz ATmega328P) against the simulated ...
    """
    if elf is None or not Path(elf).is_file():
        print_fn(f"error: firmware = {str(elf)!r} is not a file; build one with "
                 "`make -C firmware` (firmware/build/bblab_rig.elf)")
        return 2
    try:
        fr = FirmwareRig(elf, seed=seed, pins=pins, record=False)
    except FilUnavailable as e:
        print_fn(f"error: {e}")
        return 2
    except (HarnessError, ValueError) as e:
        print_fn(f"error: {e}")
        return 2
    with fr:
        try:
            fr.start(speedup)
        except ValueError as e:
            print_fn(f"error: {e}")
            return 2
        print_fn(fr.port)
        print_fn(f"firmware in the loop: {Path(elf).name} in simavr (16 MHz ATmega328P) against the "
                 f"simulated plant, {'real time' if speedup is None else f'x{speedup:g}'}; "
                 "opening the port resets the board; Ctrl-C stops")
        t_end = None if duration_s is None else time.monotonic() + float(duration_s)
        warned = False
        try:
            while t_end is None or time.monotonic() < t_end:
                time.sleep(0.1)
                if fr.error is not None:
                    break
                if not warned and fr.lag_s > 0.25:
                    warned = True
                    print_fn(f"warning: the simulation runs behind real time ({fr.lag_s:.2f} s)")
        except KeyboardInterrupt:
            pass
        try:
            fr.stop()
        except HarnessError as e:
            print_fn(f"error: {e}")
            return 1
    return 0
