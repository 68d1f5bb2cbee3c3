"""A user-style SITL test: only the documented `tri_sitl` API (installed pytest plugin).

`tri_sitl` flies the paper's experiment world (ideal plant, disturbance ρ(t), inertia × 1.1, sensor
noise, Mahony estimator) with the paper's FTC. `pytest --tri-controller smc` runs the same tests with
the sliding-mode baseline, which loses the vehicle when the servo sticks: the first test then fails.
"""


def test_attitude_holds_after_servo_sticks_at_minus_5(tri_sitl):
    tri_sitl.set_param("FTC_C2_P", 2.64)  # the gain set under test
    tri_sitl.arm()
    tri_sitl.wait_attitude(0.0, 0.0, 0.0, tol_deg=0.5, within_s=5.0)
    tri_sitl.inject_servo_stuck(angle_deg=-5.0)
    tri_sitl.assert_attitude_within((1.0, 1.0, 2.5), for_s=20.0)  # roll, pitch, yaw bounds in degrees


def test_tracks_a_roll_step(tri_sitl):
    tri_sitl.arm()
    tri_sitl.set_attitude_target(roll_deg=10.0)
    tri_sitl.wait_attitude(10.0, 0.0, 0.0, tol_deg=0.5, within_s=5.0)
    tri_sitl.assert_attitude_within((0.5, 0.5, 1.5), for_s=5.0)  # yaw rests on the magnetometer: ~0.5° bias
