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

from .world import World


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


def mahony_measure() -> Callable[[World], tuple]:
    """`closed_loop`'s `measure` for the autopilot's default attitude filter: a Mahony filter on the world's
    IMU readings, one update per step."""
    from autopilot.estimator import MahonyEstimator

    estimator = MahonyEstimator()

    def measure(world: World) -> tuple:
        r = world.read_sensors()
        return estimator.update(r.gyro, r.accel, r.mag, world.config.dt_s)

    return measure


def closed_loop(world: World, controller, setpoint: Callable[[float], AttitudeSetpoint], duration_s: float,
                diverge_deg: float = 60.0, measure: Callable[[World], tuple] | None = None) -> Trace:
    """Run `controller` on `world` for `duration_s`; stops early when an angle error leaves ±diverge_deg."""
    dt = world.config.dt_s
    n = int(round(duration_s / dt))
    row = struct.Struct("17d")  # packed into one buffer: no per-step object for the garbage collector to track
    rows = bytearray(row.size * n)
    recorded = 0
    diverged = None
    limit = math.radians(diverge_deg)
    check = math.isfinite(limit)
    sp = setpoint(world.t_s)
    true_eta = world.eta()
    for _ in range(n):
        eta, omega = measure(world) if measure else (true_eta, world.omega())
        out = controller.step(eta, omega, sp, dt)
        world.step(out.forces_n, out.tilt_cmd_rad)
        true_eta = world.eta()
        sp = setpoint(world.t_s)  # recorded beside the state it is compared with, and the next step's
        eta_d = sp.eta_rad
        row.pack_into(rows, recorded, world.t_s, *true_eta, *eta_d, *out.forces_n, out.tilt_cmd_rad, world.servo_rad,
                      *out.lambda_hat, *out.sliding)
        recorded += row.size
        if check and (abs(wrap_pi(true_eta[0] - eta_d[0])) > limit or abs(wrap_pi(true_eta[1] - eta_d[1])) > limit
                      or abs(wrap_pi(true_eta[2] - eta_d[2])) > limit):
            diverged = world.t_s
            break
    rows = np.frombuffer(rows, dtype=np.float64, count=recorded // 8).reshape(-1, 17)
    deg = np.degrees
    return Trace(rows[:, 0], deg(rows[:, 1:4]), deg(rows[:, 4:7]), rows[:, 7:10], deg(rows[:, 10]),
                 deg(rows[:, 11]), rows[:, 12:14], rows[:, 14:17], diverged)
