"""The lockstep's answer in one compiled call: the sim's datagram in, HIL_ACTUATOR_CONTROLS out (issue 12).

In lockstep the sim waits for the autopilot's answer to every HIL_SENSOR, so what the autopilot spends
between the two is on the critical path of both processes. Done in Python (`loop.Autopilot._on_sensor`:
frame check, unpack, `FlightStack.step`, the law's kernel, the clamps, the packer) it cost ~60 µs of glue
around ~5 µs of math. Here one call per step does it all, with the same kernels: `read_frame` checks and
unpacks the datagram's leading HIL_SENSOR (and the truth and the servo angle's NAMED_VALUE_FLOAT after it),
`estimator_kernels.mahony_update` (or the truth's attitude) estimates, `estimator_kernels.predict_attitude`
runs the position estimator's 500 Hz prediction on that attitude, the selected law's own step kernel
(`paper_ftc_step`, `smc_step`, `wls_ftc_step`, `relaxed_step`) computes the output, and `put_frame` writes
the answer. No math of its own: the Python path and this one run the same compiled functions on the same
inputs, so they agree bit for bit (tested).

The call answers only an ordinary step: the next sensor time after the last, within 10 steps, armed and
flying a law it knows. Anything else (a re-sent step, a time jump, a bad frame, disarmed, a controller
being switched) returns 0 before touching any state, and the caller takes the Python path for it. The
flight stack's outer loops, the streams and the datagram's other frames run in Python after the answer
is sent, in the order the Python path runs them.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import estimator_kernels, fastlink, frame_kernels
from .control import compiled as control_compiled
from .control.ftc import paper_ftc_step, wls_ftc_step
from .control.relaxed import relaxed_step
from .control.smc import smc_step
from .estimator_kernels import mahony_update, predict_attitude, quat_to_euler
from .fastlink import HIL_ACTUATOR_CONTROLS, HIL_SENSOR, HIL_STATE_QUATERNION, NAMED_VALUE_FLOAT
from .frame_kernels import ACTUATOR_CODES, NAMED_VALUE_CODES, SENSOR_CODES, STATE_CODES, put_frame, read_frame
from .jit import njit
from .kernel_cache import cache_dir_of, drop_stale_cache
from .kernel_call import DirectCall

HERE = Path(__file__).resolve()
SOURCES = (HERE, Path(frame_kernels.__file__), Path(fastlink.__file__), Path(estimator_kernels.__file__),
           *control_compiled.KERNEL_SOURCES)  # every file whose code is compiled into these kernels


def _here() -> None:
    """A function of this file, for `cache_dir_of`."""


drop_stale_cache(cache_dir_of(_here), HERE.stem, SOURCES)  # before the first @njit below loads anything

LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS.flags: lockstep
BARO_ALT_FRESH = 1 << 11  # HIL_SENSOR.fields_updated: pressure_alt is a new sample (PX4 HIL convention)
ANSWER_BYTES = fastlink.HEADER_LEN + HIL_ACTUATOR_CONTROLS.struct.size + fastlink.CRC_LEN
EXACT_USEC = 2.0 ** 53  # sensor times from here on are not exact as the float64 the call reads them as
NOMINAL_DT_S = 0.002  # what a law is evaluated with (and its result dropped) when there is no step to answer

# the sample array the call fills for the Python side (`FlightStack.take_answer`)
A_TIME_USEC = 0
A_DT = 1
A_GYRO = 2  # 3, rad/s
A_ACCEL = 5  # 3, m/s²
A_MAG = 8  # 3, gauss
A_BARO_ALT = 11  # m; NaN when the sample is not fresh
A_ETA = 12  # 3: the attitude estimate (φ, θ, ψ)
A_OMEGA = 15  # 3: the body rates the law used
A_Q = 18  # 4: the attitude filter's quaternion (Mahony)
A_HAS_Q = 22  # 1.0 when A_Q holds one
A_CONTROLS = 23  # 4: the answer's controls (motors, servo), as sent
A_REST = 27  # where the datagram's frames the call did not read begin
A_HAS_TRUTH = 28  # 1.0 when the next frame was a good HIL_STATE_QUATERNION, its fields at A_TRUTH
A_HAS_NAMED = 29  # 1.0 when the frame after it was the NAMED_VALUE_FLOAT of the wire's name, its value at A_NAMED
A_NAMED = 30
A_PREDICTED = 31  # 1.0 when the call ran the position estimator's prediction, its result at A_POSITION, A_VELOCITY
A_POSITION = 32  # 3, m NED
A_VELOCITY = 35  # 3, m/s NED
A_TRUTH = 38  # HIL_STATE_QUATERNION's fields in wire order (`Layout.unpack`'s, as floats)
A_SIZE = A_TRUTH + STATE_CODES.shape[0]


def message_ids(sysid: int, compid: int) -> np.ndarray:
    """The answer's system and component, then HIL_SENSOR's, HIL_ACTUATOR_CONTROLS', HIL_STATE_QUATERNION's and
    NAMED_VALUE_FLOAT's ids and CRC_EXTRAs."""
    return np.array([sysid, compid, HIL_SENSOR.id, HIL_SENSOR.crc_extra, HIL_ACTUATOR_CONTROLS.id,
                     HIL_ACTUATOR_CONTROLS.crc_extra, HIL_STATE_QUATERNION.id, HIL_STATE_QUATERNION.crc_extra,
                     NAMED_VALUE_FLOAT.id, NAMED_VALUE_FLOAT.crc_extra], dtype=np.int64)


