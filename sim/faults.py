"""Actuator faults that live in the plant: the controller never sees this state.

Kinds: servo_stuck (at its position when it starts, or at a given angle), servo_drift
and servo_oscillation (time-varying, the paper's future work), motor_loss (thrust × factor)
and motor_off; gps_loss (no fix while active). Each has a start and an optional end in sim seconds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

KINDS = ("servo_stuck", "servo_drift", "servo_oscillation", "motor_loss", "motor_off", "gps_loss")
SERVO_KINDS = ("servo_stuck", "servo_drift", "servo_oscillation")
MOVING_SERVO_KINDS = ("servo_drift", "servo_oscillation")  # the held angle changes with time
MOTOR_KINDS = ("motor_loss", "motor_off")


@dataclass
class Fault:
    kind: str
    instance: int = 1
    start_s: float = 0.0
    end_s: float | None = None
    angle_deg: float | None = None  # servo faults: the stuck / centre angle (None = where it is)
    rate_deg_s: float = 0.0  # servo_drift
    amplitude_deg: float = 0.0  # servo_oscillation
    freq_hz: float = 0.0
    factor: float = 1.0  # motor_loss: remaining effectiveness 0..1
    _anchor_rad: float | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown fault kind '{self.kind}' (known: {', '.join(KINDS)})")
        if self.kind.startswith("motor") and self.instance not in (1, 2, 3):
            raise ValueError(f"motor instance must be 1..3, got {self.instance}")
        if self.kind.startswith("servo") and self.instance != 1:
            raise ValueError(f"servo instance must be 1 (the tail tilt), got {self.instance}")
        if not 0.0 <= self.factor <= 1.0:
            raise ValueError(f"motor_loss factor must be within 0..1, got {self.factor}")
        for name in ("start_s", "rate_deg_s", "amplitude_deg", "freq_hz", "angle_deg", "end_s"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{self.kind} {name} must be a finite number, got {value}")
        if self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"{self.kind} end_s ({self.end_s:g}) must be after start_s ({self.start_s:g})")

    def check_servo_range(self, tilt_max_deg: float) -> None:
        """A servo fault's angle must be one the servo can reach: the one range check every path uses."""
        if self.kind.startswith("servo") and self.angle_deg is not None:
            check_servo_angle(self.angle_deg, tilt_max_deg, f"{self.kind} angle_deg")

    def active(self, t_s: float) -> bool:
        return t_s >= self.start_s and (self.end_s is None or t_s < self.end_s)


def check_servo_angle(angle_deg: float, tilt_max_deg: float, what: str = "stuck angle") -> None:
    if not (math.isfinite(angle_deg) and abs(angle_deg) <= tilt_max_deg):
        raise ValueError(f"{what} {angle_deg:g}° is outside the servo range ±{tilt_max_deg:g}°")


