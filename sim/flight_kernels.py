"""The in-process flight's steps, many in one compiled call (issue 12): the whole flight stack on the free plant.

`gcs_tools.flight.fly_mission_inprocess` flies a `FlightStack` on a free-plant `World` one 2 ms step at a time.
Most of a step's work is compiled already — the IMU's sample (`physics.imu_delivered`), the attitude filter
(`mahony_update`), the law's step kernel, the position estimate's prediction (`predict_attitude`), the
set-point's feed-forward (`setpoint.feed_forward`), the plant's period (`physics.physics_step`) — and the
Python between those calls cost about three times their math. The flight stack's own Python (the commander
at 50 Hz, the trajectory and position loop at 100 Hz, a barometer or GPS sample, arming) has work on only
some steps. The steps between those run here, through the same kernels in the same order on the same state,
so the flight is the same bit for bit (tested); each period's GPS truth (`Gps.truth_ring`), touchdown and
100 Hz record are kept as the Python loop keeps them. What each period draws (ρ, the wind, the IMU's
normals) is drawn in Python before the call, as each period would draw it (`World.periods_ahead`).

A call's last step may be one whose outer loops need Python (`python_outer`): its attitude step, prediction
and period run here, and the caller runs `FlightStack.step_outer` for it after the call (the period does
not feed the flight stack, so that order changes nothing). One kernel per law, each taking the law's own
arguments as its `answer_args` gives them; each returns (the last step's law result as its step kernel
returns it, the law's state before that step, the set-point after the steps, the last step's IMU sample,
η and ω, the filter's quaternion (None: not initialised), the position estimate, the touchdowns and records
written).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from autopilot import estimator_kernels
from autopilot.control import compiled as control_compiled
from autopilot.control import setpoint
from autopilot.control.ftc import paper_ftc_step, wls_ftc_step
from autopilot.control.relaxed import relaxed_step
from autopilot.control.setpoint import feed_forward
from autopilot.control.smc import smc_step
from autopilot.estimator_kernels import mahony_update, predict_attitude, update_baro
from autopilot.jit import njit
from autopilot.kernel_cache import cache_dir_of, drop_stale_cache
from autopilot.kernel_call import DirectCall

from . import physics, sensors
from .sensors import baro_sample

HERE = Path(__file__).resolve()
# every file whose code is compiled into these kernels
SOURCES = (HERE, Path(physics.__file__), Path(sensors.__file__), Path(estimator_kernels.__file__),
           Path(setpoint.__file__), *control_compiled.KERNEL_SOURCES)


def _here() -> None:
    """A function of this file, for `cache_dir_of`."""


drop_stale_cache(cache_dir_of(_here), HERE.stem, SOURCES)  # before the first @njit below loads anything

ZERO3 = (0.0, 0.0, 0.0)
# a record row, every `record_every`-th period as the loop writes it before it converts it (`gcs_tools.flight`)
R_TIME = 0
R_POSITION = 1  # 3, the plant's, m NED
R_QUATERNION = 4  # 4, the plant's
R_ETA_D = 8  # 3, the attitude set-point's η
R_BODY_Z_D = 11  # 3, its thrust direction
R_ESTIMATE = 14  # 3, the flight stack's position estimate, m NED about its own origin
R_FORCES = 17  # 3, the forces commanded, N
R_TILT_CMD = 20  # rad
R_SERVO = 21  # rad, the servo's angle
R_SIZE = 22


@njit(cache=True)
def _sense(world, draws, imu, stack, k):
    """The k-th step's IMU sample (`World.read_sensors`: the wind of the period before) and the attitude filter
    on it (`FlightStack.step`'s estimate): (gyro, accel, mag, η, ω, q)."""
    plant, buf, _, _, p, rotors, dt = world
    _, wind, z, row = draws
    noise, ring, calls = imu
    mahony, accel_ned, weight = stack[0], stack[1], stack[2]
    gyro, accel, mag = physics.imu_delivered(plant, buf, p, rotors, wind[k, 0], wind[k, 1], wind[k, 2], z, row + k,
                                             noise, ring, calls)
    eta, omega, q = mahony_update(mahony, gyro, accel, mag, dt, accel_ned, weight)
    return gyro, accel, mag, eta, omega, q


@njit(cache=True)
def _predict(stack, q, accel, dt, position, velocity):
    """`FlightStack.step_outer`'s position prediction on the filter's attitude, once it has one."""
    if q is None:
        return position, velocity
    _, buf, gravity, accel_noise, bias_noise, offset_noise = stack[3]
    return predict_attitude(buf, q, accel, gravity, dt, accel_noise, bias_noise, offset_noise)


@njit(cache=True)
def _period(world, draws, gps, k, forces, tilt, touchdowns, touched):
    """The k-th step's period on the commands (`World.step`: ρ and the wind held), its GPS truth recorded
    (`World.end_period`), a touchdown taken as the loop takes it; the touchdowns taken so far."""
    plant, buf, battery, rows, p, rotors, dt = world
    rho, wind = draws[0], draws[1]
    physics.physics_step(plant, buf, battery, rows, p, rotors, forces[0], forces[1], forces[2], tilt, dt, 0,
                         rows.shape[0], rho[k, 0], rho[k, 1], rho[k, 2], wind[k + 1, 0], wind[k + 1, 1],
                         wind[k + 1, 2])
    x = buf[physics.B_STATE:]
    truth_ring, truth_count = gps
    at = truth_count[0] % truth_ring.shape[0]
    for i in range(6):  # position, velocity: `Gps.record`
        truth_ring[at, i] = x[i]
    truth_count[0] += 1
    if buf[physics.B_UNREPORTED] != 0.0:  # `World.take_touchdown`
        buf[physics.B_UNREPORTED] = 0.0
        touchdowns[touched] = buf[physics.B_TOUCHDOWN]
        touched += 1
    return touched


@njit(cache=True)
def _record(log, recorded, t_s, buf, eta_d, n_d, position, forces, tilt):
    """A record row (R_*) of the period just ended."""
    r = log[recorded]
    x = buf[physics.B_STATE:]
    r[R_TIME] = t_s
    for i in range(3):
        r[R_POSITION + i], r[R_ETA_D + i], r[R_BODY_Z_D + i] = x[i], eta_d[i], n_d[i]
        r[R_ESTIMATE + i], r[R_FORCES + i] = position[i], forces[i]
    for i in range(4):
        r[R_QUATERNION + i] = x[6 + i]
    r[R_TILT_CMD], r[R_SERVO] = tilt, buf[physics.B_SERVO]
    return recorded + 1


@njit(cache=True)
def _outer(count, steps, world, draws, gps, stack, baro, out, k, q, accel, position, velocity, eta_d, eta_dot_d, n_d,
           n_dot_d, forces, tilt, touched, recorded):
    """The rest of the k-th step after the law (`forces`, `tilt`: zeros when it did not run or gave no finite
    output): the barometer's sample when it is fresh (`World.read_baro`), the prediction and the barometer's
    fusion (`FlightStack.step_outer`, unless its outer loops are Python's), the feed-forward (likewise), the
    period, the touchdown and the record; (position, velocity, η_d, n_d, touched, recorded)."""
    dt = world[6]
    moves, python_outer, record_every = stack[5], stack[6], stack[7]
    touchdowns, log, baro_out = out
    python = python_outer and k == count - 1
    position, velocity = _predict(stack, q, accel, dt, position, velocity)
    at, home_alt_m, sigma_hpa, sigma_c, z_pressure, z_temperature, prm = baro
    if k == at:
        buf = world[1]
        reading = baro_sample(home_alt_m - buf[physics.B_STATE + 2], sigma_hpa, sigma_c, z_pressure, z_temperature)
        for i in range(3):
            baro_out[i] = reading[i]
        if not python:
            _, position, velocity = update_baro(stack[3][1], prm, (steps + k) * dt, reading[1])
    if moves and not python:
        eta_d, n_d = feed_forward(eta_d, eta_dot_d, n_d, n_dot_d, dt)
    touched = _period(world, draws, gps, k, forces, tilt, touchdowns, touched)
    now = steps + k + 1
    if now % record_every == 0 and not python:
        recorded = _record(log, recorded, now * dt, world[1], eta_d, n_d, position, forces, tilt)
    return position, velocity, eta_d, n_d, touched, recorded


# Each runs `count` steps from the world's step `steps`. `stack`: (the Mahony state, the GPS acceleration it
# compensates, its accelerometer weight, the position estimate's `prediction_args`, armed (the law runs),
# the set-point moves at its feed-forward rates, the last step's outer loops are Python's, the record's
# period in steps, the position estimate and velocity now, the set-point's thrust direction and its rate);
# `baro`: (the step of a fresh barometer sample, −1 none, the home's altitude AMSL, `baro_sample`'s σ and
# normals, the position estimate's `baro_args`); `out`: (touchdowns, records, a row each; the sample).

@njit(cache=True)
def paper_ftc_flight(count, steps, world, draws, imu, gps, stack, baro, out, eta_d, eta_dot_d, eta_ddot_d, integral_e,
                     lambda_hat, inertia, gains, sigmas, bounds, geometry):
    dt = world[6]
    n_d, n_dot_d = stack[10], stack[11]
    position, velocity = stack[8], stack[9]
    gyro = accel = mag = eta = omega = ZERO3
    q = None
    touched = recorded = 0
    before = (integral_e, lambda_hat)
    result = (ZERO3, 0.0, ZERO3, ZERO3, ZERO3, lambda_hat, integral_e, False)
    for k in range(count):
        gyro, accel, mag, eta, omega, q = _sense(world, draws, imu, stack, k)
        forces, tilt = ZERO3, 0.0
        before = (integral_e, lambda_hat)
        if stack[4]:
            result = paper_ftc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, integral_e, lambda_hat, dt, inertia,
                                    gains, sigmas, bounds, geometry)
            if result[-1]:
                forces, tilt, lambda_hat, integral_e = result[0], result[1], result[5], result[6]
        position, velocity, eta_d, n_d, touched, recorded = _outer(
            count, steps, world, draws, gps, stack, baro, out, k, q, accel, position, velocity, eta_d, eta_dot_d, n_d,
            n_dot_d, forces, tilt, touched, recorded)
    return (result, before, eta_d, n_d, (gyro, accel, mag), eta, omega, q, position, velocity, touched, recorded)


