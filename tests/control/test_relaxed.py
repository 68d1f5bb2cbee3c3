"""The relaxed-hover FTC (ftc_relaxed) on the physical stand: healthy it holds every axis and yaws with the
servo; with the servo stuck it gives up yaw by itself and holds roll and pitch while spinning."""
import math

import numpy as np
import pytest

from autopilot.control import AttitudeSetpoint, load_profile, make_controller
from autopilot.control.model import matTvec
from autopilot.control.relaxed import body_z_in_world, euler_to_rotation
from autopilot.control.setpoint import step_setpoint
from sim.disturbances import Disturbance
from sim.faults import Fault, FaultSet
from sim.inprocess import closed_loop, mahony_measure
from sim.sensors import SensorNoise
from sim.world import World, WorldConfig


def _stand_run(controller: str, duration_s: float, faults=(), setpoint=None, mahony: bool = False):
    """tri1 on the stand as paper_table1_stand: J +10 %, a 0.5 Hz disturbance, the servo fault at 30 s."""
    profile = load_profile("tri1")
    plant = load_profile("tri1").airframe
    config = WorldConfig(plant="stand", inertia_scale=(1.1, 1.1, 1.1), seed=1,
                         noise=SensorNoise(gyro_rad_s=0.01, accel_m_s2=0.3, mag_gauss=0.01))
    world = World(plant, config, Disturbance(sines=[{"amplitude": [0.1, 0.1, 0.05], "freq_hz": 0.5}]),
                  FaultSet(list(faults)))
    hover = AttitudeSetpoint(thrust_n=plant.hover_thrust_n)
    measure = mahony_measure() if mahony else None
    return closed_loop(world, make_controller(controller, profile), setpoint or (lambda t: hover), duration_s,
                       diverge_deg=float("inf"), measure=measure)


def _yaw_rate(run):
    yaw = np.unwrap(np.radians(run.eta_deg[:, 2]))
    return np.gradient(yaw, run.t_s)


@pytest.fixture(scope="module")
def stuck_run():
    """Issue 11 item 1: servo stuck at −2.5° at 30 s, 120 s, the Mahony filter on the noisy IMU."""
    return _stand_run("ftc_relaxed", 120.0, [Fault("servo_stuck", 1, 30.0, angle_deg=-2.5)], mahony=True)


def test_roll_and_pitch_stay_within_one_degree_for_the_whole_post_fault_window(stuck_run):
    err = stuck_run.error_deg()
    post = np.abs(err[stuck_run.window(30.0)][:, :2])
    assert post.max() < 1.0, f"post-fault max |roll, pitch| {post.max(axis=0)} deg"
    pre = np.abs(err[stuck_run.window(10.0, 30.0)])
    assert pre.max() < 1.0, f"pre-fault max |error| {pre.max(axis=0)} deg"  # yaw held too before the fault
    assert np.all(np.abs(stuck_run.servo_deg[stuck_run.window(30.002)] + 2.5) < 1e-9)  # the plant really stuck


def test_yaw_spins_at_a_steady_rate_after_the_fault(stuck_run):
    rate = _yaw_rate(stuck_run)
    late = rate[stuck_run.window(60.0)]
    assert abs(late.mean()) > 5.0, f"mean yaw rate {late.mean():.2f} rad/s: no spin"
    assert late.std() < 0.05 * abs(late.mean()), f"yaw rate {late.mean():.2f} ± {late.std():.2f} rad/s: not steady"
    assert np.abs(rate[stuck_run.window(10.0, 30.0)]).max() < 0.5  # held before the fault


def test_the_wls_baseline_loses_roll_and_pitch_on_the_same_run():
    run = _stand_run("ftc_wls", 45.0, [Fault("servo_stuck", 1, 30.0, angle_deg=-2.5)])
    post = np.abs(run.error_deg()[run.window(30.0)][:, :2])
    assert post.max() > 10.0, f"ftc_wls post-fault max |roll, pitch| {post.max(axis=0)} deg"


def test_healthy_it_yaws_with_the_servo():
    """No fault: a 30° yaw step is followed through the tilt servo, and roll and pitch stay put."""
    profile = load_profile("tri1")
    thrust = profile.airframe.hover_thrust_n
    run = _stand_run("ftc_relaxed", 15.0, setpoint=lambda t: step_setpoint(t, 2.0, (0.0, 0.0, 30.0), thrust))
    err = run.error_deg()
    assert np.abs(err[run.window(10.0)][:, 2]).max() < 0.5, "yaw did not settle on the step"
    assert np.abs(err[:, :2]).max() < 1.0
    assert np.ptp(run.servo_deg) > 1.0  # the servo did the yawing


