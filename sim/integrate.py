"""Classical fourth-order Runge–Kutta on lists of floats."""
from __future__ import annotations


def rk4_step(deriv, x, dt, *args):
    """One RK4 step of x' = deriv(x, *args) with the inputs held constant over dt."""
    k1 = deriv(x, *args)
    h = 0.5 * dt
    k2 = deriv([xi + h * ki for xi, ki in zip(x, k1)], *args)
    k3 = deriv([xi + h * ki for xi, ki in zip(x, k2)], *args)
    k4 = deriv([xi + dt * ki for xi, ki in zip(x, k3)], *args)
    s = dt / 6.0
    return [xi + s * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]
