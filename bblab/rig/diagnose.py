# rig/diagnose.py - one-call rig check: port, firmware, sensors, loop rate, overruns
"""``diagnose_rig(port)``: what a TA asks first when a rig misbehaves.

It connects (``"sim"``, a port, or auto-detection), reads the versions, records one
second of idle telemetry (motor off) and reports whether each sensor responds, the loop
rate measured from the board's own clock (``t`` of the frames; the report's rig fell to
10 Hz when serial prints slowed it) and the firmware's counters (``STAT``).
"""

from __future__ import annotations

import numpy as np

from . import protocol as P

__all__ = ["diagnose_rig", "summary"]


def diagnose_rig(port="sim", *, duration_s=1.0, **connect_options):
    """Check a rig and return a flat, printable report.

    Parameters
    ----------
    port : str or None
        ``"sim"`` (default), a device or URL, or None for ``$BBLAB_PORT``/auto-detection.
    duration_s : float
        Seconds of telemetry to record (board time).
    **connect_options
        Passed to :meth:`bblab.rig.Rig.connect` (e.g. ``seed`` for the sim).

    Returns
    -------
    dict
        ``ok`` (bool), ``port``, ``firmware``, ``protocol``, ``tilt_sensor``, ``ping``
        (each ``"ok …"`` or the problem), ``loop_rate_hz``, ``overruns``, ``max_step_us``,
        ``frames``, ``dropped``, ``corrupt``; on failure ``error`` says why.

    Examples
    --------
    >>> d = diagnose_rig("sim", log_dir=False)
    >>> d["ok"], d["firmware"], d["loop_rate_hz"], d["overruns"]
    (True, '1.1.0', 100.0, 0)
    """
    from .client import Rig, RigError

    out = {"ok": False, "port": port if port is not None else "auto"}
    try:
        with Rig.connect(port, **connect_options) as rig:
            out["port"] = rig.port
            out["protocol"], out["firmware"] = rig.protocol, rig.firmware
            frames = rig.record(duration_s)
            stat = rig.stats()
            counts = rig.counts()
    except RigError as e:
        out["error"] = str(e)
        return out
    if len(frames) < 2:
        out["error"] = "no telemetry received"
        return out
    t = np.array([f.t_us for f in frames], dtype=np.int64)
    dt = np.diff(t) % (1 << 32)
    rate = 1e6 / float(np.mean(dt))
    adc = np.array([f.adc for f in frames])
    echo = np.array([f.echo_us for f in frames])
    valid = np.array([P.echo_valid(e) for e in echo])
    theta = np.array([f.si()["thm"] for f in frames])
    x = np.array([f.si()["xm"] for f in frames])
    if np.all((adc == 0) | (adc >= P.ADC_MAX)):
        tilt = f"no reading: ADC stuck at {int(adc[0])} (wiring or supply?)"
    else:
        tilt = f"ok, theta = {np.degrees(np.median(theta)):+.1f} deg"
    if not valid.any():
        ping = "no echo: ball missing or PING unplugged"
    elif not valid.all():
        ping = f"intermittent: {100 * valid.mean():.0f} % of echoes valid"
    else:
        ping = f"ok, x = {np.median(x):+.3f} m"
    out.update(tilt_sensor=tilt, ping=ping, loop_rate_hz=round(rate, 2), overruns=stat["ovr"],
               max_step_us=stat["maxus"], frames=counts["frames"], dropped=counts["dropped"],
               corrupt=counts["corrupt"])
    out["ok"] = bool(tilt.startswith("ok") and ping.startswith("ok")
                     and abs(rate - P.RATE_HZ) < 1.0 and stat["ovr"] == 0)
    return out


def summary(report):
    """The report of :func:`diagnose_rig` as printable lines.

    Examples
    --------
    >>> print(summary({"ok": False, "port": "COM3", "error": "no rig found"}))
    rig on COM3: PROBLEM
      error: no rig found
    """
    lines = [f"rig on {report.get('port')}: {'OK' if report.get('ok') else 'PROBLEM'}"]
    for key in ("firmware", "protocol", "tilt_sensor", "ping", "loop_rate_hz", "overruns",
                "max_step_us", "frames", "dropped", "corrupt", "error"):
        if key in report:
            lines.append(f"  {key}: {report[key]}")
    return "\n".join(lines)
