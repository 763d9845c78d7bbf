# rig/fidelity.py - how closely the simulated rig and firmware in the loop must agree, and why
"""The agreement bound between the simulated rig and firmware in the loop.

The two run one loop: the same plant (:func:`bblab.rig.simrig.rig_plant`), the same sensor
noise and disturbances, the same control law (the Python port is byte-identical with the
firmware's core), the PWM acting :data:`~bblab.rig.simrig.FIRMWARE_ACTUATION_US` into the
period (``SimRig(actuation_us=...)``; firmware in the loop averages the real PWM over each
step). What is left are the quantizers, which round differently in each:

========================= ================================================== ==============
what                      simulated rig / firmware in the loop               |difference|
========================= ================================================== ==============
PING echo (µs)            nearest µs (``Ping.echo_us``) / the sketch's        ≤ 2 µs
                          Timer1: each edge floored to a 0.5 µs tick, the    (0.344 mm)
                          width rounded half up to µs (≤ 1 µs), plus the
                          two edges' interrupt-entry latencies (≤ 0.5 µs)
tilt ADC (counts)         round(V·1023/5 V) / the chip's floor(V·1024/5 V)   ≤ 1 count
PWM (counts)              both round(|u|·255/12): each is off its u by ½     ≤ 1 count
                          count, and the two u differ                        (47.1 mV)
actuation time (µs)       830 / the sketch's, 831 ± 11 (σ)                    ≤ 30 µs on each
                                                                              step of u
========================= ================================================== ==============

Each loop is "the linear loop + its own quantization errors", so their difference is the
linear loop driven by the difference of the errors, each bounded as above:

    |Δy_k| ≤ Σ_c ‖h_c→y‖₁ · max|Δe_c|

with h the loop's impulse response from error channel c to output y (the x̂ and u of a
telemetry frame), from :class:`LinearLoop`. The sketch's Timer0 interrupt (micros(), about
5 µs) delays an echo edge now and then (about 1 % of the frames): those hits enter as
their actual size in :meth:`LinearLoop.bound_for` (the test feeds the errors each loop
really made), not in the amplitude bound :func:`agreement_bound` states.

The bound is for the loop linearized at rest; the published plant's θ (the motor-shaft
angle) swings to about 1 rad on a 5 cm step, where sin θ's slope is cos θ ≈ 0.5.

Examples
--------
>>> b = agreement_bound([13.9274, 3.2497, 0.6386, -0.0069])
>>> round(b.x_m * 1e3, 2), round(b.u_V, 3)
(12.75, 0.509)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .. import model as _model
from ..simulate.sensors import Ping, TiltSensor
from .link import PERIOD_S

__all__ = ["CHANNELS", "QUANT", "SIGMA", "AgreementBound", "LinearLoop", "agreement_bound"]

#: The error channels of the loop: PING position (m), tilt angle (rad), motor voltage (V),
#: and the actuation time (s, on each step of u).
CHANNELS = ("x", "theta", "u", "time")

_PING, _TILT = Ping(), TiltSensor()
#: The largest difference of the two rigs' quantization errors, per channel (SI units).
QUANT = {
    "x": 2.0 * _PING.resolution_m,                                   # 2 µs of echo
    "theta": _TILT.vref_V / _TILT.full_scale / _TILT.sensitivity_V_per_g,   # 1 count, near level
    "u": 12.0 / 255.0,                                               # 1 PWM count
    "time": 30e-6,                                                   # ≈ 3σ of the sketch's
}
#: The standard deviation of the same differences, for the RMS figure: the echo's as the
#: sum of the simulated rig's rounding (1/12 µs²) and the firmware's, two edges floored to
#: 0.5 µs ticks (2·0.5²/12) then rounded to µs (1/12); the ADC's and the PWM's as two
#: independent roundings (1/6 count²); the actuation time's as measured (11 µs) on a step
#: of u of ``du_rms_V``.
SIGMA = {
    "x": np.sqrt(1 / 12 + 2 * 0.25 / 12 + 1 / 12) * _PING.resolution_m,
    "theta": np.sqrt(1 / 6) * QUANT["theta"],
    "u": np.sqrt(1 / 6) * QUANT["u"],
    "time": 11e-6,
}


class LinearLoop:
    """The rig's loop, linearized at rest, one control period at a time.

    Period k: the firmware uses the position measured at period k − 1 (its echo is timed
    while period k waits) and the angle of period k, velocities by filtered difference
    (α), u_k = Nbar·r − K·x̂_k; the motor gets u_{k−1} for ``actuation_us`` and u_k for the
    rest of the period. The error inputs e_x, e_θ enter the measurements, e_u the applied
    voltage, e_t the time of the step of u.

    Parameters
    ----------
    K : sequence of 4 float
        Gains (V/m, V s/m, V/rad, V s/rad).
    alpha : float
        The firmware's velocity filter (``FILT``, 0.5 by default).
    actuation_us : float
        When the PWM changes in the period (µs).
    params, variant
        The plant (:func:`bblab.model.linear`).
    """

    def __init__(self, K, *, alpha=0.5, actuation_us=830.0, params=None, variant="published"):
        sys = _model.linear(params, variant)
        A, B = np.asarray(sys.A, float), np.asarray(sys.B, float).reshape(4)
        T, L = PERIOD_S, float(actuation_us) * 1e-6
        self.K = np.asarray(K, float).reshape(4)
        self.alpha = float(alpha)

        def zoh(dt):
            M = np.zeros((5, 5))
            M[:4, :4], M[:4, 4] = A * dt, B * dt
            E = scipy.linalg.expm(M)
            return E[:4, :4], E[:4, 4]

        Pa, Ga = zoh(L)              # u_{k-1} for L
        Pb, Gb = zoh(T - L)          # then u_k
        self.Phi, self.G_old, self.G_new = Pb @ Pa, Pb @ Ga, Gb
        # the step of u coming δ later is −Δu on [L, L + δ): to first order −Δu·δ·B at L,
        # carried to the period's end; the "time" channel is that product Δu·δ (V·s)
        self.G_time = -Pb @ B

    def impulse(self, channel, n=600):
        """The response of the frame's x̂ (m) and u (V) to a unit error at period 0.

        Parameters
        ----------
        channel : {"x", "theta", "u", "time"}
        n : int
            Periods.

        Returns
        -------
        (numpy.ndarray, numpy.ndarray)
            h_x̂[k], h_u[k] for k = 0 … n−1.
        """
        if channel not in CHANNELS:
            raise ValueError(f"channel = {channel!r} is not allowed; allowed: {list(CHANNELS)}")
        K, a, T = self.K, self.alpha, PERIOD_S
        z = np.zeros(4)          # plant state at the period's start
        x_prev_true = 0.0        # x at the previous period (the echo's)
        xm_prev = th_prev = vx = vt = u_prev = 0.0
        hx, hu = np.zeros(n), np.zeros(n)
        for k in range(n):
            e = 1.0 if k == 0 else 0.0
            xm = x_prev_true + (e if channel == "x" else 0.0)
            thm = z[2] + (e if channel == "theta" else 0.0)
            if k:
                vx = a * vx + (1 - a) * (xm - xm_prev) / T
                vt = a * vt + (1 - a) * (thm - th_prev) / T
            u = -(K[0] * xm + K[1] * vx + K[2] * thm + K[3] * vt)
            hx[k], hu[k] = xm, u
            applied = u + (e if channel == "u" else 0.0)
            x_prev_true = z[0]
            z = self.Phi @ z + self.G_old * u_prev + self.G_new * applied
            if channel == "time":
                z = z + self.G_time * e
            xm_prev, th_prev, u_prev = xm, thm, applied
        return hx, hu

    def gains(self, n=600):
        """‖h‖₁ of every channel to x̂ and u: ``{channel: (to_x, to_u)}``."""
        out = {}
        for c in CHANNELS:
            hx, hu = self.impulse(c, n)
            out[c] = (float(np.abs(hx).sum()), float(np.abs(hu).sum()))
        return out

    def bound_for(self, errors, n=600):
        """The bound on |Δx̂_k| and |Δu_k| for given error differences, period by period.

        Parameters
        ----------
        errors : dict
            ``channel: array`` of |Δe_c| per period (m, rad, V, and for ``"time"`` the
            |Δu step| × |Δt| product, V·s).

        Returns
        -------
        (numpy.ndarray, numpy.ndarray)
            Σ_c (|h_c| * |Δe_c|)[k] for x̂ (m) and u (V).
        """
        bx = bu = 0.0
        for c, e in errors.items():
            e = np.abs(np.asarray(e, float))
            hx, hu = self.impulse(c, n)
            bx = bx + np.convolve(e, np.abs(hx))[:e.size]
            bu = bu + np.convolve(e, np.abs(hu))[:e.size]
        return bx, bu


@dataclass(frozen=True)
class AgreementBound:
    """How far apart the two rigs' telemetry may be, from the quantizers alone.

    Attributes
    ----------
    x_m, u_V : float
        Bound on |Δx̂| (m) and |Δu| (V) at any frame.
    gains : dict
        ‖h‖₁ per error channel, to x̂ and to u.
    terms : dict
        Each channel's share of the bound, ``{channel: (x_m, u_V)}``.
    rms_x_m, rms_u_V : float
        The RMS difference the quantizers give as independent errors (:data:`SIGMA`,
        through ‖h‖₂): what two runs typically show, against the worst case above.
    """

    x_m: float
    u_V: float
    gains: dict
    terms: dict
    rms_x_m: float = 0.0
    rms_u_V: float = 0.0

    def summary(self):
        """One line per channel and the total (str)."""
        rows = [f"  {c:6s} |dx| <= {1e3 * tx:6.3f} mm   |du| <= {1e3 * tu:6.1f} mV"
                for c, (tx, tu) in self.terms.items()]
        return "\n".join(rows + [f"  total  |dx| <= {1e3 * self.x_m:6.3f} mm   "
                                 f"|du| <= {1e3 * self.u_V:6.1f} mV",
                                 f"  RMS    dx ~ {1e3 * self.rms_x_m:6.3f} mm      "
                                 f"du ~ {1e3 * self.rms_u_V:6.1f} mV"])


def agreement_bound(K, *, alpha=0.5, actuation_us=830.0, du_step_V=1.0, du_rms_V=0.1,
                    params=None, variant="published", quant=None):
    """The bound on the difference of the two rigs' frames (x̂, u) for gains ``K``.

    Parameters
    ----------
    K : sequence of 4 float
    alpha, actuation_us, params, variant
        As :class:`LinearLoop`.
    du_step_V : float
        The largest step of u between periods (V), for the actuation-time term.
    du_rms_V : float
        Its RMS (V), for the RMS figure.
    quant : dict, optional
        Error differences per channel (default :data:`QUANT`).

    Returns
    -------
    AgreementBound
    """
    q = dict(QUANT if quant is None else quant)
    loop = LinearLoop(K, alpha=alpha, actuation_us=actuation_us, params=params, variant=variant)
    g = loop.gains()
    scale = {c: q[c] * (du_step_V if c == "time" else 1.0) for c in CHANNELS}
    terms = {c: (g[c][0] * scale[c], g[c][1] * scale[c]) for c in CHANNELS}
    var_x = var_u = 0.0
    for c in CHANNELS:
        hx, hu = loop.impulse(c)
        sig = SIGMA[c] * (du_rms_V if c == "time" else 1.0)
        var_x += float(hx @ hx) * sig ** 2
        var_u += float(hu @ hu) * sig ** 2
    return AgreementBound(float(sum(t[0] for t in terms.values())),
                          float(sum(t[1] for t in terms.values())), g, terms,
                          float(np.sqrt(var_x)), float(np.sqrt(var_u)))


def transcripts(K, nbar, *, reference=0.05, seconds=3.0, seed=0, disturb=None, elf=None,
                noise=False, actuation_us=830):
    """The same scripted session on the simulated rig and in firmware in the loop.

    Both get ``K``, ``NBAR``, ``REF``, generous limits, ``MODE CL``, ``TEL 1`` and then
    ``START``, so their first ``ARMED`` frame is the first armed period (run time 0, the
    disturbances' too), and run ``seconds`` of board time in lockstep.

    Parameters
    ----------
    K, nbar : gains (V/m, V s/m, V/rad, V s/rad) and the reference gain (V/m)
    reference : float
        Step (m).
    seconds : float
        Board time after ``START`` (s).
    seed : int
    disturb : bblab.simulate.disturb.Disturbances or str, optional
    elf : str or Path, optional
        The firmware (default the reference sketch, built if missing).
    noise : bool
        Keep the default sensor noise (its draws differ between the two: their ``START``
        comes at different periods); False: none, only the disturbances' (seeded on the run
        clock, the same in both).
    actuation_us : int
        The simulated rig's ``actuation_us``.

    Returns
    -------
    (list of Frame, list of Frame, FirmwareRig)
        The ``ARMED`` frames of the simulated rig and of the firmware, and the (closed)
        FirmwareRig, for its :meth:`~bblab.rig.fil_rig.FirmwareRig.history`.
    """
    from .command_lines import gains_line, nbar_line, ref_line, tel_line
    from .fil_rig import FirmwareRig
    from .frame import Flag, Frame
    from .simrig import SimRig

    lines = [gains_line(K), nbar_line(nbar), ref_line(reference), "LIM WDG 10000",
             "LIM TH 1.5", "MODE CL", tel_line(1), "START"]
    quiet = {} if noise else {"noise_x_m": 0.0, "noise_theta_rad": 0.0}
    rig = SimRig(seed=seed, disturb=disturb, actuation_us=actuation_us, **quiet)
    rig.power_on()
    rig.take()
    rig.receive(("\n".join(lines) + "\n").encode("ascii"))
    out = bytearray()
    for _ in range(round(seconds / PERIOD_S)):
        rig.advance(step_us=900)
        out += rig.take()
    sim = [Frame.decode(ln + b"\n") for ln in bytes(out).split(b"\n") if ln.startswith(b"T")]
    with FirmwareRig(elf, seed=seed, pty=False, disturb=disturb, **quiet) as fr:
        fr.wait_ready()
        for line in lines:
            reply = fr.command(line)
            if reply != "OK":
                raise RuntimeError(f"{line!r} was refused: {reply}")
        fr.advance(seconds)
        fw = [f for _, f in fr.frames]
    armed = int(Flag.ARMED)
    return ([f for f in sim if f.flags & armed], [f for f in fw if f.flags & armed], fr)
