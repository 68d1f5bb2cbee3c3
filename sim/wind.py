"""Wind over the vehicle, NED m/s: a mean vector plus seeded gusts.

Each gust axis is an Ornstein–Uhlenbeck process (first-order Gauss–Markov, the low-order end of a
Dryden spectrum) with standard deviation `gust_std_m_s` and correlation time `gust_corr_s`, advanced
with its exact discretisation so that the statistics do not depend on the step. The unit process is
scaled by the std at every step, so a live change of SIM_WIND_GUST rescales the same seeded series.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.jit import njit
from autopilot.kernel_call import DirectCall


@dataclass
class WindSpec:
    """The scenario's `[wind]` table; SIM_WIND_N/E/D and SIM_WIND_GUST change it live."""

    mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0
    gust_corr_s: float = 2.0

    def __post_init__(self):
        if len(self.mean_ned_m_s) != 3 or not all(math.isfinite(v) for v in self.mean_ned_m_s):
            raise ValueError(f"wind mean_ned_m_s must be 3 finite numbers, got {self.mean_ned_m_s!r}")
        if not (math.isfinite(self.gust_std_m_s) and self.gust_std_m_s >= 0):
            raise ValueError(f"wind gust_std_m_s must be ≥ 0, got {self.gust_std_m_s}")
        if not (math.isfinite(self.gust_corr_s) and self.gust_corr_s > 0):
            raise ValueError(f"wind gust_corr_s must be positive, got {self.gust_corr_s}")
        self.mean_ned_m_s = tuple(float(v) for v in self.mean_ned_m_s)


class Wind:
    def __init__(self, spec: WindSpec | None = None, seed: int = 0):
        self.spec = spec or WindSpec()
        self._rng = np.random.default_rng(seed + 104729)
        self._z, self._at = self._rng.standard_normal(GUST_BLOCK), 0  # standard normals, a block at a time
        self._unit, self._at = self._z[:3].copy(), 3  # the unit process, stationary from the start
        self._one = np.empty((1, 3))  # `advance`'s row
        self.velocity_ned_m_s = self.spec.mean_ned_m_s
        self._calm = self._calm_mean = None  # the array `advance_periods` filled with the calm mean, and that mean

    def advance(self, dt_s: float) -> tuple[float, float, float]:
        """The wind for the next `dt_s` (held over it); call once per control period."""
        spec = self.spec
        s, m = spec.gust_std_m_s, spec.mean_ned_m_s
        if s == 0.0:  # calm: the gust process waits (cheap, and still seeded when gusts start)
            self.velocity_ned_m_s = m
            return m
        self._gusts(dt_s, self._one, 0, 1)
        self.velocity_ned_m_s = tuple(self._one[0].tolist())
        return self.velocity_ned_m_s

    def advance_periods(self, dt_s: float, out: np.ndarray, count: int) -> None:
        """The wind now in out[0], then `advance` for each of the next `count` periods in out[1:], a row each: the
        same values as one call per period (for a caller that steps the periods in compiled code,
        `World.periods_ahead`). Calm, the rows hold the mean, written once while it stays."""
        if self.spec.gust_std_m_s == 0.0:
            mean = self.spec.mean_ned_m_s
            if self._calm is not out or self.velocity_ned_m_s is not mean or self._calm_mean is not mean:
                out[0] = self.velocity_ned_m_s
                out[1:] = mean
                self._calm, self._calm_mean = (out, mean) if self.velocity_ned_m_s is mean else (None, None)
            self.velocity_ned_m_s = mean
            return
        self._calm = None
        out[0] = self.velocity_ned_m_s
        self._gusts(dt_s, out, 1, count)
        self.velocity_ned_m_s = tuple(out[count].tolist())

    def _gusts(self, dt_s: float, out: np.ndarray, first: int, count: int) -> None:
        """`count` periods of gusts into out[first:], the normals' blocks drawn as they run out."""
        spec = self.spec
        a = math.exp(-dt_s / spec.gust_corr_s)
        b = math.sqrt(1.0 - a * a)
        done = 0
        while done < count:
            if self._at >= len(self._z):
                self._z, self._at = self._rng.standard_normal(GUST_BLOCK), 0
            ran, self._at = GUST_PERIODS.call(self._unit, self._z, self._at, a, b, float(spec.gust_std_m_s),
                                              spec.mean_ned_m_s, out, first + done, count - done)
            done += ran


@njit(cache=True)
def gust_periods(unit, z, at, a, b, std_m_s, mean, out, first, count):
    """The gusts' exact Ornstein–Uhlenbeck step u ← a u + b z per axis (a = e^(−dt/τ), b = √(1 − a²)), and the
    wind mean + σ u into out[first + k], for `count` periods or as far as the normals z go from `at`: (the periods
    run, where the normals are read up to)."""
    k = 0
    while k < count and at + 3 <= z.shape[0]:
        for i in range(3):
            unit[i] = a * unit[i] + b * z[at + i]
            out[first + k, i] = mean[i] + std_m_s * unit[i]
        at += 3
        k += 1
    return k, at


GUST_BLOCK = 3000  # normals per draw of the seeded generator: the 3-axis stream `sensors.normal_stream` serves
GUST_PERIODS = DirectCall(gust_periods)
