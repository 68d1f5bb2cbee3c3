"""The commander (PX4's commander, in small): arming with pre-arm checks, mode changes with their
preconditions, the mode-free commands, landed detection, auto-disarm and the failsafes. It decides;
the navigator (owned here) says where to fly. Inputs are one VehicleStatus snapshot per step; commands
between steps answer at once with a MAV_RESULT and the STATUSTEXTs to send.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..geo import GeoPoint, geodetic_from_ned, ned_from_geodetic
from ..mavio import mav
from .geofence import Geofence, MissionStore
from .mission import GLOBAL_FRAMES, RELATIVE_FRAMES, MissionItem, Validation, validate_mission
from .modes import (NOT_USER_SELECTABLE, FlightMode, decode_do_set_mode, decode_set_mode, decode_standard_mode,
                    mode_name, mode_text)
from .navigator import MissionCurrent, Navigator, NavState, NavTarget, StatusText, TargetKind
from .params import FailsafeAction, FlightParams

NAN = math.nan
FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: arm without checks / disarm in the air (as PX4)
GPS_FIX_3D = 3
FAILSAFE_MODES = {FailsafeAction.HOLD: FlightMode.AUTO_LOITER, FailsafeAction.RTL: FlightMode.AUTO_RTL,
                  FailsafeAction.LAND: FlightMode.AUTO_LAND}
FAILSAFE_RANK = {FlightMode.AUTO_LOITER: 1, FlightMode.AUTO_RTL: 2, FlightMode.AUTO_LAND: 3}  # never step down


@dataclass(slots=True)
class VehicleStatus:
    """One snapshot of what the commander judges by; times in s on the caller's clock (a plain dataclass: the loop
    makes one at 50 Hz, and a frozen one's constructor costs four times as much)."""

    time_s: float
    position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_valid: bool = False  # horizontal and vertical position usable for POSCTL / AUTO
    altitude_valid: bool = False  # enough for ALTCTL
    gps_fix_type: int = 0  # GPS_FIX_TYPE; 3 = 3D
    home: GeoPoint | None = None  # also the NED origin
    battery_pct: float = -1.0  # -1 unknown
    battery_v: float = NAN
    last_gcs_heartbeat_s: float | None = None  # None: no GCS ever seen (no link-loss failsafe)
    last_offboard_setpoint_s: float | None = None
    estimator_converged: bool = False
    sensors_ok: bool = True  # False: the loop's sensor timeout has idled the motors
    thrust_of_hover: float = NAN  # collective thrust / hover thrust; NaN unknown
    on_ground_hint: bool | None = None  # a plant that knows (the stand) overrides the detector
    descent_sp_m_s: float = NAN  # the commanded sink rate while landing (down +), NaN otherwise
    yaw_rate_rad_s: float = 0.0  # measured (the estimator's body z rate)
    yaw_rate_sp_rad_s: float = 0.0  # what the attitude set-point asks for
    tilt_rad: float = 0.0  # measured: the body z axis' angle from the vertical


@dataclass(frozen=True)
class Command:
    """COMMAND_LONG (frame None: param5/6 in degrees) or COMMAND_INT (x/y degE7) alike."""

    command: int
    param1: float = NAN
    param2: float = NAN
    param3: float = NAN
    param4: float = NAN
    x: float = NAN
    y: float = NAN
    z: float = NAN
    frame: int | None = None

    @classmethod
    def from_command_long(cls, msg) -> Command:
        return cls(msg.command, msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)

    @classmethod
    def from_command_int(cls, msg) -> Command:
        return cls(msg.command, msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z, msg.frame)

    @property
    def lat_lon_deg(self) -> tuple[float, float]:
        scale = 1.0 if self.frame is None else 1e-7
        return self.x * scale, self.y * scale


@dataclass
class CommandResult:
    result: int  # MAV_RESULT
    texts: list[StatusText] = field(default_factory=list)

    @property
    def accepted(self) -> bool:
        return self.result == mav.MAV_RESULT_ACCEPTED