def wire_of(rx, size: int, out, ids, seq: int, name: np.ndarray) -> tuple:
    """The kernels' `wire`: the received datagram rx[:size], the answer's buffer, `message_ids`, the frames'
    codes, the answer's sequence number, and the name (its bytes) of the NAMED_VALUE_FLOAT the call takes
    when it follows the truth (the sim's servo angle)."""
    return rx, size, out, ids, SENSOR_CODES, STATE_CODES, ACTUATOR_CODES, NAMED_VALUE_CODES, seq, name


@njit(cache=True)
def _estimate(wire, estimate, sample):
    """(dt, η, ω) for the datagram's leading HIL_SENSOR, its fields kept in `sample`; dt = 0 when it is not
    an ordinary next step (the Mahony state and the position estimate are then untouched). `position`: whether
    to predict the position estimate on the new attitude (`PositionEstimator.predict_attitude`'s arguments)."""
    rx, size, _, ids, sensor_codes, state_codes, _, named_codes, _, name = wire
    previous_usec, max_step_usec, max_dt_s, use_truth, truth_q, truth_omega, mahony, accel_ned, weight, position = \
        estimate
    still = (0.0, 0.0, 0.0)
    v = np.empty(sensor_codes.shape[0])
    end = read_frame(rx, 0, size, v, sensor_codes, ids[2], ids[3])
    if end < 0:
        return 0.0, still, still
    step_usec = v[0] - previous_usec
    if step_usec <= 0.0 or step_usec > max_step_usec or v[0] >= EXACT_USEC:
        return 0.0, still, still
    dt = min(step_usec * 1e-6, max_dt_s)
    # HIL_SENSOR in wire order: time, accel, gyro, mag, abs/diff pressure, pressure_alt, temperature, fields, id
    accel, gyro, mag = (v[1], v[2], v[3]), (v[4], v[5], v[6]), (v[7], v[8], v[9])
    sample[A_TIME_USEC], sample[A_DT] = v[0], dt
    for i in range(3):
        sample[A_GYRO + i], sample[A_ACCEL + i], sample[A_MAG + i] = gyro[i], accel[i], mag[i]
    sample[A_BARO_ALT] = v[12] if np.int64(v[14]) & BARO_ALT_FRESH else math.nan
    sample[A_HAS_Q] = sample[A_PREDICTED] = 0.0
    if use_truth:
        eta, omega = quat_to_euler(truth_q), truth_omega
    else:
        eta, omega, q = mahony_update(mahony, gyro, accel, mag, dt, accel_ned, weight)
        if q is not None:
            for i in range(4):
                sample[A_Q + i] = q[i]
            sample[A_HAS_Q] = 1.0
            predict, buf, gravity, accel_noise, bias_noise, offset_noise = position
            if predict:  # as FlightStack.step_outer would next, on the filter's quaternion and this accelerometer
                p, v = predict_attitude(buf, q, accel, gravity, dt, accel_noise, bias_noise, offset_noise)
                for i in range(3):
                    sample[A_POSITION + i], sample[A_VELOCITY + i] = p[i], v[i]
                sample[A_PREDICTED] = 1.0
    for i in range(3):
        sample[A_ETA + i], sample[A_OMEGA + i] = eta[i], omega[i]
    # the sim's truth rides next (the truth estimator's for the next step: the Python side keeps it after the answer)
    truth_end = read_frame(rx, end, size, sample[A_TRUTH:A_TRUTH + state_codes.shape[0]], state_codes, ids[6], ids[7])
    sample[A_HAS_TRUTH] = 1.0 if truth_end > 0 else 0.0
    rest = truth_end if truth_end > 0 else end
    # and a NAMED_VALUE_FLOAT of `name` after it (the servo angle, on one step in ten)
    sample[A_HAS_NAMED] = 0.0
    named = np.empty(named_codes.shape[0])  # time_boot_ms, value, the name's bytes
    named_end = read_frame(rx, rest, size, named, named_codes, ids[8], ids[9])
    if named_end > 0 and _named(named, 2, name):
        sample[A_NAMED], sample[A_HAS_NAMED] = named[1], 1.0
        rest = named_end
    sample[A_REST] = rest
    return dt, eta, omega


@njit(cache=True)
def _named(values, at, name):
    """Whether the char field at values[at:] (byte values) reads `name` up to its first NUL."""
    width = values.shape[0] - at
    if name.shape[0] > width:
        return False
    for i in range(name.shape[0]):
        if values[at + i] != name[i]:
            return False
    return name.shape[0] == width or values[at + name.shape[0]] == 0.0


