# disturb.py - disturbances and faults as data: a ball kick, a push, PING dropout and noise, tilt drift, deadband
"""One disturbance and fault API for :func:`bblab.simulate.simulate`, the simulated rig and
firmware in the loop.

A :class:`Disturbances` spec is a seed and a tuple of items, each a small frozen dataclass:

========== ======================================================= ============================
kind       what happens                                            fields (units)
========== ======================================================= ============================
``kick``   a ball kick: ẋ jumps by ``dv`` at ``t``                   ``t`` (s), ``dv`` (m/s)
``push``   a constant push (a tilted table): ẍ gets ``a`` more      ``t`` (s), ``a`` (m/s²),
           from ``t`` for ``dur``                                   ``dur`` (s, default ∞)
``dropout`` the PING gives no echo to the triggers in ``[t, t+dur)`` ``t`` (s), ``dur`` (s)
``burst``  Gaussian noise of ``sigma`` on the PING position in       ``t`` (s), ``dur`` (s),
           ``[t, t+dur)``, seeded                                   ``sigma`` (m)
``drift``  the tilt sensor's offset drifts by ``rate`` from ``t``     ``t`` (s), ``rate`` (mV/s),
           for ``dur`` (then it holds)                              ``dur`` (s, default ∞)
``deadband`` the motor does nothing below ``V``; above it gets      ``V`` (V)
           ``u − sign(u)·V`` (always on)
========== ======================================================= ============================

Written as text (``--disturb`` on ``bblab rig serve``, the ``disturb=`` argument everywhere):
items separated by ``;``, each ``kind:field=value,field=value``, and optionally ``seed=N``::

    kick:t=2,dv=0.05;deadband:V=0.8
    burst:t=1,dur=0.5,sigma=0.002;drift:rate=5;seed=3

or as JSON, ``{"seed": 3, "items": [{"kind": "kick", "t": 2, "dv": 0.05}]}``
(:meth:`Disturbances.to_dict`).

**When.** ``t`` counts seconds of the run: in :func:`~bblab.simulate.simulate` from its
t = 0; on a rig (simulated or firmware in the loop) from the first telemetry frame that
reports ``ARMED`` after a ``START`` line, which is t = 0 of ``Rig.step_experiment``. Every
``START`` restarts the clock; before the first one only ``deadband`` acts. A kick lands and a
push changes at the first plant step at or after its time (a control period in
``simulate()`` and on the simulated rig, 1 ms in firmware in the loop). PING items act on
the PING measurements of the control periods k whose time k·T lies in ``[t, t+dur)``, with
the same seeded noise for period k in all three, so a burst gives the same numbers
everywhere. On a rig the echo of period k is used at period k + 1 (the firmware times the
echo while the next period waits); ``simulate()`` uses it at once.

**Effects that follow from the firmware.** A dropout trips the firmware's ball-lost stop
(``BALL``, PROTOCOL.md): the motor is switched off and stays off until the next ``START``.
``simulate()`` models the same stop, with the event ``(t, "fault", "BALL")``.

:class:`Schedule` evaluates a spec at run times; every consumer uses it, so the three agree
by construction.
"""

from __future__ import annotations

import json
import math
from dataclasses import MISSING, asdict, dataclass, fields
from typing import ClassVar

import numpy as np

__all__ = [
    "KINDS",
    "Burst",
    "Deadband",
    "Disturbances",
    "Drift",
    "Dropout",
    "Kick",
    "Push",
    "Schedule",
    "as_disturbances",
]

_EPS = 1e-9          # s: times within this of a boundary count as on it
_T_MAX = 3600.0      # s: the latest start of an item (an hour of run)
_DUR_MAX = 60.0      # s: the longest dropout or burst


