# rig/fil.py - firmware in the loop: the compiled Uno sketch in simavr against the simulated plant
"""Firmware in the loop: the rig's real ``.elf`` in simavr, driving :class:`bblab.simulate.Plant`.

The C harness ``firmware/fil/fil_harness.c`` runs the unmodified Uno binary in simavr and
bridges its UART to a pty; these modules build it, start it and close the loop in
lockstep, one step of at most 1 ms at a time:

    plant state → tilt mV, PING echo µs ─► harness (AVR runs n µs) ─► PWM duty, DIR ─► volts → plant

This module gathers them under one name (``from bblab.rig import fil``) and serves:

* :class:`Harness`: the harness process and its line protocol (``firmware/fil/README.md``);
  :mod:`bblab.rig.fil_harness`.
* :class:`FirmwareRig`: harness + plant + sensors (:mod:`bblab.rig.fil_rig`). Either serve it (:meth:`~FirmwareRig.start`,
  then ``bblab.rig.Rig.connect(fr.port)`` on the pty, paced to real time), or script it
  deterministically (:meth:`~FirmwareRig.command`, :meth:`~FirmwareRig.advance`).
* :class:`FilBoard`: a FirmwareRig behind the client's in-process transport, in lockstep
  (:mod:`bblab.rig.fil_link`): ``bblab.rig.Rig.connect("fil", elf=...)`` runs a session that
  is bit-for-bit repeatable whatever the host's speed, its timeouts in board time.
* :func:`measure_timing`: cycles per control step, CPU load of the 100 Hz loop and the
  simulation speed relative to real time, from a closed-loop run (:mod:`bblab.rig.fil_timing`);
  :func:`measure_modes` for each controller mode of protocol v1.2 (:func:`mode_lines`).
* :func:`serve`: ``bblab rig serve --firmware bblab_rig.elf``.
* :func:`build_harness`, :func:`build_firmware`, :func:`sketch_pins`, :func:`missing_tools`
  (:mod:`bblab.rig.fil_build`).

POSIX only (a pty); needs ``simavr libsimavr-dev libelf-dev`` and a C compiler, and
``gcc-avr avr-libc arduino-core-avr`` to build a sketch.
"""

from __future__ import annotations

import time
from pathlib import Path

from .fil_build import (
    FilUnavailable,
    build_firmware,
    build_harness,
    firmware_dir,
    missing_tools,
    sketch_pins,
)
from .fil_harness import STEP_US, Harness, HarnessError, HarnessStep
from .fil_link import FilBoard
from .fil_rig import FirmwareRig
from .fil_timing import (
    MODES,
    StepTiming,
    arm_closed_loop,
    default_gains,
    measure_modes,
    measure_timing,
    mode_lines,
)

__all__ = [
    "MODES",
    "STEP_US",
    "FilBoard",
    "FilUnavailable",
    "FirmwareRig",
    "Harness",
    "HarnessError",
    "HarnessStep",
    "StepTiming",
    "arm_closed_loop",
    "build_firmware",
    "build_harness",
    "default_gains",
    "firmware_dir",
    "measure_modes",
    "measure_timing",
    "missing_tools",
    "mode_lines",
    "serve",
    "sketch_pins",
]


def serve(elf, *, seed=0, speedup=None, print_fn=print, duration_s=None, pins=None,
          disturb=None, lockstep=True):
    """``bblab rig serve --firmware ELF``: serve the real firmware, against the plant, on a pty.

    Builds the harness if needed, starts the firmware in lockstep with the simulated plant
    and prints the pty to connect to (``bblab.rig.Rig.connect(path)``, or any serial
    terminal at 115200 baud). Opening the pty resets the simulated Uno, as the DTR
    auto-reset does, so the host sees ``READY`` (and the plant starts afresh). Board time
    runs in lockstep with the host (:meth:`FirmwareRig.start`): never ahead of what it has
    read, and not while the board owes it nothing. Runs until Ctrl-C (or ``duration_s``).

    Parameters
    ----------
    elf : str or Path
        The sketch's ``.elf`` (``make -C firmware SKETCH=...``).
    seed : int
        Sensor-noise seed.
    speedup : float, optional
        Simulated seconds per wall-clock second; None = real time.
    print_fn : callable
        Where the lines go (the first is the pty path alone).
    duration_s : float, optional
        Stop after this long (wall-clock s); None = until Ctrl-C.
    pins : dict, optional
        Harness pin options (default: the reference sketch's ``pins.h``).
    disturb : bblab.simulate.disturb.Disturbances or str, optional
        Disturbances and faults (``bblab rig serve --disturb``).
    lockstep : bool
        See :meth:`FirmwareRig.start`.

    Returns
    -------
    int
        Exit code: 0, 1 when the loop failed, 2 for bad input or a missing tool.

    Examples
    --------
    >>> serve("firmware/build/bblab_rig.elf")          # doctest: +SKIP
    /dev/pts/4
    firmware in the loop: bblab_rig.elf in simavr (16 MHz ATmega328P) against the simulated ...
    """
    if elf is None or not Path(elf).is_file():
        print_fn(f"error: firmware = {str(elf)!r} is not a file; build one with "
                 "`make -C firmware` (firmware/build/bblab_rig.elf)")
        return 2
    try:
        fr = FirmwareRig(elf, seed=seed, pins=pins, record=False, disturb=disturb)
    except (FilUnavailable, HarnessError, ValueError) as e:
        print_fn(f"error: {e}")
        return 2
    with fr:
        try:
            fr.start(speedup, lockstep=lockstep)
        except ValueError as e:
            print_fn(f"error: {e}")
            return 2
        print_fn(fr.port)
        print_fn(f"firmware in the loop: {Path(elf).name} in simavr (16 MHz ATmega328P) against the "
                 f"simulated plant, {'real time' if speedup is None else f'x{speedup:g}'} at most"
                 f"{', in lockstep with the host' if lockstep else ''}; opening the port resets "
                 "the board; Ctrl-C stops")
        if fr.disturb.spec:
            print_fn(f"disturbances (t = 0 at the first ARMED frame after START): "
                     f"{fr.disturb.spec}")
        t_end = None if duration_s is None else time.monotonic() + float(duration_s)
        warned = False
        try:
            while t_end is None or time.monotonic() < t_end:
                time.sleep(0.1)
                if fr.error is not None:
                    break
                if not warned and fr.lag_s > 0.25:
                    warned = True
                    print_fn(f"warning: the simulation runs behind real time ({fr.lag_s:.2f} s)")
        except KeyboardInterrupt:
            pass
        try:
            fr.stop()
        except HarnessError as e:
            print_fn(f"error: {e}")
            return 1
    return 0
