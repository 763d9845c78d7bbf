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
* :class:`~bblab.rig.simserver.SimServer` (in :mod:`bblab.rig.simserver`, importable from
  here too): a server thread at ``socket://127.0.0.1:PORT`` (every OS), paced in real time ×
  ``speedup``, or on a POSIX pty, in lockstep with the host's reading by default. Opening a
  connection (or the pty) powers the rig on, as the Uno's DTR auto-reset does, so it prints
  ``READY``. ``bblab rig serve`` runs one from the command line.

Exact lockstep needs to know when the host reads, which only the in-process transport can:
served on a pty, a board runs only once its host has read everything, so a host's command
lands within a period of the frame it answers; over a socket it runs in (scaled) real time.
"""

from __future__ import annotations

import threading
import time

import serial

from .link import PERIOD_S, PERIOD_US, check_speedup
from .simserver import SimServer

__all__ = ["LOCKSTEP_MAX_PERIODS", "SimSerial", "SimServer"]

LOCKSTEP_MAX_PERIODS = 100
"""Most control periods (1 s of board time) one lockstep read runs the board to find output."""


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
        check_speedup(speedup)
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
