# rig/simrig.py - the simulated rig: the firmware port against the simulated plant, on a serial URL
"""A simulated rig that speaks the real protocol bytes.

:class:`SimRig` is the rig without any I/O: the firmware core port
(:class:`bblab.rig.firmware.Core`) driving :class:`bblab.simulate.Plant` through the
sensors of :mod:`bblab.sensors` (SCA100T tilt sensor on a 10-bit ADC, PING echo in µs,
one period late as on the Uno), with seeded sensor noise and fault injection
(:class:`Faults`). The firmware advances 10 ms per control period together with the plant.

Three ways to talk to it:

* :class:`SimSerial`: in-process, a pyserial-like object; ``Rig.connect("sim")`` uses it.
  In **lockstep** mode (the default) board time advances only when the host reads and
  telemetry is on, one period per read, so a seeded session is deterministic and runs as
  fast as the host can read; otherwise it is paced in real time (``speedup``).
* :class:`SimServer`: a TCP server thread at ``socket://127.0.0.1:PORT`` (every OS), or on
  POSIX a pty (``os.openpty``), paced in real time × ``speedup``. Opening a connection
  (or the pty) powers the rig on, as the Uno's DTR auto-reset does, so it prints ``READY``.
* ``bblab rig serve`` runs a :class:`SimServer` from the command line.

Lockstep needs to know when the host reads, which only the in-process transport can; over
a socket or a pty the rig runs in (scaled) real time.
"""

from __future__ import annotations

import errno
import math
import os
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass

import numpy as np
import serial

from .. import blocks as _blocks
from .. import sensors as _sensors
from .. import simulate as _simulate
from . import protocol as P
from .firmware import Core

try:  # POSIX only: the pty server
    import fcntl
    import termios
except ImportError:  # pragma: no cover - Windows
    fcntl = termios = None

__all__ = ["NOISE_THETA_RAD", "NOISE_X_M", "Faults", "SimRig", "SimSerial", "SimServer"]

NOISE_X_M = 0.2e-3
"""Default PING position noise, standard deviation (m)."""
NOISE_THETA_RAD = 0.5e-3
"""Default tilt-sensor angle noise, standard deviation (rad), before the ADC."""
_REOPEN = object()          # a host (re)opened the pty
_TIOCPKT_FLUSHREAD = 0x01
_OUTBOX_CAP = 1 << 18      # bytes kept for a host that does not read (a UART would drop them)


@dataclass(frozen=True)
class Faults:
    """Faults the simulated link injects.

    Parameters
    ----------
    drop : float
        Probability that a telemetry frame is lost on the way (0 … 1).
    corrupt : float
        Probability that one byte of a frame (between ``T`` and ``\\n``) is changed.
    disconnect_s : float or None
        Board time after power-on at which the rig disconnects (s), or never.

    Examples
    --------
    >>> Faults.parse("drop=0.1,corrupt=0.05,disconnect=2.5")
    Faults(drop=0.1, corrupt=0.05, disconnect_s=2.5)
    """

    drop: float = 0.0
    corrupt: float = 0.0
    disconnect_s: float | None = None

    def __post_init__(self):
        for name in ("drop", "corrupt"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"faults.{name} = {v!r} is out of range; allowed: 0 … 1 (probability)")
        if self.disconnect_s is not None and not (self.disconnect_s > 0 and math.isfinite(self.disconnect_s)):
            raise ValueError(f"faults.disconnect = {self.disconnect_s!r} is out of range; "
                             "allowed: finite and > 0 (s)")

    @classmethod
    def parse(cls, text):
        """Parse ``"drop=P,corrupt=P,disconnect=T"`` (any subset, any order; '' = none).

        Raises
        ------
        ValueError
            An unknown key or a value that is not a number.
        """
        kw = {}
        for item in filter(None, (s.strip() for s in (text or "").split(","))):
            key, sep, val = item.partition("=")
            names = {"drop": "drop", "corrupt": "corrupt", "disconnect": "disconnect_s"}
            if not sep or key not in names:
                raise ValueError(f"fault {item!r} is not allowed; allowed: drop=P, corrupt=P, "
                                 "disconnect=T")
            try:
                kw[names[key]] = float(val)
            except ValueError:
                raise ValueError(f"fault {key} = {val!r} is not a number") from None
        return cls(**kw)

    def to_dict(self):
        """The faults as a plain dict."""
        return {"drop": self.drop, "corrupt": self.corrupt, "disconnect_s": self.disconnect_s}