@njit(cache=True)
def _answer(wire, scale, sample, dt, forces, tilt_rad, finite):
    """HIL_ACTUATOR_CONTROLS for the step (`Autopilot.controls_of`: forces over f_max, the tilt over its
    range, each within ±1; zeros for a non-finite output) at the start of the wire's out buffer; its length,
    0 when there is no step to answer."""
    _, _, out, ids, _, _, actuator_codes, _, seq, _ = wire
    if dt == 0.0:
        return 0
    f_max_n, tilt_max_rad = scale
    v = np.zeros(actuator_codes.shape[0])
    v[0] = sample[A_TIME_USEC]  # the sensor time, echoed
    v[1] = LOCKSTEP_FLAG  # wire order: time_usec, flags, controls[16], mode
    if finite:
        for i in range(3):
            v[2 + i] = max(-1.0, min(1.0, forces[i] / f_max_n))
        v[5] = max(-1.0, min(1.0, tilt_rad / tilt_max_rad))
    for i in range(4):
        sample[A_CONTROLS + i] = v[2 + i]
    return put_frame(out, 0, v, actuator_codes, ids[4], ids[5], seq, ids[0], ids[1])


@njit(cache=True)
def _law_dt(dt):
    """The step the law integrates over; when there is no step to answer, a nominal one (its result is dropped)."""
    return dt if dt > 0.0 else NOMINAL_DT_S


# One kernel per law: the estimate, the law's own step kernel on it, the answer. Each takes (wire, estimate,
# scale, sample) and then the law's arguments but η, ω and dt (the controller's `answer_args`), and returns
# (the answer's length, the law's result as its step kernel returns it).

@njit(cache=True)
def paper_ftc_answer(wire, estimate, scale, sample, eta_d, eta_dot_d, eta_ddot_d, integral_e, lambda_hat, inertia,
                     gains, sigmas, bounds, geometry):
    dt, eta, omega = _estimate(wire, estimate, sample)
    result = paper_ftc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, integral_e, lambda_hat, _law_dt(dt),
                            inertia, gains, sigmas, bounds, geometry)
    return _answer(wire, scale, sample, dt, result[0], result[1], result[-1]), result


@njit(cache=True)
def smc_answer(wire, estimate, scale, sample, eta_d, eta_dot_d, eta_ddot_d, thrust_n, inertia, gains, geometry):
    dt, eta, omega = _estimate(wire, estimate, sample)
    result = smc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, thrust_n, inertia, gains, geometry)
    return _answer(wire, scale, sample, dt, result[0], result[1], result[-1]), result


@njit(cache=True)
def wls_ftc_answer(wire, estimate, scale, sample, eta_d, eta_dot_d, eta_ddot_d, thrust_n, integral_e, inertia, gains,
                   alloc):
    dt, eta, omega = _estimate(wire, estimate, sample)
    result = wls_ftc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, thrust_n, integral_e, _law_dt(dt),
                          inertia, gains, alloc)
    return _answer(wire, scale, sample, dt, result[0], result[1], result[-1]), result


@njit(cache=True)
def relaxed_answer(wire, estimate, scale, sample, eta_d, eta_dot_d, eta_ddot_d, n_d, n_dot_d, thrust_n, state,
                   inertia, gains, knobs, alloc):
    dt, eta, omega = _estimate(wire, estimate, sample)
    result = relaxed_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, n_d, n_dot_d, thrust_n, state,
                          _law_dt(dt), inertia, gains, knobs, alloc)
    return _answer(wire, scale, sample, dt, result[0], result[1], result[-1]), result


ANSWERS = {"ftc": DirectCall(paper_ftc_answer), "smc": DirectCall(smc_answer),
           "ftc_wls": DirectCall(wls_ftc_answer), "ftc_relaxed": DirectCall(relaxed_answer)}


_warm = False


def warm_up() -> None:
    """Compile (or load) every law's answer kernel with the argument types the loop passes, before any
    step needs one (`./run` does it at install; the flight stack at start-up), once per process."""
    global _warm
    if _warm:
        return
    _warm = True
    from .control import WARM_UP_AIRFRAMES, AttitudeSetpoint, load_profile, make_controller
    from .estimator import MahonyEstimator
    from .position_estimator import PositionEstimator

    wire = wire_of(np.zeros(65535, dtype=np.uint8), 0, np.zeros(ANSWER_BYTES, dtype=np.uint8), message_ids(1, 1), 0,
                   np.zeros(8, dtype=np.uint8))
    estimate = (0, 20000.0, 0.02, False, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), MahonyEstimator().state_array,
                (0.0, 0.0, 0.0), 1.0, PositionEstimator().prediction_args(False))
    for name, kernel in ANSWERS.items():
        controller = make_controller(name, load_profile(WARM_UP_AIRFRAMES[name]))
        kernel.call(wire, estimate, (1.0, 1.0), np.zeros(A_SIZE), *controller.answer_args(AttitudeSetpoint()))
