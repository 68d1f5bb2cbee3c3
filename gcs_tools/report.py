"""From MCAP logs to the paper's Table 1 (JSON + markdown) and figures like its Figs 3–9.

Attitude comes from the relayed sim truth (HIL_STATE_QUATERNION) when the log has it,
else from the autopilot's ATTITUDE; the report says which. Time is sim time.

Flight runs (a mission on the free plant) add a `"flight"` object (DESIGN §8) measured on the true
position against the mission's plan: cross-track error = horizontal distance to the planned polyline
(takeoff point, then every waypoint), altitude error = vertical distance to that leg's height at the
nearest point, both in cruise (from the takeoff item reached to the land item started, by
MISSION_ITEM_REACHED); the landing error is horizontal, at the end, to the planned land point; plus the
sim's touchdown speed and the largest tilt. Figures: the path seen from above and the altitude.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from autopilot.control import YAW_RELAXING
from autopilot.control.model import quat_to_euler
from autopilot.flight.mission import MissionItem, item_ned
from autopilot.geo import GeoPoint, ned_from_geodetic
from autopilot.mavio import mav

from .log import read_mcap

DIVERGE_DEG = 60.0
PRE_FAULT_FROM_S = 10.0  # default start of the pre-fault window (a scenario's settle_s overrides it)
HOLD_TOL_DEG = 5.0  # an axis is "held" while its |error| stays within this
AIRBORNE_M = 0.3  # a flight's attitude counts from this true height above its start
PHYSICS_NOTES = "physics.md"
# Table 1 of Wang & Xian (2020), post-fault, degrees. The paper's signed "max deviation" is stored as
# its magnitude, the max |error| of our one convention (its signs: ftc −, +, −; smc +, −, +).
PAPER_TABLE1 = {
    "ftc": {"max_abs_deg": [1.0050, 0.7318, 2.0019], "mean_deg": [-0.2738, 0.0342, -0.1781],
            "rms_deg": [0.4068, 0.2470, 0.9709]},
    "smc": {"max_abs_deg": [0.4993, 1.6166, 4.3880], "mean_deg": [0.1003, -0.8676, 2.9427],
            "rms_deg": [0.1325, 0.9886, 3.1795]},
}
AXES = ("roll", "pitch", "yaw")
_FAULT_RE = re.compile(r"stuck at (-?[\d.]+) deg t=([\d.]+)s")
_TOUCHDOWN_RE = re.compile(r"SIM: (?:touchdown|hard landing) at ([\d.]+) m/s")
WAYPOINT_COMMANDS = (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_LOITER_UNLIM)


@dataclass
class RunData:
    name: str
    t_s: np.ndarray
    eta_deg: np.ndarray
    eta_d_deg: np.ndarray
    source: str
    series: dict  # name -> (t, values)
    fault_time_s: float | None
    fault_angle_deg: float | None
    flight: FlightTrace | None = None  # a mission flown: the true path and the mission's events
    yaw_relaxed: bool = False  # a controller that gives up yaw by design (DESIGN §11): see error_deg

    def error_deg(self) -> np.ndarray:
        """η − η_d with every axis wrapped to ±180° (an Euler-state plant may tumble past it). A yaw-relaxing
        run's roll and pitch errors are the body-frame tilt errors its law works on (asin of h_y, −h_x with
        h = Rᵀ n_d): Euler roll and pitch compared at a yaw the spinning vehicle is not at mean nothing."""
        err = (self.eta_deg - self.eta_d_deg + 180.0) % 360.0 - 180.0
        if self.yaw_relaxed:
            h = np.einsum("nji,nj->ni", _rotations(np.radians(self.eta_deg)), _body_z(np.radians(self.eta_d_deg)))
            err[:, 0] = np.degrees(np.arcsin(np.clip(h[:, 1], -1.0, 1.0)))
            err[:, 1] = np.degrees(np.arcsin(np.clip(-h[:, 0], -1.0, 1.0)))
        return err

    def thrust_direction_error_deg(self) -> np.ndarray:
        """The angle between the body z axis (along the thrust) and the one asked for, whatever the yaw."""
        dot = np.einsum("ni,ni->n", _body_z(np.radians(self.eta_deg)), _body_z(np.radians(self.eta_d_deg)))
        return np.degrees(np.arccos(np.clip(dot, -1.0, 1.0)))

    def yaw_rate_rad_s(self) -> np.ndarray:
        """ψ̇ from the unwrapped yaw (≈ the body z rate at small tilt): the spin of a yaw-relaxed run."""
        if len(self.t_s) < 2:
            return np.zeros(len(self.t_s))
        return np.gradient(np.unwrap(np.radians(self.eta_deg[:, 2])), self.t_s)


def _rotations(eta_rad: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations body → NED of ZYX Euler angles (N, 3)."""
    sf, cf, st, ct, sp, cp = _trig(eta_rad)
    z0, z1, z2 = _z_column(sf, cf, st, ct, sp, cp)
    return np.stack([np.stack([ct * cp, sf * st * cp - cf * sp, z0], axis=1),
                     np.stack([ct * sp, sf * st * sp + cf * cp, z1], axis=1),
                     np.stack([-st, sf * ct, z2], axis=1)], axis=1)


def _body_z(eta_rad: np.ndarray) -> np.ndarray:
    """(N, 3) the body z axis in NED: `_rotations`' third column, without the rest (the reports take it for every
    sample of every run)."""
    return np.stack(_z_column(*_trig(eta_rad)), axis=1)


def _trig(eta_rad: np.ndarray) -> tuple:
    """sin and cos of roll, pitch and yaw, each (N,)."""
    return (np.sin(eta_rad[:, 0]), np.cos(eta_rad[:, 0]), np.sin(eta_rad[:, 1]), np.cos(eta_rad[:, 1]),
            np.sin(eta_rad[:, 2]), np.cos(eta_rad[:, 2]))


def _z_column(sf, cf, st, ct, sp, cp) -> tuple:
    return cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct


def _quat_to_euler_deg(quaternions) -> np.ndarray:
    return np.degrees(np.array([quat_to_euler(q) for q in quaternions]).reshape(-1, 3))