def test_healthy_it_turns_half_a_circle_without_mistaking_the_turn_for_a_spin():
    """A 180° yaw step: the turn's rate stays near the weight's knee (≈ 2 rad/s) and the turn completes."""
    thrust = load_profile("tri1").airframe.hover_thrust_n
    run = _stand_run("ftc_relaxed", 20.0, setpoint=lambda t: step_setpoint(t, 2.0, (0.0, 0.0, 179.0), thrust))
    err = run.error_deg()
    assert np.abs(err[run.window(15.0)][:, 2]).max() < 0.5, "the turn did not complete"
    assert np.abs(_yaw_rate(run)).max() < 3.5 and np.abs(err[:, :2]).max() < 1.0


def test_the_tilt_error_is_the_body_frame_thrust_direction_error():
    """h = Rᵀ n_d: small roll and pitch errors appear as (h_y, −h_x) ≈ (Δφ, Δθ) whatever the yaw."""
    for yaw in (0.0, 1.0, -2.5):
        h = matTvec(euler_to_rotation((0.01, -0.02, yaw)), body_z_in_world((0.0, 0.0, 0.3)))
        assert h[1] == pytest.approx(0.01, abs=1e-3) and -h[0] == pytest.approx(-0.02, abs=1e-3)


def test_it_follows_the_thrust_direction_not_the_euler_angles_when_given_one():
    """The position loop computes roll and pitch at the vehicle's yaw of the moment; the direction it
    wants is body_z_ned, which ftc_relaxed follows (a yaw far off does not tilt it the wrong way)."""
    profile = load_profile("tri1")
    ctl = make_controller("ftc_relaxed", profile)
    level = AttitudeSetpoint((0.0, 0.0, 0.0), thrust_n=11.8, body_z_ned=(0.0, 0.0, 1.0))
    tilted_euler = AttitudeSetpoint((0.2, 0.0, math.pi), thrust_n=11.8, body_z_ned=(0.0, 0.0, 1.0))
    a = ctl.step((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), level, 0.002)
    ctl.reset()
    b = ctl.step((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), tilted_euler, 0.002)
    assert a.torque_n_m[:2] == pytest.approx(b.torque_n_m[:2], abs=1e-12)


def test_nan_inputs_give_the_safe_output_and_keep_the_state():
    ctl = make_controller("ftc_relaxed", load_profile("tri1"))
    for eta, sp in (((math.nan, 0.0, 0.0), AttitudeSetpoint(thrust_n=11.8)),
                    ((0.0, 0.0, 0.0), AttitudeSetpoint(thrust_n=math.nan))):
        out = ctl.step(eta, (0.0, 0.0, 30.0), sp, 0.002)
        assert not out.finite and out.forces_n == (0.0, 0.0, 0.0)
        assert all(math.isfinite(x) for x in (*ctl.integral_e, ctl.spin_rad_s, *ctl.forces_n, *ctl.force_rate))


def test_its_knobs_are_parameters_and_an_inconsistent_pair_is_refused():
    """FTC_RLX_SPIN_LO/HI and FTC_RLX_LEAD reach the law on its next step; lo ≥ hi is refused, old value kept."""
    from autopilot.params import ParamError, ParamRegistry, Settings

    profile = load_profile("tri1")
    registry = ParamRegistry(profile, Settings())
    ctl = make_controller("ftc_relaxed", profile)
    spinning = ((0.0, 0.0, 0.0), (0.0, 0.0, 2.0), AttitudeSetpoint(thrust_n=11.8), 0.002)
    for _ in range(500):  # 1 s at a yaw rate error of 2 rad/s: between the knees, the yaw torque is weighted
        weighted = ctl.step(*spinning)
    registry.set("FTC_RLX_SPIN_HI", 1.5)  # now 2 rad/s is beyond the upper knee: yaw given up
    given_up = ctl.step(*spinning)
    assert abs(weighted.tilt_cmd_rad - given_up.tilt_cmd_rad) > 1e-3
    with pytest.raises(ParamError):
        registry.set("FTC_RLX_SPIN_LO", 2.0)
    assert registry.get("FTC_RLX_SPIN_LO") == 1.0 and profile.relaxed.spin_hi_rad_s == 1.5
