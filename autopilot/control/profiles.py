"""Airframe profiles and gains: TOML data -> typed config.

Vector gains are mutable lists on purpose: the parameter registry writes into them
in place, so a PARAM_SET reaches the law on its next step with no copy in between.
"""
from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path

from .model import GRAVITY_M_S2, hover_trim_tilt_rad


class ProfileError(ValueError):
    """A profile file that is missing a key, has a wrong type or an inconsistent value."""


@dataclass(frozen=True)
class Rotor:
    """One rotor of the `[[rotors]]` table, body FRD; the free plant's wrench is built from these."""

    position_m: tuple[float, float, float]
    thrust_axis: tuple[float, float, float]  # unit, direction of the thrust force at zero tilt
    spin: int  # +1: turns right-handed about its thrust axis (counter-clockwise seen from above), −1: clockwise
    torque_coeff_m: float  # reaction torque per newton of thrust, N·m/N
    disk_area_m2: float  # rotor disk, for the momentum-theory power of the battery model
    tilt_axis: tuple[float, float, float] | None = None  # unit, ⟂ thrust_axis; the servo turns the rotor by +α about it


@dataclass
class Aero:
    """Body drag on the air-relative velocity, per body axis (x, y, z): F = −(c1 v + c2 |v| v)."""

    linear_drag_n_s_m: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.1])
    quadratic_drag_n_s2_m2: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    air_density_kg_m3: float = 1.225  # ISA sea level; also the rotors' momentum theory


@dataclass
class Battery:
    """A LiPo pack: open-circuit voltage vs state of charge per cell, sagging by R·I under load."""

    capacity_mah: float
    cells: int
    internal_resistance_ohm: float  # whole pack
    avionics_current_a: float  # flight controller, receiver, servo at rest
    efficiency: float  # electrical → ideal (momentum-theory) rotor power: motor × ESC × figure of merit


@dataclass
class Airframe:
    name: str
    inertia_kg_m2: list[float]
    l1_m: float
    l2_m: float
    l3_m: float
    k_m: float
    mass_kg: float
    f_max_n: float
    tilt_max_deg: float
    tilt_rate_deg_s: float
    motor_tau_s: float
    yaw_drag_n_m_s: float
    bearing_friction_n_m_s: list[float]
    # Free-flight physics, each from its own section (absent: no rotor table, default drag, no battery).
    rotors: tuple[Rotor, ...] = field(default=(), metadata={"section": "rotors"})
    aero: Aero = field(default_factory=lambda: Aero(), metadata={"section": "aero"})
    battery: Battery | None = field(default=None, metadata={"section": "battery"})

    @property
    def hover_thrust_n(self) -> float:
        """m g: the collective thrust that holds the vehicle's weight."""
        return self.mass_kg * GRAVITY_M_S2

    @property
    def trim_tilt_rad(self) -> float:
        return hover_trim_tilt_rad(self.l2_m, self.l3_m, self.k_m)


@dataclass
class FtcGains:
    c1: list[float]
    c2: list[float]
    beta: list[float]
    p: int
    q: int
    sigma1: float
    sigma2: float
    b0: float
    b1: float
    b2: float
    eps: float
    fstar_max: float
    boundary_layer: float
    tilt_lo_deg: float
    tilt_hi_deg: float


@dataclass
class SmcGains:
    lam: list[float]
    k1: list[float]
    k2: list[float]


@dataclass
class RelaxedGains:
    """ftc_relaxed's own knobs (`[relaxed]`, optional): where its yaw weight falls from 1 to 0, and the lead."""

    spin_lo_rad_s: float = 1.0  # |ψ̇ − ψ̇_d| (low-passed) below this: yaw fully controlled …
    spin_hi_rad_s: float = 3.0  # … above this: yaw given up (the commander's COM_SPIN_RATE)
    lead_scale: float = 1.0  # lead of the motor lag, × the airframe's motor_tau_s (0: no lead)


@dataclass
class AllocationWeights:
    weights: list[float]


@dataclass
class Defaults:
    """What flies this airframe when the user names nothing (`tri-autopilot --airframe tri1`)."""

    controller: str = "ftc_relaxed"
    estimator: str = "mahony"


