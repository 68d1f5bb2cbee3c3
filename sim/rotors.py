"""The free plant's rotor wrench from the airframe's `[[rotors]]` table, not from eq (9).

Each rotor i pushes Fᵢ = Tᵢ uᵢ(α) at rᵢ and twists the body by −spinᵢ kᵢ Tᵢ uᵢ (the reaction to the
drag torque on the propeller); the body wrench is τ = Σ rᵢ × Fᵢ − spinᵢ kᵢ Tᵢ uᵢ, F = Σ Fᵢ. A tilting
rotor's axis turns by α about its tilt axis t ⟂ u₀ (Rodrigues): u(α) = cosα u₀ + sinα (t × u₀).
Plain floats so that a later compiled version is a transliteration.
"""
from __future__ import annotations

import math

from autopilot.control.profiles import Rotor

# Per rotor: position, zero-tilt axis u₀, t × u₀, −spin·k, whether it tilts.
RotorGeometry = tuple[tuple[float, ...], ...]


def rotor_geometry(rotors: tuple[Rotor, ...]) -> RotorGeometry:
    """Precompute what `rotor_wrench` needs, once per airframe."""
    rows = []
    for r in rotors:
        ux, uy, uz = r.thrust_axis
        tx, ty, tz = r.tilt_axis or (0.0, 0.0, 0.0)
        sx, sy, sz = ty * uz - tz * uy, tz * ux - tx * uz, tx * uy - ty * ux
        rows.append((*r.position_m, ux, uy, uz, sx, sy, sz, -r.spin * r.torque_coeff_m, r.tilt_axis is not None))
    return tuple(rows)


def rotor_wrench(geometry: RotorGeometry, forces_n, alpha_rad: float):
    """(body torque N·m, body force N) of thrusts `forces_n` with the tilting rotors at `alpha_rad`."""
    ca, sa = math.cos(alpha_rad), math.sin(alpha_rad)
    tx = ty = tz = fx = fy = fz = 0.0
    for (px, py, pz, ux, uy, uz, sx, sy, sz, react, tilts), t in zip(geometry, forces_n):
        if tilts:
            ux, uy, uz = ca * ux + sa * sx, ca * uy + sa * sy, ca * uz + sa * sz
        gx, gy, gz = t * ux, t * uy, t * uz
        fx += gx
        fy += gy
        fz += gz
        tx += py * gz - pz * gy + react * gx
        ty += pz * gx - px * gz + react * gy
        tz += px * gy - py * gx + react * gz
    return (tx, ty, tz), (fx, fy, fz)
