"""The plant's physics, compiled: the one implementation of the simulator's math.

Torque maps (9) and (11), the rotor table, the derivatives (eq 1/7 + 2 + 15 on the Euler state, the 6-DOF
body), classical RK4, the actuators, the ground and the battery are Numba `@njit(cache=True)` functions over
float64 arrays, and `physics_step` runs all RK4 sub-steps of one control period in one call. `dynamics.py`,
`rotors.py`, `integrate.py`, `battery.py` and `world.py` are the Python side: they pack parameters, resolve
faults and call these functions; none repeats their math.

- One module on purpose: Numba's cache notices edits to the file of a cached function only, not to the
  files of the functions it calls, and it freezes module globals into the cache; so the compiled math,
  its constants and its callees all live here, and values from other modules (g) come in `params`.
- No fastmath: each operation rounds as it does interpreted, in the same order. With NUMBA_DISABLE_JIT=1
  this same source runs as plain Python (benchmarks/bench_sim.py times both; tests/sim/test_physics.py
  checks that they agree bit for bit).
- The functions Python calls have explicit signatures: compiled (or loaded from the cache in
  `__pycache__`) at import, and never recompiled for other argument types.

Layouts (indices into the arrays; the Python side packs them with these names):
params  `P_*`: the plant (PlantParams.packed())    rotors  `R_*` columns, one row per rotor (rotor_geometry)
inputs  `U_*`: held over one sub-step               buffer  `B_*`: actuators, ground contact, then the state
schedule `S_*` columns, one row per sub-step: the faults resolved in Python (FaultSet.schedule)
noise   `N_*`: the IMU's (sensors.Imu)
"""
from __future__ import annotations

import math

import numpy as np
from autopilot.jit import float64, int64, njit, types, void

PLANTS = ("ideal", "stand", "free")
IDEAL, STAND, FREE = 0, 1, 2  # the plant argument: an index into PLANTS
# The state: [φ θ ψ ωx ωy ωz] (ideal, stand); [pn pe pd vn ve vd qw qx qy qz ωx ωy ωz] (free: NED, body FRD).

P_JX, P_JY, P_JZ = 0, 1, 2  # diagonal inertia, kg m²
P_L1, P_L2, P_L3, P_K = 3, 4, 5, 6  # the arms (m) and the rotors' torque/thrust ratio k (m) of eq (9)
P_MASS = 7  # kg
P_YAW_DRAG = 8  # free body's yaw drag, N m s
P_FRICTION = 9  # 3: the stand's bearing friction per axis, N m s
P_DRAG_LIN = 12  # 3: body drag on the airspeed per body axis, N s/m
P_DRAG_QUAD = 15  # 3: N s²/m²
P_F_MAX = 18  # thrust limit, N
P_TILT_MAX = 19  # servo range ±, rad
P_MOTOR_TAU = 20  # motor first-order lag, s (≤ 0: none)
P_TILT_RATE = 21  # servo rate limit, rad/s
P_GRAVITY = 22  # m/s²
P_AIR_DENSITY = 23  # kg/m³ (rotor power)
P_SIZE = 24

R_POS = 0  # 3: where the rotor is, body FRD, m
R_AXIS = 3  # 3: its thrust axis u₀ at zero tilt
R_SWING = 6  # 3: t × u₀ for its tilt axis t
R_REACT = 9  # −spin·k: the reaction torque per newton along u
R_TILTS = 10  # 1.0 if the servo tilts it
R_DISK_AREA = 11  # m² (rotor power)
R_SIZE = 12

U_TORQUE = 0  # 3: body torque, N m
U_FORCE = 3  # 3: body force, N (free plant)
U_WIND = 6  # 3: wind NED, m/s (free plant)
U_RHO = 9  # 3: the lumped disturbance ρ of eq (7), rad/s²
U_SIZE = 12

B_MOTOR = 0  # 3: motor thrusts, N
B_SERVO = 3  # tail tilt α, rad
B_AIRBORNE = 4  # 1.0 once above AIRBORNE_M since the last touchdown
B_TOUCHDOWN = 5  # vertical speed of the last touchdown, m/s (NaN: none yet)
B_UNREPORTED = 6  # 1.0 until World.take_touchdown reports it
B_STATE = 7  # the plant state from here on (6 or 13 values)

