"""Flight parameters: one mutable dataclass, bound into the MAVLink parameter registry under the PX4 name
in each field's comment (`ParamRegistry.bind_flight`). Units are in the field names."""
from __future__ import annotations

import enum
from dataclasses import dataclass


class FailsafeAction(enum.IntEnum):
    """What a failsafe does; the numbering is PX4's NAV_DLL_ACT (GF_ACTION and COM_LOW_BAT_ACT number differently
    in PX4: these fields use this one numbering)."""

    NONE = 0  # continue; a warning is still sent
    HOLD = 1
    RTL = 2
    LAND = 3


@dataclass
class FlightParams:
    rtl_return_alt_m: float = 30.0  # RTL_RETURN_ALT, above home
    rtl_descend_alt_m: float = 10.0  # RTL_DESCEND_ALT, above the landing point, before the slow descent
    acceptance_radius_m: float = 2.0  # NAV_ACC_RAD
    altitude_acceptance_m: float = 0.8  # NAV_MC_ALT_RAD
    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT, above home
    min_takeoff_alt_m: float = 1.0  # a takeoff target lower than this above home is refused
    cruise_speed_m_s: float = 5.0  # MPC_XY_CRUISE
    takeoff_speed_m_s: float = 1.5  # MPC_TKO_SPEED
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED
    # NAV_DLL_ACT; PX4's default is disabled too (pymavlink scripts rarely send heartbeats)
    gcs_loss_action: int = FailsafeAction.NONE
    gcs_loss_timeout_s: float = 10.0  # COM_DL_LOSS_T
    battery_low_pct: float = 15.0  # BAT_LOW_THR (PX4: fraction 0.15)
    battery_critical_pct: float = 7.0  # BAT_CRIT_THR
    low_battery_action: int = FailsafeAction.RTL  # COM_LOW_BAT_ACT, at the low level
    critical_battery_action: int = FailsafeAction.LAND  # COM_LOW_BAT_ACT, at the critical level
    fence_action: int = FailsafeAction.HOLD  # GF_ACTION
    fence_max_alt_m: float = 0.0  # GF_MAX_VER_DIST above home; 0 = no ceiling
    offboard_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T
    offboard_loss_action: int = FailsafeAction.HOLD  # COM_OBL_RC_ACT
    disarm_land_s: float = 2.0  # COM_DISARM_LAND; <= 0 never
    # COM_DISARM_PRFLT: PX4's default is 10 s; off here, the attitude experiments arm on a stand and never take off
    disarm_preflight_s: float = 0.0
    land_vz_max_m_s: float = 0.5  # LNDMC_Z_VEL_MAX
    land_vxy_max_m_s: float = 1.5  # LNDMC_XY_VEL_MAX
    land_thrust_of_hover: float = 0.5  # LNDMC_LOW_T_THR, as a fraction of hover thrust
    land_detect_s: float = 1.0  # LNDMC_TRIG_TIME
    takeoff_detect_height_m: float = 0.5  # climb above the landed height that counts as airborne
    # A vehicle that spins (yaw given up, e.g. a stuck tail servo): measured, never told. COM_SPIN_ACT: land
    # where it is by default, the least manoeuvring; 0 carries on with the mission, 2 returns.
    spin_action: int = FailsafeAction.LAND  # COM_SPIN_ACT
    spin_rate_rad_s: float = 3.0  # COM_SPIN_RATE: |yaw rate − commanded yaw rate| beyond this …
    spin_detect_s: float = 1.0  # COM_SPIN_T: … for this long is a spin
    # PX4's failure detector (FD_FAIL_R/P, FD_FAIL_R_TTRI) as one tilt: in the air, the measured tilt beyond
    # FD_FAIL_TILT for FD_FAIL_T terminates the flight (motors off) — a flip at full thrust is worse than
    # falling. 0 disables it.
    fail_tilt_deg: float = 60.0  # FD_FAIL_TILT
    fail_tilt_s: float = 0.3  # FD_FAIL_T
