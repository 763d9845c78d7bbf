# tuner.py - the tuning widget: sliders wired to the step functions, a figure updated in place
"""The ipywidgets face of :mod:`bblab.teach.tuning` (notebook 07).

* :func:`tuner`: sliders for the dominant poles or for K; each move calls
  :func:`~bblab.teach.tuning.step_for_poles` (or :func:`~bblab.teach.tuning.step_for_gains`)
  and :func:`~bblab.teach.tuning.evaluate_specs`, and shows the verdict and the step.
* :class:`StepFigure`: the step's figure, made once. A move puts the new traces into its
  three lines and redraws only them over a cached picture of the axes (blitting); the axes
  are drawn again only when a limit changes (the record's length, or the voltage leaving its
  axis). The picture goes to an ``ipywidgets.Image`` as PNG, so the notebook does not rebuild
  a figure, lay it out and encode it through the inline backend at every move (issue 12).

Measured on a loaded 2-core machine: the step and its verdict take 2–3 ms with the default
BLAS threading, the figure update about 20 ms against about 500 ms for a new figure
(``benchmarks/bench_slider.py``); slider to redrawn plot in the browser 60–160 ms against
340–440 ms (``tests/test_browser.py``, which prints it).
"""

from __future__ import annotations

import io

import numpy as np

__all__ = ["StepFigure", "tuner"]

#: What a trace may reach before it is clipped for drawing (an unstable loop's 1e300 V).
_DRAW_LIMIT = 1e6


class StepFigure:
    """A tuning step's figure (position with the spec bands, the error zoom, the voltage),
    drawn once and updated in place.

    Parameters
    ----------
    reference : float
        Step size (m).
    specs : Specs
        The spec bands to draw.
    figsize : (float, float)
        Size (in).
    dpi : float
        Resolution (pixels per inch).

    Attributes
    ----------
    figure : matplotlib.figure.Figure
        An Agg figure made without pyplot (the notebook never shows it on its own).
    lines : list of matplotlib.lines.Line2D
        Position, error and voltage.
    full_draws, blits : int
        How many updates drew the whole figure, and how many only its lines.

    Examples
    --------
    >>> from bblab.teach import tuning
    >>> f = StepFigure(0.05, tuning.REPORT_SPECS)
    >>> png = f.update(tuning.step_for_poles(6, 6))
    >>> png[:4] == b"\\x89PNG", f.full_draws
    (True, 1)
    >>> _ = f.update(tuning.step_for_poles(6.1, 6))   # same axes: only the lines are redrawn
    >>> f.full_draws, f.blits
    (1, 1)
    """

    def __init__(self, reference, specs, *, figsize=(7.0, 6.0), dpi=100):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from .tuning import MAX_HORIZON_S, step_axes

        self.figure = Figure(figsize=figsize, dpi=dpi)
        self.canvas = FigureCanvasAgg(self.figure)
        self.axes = self.figure.subplots(3, 1, sharex=True, height_ratios=(2, 1.3, 1))
        # the bands run to the longest default record; the time axis shows what is plotted
        self.lines = step_axes(self.axes, reference, specs, MAX_HORIZON_S)
        for line in self.lines:
            line.set_animated(True)   # left out of the cached picture of the axes
        self.axes[0].set_xlim(0.0, 3.0)
        self.figure.tight_layout()
        self._background = None
        self._limits = None
        self.full_draws = 0
        self.blits = 0

    def _voltage_limits(self, u):
        """The voltage axis: kept while the trace fills at least half of it, else refitted
        with a quarter of the trace's span above and below (0 V always shown)."""
        u = u[np.isfinite(u)]
        lo, hi = (min(0.0, float(u.min())), max(0.0, float(u.max()))) if u.size else (-1.0, 1.0)
        span = max(hi - lo, 1e-3)
        if self._limits is not None:
            a, b = self._limits[1]
            if a <= lo and hi <= b and span >= 0.5 * (b - a):
                return a, b
        return lo - 0.25 * span, hi + 0.25 * span

    def update(self, step):
        """Show a step: new data in the lines, redrawn over the cached axes.

        Parameters
        ----------
        step : TuningStep

        Returns
        -------
        bytes
            The figure as PNG.
        """
        traces = [np.clip(y, -_DRAW_LIMIT, _DRAW_LIMIT) for y in step.traces()]
        for line, y in zip(self.lines, traces):
            line.set_data(step.time, y)
        limits = (float(step.time[-1]), self._voltage_limits(traces[-1]))
        if limits != self._limits or self._background is None:
            self._limits = limits
            self.axes[0].set_xlim(0.0, limits[0])
            self.axes[-1].set_ylim(*limits[1])
            self.canvas.draw()   # the axes, ticks and bands; the animated lines are left out
            self._background = self.canvas.copy_from_bbox(self.figure.bbox)
            self.full_draws += 1
        else:
            self.canvas.restore_region(self._background)
            self.blits += 1
        for ax, line in zip(self.axes, self.lines):
            ax.draw_artist(line)
        return self.png()

    def png(self):
        """The canvas as it is now, as PNG (RGB, fast zlib level: about 10 ms at 700×600)."""
        from PIL import Image  # Pillow: matplotlib requires it (and matplotlib.image imports it)

        rgb = np.asarray(self.canvas.buffer_rgba())[..., :3]
        buf = io.BytesIO()
        Image.fromarray(rgb).save(buf, format="png", compress_level=1)
        return buf.getvalue()


