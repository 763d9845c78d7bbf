# rig/stream.py - the client's end of the byte stream: reader thread, replies, frames, failures
"""The rig client's end of the byte stream, the base of :class:`bblab.rig.client.Rig`.

:class:`Stream` owns the port once the handshake is done:

* a reader thread splits the bytes into lines: telemetry frames (``T…``) are checked and
  counted (gaps in ``seq`` are dropped frames; a bad length, format or CRC a corrupt one),
  logged and handed to the running :class:`~bblab.rig.recording.Recording`; every other
  line is the reply to the oldest command still waiting (PROTOCOL.md: one reply per line,
  in order);
* heartbeats (``HB``) go out every :data:`HEARTBEAT_US` of board time while the motor is
  armed;
* a fatal error (the link dropped, the board reset, a log that cannot be written) is kept,
  wakes every waiter and is raised by every later call; while the link still works the
  motor is stopped first;
* time: the wall clock, or on a lockstep port (the in-process sim and firmware in the loop)
  the board's clock, since the board runs only while this thread reads.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time

from . import protocol as P
from .errors import LINK_ERRORS, RigDisconnected, RigError, RigLogError, link_lost
from .log import RunLog

__all__ = ["HEARTBEAT_US", "Stream"]

HEARTBEAT_US = 50_000
"""The client sends ``HB`` when 50 ms of board time pass without a host message while armed."""


class _Pending:
    __slots__ = ("callback", "event", "line", "reply")

    def __init__(self, line, callback=None):
        self.line, self.callback = line, callback
        self.event, self.reply = threading.Event(), None


class Stream:
    """The port, its reader thread and the bookkeeping of replies and frames.

    Attributes
    ----------
    frames, dropped, corrupt, bad_lines : int
        Frames received; frames missing (``seq`` gaps); frames rejected (length, format,
        CRC); other lines that are neither a frame nor a reply.
    lockstep : bool
        The port runs the board only while it is read (``"sim"``, ``"fil"``): timeouts count
        board time.
    """

    def _init_stream(self, ser, port):
        self._ser = ser
        self.port = port
        self.frames = self.dropped = self.corrupt = self.bad_lines = 0
        self.settings = {}
        self.reference = 0.0
        self._wlock = threading.RLock()   # _fail may run inside _send
        self._state = threading.Lock()
        self._pending = collections.deque()
        self._error = None
        self._closing = False
        self._run = None
        self._log = None
        self.log_dir = False
        self._last_seq = None
        self._last_t_us = None
        self._board_us = 0
        self._last_sent_us = 0
        self._armed = False
        self._last_frame_at = None
        # lockstep (the in-process sim and firmware in the loop): the board runs only while
        # this client reads, so every timeout counts board time, and a board with nothing
        # owed ("quiet") will send nothing until written to
        self.lockstep = bool(getattr(ser, "lockstep", False)) and callable(getattr(ser, "clock",
                                                                                  None))
        self._clock = ser.clock if self.lockstep else time.monotonic
        self._quiet_reads = 0
        self._leftover = b""
        self._partial = b""
        self._corrupt_since = 0
        self._idle = 0
        self._poll = not getattr(ser, "returns_partial", False)
        if self._poll:
            ser.timeout = 0

    def _start_reader(self):
        self._reader = threading.Thread(target=self._read_loop, name=f"bblab-rig-{self.port}",
                                        daemon=True)
        self._reader.start()

    def _read(self):
        """What the port has (up to 4 kB). A port that returns early with what it has
        (the in-process sim) blocks up to its timeout; a pyserial port is polled with a
        zero timeout and a short, growing sleep, because pyserial's read(n) waits for all n
        bytes and socket:// reports at most 1 byte waiting."""
        data = self._ser.read(4096)
        if data or not self._poll:
            self._idle = 0
            if not data and self.lockstep and self._ser.quiet:
                self._quiet_reads += 1
            return data
        self._idle += 1
        time.sleep(min(0.004, 0.0005 * self._idle))
        return data

    def _link_lost(self, exc=None):
        wdg = self.settings.get("LIM WDG", P.DEFAULTS["LIM WDG"])
        return link_lost(self.port, exc, watchdog_ms=wdg)

    def _send(self, line, callback=None):
        return self._send_lines([line], callback)[0]

    def _send_lines(self, lines, callback=None):
        """Send ``lines`` in one write (the rig receives them together, in one period);
        return their pending replies, in order."""
        with self._wlock:
            if self._error is not None:
                raise self._error
            ps = [_Pending(line, callback) for line in lines]
            self._pending.extend(ps)
            try:
                self._ser.write(b"".join(line.encode("ascii") + b"\n" for line in lines))
            except LINK_ERRORS as e:
                for p in ps:
                    self._pending.remove(p)
                self._fail(self._link_lost(e))
                raise self._error from e
            self._last_sent_us = self._board_us
        return ps

    @property
    def _unit(self):
        return "s of board time" if self.lockstep else "s"

    def _wait(self, event, timeout):
        """Wait for ``event`` up to ``timeout`` s of :attr:`_clock` (board time in lockstep);
        in lockstep give up as soon as the reader found the board quiet twice meanwhile.

        Returns
        -------
        bool
            Whether the event is set.
        """
        t0, q0 = self._clock(), self._quiet_reads
        while not event.wait(0.05):
            if self._clock() - t0 > timeout or (self.lockstep and self._quiet_reads >= q0 + 2):
                return event.is_set()
            reader = getattr(self, "_reader", None)
            if reader is not None and not reader.is_alive():   # nobody will set it
                return event.is_set()
        return True

    def _stalled(self, since, quiet0, stall_s):
        """Whether no frame came for ``stall_s`` (of :attr:`_clock`) since ``since``, or, in
        lockstep, the board went quiet (it will send no frame)."""
        last = max(since, self._last_frame_at or since)
        reader = getattr(self, "_reader", None)
        return (self._clock() - last > stall_s
                or (self.lockstep and self._quiet_reads >= quiet0 + 2)
                or (reader is not None and not reader.is_alive()))

    def _fail(self, err, *, stop=False):
        """Record the session's fatal error, finalise the log, wake every waiter; with
        ``stop`` (the link still works) first send ``STOP`` and ``TEL 0``, so the motor is
        not left driven."""
        with self._state:
            if self._error is not None:
                return
            self._error = err
        with self._wlock:
            if stop:
                try:
                    self._ser.write(f"STOP\n{P.tel_line(0)}\n".encode("ascii"))
                    stops = [_Pending("STOP"), _Pending(P.tel_line(0))]
                except LINK_ERRORS:
                    stops = []
            log = self._log
            if log is not None and not log.closed:
                with contextlib.suppress(RigLogError):
                    log.close(status=f"error: {type(err).__name__}: {err}", counts=self.counts())
            while self._pending:
                self._pending.popleft().event.set()
            if stop:
                self._pending.extend(stops)
        run = self._run
        if run is not None and not run.finished:
            run.done.set()

    def _log_failed(self, e):
        """A log could not be written: stop the session (and the motor), keep reading."""
        self._fail(RigLogError(f"{e} The session was stopped: STOP was sent to the rig. Reconnect "
                               "with another log_dir, or log_dir=False.", e.path, e.reason,
                               e.rows), stop=True)

    def _read_loop(self):
        buf = self._leftover
        while not self._closing:
            if buf:
                data, buf = buf, b""
            else:
                try:
                    data = self._read()
                except LINK_ERRORS as e:
                    if not self._closing:
                        self._fail(self._link_lost(e))
                    return
                if not data:
                    continue
            self._partial += data
            *lines, self._partial = self._partial.split(b"\n")
            for line in lines:
                try:
                    self._on_line(line)
                except RigLogError as e:    # the link works: stop, and keep reading replies
                    if self._error is None:
                        self._log_failed(e)
                except RigError as e:
                    self._fail(e)
                    return
                except Exception as e:  # noqa: BLE001 - a bug must stop the session, loudly
                    if self._error is None:
                        err = RigError(f"the client failed on a line from {self.port} "
                                       f"({type(e).__name__}: {e}). The session was stopped: "
                                       "STOP was sent to the rig.")
                        err.__cause__ = e
                        self._fail(err, stop=True)
            if len(self._partial) > 4 * P.FRAME_LEN:
                self.bad_lines += 1
                self._partial = b""

    def _on_line(self, line):
        if line.startswith(b"T"):
            try:
                frame = P.Frame.decode(line)
            except P.FrameError as e:
                self.corrupt += 1
                self._corrupt_since += 1
                if self._run is not None:
                    self._run.events.append((self._run_time(), "corrupt", e.reason))
                return
            self._on_frame(frame)
            return
        reply = P.parse_reply(line)
        if reply.kind == "READY":
            raise RigDisconnected(f"the rig on {self.port} reset unexpectedly (it printed READY); "
                                  "power or cable trouble?")
        if reply.kind == "OTHER":
            self.bad_lines += 1
            return
        if not self._pending:
            self.bad_lines += 1
            return
        p = self._pending.popleft()
        p.reply = reply
        if p.callback is not None:
            p.callback(reply)
        p.event.set()

    def _run_time(self):
        run = self._run
        return 0.0 if run is None else run.run_time(self._board_us)

    def _on_frame(self, f):
        self.frames += 1
        self._last_frame_at = self._clock()
        if self._last_seq is not None:
            # frames missing from seq that did not even arrive corrupt were lost
            lost = max(0, ((f.seq - self._last_seq - 1) & 0xFFFF) - self._corrupt_since)
            if lost:
                self.dropped += lost
                if self._run is not None:
                    self._run.events.append((self._run_time(), "dropped", f"{lost} frame(s)"))
        self._last_seq = f.seq
        self._corrupt_since = 0
        if self._last_t_us is not None:
            self._board_us += (f.t_us - self._last_t_us) & 0xFFFFFFFF
        self._last_t_us = f.t_us
        self._armed = bool(f.flags & P.Flag.ARMED)
        run = self._run
        if self._error is not None:
            return                      # a stopped session: count the frame, nothing more
        if run is not None and not run.finished:
            run.on_frame(self, f, self._board_us)
        else:
            log = self._ensure_log()
            if log is not None:
                log.write(f, time_s=self._board_us * 1e-6, r_m=self.reference,
                          phase="after" if run is not None else "idle")
        if self._armed and self._board_us - self._last_sent_us >= HEARTBEAT_US and not self._error:
            self._send("HB")

    def _ensure_log(self):
        if self.log_dir is False or self._error is not None:
            return None
        if self._log is None or self._log.closed:
            self._log = RunLog(self.log_dir, meta=self._meta(purpose="telemetry"))
        return self._log

    def counts(self):
        """Frames received, dropped, corrupt, and other bad lines, as a dict."""
        return {"frames": self.frames, "dropped": self.dropped, "corrupt": self.corrupt,
                "bad_lines": self.bad_lines}

    def _emergency_stop(self):
        with contextlib.suppress(Exception):     # best effort on the way out
            if self._error is None:
                self._send("STOP")
                self._send(P.tel_line(0))

    def _close_port(self):
        with contextlib.suppress(Exception):
            self._ser.close()
