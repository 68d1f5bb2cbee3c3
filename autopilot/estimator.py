"""Attitude estimation from HIL_SENSOR: a Mahony complementary filter (default) or the sim's truth.

Pure and clock-free: `update(gyro, accel, mag, dt_s)` returns (η, ω) for the controller. The filter's math
is `estimator_kernels.mahony_update` (compiled); this class holds its state array and gains.
"""
from __future__ import annotations

import numpy as np

from . import estimator_kernels as _k
from .control.model import float3, quat_to_euler
from .kernel_call import entry_point

_mahony_update = entry_point(_k.mahony_update)  # the hot path: called once per 2 ms step


class _StateSlot:
    """A float attribute kept in the owner's state array, where the kernel reads it."""

    def __init__(self, index: int, doc: str):
        self.index, self.__doc__ = index, doc

    def __get__(self, obj, owner=None):
        return self if obj is None else obj._state.item(self.index)

    def __set__(self, obj, value: float) -> None:
        obj._state[self.index] = value


class MahonyEstimator:
    """Mahony et al. (2008) with a magnetometer: gyro integration corrected towards the measured
    'up' (accelerometer) and magnetic north (tilt-compensated), with gyro-bias integration
    (the equations: `estimator_kernels.mahony_update`)."""

    name = "mahony"

    def __init__(self, kp_acc: float = 2.0, kp_mag: float = 1.0, ki: float = 0.05, align_s: float = 1.0):
        self._state = np.zeros(_k.M_SIZE)  # M_*: quaternion, gyro bias, elapsed time, started; the gains
        self.kp_acc, self.kp_mag, self.ki = kp_acc, kp_mag, ki
        self.align_s = align_s  # initial alignment: 10× gains, as a real AHRS converges on power-up
        self.reset()

    kp_acc = _StateSlot(_k.M_KP_ACC, "accelerometer ('up') gain")
    kp_mag = _StateSlot(_k.M_KP_MAG, "magnetometer (heading) gain")
    ki = _StateSlot(_k.M_KI, "gyro-bias learning gain")
    align_s = _StateSlot(_k.M_ALIGN_S, "initial alignment time, s")

    def reset(self) -> None:
        self._state[:_k.M_FILTER] = 0.0
        self._q: tuple[float, float, float, float] | None = None

    @property
    def q(self) -> tuple[float, float, float, float] | None:
        """The attitude quaternion (w, x, y, z) body->NED; None until the first update (or after a restart)."""
        return self._q

    @property
    def state_array(self) -> np.ndarray:
        """The filter's state and gains as `mahony_update` takes them: the lockstep's compiled answer
        (`answer_kernels`) updates it in place, then hands the quaternion back to `updated`."""
        return self._state

    def updated(self, q: tuple[float, float, float, float] | None) -> None:
        self._q = q

    @property
    def bias(self) -> tuple[float, float, float]:
        """The gyro bias correction, rad/s (added to the gyro)."""
        return tuple(self._state[_k.M_BIAS:_k.M_BIAS + 3].tolist())

    @property
    def elapsed_s(self) -> float:
        return self._state.item(_k.M_ELAPSED)

    def update(self, gyro, accel, mag, dt_s: float, accel_ned=(0.0, 0.0, 0.0), accel_weight: float = 1.0):
        """`accel_ned`: the vehicle's own acceleration (e.g. from GPS velocity), taken out of the specific
        force before it is used as 'up' — a multirotor's accelerometer sees its manoeuvres, not only
        gravity (PX4's attitude_estimator_q does the same with ATT_ACC_COMP). `accel_weight` scales the trust
        in that 'up' while the vehicle manoeuvres (PX4's ATT_W_ACC is 0.2)."""
        try:
            eta, omega, self._q = _mahony_update(self._state, gyro, accel, mag, dt_s, accel_ned, accel_weight)
        except TypeError:  # not tuples of three floats (lists, arrays): the kernel's signature wants tuples
            eta, omega, self._q = _mahony_update(self._state, float3(gyro), float3(accel), float3(mag), dt_s,
                                                   float3(accel_ned), accel_weight)
        return eta, omega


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
