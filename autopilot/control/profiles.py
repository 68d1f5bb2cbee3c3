"""Airframe profiles and gains: TOML data -> typed config.

Vector gains are mutable lists on purpose: the parameter registry writes into them
in place, so a PARAM_SET reaches the law on its next step with no copy in between.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path

from .model import hover_trim_tilt_rad


class ProfileError(ValueError):
    """A profile file that is missing a key, has a wrong type or an inconsistent value."""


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
class AllocationWeights:
    weights: list[float]


@dataclass
class Profile:
    airframe: Airframe
    ftc: FtcGains
    smc: SmcGains
    allocation: AllocationWeights = field(default_factory=lambda: AllocationWeights([1000.0, 1000.0, 1.0, 10.0]))


_SECTIONS = {"airframe": Airframe, "ftc": FtcGains, "smc": SmcGains, "allocation": AllocationWeights}


def _build(cls, table: dict, where: str):
    kwargs = {}
    for f in fields(cls):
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
        kwargs[f.name] = value
    unknown = set(table) - {f.name for f in fields(cls)}
    if unknown:
        raise ProfileError(f"{where}: unknown keys {sorted(unknown)}")
    return cls(**kwargs)


def profile_from_dict(data: dict, source: str = "<dict>") -> Profile:
    parts = {}
    for section, cls in _SECTIONS.items():
        if section not in data:
            if section == "allocation":
                continue
            raise ProfileError(f"{source}: missing section [{section}]")
        parts[section] = _build(cls, data[section], f"{source} [{section}]")
    profile = Profile(**parts)
    validate_profile(profile, source)
    return profile


def validate_profile(profile: Profile, source: str = "profile") -> None:
    af, g = profile.airframe, profile.ftc
    if min(af.inertia_kg_m2) <= 0 or min(af.l1_m, af.l2_m, af.l3_m, af.f_max_n, af.mass_kg) <= 0:
        raise ProfileError(f"{source}: inertia, arms, mass and f_max must be positive")
    if g.p % 2 == 0 or g.q % 2 == 0 or not (1 < g.p / g.q < 2):
        raise ProfileError(f"{source}: p, q must be odd with 1 < p/q < 2 (eq 20), got p={g.p} q={g.q}")
    if min(g.c1 + g.c2 + g.beta) <= 0:
        raise ProfileError(f"{source}: c1, c2 and beta must be positive")
    if not g.tilt_lo_deg < g.tilt_hi_deg:
        raise ProfileError(f"{source}: tilt_lo_deg must be below tilt_hi_deg")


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
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{source}: {exc}") from exc
    return profile_from_dict(data, source)