class _Item:
    """Common checks: every field finite (``dur`` may be ∞) and in its range."""

    kind: ClassVar[str] = ""
    #: field -> (unit, lo, hi, infinite allowed)
    RANGES: ClassVar[dict] = {}

    def __post_init__(self):
        for f in fields(self):
            unit, lo, hi, inf_ok = self.RANGES[f.name]
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(f"disturbance {self.kind}.{f.name} = {v!r} is not a number; "
                                 f"allowed: {_range_text(f.name, lo, hi, inf_ok)} ({unit})")
            v = float(v)
            ok = (math.isinf(v) and v > 0 and inf_ok) or (math.isfinite(v) and lo <= v <= hi)
            if f.name == "dur" and ok and not v > 0:
                ok = False
            if not ok:
                raise ValueError(f"disturbance {self.kind}.{f.name} = {v!r} is out of range; "
                                 f"allowed: {_range_text(f.name, lo, hi, inf_ok)} ({unit})")
            object.__setattr__(self, f.name, v)

    def to_dict(self):
        """The item as a plain dict, ``kind`` first."""
        return {"kind": self.kind, **asdict(self)}

    def __str__(self):
        return self.kind + ":" + ",".join(f"{k}={_num(v)}" for k, v in asdict(self).items())


def _range_text(name, lo, hi, inf_ok):
    if name == "dur":
        return f"> 0 and <= {_num(hi)}" + (", or inf" if inf_ok else "")
    return f"{_num(lo)} … {_num(hi)}"


def _num(v):
    return "inf" if math.isinf(v) else f"{v:g}"


@dataclass(frozen=True)
class Kick(_Item):
    """A ball kick: the spool's velocity ẋ jumps by ``dv`` (m/s) at run time ``t`` (s).

    Examples
    --------
    >>> Kick(t=2, dv=0.05)
    Kick(t=2.0, dv=0.05)
    """

    t: float
    dv: float
    kind: ClassVar[str] = "kick"
    RANGES: ClassVar[dict] = {"t": ("s", 0.0, _T_MAX, False), "dv": ("m/s", -1.0, 1.0, False)}


@dataclass(frozen=True)
class Push(_Item):
    """A constant push on the spool: ẍ gets ``a`` (m/s²) more from ``t`` (s) for ``dur`` (s).

    A table tilted by φ (rad) pushes with a ≈ A·sin φ, where A is the plant's rolling gain
    (``bblab.simulate.plant_coefficients()["a"]``); the tilt sensor on the beam would also
    read φ more (add a ``drift`` for that).

    Examples
    --------
    >>> Push(t=1, a=0.02).dur
    inf
    """

    t: float
    a: float
    dur: float = math.inf
    kind: ClassVar[str] = "push"
    RANGES: ClassVar[dict] = {"t": ("s", 0.0, _T_MAX, False), "a": ("m/s^2", -1.0, 1.0, False),
                              "dur": ("s", 0.0, _T_MAX, True)}


@dataclass(frozen=True)
class Dropout(_Item):
    """The PING gives no echo to the triggers of the periods in ``[t, t+dur)`` (s).

    The firmware's ball-lost stop trips at the first of them (PROTOCOL.md, ``BALL``).

    Examples
    --------
    >>> Dropout(t=1.0, dur=0.03).dur
    0.03
    """

    t: float
    dur: float
    kind: ClassVar[str] = "dropout"
    RANGES: ClassVar[dict] = {"t": ("s", 0.0, _T_MAX, False), "dur": ("s", 0.0, _DUR_MAX, False)}


@dataclass(frozen=True)
class Burst(_Item):
    """Gaussian noise of standard deviation ``sigma`` (m) on the PING position in ``[t, t+dur)``.

    Examples
    --------
    >>> Burst(t=1, dur=0.5, sigma=0.002).sigma
    0.002
    """

    t: float
    dur: float
    sigma: float
    kind: ClassVar[str] = "burst"
    RANGES: ClassVar[dict] = {"t": ("s", 0.0, _T_MAX, False), "dur": ("s", 0.0, _DUR_MAX, False),
                              "sigma": ("m", 0.0, 0.05, False)}


@dataclass(frozen=True)
class Drift(_Item):
    """The tilt sensor's output offset drifts by ``rate`` (mV/s) from ``t`` (s) for ``dur`` (s).

    The offset is rate·(τ − t) at run time τ, held after ``t + dur``; 2 mV is 1 mrad of
    apparent tilt (the SCA100T-D02's 2 V/g).

    Examples
    --------
    >>> Drift(t=0, rate=5.0).dur
    inf
    """

    t: float = 0.0
    rate: float = 0.0
    dur: float = math.inf
    kind: ClassVar[str] = "drift"
    RANGES: ClassVar[dict] = {"t": ("s", 0.0, _T_MAX, False),
                              "rate": ("mV/s", -100.0, 100.0, False),
                              "dur": ("s", 0.0, _T_MAX, True)}


