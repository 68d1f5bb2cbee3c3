"""Sensor models: IMU and magnetometer (HIL_SENSOR gyro rad/s, accel m/s², mag gauss), barometer
(HIL_SENSOR abs_pressure hPa, pressure_alt m, temperature °C) and GPS (HIL_GPS).

Noise is seeded and zero by default (the truth, exactly); typical values are in `SensorNoise`'s comments.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import islice

import numpy as np

from autopilot.control.live import LiveArgs
from autopilot.jit import njit
from autopilot.geo import GeoPoint, geodetic_deg

EARTH_MAG_NED_GAUSS = (0.21, 0.0, 0.43)  # mid-latitude field, declination 0
IMU_BLOCK = 1000  # IMU readings' normals drawn per call of the seeded generator
BARO_RATE_HZ = 50.0
GPS_RATE_HZ = 10.0
GPS_SATELLITES = 12
# HIL_SENSOR fields_updated bits (PX4): 0-2 accel, 3-5 gyro, 6-8 mag, 9 abs_pressure, 10 diff_pressure,
# 11 pressure_alt, 12 temperature.
FIELDS_IMU_MAG = 0x1FF
FIELDS_BARO = (1 << 9) | (1 << 11) | (1 << 12)

# ISA troposphere (ICAO Doc 7488).
ISA_P0_PA = 101325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_M = 0.0065
ISA_EXPONENT = 9.80665 * 0.0289644 / (8.31446 * 0.0065)  # g M / (R L) ≈ 5.2559


@njit(cache=True)
def isa_pressure_pa(alt_amsl_m: float) -> float:
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * alt_amsl_m / ISA_T0_K) ** ISA_EXPONENT


@njit(cache=True)
def isa_altitude_m(pressure_pa: float) -> float:
    """The inverse of `isa_pressure_pa`: what a barometric altimeter shows."""
    return ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (pressure_pa / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))


@njit(cache=True)
def isa_temperature_c(alt_amsl_m: float) -> float:
    return ISA_T0_K - ISA_LAPSE_K_M * alt_amsl_m - 273.15


@njit(cache=True)
def baro_sample(alt_amsl_m, pressure_sigma_hpa, temperature_sigma_c, z_pressure, z_temperature):
    """(pressure hPa, its ISA altitude m, temperature °C) at the true altitude, with white noise of the given
    σ on the standard normals z: `Baro.read`, and the in-process flight's compiled steps."""
    p_hpa = isa_pressure_pa(alt_amsl_m) / 100.0 + pressure_sigma_hpa * z_pressure
    return p_hpa, isa_altitude_m(p_hpa * 100.0), isa_temperature_c(alt_amsl_m) + temperature_sigma_c * z_temperature


@dataclass
class SensorNoise:
    gyro_rad_s: float = 0.0
    accel_m_s2: float = 0.0
    mag_gauss: float = 0.0
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    delay_steps: int = 0  # whole control periods of sensor latency
    baro_hpa: float = 0.0  # white pressure noise; MS5611 ≈ 0.012 hPa (≈ 10 cm)
    baro_temperature_c: float = 0.0  # white temperature noise; ≈ 0.1 °C
    gps_pos_m: float = 0.0  # white position noise per axis; u-blox M8 ≈ 0.3 m
    gps_walk_m_s: float = 0.0  # position random walk, m/√s; ≈ 0.05 (a slowly wandering fix)
    gps_vel_m_s: float = 0.0  # white velocity noise per axis; ≈ 0.05 m/s
    gps_delay_steps: int = 0  # whole control periods of GPS latency; ≈ 50 (100 ms)
    gyro_range_deg_s: float = 2000.0  # full scale: a MEMS gyro saturates here (SIM_GYR_RANGE)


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
        self._block = np.zeros((0, 9))  # standard normals, a row per reading, drawn IMU_BLOCK rows at a time
        self._row = 0
        # the last readings, one per period of latency and one (`physics.imu_latency`), and the count of them
        self.ring = np.zeros((self.noise.delay_steps + 1, 9))
        self.calls = np.zeros(1, dtype=np.int64)
        self._noise = LiveArgs(self._pack_noise, self.noise)

    def next_normals(self) -> tuple[np.ndarray, int]:
        """The block and the row of this reading's 9 standard normals (gyro, accel, mag)."""
        if self._row >= len(self._block):
            self._block, self._row = self._rng.standard_normal((IMU_BLOCK, 9)), 0
        self._row += 1
        return self._block, self._row - 1

    def next_rows(self, count: int) -> tuple[np.ndarray, int, int]:
        """`next_normals` for up to `count` readings at once: the block, the first row, and how many of its rows
        (at least one) are taken, as that many calls of `next_normals` would take them."""
        block, row = self.next_normals()
        taken = min(count, len(block) - row)
        self._row += taken - 1
        return block, row, taken

    def noise_array(self) -> np.ndarray:
        """The noise as `physics.imu_reading` takes it (`physics.N_*`): bias, σ gyro/accel/mag, full scale
        (rad/s), field; built again only when a field changed (SIM_GYR_RANGE changes one live)."""
        return self._noise.get()

    def _pack_noise(self) -> np.ndarray:
        n = self.noise
        return np.array([*map(float, n.gyro_bias_rad_s), n.gyro_rad_s, n.accel_m_s2, n.mag_gauss,
                         math.radians(n.gyro_range_deg_s), *EARTH_MAG_NED_GAUSS], dtype=np.float64)

    def read(self, time_usec: int, rot_body_to_ned, omega, specific_force_ned) -> SensorReading:
        """Noisy body-frame readings of a true state given as rotation, rates and NED specific force, through
        the IMU's latency (stamped now: the values are `delay_steps` periods old)."""
        from .physics import imu_latency, imu_reading

        rot = tuple(tuple(map(float, r)) for r in rot_body_to_ned)
        gyro, accel, mag = imu_reading(rot, *map(float, omega), *map(float, specific_force_ned),
                                       *self.next_normals(), self.noise_array())
        return SensorReading(time_usec, *imu_latency(self.ring, self.calls, gyro, accel, mag))


