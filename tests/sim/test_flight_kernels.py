"""The in-process flight's compiled runs of steps (sim/flight_kernels.py): the same flight as the Python path,
bit for bit, for every law — take-off, a leg, the servo stuck, gusts, a landing or a crash and its touchdown
(the paper's `ftc`, made for its ideal model, does not take off on the free plant: its flight is compared on the
ground)."""
import math

import numpy as np
import pytest

import gcs_tools.flight_inprocess as flight
from autopilot.control import CONTROLLERS, load_profile
from autopilot.control.position import PositionController
from autopilot.control.trajectory import Trajectory
from autopilot.flight_stack import FlightStack
from gcs_tools.flight_inprocess import fly_mission_inprocess
from sim.flight_kernels import FLIGHTS, _position_step
from sim.scenario import scenario_from_dict

ZERO3 = (0.0, 0.0, 0.0)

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
    "mission": [{"kind": "waypoint", "north_m": 4.0, "east_m": 0.0, "hold_s": 1.0},
                {"kind": "waypoint", "north_m": 4.0, "east_m": 3.0, "hold_s": 1.0}],
}


def _fly(controller: str, compiled: bool, monkeypatch, gps_delay_steps: int = 50, **changes):
    """The flight, the steps run compiled, the position-loop steps run compiled (those with the yaw set-point
    turning, those with a leg queued) and in Python, and the GPS fixes and battery statuses the flight stack was
    given."""
    ran, loops, samples = [], {True: 0, False: 0, "turning": 0, "queued": 0}, []
    run, take, python = flight.CompiledSteps.run, FlightStack.take_position, FlightStack._position_step
    on_battery, on_gps = FlightStack.on_battery, FlightStack.on_gps

    def battery(self, reading):
        samples.append(reading)
        on_battery(self, reading)

    def gps(self, fix):
        samples.append(fix)
        on_gps(self, fix)

    def counted(self, before_s, rows):
        steps = run(self, before_s, rows)
        ran.append(steps)
        return steps

    def taken(self, *args):
        loops[True] += 1
        yaw_sp, loops["queued"] = self.trajectory.yaw_sp_rad, loops["queued"] + self.trajectory.queued
        take(self, *args)
        loops["turning"] += self.trajectory.yaw_sp_rad != yaw_sp  # (NaN before the first leg's yaw: counted too)

    def stepped(self, *args):
        loops[False] += 1
        python(self, *args)

    monkeypatch.setattr(flight.CompiledSteps, "run", counted)
    monkeypatch.setattr(FlightStack, "take_position", taken)
    monkeypatch.setattr(FlightStack, "_position_step", stepped)
    monkeypatch.setattr(FlightStack, "on_battery", battery)
    monkeypatch.setattr(FlightStack, "on_gps", gps)
    scenario = {**SHORT, "noise": {**SHORT["noise"], "gps_delay_steps": gps_delay_steps}, **changes}
    data, _ = fly_mission_inprocess(scenario_from_dict(scenario), controller, compiled=compiled)
    monkeypatch.undo()
    return data, sum(ran), loops, samples


@pytest.mark.parametrize("controller,gps_delay_steps", [*((c, 50) for c in CONTROLLERS), ("ftc_relaxed", 0)],
                         ids=[*CONTROLLERS, "ftc_relaxed-no-gps-delay"])
def test_the_compiled_steps_fly_the_python_paths_flight_bit_for_bit(controller, gps_delay_steps, monkeypatch):
    """With a GPS delay the calls read the fixes of their steps ahead (their truth is recorded already); without,
    a call ends before a fix."""
    python, none, _, python_samples = _fly(controller, False, monkeypatch, gps_delay_steps)
    compiled, steps, loops, compiled_samples = _fly(controller, True, monkeypatch, gps_delay_steps)
    assert none == 0
    assert len(FLIGHTS[controller].kernel.signatures) == 1  # the types `DirectCall`'s entry point was compiled for
    # the same GPS fixes and battery statuses (a status the call read is given to the flight stack after it, before
    # the commander that reads it runs)
    assert compiled_samples == python_samples and len(python_samples) >= 2 * 10 * python.t_s[-1]  # 10 Hz each
    flown = python.t_s[-1] / 0.002
    assert steps >= 0.9 * flown  # most steps ran compiled (the rest: before arming, the commander's 1-step calls)
    if controller != "ftc":  # the position loop ran compiled, with the yaw set-point turning and a leg queued too,
        # and in Python where a new target came, a queued leg started or the vehicle touched the ground
        assert loops[True] > 100 and loops["turning"] > 10 and loops["queued"] > 10 and loops[False] > 3, loops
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
        assert a.completed and len(a.touchdown_speeds_m_s) == 1 and len(a.items_reached) == 4
    elif controller != "ftc":  # it took off and flew a leg; the stuck servo ended the flight (motors off)
        assert len(a.items_reached) >= 2 and a.touchdown_speeds_m_s and "flight terminated" in a.texts[-1][1]


