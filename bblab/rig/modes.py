# rig/modes.py - the rig client's controller modes (protocol v1.2): integral action and the observer
"""The controller modes of protocol v1.2 from the host: integral action and the observer.

:class:`ControllerModes` is a part of :class:`bblab.rig.client.Rig` (a mixin: it needs the
client's ``command`` and ``minor``). Gains come from :mod:`bblab.design`:

* integral action: :func:`bblab.design.place_integral` gives ``K`` and ``Ki``
  (:class:`~bblab.design.integral.IntegralFeedback`); :meth:`Rig.set_design` takes it whole,
  or :meth:`ControllerModes.set_integral` sends ``Ki`` (``KI``, ``LIM I``, ``INT ON``);
* the observer: :func:`bblab.design.discrete_observer` (poles) or
  :func:`bblab.design.discrete_kalman` (noise levels) give a discrete current estimator at
  the loop rate; :meth:`ControllerModes.set_observer` sends its Φ, Γ and L (28 ``OBS``
  lines) and selects it (``EST OBS``).

Everything is checked before anything is sent (a ``ValueError`` names the field, its value
and the allowed range), and a rig whose ``READY``/``VER`` has no ``minor=`` of 2 or more
(firmware before 1.1.0) gets nothing: :class:`~bblab.rig.errors.VersionMismatch` says to
re-flash.
"""

from __future__ import annotations

import math

import numpy as np

from . import protocol as P
from .errors import REFLASH, VersionMismatch

__all__ = ["ControllerModes"]

_RATE_HZ = P.RATE_HZ


def _observer_matrices(observer, Phi, Gamma, L):
    # (Phi, Gamma, L) of a discrete current estimator at the loop rate, from a
    # bblab.design Observer or given whole
    if observer is not None:
        if any(m is not None for m in (Phi, Gamma, L)):
            raise ValueError("give an observer or Phi, Gamma and L, not both")
        kind = getattr(observer, "kind", None)
        sys = getattr(observer, "sys", None)
        dt = getattr(sys, "dt", None)
        if kind != "discrete" or dt in (None, 0, True):
            raise ValueError(
                f"observer.kind = {kind!r} is not allowed; allowed: a discrete current estimator "
                f"at {_RATE_HZ} Hz (bblab.design.discrete_observer or discrete_kalman), as the "
                "firmware runs (PROTOCOL.md, Controller modes)")
        if not math.isclose(float(dt), 1.0 / _RATE_HZ, rel_tol=1e-9):
            raise ValueError(f"observer sample time = {dt!r} s is not allowed; allowed: "
                             f"{1.0 / _RATE_HZ} s (the loop's {_RATE_HZ} Hz)")
        C = np.asarray(observer.C, dtype=float)
        if C.shape != (2, 4) or not np.array_equal(C, np.array([[1, 0, 0, 0], [0, 0, 1, 0]])):
            raise ValueError(f"observer.C = {C.tolist()} is not allowed; allowed: "
                             "[[1, 0, 0, 0], [0, 0, 1, 0]] (the rig measures x and theta)")
        Phi, Gamma, L = sys.A, sys.B, observer.L
    elif any(m is None for m in (Phi, Gamma, L)):
        raise ValueError("give an observer, or all of Phi, Gamma and L")
    mats = []
    for name, m in (("Phi", Phi), ("Gamma", Gamma), ("L", L)):
        a = np.asarray(m, dtype=float)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} = {a.tolist()} is out of range; allowed: finite entries")
        mats.append(a)
    return mats