def normal_stream(rng, n: int):
    """An endless iterator of standard normals, drawn in blocks (one numpy call per 1000 samples)."""
    while True:
        yield from rng.standard_normal(1000 * n).tolist()


@dataclass
class BaroReading:
    pressure_hpa: float
    pressure_alt_m: float  # ISA altitude of the measured pressure, AMSL
    temperature_c: float


class Baro:
    """ISA pressure and temperature at the true altitude AMSL, with seeded white noise."""

    def __init__(self, noise: SensorNoise, seed: int = 0):
        self.noise = noise
        self._z = normal_stream(np.random.default_rng(seed + 15485863), 2)

    def read(self, alt_amsl_m: float) -> BaroReading:
        return BaroReading(*baro_sample(float(alt_amsl_m), *self.sample_args()))

    def sample_args(self) -> tuple[float, float, float, float]:
        """`baro_sample`'s arguments after the altitude, for the next reading: its σ and its normals (drawn)."""
        n = self.noise
        return float(n.baro_hpa), float(n.baro_temperature_c), next(self._z), next(self._z)


@dataclass
class GpsReading:
    fix_type: int  # 3: 3-D fix, 0: none
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    vel_ned_m_s: tuple[float, float, float]
    eph_m: float
    epv_m: float
    satellites: int

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.vel_ned_m_s[0], self.vel_ned_m_s[1])

    @property
    def course_deg(self) -> float:
        """Course over ground, 0..360° from north."""
        return math.degrees(math.atan2(self.vel_ned_m_s[1], self.vel_ned_m_s[0])) % 360.0


class Gps:
    """A GPS receiver: the true position and velocity `gps_delay_steps` periods ago, with a position
    error that wanders (random walk) plus white noise on position and velocity."""

    def __init__(self, noise: SensorNoise, home: GeoPoint, seed: int = 0):
        self.noise = noise
        self.home = home
        self._z = normal_stream(np.random.default_rng(seed + 32452843), 3)
        self._walk = [0.0, 0.0, 0.0]
        # the truth of the last gps_delay_steps + 1 periods, a row each (position, velocity), and how many were
        # recorded: the in-process flight's compiled steps record theirs here too (`sim.flight_kernels._period`)
        self.truth_ring = np.zeros((noise.gps_delay_steps + 1, 6))
        self.truth_count = np.zeros(1, dtype=np.int64)
        self._ring = memoryview(self.truth_ring.reshape(-1))  # its items as Python floats, faster than numpy's

    def record(self, position_ned_m, velocity_ned_m_s) -> None:
        """The truth of one control period (call every period, so that the delay is in periods)."""
        n = self.truth_count.item(0)
        at, ring = n % len(self.truth_ring) * 6, self._ring
        ring[at], ring[at + 1], ring[at + 2] = position_ned_m
        ring[at + 3], ring[at + 4], ring[at + 5] = velocity_ned_m_s
        self.truth_count[0] = n + 1

    def read(self, dt_since_last_s: float, lost: bool, ahead: int = 0) -> GpsReading:
        """The fix now, or the one `ahead` periods from now (at most `gps_delay_steps`: its truth is recorded
        already), as it will be read then if no other fix is read before it."""
        n = self.noise
        if not 0 <= ahead <= n.gps_delay_steps:  # before anything is drawn: a refused read changes nothing
            raise ValueError(f"a fix {ahead} periods ahead is not recorded yet (GPS delay {n.gps_delay_steps})")
        z0, z1, z2, z3, z4, z5, z6, z7, z8 = islice(self._z, 9)  # the walk's, the position's, the velocity's
        walk, w = n.gps_walk_m_s * math.sqrt(dt_since_last_s), self._walk
        w[0] += walk * z0
        w[1] += walk * z1
        w[2] += walk * z2
        recorded, length = self.truth_count.item(0) + ahead, len(self.truth_ring)
        pn, pe, pd, vn, ve, vd = self.truth_ring[recorded % length if recorded >= length else 0].tolist()
        if lost:
            return GpsReading(0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 99.99, 99.99, 0)
        sigma_m, sigma_m_s, home = n.gps_pos_m, n.gps_vel_m_s, self.home
        lat, lon, alt = geodetic_deg(pn + w[0] + sigma_m * z3, pe + w[1] + sigma_m * z4, pd + w[2] + sigma_m * z5,
                                     home.lat_deg, home.lon_deg, home.alt_m)
        accuracy = max(0.01, math.hypot(sigma_m, walk))
        return GpsReading(3, lat, lon, alt, (vn + sigma_m_s * z6, ve + sigma_m_s * z7, vd + sigma_m_s * z8), accuracy,
                          1.5 * accuracy, GPS_SATELLITES)