@dataclass
class CommanderOutput:
    mode: FlightMode
    armed: bool
    landed_state: int  # MAV_LANDED_STATE for EXTENDED_SYS_STATE
    target: NavTarget | None  # None outside the auto modes
    mission_current: MissionCurrent
    mission_current_changed: bool
    items_reached: list[int]
    mission_complete: bool
    texts: list[StatusText]
    failsafe: str | None  # the last failsafe that fired, while it lasts
    ground_contact: bool = False  # landing and no longer sinking: the position loop lets go (PX4's land detector)


class Sustained:
    """How long a condition has held without a break, on the caller's clock (PX4's hysteresis timers): the
    land detector's stages and the spin detector each keep one."""

    def __init__(self):
        self.since_s: float | None = None

    def held_s(self, condition: bool, time_s: float) -> float:
        """Seconds the condition has held as of `time_s` (0 on its first step); −inf while it does not."""
        if not condition:
            self.since_s = None
            return -math.inf
        if self.since_s is None:
            self.since_s = time_s
        return time_s - self.since_s

    def reset(self) -> None:
        self.since_s = None


GROUND_CONTACT_S = 0.35  # PX4's ground-contact hysteresis
GROUND_CONTACT_SINK_FRACTION = 0.5  # sinking slower than this share of the commanded rate: on the ground
MAX_HOME_MOVE_M = 10_000.0  # DO_SET_HOME further than this is refused: the local frame is flat


def takeoff_height_m(altitude_m: float, home_alt_m: float, default_m: float, frame: int | None = None) -> float:
    """NAV_TAKEOFF p7 -> height above home. MAVSDK sends a height above home, QGroundControl an AMSL
    altitude: a COMMAND_INT frame decides when given; otherwise a value below the home altitude is a
    height, anything else AMSL. NaN means MIS_TAKEOFF_ALT. (Ambiguous only for homes lower than the height
    asked: near sea level send COMMAND_INT with a frame.)"""
    if not math.isfinite(altitude_m):
        return default_m
    if frame in RELATIVE_FRAMES:
        return altitude_m
    if frame in GLOBAL_FRAMES or altitude_m >= home_alt_m:
        return altitude_m - home_alt_m
    return altitude_m


def _text(severity: int, text: str) -> StatusText:
    return StatusText(severity, text)


