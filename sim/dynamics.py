"""Plant derivatives: ideal (paper eq 15 + eq 2), stand (3-DOF gimbal) and free flight (6-DOF).

The math is compiled, in `sim.physics`; this module is its Python face: the vehicle's parameters
(`PlantParams`, packed into the float array the kernels read) and the derivative and wrench functions
of (state, inputs, parameters) that tests and tools call one at a time. The attitude plants use the Euler
state [φ θ ψ ωx ωy ωz]; the free plant uses [pn pe pd vn ve vd qw qx qy qz ωx ωy ωz] (NED, body FRD,
quaternion body->NED) so it has no gimbal lock. The ideal and stand plants take their torque from the
paper's maps (11) and (9), in the plant's own copy (the controller's model may differ from the vehicle);
the free plant's wrench comes from the airframe's rotor table (`rotors.py`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.control.model import GRAVITY_M_S2
from autopilot.control.profiles import Airframe

from . import physics
from .physics import PLANTS
from .rotors import RotorGeometry, rotor_geometry


@dataclass
class PlantParams:
    """The real vehicle, which may differ from the controller's profile (model mismatch).

    Assigning a field re-packs `packed()`, the array the compiled plant reads, on its next use."""

    inertia_kg_m2: tuple[float, float, float]
    l1_m: float
    l2_m: float
    l3_m: float
    k_m: float
    mass_kg: float
    yaw_drag_n_m_s: float
    friction_n_m_s: tuple[float, float, float]
    linear_drag_n_s_m: tuple[float, float, float] = (0.1, 0.1, 0.1)  # body x, y, z, on the airspeed
    quadratic_drag_n_s2_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotors: RotorGeometry = field(default_factory=lambda: rotor_geometry(()))
    f_max_n: float = math.inf  # the actuators: thrust limit, servo range and rate, motor lag
    tilt_max_rad: float = math.pi / 2
    motor_tau_s: float = 0.0
    tilt_rate_rad_s: float = math.inf
    air_density_kg_m3: float = 1.225  # the rotors' power (battery)

    @classmethod
    def from_airframe(cls, af: Airframe, inertia_scale=(1.0, 1.0, 1.0), mass_scale: float = 1.0) -> "PlantParams":
        """The airframe as built, with its inertia and mass off the profile's by these factors (mismatch)."""
        return cls(
            tuple(j * s for j, s in zip(af.inertia_kg_m2, inertia_scale)),
            af.l1_m, af.l2_m, af.l3_m, af.k_m, af.mass_kg * mass_scale, af.yaw_drag_n_m_s,
            tuple(af.bearing_friction_n_m_s), tuple(af.aero.linear_drag_n_s_m),
            tuple(af.aero.quadratic_drag_n_s2_m2), rotor_geometry(af.rotors),
            af.f_max_n, math.radians(af.tilt_max_deg), af.motor_tau_s, math.radians(af.tilt_rate_deg_s),
            af.aero.air_density_kg_m3,
        )

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)
        object.__setattr__(self, "_packed", None)

    def packed(self) -> np.ndarray:
        """The parameters at the indices `physics.P_*` (cached until a field is assigned)."""
        p = self._packed
        if p is None:
            p = np.empty(physics.P_SIZE)
            p[physics.P_JX:physics.P_JZ + 1] = self.inertia_kg_m2
            p[physics.P_L1], p[physics.P_L2] = self.l1_m, self.l2_m
            p[physics.P_L3], p[physics.P_K] = self.l3_m, self.k_m
            p[physics.P_MASS], p[physics.P_YAW_DRAG] = self.mass_kg, self.yaw_drag_n_m_s
            p[physics.P_FRICTION:physics.P_FRICTION + 3] = self.friction_n_m_s
            p[physics.P_DRAG_LIN:physics.P_DRAG_LIN + 3] = self.linear_drag_n_s_m
            p[physics.P_DRAG_QUAD:physics.P_DRAG_QUAD + 3] = self.quadratic_drag_n_s2_m2
            p[physics.P_F_MAX], p[physics.P_TILT_MAX] = self.f_max_n, self.tilt_max_rad
            p[physics.P_MOTOR_TAU], p[physics.P_TILT_RATE] = self.motor_tau_s, self.tilt_rate_rad_s
            p[physics.P_GRAVITY], p[physics.P_AIR_DENSITY] = GRAVITY_M_S2, self.air_density_kg_m3
            object.__setattr__(self, "_packed", p)
        return p


