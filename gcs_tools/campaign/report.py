"""`tri-gcs campaign report DIR`: report.md and figures from a campaign's table (results.parquet).

Per controller and plant: how many cases survived, error distributions (CDFs), the success map over
two axes, and along each numeric axis the interval of values it survives (its failure thresholds);
with an equivalence sample, how far the SITL over UDP differs from the in-process run, case by case.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .plan import AXES, Success
from .results import (EQUIVALENCE_JOURNAL, EQUIVALENCE_TABLE, JOURNAL, META, TABLE, Journal, read_table,
                      write_table)

EQUIVALENCE_METRICS = ("post_max_roll_deg", "post_max_pitch_deg", "post_max_yaw_deg", "post_rms_roll_deg",
                       "post_rms_pitch_deg", "spin_mean_rad_s", "horizontal_error_max_after_fault_m",
                       "landing_error_m", "touchdown_speed_m_s")
MAX_BINS = 12  # a drawn (continuous) axis is binned into at most this many intervals


def _who(row: dict) -> str:
    """A controller within its group (a group is one base scenario family: the ideal model, the stand, a
    hover, a mission), which is what a threshold or a distribution is comparable across."""
    return f"{row['controller']} ({row.get('group') or row['plant']})"


def _numeric_axes(rows: list[dict], axes: list[str]) -> list[str]:
    """Varied axes with numbers and at least two distinct values: where a threshold can lie."""
    out = []
    for a in axes:
        values = {r.get(a) for r in rows if isinstance(r.get(a), (int, float)) and not isinstance(r.get(a), bool)}
        if len(values) >= 2 and a != "seed":
            out.append(a)
    return out


def _bins(values: np.ndarray, drawn: bool | None = None) -> np.ndarray:
    """Bin centres for an axis: a grid's values as they are; a drawn axis's (`drawn`, or when unknown one
    where the values rarely repeat) in MAX_BINS equal intervals once there are more distinct values."""
    distinct = np.unique(values)
    if drawn is None:
        drawn = len(distinct) > 0.5 * len(values)
    if not drawn or len(distinct) <= MAX_BINS:
        return distinct
    edges = np.linspace(distinct[0], distinct[-1], MAX_BINS + 1)
    return 0.5 * (edges[:-1] + edges[1:])


def _bin_of(values: np.ndarray, centres: np.ndarray) -> np.ndarray:
    return np.abs(values[:, None] - centres[None, :]).argmin(axis=1)


def flown(rows: list[dict]) -> list[dict]:
    """The rows that say something about the controller: cases that ran to their end (not an error, a
    time-out or a crashed worker, which the report lists apart)."""
    return [r for r in rows if r.get("status", "ok") == "ok"]


def roll_pitch_max(row: dict) -> float | None:
    """The larger of a case's post-fault max |roll| and |pitch| error (None when it has neither)."""
    values = [v for v in (row.get("post_max_roll_deg"), row.get("post_max_pitch_deg")) if v is not None]
    return max(values) if values else None


def success_by_value(rows: list[dict], axis: str, drawn: bool | None = None) -> list[tuple[float, int, int]]:
    """(value or bin centre, cases, survived) along one axis, over every other axis, of the flown cases."""
    rows = [r for r in flown(rows) if r.get(axis) is not None]
    if not rows:
        return []
    values = np.array([float(r[axis]) for r in rows])
    centres = _bins(values, drawn)
    which = _bin_of(values, centres)
    ok = np.array([bool(r["survived"]) for r in rows])
    return [(round(float(c), 6), int((which == i).sum()), int(ok[which == i].sum()))
            for i, c in enumerate(centres) if (which == i).any()]


