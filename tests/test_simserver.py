"""The simulated rig served on a pty runs in lockstep with its host (bblab.rig.simserver).

What is pinned comes from the serving rules in the module docstring and PROTOCOL.md (100 Hz
frames, the watchdog's LIM WDG): board time stands still while the host does not read, or
while telemetry is off; the watchdog waits for a slow host's heartbeat but trips for a silent
one. A board paced by the wall clock fails each of these (10x real time runs 5 board seconds
in a 0.5 s pause), so they hold whatever the machine's load does to the host.
"""
import os
import time

import pytest
import serial
from served import SERVED_S

from bblab.rig import protocol as P
from bblab.rig.link import PERIOD_US, WATCHDOG_GRACE_S
from bblab.rig.simrig import SimRig
from bblab.rig.simserver import SimServer

pytestmark = pytest.mark.skipif(os.name != "posix", reason="pty is POSIX only")



def _read_until(port, pred, what):
    buf, t0 = b"", time.monotonic()
    while not pred(buf):
        if time.monotonic() - t0 > SERVED_S:
            raise AssertionError(f"no {what} from the served rig in {SERVED_S:g} s; got {buf[-200:]!r}")
        buf += port.read(4096)
    return buf


def _frames(buf):
    return [P.Frame.decode(ln + b"\n") for ln in buf.split(b"\n")[:-1] if ln.startswith(b"T")]


def _open(srv):
    port = serial.Serial(srv.url, P.BAUDRATE, timeout=0.02)
    _read_until(port, lambda b: b"READY" in b, "READY")
    return port


def _n_frames(n):
    return lambda b: sum(1 for ln in b.split(b"\n")[:-1] if ln.startswith(b"T")) >= n


def test_board_time_stands_still_while_the_host_does_not_read():
    with SimServer(SimRig(seed=2), speedup=10, pty=True) as srv, _open(srv) as port:
        assert srv.lockstep
        port.write(b"TEL 1\n")
        first = _frames(_read_until(port, _n_frames(5), "frames"))
        time.sleep(0.5)                 # 5 s of board time at 10x, if it ran on
        later = _frames(_read_until(port, _n_frames(20), "frames"))
        port.write(b"TEL 0\n")
    seqs = [f.seq for f in first + later]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))       # none lost
    gaps = {b.t_us - a.t_us for a, b in zip(first + later, (first + later)[1:])}
    assert gaps == {PERIOD_US}          # one period between frames, the pause included


def test_board_time_stands_still_while_telemetry_is_off():
    def oks(n):
        return lambda b: b.split(b"\n").count(b"OK") >= n

    with SimServer(SimRig(seed=2), speedup=10, pty=True) as srv, _open(srv) as port:
        port.write(b"TEL 1\n")
        buf = _read_until(port, _n_frames(3), "frames")
        port.write(b"TEL 0\n")
        buf += _read_until(port, oks(1), "OK")   # TEL 0's (TEL 1's was in buf): no frame after
        time.sleep(0.5)                           # 5 s of board time at 10x, if it ran on
        port.write(b"TEL 1\n")
        rest = _read_until(port, _n_frames(1), "frames")
        port.write(b"TEL 0\n")
    a, b = _frames(buf)[-1], _frames(rest)[0]
    assert b.t_us - a.t_us == PERIOD_US        # the next period: none ran while it was off


def test_watchdog_waits_for_a_slow_heartbeat_but_trips_for_a_silent_host():
    """Armed with the 250 ms watchdog, a host that reads every frame but sends its heartbeat
    only every 0.4 s of wall time (4 s of board time at 10x): the board waits for it, so the
    watchdog never trips. A host that then stops sending trips it once the wait is over."""
    from bblab import design, model

    d = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])
    setup = [P.gains_line(d.K), P.nbar_line(d.Nbar), P.ref_line(0.02), "LIM TH 1.5", "MODE CL",
             P.tel_line(1), "START"]
    with SimServer(SimRig(seed=3), speedup=10, pty=True) as srv, _open(srv) as port:
        port.write(("\n".join(setup) + "\n").encode())
        buf, t_hb, t0 = b"", time.monotonic(), time.monotonic()
        while time.monotonic() - t0 < 2.0:
            buf += port.read(4096)
            if time.monotonic() - t_hb > 0.4:
                port.write(b"HB\n")
                t_hb = time.monotonic()
        frames = _frames(buf)
        assert len(frames) > 20 and not any(f.flags & int(P.Flag.WDG) for f in frames)
        assert P.Flag.ARMED in P.Flag(frames[-1].flags)
        assert srv.host_waits >= 1
        t0 = time.monotonic()                                   # then silence
        buf = _read_until(port, lambda b: any(f.flags & int(P.Flag.WDG) for f in _frames(b)),
                          "watchdog trip")
        waited = time.monotonic() - t0
        port.write(b"TEL 0\n")
    assert waited >= WATCHDOG_GRACE_S - 0.5       # it waited for the host before tripping
    trip = next(f for f in _frames(buf) if f.flags & int(P.Flag.WDG))
    assert P.Flag.ARMED not in P.Flag(trip.flags)


def test_lockstep_needs_a_pty():
    with pytest.raises(ValueError, match=r"lockstep = True needs pty = True"):
        SimServer(SimRig(), lockstep=True)
    srv = SimServer(SimRig(), speedup=10)
    assert not srv.lockstep
    srv.stop()