@pytest.mark.parametrize("changes", [{"sim_faults": [{"kind": "gps_loss", "start_s": 0.0, "end_s": 3.0}]},
                                     {"duration_s": 3.0, "faults": []}, {"duration_s": 4.981, "faults": []}],
                         ids=["no-fix-before-home", "ends-before-arming", "ends-off-the-grid"])
def test_the_compiled_steps_fly_the_python_paths_flight_at_the_edges(changes, monkeypatch):
    """No GPS fix until 3 s (no home until then: the fixes the calls read cannot be fused), and runs that end
    before the first arming attempt, on and off the 10 ms record grid."""
    python, _, _, python_samples = _fly("ftc_relaxed", False, monkeypatch, **changes)
    compiled, steps, _, compiled_samples = _fly("ftc_relaxed", True, monkeypatch, **changes)
    assert steps > 0 and compiled_samples == python_samples
    assert np.array_equal(python.t_s, compiled.t_s) and np.array_equal(python.eta_deg, compiled.eta_deg)
    a, b = python.flight, compiled.flight
    assert np.array_equal(a.estimate[1], b.estimate[1], equal_nan=True) and a.texts == b.texts
    assert a.items_reached == b.items_reached and a.completed == b.completed
    if "sim_faults" in changes:
        assert a.completed  # it waited for a fix, armed, flew and landed
    else:
        assert python.t_s[-1] <= changes["duration_s"]


@pytest.mark.parametrize("position,velocity", [((0.5, 0.2, -1.0), (0.3, 0.0, -0.2)), ((math.nan, 0.0, -1.0), ZERO3),
                                               ((0.5, 0.2, -1.0), (math.inf, 0.0, 0.0))],
                         ids=["finite", "nan-position", "inf-velocity"])
def test_a_compiled_position_step_is_the_flight_stacks_even_on_a_bad_estimate(position, velocity):
    """The kernel's position-loop step (`_position_step`) against `Trajectory.step` and `PositionController.step`,
    including the controller's safe set-point when its step gives nothing finite."""
    airframe = load_profile("tri1").airframe
    (python, pc), (compiled, kc) = ((Trajectory(yaw_rad=0.2), PositionController(airframe)) for _ in range(2))
    for trajectory, controller in ((python, pc), (compiled, kc)):
        trajectory.start_leg((3.0, 1.0, -2.0), 1.5, yaw_rad=1.0)  # its yaw set-point turns
        controller.reset(0.3)
    sp = python.step(0.01, -position[2])
    out = pc.step(position, velocity, sp, 0.01, yaw_now_rad=0.2, spin_rad_s=0.1)
    loop = (True, 3, 5, 3, 0.01, compiled.kernel_args(), kc.kernel_args())
    state, controller_state, attitude, position_sp = _position_step(loop, position, velocity, (0.0, 0.0, 0.2),
                                                                    (0.0, 0.0, 0.1), loop[5][0], loop[6][2])
    compiled.take_kernel_state(state)
    kc.take_kernel_state(controller_state)
    a = out.attitude
    assert attitude == (a.eta_rad, a.eta_dot_rad_s, a.eta_ddot_rad_s2, a.body_z_ned, a.body_z_rate_ned, a.thrust_n) \
        or _same_nan(attitude, (a.eta_rad, a.eta_dot_rad_s, a.eta_ddot_rad_s2, a.body_z_ned, a.body_z_rate_ned,
                                a.thrust_n))
    assert _same_nan(position_sp, (sp.position_ned, sp.velocity_ned, sp.acceleration_ned, sp.yaw_rad, sp.jerk_ned,
                                   sp.yaw_rate_rad_s))
    assert (compiled._p, compiled._v, compiled._a) == (python._p, python._v, python._a)
    assert compiled.yaw_sp_rad == python.yaw_sp_rad and 0.2 < python.yaw_sp_rad < 1.0 and sp.yaw_rate_rad_s > 0.0
    assert _same_nan(kc.kernel_args()[2], pc.kernel_args()[2])
    assert out.finite == all(math.isfinite(x) for x in position + velocity)


def _same_nan(a, b) -> bool:
    """Equal as nested tuples of floats, NaN equal to NaN."""
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(_same_nan(x, y) for x, y in zip(a, b))
    return a == b or (math.isnan(a) and math.isnan(b))
