"""Sim and controller in one process, no sockets: for tests, sweeps and the speed benchmark.

The controller sees only (η, ω) — true or from an estimator callback — never the fault state.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Callable

import numpy as np

from autopilot.control.model import wrap_pi
from autopilot.control.setpoint import AttitudeSetpoint

from .inprocess_kernels import NO_MAHONY, STEPS, TRACE_COLUMNS
from .world import PERIODS_AHEAD_MAX, World


@dataclass
class Trace:
    t_s: np.ndarray
    eta_deg: np.ndarray  # true attitude
    eta_d_deg: np.ndarray
    forces_n: np.ndarray
    tilt_cmd_deg: np.ndarray
    servo_deg: np.ndarray
    lambda_hat: np.ndarray
    sliding: np.ndarray
    diverged_at_s: float | None

    def error_deg(self) -> np.ndarray:
        """η − η_d with every axis wrapped to ±180°."""
        return (self.eta_deg - self.eta_d_deg + 180.0) % 360.0 - 180.0

    def window(self, t0: float, t1: float = np.inf) -> np.ndarray:
        return (self.t_s >= t0) & (self.t_s < t1)


class MahonyMeasure:
    """`closed_loop`'s `measure` for the autopilot's default attitude filter: a Mahony filter on the world's
    IMU readings, one update per step."""

    def __init__(self):
        from autopilot.estimator import MahonyEstimator

        self.estimator = MahonyEstimator()

    def __call__(self, world: World) -> tuple:
        r = world.read_sensors()
        return self.estimator.update(r.gyro, r.accel, r.mag, world.config.dt_s)


def mahony_measure() -> MahonyMeasure:
    return MahonyMeasure()


def closed_loop(world: World, controller, setpoint: Callable[[float], AttitudeSetpoint], duration_s: float,
                diverge_deg: float = 60.0, measure: Callable[[World], tuple] | None = None,
                compiled: bool = True) -> Trace:
    """Run `controller` on `world` for `duration_s`; stops early when an angle error leaves ±diverge_deg.

    `setpoint` is a function of time: it is asked ahead, or tells with `setpoint.holds_until(t)` the first time
    after t at which it may give another object (`Scenario.setpoint_holds_until`). With `compiled`, runs of steps
    go to one compiled call each (`sim.inprocess_kernels`: the same trace, bit for bit) where they can: one of the
    four laws (its own class), on the ideal or stand plant, measured by the truth (`measure` None) or a
    `MahonyMeasure`, for as long as `setpoint` gives the same object. After a divergence found there, ρ and the
    IMU's normals are drawn up to the end of that call's steps."""
    dt = world.config.dt_s
    n = int(round(duration_s / dt))
    trace = np.empty((n, TRACE_COLUMNS))
    row = struct.Struct(f"{TRACE_COLUMNS}d")  # packed into the trace: no per-step object for the garbage collector
    rows = memoryview(trace).cast("B")
    recorded = 0
    diverged = None
    limit = math.radians(diverge_deg)
    check = math.isfinite(limit)
    mahony = measure.estimator.state_array if type(measure) is MahonyMeasure else NO_MAHONY
    compiled = compiled and world.config.plant != "free" and (measure is None or type(measure) is MahonyMeasure)
    kernel = STEPS.get(type(controller)) if compiled else None
    sp = setpoint(world.t_s)
    true_eta = world.eta()
    while recorded < n:
        if kernel is not None:
            ran, diverged_there = _compiled_steps(kernel, world, controller, setpoint, sp, measure, mahony, trace,
                                                  recorded, limit)
            if ran:
                recorded += ran
                true_eta = world.eta()
                if diverged_there:
                    diverged = world.t_s
                    break
                continue
        eta, omega = measure(world) if measure else (true_eta, world.omega())
        out = controller.step(eta, omega, sp, dt)
        world.step(out.forces_n, out.tilt_cmd_rad)
        true_eta = world.eta()
        sp = setpoint(world.t_s)  # recorded beside the state it is compared with, and the next step's
        eta_d = sp.eta_rad
        row.pack_into(rows, recorded * row.size, world.t_s, *true_eta, *eta_d, *out.forces_n, out.tilt_cmd_rad,
                      world.servo_rad, *out.lambda_hat, *out.sliding)
        recorded += 1
        if check and _beyond(true_eta, eta_d, limit):
            diverged = world.t_s
            break
    rows = trace[:recorded]
    deg = np.degrees
    return Trace(rows[:, 0], deg(rows[:, 1:4]), deg(rows[:, 4:7]), rows[:, 7:10], deg(rows[:, 10]),
                 deg(rows[:, 11]), rows[:, 12:14], rows[:, 14:17], diverged)


def _compiled_steps(kernel, world: World, controller, setpoint, sp: AttitudeSetpoint, measure, mahony: np.ndarray,
                    trace: np.ndarray, recorded: int, limit: float) -> tuple[int, bool]:
    """The coming steps whose set-point after them is still sp, as far as `World.periods_ahead` goes, in one
    call of the law's kernel, their rows from trace[recorded]: (the steps run, 0 when the next needs Python;
    whether the last of them diverged)."""
    if world.standing_rows() is None:  # a fault acts within the coming period: no need to look further
        return 0, False
    most, dt, steps = min(len(trace) - recorded, PERIODS_AHEAD_MAX), world.config.dt_s, world.steps
    holds_until = getattr(setpoint, "holds_until", None)
    if holds_until is None:
        count = 0
        while count < most and setpoint((steps + count + 1) * dt) is sp:
            count += 1
    else:  # the steps whose time after them is before the set-point's next change
        end, count = holds_until(world.t_s), 0
        while count < most and (steps + count + 1) * dt < end:
            count += 1
    ahead = world.periods_ahead(count, measure is not None) if count else None
    if ahead is None:
        return 0, False
    count, world_args, draws, imu = ahead
    ran, diverged, q, state = kernel.call(count, world.steps, world_args, draws, imu, mahony, trace, recorded, limit,
                                          *controller.answer_args(sp))
    world.end_periods(ran)
    controller.take_state(state)
    if measure is not None:
        measure.estimator.updated(q)
    return ran, diverged


def _beyond(eta, eta_d, limit: float) -> bool:
    """Whether an axis's error (wrapped) is beyond ±limit."""
    return (abs(wrap_pi(eta[0] - eta_d[0])) > limit or abs(wrap_pi(eta[1] - eta_d[1])) > limit
            or abs(wrap_pi(eta[2] - eta_d[2])) > limit)
