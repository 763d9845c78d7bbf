# cli/rig.py - `bblab rig ports | serve | step | diagnose`: a thin face over bblab.rig
"""``bblab rig``: list ports, serve the simulated rig, run a step, diagnose a rig.

* ``bblab rig ports``: serial ports, the known rig USB ids marked ``*``.
* ``bblab rig serve [--pty] [--speedup X] [--seed S]
  [--fault drop=P,corrupt=P,disconnect=T,disconnect_after=N] [--disturb SPEC]
  [--firmware ELF]``: serve the simulated rig (or the real firmware in simavr); prints the
  URL (or the pty path) to connect to, then serves until Ctrl-C. ``--disturb`` takes
  :mod:`bblab.simulate.disturb`'s spec, e.g. ``"kick:t=2,dv=0.05;deadband:V=0.8"`` or its
  JSON, the same for both.
* ``bblab rig step [--port P] [--reference R] [--duration S] [--poles …|--gains …]``: a
  closed-loop step with the report's design (poles −6±6j, −20, −60) by default; prints
  the metrics (``--json`` for JSON).
* ``bblab rig diagnose [--port P]``: port, firmware, sensors, loop rate, overruns.

The port defaults to ``$BBLAB_PORT``, else ``sim``.
"""

from __future__ import annotations

import errno
import json
import os
import sys

__all__ = ["register", "run", "run_diagnose", "run_ports", "run_serve", "run_step"]


_PORTS = "1 … 65535, or 0 for any free port"


def _port_default():
    return os.environ.get("BBLAB_PORT") or "sim"


def register(sub):
    p = sub.add_parser("rig", help="the lab rig: ports, simulated rig server, step, diagnose")
    rs = p.add_subparsers(dest="rig_command", metavar="ACTION")

    a = rs.add_parser("ports", help="list serial ports (known rig USB ids marked *)")
    a.set_defaults(func=run_ports)

    a = rs.add_parser("serve", help="serve the simulated rig on socket://127.0.0.1:PORT or a pty")
    a.add_argument("--pty", action="store_true", help="serve on a pty (POSIX) instead of TCP")
    a.add_argument("--speedup", type=float, default=1.0,
                   help="board seconds per wall second (default 1: real time; on a pty, at most)")
    a.add_argument("--real-time", action="store_true",
                   help="on a pty (and with --firmware): board time runs on while the host "
                        "thinks or lags, as on a rig; default there: lockstep, the board runs "
                        "only once the host has read what it sent (TCP is always real time)")
    a.add_argument("--seed", type=int, default=0, help="seed of sensor noise and faults")
    a.add_argument("--fault", default="", metavar="drop=P,corrupt=P,disconnect_after=N",
                   help="inject faults: frame loss and corruption probabilities; drop the link "
                        "after N frames sent (disconnect_after=N) or T board seconds after "
                        "power-on (disconnect=T)")
    a.add_argument("--disturb", default="", metavar="SPEC",
                   help="disturbances and faults on the run clock (t = 0 at the first ARMED "
                        "frame after START): kick:t=S,dv=M/S; push:t=S,a=M/S2[,dur=S]; "
                        "dropout:t=S,dur=S; burst:t=S,dur=S,sigma=M; drift:[t=S,]rate=MV/S"
                        "[,dur=S]; deadband:V=V; seed=N, joined by ';' (or the JSON form); "
                        "the same spec as bblab.simulate.simulate(disturb=...)")
    a.add_argument("--tcp-port", type=int, default=0,
                   help="TCP port, 1 … 65535 (default 0: any free one)")
    a.add_argument("--variant", choices=("published", "corrected"), default="published")
    a.add_argument("--firmware", metavar="ELF", default=None,
                   help="serve the REAL compiled sketch in simavr against the plant (firmware in the "
                        "loop) on a pty, instead of the Python port; see firmware/fil/README.md")
    a.set_defaults(func=run_serve)

    a = rs.add_parser("step", help="run a closed-loop step and print its metrics")
    a.add_argument("--port", default=None, help="sim, a device or a URL (default $BBLAB_PORT or sim)")
    a.add_argument("--reference", type=float, default=0.05, help="step target (m), default 0.05")
    a.add_argument("--duration", type=float, default=3.0, help="recorded length (s), default 3")
    g = a.add_mutually_exclusive_group()
    g.add_argument("--poles", nargs=4, metavar="P", default=["-6+6j", "-6-6j", "-20", "-60"],
                   help="closed-loop poles for bblab.design.place (default -6±6j, -20, -60)")
    g.add_argument("--gains", nargs=4, type=float, metavar="K", help="K directly (V/m, V s/m, V/rad, V s/rad)")
    a.add_argument("--nbar", type=float, default=None, help="reference gain (default: the design's)")
    a.add_argument("--angle-limit", type=float, default=1.5,
                   help="LIM TH (rad), default 1.5: the published model's θ swings past 1 rad")
    a.add_argument("--seed", type=int, default=0, help="seed of the simulated rig")
    a.add_argument("--json", action="store_true", help="print JSON")
    a.add_argument("--csv", metavar="FILE", help="also write the run as CSV (SimResult layout)")
    a.set_defaults(func=run_step)

    a = rs.add_parser("diagnose", help="port, firmware version, sensors, loop rate, overruns")
    a.add_argument("--port", default=None, help="sim, a device or a URL (default $BBLAB_PORT or sim)")
    a.add_argument("--json", action="store_true", help="print JSON")
    a.set_defaults(func=run_diagnose)
    p.set_defaults(func=run, _rig_parser=p)


