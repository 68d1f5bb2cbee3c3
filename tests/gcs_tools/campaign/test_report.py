"""The campaign report: thresholds along an axis, per-controller counts, rebuilt from the table alone."""
import json
import subprocess
import sys

from gcs_tools.campaign.report import build_campaign_report, success_by_value, summarise, survived_interval
from gcs_tools.campaign.results import META, TABLE, write_table


def synthetic_rows():
    """ctrl A survives |angle| ≤ 10 at any wind, B only at wind 0 and angle 0; one of B's cases crashed."""
    rows, index = [], 0
    for controller in ("A", "B"):
        for angle in range(-30, 31, 5):
            for wind in (0.0, 4.0, 8.0):
                ok = abs(angle) <= 10 if controller == "A" else (angle == 0 and wind == 0.0)
                rows.append({"index": index, "controller": controller, "plant": "free", "stuck_angle_deg": float(angle),
                             "wind_m_s": wind, "status": "ok", "survived": ok, "diverged": not ok,
                             "post_max_roll_deg": 0.5 if ok else 40.0, "post_max_pitch_deg": 0.4 if ok else 30.0,
                             "spin_mean_rad_s": 20.0, "flight": True,
                             "horizontal_error_max_after_fault_m": 1.0 if ok else 9.0, "wall_time_s": 1.0,
                             "error": None})
                index += 1
    rows[-1].update(status="crashed", error="worker died", survived=False, post_max_roll_deg=None,
                    post_max_pitch_deg=None)
    return rows


def test_thresholds_along_an_axis():
    rows = [r for r in synthetic_rows() if r["controller"] == "A"]
    profile = success_by_value(rows, "stuck_angle_deg")
    assert profile[0] == (-30.0, 3, 0) and profile[6] == (0.0, 3, 3)
    assert survived_interval(profile) == {"from": -10.0, "to": 10.0, "fails_below": -15.0, "fails_above": 15.0}
    assert survived_interval([(0.0, 2, 0), (1.0, 2, 0)]) is None
    # a drawn axis is binned: 100 distinct values become at most 12 bins holding every case
    drawn = [{"x": i / 10, "survived": i < 50} for i in range(100)]
    bins = success_by_value(drawn, "x")
    assert len(bins) == 12 and sum(n for _, n, _ in bins) == 100


def test_summary_counts_per_controller():
    summary = summarise(synthetic_rows(), ["stuck_angle_deg", "wind_m_s"])
    a, b = summary["A (free)"], summary["B (free)"]
    assert (a["cases"], a["survived"], a["diverged"]) == (39, 15, 24)
    assert (b["cases"], b["survived"], b["not_flown"]["crashed"]) == (39, 1, 1)
    # A survives 5 of the 13 angles at every wind: no wind where half its cases survive
    assert a["axes"]["wind_m_s"]["by_value"] == [(0.0, 13, 5), (4.0, 13, 5), (8.0, 13, 5)]
    assert a["axes"]["wind_m_s"]["interval"] is None
    assert b["axes"]["stuck_angle_deg"]["interval"] is None  # never half of any angle's cases
    assert a["horizontal_error_max_after_fault_m"]["median"] == 9.0


def test_report_is_rebuilt_from_the_table(tmp_path):
    write_table(synthetic_rows(), tmp_path / TABLE)
    (tmp_path / META).write_text(json.dumps({"name": "synthetic", "cases": 80, "axes": ["stuck_angle_deg", "wind_m_s"],
                                             "heatmap": ["stuck_angle_deg", "wind_m_s"], "description": "made up"}))
    report = build_campaign_report(tmp_path)
    assert report["done"] == 78 and report["statuses"] == {"crashed": 1, "ok": 77}
    assert {"success_map.png", "cdf_attitude.png", "cdf_horizontal.png"} <= set(report["figures"])
    text = (tmp_path / "report.md").read_text()
    assert "78 of 80 cases flown" in text and "2 not yet" in text
    assert "| A (free) | stuck_angle_deg | -10 … 10 | ≤ -15 and ≥ 15 |" in text
    assert "| 77 | B (free) | crashed | worker died |" in text
    (tmp_path / "report.md").unlink()
    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "campaign", "report", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "| A (free) | stuck_angle_deg | -10 … 10 |" in done.stdout
    missing = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "campaign", "report", str(tmp_path / "none")],
                             capture_output=True, text=True, timeout=120)
    assert missing.returncode == 2 and "results.parquet not found" in missing.stderr


def test_a_run_that_goes_nan_is_lost_not_survived():
    import numpy as np

    from gcs_tools.campaign.plan import Success
    from gcs_tools.campaign.results import outcome_columns
    from gcs_tools.report import RunData, run_results

    t = np.arange(0.0, 20.0, 0.01)
    eta = np.zeros((len(t), 3))
    eta[t >= 12.0] = np.nan  # the plant's state went NaN after the fault
    run = RunData("ftc", t, eta, np.zeros_like(eta), "truth", {}, 10.0, -2.5)
    _, results = run_results([run], 10.0)
    row = outcome_columns(results["ftc"], Success())
    assert row["diverged"] and row["diverged_at_s"] == 12.0 and not row["survived"]


def test_failed_cases_are_not_counted_as_controller_failures():
    rows = [{"index": i, "controller": "A", "plant": "ideal", "stuck_angle_deg": float(i % 2), "survived": i % 2 == 0,
             "status": "ok" if i < 4 else "timeout"} for i in range(8)]
    assert success_by_value(rows, "stuck_angle_deg") == [(0.0, 2, 2), (1.0, 2, 0)]  # the time-outs left out
