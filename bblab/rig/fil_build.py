# rig/fil_build.py - firmware in the loop: find the tools, build the simavr harness and a sketch
"""Building for firmware in the loop: the simavr harness and the Uno sketch.

* :func:`missing_tools`: what this machine lacks (simavr, its headers, a C compiler,
  the AVR toolchain, the Arduino core), as readable strings.
* :func:`build_harness`: ``firmware/fil/build/fil_harness`` (``firmware/fil/Makefile``).
* :func:`build_firmware`: an Uno sketch's ``.elf`` (``firmware/Makefile``).
* :func:`sketch_pins`: the harness pin options from a sketch's ``pins.h``.
* :func:`firmware_dir`, :class:`FilUnavailable`.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

__all__ = [
    "FilUnavailable",
    "build_firmware",
    "build_harness",
    "firmware_dir",
    "missing_tools",
    "sketch_pins",
]


class FilUnavailable(RuntimeError):
    """simavr, its headers, a C compiler, the AVR toolchain or the firmware sources are missing."""


def firmware_dir():
    """The repository's ``firmware/`` folder (``$BBLAB_FIRMWARE_DIR`` overrides it).

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> firmware_dir().name
    'firmware'
    """
    env = os.environ.get("BBLAB_FIRMWARE_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "firmware"


def missing_tools(*, sketch=True):
    """What firmware-in-the-loop lacks on this machine, as readable strings ([] = nothing).

    Parameters
    ----------
    sketch : bool
        Also check the AVR toolchain needed to build a sketch.

    Returns
    -------
    list of str

    Examples
    --------
    >>> isinstance(missing_tools(), list)
    True
    """
    out = []
    if os.name != "posix":
        out.append("a POSIX system (the harness serves a pty)")
    for tool in ("make", "cc"):
        if shutil.which(tool) is None:
            out.append(f"{tool} (apt install build-essential)")
    inc = Path("/usr/include/simavr")
    if not (inc / "sim_avr.h").exists() and not _pkg_config_ok():
        out.append("simavr headers (apt install simavr libsimavr-dev libelf-dev)")
    if not (firmware_dir() / "fil" / "fil_harness.c").exists():
        out.append(f"the harness source {firmware_dir() / 'fil' / 'fil_harness.c'}")
    if sketch:
        for tool in ("avr-g++", "avr-gcc"):
            if shutil.which(tool) is None:
                out.append(f"{tool} (apt install gcc-avr avr-libc)")
        if not Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino").is_dir():
            out.append("the Arduino AVR core (apt install arduino-core-avr)")
    return out


def _pkg_config_ok():
    if shutil.which("pkg-config") is None:
        return False
    return subprocess.run(["pkg-config", "--exists", "simavr", "simavrparts"], check=False).returncode == 0


def _make(args, what):
    try:
        r = subprocess.run(["make", *args], check=False, capture_output=True, text=True,
                           timeout=600)
    except FileNotFoundError as e:
        raise FilUnavailable(f"cannot build {what}: make is not installed") from e
    if r.returncode != 0:
        tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-15:])
        raise FilUnavailable(f"building {what} failed (make {' '.join(args)}):\n{tail}")
    return r.stdout


def build_harness(*, force=False):
    """Build ``firmware/fil/build/fil_harness`` if it is missing or older than its sources.

    Parameters
    ----------
    force : bool
        Rebuild even when up to date.

    Returns
    -------
    pathlib.Path
        The harness executable.

    Raises
    ------
    FilUnavailable
        A tool or header is missing, or the build failed (the message has the compiler's
        last lines).

    Examples
    --------
    >>> build_harness().name                         # doctest: +SKIP
    'fil_harness'
    """
    missing = missing_tools(sketch=False)
    if missing:
        raise FilUnavailable("firmware-in-the-loop needs: " + "; ".join(missing))
    d = firmware_dir() / "fil"
    _make(["-C", str(d), *(["-B"] if force else [])], "the simavr harness")
    return d / "build" / "fil_harness"


def build_firmware(sketch=None, *, build_dir=None, extra_flags=""):
    """Compile an Uno sketch with ``firmware/Makefile`` (avr-g++ and Debian's Arduino core).

    Parameters
    ----------
    sketch : str or Path, optional
        Sketch folder holding ``<folder name>.ino`` (default ``firmware/bblab_rig``).
    build_dir : str or Path, optional
        Output folder (default ``firmware/build``).
    extra_flags : str
        Extra compiler flags, e.g. ``"-DBBLAB_SHIELD=BBLAB_SHIELD_ARDUMOTO"``.

    Returns
    -------
    pathlib.Path
        The ``.elf`` (``<build_dir>/<folder name>.elf``).

    Raises
    ------
    FilUnavailable
        The toolchain is missing, the sketch folder has no ``.ino``, the build failed or
        the sketch is over its flash/RAM budget.

    Examples
    --------
    >>> build_firmware("~/my_rig").name              # doctest: +SKIP
    'my_rig.elf'
    """
    fw = firmware_dir()
    sk = Path(sketch).expanduser().resolve() if sketch is not None else fw / "bblab_rig"
    if not (sk / f"{sk.name}.ino").exists():
        raise FilUnavailable(f"sketch = {str(sk)!r} has no {sk.name}.ino; a sketch folder holds "
                             "<folder name>.ino")
    missing = missing_tools(sketch=True)
    if missing:
        raise FilUnavailable("building a sketch needs: " + "; ".join(missing))
    bd = Path(build_dir).expanduser().resolve() if build_dir is not None else fw / "build"
    args = ["-C", str(fw), f"SKETCH={sk}", f"BUILD={bd}"]
    if extra_flags:
        args.append(f"EXTRA_FLAGS={extra_flags}")
    _make(args, f"the sketch {sk.name}")
    return bd / f"{sk.name}.elf"


_PIN_MACROS = {"tilt": "BBLAB_TILT_ADC", "ping": "BBLAB_PIN_PING", "pwm": "BBLAB_PIN_PWM",
               "dir": "BBLAB_PIN_DIR", "brake": "BBLAB_PIN_BRAKE", "probe": "BBLAB_PIN_PROBE",
               "baud": "BBLAB_BAUD"}


def sketch_pins(sketch=None, *, extra_flags=""):
    """The harness pin options from a sketch's ``pins.h``, evaluated by the C preprocessor.

    Parameters
    ----------
    sketch : str or Path, optional
        Sketch folder (default ``firmware/bblab_rig``); without a ``pins.h`` the harness's
        defaults (the reference pinout) apply and this returns ``{}``.
    extra_flags : str
        The flags the sketch is built with (a shield choice changes the pins).

    Returns
    -------
    dict
        Harness option → Arduino pin number (``"tilt"``: ADC channel; -1 = none).

    Examples
    --------
    >>> sketch_pins().get("ping", 7)
    7
    """
    sk = Path(sketch).expanduser() if sketch is not None else firmware_dir() / "bblab_rig"
    hdr = sk / "pins.h"
    if not hdr.exists() or shutil.which("cc") is None:
        return {}
    r = subprocess.run(["cc", "-E", "-dM", "-x", "c", *extra_flags.split(), str(hdr)],
                       check=False, capture_output=True, text=True)
    if r.returncode != 0:
        raise FilUnavailable(f"cannot read the pins of {hdr}: {r.stderr.strip()}")
    defs = {}
    for line in r.stdout.splitlines():
        parts = line.split(None, 2)
        if len(parts) == 3 and parts[0] == "#define":
            defs[parts[1]] = parts[2].strip()
    out = {}
    for opt, macro in _PIN_MACROS.items():
        if macro in defs:
            try:
                out[opt] = int(defs[macro].strip("()").replace(" ", ""), 0)
            except ValueError:
                pass
    return out
