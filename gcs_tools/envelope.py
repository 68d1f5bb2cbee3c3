"""`tri-gcs envelope`: the predicted relaxed-hover envelope of an airframe with its tail servo stuck.

For each stuck angle, `sim.relaxed_hover` says whether a level spinning hover with thrusts in [0, f_max]
exists, at what spin rate, and with which thrusts; this writes it as envelope.json, envelope.md (a
table and the flyable interval) and envelope.png (spin rate against stuck angle, the gyro range marked).
With `--fly` every angle is also flown (in-process, `scenarios/hover_stuck.toml`: the servo sticks in a
10 m position hold, 30 s of hold are judged, then it lands) and the table and figure set what was
predicted beside what happened.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

from autopilot.control import load_profile
from sim.scenario import load_scenario
from sim.relaxed_hover import GYRO_RANGE_DEG_S, RelaxedHover, envelope

from .log import json_safe  # JSON has no infinity: the circle at zero spin is written as null


def stuck_angles(first_deg: float, last_deg: float, step_deg: float) -> list[float]:
    if not (math.isfinite(first_deg) and math.isfinite(last_deg) and step_deg > 0 and last_deg >= first_deg):
        raise ValueError(f"stuck angles: need FROM ≤ TO and STEP > 0, got {first_deg:g}, {last_deg:g}, {step_deg:g}")
    count = int(math.floor((last_deg - first_deg) / step_deg + 1e-9)) + 1
    return [round(first_deg + i * step_deg, 9) for i in range(count)]


def flyable_interval(rows: list[RelaxedHover]) -> tuple[float, float] | None:
    """The contiguous run of flyable stuck angles around the one with the slowest spin."""
    flyable = [r for r in rows if r.flyable]
    if not flyable:
        return None
    best = rows.index(min(flyable, key=lambda r: abs(r.spin_rad_s)))
    lo = hi = best
    while lo > 0 and rows[lo - 1].flyable:
        lo -= 1
    while hi < len(rows) - 1 and rows[hi + 1].flyable:
        hi += 1
    return rows[lo].stuck_deg, rows[hi].stuck_deg


HOLD_JUDGED_S = 30.0  # the flown hold is judged over this long, from FAULT_TRANSIENT_S after the fault …
HOLD_GOAL_M = 2.0  # … against this horizontal distance from the hold point (issue 11, item 3)
HOVER_SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "hover_stuck.toml"


@dataclass
class Flown:
    """What the vehicle did with the servo stuck at one angle (`fly_angle`)."""

    stuck_deg: float
    held: bool  # within HOLD_GOAL_M for HOLD_JUDGED_S, then landed and disarmed
    hold_error_max_m: float | None  # true horizontal distance from the hold point over the judged window
    spin_rad_s: float | None  # mean measured yaw rate over that window (signed)
    landed: bool
    touchdown_m_s: float | None
    max_tilt_deg: float | None
    what_happened: str


def fly_angle(stuck_deg: float, scenario: Path = HOVER_SCENARIO, controller: str = "ftc_relaxed",
              mass_scale: float = 1.0, wind_m_s: float = 0.0) -> Flown:
    """The hover scenario flown in-process with the servo stuck at `stuck_deg` (the law is not told)."""
    import numpy as np

    from .report import FAULT_TRANSIENT_S, plan_from_items
    from .scenario import fly_inprocess

    sc = load_scenario(scenario)
    stuck = [f for f in sc.faults if f.kind == "servo_stuck"]
    if not stuck:
        raise ValueError(f"{scenario}: needs a servo_stuck fault to fly the envelope")
    stuck[0].angle_deg = stuck_deg
    sc.world = {**sc.world, "mass_scale": mass_scale}
    if wind_m_s:
        sc.wind = {**sc.wind, "mean_ned_m_s": [0.0, wind_m_s, 0.0]}
    run, _ = fly_inprocess(sc, controller)
    trace, t_f = run.flight, stuck[0].t_s
    holds = plan_from_items(sc.mission_items(), sc.world_config().home).holds
    if not holds:
        raise ValueError(f"{scenario}: needs a waypoint with hold_s to judge the hold")
    point = holds[0][1]
    window = (trace.t_s >= t_f + FAULT_TRANSIENT_S) & (trace.t_s <= t_f + FAULT_TRANSIENT_S + HOLD_JUDGED_S)
    pos = trace.position_ned_m
    error = np.hypot(pos[window, 0] - point[0], pos[window, 1] - point[1])
    covered = window.any() and trace.t_s[-1] >= t_f + FAULT_TRANSIENT_S + HOLD_JUDGED_S
    spin = float(run.yaw_rate_rad_s()[window].mean()) if window.any() else None  # run and trace share t
    hold_max = float(error.max()) if len(error) else None
    touchdown = max(trace.touchdown_speeds_m_s) if trace.touchdown_speeds_m_s else None
    max_tilt = float(trace.tilt_deg[trace.t_s >= t_f].max()) if (trace.t_s >= t_f).any() else None
    terminated = next((t for t, text in trace.texts if "flight terminated" in text), None)
    held = bool(trace.completed and covered and hold_max is not None and hold_max <= HOLD_GOAL_M)
    if held:
        what = f"held within {hold_max:.2f} m, spinning at {abs(spin):.1f} rad/s; landed at {touchdown:.2f} m/s"
    elif terminated is not None:
        what = (f"lost {terminated - t_f:.1f} s after the fault: the failure detector cut the motors (tilt beyond "
                f"FD_FAIL_TILT); fell" + (f", touchdown {touchdown:.1f} m/s" if touchdown else ""))
    elif trace.completed:
        what = f"landed, but the hold left {HOLD_GOAL_M:g} m (max {hold_max:.2f} m)"
    else:
        what = "did not land and disarm before the scenario's time-out" + (
            f" (max tilt {max_tilt:.0f}°)" if max_tilt is not None else "")
    return Flown(stuck_deg, held, hold_max, spin, bool(trace.completed), touchdown, max_tilt, what)


def fly_envelope(angles: list[float], workers: int | None = None, **kwargs) -> list[Flown]:
    """`fly_angle` for every angle, one process per core (each case is independent and deterministic)."""
    import os
    from concurrent.futures import ProcessPoolExecutor
    from functools import partial

    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        return list(pool.map(partial(fly_angle, **kwargs), angles))


def write_envelope(airframe: str, out_dir: Path, angles: list[float], mass_scale: float = 1.0,
                   yaw_drag_scale: float = 1.0, wind_m_s: float = 0.0,
                   gyro_range_deg_s: float = GYRO_RANGE_DEG_S, fly: bool = False, workers: int | None = None) -> dict:
    """The predicted envelope; with `fly`, each angle flown too (`fly_envelope`)."""
    if fly and (airframe != "tri1" or yaw_drag_scale != 1.0 or gyro_range_deg_s != GYRO_RANGE_DEG_S):
        raise ValueError("--fly flies scenarios/hover_stuck.toml (tri1, its yaw drag and gyro range): "
                         "only --mass-scale and --wind can change with it")
    af = load_profile(airframe).airframe
    if not af.rotors:
        raise ValueError(f"airframe {af.name} has no [[rotors]] table: the envelope needs the free plant's geometry")
    rows = envelope(af, angles, mass_scale=mass_scale, yaw_drag_scale=yaw_drag_scale, wind_m_s=wind_m_s,
                    gyro_range_deg_s=gyro_range_deg_s)
    interval = flyable_interval(rows)
    flown = fly_envelope(angles, workers, mass_scale=mass_scale, wind_m_s=wind_m_s) if fly else None
    out_dir.mkdir(parents=True, exist_ok=True)
    result = {"airframe": af.name, "mass_scale": mass_scale, "yaw_drag_scale": yaw_drag_scale, "wind_m_s": wind_m_s,
              "gyro_range_deg_s": gyro_range_deg_s, "f_max_n": af.f_max_n, "flyable_deg": interval,
              "rows": [{k: json_safe(v) for k, v in (asdict(r) | {"flyable": r.flyable}).items()} for r in rows]}
    if flown is not None:
        for row, f in zip(result["rows"], flown):
            row["flown"] = {k: json_safe(v) for k, v in asdict(f).items() if k != "stuck_deg"}
        result["prediction_held"] = all(f.held == r.flyable for r, f in zip(rows, flown))
    (out_dir / "envelope.json").write_text(json.dumps(result, indent=1))
    (out_dir / "envelope.md").write_text(_markdown(af.name, rows, interval, result, flown))
    _figure(rows, gyro_range_deg_s, out_dir / "envelope.png", af.f_max_n, flown)
    return result


def _markdown(name: str, rows: list[RelaxedHover], interval, cfg: dict, flown: list[Flown] | None = None) -> str:
    where = (f"flyable from {interval[0]:g}° to {interval[1]:g}°" if interval else "no flyable stuck angle")
    lines = [f"# {name}: relaxed hover with the tail servo stuck", "",
             f"Level hover spinning about body z (sim/relaxed_hover.py); mass × {cfg['mass_scale']:g}, yaw drag × "
             f"{cfg['yaw_drag_scale']:g}, wind {cfg['wind_m_s']:g} m/s, gyro range ±{cfg['gyro_range_deg_s']:g} °/s. "
             f"A hover exists where every thrust is in [0, {cfg['f_max_n']:g}] N; it is flyable where the spin is "
             f"inside the gyro range too: **{where}**.", "",
             "| stuck angle | hover | spin rate | f1, f2, f3 | yaw torque | side force | circle | flyable |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.stuck_deg:g}° | {'yes' if r.exists else 'no'} | {r.spin_rad_s:.1f} rad/s "
                     f"({math.degrees(r.spin_rad_s):.0f} °/s) | {', '.join(f'{f:.2f}' for f in r.forces_n)} N | "
                     f"{r.yaw_torque_n_m * 1000:.1f} mN·m | {r.side_force_n:.2f} N | {_circle(r.circle_radius_m)} | "
                     f"{'yes' if r.flyable else 'no'} |")
    if flown:
        agree = sum(f.held == r.flyable for r, f in zip(rows, flown))
        lines += ["", "## Predicted against flown", "",
                  f"Each angle flown in-process ({HOVER_SCENARIO.name}: ftc_relaxed, Mahony + GPS/baro estimator, "
                  f"the servo sticks in a 10 m hold, {HOLD_JUDGED_S:g} s judged from 3 s after the fault, then it "
                  f"lands; held = within {HOLD_GOAL_M:g} m and landed). The prediction held at **{agree} of "
                  f"{len(rows)}** angles.", "",
                  "| stuck angle | predicted | flown spin | hold error max | what happened |", "|---|---|---|---|---|"]
        for r, f in zip(rows, flown):
            predicted = f"flyable, {r.spin_rad_s:.1f} rad/s" if r.flyable else (
                "no hover" if not r.exists else f"spin {r.spin_rad_s:.1f} rad/s beyond the gyro range")
            spin = "—" if f.spin_rad_s is None else f"{f.spin_rad_s:.1f} rad/s"
            hold = "—" if f.hold_error_max_m is None else f"{f.hold_error_max_m:.2f} m"
            lines.append(f"| {r.stuck_deg:g}° | {predicted} | {spin} | {hold} | {f.what_happened} |")
    return "\n".join(lines) + "\n"


def _circle(radius_m: float) -> str:
    """Millimetres while the spin is fast; near zero spin the side force is not averaged out: the body leans."""
    return f"{radius_m * 1000:.1f} mm" if radius_m < 1.0 else "leans (slow spin)"


def _figure(rows: list[RelaxedHover], gyro_range_deg_s: float, path: Path, f_max_n: float,
            flown: list[Flown] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    angles = [r.stuck_deg for r in rows]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    top.plot(angles, [r.spin_rad_s for r in rows], "o-", markersize=3, label="spin rate of the relaxed hover")
    limit = math.radians(gyro_range_deg_s)
    top.axhspan(-limit, limit, color="tab:green", alpha=0.12, label=f"gyro range ±{gyro_range_deg_s:g} °/s")
    for r in rows:
        if not r.exists:
            top.axvline(r.stuck_deg, color="tab:red", alpha=0.3)
    if flown:
        for held, marker, label in ((True, "o", "flown: held and landed"), (False, "x", "flown: lost")):
            pts = [(r.stuck_deg, f.spin_rad_s if f.spin_rad_s is not None else 0.0) for r, f in zip(rows, flown)
                   if f.held == held]
            if pts:
                top.plot(*zip(*pts), marker, color="tab:green" if held else "tab:red", fillstyle="none",
                         markersize=8, linestyle="none", label=label)
    top.set_ylabel("spin rate (rad/s)")
    top.set_title("Relaxed hover with the tail servo stuck")
    top.grid(True, alpha=0.3)
    top.legend(loc="best", fontsize=8)
    for i, label in enumerate(("f1", "f2", "f3")):
        bottom.plot(angles, [r.forces_n[i] for r in rows], label=label)
    bottom.axhline(f_max_n, color="k", linestyle="--", linewidth=0.8, label="f_max")
    bottom.set_xlabel("stuck tilt angle (deg)")
    bottom.set_ylabel("thrust (N)")
    bottom.grid(True, alpha=0.3)
    bottom.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
