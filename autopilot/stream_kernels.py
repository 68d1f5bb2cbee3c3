"""The logged streams' fields and frames in one compiled call (issue 12).

A log at 100 Hz asks the autopilot for ten messages a tick: ATTITUDE, SERVO_OUTPUT_RAW, five NAMED_VALUE_FLOATs,
DEBUG_VECT, ATTITUDE_TARGET and the relayed HIL_STATE_QUATERNION. Built and packed one by one in Python they
took ~120 µs of every tick, in a lockstep step of ~50 µs. Here the autopilot's side (`telemetry.fill_state`)
copies what they say into one float64 array, the state below, and one call works out every message's fields
from it (`stream_rows`: the servo PWM of the outputs, ‖s‖, the tilt in degrees, the times) and frames them
(`stream_frames`: `frame_kernels.put_frame` each, at the link's sequence numbers). `telemetry.py`'s builders of
these streams take their fields from `stream_rows` too, so the two paths are one.

The state holds times in µs as float64: exact below 2⁵³ µs (285 years of sim time).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import fastlink, frame_kernels
from .fastlink import HIL_STATE_QUATERNION, NAMED_VALUE_FLOAT, layout_for
from .frame_kernels import put_frame, struct_codes
from .jit import float64, int64, njit, types
from .kernel_cache import cache_dir_of, drop_stale_cache
from .kernel_call import entry_point
from . import mavio
from .mavio import SIM_TILT, mav

HERE = Path(__file__).resolve()
SOURCES = (HERE, Path(frame_kernels.__file__), Path(fastlink.__file__),
           Path(mavio.__file__))  # compiled in, or frozen into, the code (mavio: the sim's servo angle's name)


def _here() -> None:
    """A function of this file, for `cache_dir_of`."""


drop_stale_cache(cache_dir_of(_here), HERE.stem, SOURCES)  # before the first @njit below loads anything

ATTITUDE, SERVO_OUTPUT_RAW, DEBUG_VECT, ATTITUDE_TARGET = (layout_for(mid) for mid in (
    mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mav.MAVLINK_MSG_ID_DEBUG_VECT,
    mav.MAVLINK_MSG_ID_ATTITUDE_TARGET))
# the streams this module frames, by kind (an index into these)
LAYOUTS = (ATTITUDE, SERVO_OUTPUT_RAW, NAMED_VALUE_FLOAT, DEBUG_VECT, ATTITUDE_TARGET, HIL_STATE_QUATERNION)
K_ATTITUDE, K_SERVO, K_NAMED, K_DEBUG, K_TARGET, K_TRUTH = range(len(LAYOUTS))
KIND_OF = {layout.id: kind for kind, layout in enumerate(LAYOUTS)}  # message id -> kind
MAX_ROWS = 5  # messages one stream says at once: the named values

# the state the call reads (`telemetry.fill_state` writes it in this order)
S_TIME_USEC = 0  # the sensor time the step ran on (0 before the first)
S_ETA = 1  # 3: the attitude estimate (φ, θ, ψ)
S_OMEGA = 4  # 3: the body rates
S_HAS_OUTPUT = 7  # 1.0 once the law has run: its output below
S_FORCES = 8  # 3, N
S_TILT = 11  # the tilt command, rad
S_LAMBDA = 12  # 2: λ̂1, λ̂2
S_SLIDING = 14  # 3: s
S_OUTPUTS_ON = 17  # 1.0 when armed without a failsafe: the servos show the outputs (else idle)
S_F_MAX = 18  # N
S_TILT_MAX = 19  # rad
S_Q_TARGET = 20  # 4: the attitude set-point as a quaternion
S_THRUST = 24  # the set-point's thrust over 3 f_max
S_HAS_SIM_TILT = 25  # 1.0 once the sim has said its servo's angle
S_SIM_TILT = 26  # deg
S_HAS_TRUTH = 27  # 1.0 once the sim's truth came: its HIL_STATE_QUATERNION fields (wire order) below
S_TRUTH = 28
S_SIZE = S_TRUTH + len(struct_codes(HIL_STATE_QUATERNION))

# each kind's fields as put_frame's codes (a char field as its bytes), padded with -1 to one width
_CODES = [struct_codes(layout, chars_as_bytes=True) for layout in LAYOUTS]
WIDTHS = np.array([len(c) for c in _CODES], dtype=np.int64)
ROW_WIDTH = int(WIDTHS.max())
CODES = np.full((len(LAYOUTS), ROW_WIDTH), -1, dtype=np.int64)
for _kind, _codes in enumerate(_CODES):
    CODES[_kind, :len(_codes)] = _codes
IDS = np.array([layout.id for layout in LAYOUTS], dtype=np.int64)
CRC_EXTRAS = np.array([layout.crc_extra for layout in LAYOUTS], dtype=np.int64)


def _name(text: bytes, width: int = 10) -> np.ndarray:
    return np.frombuffer(text.ljust(width, b"\x00"), dtype=np.uint8).astype(np.float64)


# the named values, in the order they go out: the law's λ̂, ‖s‖ and tilt command, then the sim's servo angle
NAMES = np.array([_name(n) for n in (b"lambda1", b"lambda2", b"s_norm", b"tilt_cmd", SIM_TILT)])
FORCES_NAME = _name(b"forces_n")  # DEBUG_VECT's name: the controller's f1, f2, f3 (signed, N)

# where each field goes among a row's values (wire order; frozen into the compiled code)
ATT_TIME, ATT_ROLL, ATT_RATES = (ATTITUDE.at(n) for n in ("time_boot_ms", "roll", "rollspeed"))
SERVO_TIME, SERVO_1 = SERVO_OUTPUT_RAW.at("time_usec"), SERVO_OUTPUT_RAW.at("servo1_raw")
NAMED_TIME, NAMED_VALUE, NAMED_NAME = (NAMED_VALUE_FLOAT.at(n) for n in ("time_boot_ms", "value", "name"))
DEBUG_TIME, DEBUG_X, DEBUG_NAME = (DEBUG_VECT.at(n) for n in ("time_usec", "x", "name"))
TARGET_TIME, TARGET_Q, TARGET_THRUST = (ATTITUDE_TARGET.at(n) for n in ("time_boot_ms", "q", "thrust"))
assert all(SERVO_OUTPUT_RAW.at(f"servo{i + 1}_raw") == SERVO_1 + i for i in range(4))
assert [ATTITUDE.at(n) for n in ("pitch", "yaw", "pitchspeed", "yawspeed")] == [ATT_ROLL + 1, ATT_ROLL + 2,
                                                                                 ATT_RATES + 1, ATT_RATES + 2]
assert [DEBUG_VECT.at(n) for n in ("y", "z")] == [DEBUG_X + 1, DEBUG_X + 2]
RAD_TO_DEG = 180.0 / np.pi  # what math.degrees multiplies by


@njit(cache=True)
def _within(x, low, high):
    """max(low, min(high, x)) as Python computes it (a NaN comes out as `high`)."""
    y = x if x < high else high
    return y if y > low else low


@njit(int64(float64[:], int64, float64[:, :]), cache=True)
def stream_rows(state, kind, rows):
    """The fields (wire order, a char field as its bytes) of what stream `kind` says now, one message a row of
    `rows`; returns how many (0 when it has nothing to say yet)."""
    t_usec = np.int64(state[S_TIME_USEC])
    t_ms = float((t_usec // 1000) & 0xFFFFFFFF)
    has_output = state[S_HAS_OUTPUT] != 0.0
    for r in range(MAX_ROWS):
        for i in range(rows.shape[1]):
            rows[r, i] = 0.0
    if kind == K_ATTITUDE:
        rows[0, ATT_TIME] = t_ms
        for i in range(3):
            rows[0, ATT_ROLL + i] = state[S_ETA + i]
            rows[0, ATT_RATES + i] = state[S_OMEGA + i]
        return 1
    if kind == K_SERVO:  # motors 1000-2000 µs over 0..f_max, the tilt 1500 ± 500 µs over ±α_max (DESIGN §6)
        rows[0, SERVO_TIME] = float(t_usec & 0xFFFFFFFF)
        on = has_output and state[S_OUTPUTS_ON] != 0.0
        for i in range(3):
            motor = _within(state[S_FORCES + i] / state[S_F_MAX], 0.0, 1.0)
            rows[0, SERVO_1 + i] = float(np.int64(1000 + 1000 * motor)) if on else 1000.0
        tilt = _within(state[S_TILT] / state[S_TILT_MAX], -1.0, 1.0)
        rows[0, SERVO_1 + 3] = float(np.int64(1500 + 500 * tilt)) if on else 1500.0
        return 1
    if kind == K_NAMED:
        n = 0
        if has_output:
            s = state[S_SLIDING:S_SLIDING + 3]
            values = (state[S_LAMBDA], state[S_LAMBDA + 1], np.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]),
                      state[S_TILT] * RAD_TO_DEG)
            for value in values:
                rows[n, NAMED_VALUE] = value
                n += 1
        if state[S_HAS_SIM_TILT] != 0.0:
            rows[n, NAMED_VALUE] = state[S_SIM_TILT]
            n += 1
        for r in range(n):
            rows[r, NAMED_TIME] = t_ms
            name = NAMES[r if has_output else 4]
            for i in range(name.shape[0]):
                rows[r, NAMED_NAME + i] = name[i]
        return n
    if kind == K_DEBUG:
        if not has_output:
            return 0
        rows[0, DEBUG_TIME] = float(t_usec)
        for i in range(3):
            rows[0, DEBUG_X + i] = state[S_FORCES + i]
        for i in range(FORCES_NAME.shape[0]):
            rows[0, DEBUG_NAME + i] = FORCES_NAME[i]
        return 1
    if kind == K_TARGET:
        rows[0, TARGET_TIME] = t_ms
        for i in range(4):
            rows[0, TARGET_Q + i] = state[S_Q_TARGET + i]
        rows[0, TARGET_THRUST] = state[S_THRUST]
        return 1
    if kind == K_TRUTH:
        if state[S_HAS_TRUTH] == 0.0:
            return 0
        for i in range(S_SIZE - S_TRUTH):
            rows[0, i] = state[S_TRUTH + i]
        return 1
    return 0


@njit(int64(float64[:], int64[:], int64, types.uint8[:], int64[:], int64, int64, int64), cache=True)
def stream_frames(state, kinds, count, out, ends, seq, sysid, compid):
    """The frames of streams kinds[:count], in that order, at the start of `out` from sequence number `seq` on,
    where each ends in `ends`; returns how many."""
    rows = np.zeros((MAX_ROWS, ROW_WIDTH))
    at = 0
    frames = 0
    for j in range(count):
        kind = kinds[j]
        for r in range(stream_rows(state, kind, rows)):
            at = put_frame(out, at, rows[r], CODES[kind, :WIDTHS[kind]], IDS[kind], CRC_EXTRAS[kind],
                           (seq + frames) & 0xFF, sysid, compid)
            ends[frames] = at
            frames += 1
    return frames


FRAMES_BYTES = MAX_ROWS * len(LAYOUTS) * (fastlink.HEADER_LEN + 255 + fastlink.CRC_LEN)  # room for any call's frames
rows_of = entry_point(stream_rows)  # both have one signature: called without the dispatcher
frames_of = entry_point(stream_frames)


def wire_values(kind: int, row) -> list:
    """A row of `stream_rows` as `fastlink.Layout.unpack` gives the message's fields: integers as int, a char
    field as its bytes."""
    values, at = [], 0
    for char, n in LAYOUTS[kind].field_codes:
        if char == "s":
            values.append(bytes(int(b) for b in row[at:at + n]))
            at += n
            continue
        for v in row[at:at + n]:
            values.append(float(v) if char in "fd" else int(v))
        at += n
    return values