class SimRig:
    """The firmware port, the plant and the sensors, advanced one control period at a time.

    Parameters
    ----------
    params : Params or str, optional
        Plant parameters (default the report's).
    variant : {"published", "corrected"}
        Plant model variant.
    x0 : array_like, shape (4,), optional
        State at power-on (default at rest at the centre).
    seed : int
        Seed of the sensor noise and of the injected faults.
    noise_x_m, noise_theta_rad : float
        Sensor noise standard deviations (m, rad).
    faults : Faults or str, optional
    plant_options : dict, optional
        Keyword arguments of :class:`bblab.simulate.Plant` (``nonlinear``, ``friction``,
        ``backlash``, ``load``, ``substep_s``, ``centripetal``). The published variant
        leaves the x·θ̇² term out unless asked (its θ is the motor-shaft angle, so the term
        would be 187.68² too large; as :mod:`bblab.fit` does).
    deadzone_V : float
        Motor deadzone (V): the shaft does not turn below it (:func:`bblab.blocks.deadzone`).
    supply_V : float
        Motor supply (V): the motor sees ±duty/255 of it, the PWM the firmware drives.
    tilt, ping : bblab.sensors.TiltSensor, bblab.sensors.Ping, optional
        The sensors (default: the report's, 2.4 V level, PING 0.5 m from the centre).

    Examples
    --------
    >>> rig = SimRig(seed=1)
    >>> rig.power_on() == rig.take() == b"READY proto=1 fw=1.0.0\\n"
    True
    >>> rig.receive(b"TEL 1\\n"); rig.advance(); rig.take()[:4]
    b'OK\\nT'
    """

    def __init__(self, params=None, variant="published", *, x0=None, seed=0, noise_x_m=NOISE_X_M,
                 noise_theta_rad=NOISE_THETA_RAD, faults=None, plant_options=None, tilt=None,
                 ping=None, deadzone_V=0.0, supply_V=12.0):
        for name, v in (("noise_x_m", noise_x_m), ("noise_theta_rad", noise_theta_rad)):
            if not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"{name} = {v!r} is out of range; allowed: finite and >= 0")
        self.faults = Faults.parse(faults) if isinstance(faults, str) else (faults or Faults())
        self.seed = int(seed)
        self.noise_x_m, self.noise_theta_rad = float(noise_x_m), float(noise_theta_rad)
        self.x0 = np.zeros(4) if x0 is None else np.asarray(x0, dtype=float).reshape(4)
        self.plant_options = dict(plant_options or {})
        if variant == "published":
            self.plant_options.setdefault("centripetal", False)
        if not (deadzone_V >= 0 and math.isfinite(deadzone_V)):
            raise ValueError(f"deadzone_V = {deadzone_V!r} is out of range; allowed: finite and >= 0 (V)")
        if not (supply_V > 0 and math.isfinite(supply_V)):
            raise ValueError(f"supply_V = {supply_V!r} is out of range; allowed: finite and > 0 (V)")
        self.deadzone_V, self.supply_V = float(deadzone_V), float(supply_V)
        self.params, self.variant = params, variant
        self.plant = _simulate.Plant(params, variant, **self.plant_options)
        self.tilt = tilt or _sensors.TiltSensor()
        self.ping = ping or _sensors.Ping()
        self.core = Core()
        self.outbox = bytearray()
        self.powered = False
        self.disconnected = False
        self.now_us = 0
        self.steps = 0
        self.dropped = self.corrupted = 0

    def config(self):
        """The settings of this simulated rig as a JSON-ready dict."""
        return {"seed": self.seed, "variant": self.variant, "x0": self.x0.tolist(),
                "noise_x_m": self.noise_x_m, "noise_theta_rad": self.noise_theta_rad,
                "deadzone_V": self.deadzone_V, "supply_V": self.supply_V,
                "faults": self.faults.to_dict(),
                "plant_options": {k: str(v) for k, v in self.plant_options.items()},
                "params": getattr(self.params, "name", self.params) or "published"}

    # -- power and bytes ---------------------------------------------------------------------
    def power_on(self):
        """Reset everything (plant at ``x0``, firmware defaults, seeded RNGs); return ``READY``."""
        noise_seq, fault_seq = np.random.SeedSequence(self.seed).spawn(2)
        self._noise = np.random.default_rng(noise_seq)
        self._fault = np.random.default_rng(fault_seq)
        self.plant.reset(self.x0)
        self.outbox.clear()
        self.now_us = 0
        self.steps = 0
        self.dropped = self.corrupted = 0
        self.disconnected = False
        self.powered = True
        ready = self.core.reset()
        self._echo = self._measure_echo(self.plant.state)   # the PING has been pinging since reset
        self._emit(ready)
        return ready

    def _emit(self, data):
        if len(self.outbox) + len(data) <= _OUTBOX_CAP:
            self.outbox += data

    def take(self, n=None):
        """Remove and return up to ``n`` bytes (all when None) of the rig's output."""
        n = len(self.outbox) if n is None else min(n, len(self.outbox))
        out = bytes(self.outbox[:n])
        del self.outbox[:n]
        return out

    def receive(self, data):
        """Host → rig bytes, handled at the current board time; replies go to :attr:`outbox`."""
        if self.powered and not self.disconnected:
            self._emit(self.core.receive(data, self.now_us))

    # -- sensors -----------------------------------------------------------------------------
    def _measure_echo(self, state):
        if self.plant.off_beam:
            return 0
        x = float(state[0]) + (self._noise.normal(0.0, self.noise_x_m) if self.noise_x_m else 0.0)
        echo = int(self.ping.echo_us(x))
        return echo if echo < P.PERIOD_US else 0     # an echo longer than a period is missed

    def _measure_adc(self, state):
        th = float(state[2]) + (self._noise.normal(0.0, self.noise_theta_rad)
                                if self.noise_theta_rad else 0.0)
        return int(self.tilt.counts(th))

    # -- one control period ------------------------------------------------------------------
    @property
    def telemetry_on(self):
        """Whether the firmware is sending telemetry (``TEL`` ≥ 1)."""
        return self.core.s.tel_n > 0

    def advance(self, step_us=None):
        """Run one control period: sensors → firmware step → plant for 10 ms.

        Parameters
        ----------
        step_us : int, optional
            Computation time to report to the firmware (µs, for ``STAT maxus`` and overruns);
            default: the wall-clock time the port's step took, capped below one period.
        """
        if not self.powered or self.disconnected:
            return
        fd = self.faults
        if fd.disconnect_s is not None and self.now_us >= fd.disconnect_s * 1e6:
            self.disconnected = True
            return
        t0 = time.perf_counter()
        state = self.plant.state
        adc = self._measure_adc(state)
        echo, self._echo = self._echo, self._measure_echo(state)   # used one period late
        core = self.core
        if core.due(self.now_us):
            out = core.step(self.now_us, adc, echo)
            if out.frame is not None:
                core.frame_sent()
                frame = out.frame
                if fd.drop and self._fault.random() < fd.drop:
                    self.dropped += 1
                    frame = None
                elif fd.corrupt and self._fault.random() < fd.corrupt:
                    self.corrupted += 1
                    b = bytearray(frame)
                    i = int(self._fault.integers(1, len(b) - 1))    # not 'T', not '\n'
                    others = [c for c in range(256) if c not in (b[i], 0x0A)]
                    b[i] = others[int(self._fault.integers(len(others)))]
                    frame = bytes(b)
                if frame is not None:
                    self._emit(frame)
            # the motor sees the PWM: ±duty/255 of the supply, less its deadzone
            u = (-1.0 if out.reverse else 1.0) * out.duty * self.supply_V / 255.0
            if self.deadzone_V:
                u = float(_blocks.deadzone(u, self.deadzone_V))
            if step_us is None:
                step_us = min(P.PERIOD_US - 1, int((time.perf_counter() - t0) * 1e6))
            core.step_done(step_us)
        else:  # pragma: no cover - the sim calls exactly on schedule
            u = 0.0
        self.plant.step(u, P.PERIOD_S)
        self.now_us += P.PERIOD_US
        self.steps += 1


