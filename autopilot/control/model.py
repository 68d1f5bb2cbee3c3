"""Attitude model of the tilt tri-rotor (paper §2), as pure functions over floats.

Vectors are 3-tuples and matrices are tuples of rows: at 500 Hz a 3x3 product in
plain Python is several times cheaper than the numpy call overhead, and the law in
`ftc.py` is evaluated with exactly these functions.
"""
from __future__ import annotations

import math

GRAVITY_M_S2 = 9.80665  # standard gravity: the one value the plant, the estimators and the position loop use
Vec3 = tuple[float, float, float]


def float3(v) -> Vec3:
    """Three numbers as a tuple of Python floats, what the compiled kernels take (an int, a list or a numpy
    float would make Numba compile another version of the kernel, mid-flight)."""
    a, b, c = v
    return float(a), float(b), float(c)
Mat3 = tuple[Vec3, Vec3, Vec3]


def gyro_coupling(omega: Vec3, inertia: Vec3) -> Vec3:
    """G(ω) of eq (8): the gyroscopic term -J⁻¹ ω×(Jω) for a diagonal J."""
    jx, jy, jz = inertia
    wx, wy, wz = omega
    return ((jy - jz) * wy * wz / jx, (jz - jx) * wx * wz / jy, (jx - jy) * wx * wy / jz)


def euler_rate_matrix(eta: Vec3) -> Mat3:
    """R(η) of eq (3): η̇ = R(η) ω for ZYX Euler angles."""
    sp, cp = math.sin(eta[0]), math.cos(eta[0])
    ct = math.cos(eta[1])
    tt = math.sin(eta[1]) / ct
    return ((1.0, sp * tt, cp * tt), (0.0, cp, -sp), (0.0, sp / ct, cp / ct))


def euler_rate_matrix_dot(eta: Vec3, eta_dot: Vec3) -> Mat3:
    """Ṙ(η, η̇): the time derivative of R(η), written out analytically."""
    sp, cp = math.sin(eta[0]), math.cos(eta[0])
    st, ct = math.sin(eta[1]), math.cos(eta[1])
    dp, dt = eta_dot[0], eta_dot[1]
    tt = st / ct
    sec2 = 1.0 / (ct * ct)
    sec_tan = st / (ct * ct)
    return (
        (0.0, cp * dp * tt + sp * sec2 * dt, -sp * dp * tt + cp * sec2 * dt),
        (0.0, -sp * dp, -cp * dp),
        (0.0, cp * dp / ct + sp * sec_tan * dt, -sp * dp / ct + cp * sec_tan * dt),
    )


def euler_rate_matrix_inv(eta: Vec3) -> Mat3:
    """R(η)⁻¹: body rates from Euler-angle rates."""
    sp, cp = math.sin(eta[0]), math.cos(eta[0])
    st, ct = math.sin(eta[1]), math.cos(eta[1])
    return ((1.0, 0.0, -st), (0.0, cp, sp * ct), (0.0, -sp, cp * ct))


def matvec(m: Mat3, v: Vec3) -> Vec3:
    return (
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    )


def matTvec(m: Mat3, v: Vec3) -> Vec3:
    """mᵀ v."""
    return (
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    )


def torque_map_simplified(alpha_rad: float, l1: float, l2: float, l3: float, k: float) -> Mat3:
    """A(α) of eq (11): τ = A(α) f once the -k f3 sinα pitch term is dropped."""
    ca, sa = math.cos(alpha_rad), math.sin(alpha_rad)
    return torque_map_lambda(l3 * ca, k * ca - l3 * sa, l1, l2, k)


def torque_map_lambda(lambda1: float, lambda2: float, l1: float, l2: float, k: float) -> Mat3:
    """A(λ1, λ2) of eq (14) and Â of eq (23)."""
    return ((l1, -l1, 0.0), (-l2, -l2, lambda1), (-k, -k, lambda2))


def fault_lambdas(alpha_rad: float, l3: float, k: float) -> tuple[float, float]:
    """λ1 = l3 cosα, λ2 = k cosα − l3 sinα (below eq 13)."""
    return l3 * math.cos(alpha_rad), k * math.cos(alpha_rad) - l3 * math.sin(alpha_rad)


def torque_full(forces_n: Vec3, alpha_rad: float, l1: float, l2: float, l3: float, k: float) -> Vec3:
    """The full torque map of eq (9), including the -k f3 sinα pitch term."""
    f1, f2, f3 = forces_n
    ca, sa = math.cos(alpha_rad), math.sin(alpha_rad)
    return (
        l1 * (f1 - f2),
        l3 * f3 * ca - l2 * (f1 + f2) - k * f3 * sa,
        k * f3 * ca - k * (f1 + f2) - l3 * f3 * sa,
    )


def total_thrust(forces_n: Vec3, alpha_rad: float) -> float:
    """F = f1 + f2 + f3 cosα (below eq 49)."""
    return forces_n[0] + forces_n[1] + forces_n[2] * math.cos(alpha_rad)


def solve3(m: Mat3, b: Vec3) -> Vec3:
    """m⁻¹ b by Cramer's rule; the caller guarantees det m is away from 0."""
    (a, b_, c), (d, e, f), (g, h, i) = m
    co0 = e * i - f * h
    co1 = f * g - d * i
    co2 = d * h - e * g
    det = a * co0 + b_ * co1 + c * co2
    x, y, z = b
    inv = 1.0 / det
    return (
        (co0 * x + (c * h - b_ * i) * y + (b_ * f - c * e) * z) * inv,
        (co1 * x + (a * i - c * g) * y + (c * d - a * f) * z) * inv,
        (co2 * x + (b_ * g - a * h) * y + (a * e - b_ * d) * z) * inv,
    )


def hover_trim_tilt_rad(l2: float, l3: float, k: float) -> float:
    """α* with det A(α*) = 0: tan α* = (k/l3)(1 − l3/l2) (DESIGN §4 item 2)."""
    return math.atan((k / l3) * (1.0 - l3 / l2))


def wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def quat_to_rotation(q):
    """Rotation matrix body->NED of the unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_to_euler(q):
    """ZYX Euler angles (φ, θ, ψ) of a unit quaternion."""
    w, x, y, z = q
    phi = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return phi, theta, psi


def euler_to_quat(eta):
    cr, sr = math.cos(eta[0] / 2), math.sin(eta[0] / 2)
    cp, sp = math.cos(eta[1] / 2), math.sin(eta[1] / 2)
    cy, sy = math.cos(eta[2] / 2), math.sin(eta[2] / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
