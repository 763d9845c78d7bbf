# rig/recording.py - one recording on the rig: a step experiment or idle telemetry, frame by frame
"""A recording: what the client does with each telemetry frame while a run is on.

:class:`Recording` holds one run (a closed-loop step, optionally held at a start position
first, or idle telemetry): the frames, their run times and references, the events (faults,
dropped and corrupt frames) and its log. :func:`record` arms it on a connected
:class:`~bblab.rig.client.Rig` and waits until it is done; :meth:`Recording.result` turns
it into a :class:`bblab.simulate.result.SimResult`.

The reader thread of the client calls :meth:`Recording.on_frame` for every frame: it logs
the frame, switches from ``settle`` to ``run`` (sending ``REF``) and ends the run (``STOP``,
``TEL 0``) itself, so where a run starts and ends depends on board time only.
"""

from __future__ import annotations

import contextlib
import threading

import numpy as np

from ..simulate.result import SimResult
from . import protocol as P
from .errors import RigDisconnected, RigError, RigLogError, RigTimeout
from .liveplot import LivePlot
from .log import RunLog

__all__ = ["Recording", "record"]


class Recording:
    """One recording: a step experiment (``settle`` then ``run``) or idle telemetry.

    Parameters
    ----------
    duration_s : float
        Length of the ``run`` phase (board s).
    reference, start : float
        Step target and the position held while settling (m).
    settle_s : float
        How long to hold ``start`` before the step (board s); 0: step at once.
    log : bblab.rig.log.RunLog or None
    step : bool
        True: a closed-loop step (the motor is stopped at the end); False: idle telemetry.
    """

    def __init__(self, *, duration_s, reference, start, settle_s, log, step):
        self.kind_step = step
        self.duration_us = duration_s * 1e6
        self.settle_us = settle_s * 1e6
        self.reference, self.start = reference, start
        self.phase = "settle" if settle_s > 0 else "run"
        self.ref_now = start if settle_s > 0 else reference
        self.log = log
        self.t0_us = None          # board time of the first frame of the phase
        self.ref_sent = False
        self.frames, self.times, self.refs = [], [], []
        self.events = []
        self.done = threading.Event()
        self.finished = False
        self.ending = []           # the STOP and TEL 0 the reader sent at the end

    def run_time(self, board_us):
        """Run time (s) of board time ``board_us`` (µs): 0 before the phase's first frame."""
        return 0.0 if self.t0_us is None else (board_us - self.t0_us) * 1e-6

    def on_frame(self, rig, f, board_us):
        """Handle one frame at board time ``board_us`` (µs), on the client's reader thread."""
        if self.t0_us is None:
            self.t0_us = board_us
        t_us = board_us - self.t0_us
        if self.log is not None:
            self.log.write(f, time_s=t_us * 1e-6, r_m=self.ref_now, phase=self.phase)
        if self.phase == "settle":
            if t_us >= self.settle_us and not self.ref_sent:
                self.ref_sent = True

                def switched(reply):
                    self.phase, self.t0_us, self.ref_now = "run", None, self.reference
                rig._send(P.ref_line(self.reference), callback=switched)
                rig.reference = self.reference
            return
        faults = f.flags & int(P.FAULT_FLAGS)
        if faults and not (self.frames and self.frames[-1].flags & faults == faults):
            self.events.append((t_us * 1e-6, "fault", "+".join(P.flag_names(faults))))
        self.frames.append(f)
        self.times.append(t_us * 1e-6)
        self.refs.append(self.ref_now)
        if t_us >= self.duration_us:
            self.finished = True
            if self.kind_step:
                self.ending.append(rig._send("STOP"))
            self.ending.append(rig._send(P.tel_line(0)))
            self.done.set()

    def arrays(self, plot=False):
        """``(t, si, r)``: run times (s), the frames in SI (dicts), references (m); with
        ``plot``: ``(t, x, r, u)`` for :class:`~bblab.rig.liveplot.LivePlot`."""
        n = min(len(self.frames), len(self.times), len(self.refs))
        frames, t, r = self.frames[:n], np.array(self.times[:n]), np.array(self.refs[:n])
        si = [f.si() for f in frames]
        if plot:
            return t, np.array([s["x"] for s in si]), r, np.array([s["u"] for s in si])
        return t, si, r

    def result(self, meta):
        """The run as a :class:`~bblab.simulate.result.SimResult` with metadata ``meta``.

        States are the firmware's estimates (x̂, dx̂/dt, θ̂, dθ̂/dt); ``measured`` holds
        ``x_meas_m``, ``theta_meas_rad`` and the raw ``adc``, ``echo_us``, ``flags``, ``seq``.
        """
        t, si, r = self.arrays()
        states = np.array([[s["x"], s["xd"], s["th"], s["thd"]] for s in si]).reshape(-1, 4)
        u = np.array([s["u"] for s in si])
        measured = {"x_meas_m": np.array([s["xm"] for s in si], dtype=float),
                    "theta_meas_rad": np.array([s["thm"] for s in si], dtype=float)}
        for k in ("adc", "echo_us", "flags", "seq"):
            measured[k] = np.array([s[k] for s in si], dtype=float)
        return SimResult.from_arrays(t, states, u, r, measured, self.events, meta)


