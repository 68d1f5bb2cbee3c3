"""Attitude set-points (η_d, η̇_d, η̈_d, thrust) and the schedules scenarios use."""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..jit import njit
from .model import Vec3, float3


NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass(slots=True)
class AttitudeSetpoint:
    """Euler attitude and collective thrust; from the position loop also the thrust direction itself.

    `body_z_ned` (unit, NED; the thrust points along −body z) is what the position loop really asks for:
    its roll and pitch in `eta_rad` are computed at the vehicle's yaw of that moment, so a law that
    gives up yaw (ftc_relaxed) reads the direction instead. NaN: the direction of `eta_rad`."""

    eta_rad: Vec3 = (0.0, 0.0, 0.0)
    eta_dot_rad_s: Vec3 = (0.0, 0.0, 0.0)
    eta_ddot_rad_s2: Vec3 = (0.0, 0.0, 0.0)
    thrust_n: float = 0.0
    body_z_ned: Vec3 = NAN3
    body_z_rate_ned: Vec3 = (0.0, 0.0, 0.0)  # its feed-forward rate, 1/s

    def __post_init__(self):
        """Plain float tuples, as the controllers' kernels take them (an int or a numpy float would make Numba
        compile another version in the middle of a flight)."""
        self.eta_rad, self.eta_dot_rad_s, self.eta_ddot_rad_s2 = (float3(self.eta_rad), float3(self.eta_dot_rad_s),
                                                                  float3(self.eta_ddot_rad_s2))
        self.body_z_ned, self.body_z_rate_ned = float3(self.body_z_ned), float3(self.body_z_rate_ned)
        self.thrust_n = float(self.thrust_n)

    @classmethod
    def of_floats(cls, eta_rad, eta_dot_rad_s, eta_ddot_rad_s2, thrust_n, body_z_ned, body_z_rate_ned):
        """One from values that are Python floats already (a compiled kernel's result): no conversion."""
        sp = object.__new__(cls)
        sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2 = eta_rad, eta_dot_rad_s, eta_ddot_rad_s2
        sp.thrust_n, sp.body_z_ned, sp.body_z_rate_ned = thrust_n, body_z_ned, body_z_rate_ned
        return sp


def step_setpoint(t_s: float, t_step_s: float, amplitude_deg: Vec3, thrust_n: float = 0.0) -> AttitudeSetpoint:
    """A step of `amplitude_deg` at `t_step_s` (zero derivatives: the law sees a jump in e)."""
    on = 1.0 if t_s >= t_step_s else 0.0
    return AttitudeSetpoint(tuple(math.radians(a) * on for a in amplitude_deg), thrust_n=thrust_n)


def sine_setpoint(t_s: float, amplitude_deg: Vec3, freq_hz: float, thrust_n: float = 0.0) -> AttitudeSetpoint:
    """η_d = A sin(2πft) with its exact first and second derivatives."""
    w = 2.0 * math.pi * freq_hz
    sn, cs = math.sin(w * t_s), math.cos(w * t_s)
    amp = tuple(math.radians(a) for a in amplitude_deg)
    return AttitudeSetpoint(
        tuple(a * sn for a in amp), tuple(a * w * cs for a in amp), tuple(-a * w * w * sn for a in amp), thrust_n
    )


@njit(cache=True)
def feed_forward(eta_rad, eta_dot_rad_s, body_z_ned, body_z_rate_ned, dt_s):
    """A set-point moved on by one step of its feed-forward rates, as the flight stack moves the position
    loop's between its steps: (η + η̇ dt, n + ṅ dt normalised; a NaN direction stays NaN)."""
    eta = (eta_rad[0] + eta_dot_rad_s[0] * dt_s, eta_rad[1] + eta_dot_rad_s[1] * dt_s,
           eta_rad[2] + eta_dot_rad_s[2] * dt_s)
    n = (body_z_ned[0] + body_z_rate_ned[0] * dt_s, body_z_ned[1] + body_z_rate_ned[1] * dt_s,
         body_z_ned[2] + body_z_rate_ned[2] * dt_s)
    norm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    if norm > 0.0:
        n = (n[0] / norm, n[1] / norm, n[2] / norm)
    return eta, n
