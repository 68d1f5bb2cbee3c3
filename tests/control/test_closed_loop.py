"""In-process closed loops on the paper's model (15): the fault run and tracking."""
import numpy as np
import pytest

from autopilot.control import AttitudeSetpoint, load_profile, make_controller
from autopilot.control.setpoint import sine_setpoint, step_setpoint
from sim.disturbances import Disturbance
from sim.faults import Fault, FaultSet
from sim.inprocess import closed_loop
from sim.world import World, WorldConfig

# ‖ρ‖ ≤ 0.47 rad/s² < b0 = 0.8: within assumption 1 (6)
DISTURBANCE = [{"amplitude": [0.25, 0.2, 0.15], "freq_hz": 0.5}, {"amplitude": [0.1, 0.1, 0.1], "freq_hz": 2.3}]


def _paper_run(controller: str):
    profile = load_profile("paper")
    world = World(profile.airframe,
                  WorldConfig(plant="ideal", inertia_scale=(1.1, 1.1, 1.1), initial_eta_deg=(2, -2, 3)),
                  Disturbance(sines=DISTURBANCE), FaultSet([Fault("servo_stuck", 1, 30.0, angle_deg=-2.5)]))
    hover = AttitudeSetpoint(thrust_n=profile.airframe.mass_kg * 9.80665)
    return closed_loop(world, make_controller(controller, profile), lambda t: hover, 60.0)


@pytest.fixture(scope="module")
def ftc_run():
    return _paper_run("ftc")


def test_ftc_holds_attitude_after_stuck_servo(ftc_run):
    assert ftc_run.diverged_at_s is None
    post = np.abs(ftc_run.error_deg()[ftc_run.window(30.0)])
    assert post.max(axis=0).max() < 0.5, f"post-fault max |error| {post.max(axis=0)} deg"
    assert np.all(np.abs(ftc_run.servo_deg[ftc_run.window(30.002)] + 2.5) < 1e-9)  # the plant really stuck


def test_ftc_lambda_hat_stays_in_projection_box(ftc_run):
    assert np.all(np.isfinite(ftc_run.lambda_hat))
    assert ftc_run.lambda_hat[:, 0].min() >= 0.2 * np.cos(np.radians(8.0)) - 1e-12


def test_smc_loses_yaw_after_the_fault():
    """DESIGN §4 item 4: on the ideal model the SMC's only yaw lever after the fault is |f3|;
    with the paper's numbers it holds before t_f and diverges within seconds after."""
    run = _paper_run("smc")
    pre = np.abs(run.error_deg()[run.window(10.0, 30.0)])
    assert pre.max() < 0.5, f"SMC pre-fault max {pre.max(axis=0)}"
    assert run.diverged_at_s is not None and 30.0 < run.diverged_at_s < 35.0


def _tracking(setpoint, duration=20.0):
    profile = load_profile("paper")
    world = World(profile.airframe, WorldConfig(plant="ideal"))
    return closed_loop(world, make_controller("ftc", profile), setpoint, duration)


def test_roll_step_settles():
    run = _tracking(lambda t: step_setpoint(t, 1.0, (10.0, 0.0, 0.0)))
    err = run.error_deg()
    settled = np.abs(err[run.window(6.0)])
    overshoot = run.eta_deg[:, 0].max() - 10.0
    within = np.abs(err[:, 0]) < 0.5
    settle_s = run.t_s[np.where(~within)[0].max() + 1] - 1.0
    print(f"10° roll step: overshoot {overshoot:.3f}°, settles to ±0.5° in {settle_s:.2f} s, "
          f"max |e| after 6 s {settled.max(axis=0)} deg")
    assert settled.max() < 0.2
    assert overshoot < 1.0 and settle_s < 5.0


def test_pitch_sine_is_tracked():
    run = _tracking(lambda t: sine_setpoint(t, (0.0, 5.0, 0.0), 0.2))
    err = np.abs(run.error_deg()[run.window(5.0)])
    print(f"0.2 Hz ±5° pitch sine: max |e| = {err.max(axis=0)} deg")
    assert err.max() < 0.3
