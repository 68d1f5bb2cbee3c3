"""The free plant's rotor table, from the airframe's `[[rotors]]`, not from eq (9).

`rotor_geometry` precomputes, once per airframe, what the compiled wrench (`sim.physics.rotor_wrench`:
τ = Σ rᵢ × Fᵢ − spinᵢ kᵢ Tᵢ uᵢ, F = Σ Fᵢ, a tilting rotor's axis turned by Rodrigues) reads per rotor:
position, zero-tilt axis u₀, t × u₀ for the tilt axis t, −spin·k, whether it tilts, and its disk area
(the battery's load).
"""
from __future__ import annotations

import numpy as np

from autopilot.control.profiles import Rotor

from . import physics

RotorGeometry = np.ndarray  # one row per rotor, columns physics.R_*


def rotor_geometry(rotors: tuple[Rotor, ...]) -> RotorGeometry:
    """Precompute what `rotor_wrench` needs, once per airframe."""
    rows = np.zeros((len(rotors), physics.R_SIZE))
    for row, r in zip(rows, rotors):
        ux, uy, uz = r.thrust_axis
        tx, ty, tz = r.tilt_axis or (0.0, 0.0, 0.0)
        row[physics.R_POS:physics.R_POS + 3] = r.position_m
        row[physics.R_AXIS:physics.R_AXIS + 3] = ux, uy, uz
        row[physics.R_SWING:physics.R_SWING + 3] = ty * uz - tz * uy, tz * ux - tx * uz, tx * uy - ty * ux
        row[physics.R_REACT] = -r.spin * r.torque_coeff_m
        row[physics.R_TILTS] = 1.0 if r.tilt_axis is not None else 0.0
        row[physics.R_DISK_AREA] = r.disk_area_m2
    return rows


def rotor_wrench(geometry: RotorGeometry, forces_n, alpha_rad: float):
    """(body torque N·m, body force N) of thrusts `forces_n` with the tilting rotors at `alpha_rad`."""
    out = np.empty(6)
    f1, f2, f3 = forces_n
    physics.rotor_wrench(geometry, f1, f2, f3, alpha_rad, out)
    return tuple(out[0:3].tolist()), tuple(out[3:6].tolist())
