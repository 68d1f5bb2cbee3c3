"""Attitude estimation from HIL_SENSOR: a Mahony complementary filter (default) or the sim's truth.

Pure and clock-free: `update(gyro, accel, mag, dt_s)` returns (η, ω) for the controller.
"""
from __future__ import annotations

import math

from .control.model import euler_to_quat, matTvec, matvec, quat_to_euler, quat_to_rotation


def _normalise(v):
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return None if n < 1e-9 or not math.isfinite(n) else (v[0] / n, v[1] / n, v[2] / n)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


class MahonyEstimator:
    """Mahony et al. (2008) with a magnetometer: gyro integration corrected towards the measured
    'up' (accelerometer) and magnetic north (tilt-compensated), with gyro-bias integration."""

    name = "mahony"

    def __init__(self, kp_acc: float = 2.0, kp_mag: float = 1.0, ki: float = 0.05, align_s: float = 1.0):
        self.kp_acc, self.kp_mag, self.ki = kp_acc, kp_mag, ki
        self.align_s = align_s  # initial alignment: 10× gains, as a real AHRS converges on power-up
        self.reset()

    def reset(self) -> None:
        self.q = None
        self.bias = [0.0, 0.0, 0.0]
        self.elapsed_s = 0.0

    def _initialise(self, accel, mag) -> None:
        up = _normalise(accel)
        if up is None:
            self.q = (1.0, 0.0, 0.0, 0.0)
            return
        roll = math.atan2(-up[1], -up[2])
        pitch = math.atan2(up[0], math.hypot(up[1], up[2]))
        q = euler_to_quat((roll, pitch, 0.0))
        m_earth = matvec(quat_to_rotation(q), mag)
        self.q = euler_to_quat((roll, pitch, -math.atan2(m_earth[1], m_earth[0])))

    def update(self, gyro, accel, mag, dt_s: float, accel_ned=(0.0, 0.0, 0.0), accel_weight: float = 1.0):
        """`accel_ned`: the vehicle's own acceleration (e.g. from GPS velocity), taken out of the specific
        force before it is used as 'up' — a multirotor's accelerometer sees its manoeuvres, not only
        gravity (PX4's attitude_estimator_q does the same with ATT_ACC_COMP). `accel_weight` scales the trust
        in that 'up' while the vehicle manoeuvres (PX4's ATT_W_ACC is 0.2)."""
        if self.q is None:
            self._initialise(accel, mag)
        rot = quat_to_rotation(self.q)
        boost = 10.0 if self.elapsed_s < self.align_s else 1.0
        self.elapsed_s += dt_s
        error = [0.0, 0.0, 0.0]
        if any(accel_ned):
            a_body = matTvec(rot, accel_ned)
            accel = (accel[0] - a_body[0], accel[1] - a_body[1], accel[2] - a_body[2])
        up_meas = _normalise(accel)  # the specific force at rest points up (−z in NED)
        if up_meas is not None:
            up_est = matTvec(rot, (0.0, 0.0, -1.0))
            e = _cross(up_meas, up_est)
            error = [error[i] + boost * self.kp_acc * accel_weight * e[i] for i in range(3)]
        m_meas = _normalise(mag)
        if m_meas is not None:
            h = matvec(rot, m_meas)  # measured field in NED, reference keeps its inclination only
            ref = (math.hypot(h[0], h[1]), 0.0, h[2])
            m_est = matTvec(rot, ref)
            e = _cross(m_meas, m_est)
            down = matTvec(rot, (0.0, 0.0, 1.0))  # heading only: keep the component about earth z
            along = e[0] * down[0] + e[1] * down[1] + e[2] * down[2]
            error = [error[i] + boost * self.kp_mag * along * down[i] for i in range(3)]
        if boost == 1.0:  # the bias is learned once aligned, not from the alignment transient
            for i in range(3):
                self.bias[i] += self.ki * error[i] * dt_s
        w = [gyro[i] + self.bias[i] + error[i] for i in range(3)]
        qw, qx, qy, qz = self.q
        h = 0.5 * dt_s
        q = (qw + h * (-qx * w[0] - qy * w[1] - qz * w[2]),
             qx + h * (qw * w[0] + qy * w[2] - qz * w[1]),
             qy + h * (qw * w[1] - qx * w[2] + qz * w[0]),
             qz + h * (qw * w[2] + qx * w[1] - qy * w[0]))
        n = math.sqrt(sum(c * c for c in q))
        if not math.isfinite(n) or n < 1e-9:
            self.reset()
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        self.q = tuple(c / n for c in q)
        omega = (gyro[0] + self.bias[0], gyro[1] + self.bias[1], gyro[2] + self.bias[2])
        return quat_to_euler(self.q), omega


class TruthEstimator:
    """Uses HIL_STATE_QUATERNION as is: for studying the law without estimation error."""

    name = "truth"

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.q = None
        self.omega = (0.0, 0.0, 0.0)

    def set_truth(self, q, omega) -> None:
        self.q, self.omega = tuple(q), tuple(omega)

    def update(self, gyro, accel, mag, dt_s: float):
        if self.q is None:
            return (0.0, 0.0, 0.0), tuple(gyro)
        return quat_to_euler(self.q), self.omega


ESTIMATORS = ("truth", "mahony")
