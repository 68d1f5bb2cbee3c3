"""Position control cascade after PX4 `mc_pos_control` (PositionControl.cpp), pure and in SI units.

position --P--> velocity --PID--> acceleration --> thrust vector (N, NED) --> attitude set-point

* P on position, PID on velocity with anti-windup as PX4: the vertical integrator stops in the
  saturated direction, the horizontal one is a tracking anti-windup on the produced acceleration.
* Limits as PX4: horizontal / up / down speed, tilt of the thrust vector, collective thrust in
  [thrust_min, thrust_max] · 3 f_max with vertical priority (a horizontal margin is kept).
* Set-point axes that are NaN are not controlled (PX4 trajectory_setpoint): a NaN position leaves
  the velocity feed-forward alone, a NaN velocity the acceleration feed-forward; nothing at all
  means zero acceleration (level, hover thrust) on that axis.
* Thrust vector -> attitude: body z = −thrust direction, yaw as given (PX4 bodyzToAttitude), then
  ZYX Euler for the attitude law (`AttitudeSetpoint.eta_rad`).

Frames: local NED (z down), body FRD. Thrust is in newtons from the airframe's mass, so no
hover-thrust estimate is needed; the vertical integrator takes up any mismatch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..jit import njit

from ..kernel_cache import cache_dir_of, drop_stale_cache
from ..kernel_call import DirectCall
from .live import LiveArgs
from .model import GRAVITY_M_S2, Vec3, float3, matvec
from .notch import NOTCH_OFF, spin_notch
from .profiles import Airframe
from .setpoint import AttitudeSetpoint

# the kernels below inline model.py's constants and notch.py's filter: an edit of either recompiles them
_HERE = Path(__file__).resolve().parent
drop_stale_cache(cache_dir_of(matvec), "position",  # matvec: any plain function of this folder names its cache
                 tuple(_HERE / name for name in ("model.py", "notch.py", "position.py")))


NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass
class PositionGains:
    """PX4 MPC_* gains and limits in SI units (acceleration-based velocity gains, PX4 ≥ 1.12)."""

    pos_p_xy: float = 0.95  # MPC_XY_P, 1/s
    pos_p_z: float = 1.0  # MPC_Z_P, 1/s
    vel_p_xy: float = 1.8  # MPC_XY_VEL_P_ACC, 1/s
    vel_i_xy: float = 0.4  # MPC_XY_VEL_I_ACC, 1/s²
    vel_d_xy: float = 0.2  # MPC_XY_VEL_D_ACC, dimensionless
    vel_p_z: float = 4.0  # MPC_Z_VEL_P_ACC, 1/s
    vel_i_z: float = 2.0  # MPC_Z_VEL_I_ACC, 1/s²
    vel_d_z: float = 0.0  # MPC_Z_VEL_D_ACC, dimensionless
    vel_d_lp_hz: float = 5.0  # MPC_VELD_LP: low-pass of the differentiated velocity
    max_vel_xy_m_s: float = 12.0  # MPC_XY_VEL_MAX
    max_vel_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    max_vel_down_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN
    tilt_max_deg: float = 45.0  # MPC_TILTMAX_AIR
    thrust_min_frac: float = 0.12  # MPC_THR_MIN, of 3 f_max
    thrust_max_frac: float = 0.9  # MPC_THR_MAX (PX4 1.0: here 10 % stays for the attitude torques)
    thrust_xy_margin_frac: float = 0.3  # MPC_THR_XY_MARG, of 3 f_max


@dataclass(slots=True)
class PositionSetpoint:
    """PX4 trajectory_setpoint: NaN components are not controlled."""

    position_ned: Vec3 = NAN3
    velocity_ned: Vec3 = NAN3
    acceleration_ned: Vec3 = NAN3
    yaw_rad: float = math.nan  # NaN: keep the last yaw commanded
    jerk_ned: Vec3 = NAN3  # of the reference: feeds the attitude-rate feed-forward
    yaw_rate_rad_s: float = math.nan


@dataclass(slots=True)
class PositionOutput:
    attitude: AttitudeSetpoint
    velocity_sp_ned: Vec3  # after the speed limits; 0 on an axis whose velocity is not controlled
    acceleration_sp_ned: Vec3  # what the thrust vector was built from (before thrust saturation)
    thrust_ned_n: Vec3  # the saturated thrust vector, N; attitude.thrust_n is its norm
    finite: bool = True


@njit(cache=True)
def _nan_to_zero(x: float) -> float:
    return x if math.isfinite(x) else 0.0


@njit(cache=True)
def _add_if_not_nan(setpoint: float, addition: float) -> float:
    """PX4 ControlMath::addIfNotNan: a NaN set-point takes the addition, a NaN addition changes nothing."""
    if not math.isfinite(setpoint):
        return addition
    if math.isfinite(addition):
        return setpoint + addition
    return setpoint


@njit(cache=True)
def constrain_xy(v0: tuple[float, float], v1: tuple[float, float], max_norm: float) -> tuple[float, float]:
    """PX4 ControlMath::constrainXY: v0 + s·v1 with |·| ≤ max_norm, v0 (position P) has priority."""
    sx, sy = v0[0] + v1[0], v0[1] + v1[1]
    if math.hypot(sx, sy) <= max_norm:
        return sx, sy
    n0 = math.hypot(v0[0], v0[1])
    if n0 >= max_norm:
        return (v0[0] / n0 * max_norm, v0[1] / n0 * max_norm) if n0 > 0.0 else (0.0, 0.0)
    # |v0 + s v1| = max_norm, 0 ≤ s < 1: the positive root of a quadratic in s
    a = v1[0] * v1[0] + v1[1] * v1[1]
    b = 2.0 * (v0[0] * v1[0] + v0[1] * v1[1])
    c = n0 * n0 - max_norm * max_norm
    s = (-b + math.sqrt(max(b * b - 4.0 * a * c, 0.0))) / (2.0 * a)
    return v0[0] + s * v1[0], v0[1] + s * v1[1]


@njit(cache=True)
def limit_tilt(body_z: Vec3, max_rad: float) -> Vec3:
    """PX4 ControlMath::limitTilt against world up (NED (0, 0, 1) is body z level); body_z is unit."""
    cos_t = max(-1.0, min(1.0, body_z[2]))
    angle = min(math.acos(cos_t), max_rad)
    rx, ry = body_z[0], body_z[1]
    norm = math.hypot(rx, ry)
    if norm < 1e-9:  # exactly parallel: any horizontal direction
        rx, ry, norm = 1.0, 0.0, 1.0
    s = math.sin(angle) / norm
    return (s * rx, s * ry, math.cos(angle))


@njit(cache=True)
def bodyz_to_rotation(body_z: Vec3, yaw_rad: float):
    """PX4 ControlMath::bodyzToAttitude: the rotation body->NED with this body z axis and yaw."""
    bz = body_z
    norm = math.sqrt(bz[0] ** 2 + bz[1] ** 2 + bz[2] ** 2)
    bz = (0.0, 0.0, 1.0) if norm < 1e-9 else (bz[0] / norm, bz[1] / norm, bz[2] / norm)
    yc = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)  # desired yaw direction rotated by π/2
    bx = (yc[1] * bz[2] - yc[2] * bz[1], yc[2] * bz[0] - yc[0] * bz[2], yc[0] * bz[1] - yc[1] * bz[0])
    if bz[2] < 0.0:  # keep the nose to the front while upside down
        bx = (-bx[0], -bx[1], -bx[2])
    if abs(bz[2]) < 1e-6:  # thrust in the horizontal plane: yaw is undefined, pick x down
        bx = (0.0, 0.0, 1.0)
    nx = math.sqrt(bx[0] ** 2 + bx[1] ** 2 + bx[2] ** 2)
    bx = (bx[0] / nx, bx[1] / nx, bx[2] / nx)
    by = (bz[1] * bx[2] - bz[2] * bx[1], bz[2] * bx[0] - bz[0] * bx[2], bz[0] * bx[1] - bz[1] * bx[0])
    return ((bx[0], by[0], bz[0]), (bx[1], by[1], bz[1]), (bx[2], by[2], bz[2]))


@njit(cache=True)
def rotation_to_euler(r) -> Vec3:
    """ZYX Euler angles (φ, θ, ψ) of a rotation matrix body->NED (the same angles as model.quat_to_euler)."""
    phi = math.atan2(r[2][1], r[2][2])
    theta = math.asin(max(-1.0, min(1.0, -r[2][0])))
    psi = math.atan2(r[1][0], r[0][0])
    return phi, theta, psi


@njit(cache=True)
def _tilt_of(acc_ned: Vec3, yaw_rad: float) -> tuple[float, float]:
    """(φ, θ) of the attitude whose body z points along −(a − g) at this yaw."""
    roll, pitch, _ = rotation_to_euler(bodyz_to_rotation((-acc_ned[0], -acc_ned[1], GRAVITY_M_S2 - acc_ned[2]),
                                                         yaw_rad))
    return roll, pitch


@njit(cache=True)
def tilt_rate_feedforward(acc_ned: Vec3, jerk_ned: Vec3, yaw_rad: float, h_s: float = 0.01) -> tuple[float, float]:
    """(φ̇, θ̇) of the attitude whose body z points along −(a − g) while a changes at `jerk_ned`: the
    Euler rates an attitude law needs as η̇_d to follow the trajectory without lag (differential flatness,
    by a forward difference of `h_s` on the noise-free reference jerk)."""
    r0, p0 = _tilt_of(acc_ned, yaw_rad)
    r1, p1 = _tilt_of((acc_ned[0] + jerk_ned[0] * h_s, acc_ned[1] + jerk_ned[1] * h_s, acc_ned[2] + jerk_ned[2] * h_s),
                      yaw_rad)
    return (r1 - r0) / h_s, (p1 - p0) / h_s


@njit(cache=True)
def thrust_to_euler(thrust_ned_n: Vec3, yaw_rad: float, tilt_yaw_rad: float = math.nan):
    """Thrust vector (N, NED) and yaw -> (Euler attitude with body z = −thrust direction, |thrust|, that unit
    direction); with `tilt_yaw_rad` roll and pitch at that yaw (`thrust_to_attitude`)."""
    thrust = math.sqrt(thrust_ned_n[0] ** 2 + thrust_ned_n[1] ** 2 + thrust_ned_n[2] ** 2)
    body_z = (-thrust_ned_n[0], -thrust_ned_n[1], -thrust_ned_n[2])
    direction = (0.0, 0.0, 1.0) if thrust < 1e-9 else (body_z[0] / thrust, body_z[1] / thrust, body_z[2] / thrust)
    if not math.isfinite(tilt_yaw_rad):
        return rotation_to_euler(bodyz_to_rotation(body_z, yaw_rad)), thrust, direction
    roll, pitch, _ = rotation_to_euler(bodyz_to_rotation(body_z, tilt_yaw_rad))
    return (roll, pitch, yaw_rad), thrust, direction


def thrust_to_attitude(thrust_ned_n: Vec3, yaw_rad: float, tilt_yaw_rad: float = math.nan) -> AttitudeSetpoint:
    """Thrust vector (N, NED) and yaw -> Euler attitude with body z = −thrust direction, thrust = |vector|.

    With `tilt_yaw_rad` (the vehicle's yaw now), roll and pitch are those that point body z along the
    thrust at that yaw, and yaw is the set-point: an Euler-angle attitude law then tilts the right way
    while it is still turning to the yaw set-point (PX4's quaternion law gets this from its tilt priority)."""
    eta, thrust, direction = thrust_to_euler(thrust_ned_n, yaw_rad, tilt_yaw_rad)
    return AttitudeSetpoint(eta, thrust_n=thrust, body_z_ned=direction)


def target_attitude(sp: AttitudeSetpoint) -> Vec3:
    """The Euler attitude a set-point asks for as one rotation: body z along `body_z_ned` at the set-point's
    yaw when the position loop gave a direction (its `eta_rad` holds roll and pitch at the vehicle's yaw of
    the moment), else `eta_rad`. What ATTITUDE_TARGET carries and reports compare against."""
    return target_euler(sp.eta_rad, sp.body_z_ned)


@njit(cache=True)
def target_euler(eta_rad: Vec3, body_z_ned: Vec3) -> Vec3:
    """`target_attitude` of a set-point's `eta_rad` and `body_z_ned`."""
    if not (math.isfinite(body_z_ned[0]) and math.isfinite(body_z_ned[1]) and math.isfinite(body_z_ned[2])):
        return eta_rad
    return rotation_to_euler(bodyz_to_rotation(body_z_ned, eta_rad[2]))


@njit(cache=True)
def body_z_rate(acc_ned: Vec3, jerk_ned: Vec3) -> Vec3:
    """d/dt of the unit body z axis along −(a − g) while a changes at `jerk_ned` (differential flatness):
    ṅ = (ṡ − n (n·ṡ)) / |s| with s = g e3 − a, ṡ = −jerk."""
    s = (-acc_ned[0], -acc_ned[1], GRAVITY_M_S2 - acc_ned[2])
    norm = math.sqrt(s[0] ** 2 + s[1] ** 2 + s[2] ** 2)
    if norm < 1e-9:
        return 0.0, 0.0, 0.0
    n = (s[0] / norm, s[1] / norm, s[2] / norm)
    s_dot = (-jerk_ned[0], -jerk_ned[1], -jerk_ned[2])
    along = n[0] * s_dot[0] + n[1] * s_dot[1] + n[2] * s_dot[2]
    return (s_dot[0] - n[0] * along) / norm, (s_dot[1] - n[1] * along) / norm, (s_dot[2] - n[2] * along) / norm


class PositionController:
    """One PX4 PositionControl step per call (`position_step`, compiled); gains and airframe are read by
    reference each step (a change reaches the next step)."""

    def __init__(self, airframe: Airframe, gains: PositionGains | None = None):
        self.airframe = airframe
        self.gains = gains or PositionGains()
        self._args = LiveArgs(self._kernel_args, self.airframe, self.gains)
        self.reset()

    def reset(self, yaw_rad: float = 0.0) -> None:
        self.vel_int = (0.0, 0.0, 0.0)  # integral of the velocity loop, m/s² (PX4 _vel_int)
        self.yaw_rad = float(yaw_rad)
        self._vel_prev = NAN3  # NaN: no velocity yet to differentiate
        self._vel_dot = (0.0, 0.0, 0.0)
        self._notch = NOTCH_OFF

    def _kernel_args(self) -> tuple:
        g, af = self.gains, self.airframe
        gains = tuple(float(getattr(g, name)) for name in GAIN_ORDER)
        return gains, (float(af.f_max_n), float(af.hover_thrust_n))

    def thrust_limits_n(self) -> tuple[float, float, float]:
        """(min, max, horizontal margin) collective thrust in N."""
        full = 3.0 * self.airframe.f_max_n
        g = self.gains
        return g.thrust_min_frac * full, g.thrust_max_frac * full, g.thrust_xy_margin_frac * full

    def step(self, position_ned: Vec3, velocity_ned: Vec3, sp: PositionSetpoint, dt_s: float,
             accel_ned: Vec3 | None = None, yaw_now_rad: float = math.nan, spin_rad_s: float = 0.0) -> PositionOutput:
        """One cascade step. `accel_ned` (an estimate of v̇) feeds the D term; without it v is
        differentiated and low-passed at `vel_d_lp_hz` (PX4 MPC_VELD_LP). `yaw_now_rad`, the vehicle's
        yaw: roll and pitch are computed at it (`thrust_to_attitude`). `spin_rad_s`, the measured body z
        rate: spinning, the horizontal acceleration demand is notched at it (`notch.spin_notch`)."""
        gains, airframe = self._args.get()
        state = (self.vel_int, self.yaw_rad, self._vel_prev, self._vel_dot, self._notch)
        result = POSITION_STEP.call(
            float3(position_ned), float3(velocity_ned), NAN3 if accel_ned is None else float3(accel_ned),
            float3(sp.position_ned), float3(sp.velocity_ned), float3(sp.acceleration_ned), float(sp.yaw_rad),
            float3(sp.jerk_ned), float(sp.yaw_rate_rad_s), float(dt_s), float(yaw_now_rad), float(spin_rad_s),
            accel_ned is not None, gains, airframe, state)
        status, (eta, eta_dot, thrust_n, direction, direction_rate, vel_sp, acc_sp, thrust_ned), new_state = result
        if status == STEP_REFUSED:  # non-finite input: nothing advanced
            return self._safe_output()
        self.vel_int, yaw, self._vel_prev, self._vel_dot, self._notch = new_state
        if status == STEP_NOT_FINITE:  # the filters moved on; the integrator and the yaw did not
            return self._safe_output()
        self.yaw_rad = yaw
        attitude = AttitudeSetpoint(eta, eta_dot, thrust_n=thrust_n, body_z_ned=direction, body_z_rate_ned=direction_rate)
        return PositionOutput(attitude, vel_sp, acc_sp, thrust_ned)

    def kernel_args(self) -> tuple:
        """`position_step`'s gains, airframe and state, for a caller that runs the steps in compiled code
        (`sim.flight_kernels`); `take_kernel_state` keeps the state they leave (after `STEP_OK` steps only)."""
        gains, airframe = self._args.get()
        return gains, airframe, (self.vel_int, self.yaw_rad, self._vel_prev, self._vel_dot, self._notch)

    def take_kernel_state(self, state: tuple) -> None:
        self.vel_int, self.yaw_rad, self._vel_prev, self._vel_dot, self._notch = state

    def _safe_output(self) -> PositionOutput:
        """Level at the last yaw with hover thrust (within limits), state not advanced (`safe_setpoint`)."""
        eta, hover = SAFE_SETPOINT.call(float(self.yaw_rad), *self._args.get())
        return PositionOutput(AttitudeSetpoint(eta, thrust_n=hover), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                              (0.0, 0.0, -hover), finite=False)


@njit(cache=True)
def safe_setpoint(yaw_rad, gains, airframe):
    """What the position loop asks when its step gives nothing finite: level at the last yaw (0 when unknown),
    hover thrust within the thrust limits (0 when not finite). ((φ, θ, ψ), thrust N)."""
    thrust_min_frac, thrust_max_frac = gains[13], gains[14]  # GAIN_ORDER
    f_max_n, hover_n = airframe
    full = 3.0 * f_max_n
    hover = min(max(hover_n, thrust_min_frac * full), thrust_max_frac * full)
    if not math.isfinite(hover):
        hover = 0.0
    return (0.0, 0.0, yaw_rad if math.isfinite(yaw_rad) else 0.0), hover


GAIN_ORDER = ("pos_p_xy", "pos_p_z", "vel_p_xy", "vel_i_xy", "vel_d_xy", "vel_p_z", "vel_i_z", "vel_d_z", "vel_d_lp_hz",
              "max_vel_xy_m_s", "max_vel_up_m_s", "max_vel_down_m_s", "tilt_max_deg", "thrust_min_frac",
              "thrust_max_frac", "thrust_xy_margin_frac")
STEP_OK, STEP_NOT_FINITE, STEP_REFUSED = 0, 1, 2

COS_1DEG = math.cos(math.radians(1.0))


@njit(cache=True)
def _rate_feedforward(acc_sp, thrust, jerk, yaw_rate_sp, yaw_rad):
    """(η̇_d, ṅ_d) from the reference's jerk while the thrust vector is the unsaturated one; yaw rate as set.
    ṅ_d: the rate of the thrust direction itself (`body_z_rate`)."""
    yaw_rate = yaw_rate_sp if math.isfinite(yaw_rate_sp) else 0.0
    still = (0.0, 0.0, yaw_rate), (0.0, 0.0, 0.0)
    if not (math.isfinite(jerk[0]) and math.isfinite(jerk[1]) and math.isfinite(jerk[2])):
        return still
    wanted = (acc_sp[0], acc_sp[1], acc_sp[2] - GRAVITY_M_S2)  # the direction of the unlimited thrust
    norms = (math.sqrt(wanted[0] * wanted[0] + wanted[1] * wanted[1] + wanted[2] * wanted[2])
             * math.sqrt(thrust[0] * thrust[0] + thrust[1] * thrust[1] + thrust[2] * thrust[2]))
    if norms < 1e-9 or (wanted[0] * thrust[0] + wanted[1] * thrust[1] + wanted[2] * thrust[2]) / norms < COS_1DEG:
        return still  # tilt or thrust limited: the reference is not what is flown
    roll_rate, pitch_rate = tilt_rate_feedforward(acc_sp, jerk, yaw_rad)
    return (roll_rate, pitch_rate, yaw_rate), body_z_rate(acc_sp, jerk)


@njit(cache=True)
def position_step(position, velocity, accel, sp_position, sp_velocity, sp_acceleration, sp_yaw, sp_jerk,
                  sp_yaw_rate, dt_s, yaw_now_rad, spin_rad_s, has_accel, gains, airframe, state):
    """PX4 PositionControl in one call: P on position (+ velocity feed-forward, speed limits), PID on velocity
    (+ acceleration feed-forward), the spin notch, thrust with tilt limit and vertical priority, the anti-windups,
    thrust -> attitude and its rate feed-forward. Returns (status, outputs, the new state)."""
    (pos_p_xy, pos_p_z, vel_p_xy, vel_i_xy, vel_d_xy, vel_p_z, vel_i_z, vel_d_z, vel_d_lp_hz, max_vel_xy,
     max_vel_up, max_vel_down, tilt_max_deg, thrust_min_frac, thrust_max_frac, thrust_xy_margin_frac) = gains
    f_max_n, hover_n = airframe
    vel_int, yaw_state, vel_prev, vel_dot_state, notch = state
    yaw = sp_yaw if math.isfinite(sp_yaw) else yaw_state
    acc_in = accel if has_accel else (0.0, 0.0, 0.0)
    finite = math.isfinite(yaw) and math.isfinite(dt_s)
    for i in range(3):
        finite = finite and math.isfinite(position[i]) and math.isfinite(velocity[i]) and math.isfinite(acc_in[i])
    nothing = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
               (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    if not finite or dt_s <= 0.0:
        return 2, nothing, state

    # the velocity's derivative for the D term: the estimate given, or v differentiated and low-passed (MPC_VELD_LP)
    if has_accel:
        vel_dot = accel
    elif not math.isfinite(vel_prev[0]):  # the first step: nothing to differentiate yet
        vel_dot = vel_dot_state
    else:
        alpha = 1.0 - math.exp(-2.0 * math.pi * vel_d_lp_hz * dt_s)
        vel_dot = (vel_dot_state[0] + alpha * ((velocity[0] - vel_prev[0]) / dt_s - vel_dot_state[0]),
                   vel_dot_state[1] + alpha * ((velocity[1] - vel_prev[1]) / dt_s - vel_dot_state[1]),
                   vel_dot_state[2] + alpha * ((velocity[2] - vel_prev[2]) / dt_s - vel_dot_state[2]))
    new_vel_prev = vel_prev if has_accel else velocity
    new_vel_dot = vel_dot_state if has_accel else vel_dot

    # _positionControl: P on position plus velocity feed-forward, then the speed limits
    p_gain = (pos_p_xy, pos_p_xy, pos_p_z)
    vel_p = [(sp_position[i] - position[i]) * p_gain[i] for i in range(3)]
    vel_sp = [_add_if_not_nan(sp_velocity[i], vel_p[i]) for i in range(3)]
    vel_p = [_nan_to_zero(v) for v in vel_p]
    if math.isfinite(vel_sp[0]) and math.isfinite(vel_sp[1]):
        vel_sp[0], vel_sp[1] = constrain_xy((vel_p[0], vel_p[1]), (vel_sp[0] - vel_p[0], vel_sp[1] - vel_p[1]),
                                             max_vel_xy)
    else:
        for i in range(2):
            if math.isfinite(vel_sp[i]):
                vel_sp[i] = max(-max_vel_xy, min(max_vel_xy, vel_sp[i]))
    if math.isfinite(vel_sp[2]):
        vel_sp[2] = max(-max_vel_up, min(max_vel_down, vel_sp[2]))

    # _velocityControl: PID on velocity, added to the acceleration feed-forward
    kp, ki, kd = (vel_p_xy, vel_p_xy, vel_p_z), (vel_i_xy, vel_i_xy, vel_i_z), (vel_d_xy, vel_d_xy, vel_d_z)
    vel_err = [vel_sp[i] - velocity[i] for i in range(3)]  # NaN where velocity is not controlled
    acc_sp = [_nan_to_zero(_add_if_not_nan(sp_acceleration[i],
                                           vel_err[i] * kp[i] + vel_int[i] - vel_dot[i] * kd[i])) for i in range(3)]
    acc_sp[0], acc_sp[1], new_notch = spin_notch(acc_sp[0], acc_sp[1], spin_rad_s, dt_s, notch)

    # _accelerationControl: tilt-limited body z from a − g, thrust projected on it, ≥ thrust_min
    full = 3.0 * f_max_n
    thr_min, thr_max, thr_margin = thrust_min_frac * full, thrust_max_frac * full, thrust_xy_margin_frac * full
    specific = (-acc_sp[0], -acc_sp[1], GRAVITY_M_S2 - acc_sp[2])  # −(a − g): body z direction
    norm = math.sqrt(specific[0] ** 2 + specific[1] ** 2 + specific[2] ** 2)
    body_z = (0.0, 0.0, 1.0) if norm < 1e-9 else (specific[0] / norm, specific[1] / norm, specific[2] / norm)
    body_z = limit_tilt(body_z, math.radians(tilt_max_deg))
    collective = hover_n * (GRAVITY_M_S2 - acc_sp[2]) / GRAVITY_M_S2 / body_z[2]  # thrust that gives a_z
    collective = max(collective, thr_min)
    thrust = [-body_z[0] * collective, -body_z[1] * collective, -body_z[2] * collective]

    # anti-windup, vertical: no integration in the saturated direction (NED: thrust z < 0 is up)
    if (thrust[2] >= -thr_min and vel_err[2] >= 0.0) or (thrust[2] <= -thr_max and vel_err[2] <= 0.0):
        vel_err[2] = 0.0
    # vertical priority: keep a horizontal margin, give the rest to z, then what is left to xy
    t_xy = math.hypot(thrust[0], thrust[1])
    allocated_xy = min(t_xy, thr_margin)
    thrust[2] = max(thrust[2], -math.sqrt(max(thr_max * thr_max - allocated_xy * allocated_xy, 0.0)))
    t_xy_max = math.sqrt(max(thr_max * thr_max - thrust[2] * thrust[2], 0.0))
    if t_xy > t_xy_max:
        thrust[0], thrust[1] = thrust[0] / t_xy * t_xy_max, thrust[1] / t_xy * t_xy_max
    # anti-windup, horizontal: PX4's tracking on the acceleration the saturated thrust produces
    produced = (thrust[0] * GRAVITY_M_S2 / hover_n, thrust[1] * GRAVITY_M_S2 / hover_n)
    if acc_sp[0] ** 2 + acc_sp[1] ** 2 > produced[0] ** 2 + produced[1] ** 2:
        limited = produced
    else:
        limited = (acc_sp[0], acc_sp[1])
    arw_gain = 2.0 / vel_p_xy if vel_p_xy > 0.0 else 0.0
    for i in range(2):
        vel_err[i] -= arw_gain * (acc_sp[i] - limited[i])

    # thrust -> attitude (roll and pitch at the vehicle's yaw) and its rate feed-forward
    thrust_t = (thrust[0], thrust[1], thrust[2])
    eta, thrust_n, direction = thrust_to_euler(thrust_t, yaw, yaw_now_rad)
    acc_t = (acc_sp[0], acc_sp[1], acc_sp[2])
    eta_dot, direction_rate = _rate_feedforward(acc_t, thrust_t, sp_jerk, sp_yaw_rate,
                                                yaw_now_rad if math.isfinite(yaw_now_rad) else yaw)
    vel_out = (_nan_to_zero(vel_sp[0]), _nan_to_zero(vel_sp[1]), _nan_to_zero(vel_sp[2]))
    outputs = (eta, eta_dot, thrust_n, direction, direction_rate, vel_out, acc_t, thrust_t)
    ok = math.isfinite(thrust_n)
    for i in range(3):
        ok = (ok and math.isfinite(eta[i]) and math.isfinite(thrust_t[i]) and math.isfinite(acc_t[i])
              and math.isfinite(vel_out[i]))
    if not ok:
        return 1, outputs, (vel_int, yaw_state, new_vel_prev, new_vel_dot, new_notch)
    new_int = [vel_int[0], vel_int[1], vel_int[2]]
    for i in range(3):
        if math.isfinite(vel_err[i]):
            new_int[i] += vel_err[i] * ki[i] * dt_s
    new_int[2] = max(-GRAVITY_M_S2, min(GRAVITY_M_S2, new_int[2]))  # PX4: |∫| ≤ g
    return 0, outputs, ((new_int[0], new_int[1], new_int[2]), yaw, new_vel_prev, new_vel_dot, new_notch)


POSITION_STEP = DirectCall(position_step)
SAFE_SETPOINT = DirectCall(safe_setpoint)