@njit(cache=True)
def smc_flight(count, steps, world, draws, imu, gps, stack, baro, out, eta_d, eta_dot_d, eta_ddot_d, thrust_n, inertia,
               gains, geometry):
    n_d, n_dot_d = stack[10], stack[11]
    position, velocity = stack[8], stack[9]
    gyro = accel = mag = eta = omega = ZERO3
    q = None
    touched = recorded = 0
    result = (ZERO3, 0.0, ZERO3, ZERO3, False)
    for k in range(count):
        gyro, accel, mag, eta, omega, q = _sense(world, draws, imu, stack, k)
        forces, tilt = ZERO3, 0.0
        if stack[4]:
            result = smc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, thrust_n, inertia, gains, geometry)
            if result[-1]:
                forces, tilt = result[0], result[1]
        position, velocity, eta_d, n_d, touched, recorded = _outer(
            count, steps, world, draws, gps, stack, baro, out, k, q, accel, position, velocity, eta_d, eta_dot_d, n_d,
            n_dot_d, forces, tilt, touched, recorded)
    return (result, (), eta_d, n_d, (gyro, accel, mag), eta, omega, q, position, velocity, touched, recorded)


@njit(cache=True)
def wls_ftc_flight(count, steps, world, draws, imu, gps, stack, baro, out, eta_d, eta_dot_d, eta_ddot_d, thrust_n,
                   integral_e, inertia, gains, alloc):
    dt = world[6]
    n_d, n_dot_d = stack[10], stack[11]
    position, velocity = stack[8], stack[9]
    gyro = accel = mag = eta = omega = ZERO3
    q = None
    touched = recorded = 0
    before = integral_e
    result = (ZERO3, 0.0, ZERO3, ZERO3, ZERO3, integral_e, False)
    for k in range(count):
        gyro, accel, mag, eta, omega, q = _sense(world, draws, imu, stack, k)
        forces, tilt = ZERO3, 0.0
        before = integral_e
        if stack[4]:
            result = wls_ftc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, thrust_n, integral_e, dt, inertia, gains,
                                  alloc)
            if result[-1]:
                forces, tilt, integral_e = result[0], result[1], result[5]
        position, velocity, eta_d, n_d, touched, recorded = _outer(
            count, steps, world, draws, gps, stack, baro, out, k, q, accel, position, velocity, eta_d, eta_dot_d, n_d,
            n_dot_d, forces, tilt, touched, recorded)
    return (result, before, eta_d, n_d, (gyro, accel, mag), eta, omega, q, position, velocity, touched, recorded)


