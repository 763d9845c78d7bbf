# plots.py - matplotlib drawings: the rig and its sensors, the Fig. 4 block diagram, pole-zero and step plots
"""Drawings and plots for the notebooks, every axis labelled with its unit.

* :func:`draw_rig`: the rig (beam, spool, gearmotor, PING))) and tilt sensor, the
  Arduino) to scale, with x and θ marked (notebook 00).
* :func:`draw_block_diagram`: the report's Figure 4, the Simulink diagram of the
  state-feedback loop u = N̄·r − K·x (notebook 06).
* :func:`pole_zero`, :func:`root_locus`: poles and zeros, and root-locus branches, in
  the s-plane (1/s).
* :func:`step_plot`, :func:`control_plot`: a step response with its reference and
  settling band (m), and the control voltage with the motor's limit (V).
* :func:`fit_plot`: measured vs fitted signals of an identification (notebook 03).
* :func:`animate`: a simulation or a rig log replayed, the beam tilting and the spool
  rolling beside x(t) (:mod:`bblab.teach.animation`, re-exported here).

Each function draws into ``ax`` (a new figure when omitted) and returns the axes, so a
notebook cell can end with ``;`` and store no text but the figure.
"""

from __future__ import annotations

import math

import numpy as np

from .animation import animate

__all__ = [
    "BEAM_HALF_LENGTH_M",
    "PING_POSITION_M",
    "animate",
    "control_plot",
    "draw_block_diagram",
    "draw_rig",
    "fit_plot",
    "pole_zero",
    "root_locus",
    "sgrid",
    "step_plot",
]

#: Half the beam length (m): the beam runs from −0.5 m to +0.5 m about the motor shaft.
BEAM_HALF_LENGTH_M = 0.5
#: Where the PING))) sits (m, beam coordinate): at the −x end; it reads d = x + 0.5 m.
PING_POSITION_M = -0.5


def _axes(ax, figsize=(7.0, 3.5)):
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=figsize)
    return ax


