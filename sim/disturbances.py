"""The lumped disturbance ρ(t) of eq (7), in rad/s² on each body axis.

Sum of sines, steps and a seeded Ornstein–Uhlenbeck process; a scenario keeps it
within assumption 1 (‖ρ‖ < b0 + …) when it wants the paper's guarantees to apply.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Disturbance:
    sines: list[dict] = field(default_factory=list)  # {amplitude = [x,y,z], freq_hz, phase_rad}
    steps: list[dict] = field(default_factory=list)  # {t_s, value = [x,y,z]}
    random_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    random_corr_s: float = 0.5
    seed: int = 0

    def __post_init__(self):
        self._rng = np.random.default_rng(self.seed)
        self._ou = [0.0, 0.0, 0.0]
        self._noise = iter(())

    def _normal(self) -> float:
        try:
            return next(self._noise)
        except StopIteration:
            self._noise = iter(self._rng.standard_normal(3000).tolist())
            return next(self._noise)

    def advance(self, t_s: float, dt_s: float) -> tuple[float, float, float]:
        """ρ at time t_s; advances the random part by dt_s (call once per control period)."""
        rho = [0.0, 0.0, 0.0]
        for s in self.sines:
            value = math.sin(2 * math.pi * s["freq_hz"] * t_s + s.get("phase_rad", 0.0))
            for i in range(3):
                rho[i] += s["amplitude"][i] * value
        for s in self.steps:
            if t_s >= s["t_s"]:
                for i in range(3):
                    rho[i] += s["value"][i]
        if any(self.random_std):
            a = math.exp(-dt_s / self.random_corr_s)
            b = math.sqrt(1.0 - a * a)
            for i in range(3):
                self._ou[i] = a * self._ou[i] + b * self.random_std[i] * self._normal()
                rho[i] += self._ou[i]
        return rho[0], rho[1], rho[2]
