"""The in-process flight's steps, many in one compiled call (issue 12): the whole flight stack on the free plant.

`gcs_tools.flight_inprocess.fly_mission_inprocess` flies a `FlightStack` on a free-plant `World` one 2 ms step at a
time.
Most of a step's work is compiled already — the IMU's sample (`physics.imu_delivered`), the attitude filter
(`mahony_update`), the law's step kernel, the position estimate's prediction (`predict_attitude`), the
set-point's feed-forward (`setpoint.feed_forward`), the plant's period (`physics.physics_step`), at 100 Hz the
trajectory (`trajectory_step`) and position controller (`position_step`) and at 50 Hz the barometer
(`sensors.baro_sample`, `update_baro`) — and the Python between those calls cost about three times their math.
Here the steps between those that need the flight stack's own Python run in one call: the commander and
navigator (50 Hz), a GPS fix, a battery status, arming, and the position-loop steps that start something (a
new navigator target, a queued leg or landing that starts, OFFBOARD and ALTCTL). They run
through the same kernels in the same order on the same state, so the flight is the same bit for bit (tested);
each period's GPS truth (`Gps.truth_ring`), touchdown and 100 Hz record are kept as the Python loop keeps them.
What each period draws (ρ, the wind, the IMU's and the barometer's normals) is drawn in Python before the call,
as each period would draw it (`World.periods_ahead`, `World.baro_sample_args`).

A call's last step may be one whose outer loops need Python (`python_outer`): its attitude step, prediction
and period run here, and the caller runs `FlightStack.step_outer` for it after the call (the period does
not feed the flight stack, so that order changes nothing). One kernel per law, each taking the law's own
arguments as its `answer_args` gives them, the set-point's apart (`SETPOINT_ARGS`).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from autopilot import estimator_kernels, geo
from autopilot.control import position as position_control
from autopilot.control import compiled as control_compiled
from autopilot.control import setpoint
from autopilot.control.ftc import paper_ftc_step, wls_ftc_step
from autopilot.control.relaxed import relaxed_step
from autopilot.control.setpoint import feed_forward
from autopilot.control.smc import smc_step
from autopilot.control.position import STEP_OK, STEP_REFUSED, position_step, safe_setpoint, target_euler
from autopilot.control.trajectory import descent_speed, trajectory_step, yaw_turn
from autopilot.estimator_kernels import mahony_update, predict_attitude, quat_to_euler, update_baro, update_gps
from autopilot.jit import njit
from autopilot.kernel_cache import cache_dir_of, drop_stale_cache
from autopilot.kernel_call import DirectCall

from . import physics, sensors
from .sensors import baro_sample

HERE = Path(__file__).resolve()
# every file whose code is compiled into these kernels
SOURCES = (HERE, Path(physics.__file__), Path(sensors.__file__), Path(estimator_kernels.__file__),
           Path(setpoint.__file__), *(Path(position_control.__file__).with_name(name) for name in
                                       ("position.py", "notch.py", "trajectory.py")), Path(geo.__file__),
           *control_compiled.KERNEL_SOURCES)


def _here() -> None:
    """A function of this file, for `cache_dir_of`."""


drop_stale_cache(cache_dir_of(_here), HERE.stem, SOURCES)  # before the first @njit below loads anything

ZERO3 = (0.0, 0.0, 0.0)
NAN3 = (math.nan, math.nan, math.nan)
geodetic_deg, ned_m = njit(cache=True)(geo.geodetic_deg), njit(cache=True)(geo.ned_m)
# a record row, every `record_every`-th period, as the loop writes it before it converts it
# (`gcs_tools.flight_inprocess`)
R_TIME = 0
R_POSITION = 1  # 3, the plant's, m NED
R_QUATERNION = 4  # 4, the plant's
R_ETA_D = 8  # 3, the attitude set-point's η
R_BODY_Z_D = 11  # 3, its thrust direction
R_ESTIMATE = 14  # 3, the flight stack's position estimate, m NED about its own origin
R_FORCES = 17  # 3, the forces commanded, N
R_TILT_CMD = 20  # rad
R_SERVO = 21  # rad, the servo's angle
R_ORIGIN = 22  # 3: the flight stack's local origin (its home: lat °, lon °, alt m), NaN before it has one
R_SIZE = 25
TRACE_SIZE = 22  # `trace_rows`' row: t, position (3), quaternion (4), η (3), the set-point's target η (3), the
# estimate about the plan's home (3), forces (3), tilt command °, servo °


@njit(cache=True)
def _sense(world, draws, imu, stack, samples, k):
    """The k-th step's IMU sample (`World.read_sensors`: the wind of the period before) and the attitude filter
    on it (`FlightStack.step`'s estimate: its GPS acceleration the fix's from the fix's step on): (gyro, accel,
    mag, η, ω, q)."""
    plant, buf, _, _, p, rotors, dt = world
    _, wind, z, row = draws
    noise, ring, calls = imu
    mahony, accel_ned, weight = stack[0], stack[1], stack[2]
    if 0 <= samples[7] <= k:
        accel_ned = samples[8]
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
def _record(log, recorded, t_s, buf, sp, position, forces, tilt, origin):
    """A record row (R_*) of the period just ended."""
    r = log[recorded]
    x = buf[physics.B_STATE:]
    eta_d, n_d = sp[0], sp[3]
    r[R_TIME] = t_s
    for i in range(3):
        r[R_POSITION + i], r[R_ETA_D + i], r[R_BODY_Z_D + i] = x[i], eta_d[i], n_d[i]
        r[R_ESTIMATE + i], r[R_FORCES + i], r[R_ORIGIN + i] = position[i], forces[i], origin[i]
    for i in range(4):
        r[R_QUATERNION + i] = x[6 + i]
    r[R_TILT_CMD], r[R_SERVO] = tilt, buf[physics.B_SERVO]
    return recorded + 1


@njit(cache=True)
def _position_step(loop, position, velocity, eta, omega, traj, controller_state):
    """`FlightStack._position_step` on a navigator target it follows already, no queued leg starting: the
    trajectory's step (`Trajectory.step`: its generators, then the yaw set-point's turn) and the position controller's
    (`PositionController.step`, its safe set-point when the step gives nothing finite). (The trajectory's state,
    the controller's, the attitude set-point, the position set-point.)"""
    period_s, gains, airframe = loop[4], loop[6][0], loop[6][1]
    _, length_m, frame, origin, speed, scale, land, _, yaw, yaw_rate_max, limits, descent = loop[5]
    p, v, a, yaw_sp = traj
    cruise, target = speed, length_m
    if land:
        cruise = descent_speed(-position[2], descent[0], descent[1], descent[2], descent[3], descent[4], descent[5])
        target = p[0] + 1e6
    max_vel_up, max_vel_down, acc_up, acc_down, acc_xy, jerk_max = limits
    p, v, a, sp_position, sp_velocity, sp_acceleration, sp_jerk = trajectory_step(
        p, v, a, target, frame, origin, cruise, scale, period_s, land, max_vel_up, max_vel_down, acc_up, acc_down,
        acc_xy, jerk_max)
    yaw_sp, yaw_rate = yaw_turn(yaw, yaw_sp, yaw_rate_max, period_s)
    position_sp = (sp_position, sp_velocity, sp_acceleration, yaw_sp, sp_jerk, yaw_rate)
    status, outputs, state = position_step(position, velocity, NAN3, sp_position, sp_velocity, sp_acceleration,
                                           yaw_sp, sp_jerk, yaw_rate, period_s, eta[2], omega[2], False, gains,
                                           airframe, controller_state)
    if status == STEP_OK:
        eta_d, eta_dot_d, thrust_n, direction, direction_rate = outputs[0], outputs[1], outputs[2], outputs[3], \
            outputs[4]
        return (p, v, a, yaw_sp), state, (eta_d, eta_dot_d, ZERO3, direction, direction_rate, thrust_n), position_sp
    if status != STEP_REFUSED:  # the filters moved on; the integrator and the yaw did not
        state = (state[0], controller_state[1], state[2], state[3], state[4])
    else:
        state = controller_state
    level, hover_n = safe_setpoint(state[1], gains, airframe)
    return (p, v, a, yaw_sp), state, (level, ZERO3, ZERO3, NAN3, ZERO3, hover_n), position_sp


@njit(cache=True)
def _outer(count, steps, world, draws, gps, stack, samples, loop, out, k, q, accel, eta, omega, forces, tilt, run):
    """The rest of the k-th step after the law (`forces`, `tilt`: zeros when it did not run or gave no finite
    output): the barometer's sample when it is fresh (`World.read_baro`); `FlightStack.step_outer`'s position
    prediction, barometer fusion and position loop (when `loop` says it runs here) or set-point feed-forward,
    unless the last step's outer loops are Python's; the period, the touchdown and the record. `run` is the
    steps' running state (position estimate, velocity, attitude set-point, trajectory and controller state, the
    last position set-point, whether a position step ran, touchdowns and records written, whether the
    barometer's sample was fused), returned as it is then."""
    dt = world[6]
    moves, python_outer, record_every = stack[5], stack[6], stack[7]
    touchdowns, log, baro_out, battery_out = out
    if k == stack[11]:  # BATTERY_STATUS is due in this period: the pack as it begins (`feed`)
        battery = world[2]
        for i in range(battery.shape[0]):
            battery_out[i] = battery[i]
    position, velocity, sp, traj, controller, position_sp, positioned, touched, recorded, fused = run
    python = python_outer and k == count - 1
    position, velocity = _predict(stack, q, accel, dt, position, velocity)
    at, home_alt_m, sigma_hpa, sigma_c, z_pressure, z_temperature, prm = samples[:7]
    fused = False
    if k == at:
        buf = world[1]
        reading = baro_sample(home_alt_m - buf[physics.B_STATE + 2], sigma_hpa, sigma_c, z_pressure, z_temperature)
        for i in range(3):
            baro_out[i] = reading[i]
        if not python:
            _, position, velocity = update_baro(stack[3][1], prm, (steps + k) * dt, reading[1])
            fused = True
    fix_at, _, fuse, fix_time_s, fix_position, fix_velocity, eph_m, epv_m = samples[7:]
    if k == fix_at and fuse and not python:  # after the barometer, as `FlightStack._estimate_position` fuses
        _, position, velocity = update_gps(stack[3][1], prm, fix_time_s, fix_position, fix_velocity, eph_m, epv_m)
    active, first_step, divider, phase = loop[0], loop[1], loop[2], loop[3]
    if not python and active and (first_step + k) % divider == phase:
        traj, controller, sp, position_sp = _position_step(loop, position, velocity, eta, omega, traj, controller)
        positioned = True
    elif moves and not python:
        eta_d, n_d = feed_forward(sp[0], sp[1], sp[3], sp[4], dt)
        sp = (eta_d, sp[1], sp[2], n_d, sp[4], sp[5])
    touched = _period(world, draws, gps, k, forces, tilt, touchdowns, touched)
    now = steps + k + 1
    if now % record_every == 0 and not python:
        recorded = _record(log, recorded, now * dt, world[1], sp, position, forces, tilt, stack[10])
    return position, velocity, sp, traj, controller, position_sp, positioned, touched, recorded, fused


@njit(cache=True)
def _begin(stack, loop, sp):
    """The steps' running state (`_outer`) at their start."""
    t, controller = loop[5], loop[6]
    position_sp = (ZERO3, ZERO3, ZERO3, 0.0, ZERO3, 0.0)
    return (stack[8], stack[9], sp, t[0], controller[2], position_sp, False, 0, 0, False)


# Each runs `count` steps from the world's step `steps` and returns (the last step's law result as its step
# kernel returns it, the law's state before that step, `run`: the steps' running state of `_outer`; the last
# step's IMU sample, η, ω and the filter's quaternion (None: not initialised)). The arguments:
# - `stack`: (the Mahony state, the GPS acceleration it compensates, its accelerometer weight, the position
#   estimate's `prediction_args`, armed (the law runs), the set-point moves at its feed-forward rates, the last
#   step's outer loops are Python's, the record's period in steps, the position estimate and velocity now, the
#   flight stack's origin (`R_ORIGIN`), the step a BATTERY_STATUS is due in (−1 none));
# - `samples`: (the step of a fresh barometer sample (−1 none), the home's altitude AMSL, `baro_sample`'s σ and
#   normals, the position estimate's `baro_args`; the step of a GPS fix (−1 none), the GPS acceleration from
#   it on, whether to fuse it, its time, position and velocity about the flight stack's origin, eph, epv);
# - `loop`: (the position loop runs here, the flight stack's step number of the first step, the loop's divider
#   and phase, its period s, the trajectory's `kernel_args`, the position controller's);
# - `out`: (touchdowns, records, a row each; the barometer's sample, the battery's state);
# - `sp`: the attitude set-point (η, η̇, η̈, thrust direction, its rate, thrust).

@njit(cache=True)
def paper_ftc_flight(count, steps, world, draws, imu, gps, stack, samples, loop, out, sp, integral_e, lambda_hat,
                     inertia, gains, sigmas, bounds, geometry):
    dt = world[6]
    run = _begin(stack, loop, sp)
    gyro = accel = mag = eta = omega = ZERO3
    q = None
    before = (integral_e, lambda_hat)
    result = (ZERO3, 0.0, ZERO3, ZERO3, ZERO3, lambda_hat, integral_e, False)
    for k in range(count):
        gyro, accel, mag, eta, omega, q = _sense(world, draws, imu, stack, samples, k)
        forces, tilt = ZERO3, 0.0
        before = (integral_e, lambda_hat)
        if stack[4]:
            d = run[2]
            result = paper_ftc_step(eta, omega, d[0], d[1], d[2], integral_e, lambda_hat, dt, inertia, gains, sigmas,
                                    bounds, geometry)
            if result[-1]:
                forces, tilt, lambda_hat, integral_e = result[0], result[1], result[5], result[6]
        run = _outer(count, steps, world, draws, gps, stack, samples, loop, out, k, q, accel, eta, omega, forces,
                     tilt, run)
    return result, before, run, (gyro, accel, mag), eta, omega, q


@njit(cache=True)
def smc_flight(count, steps, world, draws, imu, gps, stack, samples, loop, out, sp, inertia, gains, geometry):
    run = _begin(stack, loop, sp)
    gyro = accel = mag = eta = omega = ZERO3
    q = None
    result = (ZERO3, 0.0, ZERO3, ZERO3, False)
    for k in range(count):
        gyro, accel, mag, eta, omega, q = _sense(world, draws, imu, stack, samples, k)
        forces, tilt = ZERO3, 0.0
        if stack[4]:
            d = run[2]
            result = smc_step(eta, omega, d[0], d[1], d[2], d[5], inertia, gains, geometry)
            if result[-1]:
                forces, tilt = result[0], result[1]
        run = _outer(count, steps, world, draws, gps, stack, samples, loop, out, k, q, accel, eta, omega, forces,
                     tilt, run)
    return result, (), run, (gyro, accel, mag), eta, omega, q


@njit(cache=True)
def wls_ftc_flight(count, steps, world, draws, imu, gps, stack, samples, loop, out, sp, integral_e, inertia, gains,
                   alloc):
    dt = world[6]
    run = _begin(stack, loop, sp)
    gyro = accel = mag = eta = omega = ZERO3
    q = None
    before = integral_e
    result = (ZERO3, 0.0, ZERO3, ZERO3, ZERO3, integral_e, False)
    for k in range(count):
        gyro, accel, mag, eta, omega, q = _sense(world, draws, imu, stack, samples, k)
        forces, tilt = ZERO3, 0.0
        before = integral_e
        if stack[4]:
            d = run[2]
            result = wls_ftc_step(eta, omega, d[0], d[1], d[2], d[5], integral_e, dt, inertia, gains, alloc)
            if result[-1]:
                forces, tilt, integral_e = result[0], result[1], result[5]
        run = _outer(count, steps, world, draws, gps, stack, samples, loop, out, k, q, accel, eta, omega, forces,
                     tilt, run)
    return result, before, run, (gyro, accel, mag), eta, omega, q


@njit(cache=True)
def relaxed_flight(count, steps, world, draws, imu, gps, stack, samples, loop, out, sp, state, inertia, gains, knobs,
                   alloc):
    dt = world[6]
    run = _begin(stack, loop, sp)
    gyro = accel = mag = eta = omega = ZERO3
    q = None
    before = state
    result = (ZERO3, 0.0, ZERO3, ZERO3, ZERO3, state, False)
    for k in range(count):
        gyro, accel, mag, eta, omega, q = _sense(world, draws, imu, stack, samples, k)
        forces, tilt = ZERO3, 0.0
        before = state
        if stack[4]:
            d = run[2]
            result = relaxed_step(eta, omega, d[0], d[1], d[2], d[3], d[4], d[5], state, dt, inertia, gains, knobs,
                                  alloc)
            if result[-1]:
                forces, tilt, state = result[0], result[1], result[5]
        run = _outer(count, steps, world, draws, gps, stack, samples, loop, out, k, q, accel, eta, omega, forces,
                     tilt, run)
    return result, before, run, (gyro, accel, mag), eta, omega, q


@njit(cache=True)
def trace_rows(log, home_lat_deg, home_lon_deg, home_alt_m):
    """The flight trace's rows (TRACE_SIZE) of its records (R_*, a row each): the plant's Euler angles, the
    attitude set-point's target (`position.target_attitude`), the estimate about the plan's home through the
    geodetic point the autopilot would report (its own origin is its first GPS fix), the angles in degrees."""
    rows = np.empty((log.shape[0], TRACE_SIZE))
    for i in range(log.shape[0]):
        r, row = log[i], rows[i]
        eta = quat_to_euler((r[R_QUATERNION], r[R_QUATERNION + 1], r[R_QUATERNION + 2], r[R_QUATERNION + 3]))
        target = target_euler((r[R_ETA_D], r[R_ETA_D + 1], r[R_ETA_D + 2]),
                              (r[R_BODY_Z_D], r[R_BODY_Z_D + 1], r[R_BODY_Z_D + 2]))
        estimate = (math.nan, math.nan, math.nan)
        if not math.isnan(r[R_ORIGIN]):
            lat, lon, alt = geodetic_deg(r[R_ESTIMATE], r[R_ESTIMATE + 1], r[R_ESTIMATE + 2], r[R_ORIGIN],
                                         r[R_ORIGIN + 1], r[R_ORIGIN + 2])
            estimate = ned_m(lat, lon, alt, home_lat_deg, home_lon_deg, home_alt_m)
        for j in range(8):  # t, position, quaternion
            row[j] = r[j]
        for j in range(3):
            row[8 + j], row[11 + j], row[14 + j], row[17 + j] = eta[j], target[j], estimate[j], r[R_FORCES + j]
        row[20], row[21] = math.degrees(r[R_TILT_CMD]), math.degrees(r[R_SERVO])
    return rows


# the leading arguments of each law's `answer_args` that are the set-point's (the kernels take it as `sp`)
SETPOINT_ARGS = {"ftc": 3, "smc": 4, "ftc_wls": 4, "ftc_relaxed": 6}
# by the law's name, as the flight stack selects it (`FlightStack.controller.name`); each is called through its
# one compiled signature's entry point (`DirectCall`), so `CompiledSteps` (`gcs_tools.flight_inprocess`) passes
# every argument with the same types (a value that may come from a scenario as an int is made a float first)
FLIGHTS = {"ftc": DirectCall(paper_ftc_flight), "smc": DirectCall(smc_flight), "ftc_wls": DirectCall(wls_ftc_flight),
           "ftc_relaxed": DirectCall(relaxed_flight)}
