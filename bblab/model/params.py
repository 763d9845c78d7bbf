# params.py - parameter sets for the ball-and-beam rig: load, validate, derive
"""Parameter sets are data.

A parameter set lives in the package data, ``bblab/data/params/<name>.json`` in SI units, each value with
its source in the report.  :func:`load` reads and validates one; the report's
formulas (App. 3 and App. 4) are functions here, so a notebook can show how each
number was obtained.

Every field must be finite and positive.  A bad value raises :class:`ValueError`
naming the field, the value and the allowed range.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..core.resources import data_dir

__all__ = [
    "PARAMS_DIR",
    "Spool",
    "Motor",
    "Params",
    "load",
    "available",
    "validate_field",
    "disk_mass_inertia",
    "spool_mass_inertia",
    "cuboid_inertia",
    "beam_inertia",
    "tilt_sensor_inertia",
    "system_inertia",
    "oz_in_to_N_m",
    "V_per_krpm_to_V_s_per_rad",
    "no_load_check",
    "NoLoadCheck",
]

#: Folder holding the shipped parameter sets (``published.json`` ...), inside the package
#: (found through importlib.resources, so a wheel install has them too).
PARAMS_DIR = data_dir("params")


def validate_field(name, value, *, low=0.0, low_inclusive=False, high=math.inf, unit=""):
    """Check one parameter value and return it as a float.

    Parameters
    ----------
    name : str
        Dotted field name used in the error message, e.g. ``"spool.mass"``.
    value : float
        The value to check.
    low, high : float
        Allowed range; ``low`` is exclusive unless ``low_inclusive``.
    unit : str
        Unit shown in the message.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If the value is not a finite number inside the range.

    Examples
    --------
    >>> validate_field("spool.mass", 0.0094, unit="kg")
    0.0094
    >>> validate_field("spool.mass", -1, unit="kg")
    Traceback (most recent call last):
    ...
    ValueError: spool.mass = -1 is out of range; allowed: finite and > 0 (kg)
    """
    op = ">=" if low_inclusive else ">"
    allowed = "finite" + (f" and {op} {low:g}" if math.isfinite(low) else "")
    allowed += (f" and <= {high:g}" if math.isfinite(high) else "") + (f" ({unit})" if unit else "")
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} = {_shown(value)} is not a number; allowed: {allowed}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range, e.g. 10**400 in a JSON file
        v = math.inf
    if not math.isfinite(v) or v > high or (v < low if low_inclusive else v <= low):
        raise ValueError(f"{name} = {_shown(value)} is out of range; allowed: {allowed}")
    return v


def _shown(value, limit=40):
    """``repr(value)``, shortened when it is huge (an integer of 400 digits, a long list)."""
    text = repr(value)
    if len(text) <= limit:
        return text
    if isinstance(value, int):
        return f"{text[:12]}... ({len(text.lstrip('-'))}-digit integer)"
    return text[: limit - 3] + "..."


@dataclass(frozen=True)
class Spool:
    """The rolling spool (the report's "ball").

    Attributes
    ----------
    mass : float
        m_s (kg).
    inertia : float
        J_s (kg m^2) about the CONTACT point, as App. 3 computes it
        (it adds the parallel-axis term m·R_rot²).
    rolling_radius : float
        l (m), spool centre to the contact with the beam.
    """

    mass: float
    inertia: float
    rolling_radius: float

    def __post_init__(self):
        for f, unit in (("mass", "kg"), ("inertia", "kg m^2"), ("rolling_radius", "m")):
            object.__setattr__(self, f, validate_field(f"spool.{f}", getattr(self, f), unit=unit))

    @property
    def centre_inertia(self):
        """Inertia about the spool centre, J − m·l² (kg m^2)."""
        return self.inertia - self.mass * self.rolling_radius**2

    def check_contact_inertia(self):
        """Refuse a contact-point inertia that is not above m·l² (needed by the corrected model).

        Raises
        ------
        ValueError
            Naming ``spool.inertia``, its value and the lower bound m·l².
        """
        bound = self.mass * self.rolling_radius**2
        if not self.inertia > bound:
            raise ValueError(
                f"spool.inertia = {self.inertia!r} is out of range; allowed: > m*l^2 = {bound:.6g} "
                "(kg m^2; it is taken about the contact point, so it must exceed the "
                "parallel-axis term)")


@dataclass(frozen=True)
class Motor:
    """The Globe 415A832 gearmotor and everything it drives.

    Attributes
    ----------
    torque_constant : float
        K_t (N m/A), motor side.
    resistance : float
        R (ohm), armature.
    system_inertia : float
        J_sys (kg m^2), reflected to the motor shaft.
    gear_ratio : float
        N, motor turns per output turn (>= 1).
    """

    torque_constant: float
    resistance: float
    system_inertia: float
    gear_ratio: float = 187.68

    def __post_init__(self):
        for f, unit in (("torque_constant", "N m/A"), ("resistance", "ohm"),
                        ("system_inertia", "kg m^2")):
            object.__setattr__(self, f, validate_field(f"motor.{f}", getattr(self, f), unit=unit))
        object.__setattr__(self, "gear_ratio", validate_field(
            "motor.gear_ratio", self.gear_ratio, low=1.0, low_inclusive=True, unit="motor turns per beam turn"))


@dataclass(frozen=True)
class Params:
    """A full parameter set in SI units.

    Attributes
    ----------
    gravity : float
        g (m/s^2).
    spool : Spool
    motor : Motor
    name : str
        Where the set came from.
    extra : dict
        Optional blocks carried along unvalidated by the model (``datasheet``,
        ``geometry``) as plain values.
    """

    gravity: float
    spool: Spool
    motor: Motor
    name: str = "custom"
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "gravity", validate_field("gravity", self.gravity, high=100.0, unit="m/s^2"))

    @classmethod
    def from_dict(cls, d, name="custom"):
        """Build and validate a set from a JSON-like dict.

        A value may be a number or ``{"value": number, "unit": ..., "source": ...}``.

        Raises
        ------
        ValueError
            Unknown or missing keys, or a bad value; the message names the field.

        Examples
        --------
        >>> p = Params.from_dict({"gravity": 9.8,
        ...     "spool": {"mass": 0.0094, "inertia": 9.06e-6, "rolling_radius": 0.0146},
        ...     "motor": {"torque_constant": 0.0332, "resistance": 25,
        ...               "system_inertia": 3.7994e-7, "gear_ratio": 187.68}})
        >>> p.spool.mass
        0.0094
        """
        if not isinstance(d, dict):
            raise ValueError(f"parameter set = {_shown(d)} is a JSON {_kind(d)}; allowed: a JSON "
                             "object with keys gravity, spool, motor")
        allowed = {"gravity", "spool", "motor", "description", "datasheet", "geometry", "name"}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise ValueError(f"unknown key {unknown[0]!r} in parameter set; allowed keys: {sorted(allowed)}")
        for req in ("gravity", "spool", "motor"):
            if req not in d:
                raise ValueError(f"missing key {req!r} in parameter set")
        for key in ("name", "description"):
            _text(key, d.get(key, ""))
        spool = _block(d["spool"], "spool", ("mass", "inertia", "rolling_radius"), ())
        motor = _block(d["motor"], "motor", ("torque_constant", "resistance", "system_inertia"),
                       ("gear_ratio",))
        extra = {}
        for blk in ("datasheet", "geometry"):
            if blk in d:
                extra[blk] = _extra_block(d[blk], blk)
        return cls(gravity=_value(d["gravity"], "gravity"), spool=Spool(**spool), motor=Motor(**motor),
                   name=str(d.get("name", name)), extra=extra)

    def to_dict(self):
        """Plain SI values in the CLI's params-file layout (no sources)."""
        return {"gravity": self.gravity, "spool": asdict(self.spool), "motor": asdict(self.motor)}

    def replace(self, **changes):
        """Return a copy with some fields changed, e.g. ``p.replace(spool=...)``."""
        return replace(self, **changes)


def _kind(v):
    """The JSON name of a value's type (for messages)."""
    if v is None:
        return "null"
    for t, name in ((bool, "boolean"), (dict, "object"), (list, "array"), (str, "string"),
                    ((int, float), "number")):
        if isinstance(v, t):
            return name
    return type(v).__name__


def _text(name, v):
    if not isinstance(v, str):
        raise ValueError(f"{name} = {_shown(v)} is a JSON {_kind(v)}; allowed: a string")
    return v


#: Keys of an ``{"value": ..., "unit": ..., "source": ...}`` entry; all but ``value`` are text.
_ENTRY_KEYS = ("value", "unit", "source", "note")


def _value(v, name="value"):
    if isinstance(v, dict):
        if "value" not in v:
            raise ValueError(f"{name}: an object entry needs a 'value' key; allowed keys: "
                             f"{list(_ENTRY_KEYS)}")
        unknown = sorted(set(v) - set(_ENTRY_KEYS))
        if unknown:
            raise ValueError(f"unknown key {name}.{unknown[0]!r}; allowed keys: {list(_ENTRY_KEYS)}")
        for k in _ENTRY_KEYS[1:]:
            if k in v:
                _text(f"{name}.{k}", v[k])
        return v["value"]
    return v


def _extra_block(d, prefix):
    """A ``datasheet`` or ``geometry`` block: an object of finite numbers >= 0, and a ``note``."""
    if not isinstance(d, dict):
        raise ValueError(f"{prefix} = {_shown(d)} is a JSON {_kind(d)}; allowed: an object of "
                         "numbers (each a number or {\"value\": number, ...})")
    out = {}
    for k, v in d.items():
        if k == "note":
            _text(f"{prefix}.note", v)
            continue
        v = _value(v, f"{prefix}.{k}")
        f = validate_field(f"{prefix}.{k}", v, low_inclusive=True)
        out[k] = v if isinstance(v, int) else f  # counts (web_count) stay integers
    return out


def _block(d, prefix, required, optional):
    if not isinstance(d, dict):
        raise ValueError(f"{prefix} = {_shown(d)} is a JSON {_kind(d)}; allowed: an object with "
                         f"keys {list(required + optional)}")
    unknown = sorted(set(d) - set(required) - set(optional))
    if unknown:
        raise ValueError(f"unknown key {prefix}.{unknown[0]!r}; allowed keys: {list(required + optional)}")
    missing = [k for k in required if k not in d]
    if missing:
        raise ValueError(f"missing key {prefix}.{missing[0]}")
    return {k: _value(v, f"{prefix}.{k}") for k, v in d.items()}


def available():
    """Names of the shipped parameter sets.

    >>> "published" in available()
    True
    """
    return sorted(p.name[:-5] for p in PARAMS_DIR.iterdir() if p.name.endswith(".json"))


def load(name_or_path=None):
    """Load and validate a parameter set.

    Parameters
    ----------
    name_or_path : str or Path or dict, optional
        A shipped set's name (``"published"``), a path to a JSON file, or a dict. None
        (the default) and ``"published"`` mean the course's plant: the report's set, or,
        while a student's variant is active (:mod:`bblab.model.variants`), that variant's.

    Returns
    -------
    Params

    Raises
    ------
    ValueError
        For an unknown set, a path that cannot be read (missing, a directory, not UTF-8),
        invalid JSON, unknown keys, a section or value of the wrong type, or a bad value;
        the message names the file or the field.

    Examples
    --------
    >>> p = load("published")
    >>> p.spool.mass, p.motor.resistance
    (0.0094, 25.0)
    """
    if isinstance(name_or_path, Params):
        return name_or_path
    if name_or_path is None or (isinstance(name_or_path, str) and name_or_path == "published"):
        from .active import active_params  # the hook: a student's own plant, when active

        student = active_params()
        if student is not None:
            return student
        name_or_path = "published"
    if isinstance(name_or_path, dict):
        return Params.from_dict(name_or_path)
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = PARAMS_DIR / f"{name_or_path}.json"
        if not path.exists():
            raise ValueError(f"unknown parameter set {str(name_or_path)!r}; available: {available()}")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"parameter file {str(path)!r} does not exist") from None
    except OSError as e:  # a directory, no permission, ...
        raise ValueError(
            f"parameter file {str(path)!r} cannot be read: {e.strerror or e}; allowed: a JSON "
            f"file, or a set name in {available()}"
        ) from None
    except UnicodeDecodeError as e:
        raise ValueError(f"parameter file {str(path)!r} is not UTF-8 text: {e.reason} at byte "
                         f"{e.start}; allowed: a JSON file") from None
    try:
        data = json.loads(text)
    except ValueError as e:  # JSONDecodeError, or an integer too long for int() (4300 digits)
        raise ValueError(f"parameter file {str(path)!r} is not valid JSON: {e}") from None
    return Params.from_dict(data, name=path.stem)