def survived_interval(profile: list[tuple[float, int, int]], at_least: float = 0.5):
    """The contiguous values around the best one where at least `at_least` of the cases survived, and the
    first value beyond each end (the failure thresholds; None where the axis ends first)."""
    if not profile:
        return None
    rates = [s / n for _, n, s in profile]
    best = int(np.argmax(rates))
    if rates[best] < at_least:
        return None
    lo = hi = best
    while lo > 0 and rates[lo - 1] >= at_least:
        lo -= 1
    while hi < len(profile) - 1 and rates[hi + 1] >= at_least:
        hi += 1
    return {"from": profile[lo][0], "to": profile[hi][0],
            "fails_below": profile[lo - 1][0] if lo > 0 else None,
            "fails_above": profile[hi + 1][0] if hi < len(profile) - 1 else None}


def _quantile(values: list, q: float):
    values = [v for v in values if v is not None]
    return round(float(np.quantile(values, q)), 3) if values else None


def summarise(rows: list[dict], axes: list[str], drawn_axes: list[str] | None = None) -> dict:
    """Per controller/plant: counts, survival, error quantiles, and the interval survived on each axis."""
    out = {}
    for who in sorted({_who(r) for r in rows}):
        mine = [r for r in rows if _who(r) == who]
        ok = flown(mine)
        tilt = [roll_pitch_max(r) for r in ok]
        entry = {"cases": len(mine), "survived": sum(bool(r["survived"]) for r in mine),
                 "diverged": sum(bool(r.get("diverged")) for r in ok),
                 "not_flown": {s: sum(r["status"] == s for r in mine) for s in ("error", "timeout", "crashed")},
                 "post_max_roll_pitch_deg": {"median": _quantile(tilt, 0.5), "p95": _quantile(tilt, 0.95)},
                 "spin_mean_rad_s": {"median": _quantile([r.get("spin_mean_rad_s") for r in ok], 0.5)},
                 "axes": {}}
        flights = [r for r in ok if r.get("flight")]
        if flights:
            horizontal = [r.get("horizontal_error_max_after_fault_m") for r in flights]
            entry["horizontal_error_max_after_fault_m"] = {"median": _quantile(horizontal, 0.5),
                                                           "p95": _quantile(horizontal, 0.95)}
        for axis in _numeric_axes(mine, axes):
            profile = success_by_value(mine, axis, None if drawn_axes is None else axis in drawn_axes)
            entry["axes"][axis] = {"interval": survived_interval(profile), "by_value": profile}
        out[who] = entry
    return out


def equivalence_rows(rows: list[dict], udp_rows: list[dict]) -> list[dict]:
    """Each re-flown case: the in-process and the UDP value of every compared metric, and the verdicts."""
    by_index = {r["index"]: r for r in rows}
    out = []
    for u in udp_rows:
        r = by_index.get(u["index"])
        if r is None:
            continue
        diff = {}
        for m in EQUIVALENCE_METRICS:
            a, b = r.get(m), u.get(m)
            diff[m] = None if a is None or b is None else round(abs(a - b), 4)
        out.append({"index": u["index"], "who": _who(r), "controller": r["controller"], "plant": r["plant"],
                    "status": u["status"], "status_inprocess": r["status"], "survived_inprocess": bool(r["survived"]),
                    "survived_udp": bool(u.get("survived")), "diff": diff,
                    "inprocess": {m: r.get(m) for m in EQUIVALENCE_METRICS},
                    "udp": {m: u.get(m) for m in EQUIVALENCE_METRICS}, "error": u.get("error")})
    return out


