# animation.py - a run replayed: the beam tilting, the spool rolling, a time cursor on x(t)
"""An animated beam: a simulation or a rig log replayed as a matplotlib animation.

:func:`animate` takes a :class:`~bblab.simulate.result.SimResult` (from
:func:`bblab.simulate.simulate`, a rig session, or :func:`bblab.rig.log.load_log`) or the
path of a rig log, and returns a :class:`BeamAnimation`. On the left the rig is drawn to the
scale of the parameter set's geometry: the beam turning about the motor shaft by θ, the spool
rolling on it at x (spokes show its rotation, rolling without slip: it turns by −x/l relative
to the beam), and the reference marker at r on the beam; on the right x(t) and r(t) with a
cursor at the frame's time.

In a notebook the object shows itself as matplotlib's JavaScript player, frames embedded
as PNG, made reproducible for stored outputs by :mod:`bblab.teach.player`: its element id is
:meth:`BeamAnimation.key`, a digest of the frames' data (the times, states and settings drawn),
so the same run gives the same HTML.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from . import player as _player

__all__ = ["FPS_RANGE", "MAX_FRAMES", "BeamAnimation", "animate", "rig_geometry"]

#: Allowed frame rates of the player (frames per second).
FPS_RANGE = (1.0, 30.0)
#: Allowed playback speeds (run seconds per second of playback).
SPEED_RANGE = (0.05, 20.0)
#: Allowed resolutions of the frames (dots per inch).
DPI_RANGE = (30, 150)
#: Default upper bound on the number of frames (keeps a stored notebook small).
MAX_FRAMES = 120
#: Changes when the drawing changes, so the player's id does too.
_DRAWING_VERSION = 1


def _rot(theta):
    """Beam frame -> picture: θ > 0 lowers the +x end (as :func:`bblab.teach.plots.draw_rig`)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, s], [-s, c]])


def rig_geometry(x, theta, params=None):
    """Where the beam and the spool are in the picture, for one state (m, rad).

    The beam turns about the motor shaft at the origin; θ > 0 lowers its +x end. The spool's
    hub (radius l, the rolling radius) rests on the beam's top face, so its centre is l above
    the beam at distance x along it. Rolling without slip, the spool turns by −x/l relative
    to the beam (clockwise as it rolls toward +x), so its orientation in the picture is
    −θ − x/l (counter-clockwise positive, 0 at x = 0 on a level beam).

    Parameters
    ----------
    x : float
        Spool position along the beam from its centre (m).
    theta : float
        Beam angle (rad).
    params : Params or str, optional
        Parameter set (default ``"published"``): the rolling radius, and from its
        ``geometry`` block the beam length and height and the flange diameter.

    Returns
    -------
    dict
        ``beam_ends`` (2 × 2, m: the −x end, then the +x end of the top face),
        ``spool_centre`` (2, m), ``spool_angle`` (rad), ``hub_radius`` and
        ``flange_radius`` (m), ``half_length`` and ``beam_height`` (m).

    Examples
    --------
    >>> g = rig_geometry(0.0, 0.0)
    >>> g["spool_centre"].round(4).tolist(), g["beam_ends"][1].tolist()
    ([0.0, 0.0146], [0.5, 0.0])
    """
    return _geometry(x, theta, _dimensions(params))


def _geometry(x, theta, dims):
    R = _rot(theta)
    half = dims["half_length"]
    ends = (R @ np.array([[-half, 0.0], [half, 0.0]]).T).T
    centre = R @ np.array([x, dims["hub_radius"]])
    return {"beam_ends": ends, "spool_centre": centre,
            "spool_angle": -theta - x / dims["hub_radius"], **dims}


def _dimensions(params):
    from ..model import params as _params

    p = _params.load("published" if params is None else params)
    l_roll = p.spool.rolling_radius
    geo = p.extra.get("geometry", {})
    return {
        "hub_radius": l_roll,
        "flange_radius": 0.5 * geo.get("web_outer_diameter", 2.7 * l_roll),
        "half_length": 0.5 * geo.get("beam_length", 1.0),
        "beam_height": geo.get("beam_side_height", 0.0127),
    }


