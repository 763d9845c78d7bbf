# rig/fil_link.py - firmware in the loop as a board for the rig client: in-process, in lockstep
"""The compiled sketch in simavr, behind the client's in-process transport, in lockstep.

:class:`FilBoard` makes a :class:`~bblab.rig.fil_rig.FirmwareRig` a *board* of
:mod:`bblab.rig.simlink`, so :class:`~bblab.rig.simlink.SimSerial` carries its bytes to
:class:`~bblab.rig.client.Rig` the way it carries the Python port's (``Rig.connect("fil")``).
In lockstep the AVR and the plant advance only while the client reads and the board owes
output (its banner, a reply to a command line, telemetry), one 10 ms period (ten 1 ms
lockstep steps) at a time, and host bytes enter the simulated wire (``W``) at a period
boundary. A session is then bit-for-bit repeatable and independent of the host's speed or
load, and the client's timeouts count board time (:meth:`SimSerial.clock
<bblab.rig.simlink.SimSerial.clock>`).

Served on a pty instead (:meth:`FirmwareRig.start <bblab.rig.fil_rig.FirmwareRig.start>`,
``bblab rig serve --firmware``), the same binary runs paced to the wall clock, as on the rig.

What a board owes is read from the dialogue, since the firmware's state is inside the AVR:
the banner after a power-on until ``READY`` arrives, one reply per host line (PROTOCOL.md:
every line gets exactly one), and telemetry once a ``TEL n`` (n ≥ 1) was answered ``OK``.
"""

from __future__ import annotations

import collections
from pathlib import Path

from .fil_harness import STEP_US
from .fil_rig import FirmwareRig
from .link import PERIOD_US

__all__ = ["FilBoard"]


class FilBoard:
    """A :class:`~bblab.rig.fil_rig.FirmwareRig` as a board of :mod:`bblab.rig.simlink`.

    Parameters
    ----------
    rig : bblab.rig.fil_rig.FirmwareRig, optional
        A rig made with ``pty=False`` (its bytes go through :meth:`receive` and the tap).
        Default: ``FirmwareRig(pty=False, record=False, **rig_options)``, closed by
        :meth:`close`.
    **rig_options
        For the default rig: ``elf``, ``seed``, ``x0``, ``params``, ``variant``, ``pins``,
        ``tilt_noise_mv``, ``supply_v`` …

    Raises
    ------
    ValueError
        A rig that serves a pty, or options with a rig given.

    Examples
    --------
    >>> from bblab.rig import Rig
    >>> with Rig.connect("fil", log_dir=False) as rig:      # doctest: +SKIP
    ...     print(rig.firmware, rig.simulation)
    1.1.0 fil
    """

    def __init__(self, rig=None, **rig_options):
        if rig is None:
            rig_options.setdefault("record", False)
            rig = FirmwareRig(pty=False, **rig_options)
            self._own = True
        elif rig_options:
            raise ValueError(f"options {sorted(rig_options)} are for the default FirmwareRig; "
                             "not with rig=")
        else:
            self._own = False
        if rig.port is not None:
            raise ValueError("rig serves a pty (pty=True); make it with pty=False for FilBoard")
        self.fr = rig
        self.outbox = bytearray()
        self.powered = False
        self.disconnected = False
        self.now_us = 0
        self._reset_dialogue()

    @property
    def seed(self):
        """The sensor-noise seed."""
        return self.fr.seed

    def config(self):
        """The settings of this board as a JSON-ready dict."""
        fr = self.fr
        return {"kind": "fil", "elf": Path(fr.elf).name, "seed": fr.seed,
                "x0": None if fr.x0 is None else [float(v) for v in fr.x0],
                "supply_v": fr.supply_v, "tilt_noise_mv": fr.tilt_noise_mv,
                "step_us": STEP_US}

    # -- the board interface --------------------------------------------------------------------
    def _reset_dialogue(self):
        self._booting = True
        self._asked = collections.deque()     # host lines not answered yet
        self._host = bytearray()              # host bytes after the last '\n'
        self._line = bytearray()              # AVR bytes after the last '\n'
        self.tel_n = 0

    def power_on(self):
        """Reset the AVR, the plant and the noise; the ``READY`` banner comes as it boots."""
        self.fr.reset()
        self.outbox.clear()
        self.now_us = 0
        self._reset_dialogue()
        self.powered = True

    def power_off(self):
        """Power off: nothing runs until :meth:`power_on`."""
        self.powered = False

    def close(self):
        """Power off and end the harness, if this board made its rig."""
        self.powered = False
        if self._own:
            self.fr.close()

    @property
    def telemetry_on(self):
        """Whether the firmware answered ``OK`` to a ``TEL n`` with n ≥ 1 since it booted."""
        return self.tel_n > 0

    @property
    def owes_output(self):
        """Whether running on brings output: the banner, a reply, or telemetry."""
        return self._booting or bool(self._asked) or self.tel_n > 0

    def receive(self, data):
        """Host bytes: queued on the simulated wire now (they arrive at 115200 baud)."""
        if not self.powered or not data:
            return
        self.fr.harness.write(bytes(data))
        self._host += data
        *lines, rest = bytes(self._host).split(b"\n")
        self._host = bytearray(rest)
        self._asked.extend(line.rstrip(b"\r") for line in lines)

    def take(self, n=None):
        """Remove and return up to ``n`` bytes (all when None) of the board's output."""
        n = len(self.outbox) if n is None else min(n, len(self.outbox))
        out = bytes(self.outbox[:n])
        del self.outbox[:n]
        return out

    def advance(self):
        """One control period: ten 1 ms lockstep steps of the AVR and the plant."""
        if not self.powered:
            return
        for _ in range(PERIOD_US // STEP_US):
            tx = self.fr.step().tx
            if tx:
                self.outbox += tx
                self._heard(tx)
        self.now_us += PERIOD_US

    def _heard(self, data):
        self._line += data
        while (i := self._line.find(b"\n")) >= 0:
            line = bytes(self._line[:i]).rstrip(b"\r")
            del self._line[:i + 1]
            if line.startswith(b"T"):
                continue
            if line.startswith(b"READY"):        # booted (or reset itself): a fresh dialogue
                self._booting = False
                self._asked.clear()
                self.tel_n = 0
                continue
            asked = self._asked.popleft() if self._asked else b""
            word, _, arg = asked.partition(b" ")
            if word == b"TEL" and line == b"OK" and arg.isdigit():
                self.tel_n = int(arg)