def build_campaign_report(out_dir: str | Path) -> dict:
    """report.md, report.json and the PNGs from DIR's table (and its equivalence table, if any), with the
    campaign's axes, success criteria and description from DIR/campaign.json: no campaign file needed."""
    out_dir = Path(out_dir)
    for journal, table in ((JOURNAL, TABLE), (EQUIVALENCE_JOURNAL, EQUIVALENCE_TABLE)):  # a killed run's last rows
        rows = Journal(out_dir / journal, repair=False).sorted_rows() if (out_dir / journal).is_file() else []
        if rows and (not (out_dir / table).is_file() or len(read_table(out_dir / table)) < len(rows)):
            write_table(rows, out_dir / table)
    if not (out_dir / TABLE).is_file():
        raise FileNotFoundError(f"{out_dir / TABLE} not found: run `tri-gcs campaign run FILE --out {out_dir}` first")
    rows = read_table(out_dir / TABLE)
    meta = json.loads((out_dir / META).read_text()) if (out_dir / META).is_file() else {}
    axes = [a for a in meta.get("axes", AXES) if rows and a in rows[0]]
    heatmap = tuple(meta.get("heatmap") or _numeric_axes(rows, axes)[:2]) or None
    drawn = meta.get("drawn_axes")
    summary = summarise(rows, axes, drawn)
    udp = read_table(out_dir / EQUIVALENCE_TABLE) if (out_dir / EQUIVALENCE_TABLE).is_file() else []
    equivalence = equivalence_rows(rows, udp)
    figures = []
    if heatmap and len(heatmap) == 2:
        figures.append(_heatmaps(flown(rows), heatmap, out_dir / "success_map.png", drawn))
    for axis in _numeric_axes(rows, axes):
        figures.append(_success_curve(rows, axis, out_dir / f"success_{axis.replace('.', '_')}.png",
                                      None if drawn is None else axis in drawn))
    figures += _cdfs(rows, out_dir)
    report = {"campaign": meta.get("name", out_dir.name), "cases": meta.get("cases", len(rows)), "done": len(rows),
              "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})},
              "wall_time_s_sum": round(sum(r.get("wall_time_s") or 0.0 for r in rows), 1),
              "controllers": summary, "equivalence": equivalence, "heatmap": list(heatmap) if heatmap else None,
              "figures": [p.name for p in figures if p]}
    (out_dir / "report.json").write_text(json.dumps(report, indent=1))
    (out_dir / "report.md").write_text(_markdown(report, rows, meta))
    return report


def _fmt(x, unit: str = "", digits: int = 2) -> str:
    return "—" if x is None else f"{x:.{digits}f}{unit}"


