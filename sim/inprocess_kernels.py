"""The in-process attitude loop's steps, many in one compiled call (issue 12).

`sim.inprocess.closed_loop` runs a law on a World one 2 ms step at a time: the measurement (the plant's own
attitude and rates, or the IMU's sample through the Mahony filter), the law's step kernel, the plant's period
(`physics.physics_step`) and a row of the trace. Each of those is compiled already; what is left per step
is the Python between them (~5 µs of math in ~10 µs). Between the events that need Python — a set-point
that changes, a fault that acts within a period, the end of the IMU's block of normals — the steps run here,
hundreds in one call, through the same kernels in the same order on the same state, so the trace is the
same bit for bit (tested). What each period draws (ρ, the IMU's normals) is drawn in Python before the
call, as each period would draw it (`World.periods_ahead`).

One kernel per law, each taking the law's own arguments as its `answer_args` gives them (as
`autopilot.answer_kernels`), and returning the law's state after the steps for its `take_state`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from autopilot import estimator_kernels
from autopilot.control import compiled as control_compiled
from autopilot.control.compiled import wrap_pi
from autopilot.control.ftc import PaperFtc, WlsFtc, paper_ftc_step, wls_ftc_step
from autopilot.control.relaxed import RelaxedFtc, relaxed_step
from autopilot.control.smc import SmcBaseline, smc_step
from autopilot.estimator_kernels import mahony_update
from autopilot.jit import njit
from autopilot.kernel_cache import cache_dir_of, drop_stale_cache
from autopilot.kernel_call import DirectCall

from . import physics

HERE = Path(__file__).resolve()
SOURCES = (HERE, Path(physics.__file__), Path(estimator_kernels.__file__),
           *control_compiled.KERNEL_SOURCES)  # every file whose code is compiled into these kernels


def _here() -> None:
    """A function of this file, for `cache_dir_of`."""


drop_stale_cache(cache_dir_of(_here), HERE.stem, SOURCES)  # before the first @njit below loads anything

ZERO3 = (0.0, 0.0, 0.0)
TRACE_COLUMNS = 17  # `closed_loop`'s row: t, η (3), η_d (3), f (3), α_cmd, α, λ̂ (2), s (3)


@njit(cache=True)
def _measure(world, draws, imu, mahony, k):
    """(η, ω, q) the law sees in the k-th step: the plant's own attitude and rates (q None) when `mahony` is
    empty, else the Mahony filter (`MahonyEstimator.update`) on the IMU's sample of the period."""
    plant, buf, _, _, p, rotors, dt = world
    _, wind, z, row = draws
    x = buf[physics.B_STATE:]
    if mahony.shape[0] == 0:
        return (x[0], x[1], x[2]), (x[3], x[4], x[5]), None
    noise, ring, calls = imu
    gyro, accel, mag = physics.imu_delivered(plant, buf, p, rotors, wind[0], wind[1], wind[2], z, row + k, noise,
                                             ring, calls)
    return mahony_update(mahony, gyro, accel, mag, dt, ZERO3, 1.0)


@njit(cache=True)
def _period(world, draws, trace, at, k, t_s, eta_d, forces, tilt, lambda_hat, s, limit):
    """The k-th step's period on the law's forces and tilt (ρ held, no wind: an ideal or stand plant), its row
    trace[at + k] as `closed_loop` writes it; whether an axis's error left ±limit."""
    plant, buf, battery, rows, p, rotors, dt = world
    rho = draws[0]
    physics.physics_step(plant, buf, battery, rows, p, rotors, forces[0], forces[1], forces[2], tilt, dt, 0,
                         rows.shape[0], rho[k, 0], rho[k, 1], rho[k, 2], 0.0, 0.0, 0.0)
    x = buf[physics.B_STATE:]
    r = trace[at + k]
    r[0] = t_s
    for i in range(3):
        r[1 + i], r[4 + i], r[7 + i], r[14 + i] = x[i], eta_d[i], forces[i], s[i]
    r[10], r[11], r[12], r[13] = tilt, buf[physics.B_SERVO], lambda_hat[0], lambda_hat[1]
    diverged = False
    for i in range(3):
        diverged = diverged or abs(wrap_pi(x[i] - eta_d[i])) > limit
    return diverged


@njit(cache=True)
def _kept(finite, new_state, state, forces, tilt, s):
    """A step's state and output as the Python path keeps them (the laws' `take`): the law's when finite, else
    the state before it and idle motors (`safe_output`)."""
    if finite:
        return new_state, forces, tilt, s
    return state, ZERO3, 0.0, ZERO3


# Each runs `count` steps from the world's step `steps` (its times (steps + k + 1) dt after the k-th, as
# `World.end_period` counts them) on a set-point that holds over them, and returns (the steps run, whether
# the last of them left an error beyond ±limit (then it stopped), the Mahony filter's last quaternion (None:
# not read or not initialised), the law's state).

