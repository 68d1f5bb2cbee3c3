"""From MCAP logs to the paper's Table 1 (JSON + markdown) and figures like its Figs 3–9.

Attitude comes from the relayed sim truth (HIL_STATE_QUATERNION) when the log has it,
else from the autopilot's ATTITUDE; the report says which. Time is sim time.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.control.model import quat_to_euler

from .log import read_mcap

DIVERGE_DEG = 60.0
PRE_FAULT_FROM_S = 10.0
# Table 1 of Wang & Xian (2020), post-fault, degrees: max deviation, mean, RMS per axis.
PAPER_TABLE1 = {
    "ftc": {"max_deg": [-1.0050, 0.7318, -2.0019], "mean_deg": [-0.2738, 0.0342, -0.1781],
            "rms_deg": [0.4068, 0.2470, 0.9709]},
    "smc": {"max_deg": [0.4993, -1.6166, 4.3880], "mean_deg": [0.1003, -0.8676, 2.9427],
            "rms_deg": [0.1325, 0.9886, 3.1795]},
}
AXES = ("roll", "pitch", "yaw")
_FAULT_RE = re.compile(r"stuck at (-?[\d.]+) deg t=([\d.]+)s")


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

    def error_deg(self) -> np.ndarray:
        """η − η_d with every axis wrapped to ±180° (an Euler-state plant may tumble past it)."""
        return (self.eta_deg - self.eta_d_deg + 180.0) % 360.0 - 180.0


def _quat_to_euler_deg(quaternions) -> np.ndarray:
    return np.degrees(np.array([quat_to_euler(q) for q in quaternions]).reshape(-1, 3))


def _hold(t_query: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Zero-order hold of samples (t, v) at t_query (before the first sample: the first value)."""
    idx = np.clip(np.searchsorted(t, t_query, side="right") - 1, 0, len(t) - 1)
    return v[idx]


def load_run(path: str | Path, name: str | None = None) -> RunData:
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
    return RunData(name or Path(path).stem, t, eta, eta_d, source, series, fault_t, fault_angle)


def _stats(err: np.ndarray) -> dict:
    if len(err) == 0:
        return {"max_abs_deg": [None] * 3, "max_signed_deg": [None] * 3, "mean_deg": [None] * 3,
                "rms_deg": [None] * 3, "samples": 0}
    idx = np.abs(err).argmax(axis=0)
    return {"max_abs_deg": np.abs(err).max(axis=0).round(4).tolist(),
            "max_signed_deg": [round(float(err[idx[i], i]), 4) for i in range(3)],
            "mean_deg": err.mean(axis=0).round(4).tolist(),
            "rms_deg": np.sqrt((err ** 2).mean(axis=0)).round(4).tolist(), "samples": int(len(err))}


def metrics(run: RunData, fault_time_s: float | None) -> dict:
    """Table 1 metrics: pre-fault 10 s ≤ t < t_f, post-fault t ≥ t_f, cut at divergence (±60°)."""
    err = run.error_deg()
    out_of_bounds = np.where(np.abs(err).max(axis=1) > DIVERGE_DEG)[0]
    diverged_at = float(run.t_s[out_of_bounds[0]]) if len(out_of_bounds) else None
    valid = run.t_s < diverged_at if diverged_at is not None else np.ones(len(run.t_s), bool)
    t_f = fault_time_s if fault_time_s is not None else np.inf
    pre = valid & (run.t_s >= PRE_FAULT_FROM_S) & (run.t_s < t_f)
    post = valid & (run.t_s >= t_f)
    uncut = run.t_s >= t_f  # every post-fault sample: shows roll/pitch held while yaw spins away
    return {"diverged": diverged_at is not None, "diverged_at_s": diverged_at, "attitude_source": run.source,
            "pre_fault": _stats(err[pre]), "post_fault": _stats(err[post]), "post_fault_uncut": _stats(err[uncut]),
            "fault_detected_at_s": run.fault_time_s, "fault_angle_deg": run.fault_angle_deg}


def _fmt(x) -> str:
    return "—" if x is None else f"{x:.4f}°"