def _hold(t_query: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Zero-order hold of samples (t, v) at t_query (before the first sample: the first value)."""
    idx = np.clip(np.searchsorted(t, t_query, side="right") - 1, 0, len(t) - 1)
    return v[idx]


@dataclass
class FlightPlan:
    """A mission's geometry in local NED about `home`: the polyline flown in cruise (the takeoff point,
    then every waypoint), the planned land point, and the items that bound cruise."""

    home: GeoPoint
    path_ned_m: np.ndarray  # (K, 3)
    land_ne_m: tuple[float, float] | None
    takeoff_seq: int | None  # cruise starts when this item is reached …
    land_seq: int | None  # … and ends when this one starts (the item before it is reached)
    last_seq: int
    holds: list[tuple[int, tuple[float, float], float]] = field(default_factory=list)  # (seq, north/east, s):
    # the waypoints and LOITER_TIMEs that hold position, reached (MISSION_ITEM_REACHED) when the hold ends


@dataclass
class FlightTrace:
    """One flight: true position and tilt (sim truth), the autopilot's estimate, and the mission's events."""

    t_s: np.ndarray
    position_ned_m: np.ndarray  # (N, 3) truth
    tilt_deg: np.ndarray  # (N,) truth: angle of the body z axis from the vertical
    items_reached: list[tuple[float, int]]  # (sim time, seq) of MISSION_ITEM_REACHED
    touchdown_speeds_m_s: list[float]
    completed: bool  # the last item reached, and the vehicle ended landed and disarmed
    estimate: tuple[np.ndarray, np.ndarray] | None = None  # (t, (M, 3) NED about the plan's home): the
    # autopilot's own position, from its geodetic estimate (so the frame is the plan's, whatever home it chose)
    texts: list[tuple[float, str]] = field(default_factory=list)  # (sim time, STATUSTEXT) the autopilot sent


LEAVE_TAKEOFF_M = 1.0  # cruise begins once the vehicle is this far from the takeoff point


def plan_from_items(items: list[MissionItem], home: GeoPoint) -> FlightPlan:
    """The planned polyline of a mission that starts on the ground at home (the vehicle's start)."""
    here = (0.0, 0.0, 0.0)
    path, takeoff_seq, land_seq, land, holds = [], None, None, None, []
    for item in items:
        hold_s = item.param1 if item.command in (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_TIME) else 0.0
        if hold_s > 0:
            holds.append((item.seq, tuple(item_ned(item, home)[:2]), float(hold_s)))
        if item.command == mav.MAV_CMD_NAV_TAKEOFF:
            here = (here[0], here[1], item_ned(item, home)[2])
            takeoff_seq = item.seq if takeoff_seq is None else takeoff_seq
        elif item.command in WAYPOINT_COMMANDS:
            if not path:  # no takeoff item: the vehicle climbs where it stands, then flies to the waypoint
                path.append((here[0], here[1], item_ned(item, home)[2]))
            here = item_ned(item, home)
        elif item.command in (mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            land_seq = item.seq
            if item.command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                land = (0.0, 0.0)
            else:
                land = (here[0], here[1]) if item.is_here else tuple(item_ned(item, home)[:2])
            path.append(here)
            here = (land[0], land[1], here[2])
        else:
            continue
        path.append(here)
    dedup = [p for i, p in enumerate(path) if i == 0 or p != path[i - 1]]
    return FlightPlan(home, np.array(dedup, dtype=float).reshape(-1, 3), land, takeoff_seq, land_seq,
                      items[-1].seq if items else -1, holds)


def scenario_plan(sc) -> FlightPlan | None:
    """The plan a flight scenario's errors are measured against (None for an attitude experiment)."""
    return plan_from_items(sc.mission_items(), sc.world_config().home) if sc.has_mission else None


def distance_to_polyline(points_ne: np.ndarray, polyline_ned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per point: the horizontal distance to the nearest segment of the polyline, and the polyline's down
    position at that nearest point (interpolated along the segment)."""
    pts = np.asarray(points_ne, dtype=float).reshape(-1, 2)
    line = np.asarray(polyline_ned, dtype=float).reshape(-1, 3)
    if len(line) == 1:
        line = np.vstack([line, line])
    a, b = line[:-1], line[1:]  # (S, 3)
    ab = b[:, :2] - a[:, :2]
    length2 = (ab ** 2).sum(axis=1)
    rel = pts[:, None, :] - a[None, :, :2]  # (N, S, 2)
    u = np.where(length2 > 0, (rel * ab[None]).sum(axis=2) / np.where(length2 > 0, length2, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    nearest = a[None, :, :2] + u[..., None] * ab[None]
    dist = np.hypot(*(pts[:, None, :] - nearest).transpose(2, 0, 1))
    best = np.argmin(dist, axis=1)
    rows = np.arange(len(pts))
    down = a[best, 2] + u[rows, best] * (b[best, 2] - a[best, 2])
    return dist[rows, best], down


def first_reached(items_reached: list[tuple[float, int]]) -> dict[int, float]:
    """seq -> the sim time of its first MISSION_ITEM_REACHED (a DO_JUMP loop reaches items again)."""
    reached = {}
    for t, seq in items_reached:
        reached.setdefault(seq, t)
    return reached


def cruise_window(plan: FlightPlan, items_reached: list[tuple[float, int]]) -> tuple[float, float] | None:
    """From the takeoff item reached to the land item started; None when the mission never got there."""
    reached = first_reached(items_reached)
    start = reached.get(plan.takeoff_seq) if plan.takeoff_seq is not None else min(reached.values(), default=None)
    if plan.land_seq is not None:
        end = reached.get(plan.land_seq - 1)
    else:
        end = reached.get(plan.last_seq)
    if start is None or end is None or end <= start:
        return None
    return start, end


def flight_cruise_window(trace: FlightTrace, plan: FlightPlan) -> tuple[float, float] | None:
    """`cruise_window`, begun when the vehicle has left the takeoff point (LEAVE_TAKEOFF_M along the first
    leg): the takeoff item counts as reached NAV_MC_ALT_RAD below its height, and the climb's end is not cruise."""
    window = cruise_window(plan, trace.items_reached)
    if window is None or not len(plan.path_ned_m):
        return window
    t, pos = trace.t_s, trace.position_ned_m
    start = plan.path_ned_m[0, :2]
    away = (t >= window[0]) & (t <= window[1]) & (np.hypot(pos[:, 0] - start[0], pos[:, 1] - start[1])
                                                  >= LEAVE_TAKEOFF_M)
    return (float(t[np.argmax(away)]), window[1]) if away.any() else window


FAULT_TRANSIENT_S = 3.0  # the after-fault flight errors count from this long after the fault (DESIGN §8)


def flight_metrics(trace: FlightTrace, plan: FlightPlan, fault_time_s: float | None = None) -> dict:
    """DESIGN §8's flight keys, and the same seen from the autopilot's estimate: its cross-track (what the
    control achieved) and the navigation error |estimate − truth| (what the sensors let it know); the true
    cross-track is about their sum. None where the flight never reached the phase a number needs.
    With a fault: the horizontal (cross-track) and altitude errors from FAULT_TRANSIENT_S after it to the
    land item's start, or to the end of the run if the vehicle never got there (it came down early)."""
    window = flight_cruise_window(trace, plan)
    result = {"completed": bool(trace.completed), "cruise_window_s": list(window) if window else None,
              "cross_track_rms_m": None, "cross_track_max_m": None, "altitude_error_max_m": None,
              "cross_track_estimate_rms_m": None, "cross_track_estimate_max_m": None,
              "altitude_error_estimate_max_m": None, "navigation_error_rms_m": None,
              "navigation_error_max_m": None}
    pos = trace.position_ned_m
    if window is not None:
        cruise = (trace.t_s >= window[0]) & (trace.t_s <= window[1])
        if cruise.any():
            dist, down = distance_to_polyline(pos[cruise, :2], plan.path_ned_m)
            result["cross_track_rms_m"] = _rms(dist)
            result["cross_track_max_m"] = round(float(dist.max()), 4)
            result["altitude_error_max_m"] = round(float(np.abs(pos[cruise, 2] - down).max()), 4)
        if trace.estimate is not None and len(trace.t_s) > 1:
            t_est, est = trace.estimate
            inside = (t_est >= window[0]) & (t_est <= window[1])
            if inside.any():
                dist, down = distance_to_polyline(est[inside, :2], plan.path_ned_m)
                result["cross_track_estimate_rms_m"] = _rms(dist)
                result["cross_track_estimate_max_m"] = round(float(dist.max()), 4)
                result["altitude_error_estimate_max_m"] = round(float(np.abs(est[inside, 2] - down).max()), 4)
                true_ne = np.column_stack([np.interp(t_est[inside], trace.t_s, pos[:, i]) for i in range(2)])
                nav = np.hypot(*(est[inside, :2] - true_ne).T)
                result["navigation_error_rms_m"] = _rms(nav)
                result["navigation_error_max_m"] = round(float(nav.max()), 4)
    result.update(hold_metrics(trace, plan))
    result["horizontal_error_max_after_fault_m"] = result["altitude_error_max_after_fault_m"] = None
    if fault_time_s is not None and len(pos):
        end = window[1] if window is not None else trace.t_s[-1]
        after = (trace.t_s >= fault_time_s + FAULT_TRANSIENT_S) & (trace.t_s <= end)
        if after.any():
            dist, down = distance_to_polyline(pos[after, :2], plan.path_ned_m)
            result["horizontal_error_max_after_fault_m"] = round(float(dist.max()), 4)
            result["altitude_error_max_after_fault_m"] = round(float(np.abs(pos[after, 2] - down).max()), 4)
    landing = None
    if plan.land_ne_m is not None and len(pos):
        landing = round(float(np.hypot(pos[-1, 0] - plan.land_ne_m[0], pos[-1, 1] - plan.land_ne_m[1])), 4)
    result["landing_error_m"] = landing
    result["landing_error_estimate_m"] = None
    if plan.land_ne_m is not None and trace.estimate is not None and len(trace.estimate[0]):
        last = trace.estimate[1][-1]
        result["landing_error_estimate_m"] = round(float(np.hypot(last[0] - plan.land_ne_m[0],
                                                                  last[1] - plan.land_ne_m[1])), 4)
    speeds = trace.touchdown_speeds_m_s
    result["touchdown_speed_m_s"] = round(float(max(speeds)), 4) if speeds else None
    result["touchdowns"] = len(speeds)
    result["max_tilt_deg"] = round(float(trace.tilt_deg.max()), 4) if len(trace.tilt_deg) else None
    return result


HOLD_SETTLE_S = 2.0  # a hold is judged from this long after it began (the arrival's own transient)


def hold_metrics(trace: FlightTrace, plan: FlightPlan) -> dict:
    """Position hold: the true horizontal distance from each holding item's point over its hold (the
    hold_s before its MISSION_ITEM_REACHED, less HOLD_SETTLE_S); None without a hold flown."""
    reached = first_reached(trace.items_reached)
    errors = []
    for seq, ne, hold_s in plan.holds:
        if seq not in reached or not math.isfinite(hold_s):
            continue
        window = (trace.t_s >= reached[seq] - hold_s + HOLD_SETTLE_S) & (trace.t_s <= reached[seq])
        errors.append(np.hypot(trace.position_ned_m[window, 0] - ne[0], trace.position_ned_m[window, 1] - ne[1]))
    flat = np.concatenate(errors) if errors else np.array([])
    if not len(flat):
        return {"hold_error_rms_m": None, "hold_error_max_m": None}
    return {"hold_error_rms_m": _rms(flat), "hold_error_max_m": round(float(flat.max()), 4)}


def _rms(x: np.ndarray) -> float:
    return round(float(np.sqrt((np.asarray(x) ** 2).mean())), 4)


def tilt_deg(quaternions) -> np.ndarray:
    """Angle between the body z axis and the vertical, of (w, x, y, z) quaternions."""
    q = np.asarray(quaternions, dtype=float).reshape(-1, 4)
    r33 = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    return np.degrees(np.arccos(np.clip(r33, -1.0, 1.0)))


def flight_from_messages(msgs: dict, plan: FlightPlan, items_reached: list[tuple[float, int]]) -> FlightTrace:
    """A SITL flight from its log: truth from HIL_STATE_QUATERNION (lat/lon degE7, alt mm AMSL), the
    estimate from GLOBAL_POSITION_INT, touchdowns from the sim, the end state from HEARTBEAT and
    EXTENDED_SYS_STATE. MISSION_ITEM_REACHED carries no time: the runner stamps it (`items_reached`)."""
    truth = msgs.get("HIL_STATE_QUATERNION", [])
    t = np.array([m["time_usec"] for m in truth], dtype=float) / 1e6
    pos = np.array([ned_from_geodetic(GeoPoint(m["lat"] * 1e-7, m["lon"] * 1e-7, m["alt"] * 1e-3), plan.home)
                    for m in truth], dtype=float).reshape(-1, 3)
    tilt = tilt_deg([m["attitude_quaternion"] for m in truth])
    order = np.argsort(t, kind="stable")
    fused = msgs.get("GLOBAL_POSITION_INT", [])
    estimate = (np.array([m["time_boot_ms"] for m in fused], dtype=float) / 1e3,
                np.array([ned_from_geodetic(GeoPoint(m["lat"] * 1e-7, m["lon"] * 1e-7, m["alt"] * 1e-3), plan.home)
                          for m in fused], dtype=float).reshape(-1, 3)) if fused else None
    speeds = [m["value"] for m in msgs.get("NAMED_VALUE_FLOAT", []) if m["name"] == "touchdown"]
    if not speeds:  # the sim's STATUSTEXT says the same where the autopilot does not relay the value
        speeds = [float(x.group(1)) for x in (_TOUCHDOWN_RE.search(m["text"]) for m in msgs.get("STATUSTEXT", []))
                  if x]
    beats = [m for m in msgs.get("HEARTBEAT", []) if m.get("type") != mav.MAV_TYPE_GCS]
    armed_at_end = bool(beats) and bool(beats[-1]["base_mode"] & mav.MAV_MODE_FLAG_SAFETY_ARMED)
    states = [m["landed_state"] for m in msgs.get("EXTENDED_SYS_STATE", [])]
    flew = any(s != mav.MAV_LANDED_STATE_ON_GROUND for s in states)
    landed = bool(states) and states[-1] == mav.MAV_LANDED_STATE_ON_GROUND
    done = any(seq == plan.last_seq for _, seq in items_reached)
    return FlightTrace(t[order], pos[order], tilt[order], list(items_reached), speeds,
                       done and flew and landed and not armed_at_end, estimate)


def load_run(path: str | Path, name: str | None = None, plan: FlightPlan | None = None,
             items_reached: list[tuple[float, int]] | None = None) -> RunData:
    """`plan`: a flight run; its trace is read from the same log (`items_reached` stamped by the runner)."""
    msgs = read_mcap(path)
    truth = msgs.get("HIL_STATE_QUATERNION", [])
    att = msgs.get("ATTITUDE", [])
    if len(truth) > 1:
        t = np.array([m["time_usec"] for m in truth]) / 1e6
        eta = _quat_to_euler_deg(m["attitude_quaternion"] for m in truth)
        source = "sim truth (HIL_STATE_QUATERNION)"
    elif att:
        t = np.array([m["time_boot_ms"] for m in att]) / 1e3
        eta = np.degrees(np.array([[m["roll"], m["pitch"], m["yaw"]] for m in att]))
        source = "autopilot estimate (ATTITUDE)"
    else:
        raise ValueError(f"{path}: no ATTITUDE or HIL_STATE_QUATERNION messages")
    order = np.argsort(t, kind="stable")
    t, eta = t[order], eta[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    t, eta = t[keep], eta[keep]
    targets = msgs.get("ATTITUDE_TARGET", [])
    if targets:
        tt = np.array([m["time_boot_ms"] for m in targets]) / 1e3
        eta_d = _hold(t, tt, _quat_to_euler_deg(m["q"] for m in targets))
    else:
        eta_d = np.zeros_like(eta)
    series = {}
    for m in msgs.get("NAMED_VALUE_FLOAT", []):
        series.setdefault(m["name"], []).append((m["time_boot_ms"] / 1e3, m["value"]))
    for m in msgs.get("DEBUG_VECT", []):
        series.setdefault(m["name"], []).append((m["time_usec"] / 1e6, (m["x"], m["y"], m["z"])))
    for m in msgs.get("SERVO_OUTPUT_RAW", []):
        series.setdefault("pwm", []).append((m["time_usec"] / 1e6, tuple(m[f"servo{i}_raw"] for i in range(1, 5))))
    series = {k: (np.array([a for a, _ in v]), np.array([b for _, b in v], dtype=float)) for k, v in series.items()}
    fault_t = fault_angle = None
    for m in msgs.get("STATUSTEXT", []):
        match = _FAULT_RE.search(m["text"])
        if match:
            fault_angle, fault_t = float(match.group(1)), float(match.group(2))
            break
    flight = flight_from_messages(msgs, plan, items_reached or []) if plan is not None else None
    return RunData(name or Path(path).stem, t, eta, eta_d, source, series, fault_t, fault_angle, flight)


def _stats(err: np.ndarray) -> dict:
    """max |error|, signed mean and RMS per axis: one convention everywhere (README, JSON, markdown)."""
    if len(err) == 0:
        return {"max_abs_deg": [None] * 3, "mean_deg": [None] * 3, "rms_deg": [None] * 3, "samples": 0}
    return {"max_abs_deg": np.abs(err).max(axis=0).round(4).tolist(), "mean_deg": err.mean(axis=0).round(4).tolist(),
            "rms_deg": np.sqrt((err ** 2).mean(axis=0)).round(4).tolist(), "samples": int(len(err))}


def _max_rms(x: np.ndarray) -> dict:
    if not len(x):
        return {"max": None, "rms": None}
    return {"max": round(float(x.max()), 4), "rms": _rms(x)}


def _first_beyond(t: np.ndarray, err: np.ndarray, tol_deg: float) -> list:
    """Per axis, the first time |error| exceeds tol_deg (None: never)."""
    out = []
    for i in range(3):
        idx = np.where(~(np.abs(err[:, i]) <= tol_deg))[0]  # NaN is beyond every tolerance
        out.append(round(float(t[idx[0]]), 3) if len(idx) else None)
    return out


def metrics(run: RunData, fault_time_s: float | None, pre_fault_from_s: float | None = None,
            hold_tol_deg: float = HOLD_TOL_DEG) -> dict:
    """Table 1 metrics: pre-fault `pre_fault_from_s` ≤ t < t_f, post-fault t ≥ t_f, cut at divergence (±60°),
    and what happened in plain words: held, lost at t = …, or never held (beyond ±hold_tol_deg)."""
    err = run.error_deg()
    t_f = fault_time_s if fault_time_s is not None else np.inf
    relaxed = run.yaw_relaxed and fault_time_s is not None
    judged = err.copy()  # what divergence and "lost" are judged on: a yaw-relaxing run's yaw is free after t_f
    if relaxed:
        judged[run.t_s >= t_f, 2] = 0.0
    out_of_bounds = np.where(~(np.abs(judged).max(axis=1) <= DIVERGE_DEG))[0]  # a NaN state is out of bounds
    diverged_at = float(run.t_s[out_of_bounds[0]]) if len(out_of_bounds) else None
    valid = run.t_s < diverged_at if diverged_at is not None else np.ones(len(run.t_s), bool)
    if pre_fault_from_s is None:
        pre_fault_from_s = min(PRE_FAULT_FROM_S, 0.5 * fault_time_s) if fault_time_s is not None else PRE_FAULT_FROM_S
    in_air = airborne(run)
    pre = valid & in_air & (run.t_s >= pre_fault_from_s) & (run.t_s < t_f)
    post = valid & in_air & (run.t_s >= t_f)
    uncut = in_air & (run.t_s >= t_f)  # every post-fault sample: shows roll/pitch held while yaw spins away
    end_s = float(run.t_s[-1]) if len(run.t_s) else 0.0
    result = {"diverged": diverged_at is not None, "diverged_at_s": diverged_at, "attitude_source": run.source,
              "windows_s": {"pre_fault": [pre_fault_from_s, min(t_f, end_s)],
                            "post_fault": [fault_time_s, end_s] if fault_time_s is not None else None},
              "pre_fault": _stats(err[pre]), "post_fault": _stats(err[post]), "post_fault_uncut": _stats(err[uncut]),
              "fault_detected_at_s": run.fault_time_s, "fault_angle_deg": run.fault_angle_deg,
              "hold_tol_deg": hold_tol_deg, "in_flight": run.flight is not None, "yaw_relaxed": relaxed}
    if relaxed:  # yaw is not an error after the fault (DESIGN §8)
        for window in ("post_fault", "post_fault_uncut"):
            for key in ("max_abs_deg", "mean_deg", "rms_deg"):
                result[window][key][2] = None
    thrust_error = run.thrust_direction_error_deg()
    result["thrust_direction_error_deg"] = {name: _max_rms(thrust_error[mask]) for name, mask in
                                            (("pre_fault", pre), ("post_fault", post))}
    if fault_time_s is not None:
        spin = np.abs(run.yaw_rate_rad_s()[post])
        result["spin_rate_rad_s"] = ({"mean": round(float(spin.mean()), 3), "max": round(float(spin.max()), 3)}
                                     if len(spin) else {"mean": None, "max": None})
    settled = in_air & (run.t_s >= pre_fault_from_s)
    result["lost_at_s"] = _first_beyond(run.t_s[settled], judged[settled], hold_tol_deg)
    result["outcome"] = _outcome(result, fault_time_s)
    return result


def airborne(run: RunData) -> np.ndarray:
    """Per sample, whether a flight is in the air (true height above its start > AIRBORNE_M); all True for
    the attitude experiments. On the ground a flight's attitude set-point means nothing."""
    if run.flight is None or not len(run.flight.t_s):
        return np.ones(len(run.t_s), bool)
    down = run.flight.position_ned_m[:, 2]
    return np.interp(run.t_s, run.flight.t_s, down[0] - down) > AIRBORNE_M


def _outcome(r: dict, fault_time_s: float | None) -> str:
    """One line a reader can trust: held / lost at t = … / never held, per axis where they differ. A flight
    with no fault manoeuvres by design: its line reports the tracking in the air, with no verdict."""
    tol = r["hold_tol_deg"]
    pre = r["pre_fault"]
    if r["in_flight"] and fault_time_s is None:
        if r["diverged"]:
            return f"attitude lost in flight at t = {r['diverged_at_s']:.2f} s (beyond ±{DIVERGE_DEG:g}°)"
        if not pre["samples"]:
            return "never in the air"
        return ("in the air, the attitude followed the position loop's set-points within max |error| "
                + ", ".join(f"{AXES[i]} {pre['max_abs_deg'][i]:.1f}°" for i in range(3)) + " (RMS "
                + ", ".join(f"{pre['rms_deg'][i]:.2f}°" for i in range(3)) + ")")
    if pre["samples"] and max(pre["max_abs_deg"]) > tol:
        worst = int(np.argmax(pre["max_abs_deg"]))
        return (f"never held: {AXES[worst]} error reached {pre['max_abs_deg'][worst]:.1f}° before the fault "
                f"(beyond ±{tol:g}°)")
    if fault_time_s is not None and r["post_fault_uncut"]["samples"] == 0:
        return "no samples after the fault time: the run ended before it"
    lost = r["lost_at_s"]
    if r["yaw_relaxed"]:
        spin = r["spin_rate_rad_s"]
        gave_up = (f"gave up yaw after the fault by design, spinning at {spin['mean']:.1f} rad/s on average "
                   f"(max {spin['max']:.1f}); ") if spin["mean"] is not None else ""
        full = r["post_fault_uncut"]["max_abs_deg"]
        if lost[0] is None and lost[1] is None:
            return (gave_up + f"roll and pitch (body frame) held within {full[0]:.2f}°, {full[1]:.2f}°, thrust "
                    f"direction within {r['thrust_direction_error_deg']['post_fault']['max']:.2f}°")
        when = min(t for t in lost[:2] if t is not None)
        if r["diverged"]:
            return gave_up + f"roll/pitch (body frame) lost at t = {r['diverged_at_s']:.2f} s (beyond ±{DIVERGE_DEG:g}°)"
        return (gave_up + f"roll/pitch (body frame) first beyond ±{tol:g}° at t = {when:.2f} s, max {full[0]:.2f}°, "
                f"{full[1]:.2f}°; thrust direction within {r['thrust_direction_error_deg']['post_fault']['max']:.2f}°")
    if all(t is None for t in lost):
        window = r["post_fault_uncut"] if fault_time_s is not None else pre
        return (f"held{' through the fault' if fault_time_s is not None else ''} (max |error| "
                + ", ".join(f"{AXES[i]} {window['max_abs_deg'][i]:.2f}°" for i in range(3)) + ")")
    parts = []
    for when in sorted({t for t in lost if t is not None}):
        axes = [AXES[i] for i in range(3) if lost[i] == when]
        after = f", {when - fault_time_s:.2f} s after the fault" if fault_time_s is not None else ""
        parts.append(f"{' and '.join(axes)} lost at t = {when:.2f} s{after}")
    kept = [AXES[i] for i in range(3) if lost[i] is None]
    if kept:
        full = r["post_fault_uncut"]["max_abs_deg"]
        parts.append(" and ".join(kept) + " held (max |error| "
                     + ", ".join(f"{full[AXES.index(a)]:.2f}°" for a in kept) + ")")
    return f"{'; '.join(parts)} (beyond ±{tol:g}°)"


def _fmt(x) -> str:
    return "—" if x is None else f"{x:.4f}°"


def title_of(name: str, reference: str | None, fault_time_s: float | None) -> str:
    if reference == "paper_table1":
        return f"{name}: the paper's Table 1, reproduced"
    return f"{name}: attitude error {'before and after the fault' if fault_time_s is not None else ''}".rstrip()


def markdown_table(name: str, results: dict, fault_time_s: float | None, sim_speed_x: float | None,
                   description: str = "", reference: str | None = None) -> str:
    lines = [f"# {title_of(name, reference, fault_time_s)}", ""]
    if description:
        lines += [description.strip(), ""]
    first = next(iter(results.values()))
    if fault_time_s is not None:
        lo, hi = first["windows_s"]["pre_fault"]
        lines.append(f"Fault at t_f = {fault_time_s:g} s. Error = η − η_d per axis (yaw wrapped to ±180°). "
                     f"Post-fault: t ≥ t_f; pre-fault: {lo:g} s ≤ t < {hi:g} s. Every window stops where a run "
                     f"diverged (an angle beyond ±{DIVERGE_DEG:g}°).")
    if sim_speed_x:
        how = "In-process simulation" if all(r["attitude_source"].startswith("in-process") for r in results.values()) \
            else "Lockstep SITL (separate processes over UDP)"
        lines.append(f"{how} ran at {sim_speed_x:.1f}× real time.")
    lines += ["", "## What happened", ""]
    for c, r in results.items():
        lines.append(f"- **{c}**: {r['outcome']}.")
    flight = all(r["in_flight"] for r in results.values())
    lines += ["", "## Post-fault error" if fault_time_s is not None else
              "## Attitude error in the air" if flight else "## Error", ""]
    paper = PAPER_TABLE1 if reference == "paper_table1" else {}
    controllers = list(results)
    head = "| | " + " | ".join(f"{c} (ours) | {c} (paper)" if c in paper else c for c in controllers) + " |"
    lines += [head, "|" + "---|" * (1 + sum(2 if c in paper else 1 for c in controllers))]
    window = "post_fault" if fault_time_s is not None else "pre_fault"
    for label, key in (("max \\|error\\|", "max_abs_deg"), ("mean error", "mean_deg"), ("RMS error", "rms_deg")):
        for i, axis in enumerate(AXES):
            cells = []
            for c in controllers:
                cells.append(_fmt(results[c][window][key][i]))
                if c in paper:
                    cells.append(_fmt(paper[c][key][i]))
            lines.append(f"| {axis} {label} | " + " | ".join(cells) + " |")
    lines.append("")
    if paper:
        lines.append("The paper reports a signed maximum deviation; its magnitude is the max |error| shown here.")
    for c in controllers:
        r = results[c]
        pre = r["pre_fault"]["max_abs_deg"]
        when = "in the air" if r["in_flight"] and fault_time_s is None else "pre-fault"
        lines.append(f"- **{c}**: {when} max |error| {', '.join(_fmt(v) for v in pre)} (roll, pitch, yaw); "
                     f"attitude from {r['attitude_source']}.")
        if fault_time_s is not None:
            thrust, spin = r["thrust_direction_error_deg"]["post_fault"], r["spin_rate_rad_s"]
            if thrust["max"] is not None:
                lines.append(f"  After the fault: thrust direction error max {thrust['max']:.2f}° (RMS "
                             f"{thrust['rms']:.2f}°), yaw rate |ψ̇| mean {spin['mean']:.1f} rad/s, max {spin['max']:.1f}"
                             + (" — yaw given up by design, roll and pitch are body-frame errors" if r["yaw_relaxed"]
                                else "") + ".")
        if r["diverged"]:
            full = r["post_fault_uncut"]["max_abs_deg"]
            lines.append(f"  Diverged at t = {r['diverged_at_s']:.2f} s: the table covers "
                         f"{r['diverged_at_s'] - (fault_time_s or 0.0):.2f} s after the fault. Over the whole "
                         f"post-fault window max |error| is {', '.join(_fmt(v) for v in full)} (roll, pitch, yaw).")
    lines += ["", f"Why the physical plants behave as they do: [physics.md]({PHYSICS_NOTES}), the notes shipped "
                  "with tri-ftc (copied beside this report).", ""]
    return "\n".join(lines)


def _m(x, unit: str = "m") -> str:
    return "—" if x is None else f"{x:.2f} {unit}"


def flight_markdown(results: dict) -> str:
    """The flight section: one line of numbers per run, true and as the autopilot saw it."""
    lines = ["## Flight", "",
             "True position against the mission's plan. Cross-track = horizontal distance to the planned "
             "polyline, altitude error = vertical distance to the leg's height, both in cruise (from leaving the "
             "takeoff point to the land item's start); landing error horizontal, at the end, to the planned land "
             "point.", "",
             "| run | completed | cross-track RMS | cross-track max | altitude error max | landing error "
             "| touchdown speed | max tilt |", "|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        f = r["flight"]
        lines.append(f"| {name} | {'yes' if f['completed'] else 'no'} | {_m(f['cross_track_rms_m'])} | "
                     f"{_m(f['cross_track_max_m'])} | {_m(f['altitude_error_max_m'])} | {_m(f['landing_error_m'])} | "
                     f"{_m(f['touchdown_speed_m_s'], 'm/s')} | {_m(f['max_tilt_deg'], '°')} |")
    if any(r["flight"].get("horizontal_error_max_after_fault_m") is not None for r in results.values()):
        lines += ["", f"After the fault (from {FAULT_TRANSIENT_S:g} s after it to the land item's start, or to the "
                  "end of the run if the vehicle came down before): the largest true horizontal (cross-track) and "
                  "altitude errors, and the spin.", "",
                  "| run | horizontal error max | altitude error max | spin mean | spin max |", "|---|---|---|---|---|"]
        for name, r in results.items():
            f, spin = r["flight"], r.get("spin_rate_rad_s") or {}
            lines.append(f"| {name} | {_m(f['horizontal_error_max_after_fault_m'])} | "
                         f"{_m(f['altitude_error_max_after_fault_m'])} | {_m(spin.get('mean'), 'rad/s')} | "
                         f"{_m(spin.get('max'), 'rad/s')} |")
    if any(r["flight"].get("navigation_error_rms_m") is not None for r in results.values()):
        lines += ["", "The same cruise split in two: the cross-track of the autopilot's own position estimate "
                  "(what its control achieved) and the navigation error |estimate − truth| (what its sensors "
                  "let it know: a GPS error no GPS-only autopilot can see). The true cross-track is about their "
                  "sum.", "",
                  "| run | cross-track RMS (estimate) | cross-track max (estimate) | altitude error max (estimate) "
                  "| landing error (estimate) | navigation error RMS | navigation error max |",
                  "|---|---|---|---|---|---|---|"]
        for name, r in results.items():
            f = r["flight"]
            lines.append(f"| {name} | {_m(f.get('cross_track_estimate_rms_m'))} | "
                         f"{_m(f.get('cross_track_estimate_max_m'))} | {_m(f.get('altitude_error_estimate_max_m'))} | "
                         f"{_m(f.get('landing_error_estimate_m'))} | "
                         f"{_m(f.get('navigation_error_rms_m'))} | "
                         f"{_m(f.get('navigation_error_max_m'))} |")
    lines.append("")
    for name, r in results.items():
        f = r["flight"]
        window = f["cruise_window_s"]
        cruise = f"cruise {window[0]:.1f}–{window[1]:.1f} s" if window else "never reached cruise"
        hold = "" if f.get("hold_error_max_m") is None else (
            f"; position hold within {f['hold_error_max_m']:.2f} m (RMS {f['hold_error_rms_m']:.2f} m, true)")
        lines.append(f"- **{name}**: {'mission completed: landed and disarmed' if f['completed'] else 'mission not completed'}"
                     f"; {cruise}{hold}; {f['touchdowns']} touchdown(s).")
    return "\n".join(lines) + "\n"


def flight_figures(runs: list[RunData], plan: FlightPlan, out_dir: Path) -> list[Path]:
    """path.png (top view, plan vs true path and estimate) and altitude.png (height above home vs time)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    flown = [r for r in runs if r.flight is not None]
    fig, ax = plt.subplots(1, 1, figsize=(6.5, 6.5))
    ax.plot(plan.path_ned_m[:, 1], plan.path_ned_m[:, 0], "k--", linewidth=1.2, label="plan")
    if plan.land_ne_m is not None:
        ax.plot(plan.land_ne_m[1], plan.land_ne_m[0], "kx", markersize=10, label="planned land point")
    for run in flown:
        tr = run.flight
        line, = ax.plot(tr.position_ned_m[:, 1], tr.position_ned_m[:, 0], linewidth=1.0, label=f"{run.name} (truth)")
        if tr.estimate is not None:
            ax.plot(tr.estimate[1][:, 1], tr.estimate[1][:, 0], ":", color=line.get_color(), linewidth=0.9,
                    label=f"{run.name} (estimate)")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Path seen from above")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    paths = [out_dir / "path.png"]
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(1, 1, figsize=(8, 3.8))
    for height in sorted({round(-d, 3) for d in plan.path_ned_m[:, 2]}):
        ax.axhline(height, color="k", linestyle="--", linewidth=0.8)
    for run in flown:
        tr = run.flight
        line, = ax.plot(tr.t_s, -tr.position_ned_m[:, 2], linewidth=1.0, label=f"{run.name} (truth)")
        if tr.estimate is not None:
            ax.plot(tr.estimate[0], -tr.estimate[1][:, 2], ":", color=line.get_color(), linewidth=0.9,
                    label=f"{run.name} (estimate)")
        window = flight_cruise_window(tr, plan)
        if window:
            ax.axvspan(*window, color=line.get_color(), alpha=0.08, label=f"{run.name} cruise")
    ax.set_xlabel("sim time t (s)")
    ax.set_ylabel("height above home (m)")
    ax.set_title("Altitude (dashed: the legs' planned heights)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / "altitude.png")
    fig.savefig(paths[1], dpi=110)
    plt.close(fig)
    return paths


def figures(runs: list[RunData], out_dir: Path, fault_time_s: float | None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []

    def finish(fig, axes, name, legend=True):
        for ax in np.atleast_1d(axes):
            if fault_time_s is not None:
                ax.axvline(fault_time_s, color="k", linestyle="--", linewidth=0.8, label="fault")
            ax.grid(True, alpha=0.3)
            ax.ticklabel_format(axis="y", useOffset=False)
        np.atleast_1d(axes)[-1].set_xlabel("sim time t (s)")
        if legend:
            np.atleast_1d(axes)[0].legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for run in runs:
        for i, ax in enumerate(axes):
            ax.plot(run.t_s, run.eta_deg[:, i], label=run.name, linewidth=0.8)
            ax.set_ylabel(f"{AXES[i]} (deg)")
    axes[0].set_title(f"Attitude (cf. paper Figs 3 and 7), clipped to ±{DIVERGE_DEG:g}°")
    for ax in axes:
        lo, hi = ax.get_ylim()
        ax.set_ylim(max(lo, -DIVERGE_DEG), min(hi, DIVERGE_DEG))
    finish(fig, axes, "attitude")

    have = [r for r in runs if "forces_n" in r.series]  # one axis per controller: their scales differ by 10⁴
    if have:
        fig, axes = plt.subplots(len(have), 1, figsize=(8, 2.4 * len(have) + 0.6), sharex=True, squeeze=False)
        for ax, run in zip(axes[:, 0], have):
            t, v = run.series["forces_n"]
            for i in range(3):
                ax.plot(t, v[:, i], label=f"f{i + 1}", linewidth=0.8)
            ax.set_ylabel(f"{run.name}\nforce (N)")
            ax.legend(loc="upper right", fontsize=8, ncol=3)
        axes[0, 0].set_title("Rotor force commands, one axis per controller (cf. Figs 4 and 8)")
        finish(fig, axes[:, 0], "forces_n", legend=False)

    have = [r for r in runs if "pwm" in r.series]
    if have:
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for run in have:
            t, v = run.series["pwm"]
            for i, ax in enumerate(axes):
                ax.plot(t, v[:, i], label=run.name, linewidth=0.8)
                ax.set_ylabel(f"motor {i + 1} PWM (µs)")
        axes[0].set_title("Motor PWM (cf. Figs 6 and 9)")
        finish(fig, axes, "pwm")

    fig, ax = plt.subplots(1, 1, figsize=(8, 3.5))
    for run in runs:
        for key, style in (("tilt_cmd", "-"), ("sim_tilt", ":")):
            if key in run.series:
                t, v = run.series[key]
                ax.plot(t, v, style, label=f"{run.name} {'command' if key == 'tilt_cmd' else 'actual'}", linewidth=0.9)
    ax.set_ylabel("tilt α (deg)")
    ax.set_title("Rear servo tilt angle (cf. Figs 4 and 8)")
    finish(fig, ax, "tilt")

    have = [r for r in runs if "lambda1" in r.series and np.any(r.series["lambda1"][1] != 0)]
    if have:
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for run in have:
            for i, key in enumerate(("lambda1", "lambda2")):
                t, v = run.series[key]
                axes[i].plot(t, v, label=run.name, linewidth=0.9)
                axes[i].set_ylabel(f"λ̂{i + 1} (m)")
        axes[0].set_title("Adaptive estimates λ̂1 = l3 cosα, λ̂2 = k cosα − l3 sinα (cf. Fig 5)")
        finish(fig, axes, "lambda")
    return paths


def build_report(logs: dict[str, Path], out_dir: Path, name: str, fault_time_s: float | None = None,
                 sim_speed_x: float | None = None, description: str = "", reference: str | None = None,
                 pre_fault_from_s: float | None = None, plan: FlightPlan | None = None,
                 items_reached: dict[str, list] | None = None) -> dict:
    """`plan`: flight runs; `items_reached` per run the runner's sim-time stamps of MISSION_ITEM_REACHED."""
    runs = [load_run(path, controller, plan, (items_reached or {}).get(controller)) for controller, path in logs.items()]
    return report_runs(runs, out_dir, name, fault_time_s, sim_speed_x, description, reference, pre_fault_from_s,
                       plan)


def run_results(runs: list[RunData], fault_time_s: float | None = None, pre_fault_from_s: float | None = None,
                plan: FlightPlan | None = None, hold_tol_deg: float = HOLD_TOL_DEG) -> tuple[float | None, dict]:
    """The fault time (given, or the first one the runs detected) and every run's metrics, with the flight
    keys for runs that flew `plan`: what a report and a campaign's table are computed from."""
    if fault_time_s is None:
        detected = [r.fault_time_s for r in runs if r.fault_time_s is not None]
        fault_time_s = min(detected) if detected else None
    for r in runs:
        r.yaw_relaxed = r.name in YAW_RELAXING and fault_time_s is not None
    results = {r.name: metrics(r, fault_time_s, pre_fault_from_s, hold_tol_deg) for r in runs}
    if plan is not None:
        for r in runs:
            if r.flight is not None:
                results[r.name]["flight"] = flight_metrics(r.flight, plan, fault_time_s)
    return fault_time_s, results


def report_runs(runs: list[RunData], out_dir: Path, name: str, fault_time_s: float | None = None,
                sim_speed_x: float | None = None, description: str = "", reference: str | None = None,
                pre_fault_from_s: float | None = None, plan: FlightPlan | None = None) -> dict:
    """report.json, report.md and figures for runs from logs or from the in-process simulator.
    `reference = "paper_table1"` sets the paper's numbers beside ours (only the paper's own scenario);
    `plan` with runs that carry a FlightTrace adds the flight section."""
    fault_time_s, results = run_results(runs, fault_time_s, pre_fault_from_s, plan)
    flown = {r.name: r for r in runs if r.flight is not None} if plan is not None else {}
    report = {"scenario": name, "fault_time_s": fault_time_s, "sim_speed_x": sim_speed_x, "runs": results}
    if reference:
        report["reference"] = reference
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report.json").write_text(json.dumps(report, indent=2))
    text = markdown_table(name, results, fault_time_s, sim_speed_x, description, reference)
    if flown:
        text += "\n" + flight_markdown({n: results[n] for n in flown})
    (out_dir / "report.md").write_text(text)
    (out_dir / PHYSICS_NOTES).write_text(resources.files("tri_ftc_docs").joinpath(PHYSICS_NOTES).read_text())
    paths = figures(runs, out_dir, fault_time_s)
    if flown:
        paths += flight_figures(runs, plan, out_dir)
    report["figures"] = [str(p) for p in paths]
    return report
