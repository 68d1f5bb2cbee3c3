"""The in-process flight's compiled runs of steps (sim/flight_kernels.py): the same flight as the Python path,
bit for bit, for every law — take-off, a leg, the servo stuck, gusts, a landing or a crash and its touchdown
(the paper's `ftc`, made for its ideal model, does not take off on the free plant: its flight is compared on the
ground)."""
import numpy as np
import pytest

import gcs_tools.flight as flight
from autopilot.control import CONTROLLERS
from gcs_tools.flight import fly_mission_inprocess
from sim.scenario import scenario_from_dict

SHORT = {
    "name": "short_stuck", "airframe": "tri1", "plant": "free", "estimator": "mahony", "duration_s": 40.0,
    "seed": 4, "controllers": ["ftc_relaxed"],
    "noise": {"gyro_rad_s": 0.005, "accel_m_s2": 0.1, "mag_gauss": 0.005, "baro_hpa": 0.012,
              "baro_temperature_c": 0.1, "gps_pos_m": 0.3, "gps_walk_m_s": 0.05, "gps_vel_m_s": 0.05,
              "gps_delay_steps": 50},
    "wind": {"mean_ned_m_s": [0.0, 2.0, 0.0], "gust_std_m_s": 0.8, "gust_corr_s": 2.0},
    "disturbance": {"sines": [{"amplitude": [0.02, 0.02, 0.01], "freq_hz": 0.5}]},
    "params": {"COM_SPIN_ACT": 0},
    "faults": [{"t_s": 14.0, "kind": "servo_stuck", "angle_deg": -2.0}],
    "flight": {"takeoff_alt_m": 3.0, "land": True},
    "mission": [{"kind": "waypoint", "north_m": 4.0, "east_m": 0.0, "hold_s": 2.0}],
}


def _fly(controller: str, compiled: bool):
    ran = []
    run = flight.CompiledSteps.run

    def counted(self, before_s, rows):
        steps = run(self, before_s, rows)
        ran.append(steps)
        return steps

    flight.CompiledSteps.run = counted
    try:
        data, _ = fly_mission_inprocess(scenario_from_dict(SHORT), controller, compiled=compiled)
    finally:
        flight.CompiledSteps.run = run
    return data, sum(ran)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_compiled_steps_fly_the_python_paths_flight_bit_for_bit(controller):
    python, none = _fly(controller, compiled=False)
    compiled, steps = _fly(controller, compiled=True)
    assert none == 0
    flown = python.t_s[-1] / 0.002
    assert steps >= 0.9 * flown  # most steps ran compiled (the rest: before arming, the commander's 1-step calls)
    for name in ("t_s", "eta_deg", "eta_d_deg"):
        assert np.array_equal(getattr(python, name), getattr(compiled, name), equal_nan=True), name
    for name, (t, values) in python.series.items():
        assert np.array_equal(values, compiled.series[name][1], equal_nan=True), name
    a, b = python.flight, compiled.flight
    for name in ("position_ned_m", "tilt_deg"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert np.array_equal(a.estimate[1], b.estimate[1], equal_nan=True)
    assert a.items_reached == b.items_reached and a.texts == b.texts
    assert a.touchdown_speeds_m_s == b.touchdown_speeds_m_s and a.completed == b.completed
    if controller == "ftc_relaxed":  # it took off, flew its leg, kept flying with the servo stuck and landed
        assert a.completed and len(a.touchdown_speeds_m_s) == 1 and len(a.items_reached) == 3
    elif controller != "ftc":  # it took off and flew the leg; the stuck servo ended the flight (motors off)
        assert len(a.items_reached) == 2 and a.touchdown_speeds_m_s and "flight terminated" in a.texts[-1][1]