@njit(cache=True)
def paper_ftc_steps(count, steps, world, draws, imu, mahony, trace, at, limit, eta_d, eta_dot_d, eta_ddot_d,
                    integral_e, lambda_hat, inertia, gains, sigmas, bounds, geometry):
    dt = world[6]
    q = None
    for k in range(count):
        eta, omega, q = _measure(world, draws, imu, mahony, k)
        forces, tilt, _, s, _, new_lambda, integral, finite = paper_ftc_step(
            eta, omega, eta_d, eta_dot_d, eta_ddot_d, integral_e, lambda_hat, dt, inertia, gains, sigmas, bounds,
            geometry)
        used = lambda_hat  # the output reports the λ̂ the step ran on
        (integral_e, lambda_hat), forces, tilt, s = _kept(finite, (integral, new_lambda), (integral_e, lambda_hat),
                                                          forces, tilt, s)
        if _period(world, draws, trace, at, k, (steps + k + 1) * dt, eta_d, forces, tilt, used, s, limit):
            return k + 1, True, q, (integral_e, lambda_hat)
    return count, False, q, (integral_e, lambda_hat)


@njit(cache=True)
def smc_steps(count, steps, world, draws, imu, mahony, trace, at, limit, eta_d, eta_dot_d, eta_ddot_d, thrust_n,
              inertia, gains, geometry):
    dt = world[6]
    q = None
    for k in range(count):
        eta, omega, q = _measure(world, draws, imu, mahony, k)
        forces, tilt, _, s, finite = smc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, thrust_n, inertia, gains,
                                              geometry)
        _, forces, tilt, s = _kept(finite, (), (), forces, tilt, s)
        if _period(world, draws, trace, at, k, (steps + k + 1) * dt, eta_d, forces, tilt, (0.0, 0.0), s, limit):
            return k + 1, True, q, ()
    return count, False, q, ()


@njit(cache=True)
def wls_ftc_steps(count, steps, world, draws, imu, mahony, trace, at, limit, eta_d, eta_dot_d, eta_ddot_d,
                  thrust_n, integral_e, inertia, gains, alloc):
    dt = world[6]
    q = None
    for k in range(count):
        eta, omega, q = _measure(world, draws, imu, mahony, k)
        forces, tilt, _, s, _, integral, finite = wls_ftc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, thrust_n,
                                                               integral_e, dt, inertia, gains, alloc)
        integral_e, forces, tilt, s = _kept(finite, integral, integral_e, forces, tilt, s)
        if _period(world, draws, trace, at, k, (steps + k + 1) * dt, eta_d, forces, tilt, (0.0, 0.0), s, limit):
            return k + 1, True, q, integral_e
    return count, False, q, integral_e


@njit(cache=True)
def relaxed_steps(count, steps, world, draws, imu, mahony, trace, at, limit, eta_d, eta_dot_d, eta_ddot_d, n_d,
                  n_dot_d, thrust_n, state, inertia, gains, knobs, alloc):
    dt = world[6]
    q = None
    for k in range(count):
        eta, omega, q = _measure(world, draws, imu, mahony, k)
        forces, tilt, _, s, _, new_state, finite = relaxed_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, n_d,
                                                                n_dot_d, thrust_n, state, dt, inertia, gains, knobs,
                                                                alloc)
        state, forces, tilt, s = _kept(finite, new_state, state, forces, tilt, s)
        if _period(world, draws, trace, at, k, (steps + k + 1) * dt, eta_d, forces, tilt, (0.0, 0.0), s, limit):
            return k + 1, True, q, state
    return count, False, q, state


# by the law's own class: a subclass (another `step`) takes the Python path
STEPS = {PaperFtc: DirectCall(paper_ftc_steps), SmcBaseline: DirectCall(smc_steps),
         WlsFtc: DirectCall(wls_ftc_steps), RelaxedFtc: DirectCall(relaxed_steps)}
NO_MAHONY = np.zeros(0)  # the kernels' `mahony` when the law sees the plant's own attitude


def warm_up() -> None:
    """Compile (or load) every law's kernel with the types `closed_loop` passes (`./run` does it at install):
    a call of no steps changes nothing."""
    from autopilot.control import WARM_UP_AIRFRAMES, AttitudeSetpoint, load_profile, make_controller

    from .world import World, WorldConfig

    trace = np.zeros((1, TRACE_COLUMNS))
    for name, airframe in WARM_UP_AIRFRAMES.items():
        profile = load_profile(airframe)
        law = make_controller(name, profile)
        _, world, draws, imu = World(profile.airframe, WorldConfig(plant="stand")).periods_ahead(1, False)
        STEPS[type(law)].call(0, 0, world, draws, imu, NO_MAHONY, trace, 0, math.inf,
                              *law.answer_args(AttitudeSetpoint()))
