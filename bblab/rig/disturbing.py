# rig/disturbing.py - a disturbance spec on a simulated board: its run clock and its effects
"""A :class:`bblab.simulate.disturb.Disturbances` spec applied to a simulated board.

The simulated rig (:class:`~bblab.rig.simrig.SimRig`) and firmware in the loop
(:class:`~bblab.rig.fil_rig.FirmwareRig`) each hold one :class:`RigDisturbance`. It keeps
the **run clock**: the host's bytes are watched for a ``START`` line, and the first
telemetry frame that reports ``ARMED`` after it is run time 0 (t = 0 of
``Rig.step_experiment``, whose first frame is that one). Every ``START`` restarts it; a
power-on clears it. Then it answers, at a board time, what the spec does
(:class:`bblab.simulate.disturb.Schedule` underneath, the same as ``simulate()`` asks):
the kick to add to the spool's velocity, the push on the plant step, the tilt-sensor offset,
and whether the PING measurement of a period is lost or how much noise it gets.

Nothing here knows the board: the board tells it host bytes, frames and its time.

Examples
--------
>>> d = RigDisturbance("kick:t=0.02,dv=0.1")
>>> d.host(b"START\\n"); d.frame(0x20, 0.5)             # the first ARMED frame: t = 0
True
>>> d.kick(0.51), d.kick(0.52), round(d.run_time(0.53), 6)
(0.0, 0.1, 0.03)
"""

from __future__ import annotations

from ..simulate.disturb import as_disturbances
from .frame import Flag
from .link import PERIOD_S

__all__ = ["RigDisturbance"]

_ARMED = int(Flag.ARMED)


class RigDisturbance:
    """A disturbance spec on a simulated board, with its run clock.

    Parameters
    ----------
    spec : bblab.simulate.disturb.Disturbances or str or dict or None
        The spec (None: nothing, and every answer is "no effect").
    period_s : float
        The control period (s).

    Raises
    ------
    ValueError
        A bad spec, naming the field, its value and the allowed range.
    """

    def __init__(self, spec=None, period_s=PERIOD_S):
        self.spec = as_disturbances(spec)
        self.schedule = self.spec.schedule(period_s)
        self.deadband_V = self.spec.deadband_V
        self.active = self.spec.timed
        self.reset()

    def reset(self):
        """A power-on: no run yet, no host line in progress."""
        self.origin = None
        self.starts = 0
        self._pending = False
        self._line = bytearray()
        self._t_kick = None

    def config(self):
        """The spec as JSON-ready data (for the session metadata), or None without one."""
        return self.spec.to_dict() if self.spec else None

    # -- the run clock -------------------------------------------------------------------------
    def host(self, data):
        """Host bytes as the board received them: a ``START`` line arms the clock."""
        if not self.active or not data:
            return
        self._line += data
        while (i := self._line.find(b"\n")) >= 0:
            line = bytes(self._line[:i]).rstrip(b"\r").strip()
            del self._line[:i + 1]
            if line == b"START":
                self._pending = True
        if len(self._line) > 256:          # no line this long is a command
            self._line.clear()

    def frame(self, flags, board_s):
        """A telemetry frame with status ``flags`` of the step at ``board_s`` (s).

        Returns
        -------
        bool
            True when it starts a run (the first ``ARMED`` frame after a ``START``).
        """
        if self._pending and int(flags) & _ARMED:
            self._pending = False
            self.origin = float(board_s)
            self.starts += 1
            self._t_kick = None
            return True
        return False

    def run_time(self, board_s):
        """Run time (s) at board time ``board_s``, or None before the first run."""
        return None if self.origin is None else float(board_s) - self.origin

    # -- effects -------------------------------------------------------------------------------
    def kick(self, board_s):
        """The kicks due since the last call, up to ``board_s`` (m/s to add to ẋ now)."""
        t = self.run_time(board_s) if self.active else None
        if t is None:
            return 0.0
        dv = self.schedule.kick(self._t_kick, t)
        self._t_kick = t
        return dv

    def push(self, board_s):
        """The push on the plant step that starts at ``board_s`` (m/s²)."""
        t = self.run_time(board_s) if self.active else None
        return 0.0 if t is None else self.schedule.push(t)

    def tilt_offset_mv(self, board_s):
        """The tilt sensor's drifted offset at ``board_s`` (mV)."""
        t = self.run_time(board_s) if self.active else None
        return 0.0 if t is None else self.schedule.tilt_offset_mv(t)

    def ping(self, board_s):
        """The PING measurement (trigger) at ``board_s``: ``(lost, noise_m)``."""
        t = self.run_time(board_s) if self.active else None
        if t is None:
            return False, 0.0
        return self.schedule.ping(self.schedule.period(t))