# --- App. 3: geometry to mass and inertia -----------------------------------------------------

def disk_mass_inertia(d_out, d_in, thickness, density):
    """Mass and axial inertia of an annular disk (a spool web or hub).

    Volume = π/4 (d_out² − d_in²)·t, J = m (d_out² + d_in²)/8.  (App. 3 prints
    ½πρt(d_out² − d_in²)/2⁴, which drops the fourth powers; this is the standard form.)

    Parameters
    ----------
    d_out, d_in : float
        Outer and inner diameter (m), d_out > d_in >= 0.
    thickness : float
        Axial length (m).
    density : float
        kg/m^3.

    Returns
    -------
    (float, float)
        Mass (kg) and inertia about the axis (kg m^2).

    Examples
    --------
    >>> m, J = disk_mass_inertia(0.1, 0.0, 0.01, 1000.0)
    >>> round(m, 6), round(J, 9)
    (0.07854, 9.8175e-05)
    """
    d_out = validate_field("d_out", d_out, unit="m")
    d_in = validate_field("d_in", d_in, low=0.0, low_inclusive=True, high=d_out, unit="m")
    t = validate_field("thickness", thickness, unit="m")
    rho = validate_field("density", density, unit="kg/m^3")
    m = rho * math.pi / 4.0 * (d_out**2 - d_in**2) * t
    return m, m * (d_out**2 + d_in**2) / 8.0


