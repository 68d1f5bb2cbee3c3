"""Relaxed hover with the tail servo stuck: which stuck angles leave a hover, at what spin (DESIGN §11).

With the tilt stuck at α_f the three thrusts have fixed directions in the body; three demands — no roll
and no pitch torque, a total thrust that carries the weight — fix the three thrusts, and the yaw torque
that is left spins the body until the yaw drag meets it: r = τz / γ. This module solves that family on the
plant's own rotor table (`sim.rotors`, Σ rᵢ × Fᵢ plus the rotors' reaction torques, not the controller's
eq 9), for the level spin about body z: ω = (0, 0, r), so ω × Jω = 0 for a diagonal J, and the side
force of the tilted tail, turning with the body, only draws a small circle of radius F_side / (m r²).

A hover exists where every thrust is in [0, f_max]; it is flyable where |r| is also inside the gyro's
range (an estimator integrating a clipped gyro loses the attitude). Wind is taken as a steady horizontal
drag D the total thrust must also carry, tilted by atan(D / m g); the spinning body sees its x and y drag
alike, so their mean is used. Tilted solutions (ω not along body z, Mueller & D'Andrea) are not explored.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.control.model import GRAVITY_M_S2
from autopilot.control.profiles import Airframe

from .rotors import rotor_geometry, rotor_wrench

GYRO_RANGE_DEG_S = 2000.0  # a MEMS gyro's usual full scale (SIM_GYR_RANGE's default)


@dataclass(frozen=True)
class RelaxedHover:
    """The level relaxed hover at one stuck angle; `exists` False when a thrust leaves [0, f_max]."""

    stuck_deg: float
    exists: bool
    within_gyro_range: bool
    spin_rad_s: float  # body yaw rate where the residual yaw torque meets the yaw drag (NED z down: + is CW from above)
    forces_n: tuple[float, float, float]
    yaw_torque_n_m: float
    side_force_n: float  # the tilted tail's force across the body, turning with it
    circle_radius_m: float  # the circle it draws at the spin rate
    tilt_deg: float  # of the spin axis from the vertical (wind)

    @property
    def flyable(self) -> bool:
        return self.exists and self.within_gyro_range


def relaxed_hover(af: Airframe, stuck_deg: float, mass_scale: float = 1.0, yaw_drag_scale: float = 1.0,
                  wind_m_s: float = 0.0, gyro_range_deg_s: float = GYRO_RANGE_DEG_S) -> RelaxedHover:
    """Solve τx = τy = 0, −F_z = T (the thrust along body z carries weight and wind drag), r = τz / γ."""
    geometry = rotor_geometry(af.rotors)
    alpha = math.radians(stuck_deg)
    columns = [_wrench(geometry, unit, alpha) for unit in np.eye(3)]  # linear in the thrusts at fixed α
    a = np.array([[c[0] for c in columns], [c[1] for c in columns], [-c[5] for c in columns]])
    mass = af.mass_kg * mass_scale
    drag = _wind_drag_n(af, wind_m_s)
    thrust = math.hypot(mass * GRAVITY_M_S2, drag)
    forces = np.linalg.solve(a, np.array([0.0, 0.0, thrust]))
    wrench = _wrench(geometry, forces, alpha)
    gamma = af.yaw_drag_n_m_s * yaw_drag_scale
    spin = wrench[2] / gamma
    exists = bool(np.all(forces >= -1e-9) and np.all(forces <= af.f_max_n + 1e-9))
    side = math.hypot(wrench[3], wrench[4])
    return RelaxedHover(stuck_deg, exists, abs(spin) <= math.radians(gyro_range_deg_s), spin,
                        tuple(float(f) for f in forces), wrench[2], side,
                        side / (mass * spin * spin) if spin else math.inf, math.degrees(math.atan2(drag, mass * GRAVITY_M_S2)))


def envelope(af: Airframe, stuck_deg: list[float], **kwargs) -> list[RelaxedHover]:
    return [relaxed_hover(af, angle, **kwargs) for angle in stuck_deg]


def _wrench(geometry, forces, alpha_rad: float) -> tuple[float, ...]:
    torque, force = rotor_wrench(geometry, tuple(float(f) for f in forces), alpha_rad)
    return (*torque, *force)


def _wind_drag_n(af: Airframe, wind_m_s: float) -> float:
    lin = 0.5 * (af.aero.linear_drag_n_s_m[0] + af.aero.linear_drag_n_s_m[1])
    quad = 0.5 * (af.aero.quadratic_drag_n_s2_m2[0] + af.aero.quadratic_drag_n_s2_m2[1])
    return lin * wind_m_s + quad * wind_m_s * wind_m_s
