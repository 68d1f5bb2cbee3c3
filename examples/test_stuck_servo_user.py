"""A user-style SITL test: only the documented `tri_sitl` API (installed pytest plugin)."""


def test_pitch_holds_after_servo_sticks_at_minus_5(tri_sitl):
    tri_sitl.set_param("FTC_C2_P", 2.64)  # the gain set under test
    tri_sitl.arm()
    tri_sitl.wait_attitude(0.0, 0.0, 0.0, tol_deg=0.5, within_s=5.0)
    tri_sitl.inject_servo_stuck(angle_deg=-5.0)
    tri_sitl.assert_attitude_within((1.0, 1.0, 2.5), for_s=20.0)


def test_tracks_a_roll_step(tri_sitl):
    tri_sitl.arm()
    tri_sitl.set_attitude_target(roll_deg=10.0)
    tri_sitl.wait_attitude(10.0, 0.0, 0.0, tol_deg=0.5, within_s=5.0)
    tri_sitl.assert_attitude_within(0.5, for_s=5.0)