class ControllerModes:
    """Integral action and the observer on the rig (protocol v1.2; part of ``Rig``)."""

    minor = 1
    """The rig's protocol minor version (its ``minor=`` field; 1 when it sends none)."""
    observer_loaded = None
    """The 28 observer entries last sent (Φ row-wise with Γ and L per row, as
    :func:`bblab.rig.protocol.observer_lines` orders them), as the rig keeps them."""

    @property
    def has_modes(self):
        """Whether the rig has the v1.2 controller modes (its ``minor=`` ≥ 2)."""
        return self.minor >= 2

    def _require_modes(self, what):
        if not self.has_modes:
            raise VersionMismatch(
                f"the rig on {self.port} runs firmware {self.firmware} (protocol "
                f"{self.protocol}.{self.minor}); {what} needs protocol 1.2 (firmware "
                f"{P.FIRMWARE_VERSION}). {REFLASH}")

    def set_integral(self, Ki, *, limit_V=None, on=True):
        """Integral action on x: u = Nbar·r − K·x̂ + u_I, u_I = Ki·∫(r − x) dt, held within
        ±``limit_V`` (the anti-windup clamp; PROTOCOL.md *Integral action*).

        Send it while the motor is off (``INT`` is refused while armed; ``KI`` and ``LIM I``
        are not).

        Parameters
        ----------
        Ki : float
            Integral gain (V per m·s), \\|Ki\\| ≤ 100 000 (``IntegralFeedback.Ki``).
        limit_V : float, optional
            Bound of the integral term (V), 0 < limit ≤ 12; default: leave it (3 V after reset).
        on : bool
            Switch integral action on (``INT ON``) or off.

        Raises
        ------
        ValueError
            ``Ki`` or ``limit_V`` out of range (nothing sent).
        VersionMismatch
            The rig's firmware has no controller modes.
        bblab.rig.errors.ProtocolError
            The rig refused (e.g. ``ERR 5 armed``).
        """
        lines = [P.ki_line(Ki)]
        if limit_V is not None:
            lines.append(P.lim_line("I", limit_V))
        lines.append(P.int_line(on))
        self._require_modes("integral action")
        for line in lines:
            self.command(line)
        self.settings["KI"] = P.parse_number(lines[0].split()[1])
        if limit_V is not None:
            self.settings["LIM I"] = P.parse_number(lines[1].split()[2])
        self.settings["INT"] = "ON" if on else "OFF"

    def set_observer(self, observer=None, *, Phi=None, Gamma=None, L=None, on=True):
        """Load a discrete observer into the rig and (by default) select it (``EST OBS``).

        The firmware runs the current estimator x̄ = Φ x̂ + Γ u, x̂ = x̄ + L (y − C x̄) on
        y = (x, θ) at 100 Hz (PROTOCOL.md *Estimators*). Send it while the motor is off.

        Parameters
        ----------
        observer : bblab.design.estimators.Observer, optional
            ``kind="discrete"`` at the loop rate (:func:`bblab.design.discrete_observer`,
            :func:`bblab.design.discrete_kalman`): its ``sys.A``, ``sys.B`` and ``L``.
        Phi, Gamma, L : array_like, optional
            Or the matrices: 4×4, 4 (or 4×1) and 4×2; every entry \\|v\\| ≤ 100 000.
        on : bool
            Select the observer (``EST OBS``); False loads it and keeps the filtered
            differences (``EST FD``).

        Raises
        ------
        ValueError
            Not a discrete observer at 100 Hz on (x, θ), a wrong shape, or an entry out of
            range (nothing sent).
        VersionMismatch
            The rig's firmware has no controller modes.
        bblab.rig.errors.ProtocolError
            The rig refused (e.g. ``ERR 5 armed``).
        """
        Phi, Gamma, L = _observer_matrices(observer, Phi, Gamma, L)
        lines = P.observer_lines(Phi, Gamma, L)
        self._require_modes("the observer")
        for line in lines:
            self.command(line)
        self.command(P.est_line("OBS" if on else "FD"))
        self.settings["EST"] = "OBS" if on else "FD"
        self.observer_loaded = tuple(P.parse_number(ln.split()[-1]) for ln in lines)

    def set_estimator(self, estimator):
        """Select the state estimate: ``"FD"`` (filtered differences) or ``"OBS"`` (the
        observer loaded with :meth:`set_observer`). Refused while armed."""
        line = P.est_line(estimator)
        self._require_modes("choosing the estimator")
        self.command(line)
        self.settings["EST"] = estimator

    def controller(self):
        """The rig's controller mode and integral term (``CTRL``).

        Returns
        -------
        bblab.rig.protocol.Control
            ``estimator`` (``"FD"``/``"OBS"``), ``integral`` (bool), ``integral_V`` (V).
        """
        self._require_modes("CTRL")
        return P.parse_control(self.command("CTRL").text)

    def _reset_modes(self):
        # a known state on connect: a rig that was not reset keeps its last session's modes
        if self.has_modes:
            self.command(P.est_line("FD"))
            self.command(P.int_line(False))
