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
from dataclasses import dataclass, field

SPIN_NOTCH_MIN_RAD_S = 3.0  # below this the notch is off (a healthy vehicle turning, not spinning)


@dataclass
class SpinNotch:
    """A second-order notch (RBJ biquad, direct form I) per channel, centre frequency set every step."""

    q: float = 1.0  # quality factor: the notch is as wide as its centre frequency
    _x: list = field(default_factory=list)  # per channel (x[n−1], x[n−2], y[n−1], y[n−2])
    active: bool = False

    def reset(self) -> None:
        self._x, self.active = [], False

    def step(self, values, rate_rad_s: float, dt_s: float) -> tuple:
        """`values` filtered at `rate_rad_s` (rad/s, the spin); passed through below SPIN_NOTCH_MIN_RAD_S or
        at or beyond the Nyquist rate. The filter starts from the input held (no step when it switches on)."""
        rate = abs(rate_rad_s)
        w0 = rate * dt_s
        if not (math.isfinite(rate) and SPIN_NOTCH_MIN_RAD_S <= rate and w0 < 0.9 * math.pi) or dt_s <= 0.0:
            self.reset()
            return tuple(values)
        if not self.active or len(self._x) != len(values):
            self._x = [[v, v, v, v] for v in values]
            self.active = True
        alpha = math.sin(w0) / (2.0 * self.q)
        cos_w0 = math.cos(w0)
        a0 = 1.0 + alpha
        b0, b1, b2 = 1.0 / a0, -2.0 * cos_w0 / a0, 1.0 / a0
        a1, a2 = -2.0 * cos_w0 / a0, (1.0 - alpha) / a0
        out = []
        for v, s in zip(values, self._x):
            y = b0 * v + b1 * s[0] + b2 * s[1] - a1 * s[2] - a2 * s[3]
            if not math.isfinite(y):
                y = v
            s[1], s[0], s[3], s[2] = s[0], v, s[2], y
            out.append(y)
        return tuple(out)
