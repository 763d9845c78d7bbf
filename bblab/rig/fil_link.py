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

from pathlib import Path

from .fil_harness import STEP_US
from .fil_rig import FirmwareRig, HostDialogue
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
        out = {"kind": "fil", "elf": Path(fr.elf).name, "seed": fr.seed,
               "x0": None if fr.x0 is None else [float(v) for v in fr.x0],
               "variant": fr.variant, "noise_x_m": fr.noise_x_m,
               "noise_theta_rad": fr.noise_theta_rad,
               "plant_options": {k: str(v) for k, v in fr.plant_options.items()},
               "supply_v": fr.supply_v, "tilt_noise_mv": fr.tilt_noise_mv,
               "step_us": STEP_US, "aligned": fr.align}
        if fr.disturb.spec:
            out["disturb"] = fr.disturb.config()
        return out

    # -- the board interface --------------------------------------------------------------------
    def _reset_dialogue(self):
        # host lines count from when they are written (the W queue), not when they are on
        # the wire, so a line written is owed a reply at once
        self.dialogue = HostDialogue()

    @property
    def tel_n(self):
        """The telemetry rate the firmware last answered ``OK`` to (``TEL n``)."""
        return self.dialogue.tel_n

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
        return self.dialogue.owes

    def receive(self, data):
        """Host bytes: queued on the simulated wire now (they arrive at 115200 baud)."""
        if not self.powered or not data:
            return
        self.fr.harness.write(bytes(data))
        self.dialogue.host(bytes(data))

    def take(self, n=None):
        """Remove and return up to ``n`` bytes (all when None) of the board's output."""
        n = len(self.outbox) if n is None else min(n, len(self.outbox))
        out = bytes(self.outbox[:n])
        del self.outbox[:n]
        return out

    def advance(self):
        """One control period: 10 ms of lockstep steps (of 1 ms, one a little shorter to end
        just before the next control step) of the AVR and the plant."""
        if not self.powered:
            return
        fr = self.fr
        f = fr.harness.freq_hz // 1_000_000
        end = fr.harness.cycle + PERIOD_US * f
        while (left := (end - fr.harness.cycle) // f) > 0:
            tx = fr.step(min(STEP_US, left)).tx
            if tx:
                self.outbox += tx
                self.dialogue.board(tx)
        self.now_us += PERIOD_US