def spool_mass_inertia(geometry):
    """Spool mass and inertia about the contact point, as App. 3 computes them.

    J_spool = n·J_web + J_hub + m·R_rot², with R_rot = hub radius (the rolling radius).

    Parameters
    ----------
    geometry : dict
        Keys ``pvc_density`` (kg/m^3), ``web_outer_diameter``, ``web_inner_diameter``,
        ``web_thickness``, ``hub_outer_diameter``, ``hub_inner_diameter``, ``hub_length`` (m),
        ``web_count``.

    Returns
    -------
    dict
        ``mass`` (kg), ``centre_inertia`` and ``inertia`` (contact point) (kg m^2),
        ``rolling_radius`` (m).

    Examples
    --------
    >>> g = load("published").extra["geometry"]
    >>> s = spool_mass_inertia(g)
    >>> round(s["mass"] * 1e3, 2), round(s["inertia"] * 1e6, 2)
    (9.4, 9.06)
    """
    rho = geometry["pvc_density"]
    mw, jw = disk_mass_inertia(geometry["web_outer_diameter"], geometry["web_inner_diameter"],
                               geometry["web_thickness"], rho)
    mh, jh = disk_mass_inertia(geometry["hub_outer_diameter"], geometry["hub_inner_diameter"],
                               geometry["hub_length"], rho)
    n = int(geometry.get("web_count", 2))
    m = n * mw + mh
    jc = n * jw + jh
    r_rot = geometry["hub_outer_diameter"] / 2.0
    return {"mass": m, "centre_inertia": jc, "inertia": jc + m * r_rot**2, "rolling_radius": r_rot}