def _run_of(result_or_log):
    """The SimResult of a run, a log path or a RunLog, and a name for it."""
    from ..simulate.result import SimResult

    if isinstance(result_or_log, SimResult):
        return result_or_log
    path = getattr(result_or_log, "path", result_or_log)   # a RunLog (rig.last_log)
    if isinstance(path, (str, os.PathLike)):
        from ..rig.log import load_log

        path = Path(path)
        if path.suffix != ".csv":
            raise ValueError(f"result_or_log = {str(path)!r} is not a rig log; allowed: the .csv "
                             "of a session log (bblab.rig.log), or a SimResult")
        return load_log(path)
    raise TypeError(f"result_or_log is a {type(result_or_log).__name__}; allowed: a SimResult "
                    "(bblab.simulate.simulate(), a rig session, bblab.rig.log.load_log()), a "
                    "RunLog or the path of a rig log's .csv")


def _kind(meta):
    """What the run is, for the picture's title: a simulated rig never passes for a real one."""
    if meta.get("source") == "simulation":
        return "simulation"
    if "simulated" in meta:     # a rig session or its log (bblab.rig.log)
        return "SIMULATED rig" if meta["simulated"] else "rig (measured)"
    return "run"


def _check_range(name, value, lo, hi, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} = {value!r} is not a number; allowed: {lo:g} ≤ {name} ≤ "
                        f"{hi:g} ({unit})") from None
    if isinstance(value, bool) or not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name} = {value!r} is out of range; allowed: {lo:g} ≤ {name} ≤ "
                         f"{hi:g} ({unit})")
    return v


def _frame_times(t, fps, speed, window, max_frames):
    t_first, t_last = float(t[0]), float(t[-1])
    if window is None:
        t0, t1 = t_first, t_last
    else:
        try:
            t0, t1 = (float(w) for w in window)
        except (TypeError, ValueError):
            raise TypeError(f"window = {window!r} is not a (start, end) pair of times "
                            "(s)") from None
        if not (t_first <= t0 < t1 <= t_last):
            raise ValueError(f"window = ({t0:g}, {t1:g}) is out of range; allowed: "
                             f"{t_first:g} ≤ start < end ≤ {t_last:g} (s, the run's times)")
    step = speed / fps
    n = int(math.floor((t1 - t0) / step + 1e-9)) + 1
    if n > max_frames:
        raise ValueError(
            f"the animation would have {n} frames ({t1 - t0:.2f} s of the run at {fps:g} fps and "
            f"{speed:g}× speed); allowed: at most max_frames = {max_frames}. Raise speed, lower "
            "fps, or pass a shorter window=(start, end).")
    return t0 + step * np.arange(n)