@dataclass(frozen=True)
class Deadband(_Item):
    """A motor deadband of ``V`` (V): |u| ≤ V does nothing, above it the motor gets u − sign(u)·V.

    Always on (it is a property of the motor, not of the run); it adds to a deadzone the
    plant already has (``Blocks.deadzone_V``, ``SimRig(deadzone_V=)``).

    Examples
    --------
    >>> Deadband(V=0.8).V
    0.8
    """

    V: float
    kind: ClassVar[str] = "deadband"
    RANGES: ClassVar[dict] = {"V": ("V", 0.0, 12.0, False)}


#: The kinds by name.
KINDS = {c.kind: c for c in (Kick, Push, Dropout, Burst, Drift, Deadband)}


def _fields_text(cls):
    return ", ".join(f"{f.name} ({cls.RANGES[f.name][0]})" for f in fields(cls))


def _item(kind, values):
    cls = KINDS.get(kind)
    if cls is None:
        raise ValueError(f"disturbance kind {kind!r} is not allowed; allowed: {', '.join(KINDS)}")
    names = {f.name for f in fields(cls)}
    for k in values:
        if k not in names:
            raise ValueError(f"disturbance {kind} field {k!r} is not allowed; allowed: "
                             f"{_fields_text(cls)}")
    try:
        return cls(**values)
    except TypeError:
        need = [f.name for f in fields(cls) if f.name not in values and f.default is MISSING]
        raise ValueError(f"disturbance {kind} needs {', '.join(need)}; its fields: "
                         f"{_fields_text(cls)}") from None


