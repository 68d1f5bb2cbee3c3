"""A LiPo pack under the rotors' load: what BATTERY_STATUS reports and low-battery failsafes see.

Rotor power from momentum theory, P = T^1.5 / sqrt(2 ρ A), divided by an overall efficiency, plus a
constant avionics current. The terminal voltage is the open-circuit voltage of the state of charge
minus R·I; with the load given as a power, V solves V² − (E − R I_av) V + R P = 0 (the larger root).
"""
from __future__ import annotations

import math
from bisect import bisect_right

from autopilot.control.profiles import Battery

# Resting LiPo cell voltage vs state of charge (typical discharge curve at low C).
LIPO_OCV_V = ((0.0, 3.27), (0.05, 3.61), (0.1, 3.69), (0.2, 3.73), (0.3, 3.77), (0.4, 3.79), (0.5, 3.82),
              (0.6, 3.87), (0.7, 3.92), (0.8, 3.97), (0.9, 4.06), (1.0, 4.20))
_SOC = tuple(s for s, _ in LIPO_OCV_V)


def cell_ocv_v(soc: float) -> float:
    """Open-circuit cell voltage, linear between the table's points (clamped to 0..1)."""
    soc = min(max(soc, 0.0), 1.0)
    i = min(bisect_right(_SOC, soc), len(_SOC) - 1)
    (s0, v0), (s1, v1) = LIPO_OCV_V[i - 1], LIPO_OCV_V[i]
    return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)


def rotor_power_w(thrust_n: float, disk_area_m2: float, air_density_kg_m3: float) -> float:
    """Ideal induced power of a hovering rotor (momentum theory)."""
    t = abs(thrust_n)
    return t * math.sqrt(t) / math.sqrt(2.0 * air_density_kg_m3 * disk_area_m2)


class BatteryModel:
    """State of one pack; `step` once per control period with the rotors' ideal power."""

    def __init__(self, spec: Battery, drain_factor: float = 1.0):
        self.spec = spec
        self.drain_factor = drain_factor  # SIM_BAT_DRAIN: charge is used this many times faster
        self.consumed_mah = 0.0
        self.current_a = spec.avionics_current_a
        self.voltage_v = self.open_circuit_v()

    @property
    def soc(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.spec.capacity_mah)

    @property
    def remaining_pct(self) -> int:
        return int(math.floor(100.0 * self.soc))

    def open_circuit_v(self) -> float:
        return self.spec.cells * cell_ocv_v(self.soc)

    def step(self, dt_s: float, rotor_power_w_total: float) -> None:
        b = self.spec
        p_elec = rotor_power_w_total / b.efficiency
        e = self.open_circuit_v() - b.internal_resistance_ohm * b.avionics_current_a
        disc = e * e - 4.0 * b.internal_resistance_ohm * p_elec
        self.voltage_v = 0.5 * (e + math.sqrt(disc)) if disc > 0 else 0.5 * e  # past it the pack collapses
        self.current_a = b.avionics_current_a + p_elec / self.voltage_v
        self.consumed_mah += self.current_a * dt_s * self.drain_factor / 3.6
