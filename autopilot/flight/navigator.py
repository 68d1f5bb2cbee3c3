"""The navigator decides *where* to fly in the auto modes (PX4's navigator): it walks the mission, runs
takeoff, hold, return and land, and emits one navigation target per step plus the mission events GCSs
need. It does not fly: a trajectory generator and position controller consume its targets.

A mode is a queue of primitive steps (climb, leg, hold, land); an item or mode is done when its queue
empties. Mission events follow PX4 because MAVSDK's is_mission_finished needs MISSION_ITEM_REACHED for
the last item (count - 1, also when it is a DO command) and a MISSION_CURRENT with mission_state COMPLETE.
"""
from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field

from ..geo import GeoPoint
from ..mavio import mav
from .geofence import nearest_return_point
from .mission import INSTANT_COMMANDS, MissionItem, item_ned
from .modes import FlightMode
from .params import FlightParams

NAN = math.nan
NO_MISSION_TOTAL = 0xFFFF  # MISSION_CURRENT.total when there is no mission
MISSION_MODE_ACTIVE, MISSION_MODE_SUSPENDED = 1, 2  # MISSION_CURRENT.mission_mode


class TargetKind(enum.IntEnum):
    IDLE = 0  # nothing to fly (on the ground, or the mode is done)
    HOLD = 1  # hold position at to_ned_m
    LEG = 2  # fly the straight line from_ned_m -> to_ned_m at speed_m_s
    TAKEOFF = 3  # climb vertically above to_ned_m[:2] to down position to_ned_m[2] at speed_m_s
    LAND = 4  # descend above to_ned_m[:2] at speed_m_s until touchdown (to_ned_m[2] is NaN)


@dataclass(frozen=True)
class NavTarget:
    """Where to fly: positions NED about home in m, speeds m/s, yaw rad (NaN = keep the current heading,
    unless yaw_along_track: face along from -> to)."""

    kind: TargetKind
    to_ned_m: tuple[float, float, float] = (NAN, NAN, NAN)
    from_ned_m: tuple[float, float, float] | None = None
    speed_m_s: float = NAN
    yaw_rad: float = NAN
    yaw_along_track: bool = False
    acceptance_radius_m: float = NAN


IDLE_TARGET = NavTarget(TargetKind.IDLE)


@dataclass(frozen=True)
class StatusText:
    severity: int  # MAV_SEVERITY
    text: str


@dataclass(slots=True)
class NavState:
    """What the navigator needs of the vehicle each step (plain: made at 50 Hz, see `VehicleStatus`)."""

    time_s: float
    position_ned_m: tuple[float, float, float]
    armed: bool = True
    landed: bool = False


@dataclass(frozen=True)
class MissionCurrent:
    """MISSION_CURRENT's fields."""

    seq: int
    total: int
    mission_state: int  # MISSION_STATE
    mission_mode: int  # 1 in mission mode, 2 suspended


@dataclass
class NavOutput:
    target: NavTarget | None  # None: not an auto mode, the navigator is not in charge
    mission_current: MissionCurrent
    mission_current_changed: bool = False  # send MISSION_CURRENT now
    items_reached: list[int] = field(default_factory=list)  # send MISSION_ITEM_REACHED for each, in order
    takeoff_done: bool = False
    landing_done: bool = False
    mission_complete: bool = False
    texts: list[StatusText] = field(default_factory=list)


@dataclass
class _Step:
    target: NavTarget
    hold_s: float = 0.0  # HOLD only; inf = until the mode changes
    started_s: float | None = None