class Commander:
    def __init__(self, params: FlightParams | None = None, store: MissionStore | None = None,
                 mode: FlightMode = FlightMode.STABILIZED):
        self.params = params or FlightParams()
        self.store = store or MissionStore()
        self.navigator = Navigator(self.params)
        self.mode = mode
        self.armed = False
        self.landed = True
        self.fence = Geofence()
        self.status = VehicleStatus(0.0)  # the last snapshot; commands between steps judge by it
        self._texts: list[StatusText] = []
        self._mission_version = -1
        self._fence_key = None
        self._ground_down_m = 0.0
        self._still, self._contact = Sustained(), Sustained()
        self.ground_contact = False
        self._landed_since_s: float | None = None
        self._armed_since_s = 0.0
        self._airborne_since_arming = False
        self._gcs_lost = False
        self._battery_level = 0  # 0 ok, 1 low, 2 critical; latched until disarmed
        self._position_lost = False
        self._fence_breached = False
        self._offboard_lost = False
        self._spinning, self._spin = False, Sustained()
        self._tilted = Sustained()
        self._sensors_lost = False
        self._failsafe: str | None = None
        self.home_request: GeoPoint | None = None  # DO_SET_HOME accepted: the flight stack moves home to it

    # --- uploads ---
    def upload(self, mission_type: int, items: list[MissionItem]) -> Validation:
        """Validate against the current fence and home and store only if accepted (MISSION_ACK's result)."""
        return self.store.upload(mission_type, items, self.status.home, self.params.fence_max_alt_m)

    # --- commands ---
    def handle_command(self, cmd: Command) -> CommandResult | None:
        """The flight commands; None for commands that are not the commander's."""
        handler = {
            mav.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mav.MAV_CMD_DO_SET_MODE: lambda c: self._decoded(decode_do_set_mode(c.param1, c.param2, c.param3)),
            mav.MAV_CMD_DO_SET_STANDARD_MODE: lambda c: self._decoded(decode_standard_mode(c.param1)),
            mav.MAV_CMD_NAV_TAKEOFF: lambda c: self.takeoff(c.z, c.frame),
            mav.MAV_CMD_NAV_LAND: lambda c: self.set_mode(FlightMode.AUTO_LAND),
            mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda c: self.set_mode(FlightMode.AUTO_RTL),
            mav.MAV_CMD_MISSION_START: lambda c: self.mission_start(c.param1),
            mav.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            mav.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            mav.MAV_CMD_DO_SET_MISSION_CURRENT: lambda c: self.mission_set_current(c.param1),
            mav.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
            mav.MAV_CMD_DO_PAUSE_CONTINUE: self._cmd_pause_continue,
        }.get(cmd.command)
        return handler(cmd) if handler else None

    def set_mode_message(self, base: int, custom_mode: int) -> CommandResult:
        """SET_MODE (#11)."""
        return self._decoded(decode_set_mode(base, custom_mode))

    def _decoded(self, decoded) -> CommandResult:
        if decoded.mode is None:
            return CommandResult(decoded.result, [_text(mav.MAV_SEVERITY_WARNING, decoded.reason)])
        return self.set_mode(decoded.mode)

    def _cmd_arm_disarm(self, cmd: Command) -> CommandResult:
        force = cmd.param2 == FORCE_MAGIC
        return self.arm(force) if cmd.param1 == 1 else self.disarm(force)

    def arm(self, force: bool = False) -> CommandResult:
        if self.armed:
            return CommandResult(mav.MAV_RESULT_ACCEPTED)
        if not force:
            reason = self.prearm_failure()
            if reason:
                return CommandResult(mav.MAV_RESULT_DENIED,
                                     [_text(mav.MAV_SEVERITY_CRITICAL, f"Arming denied: {reason}")])
        s = self.status
        self.armed, self.landed = True, True
        self._ground_down_m, self._armed_since_s = s.position_ned_m[2], s.time_s
        self._airborne_since_arming, self._landed_since_s = False, None
        self._still.reset()
        armed = "armed (forced)" if force else "armed"
        return CommandResult(mav.MAV_RESULT_ACCEPTED, [_text(mav.MAV_SEVERITY_INFO, armed)])

    def disarm(self, force: bool = False) -> CommandResult:
        if not self.armed:
            return CommandResult(mav.MAV_RESULT_ACCEPTED)
        if not self.landed and not force:
            return CommandResult(mav.MAV_RESULT_DENIED,
                                 [_text(mav.MAV_SEVERITY_CRITICAL, "Disarming denied: in air (force with 21196)")])
        self._disarm("disarmed" + (" (forced)" if force else ""))
        return CommandResult(mav.MAV_RESULT_ACCEPTED, self._take_texts())

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.landed = True
        self._battery_level = 0
        self._texts.append(_text(mav.MAV_SEVERITY_INFO, why))
        if self.mode in (FlightMode.AUTO_RTL, FlightMode.AUTO_LAND):  # landed: ready to arm again, in Hold
            self._switch(FlightMode.AUTO_LOITER)

    def prearm_failure(self) -> str | None:
        """The first pre-arm check that fails, worded for STATUSTEXT; GPS, position and home only where
        the mode needs them (the attitude experiments arm in Stabilized without GPS)."""
        s, p = self.status, self.params
        if not s.sensors_ok:
            return "sensors not responding"
        if not s.estimator_converged:
            return "estimator not converged"
        if self.mode in (FlightMode.AUTO_RTL, FlightMode.AUTO_LAND) or self.mode in NOT_USER_SELECTABLE:
            return f"not in {mode_name(self.mode)} mode"
        if self.mode.needs_position:
            if s.gps_fix_type < GPS_FIX_3D:
                return "no GPS fix"
            if not s.position_valid:
                return "no valid position"
            if s.home is None:
                return "no home position"
        if 0 <= s.battery_pct < p.battery_low_pct:
            return f"battery low ({s.battery_pct:.0f} %)"
        if s.position_valid and not self.fence.contains(s.position_ned_m):
            return "outside the geofence"
        refusal = self._mode_refusal(self.mode)
        if refusal:
            return refusal[1]
        return None

    def _mode_refusal(self, mode: FlightMode) -> tuple[int, str] | None:
        s = self.status
        if mode in NOT_USER_SELECTABLE:
            return mav.MAV_RESULT_DENIED, "not selectable"
        if mode is FlightMode.ALTCTL and not (s.altitude_valid or s.position_valid):
            return mav.MAV_RESULT_TEMPORARILY_REJECTED, "no altitude estimate"
        if mode.needs_position and not s.position_valid:
            return mav.MAV_RESULT_TEMPORARILY_REJECTED, "no valid position"
        if mode in (FlightMode.AUTO_RTL, FlightMode.AUTO_MISSION) and s.home is None:
            return mav.MAV_RESULT_TEMPORARILY_REJECTED, "no home position"
        if mode is FlightMode.AUTO_MISSION:
            items = self.store.items[mav.MAV_MISSION_TYPE_MISSION]
            if not items:
                return mav.MAV_RESULT_DENIED, "no mission"
            checked = validate_mission(items, self.fence, s.home)
            if not checked.ok:
                return mav.MAV_RESULT_DENIED, checked.reason
        if mode is FlightMode.OFFBOARD and not self._offboard_fresh(s):
            return mav.MAV_RESULT_TEMPORARILY_REJECTED, "no set-point stream"
        return None

    def set_mode(self, mode: FlightMode) -> CommandResult:
        refusal = self._mode_refusal(mode)
        if refusal:
            why = f"mode {mode_name(mode)} refused: {refusal[1]}"
            return CommandResult(refusal[0], [_text(mav.MAV_SEVERITY_WARNING, why)])
        self._switch(mode)
        return CommandResult(mav.MAV_RESULT_ACCEPTED, self._take_texts())

    def _switch(self, mode: FlightMode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self._texts.append(_text(mav.MAV_SEVERITY_INFO, mode_text(mode)))

    def takeoff(self, altitude_m: float, frame: int | None = None) -> CommandResult:
        s = self.status
        if s.home is None:
            return CommandResult(mav.MAV_RESULT_TEMPORARILY_REJECTED,
                                 [_text(mav.MAV_SEVERITY_WARNING, "takeoff refused: no home position")])
        height_m = takeoff_height_m(altitude_m, s.home.alt_m, self.params.takeoff_alt_m, frame)
        ceiling_m = self.params.fence_max_alt_m
        if height_m < self.params.min_takeoff_alt_m or (ceiling_m > 0 and height_m > ceiling_m):
            return CommandResult(mav.MAV_RESULT_DENIED,
                                 [_text(mav.MAV_SEVERITY_WARNING, f"takeoff refused: {height_m:.1f} m above home")])
        refusal = self._mode_refusal(FlightMode.AUTO_TAKEOFF)
        if refusal:
            return self.set_mode(FlightMode.AUTO_TAKEOFF)
        self.navigator.request_takeoff(height_m)
        self._texts.append(_text(mav.MAV_SEVERITY_INFO, f"takeoff to {height_m:.1f} m above home"))
        return self.set_mode(FlightMode.AUTO_TAKEOFF)

    def mission_start(self, first_seq: float = NAN) -> CommandResult:
        """MISSION_START (pymavlink's set_mode_auto): p1 the first item, when it is one."""
        refusal = self._mode_refusal(FlightMode.AUTO_MISSION)
        if refusal is None and math.isfinite(first_seq) and first_seq > 0:
            self.navigator.set_current(int(first_seq))
        return self.set_mode(FlightMode.AUTO_MISSION)

    def _cmd_pause_continue(self, cmd: Command) -> CommandResult:
        """DO_PAUSE_CONTINUE (MAVProxy's pause / resume): p1 = 0 holds where the mission is (Hold), 1 carries
        on with it from the current item."""
        if cmd.param1 == 0 and self.mode is FlightMode.AUTO_MISSION:
            return self.set_mode(FlightMode.AUTO_LOITER)
        if cmd.param1 == 1 and self.mode is FlightMode.AUTO_LOITER:
            return self.mission_start()
        why = {0: "pause refused: no mission flying", 1: "continue refused: not holding"}.get(
            cmd.param1, f"DO_PAUSE_CONTINUE p1 = {cmd.param1:g}: 0 pauses, 1 continues")
        return CommandResult(mav.MAV_RESULT_DENIED, [_text(mav.MAV_SEVERITY_WARNING, why)])

    def mission_set_current(self, seq: float) -> CommandResult:
        if not (math.isfinite(seq) and self.navigator.set_current(int(seq))):
            return CommandResult(mav.MAV_RESULT_DENIED,
                                 [_text(mav.MAV_SEVERITY_WARNING, f"mission: no item {seq:g} to make current")])
        return CommandResult(mav.MAV_RESULT_ACCEPTED)

    def _cmd_reposition(self, cmd: Command) -> CommandResult:
        """DO_REPOSITION (MAVSDK goto_location): z AMSL in frame GLOBAL (or COMMAND_LONG), above home in the
        relative frames; NaN keeps that coordinate; p1 ground speed (> 0), p4 yaw rad (NaN keep)."""
        s = self.status
        if not self.armed or self.landed or s.home is None or not s.position_valid:
            return CommandResult(mav.MAV_RESULT_DENIED,
                                 [_text(mav.MAV_SEVERITY_WARNING, "reposition refused: not flying with a position")])
        lat, lon = cmd.lat_lon_deg
        alt_m = cmd.z + s.home.alt_m if cmd.frame in RELATIVE_FRAMES else cmd.z
        n, e, d = ned_from_geodetic(GeoPoint(lat, lon, alt_m), s.home)
        target = tuple(c if math.isfinite(c) else here for c, here in zip((n, e, d), s.position_ned_m))
        if not self.fence.contains(target):
            return CommandResult(mav.MAV_RESULT_DENIED,
                                 [_text(mav.MAV_SEVERITY_WARNING, "reposition refused: outside the geofence")])
        if math.isfinite(cmd.param1) and cmd.param1 > 0:
            self.navigator.set_speed(cmd.param1)
        self.navigator.request_reposition(target, cmd.param4)
        return self.set_mode(FlightMode.AUTO_LOITER)

    def _cmd_set_home(self, cmd: Command) -> CommandResult:
        """DO_SET_HOME: p1 = 1 here, else lat/lon with z AMSL (relative frames: above the current home).
        Only while disarmed: home is also the origin of the local frame every loop flies in."""
        s = self.status
        if self.armed:
            return CommandResult(mav.MAV_RESULT_DENIED,
                                 [_text(mav.MAV_SEVERITY_WARNING, "set home refused: disarm first")])
        if s.home is None or (cmd.param1 == 1 and not s.position_valid):
            return CommandResult(mav.MAV_RESULT_TEMPORARILY_REJECTED,
                                 [_text(mav.MAV_SEVERITY_WARNING, "set home refused: no position yet")])
        if cmd.param1 == 1:
            point = geodetic_from_ned(s.position_ned_m, s.home)
        else:
            lat, lon = cmd.lat_lon_deg
            alt_m = cmd.z + s.home.alt_m if cmd.frame in RELATIVE_FRAMES else cmd.z
            if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt_m) and abs(lat) <= 90.0
                    and abs(lon) <= 180.0 and -500.0 <= alt_m <= 10000.0):
                return CommandResult(mav.MAV_RESULT_DENIED, [_text(
                    mav.MAV_SEVERITY_WARNING, "set home refused: latitude, longitude or altitude out of range")])
            point = GeoPoint(lat, lon, alt_m)
            if math.hypot(*ned_from_geodetic(point, s.home)[:2]) > MAX_HOME_MOVE_M:
                return CommandResult(mav.MAV_RESULT_DENIED, [_text(
                    mav.MAV_SEVERITY_WARNING, f"set home refused: more than {MAX_HOME_MOVE_M / 1000:g} km away")])
        self.home_request = point
        return CommandResult(mav.MAV_RESULT_ACCEPTED, [_text(
            mav.MAV_SEVERITY_INFO, f"home set: {point.lat_deg:.7f}, {point.lon_deg:.7f}, {point.alt_m:.1f} m")])

    def _cmd_change_speed(self, cmd: Command) -> CommandResult:
        """DO_CHANGE_SPEED p2 (MAVSDK set_current_speed): > 0 sets, -2 back to the cruise parameter."""
        if math.isfinite(cmd.param2) and cmd.param2 > 0:
            self.navigator.set_speed(cmd.param2)
        elif cmd.param2 == -2:
            self.navigator.set_speed(None)
        return CommandResult(mav.MAV_RESULT_ACCEPTED)

    # --- the step ---
    def step(self, status: VehicleStatus) -> CommanderOutput:
        self.status = status
        self._sync_store(status)
        self._detect_landed(status)
        self._check_failsafes(status)
        self._auto_disarm(status)
        nav = self.navigator.step(self.mode, NavState(status.time_s, status.position_ned_m, self.armed, self.landed))
        self._texts.extend(nav.texts)
        if nav.takeoff_done and self.mode is FlightMode.AUTO_TAKEOFF:
            self._switch(FlightMode.AUTO_LOITER)  # PX4: takeoff ends in Hold
        return CommanderOutput(self.mode, self.armed, self._landed_state(nav.target), nav.target, nav.mission_current,
                               nav.mission_current_changed, nav.items_reached, nav.mission_complete, self._take_texts(),
                               self._failsafe, self.ground_contact)

    def _take_texts(self) -> list[StatusText]:
        texts, self._texts = self._texts, []
        return texts

    def _sync_store(self, s: VehicleStatus) -> None:
        version = self.store.version[mav.MAV_MISSION_TYPE_MISSION]
        if version != self._mission_version:
            self._mission_version = version
            self.navigator.set_mission(self.store.items[mav.MAV_MISSION_TYPE_MISSION])
        key = (self.store.version[mav.MAV_MISSION_TYPE_FENCE], self.store.version[mav.MAV_MISSION_TYPE_RALLY],
               s.home, self.params.fence_max_alt_m)
        if key != self._fence_key:
            self._fence_key = key
            self.navigator.home = s.home
            self.fence = self.store.fence(s.home, self.params.fence_max_alt_m)
            self.navigator.rally_ned_m = self.store.rally_ned(s.home)

    def _detect_landed(self, s: VehicleStatus) -> None:
        """Airborne once risen takeoff_detect_height_m above where it landed; landed again after
        land_detect_s of small velocities with thrust under land_thrust_of_hover (PX4's land detector).
        Before that, ground contact: commanded to sink, no longer sinking, for GROUND_CONTACT_S — the
        position loop then cuts the thrust, which lets the landed test pass (PX4's ground_contact stage)."""
        p = self.params
        down_m = s.position_ned_m[2]
        self._detect_ground_contact(s)
        if not self.armed:
            self.landed, self._ground_down_m = True, down_m
            return
        if s.on_ground_hint is not None:
            landed = s.on_ground_hint
        elif self.landed:
            landed = self._ground_down_m - down_m <= p.takeoff_detect_height_m
        else:
            vn, ve, vd = s.velocity_ned_m_s
            still = abs(vd) < p.land_vz_max_m_s and math.hypot(vn, ve) < p.land_vxy_max_m_s \
                and s.thrust_of_hover < p.land_thrust_of_hover
            landed = self._still.held_s(still, s.time_s) >= p.land_detect_s
        if landed and not self.landed:
            self._ground_down_m, self._landed_since_s = down_m, s.time_s
            self._texts.append(_text(mav.MAV_SEVERITY_INFO, "landing detected"))
        elif not landed and self.landed:
            self._airborne_since_arming = True
            self._still.reset()
            self._texts.append(_text(mav.MAV_SEVERITY_INFO, "takeoff detected"))
        self.landed = landed

    def _detect_ground_contact(self, s: VehicleStatus) -> None:
        """While the descent is commanded: stopped sinking for GROUND_CONTACT_S, or landed already."""
        vn, ve, vd = s.velocity_ned_m_s
        sinking_asked = self.armed and s.descent_sp_m_s > 0.0
        contact = sinking_asked and vd < GROUND_CONTACT_SINK_FRACTION * s.descent_sp_m_s \
            and math.hypot(vn, ve) < self.params.land_vxy_max_m_s
        held_s = self._contact.held_s(contact, s.time_s)
        self.ground_contact = sinking_asked and (self.landed or held_s >= GROUND_CONTACT_S)

    def _auto_disarm(self, s: VehicleStatus) -> None:
        """COM_DISARM_LAND after a landing; COM_DISARM_PRFLT when armed and never taken off."""
        p = self.params
        if not self.armed or not self.landed:
            return
        if self._airborne_since_arming:
            landed_s = s.time_s - self._landed_since_s if self._landed_since_s is not None else 0.0
            if p.disarm_land_s > 0 and landed_s >= p.disarm_land_s:
                self._disarm("disarmed: landed")
        elif p.disarm_preflight_s > 0 and s.time_s - self._armed_since_s >= p.disarm_preflight_s:
            self._disarm("disarmed: no takeoff")

    def _offboard_fresh(self, s: VehicleStatus) -> bool:
        return s.last_offboard_setpoint_s is not None and \
            s.time_s - s.last_offboard_setpoint_s <= self.params.offboard_loss_timeout_s

    def _check_failsafes(self, s: VehicleStatus) -> None:
        p = self.params
        if self._attitude_failed(s):
            self._texts.append(_text(mav.MAV_SEVERITY_EMERGENCY, f"attitude failure: tilt {math.degrees(s.tilt_rad):.0f}° "
                                     f"for {p.fail_tilt_s:g} s, flight terminated (motors off)"))
            self._failsafe = "attitude failure"
            self._disarm("disarmed: flight terminated")
            return
        if not s.sensors_ok and not self._sensors_lost:
            self._texts.append(_text(mav.MAV_SEVERITY_CRITICAL, "failsafe: no sensor data, motors idle"))
        self._sensors_lost = not s.sensors_ok
        lost = s.last_gcs_heartbeat_s is not None and s.time_s - s.last_gcs_heartbeat_s > p.gcs_loss_timeout_s
        if lost and not self._gcs_lost:
            self._fail("GCS connection lost", p.gcs_loss_action)
        elif self._gcs_lost and not lost:
            self._texts.append(_text(mav.MAV_SEVERITY_INFO, "GCS connection regained"))
        self._gcs_lost = lost
        if s.battery_pct >= 0:
            level = 2 if s.battery_pct < p.battery_critical_pct else 1 if s.battery_pct < p.battery_low_pct else 0
            if level > self._battery_level and self.armed:
                self._battery_level = level
                word = "critical" if level == 2 else "low"
                self._fail(f"battery {word} ({s.battery_pct:.0f} %)",
                           p.critical_battery_action if level == 2 else p.low_battery_action)
        position_lost = not s.position_valid and self.mode.needs_position
        if position_lost and not self._position_lost:
            self._fail("position lost", FailsafeAction.LAND)
        self._position_lost = position_lost
        breached = s.position_valid and not self.fence.contains(s.position_ned_m)
        if breached and not self._fence_breached:
            self._fail("geofence breached", p.fence_action)
        self._fence_breached = breached
        spinning = self._detect_spin(s)
        if spinning and not self._spinning:
            self._fail(f"spinning at {abs(s.yaw_rate_rad_s):.1f} rad/s: yaw given up", p.spin_action)
        self._spinning = spinning
        offboard_lost = self.mode is FlightMode.OFFBOARD and not self._offboard_fresh(s)
        if offboard_lost and not self._offboard_lost:
            self._fail("offboard set-points lost", p.offboard_loss_action)
        self._offboard_lost = offboard_lost
        if not (self._gcs_lost or self._battery_level or self._position_lost or self._fence_breached
                or self._offboard_lost or self._sensors_lost or self._spinning):
            self._failsafe = None

    def _attitude_failed(self, s: VehicleStatus) -> bool:
        """In the air, the measured tilt beyond FD_FAIL_TILT for FD_FAIL_T (PX4's failure detector)."""
        p = self.params
        beyond = (p.fail_tilt_deg > 0.0 and self.armed and not self.landed and math.isfinite(s.tilt_rad)
                  and s.tilt_rad > math.radians(p.fail_tilt_deg))
        return self._tilted.held_s(beyond, s.time_s) >= p.fail_tilt_s

    def _detect_spin(self, s: VehicleStatus) -> bool:
        """In the air, the measured yaw rate this far from the commanded one for spin_detect_s: the vehicle has
        given up yaw (what the sensors show; the commander is never told of a fault). Ends below half the rate."""
        p = self.params
        excess = abs(s.yaw_rate_rad_s - s.yaw_rate_sp_rad_s)
        fast = self.armed and not self.landed and math.isfinite(excess) and (
            excess > (0.5 if self._spinning else 1.0) * p.spin_rate_rad_s)
        held_s = self._spin.held_s(fast, s.time_s)
        return fast and (self._spinning or held_s >= p.spin_detect_s)

    def _fail(self, reason: str, action: int) -> None:
        """Warn; in the air switch to the action's mode (never to a milder one than a failsafe mode already
        flying); a mode whose preconditions fail falls back to Land."""
        self._failsafe = reason
        action = FailsafeAction(action)
        verb = {FailsafeAction.NONE: "continuing"}.get(action, f"-> {mode_name(FAILSAFE_MODES.get(action, self.mode))}")
        self._texts.append(_text(mav.MAV_SEVERITY_CRITICAL, f"failsafe: {reason}, {verb}"))
        if action is FailsafeAction.NONE or not self.armed or self.landed:
            return
        mode = FAILSAFE_MODES[action]
        if self._mode_refusal(mode):
            mode = FlightMode.AUTO_LAND
        if FAILSAFE_RANK.get(mode, 0) > FAILSAFE_RANK.get(self.mode, 0):
            self._switch(mode)

    def _landed_state(self, target: NavTarget | None) -> int:
        kind = target.kind if target else None
        if self.armed and kind is TargetKind.TAKEOFF:
            return mav.MAV_LANDED_STATE_TAKEOFF
        if self.landed:
            return mav.MAV_LANDED_STATE_ON_GROUND
        if kind is TargetKind.LAND:
            return mav.MAV_LANDED_STATE_LANDING
        return mav.MAV_LANDED_STATE_IN_AIR