class FaultSet:
    """The faults of one run: scheduled ones from the scenario and ones injected live."""

    def __init__(self, faults: list[Fault] | None = None):
        self.faults: list[Fault] = list(faults or [])
        self._steady = None  # (until, out, k_from, n): the one row `schedule` last wrote holds until `until`
        self.revision = 0  # counts `add` and `clear`: a caller's cached schedule is stale when it moved

    def add(self, fault: Fault) -> None:
        self.faults.append(fault)
        self.revision += 1

    def clear(self, t_s: float) -> None:
        """End every fault that is active or pending now."""
        for f in self.faults:
            if f.end_s is None or f.end_s > t_s:
                f.end_s = t_s
                if f.start_s > t_s:
                    f.start_s = t_s
        self.revision += 1

    def _servo_fault(self, t_s: float) -> Fault | None:
        """The servo fault in charge at t_s (the first active one)."""
        for f in self.faults:
            if f.kind in SERVO_KINDS and f.active(t_s):
                return f
        return None

    def servo_angle(self, t_s: float, servo_now_rad: float) -> float | None:
        """The angle a faulty servo is held at, or None while it follows its command. A fault without an
        angle takes the servo's position at its first call as its anchor."""
        f = self._servo_fault(t_s)
        if f is None:
            return None
        if f._anchor_rad is None:
            f._anchor_rad = servo_now_rad if f.angle_deg is None else math.radians(f.angle_deg)
        elapsed = t_s - f.start_s
        if f.kind == "servo_drift":
            return f._anchor_rad + math.radians(f.rate_deg_s) * elapsed
        if f.kind == "servo_oscillation":
            return f._anchor_rad + math.radians(f.amplitude_deg) * math.sin(2 * math.pi * f.freq_hz * elapsed)
        return f._anchor_rad

    def motor_factors(self, t_s: float) -> tuple[float, float, float]:
        """Each motor's remaining effectiveness at t_s: × factor per motor_loss, 0 while motor_off."""
        factors = [1.0, 1.0, 1.0]
        for f in self.faults:
            if f.kind in MOTOR_KINDS and f.active(t_s):
                i = f.instance - 1
                factors[i] = 0.0 if f.kind == "motor_off" else factors[i] * f.factor
        return factors[0], factors[1], factors[2]

    def motor_factor(self, index: int, t_s: float) -> float:
        return self.motor_factors(t_s)[index]

    def affects_actuators(self, t_first_s: float, t_last_s: float) -> bool:
        """Whether a motor or servo fault may be active at some time in [t_first_s, t_last_s]."""
        for f in self.faults:
            if f.kind != "gps_loss" and f.start_s <= t_last_s and (f.end_s is None or f.end_s > t_first_s):
                return True
        return False

    def quiet_until(self, t_last_s: float) -> float:
        """The next start of a motor or servo fault after t_last_s (inf: none): with none active up to
        t_last_s (`affects_actuators`), the healthy schedule stands for every sub-step before it."""
        return min((f.start_s for f in self.faults if f.kind != "gps_loss" and f.start_s > t_last_s),
                   default=math.inf)

    def standing_until(self, out, n: int) -> float:
        """Until when the rows `schedule` has just written into `out` for a whole period (sub-steps 0..n−1)
        stand for later periods, while the fault set is not changed (−inf: not at all, they move or a fault
        starts or ends within the period)."""
        steady = self._steady
        if steady is None or steady[1] is not out or steady[2] != 0 or steady[3] != n:
            return -math.inf
        return steady[0]

    def schedule(self, t0_s: float, dt_s: float, k_from: int, n: int, servo_now_rad: float, out) -> int:
        """Resolve the actuator faults at the sub-steps k_from..n−1 (at t0_s + k dt_s) into rows of `out`
        (`sim.physics.S_*`: motor factors, servo held, held angle) for the compiled step.

        Returns where the step has to pause: the first sub-step after k_from at which a servo fault without
        an angle starts, as its anchor is the servo's position there (n: nowhere). Rows are resolved one by
        one only while a fault starts or ends within the span or the held angle moves (drift, oscillation);
        otherwise one row serves the span, and `standing_until` says for how long."""
        t_first, t_last = t0_s + k_from * dt_s, t0_s + (n - 1) * dt_s
        constant = True
        for f in self.faults:
            if (t_first < f.start_s <= t_last or (f.end_s is not None and t_first < f.end_s <= t_last)
                    or (f.kind in MOVING_SERVO_KINDS and f.active(t_first))):
                constant = False
                break
        if constant:  # the same faults act all through the span, and hold still
            out[k_from:n] = self._row(t_first, servo_now_rad)
            events = [t for f in self.faults for t in (f.start_s, f.end_s) if t is not None and t > t_first]
            self._steady = (min(events, default=math.inf), out, k_from, n)
            return n
        self._steady = None
        for k in range(k_from, n):
            t = t0_s + k * dt_s
            if k > k_from:
                f = self._servo_fault(t)
                if f is not None and f._anchor_rad is None and f.angle_deg is None:
                    return k
            out[k] = self._row(t, servo_now_rad)
        return n

    def _row(self, t_s: float, servo_now_rad: float) -> tuple[float, float, float, float, float]:
        held = self.servo_angle(t_s, servo_now_rad)
        return (*self.motor_factors(t_s), 0.0 if held is None else 1.0, 0.0 if held is None else held)

    def gps_lost(self, t_s: float) -> bool:
        return any(f.kind == "gps_loss" and f.active(t_s) for f in self.faults)

    def describe(self, t_s: float) -> list[str]:
        return [f"{f.kind} #{f.instance}" for f in self.faults if f.active(t_s)]
