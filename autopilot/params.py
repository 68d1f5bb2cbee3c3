"""The one parameter registry: profile values, gains and autopilot settings as MAVLink parameters.

Each entry binds a name to a slot in a live object (a dataclass field or a list element),
so a PARAM_SET writes where the controller reads — no copy in between. Order is fixed at
construction, so `param_count` and `param_index` never change during a session.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from .control.ftc import lambda_bounds
from .control.profiles import Profile, ProfileError, validate_profile


class ParamError(ValueError):
    """A rejected parameter write; the message says why (it is sent as STATUSTEXT)."""


@dataclass
class Param:
    name: str
    owner: Any
    key: str | int  # attribute name, or index into a list
    lo: float
    hi: float
    integer: bool = False
    doc: str = ""

    def get(self) -> float:
        value = self.owner[self.key] if isinstance(self.key, int) else getattr(self.owner, self.key)
        return float(value)

    def put(self, value: float) -> None:
        v = int(round(value)) if self.integer else float(value)
        if isinstance(self.key, int):
            self.owner[self.key] = v
        else:
            setattr(self.owner, self.key, v)


@dataclass
class Settings:
    """Autopilot settings that are not part of a profile."""

    controller: int = 0  # an index into control.CONTROLLERS: 0 ftc, 1 smc, 2 ftc_wls, 3 ftc_relaxed
    estimator: int = 1  # 0 truth, 1 mahony
    failure_injection_enabled: int = 0
    hover_thrust_n: float = 0.0
    setpoint_deg: tuple = (0.0, 0.0, 0.0)
    failsafe_timeout_ms: float = 100.0

    def __post_init__(self):
        self.setpoint_deg = list(self.setpoint_deg)


AXES = ("R", "P", "Y")


class ParamRegistry:
    def __init__(self, profile: Profile, settings: Settings):
        self.profile = profile
        self.settings = settings
        self.params: dict[str, Param] = {}
        self.guards: dict[str, Callable[[float], str | None]] = {}
        af, ftc, smc, alloc = profile.airframe, profile.ftc, profile.smc, profile.allocation
        big = 1e6
        self._add("CTL_MODE", settings, "controller", 0, 3, True,
                  "0 ftc (paper), 1 smc, 2 ftc_wls (physical), 3 ftc_relaxed (physical, flies on after a stuck servo)")
        self._add("EST_MODE", settings, "estimator", 0, 1, True, "0 truth (sim state), 1 Mahony filter")
        self._add("SYS_FAILURE_EN", settings, "failure_injection_enabled", 0, 1, True,
                  "1 allows MAV_CMD_INJECT_FAILURE")
        self._add("THR_HOVER_N", settings, "hover_thrust_n", 0, 3 * af.f_max_n, False,
                  "collective thrust demand, N (smc, ftc_wls, ftc_relaxed)")
        for i, axis in enumerate(AXES):
            lim = 180.0 if axis == "Y" else 60.0
            self._add(f"SP_{'ROLL PITCH YAW'.split()[i]}_DEG", settings.setpoint_deg, i, -lim, lim, False,
                      "attitude set-point, deg")
        self._add("FS_TIMEOUT_MS", settings, "failsafe_timeout_ms", 10, 5000, False,
                  "no sensor data for this long -> failsafe")
        for i, axis in enumerate(AXES):
            self._add(f"FTC_C1_{axis}", ftc.c1, i, 1e-3, 1e3, doc="c1, eq (16)")
        for i, axis in enumerate(AXES):
            self._add(f"FTC_C2_{axis}", ftc.c2, i, 1e-3, 1e3, doc="c2, eq (16)")
        for i, axis in enumerate(AXES):
            self._add(f"FTC_BETA_{axis}", ftc.beta, i, 1e-4, 1e2, doc="β, eq (19)")
        self._add("FTC_P", ftc, "p", 1, 99, True, "p of p/q, odd (eq 20)")
        self._add("FTC_Q", ftc, "q", 1, 99, True, "q of p/q, odd (eq 20)")
        self._add("FTC_SIG1", ftc, "sigma1", 0, 1e3, doc="σ1, eq (24)")
        self._add("FTC_SIG2", ftc, "sigma2", 0, 1e3, doc="σ2, eq (24)")
        self._add("FTC_B0", ftc, "b0", 0, 1e3, doc="b0, assumption 1")
        self._add("FTC_B1", ftc, "b1", 0, 1e3, doc="b1, assumption 1")
        self._add("FTC_B2", ftc, "b2", 0, 1e3, doc="b2, assumption 1")
        self._add("FTC_EPS", ftc, "eps", 1e-15, 1.0, doc="regularisation of ‖v‖² in f* (22)")
        self._add("FTC_FSTAR_MAX", ftc, "fstar_max", 0, 1e4, doc="bound on ‖f*‖, rad/s²")
        self._add("FTC_BL", ftc, "boundary_layer", 0, 10, doc="boundary layer of f*, 0 = paper")
        self._add("FTC_TILT_LO", ftc, "tilt_lo_deg", -89, 89, doc="λ̂ projection box, deg")
        self._add("FTC_TILT_HI", ftc, "tilt_hi_deg", -89, 89, doc="λ̂ projection box, deg")
        rx = profile.relaxed
        self._add("FTC_RLX_SPIN_LO", rx, "spin_lo_rad_s", 0, 50, doc="ftc_relaxed: yaw fully held below this yaw "
                  "rate error, rad/s")
        self._add("FTC_RLX_SPIN_HI", rx, "spin_hi_rad_s", 0.01, 100, doc="ftc_relaxed: yaw given up above it, rad/s")
        self._add("FTC_RLX_LEAD", rx, "lead_scale", 0, 3, doc="ftc_relaxed: motor-lag lead, × the motor time constant")
        for i, axis in enumerate(AXES):
            self._add(f"SMC_LAM_{axis}", smc.lam, i, 0, 1e3, doc="Λ, eq (47)")
        for i, axis in enumerate(AXES):
            self._add(f"SMC_K1_{axis}", smc.k1, i, 0, 1e3, doc="K1, eq (48)")
        for i, axis in enumerate(AXES):
            self._add(f"SMC_K2_{axis}", smc.k2, i, 0, 1e3, doc="K2, eq (48)")
        for i, name in enumerate(("R", "P", "Y", "T")):
            self._add(f"ALLOC_W_{name}", alloc.weights, i, 1e-6, big, doc="WLS weight (ftc_wls, ftc_relaxed)")
        for i, name in enumerate(("JX", "JY", "JZ")):
            self._add(f"AF_{name}", af.inertia_kg_m2, i, 1e-5, 10, doc="inertia the law assumes, kg m²")
        self._add("AF_L1", af, "l1_m", 1e-3, 5, doc="arm l1, m")
        self._add("AF_L2", af, "l2_m", 1e-3, 5, doc="arm l2, m")
        self._add("AF_L3", af, "l3_m", 1e-3, 5, doc="arm l3, m")
        self._add("AF_K", af, "k_m", 0, 1, doc="reaction torque / thrust, m")
        self._add("AF_MASS", af, "mass_kg", 1e-3, 100, doc="mass, kg")
        self._add("AF_FMAX", af, "f_max_n", 1e-3, 1e3, doc="max thrust per motor, N")
        self._add("AF_TILT_MAX", af, "tilt_max_deg", 1, 89, doc="servo range, ± deg")
        self.remote: dict[str, float] = {}  # SIM_ parameters relayed from the simulator
        self.remote_types: dict[str, int] = {}

    def bind_flight(self, flight, gains, limits) -> None:
        """The flight stack's parameters under PX4's names (FlightParams, PositionGains, TrajectoryLimits)."""
        big = 1e4
        for name, key, lo, hi, doc in (
                ("RTL_RETURN_ALT", "rtl_return_alt_m", 0, 500, "RTL climbs to this height above home, m"),
                ("RTL_DESCEND_ALT", "rtl_descend_alt_m", 0, 500, "RTL descends fast to this height, m"),
                ("NAV_ACC_RAD", "acceptance_radius_m", 0.05, 200, "default waypoint acceptance radius, m"),
                ("NAV_MC_ALT_RAD", "altitude_acceptance_m", 0.05, 200, "waypoint altitude acceptance, m"),
                ("MIS_TAKEOFF_ALT", "takeoff_alt_m", 0, 500, "default takeoff height, m"),
                ("MPC_XY_CRUISE", "cruise_speed_m_s", 0.1, 30, "mission cruise speed, m/s"),
                ("MPC_TKO_SPEED", "takeoff_speed_m_s", 0.1, 10, "takeoff climb speed, m/s"),
                ("MPC_LAND_SPEED", "land_speed_m_s", 0.1, 5, "landing descent speed, m/s"),
                ("COM_DL_LOSS_T", "gcs_loss_timeout_s", 1, 600, "GCS heartbeat loss timeout, sim s"),
                ("BAT_LOW_THR", "battery_low_pct", 0, 100, "low battery, %"),
                ("BAT_CRIT_THR", "battery_critical_pct", 0, 100, "critical battery, %"),
                ("GF_MAX_VER_DIST", "fence_max_alt_m", 0, 10000, "fence ceiling above home, 0 = none, m"),
                ("COM_OF_LOSS_T", "offboard_loss_timeout_s", 0.05, 60, "offboard set-point timeout, s"),
                ("COM_DISARM_LAND", "disarm_land_s", 0, 60, "disarm this long after landing, 0 = never, s"),
                ("COM_DISARM_PRFLT", "disarm_preflight_s", 0, 600, "disarm if no takeoff this long, 0 = never, s"),
                ("COM_SPIN_RATE", "spin_rate_rad_s", 0.5, 100, "a yaw rate this far from the commanded one …, rad/s"),
                ("COM_SPIN_T", "spin_detect_s", 0.05, 60, "… for this long is a spin (yaw given up), s"),
                ("FD_FAIL_TILT", "fail_tilt_deg", 0, 180, "in the air, a tilt beyond this …, deg (0 = off)"),
                ("FD_FAIL_T", "fail_tilt_s", 0.02, 10, "… for this long terminates the flight (motors off), s")):
            self._add(name, flight, key, lo, hi, doc=doc)
        actions = "0 none, 1 hold, 2 RTL, 3 land"
        for name, key in (("NAV_DLL_ACT", "gcs_loss_action"), ("COM_LOW_BAT_ACT", "low_battery_action"),
                          ("COM_CRIT_BAT_ACT", "critical_battery_action"), ("GF_ACTION", "fence_action"),
                          ("COM_OBL_ACT", "offboard_loss_action"), ("COM_SPIN_ACT", "spin_action")):
            self._add(name, flight, key, 0, 3, True, f"failsafe action: {actions}")
        for name, key, hi in (("MPC_XY_P", "pos_p_xy", 20), ("MPC_Z_P", "pos_p_z", 20),
                              ("MPC_XY_VEL_P_ACC", "vel_p_xy", 50), ("MPC_XY_VEL_I_ACC", "vel_i_xy", 50),
                              ("MPC_XY_VEL_D_ACC", "vel_d_xy", 10), ("MPC_Z_VEL_P_ACC", "vel_p_z", 50),
                              ("MPC_Z_VEL_I_ACC", "vel_i_z", 50), ("MPC_Z_VEL_D_ACC", "vel_d_z", 10),
                              ("MPC_XY_VEL_MAX", "max_vel_xy_m_s", big), ("MPC_Z_VEL_MAX_UP", "max_vel_up_m_s", big),
                              ("MPC_Z_VEL_MAX_DN", "max_vel_down_m_s", big), ("MPC_TILTMAX_AIR", "tilt_max_deg", 89),
                              ("MPC_THR_MIN", "thrust_min_frac", 1), ("MPC_THR_MAX", "thrust_max_frac", 1)):
            self._add(name, gains, key, 0, hi, doc="position control (PX4 MPC_*), SI units")
        for name, key in (("MPC_ACC_HOR", "acc_xy_m_s2"), ("MPC_ACC_UP_MAX", "acc_up_m_s2"),
                          ("MPC_ACC_DOWN_MAX", "acc_down_m_s2"), ("MPC_JERK_AUTO", "jerk_m_s3"),
                          ("MPC_Z_V_AUTO_UP", "max_vel_up_m_s"), ("MPC_Z_V_AUTO_DN", "max_vel_down_m_s")):
            self._add(name, limits, key, 0.01, 100, doc="trajectory limits (PX4 MPC_*), SI units")
        for name, key, doc in (("MPC_LAND_ALT1", "land_alt1_m", "landing: slow down below this height, m"),
                               ("MPC_LAND_ALT2", "land_alt2_m", "landing: at the land speed below this height, m"),
                               ("MPC_LAND_ALT3", "land_alt3_m", "landing: crawl below this height, m"),
                               ("MPC_LAND_CRWL", "land_crawl_m_s", "landing: crawl speed to touchdown, m/s")):
            self._add(name, limits, key, 0.0, 100, doc=doc)
        self._add("MPC_YAWRAUTO_MAX", limits, "yaw_rate_max_deg_s", 1, 360,
                  doc="auto modes: the yaw set-point's turn rate limit, deg/s")

    def _add(self, name, owner, key, lo, hi, integer=False, doc=""):
        assert len(name) <= 16 and name not in self.params, name
        self.params[name] = Param(name, owner, key, lo, hi, integer, doc)

    # --- access -------------------------------------------------------------------------------
    def names(self) -> list[str]:
        return list(self.params) + list(self.remote)

    def count(self) -> int:
        return len(self.params) + len(self.remote)

    def index(self, name: str) -> int:
        return self.names().index(name)

    def get(self, name: str) -> float:
        if name in self.params:
            return self.params[name].get()
        if name in self.remote:
            return self.remote[name]
        raise ParamError(f"unknown parameter '{name}'")

    def is_integer(self, name: str) -> bool:
        if name in self.params:
            return self.params[name].integer
        return self.remote_types.get(name) == 6  # MAV_PARAM_TYPE_INT32

    def set(self, name: str, value: float) -> float:
        """Validate and apply; returns the stored value or raises ParamError (nothing changed)."""
        if name not in self.params:
            raise ParamError(f"unknown parameter '{name}'")
        p = self.params[name]
        if not math.isfinite(value):
            raise ParamError(f"{name}: {value} is not a finite number")
        if not p.lo <= value <= p.hi:
            raise ParamError(f"{name}: {value:g} outside {p.lo:g}..{p.hi:g}")
        if p.integer and value != round(value):
            raise ParamError(f"{name}: must be an integer")
        guard = self.guards.get(name)
        if guard is not None:
            reason = guard(value)
            if reason:
                raise ParamError(f"{name}: {reason}")
        old = p.get()
        p.put(value)
        try:  # cross-checks: the profile must stay consistent (odd p/q, Â invertible, …)
            validate_profile(self.profile, "parameters")
            lambda_bounds(self.profile.airframe, self.profile.ftc)
        except (ProfileError, ValueError) as exc:
            p.put(old)
            raise ParamError(f"{name}={value:g} rejected: {exc}") from None
        return p.get()