@dataclass(frozen=True)
class Disturbances:
    """A disturbance and fault spec: items and the seed of their noise.

    Parameters
    ----------
    items : tuple of Kick, Push, Dropout, Burst, Drift, Deadband
        At most one :class:`Deadband`.
    seed : int
        Seed of the noise bursts (``numpy.random.SeedSequence([seed, item index])``).

    Raises
    ------
    ValueError
        A field out of range (naming it, its value and the allowed range), an unknown kind
        or field, two deadbands, a seed that is not a non-negative integer.

    Examples
    --------
    >>> d = Disturbances.parse("kick:t=2,dv=0.05;deadband:V=0.8")
    >>> d.items
    (Kick(t=2.0, dv=0.05), Deadband(V=0.8))
    >>> str(d), d.deadband_V
    ('kick:t=2,dv=0.05;deadband:V=0.8', 0.8)
    >>> Disturbances.parse("kick:t=2,dv=5")
    Traceback (most recent call last):
    ...
    ValueError: disturbance kick.dv = 5.0 is out of range; allowed: -1 … 1 (m/s)
    """

    items: tuple = ()
    seed: int = 0

    def __post_init__(self):
        items = tuple(self.items)
        for it in items:
            if not isinstance(it, _Item):
                raise ValueError(f"disturbance item {it!r} is not allowed; allowed: "
                                 f"{', '.join(c.__name__ for c in KINDS.values())}")
        if sum(isinstance(it, Deadband) for it in items) > 1:
            raise ValueError("disturbance deadband is given twice; allowed: at most one")
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise ValueError(f"disturbance seed = {s!r} is out of range; allowed: an integer >= 0")
        object.__setattr__(self, "items", items)
        object.__setattr__(self, "seed", int(s))

    # -- reading and writing ---------------------------------------------------------------
    @classmethod
    def parse(cls, text, seed=None):
        """A spec from text: ``kind:f=v,f=v;…[;seed=N]``, or JSON (see :meth:`to_dict`).

        Parameters
        ----------
        text : str
            The spec; '' or None: no disturbance.
        seed : int, optional
            Overrides a ``seed`` in the text; default the text's, else 0.

        Raises
        ------
        ValueError
            A malformed item, naming it.
        """
        text = (text or "").strip()
        if text.startswith(("{", "[")):
            try:
                data = json.loads(text)
            except json.JSONDecodeError as e:
                raise ValueError(f"disturbance JSON is not valid: {e}") from None
            out = cls.from_dict(data if isinstance(data, dict) else {"items": data})
            return out if seed is None else cls(out.items, seed)
        items, text_seed = [], 0
        for part in filter(None, (p.strip() for p in text.split(";"))):
            if part.startswith("seed") and ":" not in part:
                key, sep, val = part.partition("=")
                if key.strip() != "seed" or not sep or not val.strip().isdigit():
                    raise ValueError(f"disturbance {part!r} is not allowed; allowed: seed=N "
                                     "(an integer >= 0)")
                text_seed = int(val)
                continue
            kind, sep, rest = part.partition(":")
            if not sep:
                raise ValueError(f"disturbance {part!r} is not allowed; allowed: kind:field=value,"
                                 f"... with kind one of {', '.join(KINDS)} (e.g. kick:t=2,dv=0.05)")
            values = {}
            for kv in filter(None, (s.strip() for s in rest.split(","))):
                k, sep, v = kv.partition("=")
                if not sep:
                    raise ValueError(f"disturbance {kind.strip()} item {kv!r} is not allowed; "
                                     "allowed: field=value")
                try:
                    values[k.strip()] = float(v)
                except ValueError:
                    raise ValueError(f"disturbance {kind.strip()}.{k.strip()} = {v.strip()!r} "
                                     "is not a number") from None
            items.append(_item(kind.strip(), values))
        return cls(tuple(items), text_seed if seed is None else seed)

    @classmethod
    def from_dict(cls, data):
        """A spec from :meth:`to_dict`'s form: ``{"seed": N, "items": [{"kind": …, …}]}``."""
        if not isinstance(data, dict):
            raise ValueError(f"disturbance spec {data!r} is not allowed; allowed: a dict with "
                             "'items' (and 'seed')")
        extra = set(data) - {"seed", "items"}
        if extra:
            raise ValueError(f"disturbance spec key {sorted(extra)[0]!r} is not allowed; "
                             "allowed: seed, items")
        items = []
        for d in data.get("items") or ():
            if not isinstance(d, dict) or "kind" not in d:
                raise ValueError(f"disturbance item {d!r} is not allowed; allowed: a dict with "
                                 "'kind' and its fields")
            d = dict(d)
            items.append(_item(d.pop("kind"), d))
        return cls(tuple(items), data.get("seed", 0))

    def to_dict(self):
        """The spec as JSON-ready data: ``{"seed": N, "items": [{"kind": …, field: value}]}``;
        a ``dur`` of ∞ (the default) is left out, as JSON has no infinity."""
        items = []
        for it in self.items:
            d = it.to_dict()
            if math.isinf(d.get("dur", 0.0)):
                del d["dur"]
            items.append(d)
        return {"seed": self.seed, "items": items}

    def to_json(self):
        """:meth:`to_dict` as a JSON string."""
        return json.dumps(self.to_dict())

    def __str__(self):
        s = ";".join(str(it).replace(",dur=inf", "") for it in self.items)
        return s + (f";seed={self.seed}" if self.seed else "")

    def __bool__(self):
        return bool(self.items)

    # -- what it holds -----------------------------------------------------------------------
    @property
    def deadband_V(self):
        """The motor deadband (V), 0 without one."""
        return next((it.V for it in self.items if isinstance(it, Deadband)), 0.0)

    @property
    def timed(self):
        """Whether any item acts at run times (all but the deadband)."""
        return any(not isinstance(it, Deadband) for it in self.items)

    def of(self, kind):
        """The items of one kind (a tuple)."""
        cls = KINDS[kind] if isinstance(kind, str) else kind
        return tuple(it for it in self.items if isinstance(it, cls))

    def schedule(self, period_s=0.01):
        """A :class:`Schedule` for a loop of period ``period_s`` (s)."""
        return Schedule(self, period_s)


