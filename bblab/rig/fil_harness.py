# rig/fil_harness.py - firmware in the loop: the fil_harness process and its line protocol
"""The ``fil_harness`` process: the compiled Uno sketch in simavr, one step at a time.

The C harness ``firmware/fil/fil_harness.c`` runs the unmodified Uno binary in simavr and
bridges its UART to a pty; :class:`Harness` starts it and speaks its line protocol
(``firmware/fil/README.md``): set the sensor inputs and run n µs (:meth:`Harness.step`,
answered by a :class:`HarnessStep`), write host bytes, query and zero the counters.
"""

from __future__ import annotations

import os
import select
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from .fil_build import _PIN_MACROS, build_harness


def _die_with_parent():
    """On Linux, a ``preexec_fn`` that has the kernel end the harness when the process that
    started it dies, however it dies (SIGKILL included): a harness left running would keep a
    core busy. Only from the main thread (the signal follows the thread that forked, and a
    worker thread may end before the rig is closed). None elsewhere."""
    import sys
    import threading

    if not sys.platform.startswith("linux") or threading.current_thread() is not threading.main_thread():
        return None
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None
    parent = os.getpid()

    def preexec():
        libc.prctl(1, signal.SIGTERM)         # PR_SET_PDEATHSIG
        if os.getppid() != parent:            # the parent died before prctl took effect
            os._exit(1)
    return preexec

__all__ = [
    "STEP_US",
    "Harness",
    "HarnessError",
    "HarnessStep",
]

STEP_US = 1000
"""Lockstep step (µs): the plant and the AVR exchange inputs and outputs every 1 ms."""


class HarnessError(RuntimeError):
    """The harness process failed, refused a line, or stopped answering."""


@dataclass(frozen=True)
class HarnessStep:
    """The harness's answer to one step.

    Attributes
    ----------
    duty : int
        Motor PWM duty (0 … 255).
    reverse : bool
        Direction pin (high: negative voltage).
    cycle : int
        AVR cycles since reset.
    rx_bytes, tx_bytes : int
        Bytes delivered to / sent by the AVR's UART so far.
    triggers : int
        PING trigger pulses so far.
    tx : bytes
        Bytes the AVR sent during this step (with ``tap``; else b"").
    rx : bytes
        Host bytes that reached the AVR's UART during this step (with ``tap``; else b"").
    avg_duty : float or None
        The signed duty (−255 … 255, negative with the direction pin high) averaged over the
        step's cycles: what the motor gets from a PWM written mid-step.
    rise : int
        Cycle at which the last control step began (the timing probe's rising edge; 0: none).
    unread : int
        Bytes sent to the pty that its host has not read yet (0 without a pty): in a queue
        ``FIONREAD`` sees, or sent since the host's last read (firmware/fil/README.md).
    pending : int
        Host bytes (pty or ``W``) waiting for the simulated wire.
    resets : int
        Resets of the AVR so far (``R``, a host opening the pty, the sketch's own).
    hosts : int
        Hosts that have the pty open.

    Examples
    --------
    >>> HarnessStep(32, False, 16000, 0, 23, 1).duty
    32
    >>> HarnessStep(32, True, 16000, 0, 23, 1).volts(12.0)
    -1.5058823529411764
    """

    duty: int
    reverse: bool
    cycle: int
    rx_bytes: int
    tx_bytes: int
    triggers: int
    tx: bytes = b""
    rx: bytes = b""
    avg_duty: float | None = None
    rise: int = 0
    unread: int = 0
    pending: int = 0
    resets: int = 0
    hosts: int = 0

    def volts(self, supply_v):
        """The motor voltage over the step (V): the averaged duty / 255 · ``supply_v`` (the
        duty at the step's end when the harness does not average)."""
        d = self.avg_duty
        if d is None:
            d = -self.duty if self.reverse else self.duty
        return d / 255.0 * supply_v


