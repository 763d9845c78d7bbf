# rig/client.py - the host client: connect, handshake, commands, telemetry reader, step experiments
"""The rig client: one API for the real rig and the simulated one.

>>> from bblab.rig import Rig
>>> with Rig.connect("sim", log_dir=False) as rig:      # or None (auto-detect), "COM3", a URL
...     rig.set_design([13.9274, 3.2497, 0.6386, -0.0069])
...     rig.set_limits(angle_rad=1.5)
...     res = rig.step_experiment(0.05, duration_s=2.0)
>>> round(res.metrics.final_value, 2), res.meta["source"]
(0.05, 'sim rig')

* :meth:`Rig.connect` opens the port (``"sim"`` runs :mod:`bblab.rig.simrig` in-process,
  ``"fil"`` the compiled firmware in simavr (:mod:`bblab.rig.fil_link`), both in lockstep, so
  their timeouts count board time;
  ``None`` means ``$BBLAB_PORT`` or auto-detection among :data:`~bblab.rig.ports.KNOWN_USB_IDS`),
  waits for ``READY`` riding out the Uno's auto-reset (probing with ``VER`` if it never
  comes), and checks the protocol version (:class:`VersionMismatch` says how to re-flash).
* A background thread reads the stream: telemetry frames (lines starting with ``T``) go
  to the log and the running experiment; other lines are the replies to the commands, in
  order. Dropped frames (gaps in ``seq``) and corrupt ones (length, format, CRC) are counted.
* :meth:`Rig.step_experiment` runs a closed-loop step and returns a
  :class:`bblab.simulate.result.SimResult`, the simulator's result object, so the rig and the
  simulation plot and compare with the same code. Every frame received is logged
  (:mod:`bblab.rig.log`), and heartbeats keep the rig's watchdog fed while it is armed.
* The motor is stopped (``STOP``) on close, on any error and on KeyboardInterrupt.

Errors are typed (:mod:`bblab.rig.errors`): :class:`RigNotFound`, :class:`RigTimeout`,
:class:`RigDisconnected`, :class:`ProtocolError`, :class:`VersionMismatch`,
:class:`RigLogError` (all :class:`RigError`). A log that cannot be written stops the
session with :class:`RigLogError`: ``STOP`` goes to the rig at once, and every row
written before stays on disk.
"""

from __future__ import annotations

import numpy as np
import serial

from . import ports as _ports
from . import protocol as P
from . import recording as _recording
from .errors import (
    LINK_ERRORS,
    REFLASH,
    ProtocolError,
    RigDisconnected,
    RigError,
    RigLogError,
    RigNotFound,
    RigTimeout,
    VersionMismatch,
)
from .log import check_log_dir
from .modes import ControllerModes
from .stream import HEARTBEAT_US, Stream

__all__ = [
    "HEARTBEAT_US",
    "REFLASH",
    "ProtocolError",
    "Rig",
    "RigDisconnected",
    "RigError",
    "RigLogError",
    "RigNotFound",
    "RigTimeout",
    "VersionMismatch",
]

#: ``meta["source"]`` of a rig that says it is simulated (PROTOCOL.md v1.1 ``sim=``), by kind;
#: another kind reads "simulated rig".
_SOURCES = {"port": "sim rig", "fil": "firmware in the loop"}