S_FACTOR = 0  # 3: motor effectiveness 0..1 (motor_loss, motor_off)
S_HELD = 3  # 1.0: a faulty servo is held at S_ANGLE instead of following its command
S_ANGLE = 4  # rad
S_SIZE = 5

BAT_CONSUMED = 0  # mAh
BAT_CURRENT = 1  # A
BAT_VOLTAGE = 2  # terminal voltage, V
BAT_DRAIN = 3  # SIM_BAT_DRAIN: charge is used this many times faster
BAT_CAPACITY = 4  # the pack (autopilot.control.profiles.Battery): mAh
BAT_CELLS = 5
BAT_RESISTANCE = 6  # whole pack, ohm
BAT_AVIONICS = 7  # constant avionics current, A
BAT_EFFICIENCY = 8  # electrical → ideal rotor power
BAT_SIZE = 9

N_BIAS = 0  # 3: gyro bias, rad/s
N_GYRO = 3  # white noise σ: gyro rad/s, accelerometer m/s², magnetometer gauss
N_ACCEL = 4
N_MAG = 5
N_GYRO_TOP = 6  # the gyro's full scale, rad/s
N_FIELD = 7  # 3: the earth's field NED, gauss
N_SIZE = 10

# Resting LiPo cell voltage vs state of charge (typical discharge curve at low C).
LIPO_OCV_V = ((0.0, 3.27), (0.05, 3.61), (0.1, 3.69), (0.2, 3.73), (0.3, 3.77), (0.4, 3.79), (0.5, 3.82),
              (0.6, 3.87), (0.7, 3.92), (0.8, 3.97), (0.9, 4.06), (1.0, 4.20))
_OCV_SOC = tuple([s for s, _ in LIPO_OCV_V])
_OCV_V = tuple([v for _, v in LIPO_OCV_V])

AIRBORNE_M = 0.05  # above this height a return to the ground counts as a touchdown


@njit(cache=True)
def clamp(v, lo, hi):
    """min(max(v, lo), hi) as Python computes it (a NaN passes through)."""
    if lo > v:
        v = lo
    if hi < v:
        v = hi
    return v


# --- torque and force of the rotors ---------------------------------------------------------------------
@njit(cache=True)
def torque_eq11(p, f1, f2, f3, alpha):
    """τ = A(α) f of eq (11): the paper's HILS map, eq (9) without the −k f3 sinα pitch term;
    A(α) = [[l1, −l1, 0], [−l2, −l2, λ1], [−k, −k, λ2]] with λ1 = l3 cosα, λ2 = k cosα − l3 sinα (eq 14)."""
    l1, l2, l3, k = p[P_L1], p[P_L2], p[P_L3], p[P_K]
    ca, sa = math.cos(alpha), math.sin(alpha)
    lambda1 = l3 * ca
    lambda2 = k * ca - l3 * sa
    return (l1 * f1 + -l1 * f2 + 0.0 * f3,
            -l2 * f1 + -l2 * f2 + lambda1 * f3,
            -k * f1 + -k * f2 + lambda2 * f3)


@njit(cache=True)
def torque_eq9(p, f1, f2, f3, alpha):
    """The full torque map of eq (9), with the −k f3 sinα pitch term."""
    l1, l2, l3, k = p[P_L1], p[P_L2], p[P_L3], p[P_K]
    ca, sa = math.cos(alpha), math.sin(alpha)
    return (l1 * (f1 - f2),
            l3 * f3 * ca - l2 * (f1 + f2) - k * f3 * sa,
            k * f3 * ca - k * (f1 + f2) - l3 * f3 * sa)