def run(args):
    """``bblab rig`` without an action: print its help."""
    args._rig_parser.print_help()
    return 2


def run_ports(args):
    from ..rig import ports

    found = ports.list_ports()
    if not found:
        print("no serial ports")
    for p in found:
        mark = "*" if p.usb_id else " "
        what = str(p.usb_id) if p.usb_id else p.description
        print(f"{mark} {p.device:<24} {what}")
    if found and not any(p.usb_id for p in found):
        print("no port has a known rig USB id (bblab rig serve runs a simulated one)")
    return 0


def _stop_on_sigterm(signum, frame):
    """SIGTERM (``kill``, a test's ``terminate()``, a service manager) ends the server as
    Ctrl-C does: through its ``finally``, so the simulated board and the harness stop too."""
    raise KeyboardInterrupt


def run_serve(args):
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop_on_sigterm)
    if args.firmware:
        from ..rig import fil

        if args.fault or args.tcp_port or args.variant != "published":
            raise ValueError("--fault, --tcp-port and --variant apply to the simulated rig only, "
                             "not with --firmware")
        return fil.serve(args.firmware, seed=args.seed, speedup=args.speedup,
                         disturb=args.disturb or None, lockstep=not args.real_time)

    from ..rig.simlink import SimServer
    from ..rig.simrig import Faults, SimRig
    from ..simulate.disturb import Disturbances

    faults = Faults.parse(args.fault)
    disturb = Disturbances.parse(args.disturb, seed=None) if args.disturb else None
    if not (args.speedup > 0):
        raise ValueError(f"--speedup = {args.speedup!r} is out of range; allowed: > 0")
    if not (0 <= args.tcp_port <= 65535):
        raise ValueError(f"--tcp-port = {args.tcp_port} is out of range; allowed: {_PORTS}")
    rig = SimRig(variant=args.variant, seed=args.seed, faults=faults, disturb=disturb)
    try:
        srv = SimServer(rig, speedup=args.speedup, pty=args.pty, port=args.tcp_port,
                        lockstep=args.pty and not args.real_time)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise ValueError(f"--tcp-port = {args.tcp_port} is in use (another program listens "
                             f"on it); allowed: a free port, {_PORTS}") from None
        raise ValueError(f"--tcp-port = {args.tcp_port} cannot be used: {e.strerror or e}; "
                         f"allowed: {_PORTS}") from None
    print(srv.url, flush=True)
    pace = ("in lockstep with its host, at most speedup" if srv.lockstep else "speedup")
    print(f"simulated rig (seed {args.seed}, {pace} {args.speedup:g}); connect with "
          f"Rig.connect({srv.url!r}) or BBLAB_PORT={srv.url}; Ctrl-C stops", file=sys.stderr,
          flush=True)
    if disturb:
        print(f"disturbances (run clock: t = 0 at the first ARMED frame after START): {disturb}",
              file=sys.stderr, flush=True)
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        srv.stop()
    return 0


def _design(args):
    from .. import design, model

    if args.gains is not None:
        return list(args.gains), args.nbar
    try:
        poles = [complex(p.replace(" ", "")) for p in args.poles]
    except ValueError:
        raise ValueError(f"--poles = {args.poles!r} is not allowed; allowed: four numbers such "
                         "as -6+6j -6-6j -20 -60") from None
    d = design.place(model.linear(), poles)
    return d, args.nbar


def run_step(args):
    from ..rig import Rig, RigError

    port = args.port or _port_default()
    design_, nbar = _design(args)
    opts = {"seed": args.seed} if port == "sim" else {}
    try:
        with Rig.connect(port, **opts) as rig:
            rig.set_design(design_, nbar)
            rig.set_limits(angle_rad=args.angle_limit)
            res = rig.step_experiment(args.reference, duration_s=args.duration)
    except RigError as e:
        print(f"bblab rig step: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    if args.csv:
        res.to_csv(args.csv)
    m = res.metrics
    out = {"port": port, "K": res.meta["K"], "Nbar": res.meta["Nbar"],
           "reference_m": args.reference, "samples": int(res.time.size),
           "metrics": m.to_dict() if m is not None else None,
           "counts": res.meta["counts"], "events": res.events}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"step to {args.reference:+.3f} m on {port}: {res.time.size} samples")
        if m is not None:
            print(f"  overshoot {m.overshoot_pct:.1f} %, settling {m.settling_time_s:.2f} s, "
                  f"steady-state error {100 * m.steady_state_error:+.1f} %, "
                  f"peak |u| {m.peak_control_V:.2f} V")
        c = res.meta["counts"]
        print(f"  frames {c['frames']}, dropped {c['dropped']}, corrupt {c['corrupt']}")
        for t, name, detail in res.events:
            print(f"  event at {t:.2f} s: {name} {detail}")
    return 0


def run_diagnose(args):
    from ..rig.diagnose import diagnose_rig, summary

    report = diagnose_rig(args.port or _port_default())
    print(json.dumps(report, indent=2) if args.json else summary(report))
    return 0 if report["ok"] else 1
