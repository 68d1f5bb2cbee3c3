"""A LiPo pack under the rotors' load: what BATTERY_STATUS reports and low-battery failsafes see.

Rotor power from momentum theory, P = T^1.5 / sqrt(2 ρ A), divided by an overall efficiency, plus a
constant avionics current. The terminal voltage is the open-circuit voltage of the state of charge
minus R·I; with the load given as a power, V solves V² − (E − R I_av) V + R P = 0 (the larger root).
The math is compiled in `sim.physics` (`World.step` drains the pack inside the physics step);
`BatteryModel` holds one pack's state in the array it reads.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.control.profiles import Battery
from autopilot.kernel_call import entry_point

from . import physics
from .physics import LIPO_OCV_V, cell_ocv_v, rotor_power_w  # noqa: F401  (the battery's public functions)

_battery_soc = entry_point(physics.battery_soc)  # read at every BATTERY_STATUS: no dispatcher


class _Field:
    """A float attribute stored in BatteryModel.state at `index`."""

    def __init__(self, index: int):
        self.index = index

    def __get__(self, obj, objtype=None):
        return obj.state.item(self.index)

    def __set__(self, obj, value):
        obj.state[self.index] = value


class BatteryModel:
    """State of one pack; `step` once per control period with the rotors' ideal power."""

    consumed_mah = _Field(physics.BAT_CONSUMED)
    current_a = _Field(physics.BAT_CURRENT)
    voltage_v = _Field(physics.BAT_VOLTAGE)
    drain_factor = _Field(physics.BAT_DRAIN)  # SIM_BAT_DRAIN: charge is used this many times faster

    def __init__(self, spec: Battery, drain_factor: float = 1.0):
        self.spec = spec
        self.state = np.zeros(physics.BAT_SIZE)  # physics.BAT_*: the state, then the spec (read at creation)
        b = self.state
        b[physics.BAT_CAPACITY], b[physics.BAT_CELLS] = spec.capacity_mah, spec.cells
        b[physics.BAT_RESISTANCE], b[physics.BAT_AVIONICS] = spec.internal_resistance_ohm, spec.avionics_current_a
        b[physics.BAT_EFFICIENCY] = spec.efficiency
        self.drain_factor = drain_factor
        self.current_a = spec.avionics_current_a
        self.voltage_v = self.open_circuit_v()

    def at(self, state: np.ndarray) -> "BatteryModel":
        """This pack as it was at another state (BAT_*: a copy kept by a caller that steps it in compiled code),
        to read now."""
        other = object.__new__(BatteryModel)
        other.spec, other.state = self.spec, state
        return other

    @property
    def soc(self) -> float:
        return _battery_soc(self.state)

    @property
    def remaining_pct(self) -> int:
        return int(math.floor(100.0 * self.soc))

    def open_circuit_v(self) -> float:
        return physics.open_circuit_v(self.state)

    def step(self, dt_s: float, rotor_power_w_total: float) -> None:
        physics.battery_step(self.state, dt_s, rotor_power_w_total)
