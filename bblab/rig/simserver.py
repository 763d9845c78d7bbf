# rig/simserver.py - serve a simulated board to another process: TCP socket or pty, lockstep on a pty
"""A simulated board served to a host in another thread or process, over its real bytes.

:class:`SimServer` serves a board (see :mod:`bblab.rig.simlink` for the board interface) at
``socket://127.0.0.1:PORT`` (every OS) or on a POSIX pty (``os.openpty``); ``bblab rig
serve`` runs one. Opening a connection (or the pty) powers the rig on, as the Uno's DTR
auto-reset does, so it prints ``READY``.

Pacing:

* **On a pty, lockstep** (the default there): the board runs a control period only when
  its host has read everything it sent (the pty's input queue is empty, ``FIONREAD``), the
  board owes output (telemetry is on) and the pace allows (at most ``speedup`` × real time).
  So board time stands still while the host thinks, a slow or starved host slows the board
  instead of falling behind it, and a host's command lands within a period of the frame it
  answers, whatever the machine's load (the in-process :class:`~bblab.rig.simlink.SimSerial`
  is exact to the period; a separate process cannot be). When the firmware's watchdog is
  about to stop the motor for want of a host message, the board waits for one, at most
  :data:`~bblab.rig.link.WATCHDOG_GRACE_S` of wall time, once per silence: a slow host does
  not trip it, a host that stopped talking does.
* **Over TCP, or** ``lockstep=False``: real time × ``speedup``. The server cannot see what
  a host has read from a socket, so the board runs on regardless, as a rig does.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import struct
import threading
import time

from .link import PERIOD_S, WATCHDOG_GRACE_S, check_speedup

try:  # POSIX only: the pty server
    import fcntl
    import termios
except ImportError:  # pragma: no cover - Windows
    fcntl = termios = None

__all__ = ["SimServer"]

_REOPEN = object()          # a host (re)opened the pty
_TIOCPKT_FLUSHREAD = 0x01
_POLL_S = 0.0005            # lockstep: how often a board held for its host looks again (wall s)


class SimServer:
    """Serve a simulated rig on ``socket://127.0.0.1:PORT`` or a pty, in a thread.

    Each connection (each opening of the pty) powers the rig on afresh, as an Uno's DTR
    auto-reset does, so the host reads ``READY``. When the rig's link drops (fault
    ``disconnect_after=N`` frames, or ``disconnect=T`` board seconds after power-on) the
    server first sends what the rig put on the wire before, then hangs up: over TCP a clean
    end of stream (the host reads every byte, then EOF, never a reset), on a pty it stops
    answering.

    Parameters
    ----------
    rig : bblab.rig.simrig.SimRig
        The board to serve.
    speedup : float
        Board seconds per wall second (in lockstep: at most).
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
    lockstep : bool, optional
        Run the board only while its host has read everything and it owes output (see the
        module docstring). Default: True on a pty, False over TCP (which cannot be).

    Raises
    ------
    ValueError
        A speedup that is not finite and > 0; ``pty`` on an OS without ptys; ``lockstep``
        over TCP.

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

    def __init__(self, rig, *, speedup=1.0, pty=False, host="127.0.0.1", port=0, boot_s=0.2,
                 lockstep=None):
        check_speedup(speedup)
        self.rig = rig
        self.speedup = float(speedup)
        self.use_pty = bool(pty)
        self.lockstep = self.use_pty if lockstep is None else bool(lockstep)
        if self.lockstep and not self.use_pty:
            raise ValueError("lockstep = True needs pty = True: over TCP the server cannot see "
                             "what the host has read; allowed over TCP: lockstep = False")
        self.boot_s = float(boot_s)
        self._stop = threading.Event()
        self.connections = 0
        self.host_waits = 0          # lockstep: watchdog waits for a slow host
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

    def _pty_unread(self):
        """Bytes sent that the host has not read yet: the slave's input queue, counted on a
        handle of our own held only for the count (a handle kept open would hide the host's
        close). 0 when it cannot be counted."""
        try:
            fd = os.open(self.pty_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return 0
        try:
            got = fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0")
            return struct.unpack("i", got)[0]
        except OSError:
            return 0
        finally:
            os.close(fd)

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

    # -- lockstep -----------------------------------------------------------------------------
    def _held(self, silence):
        """Lockstep: why the board must not run its next period now (None: it may). ``silence``
        is the host silence (its last message's board time) whose watchdog wait is spent."""
        rig = self.rig
        if rig.outbox:
            return "write"            # not all handed to the host's side yet
        if not rig.owes_output:
            return "idle"             # nothing comes until the host writes
        if self._pty_unread() > 0:
            return "read"             # the host has not read everything
        left = getattr(rig, "watchdog_left_us", None)
        if left is not None and left < 0 and getattr(rig, "last_rx_us", None) != silence:
            return "watchdog"         # this period would stop the motor: the host's turn
        return None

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
        period_wall = PERIOD_S / self.speedup
        next_wall = time.perf_counter()   # when the next period is due (the pace)
        silence, grace_end, held = None, None, None
        while not self._stop.is_set():
            now = time.perf_counter()
            n = 0
            while now >= next_wall and n < 1000 and not rig.disconnected:
                held = self._held(silence) if self.lockstep else None
                if held is not None:
                    next_wall = now       # board time stands still: no catching up after
                    break
                rig.advance()
                n += 1
                next_wall += period_wall
            if held == "watchdog":
                if grace_end is None:
                    grace_end, self.host_waits = now + WATCHDOG_GRACE_S, self.host_waits + 1
                elif now >= grace_end:    # the host has stopped talking: the watchdog trips
                    silence, grace_end = rig.last_rx_us, None
            elif grace_end is not None:
                grace_end = None          # the host spoke in time
            if rig.outbox:
                sent = send(bytes(rig.outbox[:4096]))
                if sent < 0:
                    break
                del rig.outbox[:sent]
            if rig.disconnected and not rig.outbox:
                if hang_up is not None:
                    hang_up()
                break
            if held in ("idle", "watchdog"):
                wait = 0.05               # until the host writes
            elif held == "read":
                wait = _POLL_S            # the host's reads do not wake us: look again soon
            elif held == "write":
                wait = 0.05 if rig.outbox else 0.0    # until the host's side has room
            else:
                wait = max(0.0, min(0.05, next_wall - time.perf_counter()))
            wlist = [fileno] if rig.outbox else []
            r, _, _ = select.select([fileno], wlist, [], wait)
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