def markdown_table(name: str, results: dict, fault_time_s: float | None, sim_speed_x: float | None,
                   description: str = "") -> str:
    lines = [f"# {name}: Table 1 reproduced", ""]
    if description:
        lines += [description.strip(), ""]
    if fault_time_s is not None:
        lines.append(f"Fault at t_f = {fault_time_s:g} s. Post-fault metrics cover t ≥ t_f, pre-fault 10 s ≤ t < t_f.")
    if sim_speed_x:
        how = "In-process simulation" if all(r["attitude_source"].startswith("in-process") for r in results.values()) \
            else "Lockstep SITL (separate processes over UDP)"
        lines.append(f"{how} ran at {sim_speed_x:.1f}× real time.")
    lines.append("")
    controllers = list(results)
    head = "| post-fault | " + " | ".join(
        f"{c} (ours) | {c} (paper)" if c in PAPER_TABLE1 else f"{c} (ours)" for c in controllers) + " |"
    lines += [head, "|" + "---|" * (1 + sum(2 if c in PAPER_TABLE1 else 1 for c in controllers))]
    rows = [("max deviation", "max_signed_deg", "max_deg"), ("error mean", "mean_deg", "mean_deg"),
            ("error RMS", "rms_deg", "rms_deg")]
    for label, ours_key, paper_key in rows:
        for i, axis in enumerate(AXES):
            cells = []
            for c in controllers:
                cells.append(_fmt(results[c]["post_fault"][ours_key][i]))
                if c in PAPER_TABLE1:
                    cells.append(_fmt(PAPER_TABLE1[c][paper_key][i]))
            lines.append(f"| {axis} {label} | " + " | ".join(cells) + " |")
    lines.append("")
    for c in controllers:
        r = results[c]
        state = f"diverged at t = {r['diverged_at_s']:.2f} s" if r["diverged"] else "stayed within ±60°"
        pre = r["pre_fault"]["max_abs_deg"]
        lines.append(f"- **{c}**: {state}; pre-fault max |error| "
                     f"{', '.join(_fmt(v) for v in pre)} (roll, pitch, yaw); attitude from {r['attitude_source']}.")
        if r["diverged"]:
            full = r["post_fault_uncut"]["max_abs_deg"]
            lines.append(f"  Over the whole post-fault window (not cut at divergence) max |error| is "
                         f"{', '.join(_fmt(v) for v in full)} (roll, pitch, yaw; wrapped to ±180°).")
    lines.append("")
    return "\n".join(lines)


def figures(runs: list[RunData], out_dir: Path, fault_time_s: float | None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []

    def finish(fig, axes, name):
        for ax in np.atleast_1d(axes):
            if fault_time_s is not None:
                ax.axvline(fault_time_s, color="k", linestyle="--", linewidth=0.8)
            ax.grid(True, alpha=0.3)
        np.atleast_1d(axes)[-1].set_xlabel("t (s)")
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
    axes[0].set_title("Attitude (cf. paper Figs 3 and 7); dashed: fault")
    for ax in axes:
        lo, hi = ax.get_ylim()
        ax.set_ylim(max(lo, -DIVERGE_DEG), min(hi, DIVERGE_DEG))
    finish(fig, axes, "attitude")

    plots = [("forces_n", "rotor forces (N), cf. Figs 4 and 8", ("f1", "f2", "f3")),
             ("pwm", "motor PWM (µs), cf. Figs 6 and 9", ("motor 1", "motor 2", "motor 3"))]
    for key, title, labels in plots:
        have = [r for r in runs if key in r.series]
        if not have:
            continue
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for run in have:
            t, v = run.series[key]
            for i, ax in enumerate(axes):
                ax.plot(t, v[:, i], label=run.name, linewidth=0.8)
                ax.set_ylabel(labels[i])
        axes[0].set_title(title)
        finish(fig, axes, key)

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
                axes[i].set_ylabel(f"λ̂{i + 1}")
        axes[0].set_title("Adaptive estimates (cf. Fig 5)")
        finish(fig, axes, "lambda")
    return paths


def build_report(logs: dict[str, Path], out_dir: Path, name: str, fault_time_s: float | None = None,
                 sim_speed_x: float | None = None, description: str = "") -> dict:
    runs = [load_run(path, controller) for controller, path in logs.items()]
    return report_runs(runs, out_dir, name, fault_time_s, sim_speed_x, description)


def report_runs(runs: list[RunData], out_dir: Path, name: str, fault_time_s: float | None = None,
                sim_speed_x: float | None = None, description: str = "") -> dict:
    """report.json, report.md and figures for runs from logs or from the in-process simulator."""
    if fault_time_s is None:
        detected = [r.fault_time_s for r in runs if r.fault_time_s is not None]
        fault_time_s = min(detected) if detected else None
    results = {r.name: metrics(r, fault_time_s) for r in runs}
    report = {"scenario": name, "fault_time_s": fault_time_s, "sim_speed_x": sim_speed_x, "runs": results}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report.json").write_text(json.dumps(report, indent=2))
    (out_dir / "report.md").write_text(markdown_table(name, results, fault_time_s, sim_speed_x, description))
    report["figures"] = [str(p) for p in figures(runs, out_dir, fault_time_s)]
    return report