def _horizontal_m(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class Navigator:
    def __init__(self, params: FlightParams, home: GeoPoint | None = None):
        self.params = params
        self.home = home
        self.items: list[MissionItem] = []
        self.rally_ned_m: list = []
        self.current_seq = 0
        self.mission_state = mav.MISSION_STATE_NO_MISSION
        self._jumps_left: dict[int, int] = {}
        self._speed_m_s: float | None = None  # DO_CHANGE_SPEED override of the cruise speed
        self._mode: FlightMode | None = None  # the mode whose steps are queued; None while disarmed
        self._steps: list[_Step] = []
        self._replan = False
        self._takeoff_height_m: float | None = None
        self._reposition: tuple | None = None
        self._last_point: tuple | None = None  # where the last leg or climb of this mode ended: the next leg's start
        self._out: NavOutput | None = None
        self._mission_current: MissionCurrent | None = None  # the last one made: most steps' is the same

    # --- inputs between steps ---
    def set_mission(self, items: list[MissionItem]) -> None:
        """A newly accepted mission starts over at item 0 (and is replanned at once if flying)."""
        self.items = list(items)
        self.current_seq = 0
        self._jumps_left = {}
        self._speed_m_s = None
        self.mission_state = mav.MISSION_STATE_NOT_STARTED if self.items else mav.MISSION_STATE_NO_MISSION
        self._replan = self._mode is FlightMode.AUTO_MISSION
        self._mission_current_changed()

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: False when seq is not an item."""
        if not 0 <= seq < len(self.items):
            return False
        self.current_seq = seq
        if self.mission_state == mav.MISSION_STATE_COMPLETE:
            self.mission_state = mav.MISSION_STATE_PAUSED
        self._replan = self._mode is FlightMode.AUTO_MISSION
        self._mission_current_changed()
        return True

    def request_takeoff(self, height_m: float) -> None:
        """Height above home for the next (or current) AUTO.TAKEOFF."""
        self._takeoff_height_m = height_m
        self._replan = self._mode is FlightMode.AUTO_TAKEOFF

    def request_reposition(self, ned_m, yaw_rad: float = NAN) -> None:
        """DO_REPOSITION: AUTO.LOITER flies there and holds; NaN components keep the current ones."""
        self._reposition = (tuple(ned_m), yaw_rad)
        self._replan = self._mode is FlightMode.AUTO_LOITER

    def set_speed(self, speed_m_s: float | None) -> None:
        """DO_CHANGE_SPEED: None back to the cruise parameter; applies to the leg being flown too."""
        self._speed_m_s = speed_m_s
        for step in self._steps:
            if step.target.kind is TargetKind.LEG:
                step.target = dataclasses.replace(step.target, speed_m_s=self.cruise_speed_m_s)

    @property
    def cruise_speed_m_s(self) -> float:
        return self._speed_m_s if self._speed_m_s is not None else self.params.cruise_speed_m_s

    @property
    def mission_current(self) -> MissionCurrent:
        items, last = self.items, self._mission_current
        seq, total = (self.current_seq, len(items)) if items else (0, NO_MISSION_TOTAL)
        mode = MISSION_MODE_ACTIVE if self._mode is FlightMode.AUTO_MISSION else MISSION_MODE_SUSPENDED
        if last is None or (last.seq, last.total, last.mission_state, last.mission_mode) != (
                seq, total, self.mission_state, mode):
            last = self._mission_current = MissionCurrent(seq, total, self.mission_state, mode)
        return last

    # --- the step ---
    def step(self, mode: FlightMode, state: NavState) -> NavOutput:
        out = self._out or NavOutput(None, self.mission_current)
        self._out = out
        try:
            if not state.armed:
                self._leave(None)
                self._mode = None
                self._steps = []
            else:
                if mode != self._mode or self._replan:
                    if mode != self._mode:
                        self._leave(mode)
                    self._replan = False
                    self._mode = mode
                    self._enter(mode, state)
                self._run(state)
            if mode.is_auto:
                out.target = self._target() if state.armed else IDLE_TARGET
            out.mission_current = self.mission_current
            return out
        finally:
            self._out = None

    def _emit(self) -> NavOutput:
        if self._out is None:
            self._out = NavOutput(None, self.mission_current)
        return self._out

    def _mission_current_changed(self) -> None:
        self._emit().mission_current_changed = True

    def _target(self) -> NavTarget:
        return self._steps[0].target if self._steps else IDLE_TARGET

    def _leave(self, new_mode: FlightMode | None) -> None:
        if self._mode is FlightMode.AUTO_MISSION and new_mode is not FlightMode.AUTO_MISSION \
                and self.mission_state == mav.MISSION_STATE_ACTIVE:
            self.mission_state = mav.MISSION_STATE_PAUSED
            self._mission_current_changed()

    def _enter(self, mode: FlightMode, state: NavState) -> None:
        p = state.position_ned_m
        self._steps = []
        self._last_point = None
        if mode is FlightMode.AUTO_LOITER:
            if self._reposition is not None:
                self._steps = self._plan_reposition(state)
            elif not state.landed:
                self._steps = [_Step(self._hold(p), math.inf)]
        elif mode is FlightMode.AUTO_TAKEOFF:
            height_m = self._takeoff_height_m if self._takeoff_height_m is not None else self.params.takeoff_alt_m
            self._takeoff_height_m = None
            self._steps = [self._climb(p, -height_m)]
        elif mode is FlightMode.AUTO_LAND:
            self._steps = [self._land(p)]
        elif mode is FlightMode.AUTO_RTL:
            self._steps = self._plan_rtl(state)
        elif mode is FlightMode.AUTO_MISSION and self.items:
            if self.mission_state == mav.MISSION_STATE_COMPLETE:
                self.current_seq, self._jumps_left, self._speed_m_s = 0, {}, None
            self.mission_state = mav.MISSION_STATE_ACTIVE
            self._mission_current_changed()
            self._start_item(state)

    def _run(self, state: NavState) -> None:
        for _ in range(4 * len(self.items) + 16):  # bounds a chain of items that complete at once
            if not self._steps:
                return
            step = self._steps[0]
            if step.started_s is None:
                step.started_s = state.time_s
            if not self._reached(step, state):
                return
            self._steps.pop(0)
            if step.target.kind in (TargetKind.LEG, TargetKind.TAKEOFF, TargetKind.HOLD):
                self._last_point = step.target.to_ned_m
            if not self._steps:
                self._steps_done(state)

    def _reached(self, step: _Step, state: NavState) -> bool:
        t, p = step.target, state.position_ned_m
        if t.kind is TargetKind.LEG:
            return (_horizontal_m(p, t.to_ned_m) <= t.acceptance_radius_m
                    and abs(p[2] - t.to_ned_m[2]) <= self.params.altitude_acceptance_m)
        if t.kind is TargetKind.TAKEOFF:
            return p[2] <= t.to_ned_m[2] + self.params.altitude_acceptance_m
        if t.kind is TargetKind.HOLD:
            return state.time_s - step.started_s >= step.hold_s
        if t.kind is TargetKind.LAND:
            return state.landed
        return True

    def _steps_done(self, state: NavState) -> None:
        out = self._emit()
        if self._mode is FlightMode.AUTO_MISSION:
            self._item_reached(self.current_seq)
            self.current_seq += 1
            self._start_item(state)
        elif self._mode is FlightMode.AUTO_TAKEOFF:
            out.takeoff_done = True
            self._steps = [_Step(self._hold(state.position_ned_m), math.inf)]
        elif self._mode in (FlightMode.AUTO_LAND, FlightMode.AUTO_RTL):
            out.landing_done = True

    # --- mission ---
    def _item_reached(self, seq: int) -> None:
        self._emit().items_reached.append(seq)

    def _start_item(self, state: NavState) -> None:
        """Plan the current item; DO items are done on the spot, so this may walk several."""
        for _ in range(4 * len(self.items) + 16):
            if self.current_seq >= len(self.items):
                self._complete(state)
                return
            item = self.items[self.current_seq]
            self._mission_current_changed()
            if item.command not in INSTANT_COMMANDS:
                self._steps = self._plan_item(item, state)
                if self._steps:
                    return
                self._item_reached(item.seq)
                self.current_seq += 1
                continue
            if item.command == mav.MAV_CMD_DO_JUMP:
                left = self._jumps_left.setdefault(item.seq, int(item.param2))
                if left > 0:
                    self._jumps_left[item.seq] = left - 1
                    self.current_seq = int(item.param1)
                    continue
            else:  # DO_CHANGE_SPEED: p2 > 0 sets, -2 back to default, anything else keeps
                if item.param2 > 0:
                    self._speed_m_s = item.param2
                elif item.param2 == -2:
                    self._speed_m_s = None
            self._item_reached(item.seq)
            self.current_seq += 1
        self._emit().texts.append(StatusText(mav.MAV_SEVERITY_WARNING,
                                             "mission: DO_JUMP loop without a flying item, holding"))
        self._steps = [_Step(self._hold(state.position_ned_m), math.inf)]

    def _complete(self, state: NavState) -> None:
        out = self._emit()
        self.current_seq = len(self.items) - 1
        self.mission_state = mav.MISSION_STATE_COMPLETE
        out.mission_complete = True
        out.texts.append(StatusText(mav.MAV_SEVERITY_INFO, "mission finished"))
        self._mission_current_changed()
        self._steps = [] if state.landed else [_Step(self._hold(state.position_ned_m), math.inf)]

    def _plan_item(self, item: MissionItem, state: NavState) -> list[_Step]:
        """A mission leg is the line from the previous item's point to this one's (PX4 flies the line
        between waypoints), not from wherever the vehicle was when the previous one was accepted."""
        p, cmd = state.position_ned_m, item.command
        start = self._last_point if self._last_point is not None and not state.landed else p
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            return [self._climb(p, item_ned(item, self.home)[2])]
        if cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._plan_rtl(state)
        if cmd == mav.MAV_CMD_NAV_DELAY:
            return [_Step(self._hold(p), item.param1)]
        yaw_rad = math.radians(item.param4) if math.isfinite(item.param4) else NAN
        if cmd == mav.MAV_CMD_NAV_LAND:
            if item.is_here:
                return [self._land(p)]
            n, e, _ = item_ned(item, self.home)
            return [self._leg(start, (n, e, start[2]), yaw_rad), self._land((n, e, start[2]))]
        steps = []
        if state.landed:  # PX4 takes off first when a mission starts on the ground without a takeoff item
            steps.append(self._climb(p, -self.params.takeoff_alt_m))
            start = (p[0], p[1], -self.params.takeoff_alt_m)
        to = item_ned(item, self.home)
        radius_m = item.param2 if cmd == mav.MAV_CMD_NAV_WAYPOINT and item.param2 > 0 else None
        steps.append(self._leg(start, to, yaw_rad, radius_m))
        hold_s = math.inf if cmd == mav.MAV_CMD_NAV_LOITER_UNLIM else item.param1
        if hold_s > 0:
            steps.append(_Step(self._hold(to, yaw_rad), hold_s))
        return steps

    # --- primitives ---
    def _hold(self, at_ned_m, yaw_rad: float = NAN) -> NavTarget:
        return NavTarget(TargetKind.HOLD, tuple(at_ned_m), yaw_rad=yaw_rad)

    def _climb(self, p, to_down_m: float) -> _Step:
        return _Step(NavTarget(TargetKind.TAKEOFF, (p[0], p[1], to_down_m), speed_m_s=self.params.takeoff_speed_m_s))

    def _land(self, p) -> _Step:
        return _Step(NavTarget(TargetKind.LAND, (p[0], p[1], NAN), speed_m_s=self.params.land_speed_m_s))

    def _leg(self, start, to, yaw_rad: float = NAN, radius_m: float | None = None,
             along_track: bool | None = None) -> _Step:
        """Yaw NaN on a mission leg means 'face along track' (PX4 MPC_YAW_MODE 0)."""
        return _Step(NavTarget(TargetKind.LEG, tuple(to), tuple(start), self.cruise_speed_m_s, yaw_rad,
                               not math.isfinite(yaw_rad) if along_track is None else along_track,
                               radius_m if radius_m is not None else self.params.acceptance_radius_m))

    def _plan_reposition(self, state: NavState) -> list[_Step]:
        p = state.position_ned_m
        ned, yaw_rad = self._reposition
        self._reposition = None
        to = tuple(c if math.isfinite(c) else here for c, here in zip(ned, p))
        return [self._leg(p, to, yaw_rad, along_track=False), _Step(self._hold(to, yaw_rad), math.inf)]

    def _plan_rtl(self, state: NavState) -> list[_Step]:
        """Climb to RTL_RETURN_ALT above home (never down), fly to home or the nearest rally point,
        descend to RTL_DESCEND_ALT above it, land. Steps already satisfied complete at once."""
        p = state.position_ned_m
        if state.landed:
            return [self._land(p)]
        dest = nearest_return_point(p, self.rally_ned_m)
        return_down_m = min(p[2], -self.params.rtl_return_alt_m, dest[2] - self.params.rtl_descend_alt_m)
        descend_down_m = max(return_down_m, dest[2] - self.params.rtl_descend_alt_m)
        climb_to = (p[0], p[1], return_down_m)
        over = (dest[0], dest[1], return_down_m)
        low = (dest[0], dest[1], descend_down_m)
        return [self._leg(p, climb_to, along_track=False), self._leg(climb_to, over),
                self._leg(over, low, along_track=False), self._land(low)]
