"""IMU and magnetometer models: what HIL_SENSOR carries (gyro rad/s, accel m/s², mag gauss)."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from autopilot.control.model import matTvec

EARTH_MAG_NED_GAUSS = (0.21, 0.0, 0.43)  # mid-latitude field, declination 0


@dataclass
class SensorNoise:
    gyro_rad_s: float = 0.0
    accel_m_s2: float = 0.0
    mag_gauss: float = 0.0
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    delay_steps: int = 0  # whole control periods of sensor latency


@dataclass
class SensorReading:
    time_usec: int
    gyro: tuple[float, float, float]
    accel: tuple[float, float, float]
    mag: tuple[float, float, float]


@dataclass
class Imu:
    noise: SensorNoise = field(default_factory=SensorNoise)
    seed: int = 0

    def __post_init__(self):
        self._rng = np.random.default_rng(self.seed + 7919)
        self._block = iter(())
        self._queue: deque[SensorReading] = deque()

    def _nine(self):
        try:
            return next(self._block)
        except StopIteration:
            self._block = iter(self._rng.standard_normal((1000, 9)).tolist())
            return next(self._block)

    def read(self, time_usec: int, rot_body_to_ned, omega, specific_force_ned) -> SensorReading:
        """Noisy body-frame readings of the true state, delayed by `delay_steps` calls."""
        n = self.noise
        z = self._nine()
        acc = matTvec(rot_body_to_ned, specific_force_ned)
        mag = matTvec(rot_body_to_ned, EARTH_MAG_NED_GAUSS)
        reading = SensorReading(
            time_usec,
            tuple(omega[i] + n.gyro_bias_rad_s[i] + n.gyro_rad_s * z[i] for i in range(3)),
            tuple(acc[i] + n.accel_m_s2 * z[3 + i] for i in range(3)),
            tuple(mag[i] + n.mag_gauss * z[6 + i] for i in range(3)),
        )
        self._queue.append(reading)
        if len(self._queue) > n.delay_steps:
            return self._queue.popleft()
        return self._queue[0]