@njit(void(float64[:, ::1], float64, float64, float64, float64, float64[::1]), cache=True)
def rotor_wrench(rotors, f1, f2, f3, alpha, out):
    """The free plant's wrench from the rotor table into out[0:6] = (body torque N m, body force N).

    Rotor i pushes Fᵢ = Tᵢ uᵢ(α) at rᵢ and twists the body by −spinᵢ kᵢ Tᵢ uᵢ (the reaction to the drag
    torque on its propeller): τ = Σ rᵢ × Fᵢ − spinᵢ kᵢ Tᵢ uᵢ, F = Σ Fᵢ. A tilting rotor's axis turns by α
    about its tilt axis t ⟂ u₀ (Rodrigues): u(α) = cosα u₀ + sinα (t × u₀)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    thrust = (f1, f2, f3)
    tx = ty = tz = fx = fy = fz = 0.0
    for i in range(min(rotors.shape[0], 3)):
        r = rotors[i]
        px, py, pz = r[R_POS], r[R_POS + 1], r[R_POS + 2]
        ux, uy, uz = r[R_AXIS], r[R_AXIS + 1], r[R_AXIS + 2]
        if r[R_TILTS] != 0.0:
            ux, uy, uz = (ca * ux + sa * r[R_SWING], ca * uy + sa * r[R_SWING + 1],
                          ca * uz + sa * r[R_SWING + 2])
        t, react = thrust[i], r[R_REACT]
        gx, gy, gz = t * ux, t * uy, t * uz
        fx += gx
        fy += gy
        fz += gz
        tx += py * gz - pz * gy + react * gx
        ty += pz * gx - px * gz + react * gy
        tz += px * gy - py * gx + react * gz
    out[0], out[1], out[2] = tx, ty, tz
    out[3], out[4], out[5] = fx, fy, fz


@njit(void(int64, float64[::1], float64[:, ::1], float64, float64, float64, float64, float64[::1]), cache=True)
def plant_wrench(plant, p, rotors, f1, f2, f3, alpha, u):
    """The rotors' body torque (and force) into u[U_TORQUE], u[U_FORCE], held over one sub-step:
    ideal eq (11) with signed forces, stand eq (9), free the rotor table."""
    if plant == FREE:
        rotor_wrench(rotors, f1, f2, f3, alpha, u[U_TORQUE:U_FORCE + 3])
        return
    if plant == IDEAL:
        tx, ty, tz = torque_eq11(p, f1, f2, f3, alpha)
    else:
        tx, ty, tz = torque_eq9(p, f1, f2, f3, alpha)
    u[U_TORQUE], u[U_TORQUE + 1], u[U_TORQUE + 2] = tx, ty, tz
    u[U_FORCE], u[U_FORCE + 1], u[U_FORCE + 2] = 0.0, 0.0, 0.0


# --- derivatives ------------------------------------------------------------------------------------------
@njit(cache=True)
def rate_dynamics(wx, wy, wz, u, p, cx, cy, cz):
    """ω̇ = J⁻¹(τ − ω×Jω − c ω) + ρ (eq 1/7, with viscous friction c per axis)."""
    jx, jy, jz = p[P_JX], p[P_JY], p[P_JZ]
    return (((jy - jz) * wy * wz + u[U_TORQUE] - cx * wx) / jx + u[U_RHO],
            ((jz - jx) * wx * wz + u[U_TORQUE + 1] - cy * wy) / jy + u[U_RHO + 1],
            ((jx - jy) * wx * wy + u[U_TORQUE + 2] - cz * wz) / jz + u[U_RHO + 2])


@njit(cache=True)
def euler_derivative(x, u, p, cx, cy, cz, out):
    """[η̇, ω̇] on the Euler state: η̇ = R(η) ω of eq (2)/(3) (ZYX), ω̇ of eq (1)/(7)."""
    phi, theta = x[0], x[1]
    wx, wy, wz = x[3], x[4], x[5]
    sp, cp = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    tt = math.sin(theta) / ct
    a = sp * wy + cp * wz
    out[0] = wx + tt * a
    out[1] = cp * wy - sp * wz
    out[2] = a / ct
    out[3], out[4], out[5] = rate_dynamics(wx, wy, wz, u, p, cx, cy, cz)


@njit(cache=True)
def quat_to_rotation(qw, qx, qy, qz):
    """Rotation matrix body->NED of the unit quaternion (w, x, y, z), as rows."""
    return ((1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy)),
            (2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx)),
            (2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)))


@njit(cache=True)
def matvec(m, vx, vy, vz):
    return (m[0][0] * vx + m[0][1] * vy + m[0][2] * vz,
            m[1][0] * vx + m[1][1] * vy + m[1][2] * vz,
            m[2][0] * vx + m[2][1] * vy + m[2][2] * vz)


@njit(cache=True)
def mat_t_vec(m, vx, vy, vz):
    """mᵀ v."""
    return (m[0][0] * vx + m[1][0] * vy + m[2][0] * vz,
            m[0][1] * vx + m[1][1] * vy + m[2][1] * vz,
            m[0][2] * vx + m[1][2] * vy + m[2][2] * vz)


@njit(cache=True)
def free_derivative(x, u, p, out):
    """6-DOF rigid body: gravity, rotor wrench, body drag on the airspeed (v − wind), yaw drag,
    ω̇ as on the stand, q̇ = ½ q⊗ω."""
    vn, ve, vd = x[3], x[4], x[5]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    rot = quat_to_rotation(qw, qx, qy, qz)
    ax, ay, az = mat_t_vec(rot, vn - u[U_WIND], ve - u[U_WIND + 1], vd - u[U_WIND + 2])  # body airspeed
    c1, c2 = P_DRAG_LIN, P_DRAG_QUAD
    fn, fe, fd = matvec(rot, u[U_FORCE] - (p[c1] + p[c2] * abs(ax)) * ax,
                        u[U_FORCE + 1] - (p[c1 + 1] + p[c2 + 1] * abs(ay)) * ay,
                        u[U_FORCE + 2] - (p[c1 + 2] + p[c2 + 2] * abs(az)) * az)
    m = p[P_MASS]
    out[0], out[1], out[2] = vn, ve, vd
    out[3], out[4], out[5] = fn / m, fe / m, fd / m + p[P_GRAVITY]
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    out[10], out[11], out[12] = rate_dynamics(wx, wy, wz, u, p, 0.0, 0.0, p[P_YAW_DRAG])


@njit(void(int64, float64[::1], float64[::1], float64[::1], float64[::1]), cache=True)
def derivative(plant, x, u, p, out):
    """ẋ of the plant into `out`: ideal = eq (15) + eq (2) with τ of eq (11), the paper's HILS model;
    stand = the 3-DOF gimbal, pivot at the centre of mass (gravity carried by it), τ of eq (9) and bearing
    friction; free = the 6-DOF body."""
    if plant == FREE:
        free_derivative(x, u, p, out)
    elif plant == STAND:
        euler_derivative(x, u, p, p[P_FRICTION], p[P_FRICTION + 1], p[P_FRICTION + 2], out)
    else:
        euler_derivative(x, u, p, 0.0, 0.0, 0.0, out)


# --- integration -----------------------------------------------------------------------------------------
@njit(void(int64, float64[::1], float64, float64[::1], float64[::1], float64[:, ::1]), cache=True)
def rk4_step(plant, x, dt, u, p, work):
    """One classical RK4 step of ẋ = derivative(x, u) in place, u held over dt; `work` ≥ 5 rows of len(x)."""
    n = x.shape[0]
    h = 0.5 * dt
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    derivative(plant, x, u, p, k1)
    for i in range(n):
        xt[i] = x[i] + h * k1[i]
    derivative(plant, xt, u, p, k2)
    for i in range(n):
        xt[i] = x[i] + h * k2[i]
    derivative(plant, xt, u, p, k3)
    for i in range(n):
        xt[i] = x[i] + dt * k3[i]
    derivative(plant, xt, u, p, k4)
    s = dt / 6.0
    for i in range(n):
        x[i] = x[i] + s * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


# --- actuators and ground --------------------------------------------------------------------------------
@njit(cache=True)
def actuate(plant, buf, f1, f2, f3, tilt, dt, schedule, k, p):
    """Motors and servo over one sub-step: thrust limits (signed on the ideal plant), a motor fault's factor,
    the motors' first-order lag; the servo clamped to its range and rate limited, or held by a fault."""
    ideal = plant == IDEAL
    f_max, tau = p[P_F_MAX], p[P_MOTOR_TAU]
    lo = -f_max if ideal else 0.0
    command = (f1, f2, f3)
    for i in range(3):
        target = clamp(command[i], lo, f_max) * schedule[k, S_FACTOR + i]
        if ideal or tau <= 0.0:
            buf[B_MOTOR + i] = target
        else:
            buf[B_MOTOR + i] += (target - buf[B_MOTOR + i]) * (1.0 - math.exp(-dt / tau))
    if schedule[k, S_HELD] != 0.0:
        buf[B_SERVO] = schedule[k, S_ANGLE]
        return
    target = clamp(tilt, -p[P_TILT_MAX], p[P_TILT_MAX])
    if ideal:
        buf[B_SERVO] = target
    else:
        max_step = p[P_TILT_RATE] * dt
        buf[B_SERVO] += clamp(target - buf[B_SERVO], -max_step, max_step)