class Harness:
    """The ``fil_harness`` process running one ``.elf``.

    Parameters
    ----------
    elf : str or Path
        The Uno firmware.
    pins : dict, optional
        Harness pin options (:func:`sketch_pins`); default the reference pinout.
    pty : bool
        Bridge the UART to a pty (:attr:`pty`); False: only :meth:`write` reaches it.
    tap : bool
        Return the bytes the AVR sends in :attr:`HarnessStep.tx`.
    step_symbol : str, optional
        Also time every call of this firmware function (``Q`` field ``step_*``).
    sim_tag : str, optional
        Say to the host that the board is simulated (protocol v1.1): append
        `` sim=<sim_tag>`` to every ``READY``/``VER`` line on the pty and in the tapped bytes
        (``--sim-tag``); None: pass the firmware's bytes unchanged.
    link : str or Path, optional
        Also make this symlink to the pty (``--link``), removed when the harness exits; no
        link by default (the pty's own name is in :attr:`pty`).
    timeout_s : float
        Longest wait for an answer (s).

    Raises
    ------
    FilUnavailable
        The harness cannot be built.
    HarnessError
        It did not start (bad ``.elf``, bad pin).

    Examples
    --------
    >>> with Harness("firmware/build/bblab_rig.elf", tap=True) as h:   # doctest: +SKIP
    ...     r = h.step(2400.0, 2903, 1000)
    ...     print(h.pty, r.duty)
    /dev/pts/3 0
    """

    def __init__(self, elf, *, pins=None, pty=True, tap=False, step_symbol=None, sim_tag=None,
                 link=None, timeout_s=10.0):
        elf = Path(elf).expanduser()
        if not elf.is_file():
            raise FileNotFoundError(f"elf = {str(elf)!r} does not exist; build it with "
                                    "bblab.rig.fil.build_firmware() or `make -C firmware`")
        exe = build_harness()
        cmd = [str(exe)]
        for k, v in (pins or {}).items():
            if k not in _PIN_MACROS:
                raise ValueError(f"pins[{k!r}] is not a harness option; allowed: {sorted(_PIN_MACROS)}")
            cmd += [f"--{k}", str(int(v))]
        if not pty:
            cmd.append("--no-pty")
        if tap:
            cmd.append("--tap")
        if step_symbol:
            cmd += ["--step-symbol", step_symbol]
        if sim_tag:
            cmd += ["--sim-tag", str(sim_tag)]
        if link:
            cmd += ["--link", str(Path(link).expanduser())]
        cmd.append(str(elf))
        self.timeout_s = float(timeout_s)
        self.tap = bool(tap)
        self._err = tempfile.TemporaryFile()  # noqa: SIM115 - closed in close()
        self._buf = bytearray()
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=self._err, bufsize=0,
                                      preexec_fn=_die_with_parent())
        head = self._readline().split()
        if len(head) < 2 or head[0] != "FIL":
            raise HarnessError(f"the harness did not start: {' '.join(head)} {self.stderr()}")
        info = dict(w.split("=", 1) for w in head[2:] if "=" in w)
        self.freq_hz = int(info.get("freq", 16000000))
        self.pty = None if info.get("pty", "-") == "-" else info["pty"]
        self.cycle = 0

    def stderr(self):
        """What the harness and simavr printed on stderr so far (str)."""
        self._err.seek(0)
        return self._err.read().decode("utf-8", "replace").strip()

    def _readline(self):
        fd = self._proc.stdout.fileno()
        deadline = time.monotonic() + self.timeout_s
        while (i := self._buf.find(b"\n")) < 0:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise HarnessError(f"the harness gave no answer within {self.timeout_s} s")
            chunk = os.read(fd, 65536)
            if not chunk:
                raise HarnessError(f"the harness exited (code {self._proc.wait()}): {self.stderr()}")
            self._buf += chunk
        line = self._buf[:i].decode("ascii", "replace")
        del self._buf[:i + 1]
        if line.startswith("ERR"):
            raise HarnessError(f"the harness refused a line: {line}")
        return line

    def _send(self, line):
        try:
            self._proc.stdin.write(line.encode("ascii") + b"\n")
        except (BrokenPipeError, ValueError, OSError) as e:
            raise HarnessError(f"the harness is gone: {self.stderr()}") from e

    def step(self, tilt_mv, echo_us, n_us=STEP_US):
        """Set the sensor inputs and run the AVR ``n_us`` µs.

        Parameters
        ----------
        tilt_mv : float
            Tilt-sensor output on the tilt ADC pin (mV, 0 … 5000).
        echo_us : float
            Width of the PING echo that answers the next trigger (µs, to the AVR cycle; 0 = no
            echo).
        n_us : int
            Simulated time to run (µs, ≥ 1; keep ≤ 1000 for lockstep).

        Returns
        -------
        HarnessStep
        """
        self._send(f"S {float(tilt_mv):.1f} {float(echo_us):.4f} {int(n_us)}")
        line = self._readline()
        tx = rx = b""
        if line.startswith("X "):
            tx = bytes.fromhex(line[2:])
            line = self._readline()
        if line.startswith("I "):
            rx = bytes.fromhex(line[2:])
            line = self._readline()
        w = line.split()
        if w[0] != "P" or len(w) not in (7, 13):
            raise HarnessError(f"unexpected harness answer {line!r}")
        self.cycle = int(w[3])
        more = ((float(w[7]), *(int(v) for v in w[8:13])) if len(w) == 13
                else (None, 0, 0, 0, 0, 0))
        return HarnessStep(int(w[1]), w[2] == "1", int(w[3]), int(w[4]), int(w[5]), int(w[6]), tx,
                           rx, *more)

    def link(self):
        """The host link now (``B``), without running the AVR.

        Returns
        -------
        dict
            ``unread`` (bytes the host has not read), ``pending`` (host bytes not on the
            wire yet), ``resets``, ``hosts`` (as in :class:`HarnessStep`).
        """
        self._send("B")
        line = self._readline()
        w = line.split()
        if len(w) != 5 or w[0] != "B":
            raise HarnessError(f"unexpected harness answer {line!r}")
        return dict(zip(("unread", "pending", "resets", "hosts"), (int(v) for v in w[1:])))

    def write(self, data):
        """Queue host bytes on the simulated serial wire (they arrive at 115200 baud)."""
        data = data.encode("ascii") if isinstance(data, str) else bytes(data)
        for i in range(0, len(data), 2048):
            self._send("W " + data[i:i + 2048].hex().upper())
            self._readline()

    def query(self):
        """The harness counters and timing measurements (``Q``) as a dict of ints."""
        self._send("Q")
        line = self._readline()
        return {k: int(v) for k, v in (w.split("=", 1) for w in line.split()[1:])}

    def reset(self):
        """Reset the AVR (``R``): a power cycle, as the Uno's DTR auto-reset; host bytes in
        flight are lost, and the sketch boots and prints ``READY`` again."""
        self._send("R")
        self._readline()

    def zero(self):
        """Restart the timing measurements (``Z``)."""
        self._send("Z")
        self._readline()

    def close(self):
        """Stop the harness (idempotent)."""
        if self._proc.poll() is None:
            try:
                self._send("X")
                self._proc.wait(timeout=5)
            except (HarnessError, subprocess.TimeoutExpired):
                self._proc.kill()
                self._proc.wait()
        for f in (self._proc.stdin, self._proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        self._err.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