@dataclass
class Profile:
    airframe: Airframe
    ftc: FtcGains
    smc: SmcGains
    allocation: AllocationWeights = field(default_factory=lambda: AllocationWeights([1000.0, 1000.0, 1.0, 10.0]))
    defaults: Defaults = field(default_factory=Defaults)
    relaxed: RelaxedGains = field(default_factory=RelaxedGains)


_SECTIONS = {"airframe": Airframe, "ftc": FtcGains, "smc": SmcGains, "allocation": AllocationWeights,
             "defaults": Defaults, "relaxed": RelaxedGains}
_OPTIONAL = ("allocation", "defaults", "relaxed")


def _build(cls, table: dict, where: str):
    kwargs = {}
    for f in fields(cls):
        if "section" in f.metadata:  # filled from its own section by profile_from_dict
            continue
        if f.name not in table:
            raise ProfileError(f"{where}: missing key '{f.name}'")
        value = table[f.name]
        if f.type.startswith("list"):
            length = 4 if f.name == "weights" else 3
            if not (isinstance(value, list) and len(value) == length):
                raise ProfileError(f"{where}.{f.name}: expected a list of {length} numbers, got {value!r}")
            value = [float(v) for v in value]
            if not all(math.isfinite(v) for v in value):
                raise ProfileError(f"{where}.{f.name}: values must be finite")
        elif f.type == "int":
            if not isinstance(value, int):
                raise ProfileError(f"{where}.{f.name}: expected an integer, got {value!r}")
        elif f.type == "float":
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ProfileError(f"{where}.{f.name}: expected a finite number, got {value!r}")
            value = float(value)
        elif f.type == "str" and not isinstance(value, str):
            raise ProfileError(f"{where}.{f.name}: expected a string, got {value!r}")
        kwargs[f.name] = value
    unknown = set(table) - {f.name for f in fields(cls) if "section" not in f.metadata}
    if unknown:
        raise ProfileError(f"{where}: unknown keys {sorted(unknown)}")
    return cls(**kwargs)


_ROTOR_KEYS = ("position_m", "thrust_axis", "spin", "torque_coeff_m", "disk_area_m2", "tilt_axis")


