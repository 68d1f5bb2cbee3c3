"""Plant derivatives: ideal (paper eq 15 + eq 2), stand (3-DOF gimbal) and free flight (6-DOF).

Pure functions of (state, inputs, parameters) over lists of floats; `integrate.rk4`
advances them. The attitude plants use the Euler state [φ θ ψ ωx ωy ωz]; the free
plant uses [pn pe pd vn ve vd qw qx qy qz ωx ωy ωz] (NED, body FRD, quaternion
body->NED) so it has no gimbal lock. The ideal and stand plants take their torque from
the paper's maps (11) and (9); the free plant's wrench comes from the airframe's rotor
table (`rotors.py`), independently of the controller's model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.model import (
    GRAVITY_M_S2,
    matTvec,
    matvec,
    quat_to_rotation,
    torque_full,
    torque_map_simplified,
)
from autopilot.control.profiles import Airframe

from .rotors import RotorGeometry, rotor_geometry, rotor_wrench

PLANTS = ("ideal", "stand", "free")


@dataclass
class PlantParams:
    """The real vehicle, which may differ from the controller's profile (model mismatch)."""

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
    rotors: RotorGeometry = ()

    @classmethod
    def from_airframe(cls, af: Airframe, inertia_scale=(1.0, 1.0, 1.0)) -> "PlantParams":
        return cls(
            tuple(j * s for j, s in zip(af.inertia_kg_m2, inertia_scale)),
            af.l1_m, af.l2_m, af.l3_m, af.k_m, af.mass_kg, af.yaw_drag_n_m_s,
            tuple(af.bearing_friction_n_m_s), tuple(af.aero.linear_drag_n_s_m),
            tuple(af.aero.quadratic_drag_n_s2_m2), rotor_geometry(af.rotors),
        )


def plant_wrench(plant: str, forces_n, alpha_rad, params: PlantParams):
    """Body torque (and force) of the rotors, constant over one sub-step (zero-order hold)."""
    if plant == "ideal":  # eq (11): the paper's HILS model, signed forces allowed
        a = torque_map_simplified(alpha_rad, params.l1_m, params.l2_m, params.l3_m, params.k_m)
        return matvec(a, forces_n), None
    if plant == "free":  # the rotor table: Σ r × F + reaction torques
        return rotor_wrench(params.rotors, forces_n, alpha_rad)
    return torque_full(forces_n, alpha_rad, params.l1_m, params.l2_m, params.l3_m, params.k_m), None  # eq (9)


def _rate_dynamics(wx, wy, wz, torque, rho, params: PlantParams, friction):
    """ω̇ = J⁻¹(τ − ω×Jω − c ω) + ρ (eq 1/7 with optional viscous friction)."""
    jx, jy, jz = params.inertia_kg_m2
    return (
        ((jy - jz) * wy * wz + torque[0] - friction[0] * wx) / jx + rho[0],
        ((jz - jx) * wx * wz + torque[1] - friction[1] * wy) / jy + rho[1],
        ((jx - jy) * wx * wy + torque[2] - friction[2] * wz) / jz + rho[2],
    )


_NO_FRICTION = (0.0, 0.0, 0.0)


def _euler_derivative(state, torque, rho, params: PlantParams, friction):
    phi, theta, _, wx, wy, wz = state
    sp, cp = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    tt = math.sin(theta) / ct
    a = sp * wy + cp * wz
    return [wx + tt * a, cp * wy - sp * wz, a / ct, *_rate_dynamics(wx, wy, wz, torque, rho, params, friction)]


def ideal_derivative(state, wrench, rho, params: PlantParams):
    """Eq (15) + eq (2) with τ = A(α) f of eq (11): the paper's HILS model."""
    return _euler_derivative(state, wrench[0], rho, params, _NO_FRICTION)


def stand_derivative(state, wrench, rho, params: PlantParams):
    """3-DOF stand, pivot at the centre of mass (gravity carried by it): full map (9), bearing friction."""
    return _euler_derivative(state, wrench[0], rho, params, params.friction_n_m_s)


def body_force_n(forces_n, alpha_rad):
    """Rotor force in body FRD: f1, f2 and f3 cosα up (−z), f3 sinα sideways.

    Sideways is −y: eq (9)'s τψ = −l3 f3 sinα comes from this force at x = +l3, where its τθ =
    l3 f3 cosα puts rotor 3 (tests/sim/test_rotors.py checks the rotor table against both)."""
    f1, f2, f3 = forces_n
    return (0.0, -f3 * math.sin(alpha_rad), -(f1 + f2 + f3 * math.cos(alpha_rad)))


def free_derivative(state, inputs, rho, params: PlantParams):
    """6-DOF rigid body: gravity, rotor wrench, body drag on the airspeed (v − wind), yaw drag,
    ω̇ as on the stand, q̇ = ½ q⊗ω. `inputs` = (torque, body force, wind NED)."""
    vn, ve, vd = state[3:6]
    q = state[6:10]
    wx, wy, wz = state[10:13]
    torque, fb, wind = inputs
    rot = quat_to_rotation(q)
    air = matTvec(rot, (vn - wind[0], ve - wind[1], vd - wind[2]))  # body airspeed
    c1, c2 = params.linear_drag_n_s_m, params.quadratic_drag_n_s2_m2
    fn = matvec(rot, (fb[0] - (c1[0] + c2[0] * abs(air[0])) * air[0],
                      fb[1] - (c1[1] + c2[1] * abs(air[1])) * air[1],
                      fb[2] - (c1[2] + c2[2] * abs(air[2])) * air[2]))
    m = params.mass_kg
    w_dot = _rate_dynamics(wx, wy, wz, torque, rho, params, (0.0, 0.0, params.yaw_drag_n_m_s))
    qw, qx, qy, qz = q
    return [
        vn, ve, vd,
        fn[0] / m, fn[1] / m, fn[2] / m + GRAVITY_M_S2,
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        w_dot[0], w_dot[1], w_dot[2],
    ]


DERIVATIVES = {"ideal": ideal_derivative, "stand": stand_derivative, "free": free_derivative}