@njit(cache=True)
def ground_and_normalise(x, before, dt, buf):
    """The free body after a sub-step: unit quaternion, and flat ground at pd = 0 (NED down) that it cannot
    go through; a landing there stops it and records the touchdown speed."""
    norm = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= norm
    if x[2] < -AIRBORNE_M:
        buf[B_AIRBORNE] = 1.0
    if x[2] >= 0.0:
        if x[5] > 0.0:  # resting or landing: the ground stops the body and holds its place and attitude
            if buf[B_AIRBORNE] != 0.0:  # back-extrapolate the sub-step's overshoot to the speed at pd = 0
                accel = (x[5] - before[5]) / dt
                v2 = x[5] * x[5] - 2.0 * accel * x[2]
                buf[B_TOUCHDOWN] = math.sqrt(v2 if v2 > 0.0 else 0.0)
                buf[B_UNREPORTED] = 1.0
                buf[B_AIRBORNE] = 0.0
            x[0], x[1], x[3], x[4], x[5] = before[0], before[1], 0.0, 0.0, 0.0
            x[6], x[7], x[8], x[9] = before[6], before[7], before[8], before[9]
            x[10] = x[11] = x[12] = 0.0
        x[2] = 0.0


# --- battery ---------------------------------------------------------------------------------------------
@njit(float64(float64, float64, float64), cache=True)
def rotor_power_w(thrust_n, disk_area_m2, air_density_kg_m3):
    """Ideal induced power of a hovering rotor (momentum theory): P = T^1.5 / sqrt(2 ρ A)."""
    t = abs(thrust_n)
    return t * math.sqrt(t) / math.sqrt(2.0 * air_density_kg_m3 * disk_area_m2)


