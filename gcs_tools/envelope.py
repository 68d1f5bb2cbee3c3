"""`tri-gcs envelope`: the predicted relaxed-hover envelope of an airframe with its tail servo stuck.

For each stuck angle, `sim.relaxed_hover` says whether a level spinning hover with thrusts in [0, f_max]
exists, at what spin rate, and with which thrusts; this writes it as envelope.json, envelope.md (a
table and the flyable interval) and envelope.png (spin rate against stuck angle, the gyro range marked).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

from autopilot.control import load_profile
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


def write_envelope(airframe: str, out_dir: Path, angles: list[float], mass_scale: float = 1.0,
                   yaw_drag_scale: float = 1.0, wind_m_s: float = 0.0,
                   gyro_range_deg_s: float = GYRO_RANGE_DEG_S) -> dict:
    af = load_profile(airframe).airframe
    if not af.rotors:
        raise ValueError(f"airframe {af.name} has no [[rotors]] table: the envelope needs the free plant's geometry")
    rows = envelope(af, angles, mass_scale=mass_scale, yaw_drag_scale=yaw_drag_scale, wind_m_s=wind_m_s,
                    gyro_range_deg_s=gyro_range_deg_s)
    interval = flyable_interval(rows)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = {"airframe": af.name, "mass_scale": mass_scale, "yaw_drag_scale": yaw_drag_scale, "wind_m_s": wind_m_s,
              "gyro_range_deg_s": gyro_range_deg_s, "f_max_n": af.f_max_n, "flyable_deg": interval,
              "rows": [{k: json_safe(v) for k, v in (asdict(r) | {"flyable": r.flyable}).items()} for r in rows]}
    (out_dir / "envelope.json").write_text(json.dumps(result, indent=1))
    (out_dir / "envelope.md").write_text(_markdown(af.name, rows, interval, result))
    _figure(rows, gyro_range_deg_s, out_dir / "envelope.png", af.f_max_n)
    return result


def _markdown(name: str, rows: list[RelaxedHover], interval, cfg: dict) -> str:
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
    return "\n".join(lines) + "\n"


def _circle(radius_m: float) -> str:
    """Millimetres while the spin is fast; near zero spin the side force is not averaged out: the body leans."""
    return f"{radius_m * 1000:.1f} mm" if radius_m < 1.0 else "leans (slow spin)"


def _figure(rows: list[RelaxedHover], gyro_range_deg_s: float, path: Path, f_max_n: float) -> None:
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