def plant_code(plant: str) -> int:
    return PLANTS.index(plant)


def pack_inputs(inputs, rho) -> np.ndarray:
    """(torque[, body force[, wind NED]]) and ρ as the array `physics.U_*` (absent parts zero)."""
    u = np.zeros(physics.U_SIZE)
    for at, part in zip((physics.U_TORQUE, physics.U_FORCE, physics.U_WIND), inputs):
        if part is not None:
            u[at:at + 3] = part
    u[physics.U_RHO:physics.U_RHO + 3] = rho
    return u


def plant_wrench(plant: str, forces_n, alpha_rad, params: PlantParams):
    """(body torque, body force or None) of the rotors, constant over one sub-step (zero-order hold):
    ideal eq (11) with signed forces, stand eq (9), free the rotor table (Σ r × F + reaction torques)."""
    u = np.zeros(physics.U_SIZE)
    f1, f2, f3 = forces_n
    physics.plant_wrench(plant_code(plant), params.packed(), params.rotors, f1, f2, f3, alpha_rad, u)
    torque = tuple(u[physics.U_TORQUE:physics.U_TORQUE + 3].tolist())
    return torque, tuple(u[physics.U_FORCE:physics.U_FORCE + 3].tolist()) if plant == "free" else None


def _derivative(plant: int, state, inputs, rho, params: PlantParams) -> list[float]:
    x = np.array(state, dtype=np.float64)
    out = np.empty_like(x)
    physics.derivative(plant, x, pack_inputs(inputs, rho), params.packed(), out)
    return out.tolist()


def ideal_derivative(state, wrench, rho, params: PlantParams):
    """Eq (15) + eq (2) with τ = A(α) f of eq (11): the paper's HILS model. `wrench` = (torque, _)."""
    return _derivative(physics.IDEAL, state, wrench, rho, params)


def stand_derivative(state, wrench, rho, params: PlantParams):
    """3-DOF stand, pivot at the centre of mass (gravity carried by it): full map (9), bearing friction."""
    return _derivative(physics.STAND, state, wrench, rho, params)


def free_derivative(state, inputs, rho, params: PlantParams):
    """6-DOF rigid body: gravity, rotor wrench, body drag on the airspeed (v − wind), yaw drag,
    ω̇ as on the stand, q̇ = ½ q⊗ω. `inputs` = (torque, body force, wind NED)."""
    return _derivative(physics.FREE, state, inputs, rho, params)


ideal_derivative.plant = physics.IDEAL
stand_derivative.plant = physics.STAND
free_derivative.plant = physics.FREE
DERIVATIVES = {"ideal": ideal_derivative, "stand": stand_derivative, "free": free_derivative}


def body_force_n(forces_n, alpha_rad):
    """Rotor force in body FRD in closed form (the check of the rotor table, not used by the plant):
    f1, f2 and f3 cosα up (−z), f3 sinα sideways.

    Sideways is −y: eq (9)'s τψ = −l3 f3 sinα comes from this force at x = +l3, where its τθ =
    l3 f3 cosα puts rotor 3 (tests/sim/test_rotors.py checks the rotor table against both)."""
    f1, f2, f3 = forces_n
    return (0.0, -f3 * math.sin(alpha_rad), -(f1 + f2 + f3 * math.cos(alpha_rad)))