class BeamAnimation:
    """A replayed run: the frames' data, the matplotlib animation and its HTML player.

    Made by :func:`animate`. In a notebook it displays as the player (``_repr_html_``);
    its text form is a one-line summary with fixed precision.

    Attributes
    ----------
    time : ndarray, shape (F,)
        Run time of each frame (s).
    x, theta, reference : ndarray, shape (F,)
        Spool position (m), beam angle (rad) and reference (m) at each frame, interpolated
        linearly between the run's samples.
    fps : float
        Frames per second of the player.
    speed : float
        Run seconds per second of playback.
    figure : matplotlib.figure.Figure
        The figure drawn (not registered with pyplot, so no static copy is shown).
    animation : matplotlib.animation.FuncAnimation
        For :meth:`~matplotlib.animation.Animation.save` to a movie.
    artists : dict
        The updated artists: ``beam``, ``spool``, ``hub``, ``spokes``, ``marker``,
        ``cursor``, ``dot``, ``clock``, ``state`` (and ``beam_zoom`` …, the
        magnified view's).
    """

    def __init__(self, run, times, fps, speed, params, dpi, title):
        t = run.time
        self.source = str(run.meta.get("source", "run"))
        self.time = times
        self.x = np.interp(times, t, run.x)
        self.theta = np.interp(times, t, run.theta)
        self.reference = np.interp(times, t, run.reference)
        self.fps, self.speed, self.dpi = fps, speed, dpi
        self.params = params
        self.title = f"{_kind(run.meta)}, to scale" if title is None else str(title)
        self._dims = _dimensions(params)
        self._html = None
        self._build(run)

    def __len__(self):
        return self.time.size

    def __repr__(self):
        return (f"BeamAnimation({len(self)} frames at {self.fps:g} fps, t = {self.time[0]:.2f}–"
                f"{self.time[-1]:.2f} s at {self.speed:g}× speed; x {self.x[0]:+.4f} → "
                f"{self.x[-1]:+.4f} m, |θ| ≤ {np.max(np.abs(self.theta)):.3f} rad)")

    # --- drawing --------------------------------------------------------------------------
    def _build(self, run):
        from matplotlib.animation import FuncAnimation
        from matplotlib.figure import Figure

        d = self._dims
        fig = Figure(figsize=(9.0, 2.8), layout="constrained")
        ax, axz, axt = fig.subplots(1, 3, width_ratios=(1.3, 0.5, 1.1))
        half, rf = d["half_length"], d["flange_radius"]
        # the whole rig: every frame fits on one fixed set of axes
        th_max = min(float(np.max(np.abs(self.theta))), math.pi / 2)
        reach = max(half * math.sin(th_max) + d["hub_radius"] + rf + 0.02, 0.12)
        ax.set_xlim(-half - 0.06, half + 0.06)
        ax.set_ylim(-reach, reach)
        ax.set_xlabel("along the bench (m)")
        ax.set_ylabel("height (m)")
        ax.set_title(self.title, fontsize=9)
        # the spool magnified: a window that follows it
        self._zoom = 2.2 * rf
        axz.set_xticks([])
        axz.set_yticks([])
        art = {"clock": axz.set_title("", fontsize=9, family="monospace"),
               "state": axz.set_xlabel("", fontsize=8, family="monospace")}
        for a, suffix in ((ax, ""), (axz, "_zoom")):
            a.set_aspect("equal")
            for k, artist in self._rig_artists(a).items():
                art[k + suffix] = artist
        # x(t) and r(t) in cm, with the cursor
        t = run.time
        sel = (t >= self.time[0]) & (t <= self.time[-1])
        axt.plot(t[sel], 100 * run.x[sel], color="C0", lw=1.2, label="x")
        axt.plot(t[sel], 100 * run.reference[sel], "k--", lw=0.9, label="reference r")
        art["cursor"] = axt.axvline(self.time[0], color="C3", lw=1.0)
        (art["dot"],) = axt.plot([self.time[0]], [100 * self.x[0]], "o", color="C3", ms=4)
        axt.set_xlim(self.time[0], self.time[-1])
        axt.set_xlabel("time t (s)")
        axt.set_ylabel("spool position x (cm)")
        axt.grid(True, alpha=0.3)
        axt.legend(loc="best", fontsize=7)
        axt.set_title("x(t) with the frame's time", fontsize=9)
        self.figure, self.artists, self._axes = fig, art, (ax, axz, axt)
        fig.set_dpi(self.dpi)
        self.draw_frame(0)
        fig.draw_without_rendering()   # lay out once (with frame 0's texts, all of fixed width)
        fig.set_layout_engine("none")  # and keep it: no layout pass per frame, no jitter
        # what moves, in the order the axes draw it (by zorder): the rig's parts and the pivot
        # drawn over the beam; the whole magnified view (its limits follow the spool); the
        # cursor and the dot, and the legend that lies over them. The rest (axes, ticks,
        # labels, x(t)) is drawn once (PaletteFrames blits)
        rig = sorted((art[k] for k in ("beam", "pivot", "marker", "spool", "hub", "spokes",
                                        "rim_mark")), key=lambda a: a.get_zorder())
        self._frames = _player.PaletteFrames(fig, self.dpi, moving=[
            *rig, axz, art["cursor"], art["dot"], axt.get_legend()])
        self.animation = FuncAnimation(fig, self.draw_frame, frames=len(self),
                                       interval=1000.0 / self.fps, repeat=True)
        # it is rendered on demand (to_html, save): no "deleted without rendering" warning
        self.animation._draw_was_started = True

    def _rig_artists(self, ax):
        from matplotlib.patches import Circle, Polygon

        d = self._dims
        ax.add_patch(Polygon([(-0.025, -0.5), (0.025, -0.5), (0.006, 0.0), (-0.006, 0.0)],
                             color="0.75", zorder=1))
        art = {"beam": Polygon(np.zeros((4, 2)), closed=True, color="#8c9bab", zorder=3)}
        ax.add_patch(art["beam"])
        art["pivot"] = Circle((0.0, 0.0), 0.006, color="k", zorder=4)
        ax.add_patch(art["pivot"])
        art["marker"] = Polygon(np.zeros((3, 2)), closed=True, color="C3", zorder=8)
        art["spool"] = Circle((0.0, 0.0), d["flange_radius"], facecolor="#f2b134",
                              edgecolor="k", lw=0.8, alpha=0.85, zorder=5)
        art["hub"] = Circle((0.0, 0.0), d["hub_radius"], facecolor="#c07d00", edgecolor="k",
                            lw=0.6, zorder=6)
        for k in ("marker", "spool", "hub"):
            ax.add_patch(art[k])
        (art["spokes"],) = ax.plot([], [], color="k", lw=1.2, zorder=7)
        # a mark on the rim: the spokes alone look the same after a third of a turn
        (art["rim_mark"],) = ax.plot([], [], "o", color="#1f4e79", ms=4, zorder=8)
        return art

    def draw_frame(self, i):
        """Move the artists to frame ``i``; returns them (matplotlib's animation calls this).

        Parameters
        ----------
        i : int
            Frame index, 0 ≤ i < len(self).

        Returns
        -------
        list of matplotlib.artist.Artist
        """
        d, art = self._dims, self.artists
        x, th, r = float(self.x[i]), float(self.theta[i]), float(self.reference[i])
        R = _rot(th)
        half, h, rf = d["half_length"], d["beam_height"], d["flange_radius"]
        g = _geometry(x, th, d)
        c, phi = g["spool_centre"], g["spool_angle"]
        beam = (R @ np.array([(-half, -h), (half, -h), (half, 0.0), (-half, 0.0)]).T).T
        w = 0.012   # the reference: a red wedge under the beam pointing up at x = r
        marker = (R @ np.array([(r, -h), (r - w, -h - 2 * w), (r + w, -h - 2 * w)]).T).T
        ends = []
        for k in range(3):   # three spokes, 120° apart
            a = phi + k * 2 * math.pi / 3
            ends += [(c[0], c[1]), (c[0] + 0.92 * rf * math.cos(a),
                                    c[1] + 0.92 * rf * math.sin(a)), (np.nan, np.nan)]
        ends = np.array(ends)
        mark = c + 0.8 * rf * np.array([math.cos(phi), math.sin(phi)])
        for suffix in ("", "_zoom"):
            art["beam" + suffix].set_xy(beam)
            art["marker" + suffix].set_xy(marker)
            art["spool" + suffix].set_center(c)
            art["hub" + suffix].set_center(c)
            art["spokes" + suffix].set_data(ends[:, 0], ends[:, 1])
            art["rim_mark" + suffix].set_data([mark[0]], [mark[1]])
        axz = self._axes[1]
        axz.set_xlim(c[0] - self._zoom, c[0] + self._zoom)
        axz.set_ylim(c[1] - self._zoom, c[1] + self._zoom)
        t = float(self.time[i])
        art["cursor"].set_xdata([t, t])
        art["dot"].set_data([t], [100 * x])
        art["clock"].set_text(f"t = {t:5.2f} s")
        art["state"].set_text(f"x = {100 * x:+6.2f} cm\nθ = {math.degrees(th):+6.1f}°")
        return list(art.values())

    # --- the player -----------------------------------------------------------------------
    def key(self):
        """A digest of what the frames show (hex): the same run and settings give the same key.

        Returns
        -------
        str
            32 hexadecimal digits (SHA-256 of the frames' data, fixed precision).
        """
        data = {"v": _DRAWING_VERSION, "fps": self.fps, "speed": self.speed, "dpi": self.dpi,
                "title": self.title, "dims": {k: round(v, 9) for k, v in self._dims.items()},
                "frames": [[f"{v:.6e}" for v in row] for row in
                           zip(self.time, self.x, self.theta, self.reference)]}
        blob = json.dumps(data, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:32]

    def to_html(self):
        """The JavaScript player with the frames embedded, reproducibly (:mod:`.player`).

        Returns
        -------
        str
            matplotlib's player; its element id is :meth:`key`, its frames
            :meth:`frame_png`'s.
        """
        if self._html is None:
            self._html = _player.jshtml(self.draw_frame, len(self), self.fps, self._frames,
                                        self.key())
        return self._html

    def _repr_html_(self):
        return self.to_html()

    def frame_png(self, i):
        """Frame ``i`` as the PNG the player shows (bytes; the palette is frame 0's).

        Parameters
        ----------
        i : int
            Frame index, 0 ≤ i < len(self).

        Returns
        -------
        bytes
        """
        if self._frames.palette is None and i != 0:
            self.draw_frame(0)
            self._frames.png()
        self.draw_frame(i)
        return self._frames.png()

    def frames(self):
        """The frames embedded in :meth:`to_html`, decoded (list of PNG bytes)."""
        return _player.embedded_frames(self.to_html())


