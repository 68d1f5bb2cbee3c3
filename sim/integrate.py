"""Classical fourth-order Runge–Kutta: the compiled `sim.physics.rk4_step`, callable on plain sequences."""
from __future__ import annotations

import numpy as np

from . import physics
from .dynamics import pack_inputs


def rk4_step(deriv, x, dt, inputs, rho, params):
    """One RK4 step of x' = deriv(x, inputs, rho, params) with the inputs held constant over dt.
    `deriv` is one of the plant derivatives of `sim.dynamics` (its `.plant` names the compiled one)."""
    state = np.array(x, dtype=np.float64)
    work = np.empty((5, state.shape[0]))
    physics.rk4_step(deriv.plant, state, dt, pack_inputs(inputs, rho), params.packed(), work)
    return state.tolist()