def as_disturbances(spec, seed=None):
    """A :class:`Disturbances` from a spec, text, a dict or None (no disturbance).

    Examples
    --------
    >>> as_disturbances(None).items, str(as_disturbances("deadband:V=0.5"))
    ((), 'deadband:V=0.5')
    """
    if spec is None:
        return Disturbances(seed=0 if seed is None else seed)
    if isinstance(spec, Disturbances):
        return spec if seed is None else Disturbances(spec.items, seed)
    if isinstance(spec, str):
        return Disturbances.parse(spec, seed)
    if isinstance(spec, dict):
        d = Disturbances.from_dict(spec)
        return d if seed is None else Disturbances(d.items, seed)
    if isinstance(spec, _Item):
        return Disturbances((spec,), 0 if seed is None else seed)
    if isinstance(spec, (list, tuple)):
        return Disturbances(tuple(spec), 0 if seed is None else seed)
    raise ValueError(f"disturb = {spec!r} is not allowed; allowed: a Disturbances, its text "
                     "(kind:field=value;...), its dict, an item or None")


class Schedule:
    """A spec evaluated at run times, for a loop of period ``period_s``.

    Every consumer (``simulate()``, the simulated rig, firmware in the loop) asks it the same
    questions, so the three do the same thing at the same run time.

    Parameters
    ----------
    spec : Disturbances
    period_s : float
        The control period T (s).

    Examples
    --------
    >>> s = Disturbances.parse("kick:t=0.02,dv=0.1;burst:t=0,dur=0.03,sigma=0.001").schedule()
    >>> s.kick(0.0, 0.01), s.kick(0.01, 0.02), s.kick(0.02, 0.03)
    (0.0, 0.1, 0.0)
    >>> lost, noise = s.ping(1)
    >>> lost, round(noise * 1e3, 4)
    (False, -0.9805)
    """

    def __init__(self, spec, period_s=0.01):
        if not (period_s > 0 and math.isfinite(period_s)):
            raise ValueError(f"period_s = {period_s!r} is out of range; allowed: finite and > 0 (s)")
        self.spec = spec
        self.T = float(period_s)
        self.deadband_V = spec.deadband_V
        self._kicks = [(it.t, it.dv) for it in spec.of(Kick)]
        self._pushes = [(it.t, it.t + it.dur, it.a) for it in spec.of(Push)]
        self._drifts = [(it.t, it.dur, it.rate) for it in spec.of(Drift)]
        self._drops = [self._window(it) for it in spec.of(Dropout)]
        self._bursts = []
        for i, it in enumerate(spec.items):
            if isinstance(it, Burst):
                k0, k1 = self._window(it)
                rng = np.random.default_rng(np.random.SeedSequence([spec.seed, i]))
                self._bursts.append((k0, k1, it.sigma, rng.standard_normal(max(0, k1 - k0))))

    def _window(self, it):
        """Periods k with t ≤ k·T < t + dur: [k0, k1)."""
        k0 = math.ceil(it.t / self.T - _EPS)
        k1 = math.ceil((it.t + it.dur) / self.T - _EPS)
        return k0, k1

    def kick(self, t0, t1):
        """Sum of the kicks that land in (t0, t1] (m/s); ``t0`` None: from −∞."""
        lo = -math.inf if t0 is None else t0 + _EPS
        return float(sum(dv for t, dv in self._kicks if lo < t <= t1 + _EPS))

    def push(self, t):
        """The push acting at run time ``t`` (m/s²), for the plant step that starts then."""
        return float(sum(a for t0, t1, a in self._pushes if t0 - _EPS <= t < t1 - _EPS))

    def tilt_offset_mv(self, t):
        """The tilt sensor's drifted offset at run time ``t`` (mV)."""
        return float(sum(rate * min(max(t - t0, 0.0), dur) for t0, dur, rate in self._drifts))

    def period(self, t):
        """The control period index k of run time ``t`` (nearest k·T)."""
        return int(math.floor(t / self.T + 0.5))

    def ping(self, k):
        """What happens to the PING measurement of period ``k``: ``(lost, noise_m)``.

        Returns
        -------
        (bool, float)
            Whether the echo is lost (dropout), and the noise added to the position (m).
        """
        lost = any(k0 <= k < k1 for k0, k1 in self._drops)
        noise = 0.0
        for k0, k1, sigma, z in self._bursts:
            if k0 <= k < k1:
                noise += sigma * float(z[k - k0])
        return lost, noise

    @property
    def plant_items(self):
        """Whether any kick or push acts on the plant."""
        return bool(self._kicks or self._pushes)