@njit(cache=True)
def relaxed_flight(count, steps, world, draws, imu, gps, stack, baro, out, eta_d, eta_dot_d, eta_ddot_d, n_d, n_dot_d,
                   thrust_n, state, inertia, gains, knobs, alloc):
    dt = world[6]
    position, velocity = stack[8], stack[9]
    gyro = accel = mag = eta = omega = ZERO3
    q = None
    touched = recorded = 0
    before = state
    result = (ZERO3, 0.0, ZERO3, ZERO3, ZERO3, state, False)
    for k in range(count):
        gyro, accel, mag, eta, omega, q = _sense(world, draws, imu, stack, k)
        forces, tilt = ZERO3, 0.0
        before = state
        if stack[4]:
            result = relaxed_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, n_d, n_dot_d, thrust_n, state, dt,
                                  inertia, gains, knobs, alloc)
            if result[-1]:
                forces, tilt, state = result[0], result[1], result[5]
        position, velocity, eta_d, n_d, touched, recorded = _outer(
            count, steps, world, draws, gps, stack, baro, out, k, q, accel, position, velocity, eta_d, eta_dot_d, n_d,
            n_dot_d, forces, tilt, touched, recorded)
    return (result, before, eta_d, n_d, (gyro, accel, mag), eta, omega, q, position, velocity, touched, recorded)


# by the law's name, as the flight stack selects it (`FlightStack.controller.name`)
FLIGHTS = {"ftc": DirectCall(paper_ftc_flight), "smc": DirectCall(smc_flight), "ftc_wls": DirectCall(wls_ftc_flight),
           "ftc_relaxed": DirectCall(relaxed_flight)}
NO_RECORDS = np.zeros((0, R_SIZE))