@njit(float64(float64), cache=True)
def cell_ocv_v(soc):
    """Open-circuit cell voltage, linear between the points of LIPO_OCV_V (soc clamped to 0..1)."""
    soc = clamp(soc, 0.0, 1.0)
    lo, hi = 0, len(_OCV_SOC)  # bisect_right
    while lo < hi:
        mid = (lo + hi) // 2
        if soc < _OCV_SOC[mid]:
            hi = mid
        else:
            lo = mid + 1
    i = min(lo, len(_OCV_SOC) - 1)
    s0, v0, s1, v1 = _OCV_SOC[i - 1], _OCV_V[i - 1], _OCV_SOC[i], _OCV_V[i]
    return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)


@njit(float64(float64[::1]), cache=True)
def battery_soc(b):
    """State of charge 0..1 of the pack `b` (BAT_*)."""
    soc = 1.0 - b[BAT_CONSUMED] / b[BAT_CAPACITY]
    return soc if soc > 0.0 else 0.0


@njit(float64(float64[::1]), cache=True)
def open_circuit_v(b):
    return b[BAT_CELLS] * cell_ocv_v(battery_soc(b))


@njit(void(float64[::1], float64, float64), cache=True)
def battery_step(b, dt, rotor_power_w_total):
    """One period of the pack under the rotors' ideal power plus the avionics: the terminal voltage V solves
    V² − (E − R I_av) V + R P = 0 (the larger root; past the discriminant's zero the pack collapses to
    half its voltage), I = I_av + P / V, and the charge used grows by I dt (× the drain factor)."""
    r, i_av = b[BAT_RESISTANCE], b[BAT_AVIONICS]
    p_elec = rotor_power_w_total / b[BAT_EFFICIENCY]
    e = open_circuit_v(b) - r * i_av
    disc = e * e - 4.0 * r * p_elec
    b[BAT_VOLTAGE] = 0.5 * (e + math.sqrt(disc)) if disc > 0 else 0.5 * e
    b[BAT_CURRENT] = i_av + p_elec / b[BAT_VOLTAGE]
    b[BAT_CONSUMED] += b[BAT_CURRENT] * dt * b[BAT_DRAIN] / 3.6


