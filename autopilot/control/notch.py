"""A notch that follows the spin: the position loop's once-per-turn ripple, filtered rather than fought.

A vehicle that spins (relaxed hover, DESIGN §11) carries body-fixed forces — the stuck tail's side force
f3 sinα — round with it: in the world frame they are a disturbance at the spin frequency, a circle of
millimetres. Fed back through the velocity loop, the position loop answers it with a thrust direction
that turns at the spin rate, which the attitude loop cannot follow through 30 ms of motor lag. A notch
at the measured spin rate on the horizontal acceleration demand takes that ripple out and leaves the
slow position loop alone (the prototype of DESIGN §11; uzh-rpg's fault_tolerant_control does the same).
"""
from __future__ import annotations

import math

from ..jit import njit

SPIN_NOTCH_MIN_RAD_S = 3.0  # below this the notch is off (a healthy vehicle turning, not spinning)
NOTCH_Q = 1.0  # quality factor: the notch is as wide as its centre frequency
# The state: on (1.0) or off (0.0), then per channel x[n−1], x[n−2], y[n−1], y[n−2].
NOTCH_OFF = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True)
def spin_notch(x: float, y: float, rate_rad_s: float, dt_s: float, state: tuple):
    """A second-order notch (RBJ biquad, direct form I) on two channels, its centre at `rate_rad_s` (rad/s,
    the spin) every step; passed through below SPIN_NOTCH_MIN_RAD_S or at or beyond the Nyquist rate. The
    filter starts from the input held (no step when it switches on). Returns (x, y filtered, the new state)."""
    rate = abs(rate_rad_s)
    w0 = rate * dt_s
    if not (math.isfinite(rate) and SPIN_NOTCH_MIN_RAD_S <= rate and w0 < 0.9 * math.pi) or dt_s <= 0.0:
        return x, y, NOTCH_OFF
    if state[0] == 0.0:
        state = (1.0, x, x, x, x, y, y, y, y)
    alpha = math.sin(w0) / (2.0 * NOTCH_Q)
    cos_w0 = math.cos(w0)
    a0 = 1.0 + alpha
    b0, b1, b2 = 1.0 / a0, -2.0 * cos_w0 / a0, 1.0 / a0
    a1, a2 = -2.0 * cos_w0 / a0, (1.0 - alpha) / a0
    out_x = b0 * x + b1 * state[1] + b2 * state[2] - a1 * state[3] - a2 * state[4]
    if not math.isfinite(out_x):
        out_x = x
    out_y = b0 * y + b1 * state[5] + b2 * state[6] - a1 * state[7] - a2 * state[8]
    if not math.isfinite(out_y):
        out_y = y
    return out_x, out_y, (1.0, x, state[1], out_x, state[3], y, state[5], out_y, state[7])