def animate(result_or_log, *, fps=10, speed=1.0, window=None, params=None, dpi=72,
            max_frames=MAX_FRAMES, title=None):
    """Replay a run: the beam tilting, the spool rolling, the reference, a cursor on x(t).

    Parameters
    ----------
    result_or_log : SimResult, RunLog, str or Path
        A run (:func:`bblab.simulate.simulate`, a rig session, :func:`bblab.rig.log.load_log`),
        a :class:`~bblab.rig.log.RunLog` (``rig.last_log``) or the ``.csv`` of a rig log.
    fps : float
        Frames per second of the player, 1 ≤ fps ≤ 30.
    speed : float
        Run seconds per second of playback, 0.05 ≤ speed ≤ 20 (1: real time).
    window : (float, float), optional
        Part of the run to show (s); default all of it.
    params : Params or str, optional
        Parameter set whose geometry is drawn (default ``"published"``).
    dpi : int
        Resolution of the frames, 30 ≤ dpi ≤ 150 (the figure is 9 × 2.8 inches: 648 × 202
        pixels at 72).
    max_frames : int
        Refuse more frames than this, 2 ≤ max_frames ≤ 1000 (each frame costs about
        11 kB of stored output at 72 dpi).
    title : str, optional
        Title of the rig panel; default what the run is (``"simulation"``, ``"SIMULATED
        rig"`` for a simulated rig's session or log, ``"rig (measured)"``), ", to scale".

    Returns
    -------
    BeamAnimation

    Raises
    ------
    TypeError
        ``result_or_log`` is not a run or a log; a setting is not a number.
    ValueError
        The run has fewer than 2 samples or a non-finite x or θ; fps, speed, dpi, window or
        max_frames out of range; more frames than ``max_frames``.

    Examples
    --------
    >>> import numpy as np
    >>> from bblab.simulate.result import SimResult
    >>> t = np.linspace(0.0, 1.0, 101)
    >>> run = SimResult(t, np.column_stack([0.05 * t, 0 * t, 0.1 * t, 0 * t]), 0 * t, 0.05)
    >>> a = animate(run, fps=5)
    >>> len(a), float(a.theta[-1])
    (6, 0.1)
    """
    run = _run_of(result_or_log)
    fps = _check_range("fps", fps, *FPS_RANGE, "frames per second")
    speed = _check_range("speed", speed, *SPEED_RANGE, "run seconds per second of playback")
    dpi = int(_check_range("dpi", dpi, *DPI_RANGE, "dots per inch"))
    max_frames = int(_check_range("max_frames", max_frames, 2, 1000, "frames"))
    n = run.time.size
    if n < 2:
        raise ValueError(f"result_or_log has {n} samples; allowed: at least 2 (an empty run, or "
                         "a log with no rows of the phases read)")
    for name, v in (("time_s", run.time), ("x_m", run.x), ("theta_rad", run.theta),
                    ("r_m", run.reference)):
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise ValueError(f"result_or_log: {name} = {float(v[bad[0]])!r} at sample {bad[0]}; "
                             "allowed: finite values")
    if np.any(np.diff(run.time) <= 0):
        k = int(np.flatnonzero(np.diff(run.time) <= 0)[0]) + 1
        raise ValueError(f"result_or_log: time_s = {float(run.time[k])!r} at sample {k} does not "
                         f"increase; allowed: increasing times (s)")
    times = _frame_times(run.time, fps, speed, window, max_frames)
    return BeamAnimation(run, times, fps, speed, params, dpi, title)