def _pipelined(rig, *lines):
    """Send ``lines`` in one write, then wait for each reply (as :meth:`Rig.command` does)."""
    for p in rig._send_lines(lines):
        rig._reply(p)


def record(rig, *, duration_s, reference, start, settle_s, step, live, stall_s, purpose):
    """Run one recording on ``rig`` and return it when done.

    Opens its log, sets up the rig (for a step: ``STOP``, ``REF``, ``MODE CL``, ``START``),
    turns telemetry on and waits until the reader thread has ended the run and the rig has
    answered the ``STOP`` and ``TEL 0`` that end it.

    Raises
    ------
    RigTimeout
        No frame for ``stall_s``.
    RigDisconnected, ProtocolError
        The motor has been sent ``STOP`` (if the link still works) and the log is
        complete to the last frame received.
    """
    if rig._run is not None and not rig._run.finished:
        raise RigError("a recording is already running")
    if rig._log is not None and not rig._log.closed:
        rig._log.close(status="ok", counts=rig.counts())
    meta = rig._meta(purpose=purpose, reference=reference, start=start, settle_s=settle_s,
                     duration_s=duration_s)
    log = None if rig.log_dir is False else RunLog(rig.log_dir, meta=meta)
    rig._log = log
    run = Recording(duration_s=duration_s, reference=reference, start=start, settle_s=settle_s,
                    log=log, step=step)
    plot = LivePlot(duration_s) if live else None
    try:
        rig.command(P.tel_line(0))
        if step:
            rig.command("STOP")
            rig.command(P.ref_line(run.ref_now))
            rig.reference = run.ref_now
            rig.command(P.mode_line("CL"))
        rig._run = run
        if step:
            # one write, so the rig takes both in the same period: the first frame is the
            # first period of the step, however long this host takes between two commands
            # (on a rig served in real time, a host paused between START and TEL 1 lost the
            # start of the step)
            _pipelined(rig, "START", P.tel_line(1))
        else:
            rig.command(P.tel_line(1))
        started, quiet0 = rig._clock(), rig._quiet_reads
        while not run.done.wait(0.05):
            if rig._error is not None:
                break
            if rig._stalled(started, quiet0, stall_s):
                at = f"at run time {run.times[-1]:.2f} s" if run.times else "before the run"
                raise RigTimeout(f"no telemetry from {rig.port} for {stall_s:g} {rig._unit} "
                                 f"({at})")
            if plot is not None and run.frames:
                plot.update(*run.arrays(plot=True))
        if rig._error is not None:
            raise rig._error
        # the rig confirms the end (motor off, telemetry off) before the recording returns: so
        # the frames after it are counted in full, and the next command finds a quiet rig
        for p in run.ending:
            if not rig._wait(p.event, rig.reply_timeout):
                raise rig._error or RigTimeout(f"no reply from {rig.port} to {p.line!r} at the "
                                               f"end of the run within {rig.reply_timeout:g} "
                                               f"{rig._unit}")
            if p.reply is None:
                raise rig._error or rig._link_lost()
        if plot is not None and run.frames:
            plot.update(*run.arrays(plot=True), force=True)
    except BaseException as e:
        rig._emergency_stop()
        if log is not None:      # finalise the JSON on every way out (idempotent)
            status = ("interrupted (KeyboardInterrupt)" if isinstance(e, KeyboardInterrupt)
                      else f"error: {type(e).__name__}: {e}")
            with contextlib.suppress(RigLogError):
                log.close(status=status, counts=rig.counts(), events=run.events)
        if isinstance(e, RigDisconnected) and run.frames:
            raise RigDisconnected(f"{e} Recorded {len(run.frames)} frames up to run time "
                                  f"{run.times[-1]:.2f} s; the log holds every frame "
                                  f"received: {log.path if log else '(logging off)'}") from e
        raise
    if log is not None:
        log.write_meta(counts=rig.counts(), events=run.events)
    return run
