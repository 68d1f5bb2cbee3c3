"""Issue 11 item 2: mission_square with the servo stuck at −2.5° on the second leg. ftc_relaxed gives up yaw,
spins, and flies the mission to its landing — over UDP between processes, in wind, and with the truth
estimator to the prototype's precision; the baselines fail on the same run."""
from pathlib import Path

import pytest

from gcs_tools.scenario import run_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def _quiet(*_):
    pass


def _assert_flew_on(run: dict, horizontal_m: float, altitude_m: float):
    """The issue's bounds: after a 3 s transient, landing within 2 m at ≤ 1 m/s, |tilt| ≤ 30° throughout."""
    f = run["flight"]
    assert f["completed"], run["outcome"]
    assert f["horizontal_error_max_after_fault_m"] <= horizontal_m, f
    assert f["altitude_error_max_after_fault_m"] <= altitude_m, f
    assert f["landing_error_m"] <= 2.0 and f["touchdown_speed_m_s"] <= 1.0, f
    assert f["max_tilt_deg"] <= 30.0, f
    assert run["yaw_relaxed"] and not run["diverged"]
    assert run["spin_rate_rad_s"]["mean"] > 2.0  # it did spin: yaw was given up, not held (slowly near −6.8°)


@pytest.fixture(scope="module")
def sitl_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("mission_square_stuck")
    return run_scenario(SCENARIOS / "mission_square_stuck.toml", out, ["ftc_relaxed"], log=_quiet), out


def test_over_udp_it_completes_the_mission_after_the_servo_sticks(sitl_report, tmp_path):
    report, out = sitl_report
    run = report["runs"]["ftc_relaxed"]
    _assert_flew_on(run, 2.0, 1.0)
    # armed on the in-process run's sim-time grid, not at a wall-clock SYS_STATUS: the fault meets the mission where
    # it does in-process (armed up to 17 s of sim time later, the fault hit the take-off and the altitude failed)
    alone = run_scenario(SCENARIOS / "mission_square_stuck.toml", tmp_path, ["ftc_relaxed"], log=_quiet,
                         inprocess=True)["runs"]["ftc_relaxed"]["flight"]
    assert abs(run["flight"]["cruise_window_s"][0] - alone["cruise_window_s"][0]) < 0.5, (run["flight"], alone)
    assert run["fault_detected_at_s"] == pytest.approx(24.0, abs=1e-9)  # sent over MAVLink ahead, for its time
    text = (out / "report.md").read_text()
    assert "gave up yaw after the fault by design" in text and "horizontal error max" in text


def test_in_wind_and_gusts_it_stays_within_three_metres(tmp_path):
    report = run_scenario(SCENARIOS / "mission_square_stuck_wind.toml", tmp_path, ["ftc_relaxed"], log=_quiet,
                          inprocess=True)
    _assert_flew_on(report["runs"]["ftc_relaxed"], 3.0, 1.0)


def test_with_the_truth_estimator_it_holds_the_path_to_decimetres(tmp_path):
    """What is left with the default estimator is the estimator's: with the sim's truth the same run stays
    within 0.3 m horizontally and 0.2 m in altitude."""
    text = (SCENARIOS / "mission_square_stuck.toml").read_text().replace('estimator = "mahony"', 'estimator = "truth"')
    (tmp_path / "truth.toml").write_text(text)
    report = run_scenario(tmp_path / "truth.toml", tmp_path / "out", ["ftc_relaxed"], log=_quiet, inprocess=True)
    _assert_flew_on(report["runs"]["ftc_relaxed"], 0.3, 0.2)


def test_the_baselines_fail_on_the_same_run(tmp_path):
    report = run_scenario(SCENARIOS / "mission_square_stuck.toml", tmp_path, ["ftc_wls", "smc", "ftc"], log=_quiet,
                          inprocess=True)
    for name, run in report["runs"].items():
        assert not run["flight"]["completed"], name
        assert not run["yaw_relaxed"], name


@pytest.mark.parametrize("stuck_deg", [-2.5, -6.0, -10.0])
@pytest.mark.parametrize("scale", [1.2, 0.8])
def test_with_mass_and_inertia_off_by_20_percent_gyro_bias_and_wind(tmp_path, stuck_deg, scale):
    """Issue 11 item 4: mission_square_stuck_robust (mass and inertia × 1.2, gyro bias, 5 m/s wind and gusts),
    and the same × 0.8, at −2.5° and two other stuck angles inside the envelope: item 2's bounds in wind."""
    text = (SCENARIOS / "mission_square_stuck_robust.toml").read_text()
    text = text.replace("inertia_scale = [1.2, 1.2, 1.2]", f"inertia_scale = [{scale}, {scale}, {scale}]")
    text = text.replace("mass_scale = 1.2", f"mass_scale = {scale}").replace("angle_deg = -2.5", f"angle_deg = {stuck_deg}")
    (tmp_path / "case.toml").write_text(text)
    report = run_scenario(tmp_path / "case.toml", tmp_path / "out", ["ftc_relaxed"], log=_quiet, inprocess=True)
    _assert_flew_on(report["runs"]["ftc_relaxed"], 3.0, 1.0)
