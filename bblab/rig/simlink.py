# rig/simlink.py - transports to a simulated board: an in-process serial port, a TCP socket, a pty
"""The ways to talk to a simulated board over its real protocol bytes.

The transports take a *board*: an object that runs one control period at a time and holds
what it sent. :class:`~bblab.rig.simrig.SimRig` (the firmware's Python port against the
plant) and :class:`~bblab.rig.fil_link.FilBoard` (the compiled firmware in simavr against the
plant) are boards; this module imports neither. A board has

* ``power_on()`` (reset; the ``READY`` banner follows, at once or after its boot),
  ``power_off()``, ``advance()`` (one 10 ms control period), ``receive(data)`` (host bytes at
  the current board time), ``take(n)`` (up to ``n`` bytes of its output);
* ``outbox`` (bytes sent, not read yet), ``now_us`` (board time since power-on, µs),
  ``powered``, ``disconnected`` (its link dropped: fault injection);
* ``owes_output``: whether running it on would bring output the host is waiting for
  (telemetry is on, a reply is due, the banner is due). Lockstep runs the board only then.

The transports:

* :class:`SimSerial`: in-process, a pyserial-like object; ``Rig.connect("sim")`` and
  ``Rig.connect("fil")`` use it. In **lockstep** mode (the default) board time advances
  only while the host reads, has read everything, and the board owes output, so a seeded
  session is bit-for-bit repeatable whatever the host's speed, and runs as fast as the host
  reads; the client then measures its timeouts on the board's clock (:meth:`SimSerial.clock`).
  Otherwise it is paced in real time (``speedup``).
* :class:`SimServer`: a TCP server thread at ``socket://127.0.0.1:PORT`` (every OS), or on
  POSIX a pty (``os.openpty``), paced in real time × ``speedup``. Opening a connection
  (or the pty) powers the rig on, as the Uno's DTR auto-reset does, so it prints ``READY``.
* ``bblab rig serve`` runs a :class:`SimServer` from the command line.

Lockstep needs to know when the host reads, which only the in-process transport can; over
a socket or a pty the rig runs in (scaled) real time.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import select
import socket
import struct
import threading
import time

import serial

from .link import PERIOD_S, PERIOD_US

try:  # POSIX only: the pty server
    import fcntl
    import termios
except ImportError:  # pragma: no cover - Windows
    fcntl = termios = None

__all__ = ["LOCKSTEP_MAX_PERIODS", "SimSerial", "SimServer"]

_REOPEN = object()          # a host (re)opened the pty
_TIOCPKT_FLUSHREAD = 0x01
LOCKSTEP_MAX_PERIODS = 100
"""Most control periods (1 s of board time) one lockstep read runs the board to find output."""


def _check_speedup(speedup):
    if not (speedup > 0 and math.isfinite(speedup)):
        raise ValueError(f"speedup = {speedup!r} is out of range; allowed: finite and > 0")


class SimSerial:
    """An in-process serial port to a simulated board (the pyserial calls the client uses).

    Parameters
    ----------
    rig : bblab.rig.simrig.SimRig or bblab.rig.fil_link.FilBoard
        The board (see the module docstring); it is powered on now.
    lockstep : bool
        True: the board runs only inside :meth:`read`, while nothing is waiting to be read
        and it owes output (at most :data:`LOCKSTEP_MAX_PERIODS` periods per read):
        deterministic, as fast as the host reads. False: real time × ``speedup``.
    speedup : float
        Board seconds per wall second when not in lockstep.
    timeout : float
        Read timeout (wall s), as pyserial's: how long a read waits when the board owes
        nothing (the host may write meanwhile).
    close_board : bool
        :meth:`close` also calls the board's ``close()`` (a board made for this port).

    Examples
    --------
    >>> from bblab.rig.simrig import SimRig
    >>> port = SimSerial(SimRig(), timeout=0.01)
    >>> port.readline()
    b'READY proto=1 fw=1.1.0 minor=2 sim=port\\n'
    >>> port.write(b"VER\\n"); port.readline()
    4
    b'VER proto=1 fw=1.1.0 minor=2 sim=port\\n'
    >>> port.quiet, port.clock()
    (True, 0.0)
    """

    def __init__(self, rig, *, lockstep=True, speedup=1.0, timeout=0.1, close_board=False):
        _check_speedup(speedup)
        self.rig = rig
        self._close_board = bool(close_board)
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
    def clock(self):
        """Board time since power-on (s): in lockstep, the clock the host's timeouts use."""
        return self.rig.now_us * 1e-6

    @property
    def quiet(self):
        """In lockstep: nothing to read and nothing owed, so nothing comes until the host
        writes (a host waiting for output now waits forever: it should give up)."""
        return (self.lockstep and not self.rig.outbox
                and not (self.rig.owes_output and self.rig.powered and not self.rig.disconnected))

    def _catch_up(self):
        if self.lockstep:
            return
        target_us = (time.perf_counter() - self._wall0) * self.speedup * 1e6
        n = 0
        while self.rig.now_us + PERIOD_US <= target_us and n < 1000 and not self.rig.disconnected:
            self.rig.advance()
            n += 1

    def _lockstep(self):
        """Run the board until it has output, while it owes some (at most 1 s of board time)."""
        rig = self.rig
        n = 0
        while (not rig.outbox and rig.owes_output and rig.powered and not rig.disconnected
               and n < LOCKSTEP_MAX_PERIODS):
            rig.advance()
            n += 1

    def _check(self, reading=False):
        if not self.is_open:
            raise serial.PortNotOpenError()
        # a read gets what the rig sent before the link dropped, then the error
        if self.rig.disconnected and not (reading and self.rig.outbox):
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
        """Up to ``size`` bytes: what is ready, else (lockstep) what running the board brings
        while it owes output, else wait up to ``timeout`` (wall s) for the host to write. May
        return fewer bytes than asked for."""
        deadline = None if self.timeout is None else time.perf_counter() + self.timeout
        with self._cond:
            while True:
                self._check(reading=True)
                self._catch_up()
                if not self.rig.outbox and self.lockstep:
                    self._lockstep()
                    self._check(reading=True)
                if self.rig.outbox:
                    return self.rig.take(size)
                if self.lockstep and self.rig.owes_output:
                    return b""              # 1 s of board time without output: ask again
                wait = 0.05 if self.lockstep else PERIOD_S / self.speedup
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
        """Close the port (the board powers off)."""
        with self._cond:
            if self.is_open:
                self.is_open = False
                self.rig.power_off()
                if self._close_board:
                    self.rig.close()
            self._cond.notify_all()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class SimServer:
    """Serve a simulated rig on ``socket://127.0.0.1:PORT`` or a pty, in a thread.

    Each connection (each opening of the pty) powers the rig on afresh, as an Uno's DTR
    auto-reset does, so the host reads ``READY``. Board time runs at ``speedup`` × real
    time. When the rig's link drops (fault ``disconnect_after=N`` frames, or
    ``disconnect=T`` board seconds after power-on) the server first sends what the rig put
    on the wire before, then hangs up: over TCP a clean end of stream (the host reads every
    byte, then EOF, never a reset), on a pty it stops answering.

    Parameters
    ----------
    rig : bblab.rig.simrig.SimRig
        The board to serve.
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
    >>> from bblab.rig.simrig import SimRig
    >>> with SimServer(SimRig(), speedup=10) as srv:
    ...     port = serial.serial_for_url(srv.url, timeout=2)
    ...     ready = port.readline()
    ...     port.close()
    >>> ready
    b'READY proto=1 fw=1.1.0 minor=2 sim=port\\n'
    """

    def __init__(self, rig, *, speedup=1.0, pty=False, host="127.0.0.1", port=0, boot_s=0.2):
        _check_speedup(speedup)
        self.rig = rig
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
        # decide the simulation engine now, before anyone knows the URL (importing numba and
        # loading its cached kernel take about a second of CPU): else the first command a
        # client sends would be answered that much late, past its reply timeout
        from ..simulate import kernel

        kernel.enabled()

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

        return fd, self._pty_read, send, None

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

        def hang_up():
            # end of stream after the last byte; then read (and drop) what the host still
            # sends until it closes, so closing never resets a connection with unread data
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_WR)
                deadline = time.perf_counter() + 2.0
                while not self._stop.is_set() and (left := deadline - time.perf_counter()) > 0:
                    r, _, _ = select.select([conn], [], [], min(left, 0.05))
                    if r and recv() == b"":
                        break

        return conn, recv, send, hang_up

    def _session(self, io):
        fileno, recv, send, hang_up = io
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
            while rig.now_us + PERIOD_US <= board_us and n < 1000 and not rig.disconnected:
                rig.advance()
                n += 1
            if rig.outbox:
                sent = send(bytes(rig.outbox[:4096]))
                if sent < 0:
                    break
                del rig.outbox[:sent]
            if rig.disconnected and not rig.outbox:
                if hang_up is not None:
                    hang_up()
                break
            next_wall = wall0 + (rig.now_us + PERIOD_US) / (self.speedup * 1e6)
            wait = max(0.0, min(0.05, next_wall - time.perf_counter()))
            r, _, _ = select.select([fileno], [], [], 0 if rig.outbox else wait)
            if r:
                data = recv()
                if data is _REOPEN:
                    rig.power_off()
                    return "reopen"
                if data == b"":
                    break
                if data:
                    rig.receive(data)
        rig.power_off()
        return "closed"
