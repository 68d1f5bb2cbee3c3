"""The project's own end-to-end checks written with the user-facing `tri_sitl` fixture (dogfooding)."""
import math

import pytest

from gcs_tools.connection import GcsError, mav


def _quaternion(roll_deg, pitch_deg, yaw_deg):
    from autopilot.control.model import euler_to_quat

    return list(euler_to_quat(tuple(math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg))))


def test_set_attitude_target_is_tracked(tri_sitl):
    tri_sitl.arm()
    c = tri_sitl.client
    c.mav.set_attitude_target_send(0, 1, 1, mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE,
                                   _quaternion(-8.0, 4.0, 15.0), 0, 0, 0, 0)
    reached = tri_sitl.wait_attitude(-8.0, 4.0, 15.0, tol_deg=0.5, within_s=10.0)
    assert reached > 0
    assert tri_sitl.get_param("SP_YAW_DEG") == pytest.approx(15.0, abs=1e-3)  # one source of truth
    # The paper's yaw gains are soft (c2/c1 = 1.22 /s) and the x2^{1/3} term of (21) chatters at 500 Hz
    # near x2 = 0: in-process the same step leaves 0.2–0.9° of yaw error for several seconds.
    tri_sitl.assert_attitude_within((0.5, 0.5, 2.0), for_s=5.0, target_deg=(-8.0, 4.0, 15.0))


def test_controller_switch_only_while_disarmed(tri_sitl):
    tri_sitl.arm()
    with pytest.raises(GcsError, match="disarm"):
        tri_sitl.set_param("CTL_MODE", 1)
    tri_sitl.disarm()
    assert tri_sitl.set_param("CTL_MODE", 1) == 1
    tri_sitl.arm()
    tri_sitl.set_attitude_target(roll_deg=5.0)
    # the SMC flies it now: its reaching phase is linear (K1 = 0.3 rad/s², eq 48), about 0.55°/s here
    tri_sitl.wait_attitude(5.0, 0.0, 0.0, tol_deg=0.5, within_s=12.0)


def test_cleared_fault_gives_the_servo_back(tri_sitl_factory):
    sitl = tri_sitl_factory(scenario=None, plant="stand", airframe="tri1", controller="ftc_wls", estimator="truth")
    sitl.arm()
    sitl.run_for(2.0)
    sitl.inject_servo_stuck(angle_deg=-2.5)
    sitl.run_for(0.5)
    stuck = sitl.client.wait_type("NAMED_VALUE_FLOAT", 2, lambda m: m.name == "sim_tilt").value
    assert stuck == pytest.approx(-2.5, abs=1e-4)
    sitl.clear_faults()
    sitl.run_for(1.0)
    command = sitl.client.wait_type("NAMED_VALUE_FLOAT", 2, lambda m: m.name == "tilt_cmd").value
    actual = sitl.client.wait_type("NAMED_VALUE_FLOAT", 2, lambda m: m.name == "sim_tilt").value
    assert actual == pytest.approx(command, abs=1.0) and actual != pytest.approx(-2.5, abs=1e-3)


def test_a_fault_injected_for_a_sim_time_acts_from_that_time(tri_sitl_factory):
    """Sent ahead, the injection does not depend on how far the lockstep ran past this client's clock."""
    sitl = tri_sitl_factory(scenario=None, plant="stand", airframe="tri1", controller="ftc_wls", estimator="truth")
    sitl.arm()
    at_s = float(round(sitl.sim_time_s)) + 5.0  # whole seconds: exact as the parameter's float32
    sitl.inject_servo_stuck(angle_deg=-2.5, at_s=at_s)
    assert sitl.get_param("SIM_FLT_AT_S") == 0.0  # the next injection acts at once again
    assert sitl.sim_time_s < at_s
    sitl.run_for(at_s + 0.5 - sitl.sim_time_s)
    texts = sitl.client.statustexts
    assert f"SIM: servo 1 stuck from t={at_s:.3f}s (scheduled)" in texts, texts
    assert f"SIM: servo 1 stuck at -2.50 deg t={at_s:.3f}s" in texts, texts
    stuck = sitl.client.wait_type("NAMED_VALUE_FLOAT", 2, lambda m: m.name == "sim_tilt").value
    assert stuck == pytest.approx(-2.5, abs=1e-4)


def test_motor_loss_is_seen_by_the_plant_only(tri_sitl_factory):
    """Motor 2 at 95 %: the FTC is not told and its robust term absorbs the roll torque.

    The law rejects what assumption 1 bounds (‖ρ‖ < b0 + b1‖η‖ + b2‖ω‖², b0 = 0.8 rad/s²): in-process
    the steady roll error is 0.2° at 95 %, 3° at 90 % and 37° at 80 % — motor loss is not the fault
    the paper designs for, and these numbers say how far its robustness reaches."""
    sitl = tri_sitl_factory(scenario=None, plant="stand", airframe="tri1", controller="ftc_wls", estimator="truth")
    sitl.arm()
    sitl.wait_attitude(0, 0, 0, tol_deg=0.5, within_s=5.0)
    before = sitl.client.wait_type("SERVO_OUTPUT_RAW", 2)
    assert abs(before.servo2_raw - before.servo1_raw) <= 15
    sitl.inject_motor_loss(2, 0.95)
    sitl.run_for(3.0)
    sitl.assert_attitude_within((0.6, 0.6, 2.0), for_s=5.0)
    after = sitl.client.wait_type("SERVO_OUTPUT_RAW", 2)
    assert after.servo2_raw - after.servo1_raw > 15  # the law pushes the weak motor harder, untold