class SimSerial:
    """An in-process serial port to a :class:`SimRig` (the pyserial calls the client uses).

    Parameters
    ----------
    rig : SimRig
    lockstep : bool
        True: board time advances one period per read while telemetry is on and nothing
        is waiting to be read (deterministic, as fast as the host reads). False: real
        time × ``speedup``.
    speedup : float
        Board seconds per wall second when not in lockstep.
    timeout : float
        Read timeout (s), as pyserial's.

    Examples
    --------
    >>> port = SimSerial(SimRig(), timeout=0.01)
    >>> port.readline()
    b'READY proto=1 fw=1.0.0\\n'
    >>> port.write(b"VER\\n"); port.readline()
    4
    b'VER proto=1 fw=1.0.0\\n'
    """

    def __init__(self, rig, *, lockstep=True, speedup=1.0, timeout=0.1):
        if not (speedup > 0 and math.isfinite(speedup)):
            raise ValueError(f"speedup = {speedup!r} is out of range; allowed: finite and > 0")
        self.rig = rig
        self.lockstep = bool(lockstep)
        self.speedup = float(speedup)
        self.timeout = timeout
        self.port = "sim"
        self.name = "sim"
        self.returns_partial = True     # read(n) returns what is there, without waiting for n
        self._cond = threading.Condition()
        self.is_open = True
        self._wall0 = time.perf_counter()
        rig.power_on()

    # -- time ------------------------------------------------------------------------------
    def _catch_up(self):
        if self.lockstep:
            return
        target_us = (time.perf_counter() - self._wall0) * self.speedup * 1e6
        n = 0
        while self.rig.now_us + P.PERIOD_US <= target_us and n < 1000 and not self.rig.disconnected:
            self.rig.advance()
            n += 1

    def _check(self):
        if not self.is_open:
            raise serial.PortNotOpenError()
        if self.rig.disconnected:
            raise serial.SerialException("simulated rig disconnected (fault injection)")

    # -- pyserial API ------------------------------------------------------------------------
    @property
    def in_waiting(self):
        """Bytes ready to read."""
        with self._cond:
            self._check()
            self._catch_up()
            return len(self.rig.outbox)

    def read(self, size=1):
        """Up to ``size`` bytes: what is ready, else what one period brings (lockstep), else
        wait up to ``timeout`` (s). May return fewer bytes than asked for."""
        deadline = None if self.timeout is None else time.perf_counter() + self.timeout
        with self._cond:
            while True:
                self._check()
                self._catch_up()
                if not self.rig.outbox and self.lockstep and self.rig.telemetry_on:
                    for _ in range(max(1, self.rig.core.s.tel_n)):
                        self.rig.advance()
                        if self.rig.outbox or self.rig.disconnected:
                            break
                    self._check()
                if self.rig.outbox:
                    return self.rig.take(size)
                wait = 0.05 if self.lockstep else P.PERIOD_S / self.speedup
                if deadline is not None:
                    left = deadline - time.perf_counter()
                    if left <= 0:
                        return b""
                    wait = min(wait, left)
                self._cond.wait(wait)

    def readline(self):
        """Read up to and including ``\\n`` (or until the timeout)."""
        out = bytearray()
        while not out.endswith(b"\n"):
            b = self.read(1)
            if not b:
                break
            out += b
        return bytes(out)

    def write(self, data):
        """Send bytes to the rig (handled at once, at the current board time)."""
        data = bytes(data)
        with self._cond:
            self._check()
            self._catch_up()
            self.rig.receive(data)
            self._cond.notify_all()
        return len(data)

    def flush(self):
        """Nothing to flush: writes are handled at once."""

    def reset_input_buffer(self):
        """Discard the rig's output not read yet."""
        with self._cond:
            self.rig.outbox.clear()

    def close(self):
        """Close the port (the simulated rig powers off)."""
        with self._cond:
            self.is_open = False
            self.rig.powered = False
            self._cond.notify_all()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class SimServer:
    """Serve a simulated rig on ``socket://127.0.0.1:PORT`` or a pty, in a thread.

    Each connection (each opening of the pty) powers the rig on afresh, as an Uno's DTR
    auto-reset does, so the host reads ``READY``. Board time runs at ``speedup`` × real
    time; a fault ``disconnect=T`` closes the connection T board-seconds after power-on.

    Parameters
    ----------
    rig : SimRig, optional
        Default ``SimRig()``.
    speedup : float
        Board seconds per wall second.
    pty : bool
        Serve on a pseudo-terminal (POSIX) instead of TCP.
    host : str
        TCP address (default loopback only).
    port : int
        TCP port (0: any free port).
    boot_s : float
        Wall seconds between the host opening the port and ``READY`` (the Uno's bootloader
        takes about a second; pyserial discards what arrives while it opens a port, so a
        rig that answered at once would lose its ``READY``). Bytes sent meanwhile are lost,
        as the bootloader loses them.

    Examples
    --------
    >>> import serial
    >>> with SimServer(speedup=10) as srv:
    ...     port = serial.serial_for_url(srv.url, timeout=2)
    ...     ready = port.readline()
    ...     port.close()
    >>> ready
    b'READY proto=1 fw=1.0.0\\n'
    """

    def __init__(self, rig=None, *, speedup=1.0, pty=False, host="127.0.0.1", port=0, boot_s=0.2):
        if not (speedup > 0 and math.isfinite(speedup)):
            raise ValueError(f"speedup = {speedup!r} is out of range; allowed: finite and > 0")
        self.rig = rig or SimRig()
        self.speedup = float(speedup)
        self.use_pty = bool(pty)
        self.boot_s = float(boot_s)
        self._stop = threading.Event()
        self.connections = 0
        if self.use_pty:
            if os.name != "posix":
                raise ValueError("pty = True is not available on this OS; use the socket:// URL")
            self._master, slave = os.openpty()
            self.pty_path = os.ttyname(slave)
            os.close(slave)   # the master reads EIO while no one has the pty open
            os.set_blocking(self._master, False)
            self._packet = self._pty_packet_mode()
            self.url = self.pty_path
        else:
            self._listener = socket.create_server((host, port))
            self._listener.settimeout(0.1)
            self.url = "socket://{}:{}".format(*self._listener.getsockname()[:2])
        self._thread = threading.Thread(target=self._run, name="bblab-simrig", daemon=True)

    def start(self):
        """Start serving; returns self."""
        self._thread.start()
        return self

    def stop(self):
        """Stop serving and close the listening socket or the pty."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        if self.use_pty:
            os.close(self._master)
        else:
            self._listener.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def serve_forever(self):
        """Serve in the calling thread until :meth:`stop` or KeyboardInterrupt."""
        self._run()

    # -- the loop ----------------------------------------------------------------------------
    def _run(self):
        reopened = False
        while not self._stop.is_set():
            if self.use_pty:
                if reopened or self._pty_opened():
                    reopened = self._session(self._pty_io()) == "reopen"
            else:
                try:
                    conn, _ = self._listener.accept()
                except TimeoutError:
                    continue
                except OSError:
                    return
                conn.setblocking(False)
                # one small frame per period: Nagle would hold each back for the host's ACK
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                with conn:
                    self._session(self._socket_io(conn))

    # -- pty: a host opening the slave is seen as a flush (pyserial's open flushes the input
    # queue, which packet mode reports to the master); a close as EIO on the master.
    def _pty_packet_mode(self):
        req = getattr(termios, "TIOCPKT", None) if termios is not None else None
        if req is None:  # pragma: no cover - platforms without packet mode
            return False
        try:
            fcntl.ioctl(self._master, req, struct.pack("i", 1))
            return True
        except OSError:  # pragma: no cover
            return False

    def _pty_read(self):
        """One read of the master: bytes, b"" (closed), None (nothing), or _REOPEN."""
        try:
            data = os.read(self._master, 4096)
        except BlockingIOError:
            return None
        except OSError as e:
            if e.errno == errno.EIO:
                return b""
            raise
        if not self._packet:
            return data
        if data[:1] == b"\x00":
            return data[1:] or None
        return _REOPEN if data[0] & _TIOCPKT_FLUSHREAD else None

    def _pty_opened(self):
        r, _, _ = select.select([self._master], [], [], 0.05)
        if not r:
            return not self._packet   # without packet mode: no EIO means someone opened it
        got = self._pty_read()
        if got == b"":
            time.sleep(0.05)          # nobody has the pty open
            return False
        return got is not None

    def _pty_io(self):
        fd = self._master

        def send(data):
            try:
                return os.write(fd, data)
            except (BlockingIOError, InterruptedError):
                return 0
            except OSError as e:
                if e.errno == errno.EIO:
                    return -1
                raise

        return fd, self._pty_read, send

    def _socket_io(self, conn):
        def recv():
            try:
                return conn.recv(4096)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:
                return b""

        def send(data):
            try:
                return conn.send(data)
            except (BlockingIOError, InterruptedError):
                return 0
            except OSError:
                return -1

        return conn, recv, send

    def _session(self, io):
        fileno, recv, send = io
        rig = self.rig
        boot_end = time.perf_counter() + self.boot_s
        while not self._stop.is_set() and (left := boot_end - time.perf_counter()) > 0:
            r, _, _ = select.select([fileno], [], [], left)
            if r and recv() == b"":       # the bootloader drops what arrives; a close ends it
                return "closed"
        rig.power_on()
        self.connections += 1
        wall0 = time.perf_counter()
        while not self._stop.is_set():
            board_us = (time.perf_counter() - wall0) * self.speedup * 1e6
            n = 0
            while rig.now_us + P.PERIOD_US <= board_us and n < 1000:
                rig.advance()
                n += 1
            if rig.disconnected:
                break
            if rig.outbox:
                sent = send(bytes(rig.outbox[:4096]))
                if sent < 0:
                    break
                del rig.outbox[:sent]
            next_wall = wall0 + (rig.now_us + P.PERIOD_US) / (self.speedup * 1e6)
            wait = max(0.0, min(0.05, next_wall - time.perf_counter()))
            r, _, _ = select.select([fileno], [], [], 0 if rig.outbox else wait)
            if r:
                data = recv()
                if data is _REOPEN:
                    rig.powered = False
                    return "reopen"
                if data == b"":
                    break
                if data:
                    rig.receive(data)
        rig.powered = False
        return "closed"
