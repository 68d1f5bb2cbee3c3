"""Classical fourth-order Runge–Kutta on lists of floats."""
from __future__ import annotations


def rk4_step(deriv, x, dt, *args):
    """One RK4 step of x' = deriv(x, *args) with the inputs held constant over dt."""
    h = 0.5 * dt
    k1 = deriv(x, *args)
    k2 = deriv([a + h * b for a, b in zip(x, k1)], *args)
    k3 = deriv([a + h * b for a, b in zip(x, k2)], *args)
    k4 = deriv([a + dt * b for a, b in zip(x, k3)], *args)
    s = dt / 6.0
    return [a + s * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