def _markdown(report: dict, rows: list[dict], meta: dict) -> str:
    lines = [f"# Campaign {report['campaign']}", ""]
    if meta.get("description", "").strip():
        lines += [meta["description"].strip(), ""]
    missing = report["cases"] - report["done"]
    lines += [f"{report['done']} of {report['cases']} cases flown in-process"
              + (f" (**{missing} not yet: run the campaign again to finish it**)" if missing > 0 else "")
              + f"; {sum(r['wall_time_s'] or 0 for r in rows) / 60:.1f} CPU-minutes in the cases. Statuses: "
              + ", ".join(f"{k} {v}" for k, v in report["statuses"].items()) + ".", ""]
    s = Success(**meta.get("success", {}))
    lines += [f"Survived means: an attitude run never left ±{s.attitude_deg:g}° on a judged axis after settling "
              f"(yaw is not judged after the fault for a yaw-relaxing law) and never diverged; a flight landed "
              f"and disarmed after its last item, touched down at ≤ {s.touchdown_m_s:g} m/s within "
              f"{s.landing_m:g} m of its landing point, with the after-fault horizontal error ≤ "
              f"{s.horizontal_m:g} m.", ""]
    lines += ["## Per controller", "",
              "| controller (group) | cases | survived | diverged | error / timeout / crashed | post-fault max "
              "roll/pitch error, median (p95) | spin, median | flights: after-fault horizontal error, median (p95) |",
              "|---|---|---|---|---|---|---|---|"]
    for who, e in report["controllers"].items():
        nf = e["not_flown"]
        tilt = e["post_max_roll_pitch_deg"]
        hor = e.get("horizontal_error_max_after_fault_m")
        lines.append(f"| {who} | {e['cases']} | {e['survived']} ({100 * e['survived'] / e['cases']:.0f} %) | "
                     f"{e['diverged']} | {nf['error']} / {nf['timeout']} / {nf['crashed']} | "
                     f"{_fmt(tilt['median'], '°')} ({_fmt(tilt['p95'], '°')}) | "
                     f"{_fmt(e['spin_mean_rad_s']['median'], ' rad/s', 1)} | "
                     + (f"{_fmt(hor['median'], ' m')} ({_fmt(hor['p95'], ' m')})" if hor else "—") + " |")
    lines += ["", "## Failure thresholds", "",
              "Along each axis, over every other one: the interval of values around the best one where at least "
              "half of the cases survived, and the first value beyond each end where fewer did (— where the "
              "axis ends first). Values of drawn axes are bin centres. Only cases flown to their end count here "
              "and in the figures (errors, time-outs and crashes are listed at the end).", "",
              "| controller (group) | axis | survives | fails at | survived / cases by value |", "|---|---|---|---|---|"]
    for who, e in report["controllers"].items():
        for axis, a in e["axes"].items():
            iv = a["interval"]
            span = "nowhere" if iv is None else f"{iv['from']:g} … {iv['to']:g}"
            fails = "—" if iv is None else " and ".join(
                x for x in (f"≤ {iv['fails_below']:g}" if iv["fails_below"] is not None else "",
                            f"≥ {iv['fails_above']:g}" if iv["fails_above"] is not None else "") if x) or "—"
            by = ", ".join(f"{v:g}: {s}/{n}" for v, n, s in a["by_value"])
            lines.append(f"| {who} | {axis} | {span} | {fails} | {by} |")
    if report["figures"]:
        lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in report["figures"]]
    eq = report["equivalence"]
    lines += ["", "## Equivalence: in-process against SITL over UDP", ""]
    if not eq:
        lines.append("No case of this campaign was re-flown over UDP (equivalence = 0).")
    else:
        both = [e for e in eq if e["status"] == "ok" and e["status_inprocess"] == "ok"]
        agree = sum(e["survived_inprocess"] == e["survived_udp"] for e in both)
        lines += [f"{len(eq)} cases re-flown by tri-sim and tri-autopilot in lockstep over UDP (MAVLink 2, the "
                  f"metrics from the MCAP log). The survival verdict agreed in **{agree} of {len(both)}** flown "
                  f"to their end both ways" + (f" ({len(eq) - len(both)} did not: listed below)"
                                                if len(both) < len(eq) else "") + ".", "",
                  "| metric | max \\|UDP − in-process\\| | median |", "|---|---|---|"]
        for m in EQUIVALENCE_METRICS:
            d = [e["diff"][m] for e in eq if e["diff"][m] is not None]
            if d:
                lines.append(f"| {m} | {max(d):.3f} | {float(np.median(d)):.3f} |")
        lines += ["", "| case | controller (group) | survived in-process / UDP | post-fault max roll, pitch "
                  "(in-process → UDP) | spin (in-process → UDP) |", "|---|---|---|---|---|"]
        for e in eq:
            a, b = e["inprocess"], e["udp"]
            lines.append(f"| {e['index']} | {e['who']} | {'yes' if e['survived_inprocess'] else 'no'}"
                         f" / {'yes' if e['survived_udp'] else 'no'}"
                         + (f" ({e['status']}: {e['error']})" if e["status"] != "ok" else "") + " | "
                         f"{_fmt(a['post_max_roll_deg'], '°')}, {_fmt(a['post_max_pitch_deg'], '°')} → "
                         f"{_fmt(b['post_max_roll_deg'], '°')}, {_fmt(b['post_max_pitch_deg'], '°')} | "
                         f"{_fmt(a['spin_mean_rad_s'], '', 1)} → {_fmt(b['spin_mean_rad_s'], '', 1)} |")
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        lines += ["", "## Cases not flown to the end", "", "| case | controller (group) | status | error |",
                  "|---|---|---|---|"]
        for r in bad[:50]:
            lines.append(f"| {r['index']} | {_who(r)} | {r['status']} | {r['error']} |")
        if len(bad) > 50:
            lines.append(f"| … | | | {len(bad) - 50} more in {TABLE} |")
    return "\n".join(lines) + "\n"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _heatmaps(rows: list[dict], heatmap: tuple[str, str], path: Path, drawn: list[str] | None) -> Path | None:
    """Survived fraction over the two axes, one panel per controller/plant that varies both."""
    x_axis, y_axis = heatmap
    panels = [w for w in sorted({_who(r) for r in rows})
              if len(_numeric_axes([r for r in rows if _who(r) == w], [x_axis, y_axis])) == 2]
    if not panels:
        return None
    plt = _plt()
    cols = min(3, len(panels))
    nrows = math.ceil(len(panels) / cols)
    fig, axs = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.6 * nrows), squeeze=False, layout="constrained")
    for ax in axs.flat[len(panels):]:
        ax.set_visible(False)
    for ax, who in zip(axs.flat, panels):
        mine = [r for r in rows if _who(r) == who and r.get(x_axis) is not None and r.get(y_axis) is not None]
        xs, ys = np.array([float(r[x_axis]) for r in mine]), np.array([float(r[y_axis]) for r in mine])
        cx, cy = (_bins(v, None if drawn is None else a in drawn) for v, a in ((xs, x_axis), (ys, y_axis)))
        ix, iy = _bin_of(xs, cx), _bin_of(ys, cy)
        total, ok = np.zeros((len(cy), len(cx))), np.zeros((len(cy), len(cx)))
        for i, j, r in zip(iy, ix, mine):
            total[i, j] += 1
            ok[i, j] += bool(r["survived"])
        with np.errstate(invalid="ignore"):
            frac = np.where(total > 0, ok / np.maximum(total, 1), np.nan)
        image = ax.pcolormesh(_edges(cx), _edges(cy), frac, cmap="RdYlGn", vmin=0, vmax=1)
        ax.set_title(who, fontsize=9)
        ax.set_xlabel(x_axis)
        ax.set_ylabel(y_axis)
    fig.colorbar(image, ax=axs, shrink=0.8, label="survived fraction")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges half-way between neighbouring centres (grids need not be evenly spaced)."""
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    mid = 0.5 * (centres[1:] + centres[:-1])
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def _success_curve(rows: list[dict], axis: str, path: Path, drawn: bool | None) -> Path | None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    drawn = False
    for who in sorted({_who(r) for r in rows}):
        profile = success_by_value([r for r in rows if _who(r) == who], axis, drawn)
        if len(profile) >= 2:
            ax.plot([p[0] for p in profile], [p[2] / p[1] for p in profile], "o-", markersize=3, label=who)
            drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel(axis)
    ax.set_ylabel("survived fraction")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _cdfs(rows: list[dict], out_dir: Path) -> list[Path]:
    """Empirical CDFs per controller/plant: post-fault max roll/pitch error; for flights, horizontal error."""
    out = []
    for name, key, label, flights in (
            ("cdf_attitude.png", roll_pitch_max, "post-fault max |roll|, |pitch| error (deg, until divergence)",
             False),
            ("cdf_horizontal.png", lambda r: r.get("horizontal_error_max_after_fault_m"),
             "after-fault max horizontal error (m)", True)):
        plt = _plt()
        fig, ax = plt.subplots(figsize=(7, 3.6))
        drawn = False
        for who in sorted({_who(r) for r in rows}):
            mine = [r for r in flown(rows) if _who(r) == who and (not flights or r.get("flight"))]
            values = [v for v in map(key, mine) if v is not None]
            if values:
                v = np.sort(values)
                ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=f"{who}, {len(v)} cases")
                drawn = True
        if not drawn:
            plt.close(fig)
            continue
        ax.set_xscale("symlog", linthresh=0.1)
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of cases ≤")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=100)
        plt.close(fig)
        out.append(out_dir / name)
    return out
