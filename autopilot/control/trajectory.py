"""Jerk-limited set-points along straight legs, for the navigator (PX4 FlightTaskAuto's role).

A leg is the line start -> end. Its frame is (u along the leg, e1, e2 across it); each of the
three coordinates is a 1-D jerk-limited generator (`jerk_limited_step`): the along-track one goes to
the leg's length and stops, the two cross-track ones go to 0. A leg started from rest on its line
(or moving along it) has zero cross-track state, so the set-point stays exactly on the line; a leg
started while moving across it brings the cross-track motion smoothly to zero instead of jumping.
A leg that starts where the one being flown ends is queued: the current leg is flown to its end
point and the next starts from rest there, so the set-point follows a polyline exactly and never
cuts a corner (the acceptance radius only decides when the navigator plans the next leg). A landing
is queued the same way: the set-point first reaches the land point at its height and stops, then
descends (as PX4 flies to a land item before it descends), so it never overshoots the land point.

Each step applies a constant jerk over dt (exact integration), chosen as the largest of a few
candidates after which a maximal braking manoeuvre still stops at the target and the speed can
still be held at the cap: |jerk| ≤ J and |a| ≤ A by construction, the cap and the target within
one step's rounding.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..jit import njit

from ..kernel_call import DirectCall
from .live import LiveArgs
from .model import Vec3
from .position import PositionSetpoint

SNAP_M = 1e-4  # closer than this to the target and (almost) at rest: the set-point is the target
SNAP_M_S = 1e-3
CHAIN_M = 1e-3  # a new leg starting this close to the current leg's end is flown after it
LAND_AT_M = 0.05  # a set-point farther than this from the land point flies there before it descends


@dataclass
class TrajectoryLimits:
    """PX4 MPC_* auto-mode limits in SI units; the cruise speed is along the leg."""

    cruise_m_s: float = 5.0  # MPC_XY_CRUISE
    max_vel_up_m_s: float = 3.0  # MPC_Z_V_AUTO_UP
    max_vel_down_m_s: float = 1.5  # MPC_Z_V_AUTO_DN
    acc_xy_m_s2: float = 3.0  # MPC_ACC_HOR
    acc_up_m_s2: float = 4.0  # MPC_ACC_UP_MAX
    acc_down_m_s2: float = 3.0  # MPC_ACC_DOWN_MAX
    jerk_m_s3: float = 4.0  # MPC_JERK_AUTO
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED
    yaw_rate_max_deg_s: float = 45.0  # MPC_YAWRAUTO_MAX: the yaw set-point turns at most this fast
    land_alt1_m: float = 10.0  # MPC_LAND_ALT1: below this height the descent slows …
    land_alt2_m: float = 5.0  # MPC_LAND_ALT2: … to the land speed at this height
    land_alt3_m: float = 1.0  # MPC_LAND_ALT3: below this, the crawl speed to touchdown
    land_crawl_m_s: float = 0.3  # MPC_LAND_CRWL


def land_descent_speed(height_m: float, limits: TrajectoryLimits) -> float:
    """PX4's landing speed schedule by height above the ground: MPC_Z_V_AUTO_DN above ALT1, linear down to
    MPC_LAND_SPEED at ALT2, MPC_LAND_CRWL below ALT3. PX4 crawls only with a distance sensor; here the
    height is above home (the field is taken to be at home's altitude), and an unknown height (NaN)
    descends at the land speed."""
    return DESCENT_SPEED.call(float(height_m), *descent_args(limits))


def descent_args(limits: TrajectoryLimits) -> tuple[float, ...]:
    """`descent_speed`'s arguments after the height: the limits it reads, as floats."""
    return (float(limits.land_speed_m_s), float(limits.max_vel_down_m_s), float(limits.land_alt1_m),
            float(limits.land_alt2_m), float(limits.land_alt3_m), float(limits.land_crawl_m_s))


@njit(cache=True)
def descent_speed(height_m, land_speed_m_s, max_vel_down_m_s, alt1_m, alt2_m, alt3_m, crawl_m_s):
    """`land_descent_speed` on plain numbers (`descent_args`)."""
    land = min(land_speed_m_s, max_vel_down_m_s)
    if not math.isfinite(height_m):
        return land
    if height_m <= alt3_m:
        return min(land, crawl_m_s)
    fast = max(land, max_vel_down_m_s)
    if height_m >= alt1_m:
        return fast
    if height_m <= alt2_m or alt1_m <= alt2_m:
        return land
    k = (height_m - alt2_m) / (alt1_m - alt2_m)
    return land + k * (fast - land)


@njit(cache=True)
def braking_distance_rest(v: float, a_max: float, j_max: float) -> float:
    """Distance to stop from speed v ≥ 0 at zero acceleration: jerk −J, (hold −A), jerk +J."""
    if v <= a_max * a_max / j_max:
        return v * math.sqrt(v / j_max)  # triangular acceleration, peak √(J v) ≤ A
    return 0.5 * v * (v / a_max + a_max / j_max)


@njit(cache=True)
def stopping_distance(v: float, a: float, a_max: float, j_max: float) -> float:
    """Distance travelled until v = 0 under maximal braking from (v ≥ 0, a), |a| ≤ A."""
    if a > 0.0:  # first bring a to 0 (jerk −J), then brake from rest of acceleration
        t0 = a / j_max
        return v * t0 + 0.5 * a * t0 * t0 - j_max * t0 ** 3 / 6.0 + braking_distance_rest(
            v + a * a / (2.0 * j_max), a_max, j_max)
    shed = a * a / (2.0 * j_max)  # speed lost while a returns to 0 at jerk +J
    if v <= shed:  # braking too hard already: v reaches 0 even with jerk +J from now on
        t = (-a - math.sqrt(max(a * a - 2.0 * j_max * v, 0.0))) / j_max
        return v * t + 0.5 * a * t * t + j_max * t ** 3 / 6.0
    # (v, a) lies on the first ramp of the braking from rest at v + shed: subtract that ramp
    v0 = v + shed
    t = -a / j_max
    return braking_distance_rest(v0, a_max, j_max) - (v0 * t - j_max * t ** 3 / 6.0)


@njit(cache=True)
def _advance(p: float, v: float, a: float, j: float, dt: float) -> tuple[float, float, float]:
    return (p + v * dt + 0.5 * a * dt * dt + j * dt ** 3 / 6.0, v + a * dt + 0.5 * j * dt * dt, a + j * dt)


@njit(cache=True)
def _feasible(jt: float, stop_at: float, va: float, aa: float, v_max: float, a_max: float, j_max: float,
              dt: float) -> tuple[bool, bool]:
    """(speed cap holds, braking still stops within stop_at) after a step at jerk jt."""
    pt, vt, at = _advance(0.0, va, aa, jt, dt)
    cap_ok = vt + at * abs(at) / (2.0 * j_max) <= v_max + 1e-9  # the speed it settles at if a goes to 0 now
    at = max(-a_max, min(a_max, at))
    return cap_ok, vt <= 0.0 or stopping_distance(vt, at, a_max, j_max) <= stop_at - pt + 1e-9


@njit(cache=True)
def _choose(stop_at: float, hi: float, lo: float, va: float, aa: float, v_max: float, a_max: float, j_max: float,
            dt: float) -> tuple[float, bool]:
    """The largest feasible of: full jerk, hold a, bring a to 0 now (cruise), full braking."""
    candidates = [hi, lo, min(max(0.0, lo), hi), min(max(-aa / dt, lo), hi)]
    for i in range(1, 4):  # descending (the same value twice is tried twice, to the same effect)
        for k in range(i, 0, -1):
            if candidates[k] > candidates[k - 1]:
                candidates[k], candidates[k - 1] = candidates[k - 1], candidates[k]
    best, above, found = lo, math.nan, False
    for jt in candidates:
        cap_ok, stop_ok = _feasible(jt, stop_at, va, aa, v_max, a_max, j_max, dt)
        if cap_ok and stop_ok:
            best, found = jt, True
            break
        above = jt
    if not math.isnan(above) and abs(aa + best * dt) > 1e-12:
        for _ in range(12):  # bisect onto the boundary: no early braking, no creeping stop, no undershoot
            mid = 0.5 * (best + above)
            cap_ok, stop_ok = _feasible(mid, stop_at, va, aa, v_max, a_max, j_max, dt)
            if cap_ok and stop_ok:
                best = mid
            else:
                above = mid
    return best, found


@njit(cache=True)
def jerk_limited_step(p: float, v: float, a: float, target: float, v_max: float, a_max: float, j_max: float,
                      dt: float) -> tuple[float, float, float, float]:
    """One step of a 1-D point-to-point move to `target` that ends at rest: returns (p, v, a, jerk)."""
    d = target - p
    if abs(d) <= SNAP_M and abs(v) <= SNAP_M_S and abs(a) <= j_max * dt:  # the last step keeps |jerk| ≤ J
        return target, 0.0, 0.0, 0.0
    sign = 1.0 if d > 0.0 or (d == 0.0 and v >= 0.0) else -1.0  # work toward +: d̃ = |d|, ṽ = σv, ã = σa
    va, aa, dist = sign * v, sign * a, abs(d)
    moving_away = va < -SNAP_M_S  # past the target, or a target behind: come to rest first, then turn back
    if moving_away:
        sign, va, aa = -sign, -va, -aa
    stop_now = stopping_distance(va, max(-a_max, min(a_max, aa)), a_max, j_max) if va > 0.0 else 0.0
    if moving_away:
        dist = stop_now + 1e-6
    hi = min(j_max, max((a_max - aa) / dt, -j_max))  # keeps |a| ≤ A (or brings it back at −J)
    lo = max(-j_max, min((-a_max - aa) / dt, j_max))
    best, found = _choose(dist, hi, lo, va, aa, v_max, a_max, j_max, dt)
    if not found and stop_now > dist + SNAP_M:
        # Too fast to stop at the target (e.g. a new leg began mid-climb): stop at rest as soon as braking
        # allows, acceleration back to 0 as the speed reaches 0, and come back from there. Holding full
        # braking to v = 0 instead reverses at −A and overshoots the other way, again and again.
        best, _ = _choose(stop_now + 1e-6, hi, lo, va, aa, v_max, a_max, j_max, dt)
    jerk = sign * best
    p, v, a = _advance(p, v, a, jerk, dt)
    return p, v, a, jerk


@njit(cache=True)
def ieee_remainder(x, y):
    """`math.remainder` (the IEEE 754 remainder: x − n y, n the integer nearest x / y, ties to even), which Numba
    lacks: CPython's own algorithm, exact since fmod is."""
    if math.isfinite(x) and math.isfinite(y):
        if y == 0.0:
            return math.nan
        absx, absy = abs(x), abs(y)
        m = np.fmod(absx, absy)
        c = absy - m
        if m < c:
            r = m
        elif m > c:
            r = -c
        else:  # half-way: the even multiple
            r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
        return math.copysign(1.0, x) * r
    if math.isnan(x):
        return x
    if math.isnan(y):
        return y
    return math.nan if math.isinf(x) else x


@njit(cache=True)
def yaw_turn(yaw_rad, yaw_sp_rad, rate_max_deg_s, dt_s):
    """The yaw set-point one step on towards the asked yaw (NaN: keep) at the rate limit, and its rate."""
    if not math.isfinite(yaw_rad):
        return yaw_sp_rad, 0.0
    if not math.isfinite(yaw_sp_rad):
        return yaw_rad, 0.0
    error = ieee_remainder(yaw_rad - yaw_sp_rad, 2.0 * math.pi)
    step = max(0.0, math.radians(rate_max_deg_s)) * dt_s
    turn = max(-step, min(step, error))
    return ieee_remainder(yaw_sp_rad + turn, 2.0 * math.pi), turn / dt_s if dt_s > 0.0 else 0.0


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _distance(a: Vec3, b: Vec3) -> float:
    d = _sub(a, b)
    return math.sqrt(_dot(d, d))


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _leg_frame(direction: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """Unit u along `direction` (north if it is zero) and two unit vectors across it."""
    n = math.sqrt(_dot(direction, direction))
    u = (1.0, 0.0, 0.0) if n < 1e-9 else (direction[0] / n, direction[1] / n, direction[2] / n)
    seed = (0.0, 0.0, 1.0) if abs(u[2]) < 0.9 else (1.0, 0.0, 0.0)
    e1 = (u[1] * seed[2] - u[2] * seed[1], u[2] * seed[0] - u[0] * seed[2], u[0] * seed[1] - u[1] * seed[0])
    n1 = math.sqrt(_dot(e1, e1))
    e1 = (e1[0] / n1, e1[1] / n1, e1[2] / n1)
    e2 = (u[1] * e1[2] - u[2] * e1[1], u[2] * e1[0] - u[0] * e1[2], u[0] * e1[1] - u[1] * e1[0])
    return u, e1, e2


class Trajectory:
    """Set-point generator: straight legs, hold and land; `step(dt)` gives the next PositionSetpoint."""

    def __init__(self, limits: TrajectoryLimits | None = None, position_ned: Vec3 = (0.0, 0.0, 0.0),
                 yaw_rad: float = math.nan):
        self.limits = limits or TrajectoryLimits()
        self._limits = LiveArgs(lambda: (self._limit_args(), descent_args(self.limits)), self.limits)
        self.mode = "hold"
        self.speed_m_s = self.limits.cruise_m_s
        self.yaw_rad = yaw_rad  # the yaw asked for (NaN: keep); the set-point turns to it at the yaw-rate limit
        self.yaw_sp_rad = yaw_rad
        self._next: tuple | None = None  # ("leg", end, speed, yaw) or ("land", speed, at): after the current leg
        self._set_frame(position_ned, position_ned, position_ned, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    # --- state -------------------------------------------------------------------------------
    def position_ned(self) -> Vec3:
        return self._to_ned(self._p, self.origin, True)

    def velocity_ned(self) -> Vec3:
        return self._to_ned(self._v, self.origin, False)

    def acceleration_ned(self) -> Vec3:
        return self._to_ned(self._a, self.origin, False)

    @property
    def distance_to_go_m(self) -> float:
        if self.mode == "land":
            return math.inf
        return math.sqrt((self.length_m - self._p[0]) ** 2 + self._p[1] ** 2 + self._p[2] ** 2)

    @property
    def queued(self) -> bool:
        """Whether a leg or a landing waits for this leg's end (`step` starts it on arrival)."""
        return self._next is not None

    @property
    def arrived(self) -> bool:
        """At the end of the leg (or the hold point) and at rest; never while landing."""
        return self.mode != "land" and AT_LEG_END.call((self._p[0], self._p[1], self._p[2]),
                                                       (self._v[0], self._v[1], self._v[2]),
                                                       (self._a[0], self._a[1], self._a[2]), float(self.length_m))

    # --- commands ----------------------------------------------------------------------------
    def start_leg(self, end_ned: Vec3, speed_m_s: float | None = None, start_ned: Vec3 | None = None,
                  yaw_rad: float = math.nan) -> None:
        """Fly the line start -> end (start defaults to the current set-point) and stop at the end.
        The set-point carries on from its current position, velocity and acceleration; a leg that
        starts at the end of the leg being flown waits until that end is reached."""
        if (start_ned is not None and self.mode == "leg" and not self.arrived
                and _distance(start_ned, self.end_ned) <= CHAIN_M):
            self._next = ("leg", end_ned, speed_m_s, yaw_rad)
            return
        self._next = None
        if speed_m_s is not None:
            self.set_speed(speed_m_s)
        start = self.position_ned() if start_ned is None else start_ned
        self.mode, self.yaw_rad = "leg", yaw_rad
        self._set_frame(start, end_ned, self.position_ned(), self.velocity_ned(), self.acceleration_ned())

    def reset(self, position_ned: Vec3, velocity_ned: Vec3 = (0.0, 0.0, 0.0), yaw_rad: float = math.nan) -> None:
        """Start over from the vehicle's own state (arming, a switch into a position mode in flight):
        from its position and velocity, braking to a hold."""
        self.mode, self.yaw_rad, self.yaw_sp_rad, self._next = "hold", yaw_rad, yaw_rad, None
        self._set_frame(position_ned, position_ned, position_ned, velocity_ned, (0.0, 0.0, 0.0))
        if any(velocity_ned):
            self.hold()

    def set_speed(self, speed_m_s: float) -> None:
        """DO_CHANGE_SPEED: the new cruise speed along the leg, effective on the next step."""
        if math.isfinite(speed_m_s) and speed_m_s > 0.0:
            self.speed_m_s = speed_m_s
            if self._next is not None and self._next[0] == "leg":
                self._next = ("leg", self._next[1], speed_m_s, self._next[3])

    def hold(self) -> None:
        """Brake to rest (jerk-limited) along the current motion and hold where it stops."""
        p, v, acc = self.position_ned(), self.velocity_ned(), self.acceleration_ned()
        speed = math.sqrt(_dot(v, v))
        end = p
        if speed > 0.0:
            u = (v[0] / speed, v[1] / speed, v[2] / speed)
            a_max, j_max = axis_limits(u, *self._limit_args())[1:]
            along_a = max(-a_max, min(a_max, _dot(acc, u)))
            d = stopping_distance(float(speed), float(along_a), a_max, j_max)
            end = (p[0] + d * u[0], p[1] + d * u[1], p[2] + d * u[2])
        self.mode, self._next = "hold", None
        self._set_frame(p, end, p, v, acc)

    def land(self, speed_m_s: float | None = None, at_ned: Vec3 | None = None) -> None:
        """Descend at the land speed (vertical position not controlled), horizontally at `at_ned`'s north
        and east (the land point; default: where the set-point stops). A set-point still moving, or away
        from the land point, first flies there at its height and stops; the descent starts from rest."""
        if speed_m_s is not None and speed_m_s > 0.0:
            self.limits.land_speed_m_s = speed_m_s
        p = self.position_ned()
        if at_ned is None or not (math.isfinite(at_ned[0]) and math.isfinite(at_ned[1])):
            at_ned = None
        if self.mode != "land" and not self.arrived:
            to_its_end = self.mode == "leg" and at_ned is not None and math.hypot(
                at_ned[0] - self.end_ned[0], at_ned[1] - self.end_ned[1]) <= CHAIN_M
            if at_ned is None or to_its_end:
                if at_ned is None and self.mode == "leg":
                    self.hold()  # land where it stops; a leg to the land point is flown to its end
                self._next = ("land", speed_m_s, at_ned)
                return
        if at_ned is not None and math.hypot(at_ned[0] - p[0], at_ned[1] - p[1]) > LAND_AT_M:
            self.start_leg((at_ned[0], at_ned[1], p[2]))
            self._next = ("land", speed_m_s, at_ned)
            return
        if at_ned is not None:
            p = (at_ned[0], at_ned[1], p[2])
        self.mode, self._next = "land", None
        self._set_frame(p, (p[0], p[1], p[2] + 1.0), p, self.velocity_ned(), self.acceleration_ned())

    def step(self, dt_s: float, height_m: float = math.nan) -> PositionSetpoint:
        """`height_m`: above the ground, for the landing speed schedule (`land_descent_speed`)."""
        if self._next is not None and self.arrived:
            kind, *args = self._next
            if kind == "leg":
                end, speed, yaw = args
                self.start_leg(end, speed, self.end_ned, yaw)
            else:
                self.land(*args)
        land = self.mode == "land"
        limits, descent = self._limits.get()
        cruise = self.speed_m_s if not land else DESCENT_SPEED.call(float(height_m), *descent)
        target = self.length_m if not land else self._p[0] + 1e6
        p, v, a, position, velocity, acceleration, jerk = TRAJECTORY_STEP.call(
            (self._p[0], self._p[1], self._p[2]), (self._v[0], self._v[1], self._v[2]),
            (self._a[0], self._a[1], self._a[2]), float(target), (self.u, self.e1, self.e2), self.origin,
            float(cruise), float(self._scale), float(dt_s), land, *limits)
        self._p, self._v, self._a = list(p), list(v), list(a)
        yaw_rate = self._turn_yaw(dt_s)
        return PositionSetpoint(position, velocity, acceleration, self.yaw_sp_rad, jerk, yaw_rate)

    def kernel_args(self) -> tuple:
        """What `trajectory_step` and `yaw_turn` need for the coming steps, for a caller that runs them in compiled
        code (`sim.flight_kernels`): ((p, v, a) in the leg's frame and the yaw set-point, the leg's length, frame
        and origin, the cruise speed, the limits' scale, landing, a leg queued (`arrived` then needs Python), the
        asked yaw and the yaw-rate limit (°/s), the limits (`_limit_args`), the descent's (`descent_args`)).
        `take_kernel_state` keeps what the steps leave."""
        return (((self._p[0], self._p[1], self._p[2]), (self._v[0], self._v[1], self._v[2]),
                 (self._a[0], self._a[1], self._a[2]), float(self.yaw_sp_rad)), float(self.length_m),
                (self.u, self.e1, self.e2), self.origin, float(self.speed_m_s), float(self._scale), self.mode == "land",
                self._next is not None, float(self.yaw_rad), float(self.limits.yaw_rate_max_deg_s),
                *self._limits.get())

    def arrives_within(self, dt_s: float, steps: int) -> bool:
        """Whether `step` of `dt_s` would find the set-point `arrived` within the next `steps` steps (a leg's or a
        hold's steps follow from the generators alone), where a queued leg or landing starts (Python's)."""
        if self.mode == "land":
            return False
        return ARRIVES_WITHIN.call((self._p[0], self._p[1], self._p[2]), (self._v[0], self._v[1], self._v[2]),
                                   (self._a[0], self._a[1], self._a[2]), float(self.length_m),
                                   (self.u, self.e1, self.e2), self.origin, float(self.speed_m_s), float(self._scale),
                                   float(dt_s), int(steps), *self._limits.get()[0])

    def take_kernel_state(self, state: tuple) -> None:
        """(p, v, a) in the leg's frame and the yaw set-point after steps run in compiled code (`kernel_args`)."""
        p, v, a, self.yaw_sp_rad = state
        self._p, self._v, self._a = list(p), list(v), list(a)

    def _turn_yaw(self, dt_s: float) -> float:
        """Move the yaw set-point towards the asked yaw at MPC_YAWRAUTO_MAX; returns its rate."""
        self.yaw_sp_rad, rate = YAW_TURN.call(float(self.yaw_rad), float(self.yaw_sp_rad),
                                              float(self.limits.yaw_rate_max_deg_s), float(dt_s))
        return rate

    # --- frame -------------------------------------------------------------------------------
    def _set_frame(self, start: Vec3, end: Vec3, p: Vec3, v: Vec3, a: Vec3) -> None:
        self.origin, self.end_ned = tuple(map(float, start)), tuple(map(float, end))  # as the compiled step takes them
        delta = _sub(end, start)
        self.length_m = math.sqrt(_dot(delta, delta))
        self.u, self.e1, self.e2 = _leg_frame(delta)
        rel = _sub(p, start)
        self._p = [_dot(rel, self.u), _dot(rel, self.e1), _dot(rel, self.e2)]
        self._v = [_dot(v, self.u), _dot(v, self.e1), _dot(v, self.e2)]
        self._a = [_dot(a, self.u), _dot(a, self.e1), _dot(a, self.e2)]
        # Moving across the leg too: each axis gets 1/√3 of the limits, so the vector norms stay within
        # them. Decided once per leg — limits that shrink mid-brake make every stop overshoot (a hold that
        # started while climbing oscillated ±0.25 m for 20 s when this was re-decided each step).
        self._scale = 1.0 / math.sqrt(3.0) if any(self._p[1:] + self._v[1:] + self._a[1:]) else 1.0

    def _limit_args(self) -> tuple[float, ...]:
        """The limits `axis_limits` takes, as floats: up and down speed, up and down acceleration, horizontal
        acceleration, jerk."""
        lim = self.limits
        return (float(lim.max_vel_up_m_s), float(lim.max_vel_down_m_s), float(lim.acc_up_m_s2),
                float(lim.acc_down_m_s2), float(lim.acc_xy_m_s2), float(lim.jerk_m_s3))

    def _to_ned(self, x, origin: Vec3, is_point: bool) -> Vec3:
        return FRAME_TO_NED.call((float(x[0]), float(x[1]), float(x[2])), (self.u, self.e1, self.e2),
                                 origin if is_point else (0.0, 0.0, 0.0))


@njit(cache=True)
def axis_limits(u, max_vel_up, max_vel_down, acc_up, acc_down, acc_xy, jerk) -> tuple[float, float, float]:
    """Speed and acceleration caps along unit u so that its vertical part obeys the up/down limits."""
    h, z = math.hypot(u[0], u[1]), u[2]
    v_z = max_vel_up if z < 0.0 else max_vel_down  # NED: z < 0 climbs
    v_max = v_z / abs(z) if abs(z) > 1e-9 else math.inf
    a_z = min(acc_up, acc_down)
    a_max = min(acc_xy / h if h > 1e-9 else math.inf, a_z / abs(z) if abs(z) > 1e-9 else math.inf)
    return v_max, a_max, jerk


@njit(cache=True)
def _step_axes(p, v, a, target, frame, cruise, scale, dt_s, max_vel_up, max_vel_down, acc_up, acc_down, acc_xy,
               jerk_max):
    """One step of the three 1-D generators of the leg's frame: along it to `target`, across it to 0."""
    targets = (target, 0.0, 0.0)
    out = [(0.0, 0.0, 0.0, 0.0)] * 3
    for i in range(3):
        v_max, a_max, j_max = axis_limits(frame[i], max_vel_up, max_vel_down, acc_up, acc_down, acc_xy, jerk_max)
        out[i] = jerk_limited_step(p[i], v[i], a[i], targets[i], min(v_max, cruise), a_max * scale, j_max * scale,
                                   dt_s)
    return ((out[0][0], out[1][0], out[2][0]), (out[0][1], out[1][1], out[2][1]), (out[0][2], out[1][2], out[2][2]),
            (out[0][3], out[1][3], out[2][3]))


@njit(cache=True)
def _frame_to_ned(x, frame, origin):
    """Leg-frame coordinates x in NED, about `origin` (zeros for a vector)."""
    u, e1, e2 = frame
    return (origin[0] + x[0] * u[0] + x[1] * e1[0] + x[2] * e2[0],
            origin[1] + x[0] * u[1] + x[1] * e1[1] + x[2] * e2[1],
            origin[2] + x[0] * u[2] + x[1] * e1[2] + x[2] * e2[2])


@njit(cache=True)
def trajectory_step(p, v, a, target, frame, origin, cruise, scale, dt_s, land, max_vel_up, max_vel_down, acc_up,
                    acc_down, acc_xy, jerk_max):
    """`Trajectory.step`'s generators and their set-point in NED, but the yaw: (p, v, a in the leg's frame,
    position (NaN down while landing), velocity, acceleration, jerk)."""
    p, v, a, jerk = _step_axes(p, v, a, target, frame, cruise, scale, dt_s, max_vel_up, max_vel_down, acc_up, acc_down,
                               acc_xy, jerk_max)
    zero = (0.0, 0.0, 0.0)
    position = _frame_to_ned(p, frame, origin)
    if land:
        position = (position[0], position[1], math.nan)
    return p, v, a, position, _frame_to_ned(v, frame, zero), _frame_to_ned(a, frame, zero), _frame_to_ned(jerk, frame,
                                                                                                          zero)


@njit(cache=True)
def at_leg_end(p, v, a, length_m):
    """The generators at the leg's end (p = (length, 0, 0) in its frame) and at rest (`Trajectory.arrived`)."""
    return p[0] == length_m and p[1] == 0.0 and p[2] == 0.0 and v[0] == 0.0 and v[1] == 0.0 and v[2] == 0.0 \
        and a[0] == 0.0 and a[1] == 0.0 and a[2] == 0.0


@njit(cache=True)
def arrives_within(p, v, a, length_m, frame, origin, cruise, scale, dt_s, steps, max_vel_up, max_vel_down, acc_up,
                   acc_down, acc_xy, jerk_max):
    """Whether the generators are at the leg's end and at rest (`at_leg_end`) at the start of one of the next
    `steps` steps of a leg or hold (whose steps do not depend on the vehicle's state)."""
    for k in range(steps):
        if at_leg_end(p, v, a, length_m):
            return True
        if k < steps - 1:
            p, v, a = trajectory_step(p, v, a, length_m, frame, origin, cruise, scale, dt_s, False, max_vel_up,
                                      max_vel_down, acc_up, acc_down, acc_xy, jerk_max)[:3]
    return False


TRAJECTORY_STEP = DirectCall(trajectory_step)
ARRIVES_WITHIN = DirectCall(arrives_within)
AT_LEG_END = DirectCall(at_leg_end)
FRAME_TO_NED = DirectCall(_frame_to_ned)
DESCENT_SPEED = DirectCall(descent_speed)
YAW_TURN = DirectCall(yaw_turn)