# --- one control period ----------------------------------------------------------------------------------
@njit(void(int64, float64[::1], float64[::1], float64[:, ::1], float64[::1], float64[:, ::1], float64, float64,
           float64, float64, float64, int64, int64, float64, float64, float64, float64, float64, float64), cache=True)
def physics_step(plant, buf, battery, schedule, p, rotors, f1, f2, f3, tilt, period_s, k_from, k_to,
                 rho_x, rho_y, rho_z, wind_n, wind_e, wind_d):
    """Sub-steps k_from..k_to−1 of one control period of `period_s`, in len(schedule) sub-steps, with the
    commands (N, rad), ρ and the wind held (zero-order hold): actuators, wrench, RK4, and for the free
    plant the unit quaternion and the ground; the call that ends the period (k_to = len(schedule)) also
    drains the battery (BAT_*; an empty array: none) by the rotors' power at its end. Changes `buf`
    (actuators, contact, state) and `battery` in place."""
    substeps = schedule.shape[0]
    dt = period_s / substeps
    x = buf[B_STATE:]
    work = np.empty((6, x.shape[0]))
    before = work[5]
    u = np.empty(U_SIZE)
    u[U_WIND], u[U_WIND + 1], u[U_WIND + 2] = wind_n, wind_e, wind_d
    u[U_RHO], u[U_RHO + 1], u[U_RHO + 2] = rho_x, rho_y, rho_z
    for k in range(k_from, k_to):
        actuate(plant, buf, f1, f2, f3, tilt, dt, schedule, k, p)
        plant_wrench(plant, p, rotors, buf[B_MOTOR], buf[B_MOTOR + 1], buf[B_MOTOR + 2], buf[B_SERVO], u)
        for i in range(x.shape[0]):  # (a loop: `before[:] = x` would add seconds to the compile)
            before[i] = x[i]
        rk4_step(plant, x, dt, u, p, work)
        if plant == FREE:
            ground_and_normalise(x, before, dt, buf)
    if k_to == substeps and battery.shape[0] > 0:
        power = 0.0
        for i in range(min(rotors.shape[0], 3)):
            power += rotor_power_w(buf[B_MOTOR + i], rotors[i, R_DISK_AREA], p[P_AIR_DENSITY])
        battery_step(battery, period_s, power)


@njit(types.UniTuple(float64, 3)(int64, float64[::1], float64[::1], float64[:, ::1], float64, float64, float64),
      cache=True)
def specific_force_ned(plant, buf, p, rotors, wind_n, wind_e, wind_d):
    """What an accelerometer measures, in NED: a − g (at rest, or an attitude plant: (0, 0, −g))."""
    g = p[P_GRAVITY]
    if plant != FREE:
        return 0.0, 0.0, -g
    x = buf[B_STATE:]
    u = np.zeros(U_SIZE)
    u[U_WIND], u[U_WIND + 1], u[U_WIND + 2] = wind_n, wind_e, wind_d
    plant_wrench(plant, p, rotors, buf[B_MOTOR], buf[B_MOTOR + 1], buf[B_MOTOR + 2], buf[B_SERVO], u)
    d = np.empty(x.shape[0])
    derivative(plant, x, u, p, d)
    if x[2] >= 0.0 and d[5] >= 0.0:  # on the ground
        return 0.0, 0.0, -g
    return d[3], d[4], d[5] - g


# --- the IMU's view of the state -------------------------------------------------------------------------
@njit(cache=True)
def saturate(x, top):
    """A reading clipped at the full scale; NaN stays NaN (a diverged plant must not read as full scale)."""
    return x if x != x else max(-top, min(top, x))