def _rot(theta):
    """Beam frame -> picture: θ > 0 lowers the +x end, so gravity pulls the spool to +x."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, s], [-s, c]])


def draw_rig(ax=None, *, x=0.15, theta_deg=6.0, params=None):
    """Draw the ball-and-beam rig to scale, with the spool at x and the beam at θ.

    The beam (1 m) turns about the gearmotor's output shaft at its centre; the PING)))
    ultrasonic sensor sits at the −x end and reads d = x + 0.5 m; the SCA100T-D02 tilt
    sensor rides on the beam beside the shaft and reads θ; the Arduino Uno with its motor
    shield closes the loop at 100 Hz. θ > 0 lowers the +x end, so the spool accelerates
    toward +x (ẍ = a·sin θ in :mod:`bblab.model`).

    Parameters
    ----------
    ax : matplotlib.axes.Axes, optional
    x : float
        Spool position from the beam centre (m), |x| < 0.5.
    theta_deg : float
        Beam angle (degrees), |θ| < 30.
    params : Params or str, optional
        Parameter set for the spool's rolling radius and, when it has a ``geometry``
        block, the flange diameter (default ``"published"``).

    Returns
    -------
    matplotlib.axes.Axes
        Axes labelled in metres, with ``ax.rig_artists`` (dict of the main patches).

    Raises
    ------
    ValueError
        x or θ out of range.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> ax = draw_rig(x=0.1, theta_deg=5)
    >>> ax.get_xlabel()
    'position along the bench (m)'
    """
    from matplotlib import patches

    from ..model import params as _params

    if not (math.isfinite(x) and abs(x) < BEAM_HALF_LENGTH_M):
        raise ValueError(f"x = {x!r} is out of range; allowed: |x| < {BEAM_HALF_LENGTH_M} (m)")
    if not (math.isfinite(theta_deg) and abs(theta_deg) < 30.0):
        raise ValueError(f"theta_deg = {theta_deg!r} is out of range; allowed: |θ| < 30 (degrees)")
    p = _params.load("published" if params is None else params)
    l_roll = p.spool.rolling_radius
    geo = p.extra.get("geometry", {})
    r_web = 0.5 * geo.get("web_outer_diameter", 4.0 * l_roll * 1.35)
    th = math.radians(theta_deg)
    Rm = _rot(th)
    ax = _axes(ax, (8.0, 4.0))
    art = {}

    def to_pic(pts):
        return (Rm @ np.asarray(pts, dtype=float).T).T

    # stand and gearmotor (fixed, do not rotate)
    ax.add_patch(patches.Rectangle((-0.03, -0.30), 0.06, 0.24, color="0.75", zorder=1))
    art["motor"] = patches.FancyBboxPatch((-0.07, -0.11), 0.14, 0.08,
                                          boxstyle="round,pad=0.005", color="0.35", zorder=2)
    ax.add_patch(art["motor"])
    ax.text(0.09, -0.085, "Globe 415A832 gearmotor\n187.68:1, shaft = beam pivot",
            fontsize=8, va="center")
    ax.add_patch(patches.Rectangle((-0.55, -0.31), 1.1, 0.01, color="0.5"))
    # beam: a thin channel, rotated about the shaft
    h = 0.0127
    beam = to_pic([(-0.5, -h), (0.5, -h), (0.5, 0.0), (-0.5, 0.0)])
    art["beam"] = patches.Polygon(beam, closed=True, color="#8c9bab", zorder=3)
    ax.add_patch(art["beam"])
    ax.add_patch(patches.Circle((0.0, 0.0), 0.008, color="k", zorder=4))
    # spool: hub of radius l rolling on the beam, flanges of radius r_web either side
    c = to_pic([(x, l_roll)])[0]
    art["spool"] = patches.Circle(c, r_web, facecolor="#f2b134", edgecolor="k", alpha=0.85,
                                  zorder=5)
    ax.add_patch(art["spool"])
    ax.add_patch(patches.Circle(c, l_roll, facecolor="#c07d00", edgecolor="k", zorder=6))
    ax.text(c[0] + r_web + 0.01, c[1] + 0.01, "spool", ha="left", fontsize=8)
    # PING))) at the -x end, pointing along +x
    pc = to_pic([(PING_POSITION_M - 0.02, 0.03)])[0]
    art["ping"] = patches.Rectangle((pc[0] - 0.02, pc[1] - 0.02), 0.04, 0.04, angle=0.0,
                                    color="#2c7fb8", zorder=5)
    ax.add_patch(art["ping"])
    for k in range(3):
        ax.add_patch(patches.Arc(pc, 0.08 + 0.05 * k, 0.06 + 0.04 * k, theta1=-35, theta2=35,
                                 color="#2c7fb8", lw=1, zorder=5))
    ax.text(pc[0] - 0.03, pc[1] + 0.06, "PING))) ultrasonic\nreads d = x + 0.5 m", fontsize=8)
    # tilt sensor on the beam, beside the shaft
    tc = to_pic([(-0.05, 0.012)])[0]
    art["tilt"] = patches.Rectangle((tc[0] - 0.015, tc[1] - 0.008), 0.03, 0.016,
                                    angle=-theta_deg, rotation_point="center",
                                    color="#31a354", zorder=5)
    ax.add_patch(art["tilt"])
    ax.annotate("SCA100T-D02 tilt sensor: θ", xy=tc, xytext=(-0.22, 0.19), fontsize=8,
                arrowprops={"arrowstyle": "->", "lw": 0.8})
    # x: from the centre to the spool, drawn parallel to the beam above it
    lift = l_roll + r_web + 0.025
    a0, a1 = to_pic([(0.0, lift), (x, lift)])
    ax.annotate("", xy=a1, xytext=a0, arrowprops={"arrowstyle": "->", "lw": 1.2, "color": "C3"})
    ax.plot(*to_pic([(0.0, 0.0), (0.0, lift + 0.01)]).T, ls=":", color="C3", lw=0.8)
    ax.text(*(0.5 * (a0 + a1) + np.array([0.0, 0.012])), "x", color="C3", ha="center")
    # θ: the arc between the horizontal and the beam
    ax.plot([0.0, 0.38], [0.0, 0.0], ls=":", color="0.4", lw=0.8)
    ax.add_patch(patches.Arc((0.0, 0.0), 0.6, 0.6, theta1=min(0.0, -theta_deg),
                             theta2=max(0.0, -theta_deg), color="C0", lw=1.2))
    ax.text(0.33, -0.02 if theta_deg >= 0 else 0.01, "θ", color="C0")
    # the Arduino closes the loop
    art["arduino"] = patches.FancyBboxPatch((-0.60, -0.27), 0.27, 0.09,
                                            boxstyle="round,pad=0.005", color="#006d77")
    ax.add_patch(art["arduino"])
    ax.text(-0.465, -0.225, "Arduino Uno + motor shield\nu = N̄r − Kx̂ at 100 Hz", color="w",
            ha="center", va="center", fontsize=7)
    for end in (pc, tc, (-0.07, -0.07)):
        ax.plot([-0.33, end[0]], [-0.2, end[1]], ls="--", lw=0.6, color="#006d77", zorder=0)
    ax.set_xlim(-0.65, 0.65)
    ax.set_ylim(-0.33, 0.26)
    ax.set_aspect("equal")
    ax.set_xlabel("position along the bench (m)")
    ax.set_ylabel("height (m)")
    ax.set_title(f"The rig at x = {x:.2f} m, θ = {theta_deg:.1f}°")
    ax.rig_artists = art
    return ax


def _box(ax, xy, w, h, text, **kw):
    from matplotlib import patches

    ax.add_patch(patches.FancyBboxPatch((xy[0] - w / 2, xy[1] - h / 2), w, h,
                                        boxstyle="round,pad=0.02", fc=kw.get("fc", "#eef3f8"),
                                        ec="k", lw=1.0))
    return ax.text(xy[0], xy[1], text, ha="center", va="center", fontsize=kw.get("fs", 10))


def _arrow(ax, a, b, text=None, off=(0.0, 0.12), **kw):
    ax.annotate("", xy=b, xytext=a, arrowprops=dict(arrowstyle="-|>", lw=1.1, color="k",
                                                    shrinkA=0, shrinkB=0, **kw))
    if text:
        ax.text(0.5 * (a[0] + b[0]) + off[0], 0.5 * (a[1] + b[1]) + off[1], text,
                ha="center", va="bottom", fontsize=9)


def draw_block_diagram(ax=None):
    """Draw the report's Figure 4: the state-feedback loop with the reference gain N̄.

    r (m) → N̄ → Σ → u (V) → plant ẋ = A x + B u → x → C → y = x (m), with the state fed
    back through K into the summing junction (minus sign), and u taken to a scope (Fig. 6).

    Parameters
    ----------
    ax : matplotlib.axes.Axes, optional

    Returns
    -------
    matplotlib.axes.Axes
        With ``ax.block_labels``: the text of every block, in signal order.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> draw_block_diagram().block_labels
    ['N̄', 'Σ', 'ẋ = A x + B u', 'C', 'K']
    """
    from matplotlib import patches

    ax = _axes(ax, (9.0, 3.2))
    y0 = 1.0
    labels = []
    ax.text(0.05, y0 + 0.12, "r (m)", ha="center", va="bottom", fontsize=9)
    _arrow(ax, (-0.2, y0), (0.45, y0))
    labels.append(_box(ax, (0.75, y0), 0.6, 0.5, "N̄").get_text())
    _arrow(ax, (1.05, y0), (1.85, y0), "N̄ r (V)", off=(-0.05, 0.12))
    ax.add_patch(patches.Circle((2.0, y0), 0.15, fc="w", ec="k", lw=1.0))
    labels.append(ax.text(2.0, y0, "Σ", ha="center", va="center", fontsize=10).get_text())
    # the signs sit below the incoming lines, clear of the labels above them
    ax.text(1.74, y0 - 0.08, "+", fontsize=10, ha="center", va="top")
    ax.text(2.12, y0 - 0.32, "−", fontsize=11, ha="left", va="center")
    _arrow(ax, (2.15, y0), (3.0, y0), "u (V)")
    labels.append(_box(ax, (3.9, y0), 1.6, 0.6, "ẋ = A x + B u").get_text())
    _arrow(ax, (4.7, y0), (5.65, y0), "x (4 states)", off=(0.05, 0.12))
    labels.append(_box(ax, (6.0, y0), 0.6, 0.5, "C").get_text())
    _arrow(ax, (6.3, y0), (7.2, y0), "y = x (m)")
    # feedback of the full state through K
    ax.plot([5.2, 5.2], [y0, y0 - 0.9], color="k", lw=1.1)
    _arrow(ax, (5.2, y0 - 0.9), (4.2, y0 - 0.9))
    ax.plot(5.2, y0, "ko", ms=3)
    labels.append(_box(ax, (3.9, y0 - 0.9), 0.6, 0.45, "K").get_text())
    ax.plot([3.6, 2.0], [y0 - 0.9, y0 - 0.9], color="k", lw=1.1)
    _arrow(ax, (2.0, y0 - 0.9), (2.0, y0 - 0.15))
    ax.text(2.9, y0 - 0.85, "K x (V)", ha="center", va="bottom", fontsize=9)
    # u to the scope (Fig. 6)
    ax.plot([2.6, 2.6], [y0, y0 + 0.55], color="k", lw=1.1)
    ax.plot(2.6, y0, "ko", ms=3)
    _arrow(ax, (2.6, y0 + 0.55), (3.05, y0 + 0.55))
    ax.text(3.1, y0 + 0.55, "scope: u (V), Fig. 6", va="center", fontsize=8)
    ax.text(7.25, y0 - 0.25, "scope: x (m), Figs. 3, 5", fontsize=8)
    ax.set_xlim(-0.3, 8.2)
    ax.set_ylim(-0.2, 1.9)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title("Figure 4: state feedback u = N̄·r − K·x (report §III)")
    ax.block_labels = labels
    return ax


def pole_zero(poles, zeros=(), ax=None, *, label="poles", marker="x", color=None):
    """Plot poles (×) and zeros (○) in the s-plane.

    Parameters
    ----------
    poles : array_like of complex
        Poles (1/s).
    zeros : array_like of complex
        Zeros (1/s).
    ax : matplotlib.axes.Axes, optional
    label : str
        Legend label of the poles.
    marker : str
        Matplotlib marker of the poles.
    color : str, optional

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> ax = pole_zero([0, 0, -116.04])
    >>> ax.get_xlabel(), ax.get_ylabel()
    ('real part σ (1/s)', 'imaginary part ω (rad/s)')
    """
    ax = _axes(ax, (5.0, 4.0))
    p = np.atleast_1d(np.asarray(poles, dtype=complex))
    ax.plot(p.real, p.imag, ls="none", marker=marker, ms=9, mew=2, label=label, color=color)
    z = np.atleast_1d(np.asarray(zeros, dtype=complex))
    if z.size:
        ax.plot(z.real, z.imag, ls="none", marker="o", mfc="none", ms=9, mew=1.5,
                label="zeros", color=color)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.axvline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("real part σ (1/s)")
    ax.set_ylabel("imaginary part ω (rad/s)")
    ax.grid(True, alpha=0.3)
    return ax


def sgrid(ax, zetas=(0.5, 0.707, 0.8, 0.9), wns=(5.0, 10.0, 20.0), *, color="0.55"):
    """Draw s-plane grid lines: constant damping ratio ζ (rays) and natural frequency ω_n (arcs).

    A pole −ζω_n ± jω_n√(1 − ζ²) lies on the ray at angle arccos ζ from the negative real
    axis and on the circle of radius ω_n. (``control.sgrid`` draws the same on a figure of its
    own; this one draws on any ordinary axes, so it can sit beside other panels.)

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    zetas : sequence of float
        Damping ratios, 0 < ζ < 1.
    wns : sequence of float
        Natural frequencies (rad/s), > 0.
    color : str

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt
    >>> ax = sgrid(plt.figure().add_subplot(), zetas=(0.707,), wns=(10.0,))
    >>> len(ax.lines), [t.get_text() for t in ax.texts]
    (2, ['ζ = 0.707', 'ω_n = 10'])
    """
    r = 1e4
    (x0, _), (_, y1) = ax.get_xlim(), ax.get_ylim()
    r_label = 0.9 * min(abs(min(x0, -1e-9)), abs(max(y1, 1e-9)))   # labels near the plot's edge
    for z in zetas:
        z = float(z)
        if not 0 < z < 1:
            raise ValueError(f"zeta = {z!r} is out of range; allowed: 0 < zeta < 1")
        c, s_ = -z, np.sqrt(1 - z**2)
        ax.plot([0, r * c, np.nan, 0, r * c], [0, r * s_, np.nan, 0, -r * s_], ls=":", lw=0.9,
                color=color, zorder=0, scalex=False, scaley=False)
        ax.annotate(f"ζ = {z:g}", (r_label * c, r_label * s_), xytext=(0, 4),
                    textcoords="offset points", fontsize=7, color=color, ha="center",
                    va="bottom", rotation=np.degrees(np.arctan2(s_, c)) - 180)
    th = np.linspace(np.pi / 2, 3 * np.pi / 2, 181)
    for w in wns:
        w = float(w)
        if not (np.isfinite(w) and w > 0):
            raise ValueError(f"wn = {w!r} is out of range; allowed: finite and > 0 (rad/s)")
        ax.plot(w * np.cos(th), w * np.sin(th), ls=":", lw=0.9, color=color, zorder=0,
                scalex=False, scaley=False)
        ax.annotate(f"ω_n = {w:g}", (-w, 0), xytext=(2, 3), textcoords="offset points",
                    fontsize=7, color=color)
    return ax


def root_locus(locus, ax=None, *, xlim=None, ylim=None, asymptotes=False):
    """Draw root-locus branches (the closed-loop poles over the gains) with units.

    Parameters
    ----------
    locus : object
        Anything with ``loci`` (G × n complex), ``gains`` (G,), ``open_loop_poles`` and
        ``zeros``, e.g. :func:`bblab.design.rootlocus.p_control`'s result.
    ax : matplotlib.axes.Axes, optional
    xlim, ylim : (float, float), optional
        Axis limits (1/s, rad/s).
    asymptotes : bool
        Also draw the n − m asymptotes of the branches that go to infinity: they leave the
        centroid (Σ poles − Σ zeros)/(n − m) at the angles (2q + 1)·180°/(n − m).

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import matplotlib, types
    >>> matplotlib.use("Agg")
    >>> rl = types.SimpleNamespace(loci=np.array([[-1 + 0j], [-2 + 0j]]), gains=np.array([0., 1.]),
    ...                            open_loop_poles=np.array([-1 + 0j]), zeros=np.array([]))
    >>> len(root_locus(rl).lines) > 0
    True
    """
    ax = _axes(ax, (6.0, 4.5))
    loci = np.asarray(locus.loci)
    for i in range(loci.shape[1]):
        ax.plot(loci[:, i].real, loci[:, i].imag, lw=1.5, label=f"branch {i + 1}")
    pole_zero(locus.open_loop_poles, locus.zeros, ax, label="open-loop poles", color="k")
    g = np.asarray(locus.gains, dtype=float)
    if asymptotes:
        p = np.asarray(locus.open_loop_poles, dtype=complex).ravel()
        z = np.asarray(locus.zeros, dtype=complex).ravel()
        k = p.size - z.size
        if k > 0:
            centroid = float(np.real(p.sum() - z.sum())) / k
            for q in range(k):
                ang = (2 * q + 1) * np.pi / k
                ax.plot([centroid, centroid + 1e4 * np.cos(ang)], [0, 1e4 * np.sin(ang)],
                        ls="--", lw=0.9, color="0.45", zorder=0, scalex=False, scaley=False,
                        label="asymptotes" if q == 0 else None)
            ax.plot([centroid], [0], marker="+", ms=10, color="0.3", ls="none",
                    label=f"centroid {centroid:.1f}")
    ax.set_title(f"Root locus, gain {g.min():.3g} … {g.max():.3g}")
    if xlim:
        ax.set_xlim(*xlim)
    if ylim:
        ax.set_ylim(*ylim)
    return ax


def step_plot(t, y, ax=None, *, reference=None, band=0.02, label=None, ylabel=None):
    """Plot a step response with its reference and settling band.

    Parameters
    ----------
    t : array_like
        Time (s).
    y : array_like
        Response (m unless ``ylabel`` says otherwise).
    ax : matplotlib.axes.Axes, optional
    reference : float, optional
        The reference; draws it dashed with a ±band band.
    band : float
        Settling band as a fraction of the reference.
    label : str, optional
        Legend label.
    ylabel : str, optional
        Default ``"spool position x (m)"``.

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> ax = step_plot([0, 1, 2], [0, 0.05, 0.05], reference=0.05)
    >>> ax.get_xlabel()
    'time t (s)'
    """
    ax = _axes(ax)
    ax.plot(t, y, lw=1.5, label=label)
    if reference is not None:
        ax.axhline(reference, ls="--", color="0.3", lw=1.0)
        ax.axhspan(reference * (1 - band), reference * (1 + band), color="0.85", zorder=0)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(ylabel or "spool position x (m)")
    ax.grid(True, alpha=0.3)
    return ax


def control_plot(t, u, ax=None, *, label=None, limit=12.0):
    """Plot the control voltage against time, with the motor's ±limit.

    Parameters
    ----------
    t : array_like
        Time (s).
    u : array_like
        Voltage (V).
    ax : matplotlib.axes.Axes, optional
    label : str, optional
    limit : float or None
        Draws ±limit (V) when given and within 3× the signal's range.

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> control_plot([0, 1], [0.7, 0.0]).get_ylabel()
    'motor voltage u (V)'
    """
    ax = _axes(ax)
    u = np.asarray(u, dtype=float)
    ax.plot(t, u, lw=1.5, label=label)
    if limit is not None and np.max(np.abs(u), initial=0.0) * 3 >= limit:
        for s in (-1, 1):
            ax.axhline(s * limit, color="C3", ls=":", lw=1.0)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("motor voltage u (V)")
    ax.grid(True, alpha=0.3)
    return ax


def fit_plot(log, motor_fit, rolling_fit=None, axes=None, *, window=None):
    """Measured vs fitted beam angle (and spool position) of an identification.

    Parameters
    ----------
    log : bblab.identify.RunLog
    motor_fit : bblab.identify.FitResult
        From :func:`bblab.identify.fit_motor`.
    rolling_fit : bblab.identify.FitResult, optional
        From :func:`bblab.identify.fit_rolling_gain`.
    axes : sequence of matplotlib.axes.Axes, optional
        One (angle) or two (angle, position) axes.
    window : (float, float), optional
        Time window to show (s).

    Returns
    -------
    list of matplotlib.axes.Axes
    """
    n = 2 if rolling_fit is not None else 1
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(n, 1, figsize=(8.0, 2.6 * n), sharex=True, squeeze=False)
        axes = list(axes[:, 0])
    t = log.time
    sel = slice(None) if window is None else (t >= window[0]) & (t <= window[1])
    panels = [(log.angle, motor_fit.predicted["angle"], "C0", "beam angle θ (rad)")]
    if rolling_fit is not None:
        panels.append((log.position, rolling_fit.predicted["position"], "C1",
                       "spool position x (m)"))
    for i, (measured, fitted, color, ylabel) in enumerate(panels):
        ax = axes[i]
        ax.plot(t[sel], measured[sel], ".", ms=2, color="0.5", label="measured (log)")
        ax.plot(t[sel], fitted[sel], lw=1.2, color=color, label="fitted model")
        ax.set_ylabel(ylabel)
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t (s)")
    return axes