class Rig(ControllerModes, Stream):
    """A connected rig (real or simulated). Use :meth:`connect`, as a context manager.

    Protocol v1.2's controller modes (integral action, the observer) are the methods of
    :class:`~bblab.rig.modes.ControllerModes`: :meth:`set_integral`, :meth:`set_observer`,
    :meth:`set_estimator`, :meth:`controller`; :meth:`set_design` also takes an integral design.

    Attributes
    ----------
    port : str
        The port name (``"sim"``, a device or a URL).
    protocol, firmware : int, str
        The rig's versions from its ``READY``/``VER`` line.
    minor : int
        Its protocol minor version (``minor=``; 1 for a rig that sends none): 2 or more has the
        controller modes (:attr:`has_modes`).
    simulation : str or None
        What kind of simulated rig it says it is (``"port"``, ``"fil"``: the v1.1 ``sim=``
        field, PROTOCOL.md), or None for a real rig; see :attr:`simulated`.
    frames, dropped, corrupt, bad_lines : int
        Frames received; frames missing (``seq`` gaps); frames rejected (length, format,
        CRC); other lines that are neither a frame nor a reply.
    sim : bblab.rig.simrig.SimRig or bblab.rig.fil_link.FilBoard or None
        The in-process board, for ``port="sim"`` (or ``"fil"``).
    lockstep : bool
        The port runs the board only while this client reads (``"sim"``, ``"fil"``): every
        timeout (``reply_timeout``, ``stall_s``, ``ready_timeout``) counts board time.
    """

    def __init__(self, ser, port, *, ready_timeout=P.READY_TIMEOUT_S, log_dir=None,
                 reply_timeout=2.0):  # a rig answers in ~1 ms; 2 s rides out a loaded host
        self._init_stream(ser, port)
        self.sim = getattr(ser, "rig", None)
        if not (isinstance(reply_timeout, (int, float)) and 0 < reply_timeout < float("inf")):
            raise ValueError(f"reply_timeout = {reply_timeout!r} is out of range; allowed: "
                             "finite and > 0 (s)")
        self.reply_timeout = float(reply_timeout)
        if log_dir is not False:
            try:   # a folder that cannot be written fails now, before the rig is touched
                log_dir = check_log_dir(log_dir)
            except RigLogError:
                self._close_port()
                raise
        self.log_dir = log_dir
        self.K, self.Nbar = [0.0] * 4, 0.0
        self._closed = False
        self.last_log = None
        try:
            hello = self._handshake(ready_timeout)
            self.protocol, self.firmware, self.simulation = (hello.protocol, hello.firmware,
                                                             hello.sim)
            self.minor = hello.minor
        except BaseException:
            self._close_port()
            raise
        self._start_reader()
        try:
            self.command("STOP")
            self.command(P.tel_line(0))
            self._reset_modes()            # EST FD, INT OFF: the v1.0 loop until asked
        except BaseException:
            self.close()
            raise

    # -- connecting --------------------------------------------------------------------------
    @classmethod
    def connect(cls, port=None, *, ready_timeout=P.READY_TIMEOUT_S, log_dir=None,
                reply_timeout=2.0, **sim_options):
        """Connect to the rig; use the result as a context manager.

        Parameters
        ----------
        port : str, optional
            ``"sim"`` for the in-process simulated rig, ``"fil"`` for the compiled firmware in
            simavr in-process (both lockstep); a device (``"/dev/ttyACM0"``,
            ``"COM3"``) or a pyserial URL (``"socket://127.0.0.1:5000"``); None: the
            ``BBLAB_PORT`` environment variable, else auto-detection among the ports with a
            known USB id (each probed with the handshake).
        ready_timeout : float
            How long to wait for ``READY`` after opening (s); then ``VER`` is tried.
        log_dir : str or Path or False, optional
            Folder of the telemetry logs (default ``data/logs``); False: no logs.
        reply_timeout : float
            How long to wait for the reply to a command (s; board s in lockstep). A rig
            answers within a millisecond; a rig served on a heavily loaded host may need more.
        **sim_options
            For ``"sim"``: ``seed``, ``lockstep`` (default True), ``speedup``, ``faults``,
            ``x0``, ``variant``, ``plant_options``, ``noise_x_m``, ``noise_theta_rad``. For
            ``"fil"``: ``elf``, ``seed``, ``x0``, ``pins``, ``tilt_noise_mv`` … of
            :class:`bblab.rig.fil_rig.FirmwareRig`.

        Returns
        -------
        Rig

        Raises
        ------
        RigNotFound
            Auto-detection found no rig.
        RigTimeout
            The port opened but nothing answered the handshake.
        VersionMismatch
            The rig runs firmware for another protocol version.
        """
        port = _ports.resolve_port(port)
        if port is None:
            return cls._autodetect(ready_timeout=ready_timeout, log_dir=log_dir,
                                   reply_timeout=reply_timeout)
        try:
            ser = _ports.open_port(port, sim_options=sim_options)
        except serial.SerialException as e:
            raise RigNotFound(f"cannot open port {port!r}: {e}") from e
        return cls(ser, port, ready_timeout=ready_timeout, log_dir=log_dir,
                   reply_timeout=reply_timeout)

    @classmethod
    def _autodetect(cls, **kw):
        candidates = _ports.find_ports()
        tried = []
        for cand in candidates:
            try:
                ser = _ports.open_port(cand.device)
            except serial.SerialException as e:
                tried.append(f"{cand.device}: {e}")
                continue
            try:
                return cls(ser, cand.device, **kw)
            except VersionMismatch:
                raise
            except RigError as e:
                tried.append(f"{cand.device}: {e}")
        seen = ", ".join(f"{p.device} ({p.description})" for p in _ports.list_ports()) or "none"
        known = ", ".join(str(u) for u in _ports.KNOWN_USB_IDS)
        detail = ("; ".join(tried)) if tried else "no port has a known USB id"
        raise RigNotFound(f"no rig found ({detail}). Ports seen: {seen}. Known USB ids: {known}. "
                          f"Plug the rig in, name its port (Rig.connect('COM3') or "
                          f"${_ports.ENV_PORT}), or use the simulated rig: Rig.connect('sim').")

    def _handshake(self, ready_timeout):
        ser, buf = self._ser, b""
        deadline = self._clock() + ready_timeout
        probed = False
        while True:
            try:
                got = self._read()
            except LINK_ERRORS as e:
                raise self._link_lost(e) from e
            buf += got
            # lockstep: a quiet board sends nothing more, however long one waits
            waited_out = not got and self.lockstep and self._ser.quiet
            *lines, buf = buf.split(b"\n")
            for i, raw in enumerate(lines):
                line = raw.rstrip(b"\r")
                if line.startswith(b"READY") or (probed and line.startswith(b"VER ")):
                    try:
                        hello = P.parse_hello(line)
                    except ValueError:        # "READYX…": no versions at all
                        hello = P.Hello("READY", None, None)
                    proto, fw = hello.protocol, hello.firmware
                    if proto != P.PROTOCOL_VERSION:
                        raise VersionMismatch(
                            f"the rig on {self.port} runs firmware {fw} for protocol {proto}; this "
                            f"bblab speaks protocol {P.PROTOCOL_VERSION} (firmware "
                            f"{P.FIRMWARE_VERSION}). {REFLASH}")
                    self._leftover = b"\n".join(lines[i + 1:] + [buf])
                    return hello
            if waited_out or self._clock() > deadline:
                if probed:
                    raise RigTimeout(f"no READY from {self.port} within {ready_timeout:g} "
                                     f"{self._unit} and no answer to VER: is the bblab sketch on "
                                     f"the board, at {P.BAUDRATE} baud? {REFLASH}")
                try:
                    ser.write(b"VER\n")
                except LINK_ERRORS as e:
                    raise self._link_lost(e) from e
                probed = True
                deadline = self._clock() + 1.0

    # -- commands ----------------------------------------------------------------------------
    def command(self, line, timeout=None):
        """Send one command line and wait for its reply.

        Parameters
        ----------
        line : str
            A command of PROTOCOL.md, e.g. ``"REF 0.05"``.
        timeout : float, optional
            Seconds to wait (default :attr:`reply_timeout`); in lockstep, seconds of board time.

        Returns
        -------
        bblab.rig.protocol.Reply

        Raises
        ------
        ProtocolError
            The rig answered ``ERR``.
        RigTimeout
            No reply in time (in lockstep: also at once when the board owes nothing more).
        """
        return self._reply(self._send(line), timeout)

    def _reply(self, p, timeout=None):
        """Wait for the reply to the sent line ``p`` (as :meth:`command` does) and return it."""
        timeout = self.reply_timeout if timeout is None else timeout
        if not self._wait(p.event, timeout):
            if self._error is not None:
                raise self._error
            raise RigTimeout(f"no reply from {self.port} to {p.line!r} within {timeout:g} "
                             f"{self._unit}")
        if p.reply is None:
            raise self._error or self._link_lost()
        if p.reply.kind == "ERR":
            raise ProtocolError(f"the rig refused {p.line!r}: {p.reply.text}", p.reply.code,
                                p.line)
        return p.reply

    @property
    def simulated(self):
        """Whether the rig said it is simulated (the v1.1 ``sim=`` field of its ``READY``/``VER``
        line); its data is then labelled simulated (logs, ``meta``), whatever the port."""
        return self.simulation is not None

    def version(self):
        """``(protocol, firmware)`` asked afresh with ``VER``."""
        return P.parse_version(self.command("VER").text)

    def stats(self):
        """The rig's ``STAT`` counters: ``ovr``, ``maxus``, ``rxerr``, ``frames``."""
        return P.parse_stat(self.command("STAT").text)

    def set_design(self, design, Nbar=None, *, integral_limit_V=None):
        """Upload state-feedback gains and Nbar (and, for an integral design, its Ki).

        Parameters
        ----------
        design : bblab.design.StateFeedback, bblab.design.integral.IntegralFeedback or array_like
            A design (its ``K`` and ``Nbar``), an integral design (its ``K`` and ``Ki``: sent
            with :meth:`set_integral`, which switches integral action on; v1.2 rigs only), or
            the gains K (V/m, V·s/m, V/rad, V·s/rad).
        Nbar : float, optional
            Reference gain (V/m); default the design's, else K[0] (the report's rule; with an
            integral design too, so the step starts as the plain loop's and the integral
            removes what is left; 0 gives the pure integral loop of ``IntegralFeedback``).
        integral_limit_V : float, optional
            With an integral design: the integral term's bound ``LIM I`` (V).

        Raises
        ------
        ValueError
            Not four finite gains in range (\\|k\\| ≤ 100 000); nothing is sent.
        VersionMismatch
            An integral design for a rig without the v1.2 controller modes.
        """
        Ki = getattr(design, "Ki", None)
        if Ki is not None:
            P.ki_line(Ki)                          # checked before anything is sent
            if integral_limit_V is not None:
                P.lim_line("I", integral_limit_V)
            self._require_modes("integral action")
        if hasattr(design, "K") and hasattr(design, "Nbar"):
            K, Nbar = design.K, (design.Nbar if Nbar is None else Nbar)
        elif hasattr(design, "K"):
            K = design.K
        else:
            K = design
        K = [float(k) for k in np.asarray(K, dtype=float).reshape(-1)]
        if len(K) != 4:
            raise ValueError(f"K has {len(K)} entries; allowed: 4 (x, x_dot, theta, theta_dot); an "
                             "integral design passes its K and Ki (bblab.design.place_integral)")
        Nbar = float(K[0] if Nbar is None else Nbar)
        k_line = P.gains_line(K)
        if Nbar != K[0]:
            P.nbar_line(Nbar)
        tokens = k_line.split()[1:]
        # Nbar = K[0] (the report's rule) stays exactly K[0] on the rig: same digits
        same = abs(Nbar - K[0]) <= 1e-9 * abs(K[0])
        n_line = f"NBAR {tokens[0]}" if same else P.nbar_line(Nbar)
        self.command(k_line)
        self.command(n_line)
        self.K = [P.parse_number(v) for v in tokens]
        self.Nbar = P.parse_number(n_line.split()[1])
        if Ki is not None:
            self.set_integral(Ki, limit_V=integral_limit_V)

    def set_reference(self, r):
        """Set the reference position r (m from the beam centre, \\|r\\| ≤ 0.5)."""
        self.command(P.ref_line(r))
        self.reference = float(r)

    def set_limits(self, *, volts=None, angle_rad=None, watchdog_ms=None, echo_us=None):
        """Set the safety limits (V, rad, ms, µs); None leaves one unchanged."""
        for which, v in (("V", volts), ("TH", angle_rad), ("WDG", watchdog_ms), ("ECHO", echo_us)):
            if v is not None:
                self.command(P.lim_line(which, v))
                self.settings[f"LIM {which}"] = v

    def calibrate(self, *, tilt_mv=None, ping_mm=None):
        """Set the tilt sensor's level output (mV) and the PING-to-centre distance (mm)."""
        for which, v in (("TILT", tilt_mv), ("PING", ping_mm)):
            if v is not None:
                self.command(P.cal_line(which, v))
                self.settings[f"CAL {which}"] = v

    def set_filter(self, alpha):
        """Set the velocity filter coefficient α (0 ≤ α < 1)."""
        self.command(P.filt_line(alpha))
        self.settings["FILT"] = alpha

    def stop(self):
        """Motor off, mode idle (``STOP``)."""
        self.command("STOP")

    # -- experiments -------------------------------------------------------------------------
    def _meta(self, **more):
        source = _SOURCES.get(self.simulation, "simulated rig") if self.simulated else "rig"
        m = {"port": self.port, "source": source, "simulated": self.simulated,
             "simulation": self.simulation,
             "protocol": self.protocol, "protocol_minor": self.minor, "firmware": self.firmware,
             "observer": (list(self.observer_loaded) if self.settings.get("EST") == "OBS"
                          else None),
             "K": list(self.K),
             "Nbar": self.Nbar, "settings": dict(self.settings), "rate_hz": P.RATE_HZ,
             "sim": self.sim.config() if self.sim is not None else None,
             "seed": self.sim.seed if self.sim is not None else None}
        m.update(more)
        return m

    def step_experiment(self, reference=0.05, duration_s=3.0, *, start=None, settle_s=None,
                        live=False, stall_s=1.0):
        """Run a closed-loop step on the rig and return it as a SimResult.

        The loop runs the gains of :meth:`set_design`. Without ``start`` the reference is
        set to ``reference`` before the motor is armed (the step of ``bblab.simulate`` from
        a spool at rest); with ``start`` the loop first holds the spool at ``start`` for
        ``settle_s``, then steps. Time 0 is the first control step that uses ``reference``.

        Parameters
        ----------
        reference : float
            Step target (m from the beam centre).
        duration_s : float
            Length of the recorded step (s), > 0.
        start : float, optional
            Position to hold before the step (m).
        settle_s : float, optional
            How long to hold ``start`` (s); default 2 s when ``start`` is given.
        live : bool
            Show a live plot (throttled to 5 Hz; in Jupyter it updates in place).
        stall_s : float
            Raise :class:`RigTimeout` when no frame arrives for this long (s; board time on a
            lockstep port: "sim", "fil").

        Returns
        -------
        bblab.simulate.result.SimResult
            States are the firmware's estimates (x̂, dx̂/dt, θ̂, dθ̂/dt); ``measured`` holds
            ``x_meas_m``, ``theta_meas_rad`` and the raw ``adc``, ``echo_us``, ``flags``,
            ``seq``; ``events`` the faults, dropped and corrupt frames; ``meta`` the gains,
            versions, settings, counts and the log file.

        Raises
        ------
        RigDisconnected, RigTimeout, ProtocolError
            The motor has been sent ``STOP`` (if the link still works) and the log is
            complete to the last frame received.
        """
        if not (duration_s > 0 and np.isfinite(duration_s)):
            raise ValueError(f"duration_s = {duration_s!r} is out of range; allowed: finite and > 0 (s)")
        P.ref_line(reference)
        if start is not None:
            P.ref_line(start)
        settle = (2.0 if start is not None else 0.0) if settle_s is None else float(settle_s)
        if settle < 0:
            raise ValueError(f"settle_s = {settle_s!r} is out of range; allowed: >= 0 (s)")
        run = _recording.record(self, duration_s=duration_s, reference=float(reference),
                                start=float(reference if start is None else start),
                                settle_s=settle, step=True, live=live, stall_s=stall_s,
                                purpose="step_experiment")
        meta = self._meta(purpose="step_experiment", reference=float(reference), start=start,
                          settle_s=settle, duration_s=float(duration_s), counts=self.counts())
        if run.log is not None:
            meta["log"] = str(run.log.path)
        self.last_log = run.log
        return run.result(meta)

    def record(self, duration_s=1.0, *, stall_s=1.0):
        """Record idle telemetry (motor off) for ``duration_s`` of board time.

        Returns
        -------
        list of bblab.rig.protocol.Frame
        """
        run = _recording.record(self, duration_s=duration_s, reference=self.reference,
                                start=self.reference, settle_s=0.0, step=False, live=False,
                                stall_s=stall_s, purpose="record")
        return list(run.frames)

    # -- closing -----------------------------------------------------------------------------
    def close(self):
        """Stop the motor (``STOP``, ``TEL 0``), stop the reader, close the port and the log."""
        if self._closed:
            return
        self._closed = True
        if self._error is None and getattr(self, "_reader", None) is not None:
            try:
                self.command("STOP", timeout=0.5)
                self.command(P.tel_line(0), timeout=0.5)
            except RigError:
                pass
        self._closing = True
        if getattr(self, "_reader", None) is not None:
            self._reader.join(timeout=2.0)
        self._close_port()
        if self._log is not None and not self._log.closed:
            self._log.close(status="ok" if self._error is None else f"error: {self._error}",
                            counts=self.counts())

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()

    def __repr__(self):
        return (f"Rig(port={self.port!r}, protocol={self.protocol}, firmware={self.firmware!r}, "
                f"frames={self.frames}, dropped={self.dropped}, corrupt={self.corrupt})")