@njit(cache=True)
def euler_quaternion(phi, theta, psi):
    """The unit quaternion (w, x, y, z) body->NED of ZYX Euler angles."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


@njit(cache=True)
def imu_reading(rot, wx, wy, wz, fn, fe, fd, z, row, noise):
    """Body-frame gyro, accelerometer and magnetometer of the true rates and the NED specific force and
    field, with white noise σ × z[row] (9 standard normals), a gyro bias, and the gyro's full scale."""
    ax, ay, az = mat_t_vec(rot, fn, fe, fd)
    mx, my, mz = mat_t_vec(rot, noise[N_FIELD], noise[N_FIELD + 1], noise[N_FIELD + 2])
    sg, sa, sm, top = noise[N_GYRO], noise[N_ACCEL], noise[N_MAG], noise[N_GYRO_TOP]
    bx, by, bz = noise[N_BIAS], noise[N_BIAS + 1], noise[N_BIAS + 2]
    return ((saturate(wx + bx + sg * z[row, 0], top), saturate(wy + by + sg * z[row, 1], top),
             saturate(wz + bz + sg * z[row, 2], top)),
            (ax + sa * z[row, 3], ay + sa * z[row, 4], az + sa * z[row, 5]),
            (mx + sm * z[row, 6], my + sm * z[row, 7], mz + sm * z[row, 8]))


@njit(cache=True)
def imu_sample(plant, buf, p, rotors, wind_n, wind_e, wind_d, z, row, noise):
    """`imu_reading` of the plant's own state: its attitude and rates, and the specific force."""
    x = buf[B_STATE:]
    if plant == FREE:
        rot = quat_to_rotation(x[6], x[7], x[8], x[9])
        wx, wy, wz = x[10], x[11], x[12]
    else:
        qw, qx, qy, qz = euler_quaternion(x[0], x[1], x[2])
        rot = quat_to_rotation(qw, qx, qy, qz)
        wx, wy, wz = x[3], x[4], x[5]
    fn, fe, fd = specific_force_ned(plant, buf, p, rotors, wind_n, wind_e, wind_d)
    return imu_reading(rot, wx, wy, wz, fn, fe, fd, z, row, noise)


@njit(cache=True)
def imu_latency(ring, calls, gyro, accel, mag):
    """The IMU's latency in whole periods: keeps this reading in `ring` (one row per period of latency, and
    one) and returns the reading of len(ring) − 1 calls ago, the first one until there is one. calls[0]
    counts the calls."""
    n = calls[0]
    size = ring.shape[0]
    slot = ring[n % size]
    slot[0], slot[1], slot[2] = gyro
    slot[3], slot[4], slot[5] = accel
    slot[6], slot[7], slot[8] = mag
    calls[0] = n + 1
    r = ring[max(0, n - size + 1) % size]
    return (r[0], r[1], r[2]), (r[3], r[4], r[5]), (r[6], r[7], r[8])


@njit(cache=True)
def imu_delivered(plant, buf, p, rotors, wind_n, wind_e, wind_d, z, row, noise, ring, calls):
    """What the IMU delivers this period: `imu_sample` through its latency (`imu_latency`)."""
    gyro, accel, mag = imu_sample(plant, buf, p, rotors, wind_n, wind_e, wind_d, z, row, noise)
    return imu_latency(ring, calls, gyro, accel, mag)


# --- the disturbance's random part ------------------------------------------------------------------------
@njit(void(float64[:, ::1], float64, float64[::1], float64[::1], float64[:, ::1]), cache=True)
def ou_filter(z, a, gain, zi, out):
    """The Ornstein–Uhlenbeck process of `disturbances.Disturbance` over a block, per column i:
    out[k, i] = gain[i] z[k, i] + a out[k−1, i], with zi[i] = a x₀ in place of the first a out[−1, i]. The
    operations and their order of scipy.signal.lfilter([gain], [1, −a], z, zi=zi), without importing scipy
    (a second at every sim start that has the random part)."""
    for i in range(z.shape[1]):
        carry = zi[i]
        for k in range(z.shape[0]):
            y = gain[i] * z[k, i] + carry
            out[k, i] = y
            carry = a * y

def healthy_schedule(substeps: int) -> np.ndarray:
    """The schedule of a period without actuator faults: full thrust factors, servo free."""
    s = np.zeros((substeps, S_SIZE))
    s[:, S_FACTOR:S_FACTOR + 3] = 1.0
    return s