def _vec3(value, where: str, unit: bool = False) -> tuple[float, float, float]:
    ok = isinstance(value, list) and len(value) == 3 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok:
        raise ProfileError(f"{where}: expected a list of 3 finite numbers, got {value!r}")
    if unit and abs(math.sqrt(sum(v * v for v in value)) - 1.0) > 1e-9:
        raise ProfileError(f"{where}: expected a unit vector, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


def _rotors(entries, source: str) -> tuple[Rotor, ...]:
    """The `[[rotors]]` array: none, or one entry per motor (f1, f2, f3 in order)."""
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise ProfileError(f"{source} [[rotors]]: expected an array of tables")
    if entries and len(entries) != 3:
        raise ProfileError(f"{source} [[rotors]]: expected 3 rotors (f1, f2, f3), got {len(entries)}")
    rotors = []
    for i, e in enumerate(entries):
        where = f"{source} [[rotors]] #{i + 1}"
        unknown = sorted(set(e) - set(_ROTOR_KEYS))
        if unknown:
            raise ProfileError(f"{where}: unknown keys {unknown}")
        for key in _ROTOR_KEYS[:-1]:
            if key not in e:
                raise ProfileError(f"{where}: missing key '{key}'")
        if e["spin"] not in (1, -1) or isinstance(e["spin"], bool):
            raise ProfileError(f"{where}.spin: expected +1 or -1, got {e['spin']!r}")
        for key in ("torque_coeff_m", "disk_area_m2"):
            v = e[key]
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise ProfileError(f"{where}.{key}: expected a finite number ≥ 0, got {v!r}")
        axis = _vec3(e["thrust_axis"], f"{where}.thrust_axis", unit=True)
        tilt = _vec3(e["tilt_axis"], f"{where}.tilt_axis", unit=True) if "tilt_axis" in e else None
        if tilt is not None and abs(sum(a * b for a, b in zip(axis, tilt))) > 1e-9:
            raise ProfileError(f"{where}.tilt_axis: must be perpendicular to thrust_axis")
        rotors.append(Rotor(_vec3(e["position_m"], f"{where}.position_m"), axis, int(e["spin"]),
                            float(e["torque_coeff_m"]), float(e["disk_area_m2"]), tilt))
    return tuple(rotors)


def profile_from_dict(data: dict, source: str = "<dict>") -> Profile:
    parts = {}
    for section, cls in _SECTIONS.items():
        if section not in data:
            if section in _OPTIONAL:
                continue
            raise ProfileError(f"{source}: missing section [{section}]")
        parts[section] = _build(cls, data[section], f"{source} [{section}]")
    af = parts["airframe"]
    af.rotors = _rotors(data.get("rotors", []), source)
    if "aero" in data:
        af.aero = _build(Aero, data["aero"], f"{source} [aero]")
    if "battery" in data:
        af.battery = _build(Battery, data["battery"], f"{source} [battery]")
    profile = Profile(**parts)
    validate_profile(profile, source)
    _check_defaults(profile.defaults, source)
    return profile


def _check_defaults(d: Defaults, source: str) -> None:
    from ..estimator import ESTIMATORS  # imported here: the package imports this module
    from . import CONTROLLERS

    if d.controller not in CONTROLLERS:
        raise ProfileError(f"{source} [defaults].controller: '{d.controller}' is not one of {', '.join(CONTROLLERS)}")
    if d.estimator not in ESTIMATORS:
        raise ProfileError(f"{source} [defaults].estimator: '{d.estimator}' is not one of {', '.join(ESTIMATORS)}")


def validate_profile(profile: Profile, source: str = "profile") -> None:
    af, g = profile.airframe, profile.ftc
    if min(af.inertia_kg_m2) <= 0 or min(af.l1_m, af.l2_m, af.l3_m, af.f_max_n, af.mass_kg) <= 0:
        raise ProfileError(f"{source}: inertia, arms, mass and f_max must be positive")
    if min(af.aero.linear_drag_n_s_m + af.aero.quadratic_drag_n_s2_m2) < 0 or af.aero.air_density_kg_m3 <= 0:
        raise ProfileError(f"{source} [aero]: drag coefficients must be ≥ 0 and air_density_kg_m3 positive")
    b = af.battery
    if b is not None and (min(b.capacity_mah, b.cells, b.efficiency) <= 0 or b.efficiency > 1
                          or min(b.internal_resistance_ohm, b.avionics_current_a) < 0):
        raise ProfileError(f"{source} [battery]: capacity_mah, cells positive, efficiency in (0, 1], "
                           "internal_resistance_ohm and avionics_current_a ≥ 0")
    if g.p % 2 == 0 or g.q % 2 == 0 or not (1 < g.p / g.q < 2):
        raise ProfileError(f"{source}: p, q must be odd with 1 < p/q < 2 (eq 20), got p={g.p} q={g.q}")
    if min(g.c1 + g.c2 + g.beta) <= 0:
        raise ProfileError(f"{source}: c1, c2 and beta must be positive")
    if not g.tilt_lo_deg < g.tilt_hi_deg:
        raise ProfileError(f"{source}: tilt_lo_deg must be below tilt_hi_deg")
    rx = profile.relaxed
    if not (0.0 <= rx.spin_lo_rad_s < rx.spin_hi_rad_s) or rx.lead_scale < 0.0:
        raise ProfileError(f"{source} [relaxed]: need 0 ≤ spin_lo_rad_s < spin_hi_rad_s and lead_scale ≥ 0")


def load_profile(name_or_path: str) -> Profile:
    """`paper`, `tri1` (shipped with the package) or a path to a TOML file."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ProfileError(f"airframe file not found: {path}")
        text, source = path.read_text(), str(path)
    else:
        ref = resources.files("autopilot.airframes").joinpath(f"{name_or_path}.toml")
        if not ref.is_file():
            raise ProfileError(f"unknown airframe '{name_or_path}' (shipped: paper, tri1; or give a .toml path)")
        text, source = ref.read_text(), f"{name_or_path}.toml"
    data = _PARSED.get(text)
    if data is None:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ProfileError(f"{source}: {exc}") from exc
        _PARSED[text] = data
    return profile_from_dict(copy.deepcopy(data), source)  # a profile of its own: parameters write into it


_PARSED: dict[str, dict] = {}  # a profile file's text -> its TOML, parsed once per process (campaigns load many)