def cuboid_inertia(mass, length, width):
    """Inertia of a solid cuboid about its centre, J = m (l² + w²)/12 (kg m^2).

    >>> round(cuboid_inertia(1.2, 1.0, 0.0), 3)
    0.1
    """
    m = validate_field("mass", mass, unit="kg")
    length = validate_field("length", length, unit="m")
    width = validate_field("width", width, low=0.0, low_inclusive=True, unit="m")
    return m * (length**2 + width**2) / 12.0


def beam_inertia(geometry):
    """Beam inertia as three solid cuboids, J_beam = 2·J_side + J_bottom (kg m^2) (App. 3).

    Examples
    --------
    >>> round(beam_inertia(load("published").extra["geometry"]), 6)
    0.009148
    """
    rho, L, t = geometry["beam_density"], geometry["beam_length"], geometry["beam_wall_thickness"]
    h, w = geometry["beam_side_height"], geometry["beam_bottom_width"]
    j_side = cuboid_inertia(rho * L * h * t, L, h)
    j_bottom = cuboid_inertia(rho * L * w * t, L, w)
    return 2.0 * j_side + j_bottom


def tilt_sensor_inertia(geometry):
    """Tilt-sensor inertia about the shaft, J = m (l² + w²)/12 + m d² (kg m^2).

    App. 3 prints ½ m (l² + w²) + m d²; a cuboid about its centre has 1/12.

    Examples
    --------
    >>> round(tilt_sensor_inertia(load("published").extra["geometry"]) * 1e6, 3)
    4.565
    """
    m = geometry["tilt_sensor_mass"]
    d = geometry["tilt_sensor_offset"]
    return cuboid_inertia(m, geometry["tilt_sensor_length"], geometry["tilt_sensor_width"]) + m * d**2