def tuner(mode="poles", *, sys=None, specs=None, amplitude=0.05, horizon_s=None,
          continuous_update=False):
    """An ipywidgets tuner: sliders for the dominant poles or for K, a live step with the
    spec bands, the metrics and the pass/fail verdict.

    The sliders call :func:`~bblab.teach.tuning.step_for_poles` (or
    :func:`~bblab.teach.tuning.step_for_gains`) and :func:`~bblab.teach.tuning.evaluate_specs`;
    nothing is computed here that a headless cell cannot call. The plot is one
    :class:`StepFigure`, updated in place at every move.

    Parameters
    ----------
    mode : {"poles", "gains"}
        Sliders for σ, ω and the two fast poles, or for the four entries of K.
    sys : control.StateSpace, optional
        Continuous plant (default ``bblab.model.linear()``).
    specs : Specs, optional
        Default :data:`~bblab.teach.stepspecs.REPORT_SPECS`.
    amplitude : float
        Step size (m).
    horizon_s : float, optional
        Length of the plotted response (s); default: it follows the design (see
        :func:`~bblab.teach.tuning.step_for_gains`).
    continuous_update : bool
        Recompute while a slider is dragged (True) or on release (False).

    Returns
    -------
    ipywidgets.VBox
        The widget; its ``.sliders`` (dict name → slider), ``.verdict`` (the current
        :class:`~bblab.teach.stepspecs.SpecVerdict`), ``.result`` (the current
        :class:`~bblab.teach.tuning.TuningStep`), ``.figure`` (its :class:`StepFigure`),
        ``.image`` (the ``ipywidgets.Image`` showing it) and ``.update()`` are there for
        scripting and tests.

    Raises
    ------
    ValueError
        An unknown mode.

    Examples
    --------
    >>> w = tuner("gains")
    >>> sorted(w.sliders)
    ['K0', 'K1', 'K2', 'K3']
    >>> w.sliders["K2"].value = 5.0
    >>> w.verdict.passed
    False
    """
    import ipywidgets as widgets

    from .. import design as _design
    from . import tuning
    from .stepspecs import FAST_POLES, REPORT_SPECS, dominant_poles

    if mode not in ("poles", "gains"):
        raise ValueError(f"mode = {mode!r} is not allowed; allowed: ['poles', 'gains']")
    sys = tuning._check_plant(sys)
    specs = REPORT_SPECS if specs is None else specs
    style = {"description_width": "9em"}
    layout = widgets.Layout(width="30em")

    def slider(desc, value, lo, hi, step, fmt=".2f"):
        return widgets.FloatSlider(value=value, min=lo, max=hi, step=step, description=desc,
                                   readout_format=fmt, continuous_update=continuous_update,
                                   style=style, layout=layout)

    base = _design.place(sys, dominant_poles(6.0, 6.0))
    if mode == "poles":
        sliders = {
            "sigma": slider("σ (1/s)", 6.0, 0.5, 20.0, 0.1),
            "omega": slider("ω (rad/s)", 6.0, 0.0, 20.0, 0.1),
            "p3": slider("pole 3 (1/s)", FAST_POLES[0], -100.0, -1.0, 1.0, ".0f"),
            "p4": slider("pole 4 (1/s)", FAST_POLES[1], -150.0, -1.0, 1.0, ".0f"),
        }
    else:
        K = base.K
        sliders = {
            "K0": slider("K₀ (V/m)", round(K[0], 3), 0.0, 40.0, 0.01, ".3f"),
            "K1": slider("K₁ (V s/m)", round(K[1], 3), 0.0, 10.0, 0.01, ".3f"),
            "K2": slider("K₂ (V/rad)", round(K[2], 4), -1.0, 6.0, 0.001, ".4f"),
            "K3": slider("K₃ (V s/rad)", round(K[3], 4), -0.05, 0.05, 0.0001, ".4f"),
        }
    text = widgets.HTML()
    figure = StepFigure(amplitude, specs)
    image = widgets.Image(format="png")
    box = widgets.VBox([widgets.HBox([widgets.VBox(list(sliders.values())), text]), image])

    def compute():
        v = {k: s.value for k, s in sliders.items()}
        if mode == "poles":
            return tuning.step_for_poles(v["sigma"], v["omega"], fast=(v["p3"], v["p4"]),
                                         sys=sys, amplitude=amplitude, horizon_s=horizon_s)
        return tuning.step_for_gains([v["K0"], v["K1"], v["K2"], v["K3"]], sys=sys,
                                     amplitude=amplitude, horizon_s=horizon_s)

    def update(*_):
        try:
            res = compute()
        except ValueError as e:  # e.g. a pole set place() refuses
            text.value = f"<pre>{e}</pre>"
            return
        verdict = tuning.evaluate_specs(res, specs)
        box.result, box.verdict = res, verdict
        k = ", ".join(f"{g:.4g}" for g in res.K)
        text.value = f"<pre>K = [{k}]\nNbar = {res.Nbar:.4g} V/m\n\n{verdict.summary()}</pre>"
        image.value = figure.update(res)

    for s in sliders.values():
        s.observe(update, names="value")
    box.sliders, box.update, box.figure, box.image = sliders, update, figure, image
    update()
    return box
