"""The lumped disturbance ρ(t) of eq (7), in rad/s² on each body axis.

Sum of sines, steps and a seeded Ornstein–Uhlenbeck process; a scenario keeps it
within assumption 1 (‖ρ‖ < b0 + …) when it wants the paper's guarantees to apply.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import physics

BLOCK = 500  # periods of ρ computed per numpy call (1 s at 500 Hz)
NORMAL_CHUNK = 3000  # standard normals drawn per call of the seeded generator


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
        self._normals = np.zeros(0)  # drawn NORMAL_CHUNK at a time; consumed three per period (x, y, z)
        self._block = None  # ρ for the next BLOCK periods, computed at once (tuples for `advance`) …
        self._block_rows = None  # … and the same values as an array, for `advance_periods`
        self._block_t = self._block_dt = math.nan
        self._block_i = 0
        self._block_z = self._block_ou = None
        self._ou_before = [0.0, 0.0, 0.0]

    def is_zero(self) -> bool:
        """No sines, no steps, no random part: ρ ≡ 0."""
        return not self.sines and not self.steps and not any(self.random_std)

    def _take_normals(self, count: int) -> np.ndarray:
        while len(self._normals) < count:
            self._normals = np.concatenate([self._normals, self._rng.standard_normal(NORMAL_CHUNK)])
        taken, self._normals = self._normals[:count], self._normals[count:]
        return taken

    def advance(self, t_s: float, dt_s: float) -> tuple[float, float, float]:
        """ρ at time t_s; advances the random part by dt_s (call once per control period). Consecutive
        periods are served from a block computed with numpy: the same values, one call per BLOCK periods;
        any other call (a jump in time, another dt) recomputes from the random state it left."""
        i = self._block_i
        if self._block is None or i >= BLOCK or dt_s != self._block_dt or abs(t_s - (self._block_t + i * dt_s)) > 1e-9:
            self._rewind(i)
            self._block = self._compute_block(t_s, dt_s)
            self._block_t, self._block_dt, i = t_s, dt_s, 0
        self._block_i = i + 1
        rho = self._block[i]
        if self.steps:  # against the caller's own t_s: a block's times differ in the last bit
            x, y, z = rho
            for s in self.steps:
                if t_s >= s["t_s"]:
                    x, y, z = x + s["value"][0], y + s["value"][1], z + s["value"][2]
            rho = (x, y, z)
        return rho

    def advance_periods(self, first_step: int, dt_s: float, out: np.ndarray) -> None:
        """`advance` for the periods first_step, first_step + 1, … (each at step × dt_s, as `World` counts time),
        one per row of `out`: the same values, served a block's rows at a time."""
        k, count = 0, len(out)
        while k < count:
            out[k] = self.advance((first_step + k) * dt_s, dt_s)  # the block for this period and the ones after
            i = self._block_i
            take = min(count - k - 1, BLOCK - i)
            last_t = (first_step + k + take) * dt_s
            if take <= 0 or abs(last_t - (self._block_t + (i + take - 1) * dt_s)) > 1e-9:
                k += 1  # the block's times no longer match: `advance` recomputes, one period at a time
                continue
            rows = out[k + 1:k + 1 + take]
            rows[:] = self._block_rows[i:i + take]
            if self.steps:
                t = (first_step + k + 1 + np.arange(take)) * dt_s
                for s in self.steps:
                    on = t >= s["t_s"]
                    for axis in range(3):
                        rows[on, axis] += s["value"][axis]
            self._block_i = i + take
            k += 1 + take

    def _rewind(self, used: int) -> None:
        """Put the random state back where the periods served from the current block left it."""
        if self._block is None or self._block_z is None or used >= BLOCK:
            return
        self._ou = list(self._block_ou[used - 1]) if used > 0 else self._ou_before
        self._normals = np.concatenate([self._block_z[used:].ravel(), self._normals])

    def _compute_block(self, t0_s: float, dt_s: float) -> list[tuple[float, float, float]]:
        """ρ's sines and OU process over BLOCK periods from t0_s, in that order for every period; the OU
        x_k = a x_(k-1) + b σ z_k (a = exp(−dt/τ), b = √(1 − a²))."""
        t = t0_s + dt_s * np.arange(BLOCK)
        rho = np.zeros((BLOCK, 3))
        for s in self.sines:
            value = np.sin(2 * math.pi * s["freq_hz"] * t + s.get("phase_rad", 0.0))
            for i in range(3):
                rho[:, i] += s["amplitude"][i] * value
        self._block_z = None
        if any(self.random_std):
            a = math.exp(-dt_s / self.random_corr_s)
            b = math.sqrt(1.0 - a * a)
            self._ou_before = list(self._ou)
            self._block_z = z = self._take_normals(3 * BLOCK).reshape(BLOCK, 3)
            self._block_ou = np.empty((BLOCK, 3))
            physics.ou_filter(z, a, np.array([b * std for std in self.random_std], dtype=np.float64),
                              np.array([a * x for x in self._ou], dtype=np.float64), self._block_ou)
            self._ou = self._block_ou[-1].tolist()
            rho += self._block_ou
        self._block_rows = rho
        return [tuple(row) for row in rho.tolist()]