def system_inertia(j_beam, j_tilt_sensor, gear_ratio, j_gearbox, j_motor):
    """J_sys = (J_beam + J_ts)/N² + J_g + J_m, reflected to the motor shaft (kg m^2).

    Examples
    --------
    >>> g = load("published").extra["geometry"]
    >>> J = system_inertia(beam_inertia(g), tilt_sensor_inertia(g), 187.68,
    ...                    g["gearbox_inertia"], g["motor_inertia"])
    >>> round(J * 1e7, 3)
    3.798
    """
    n = validate_field("gear_ratio", gear_ratio, low=1.0, low_inclusive=True)
    return (j_beam + j_tilt_sensor) / n**2 + j_gearbox + j_motor


# --- App. 4: datasheet units ----------------------------------------------------------------------

def oz_in_to_N_m(value):
    """Convert ounce-force·inch to N·m with ``scipy.constants``.

    >>> round(oz_in_to_N_m(4.7), 6)
    0.033189
    """
    from scipy import constants  # here, not at the top: importing params stays numpy-only

    return value * constants.ounce * constants.g * constants.inch


def V_per_krpm_to_V_s_per_rad(value):
    """Convert a back-EMF constant in V/krpm to V·s/rad.

    >>> round(V_per_krpm_to_V_s_per_rad(3.48), 6)
    0.033232
    """
    from scipy import constants

    return value / (1000.0 * 2.0 * math.pi / constants.minute)


@dataclass(frozen=True)
class NoLoadCheck:
    """The datasheet's no-load consistency check (motor side).

    Attributes
    ----------
    motor_speed_rpm : float
        Output no-load speed × N.
    back_emf_V : float
        K_e × motor speed.
    supply_minus_IR_V : float
        V − I_0·R, what the back-EMF should equal.
    ratio : float
        back_emf / (V − I_0 R).
    kt_ke_ratio : float
        K_t / K_e in SI; 1 for an ideal motor.
    """

    motor_speed_rpm: float
    back_emf_V: float
    supply_minus_IR_V: float
    ratio: float
    kt_ke_ratio: float


def no_load_check(datasheet, resistance, gear_ratio):
    """Check that K_e, the no-load speed and current agree, with K_t on the MOTOR side.

    Parameters
    ----------
    datasheet : dict
        The ``datasheet`` block of a parameter set.
    resistance : float
        Winding resistance (ohm).
    gear_ratio : float
        N.

    Returns
    -------
    NoLoadCheck

    Examples
    --------
    >>> p = load("published")
    >>> c = no_load_check(p.extra["datasheet"], p.motor.resistance, p.motor.gear_ratio)
    >>> round(c.motor_speed_rpm), round(c.back_emf_V, 2), round(c.supply_minus_IR_V, 2)
    (2688, 9.35, 9.25)
    """
    speed = datasheet["no_load_speed_rpm"] * gear_ratio
    emf = datasheet["voltage_constant_V_per_krpm"] * speed / 1000.0
    v_ir = datasheet["rated_voltage_V"] - datasheet["no_load_current_A"] * resistance
    kt = oz_in_to_N_m(datasheet["torque_constant_oz_in_per_A"])
    ke = V_per_krpm_to_V_s_per_rad(datasheet["voltage_constant_V_per_krpm"])
    return NoLoadCheck(speed, emf, v_ir, emf / v_ir, kt / ke)
