import dataclasses
import math

import pytest

from autopilot.flight.commander import FORCE_MAGIC, Command, Commander, VehicleStatus, takeoff_height_m
from autopilot.flight.modes import FlightMode
from autopilot.flight.navigator import TargetKind
from autopilot.flight.params import FailsafeAction, FlightParams
from autopilot.mavio import mav

from .items import HOME, at, renumber, wp

M = FlightMode
READY = VehicleStatus(0.0, position_valid=True, altitude_valid=True, gps_fix_type=3, home=HOME, battery_pct=90.0,
                      estimator_converged=True, thrust_of_hover=0.0)
ARM = Command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)


def texts(result_or_output):
    return " | ".join(t.text for t in result_or_output.texts)


def commander(mode=M.AUTO_LOITER, status=READY, **params):
    c = Commander(FlightParams(**params), mode=mode)
    c.step(status)
    return c


def airborne(c, t=1.0, down_m=-10.0, **changes):
    """Arm and lift off: the detector needs the rise above the landed height."""
    assert c.arm().accepted
    out = c.step(dataclasses.replace(READY, time_s=t, position_ned_m=(0.0, 0.0, down_m), thrust_of_hover=1.0,
                                     **changes))
    assert not c.landed
    return out


@pytest.mark.parametrize("changes,reason", [
    (dict(sensors_ok=False), "sensors not responding"),
    (dict(estimator_converged=False), "estimator not converged"),
    (dict(gps_fix_type=2), "no GPS fix"),
    (dict(position_valid=False), "no valid position"),
    (dict(home=None), "no home position"),
    (dict(battery_pct=10.0), "battery low (10 %)"),
])
def test_prearm_reasons(changes, reason):
    c = commander(status=dataclasses.replace(READY, **changes))
    result = c.handle_command(ARM)
    assert result.result == mav.MAV_RESULT_DENIED and texts(result) == f"Arming denied: {reason}"
    assert not c.armed
    forced = c.handle_command(Command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_MAGIC))
    assert forced.accepted and c.armed


def test_stabilized_arms_without_gps():
    c = commander(M.STABILIZED, dataclasses.replace(READY, gps_fix_type=0, position_valid=False, home=None))
    assert c.handle_command(ARM).accepted


def test_arming_refused_in_land_and_disarm_refused_in_air():
    assert not commander(M.AUTO_LAND).arm().accepted
    c = commander()
    airborne(c)
    result = c.handle_command(Command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0))
    assert result.result == mav.MAV_RESULT_DENIED and "in air" in texts(result) and c.armed
    assert c.handle_command(Command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_MAGIC)).accepted and not c.armed


def test_do_set_mode_mavsdk_numbers_and_the_pymavlink_trap():
    c = commander(M.STABILIZED)
    result = c.handle_command(Command(mav.MAV_CMD_DO_SET_MODE, 129, 4, 5))
    assert result.accepted and c.mode is M.AUTO_RTL and texts(result) == "mode: Return"
    assert c.handle_command(Command(mav.MAV_CMD_DO_SET_MODE, 129, 4, 3)).accepted and c.mode is M.AUTO_LOITER
    trap = c.handle_command(Command(mav.MAV_CMD_DO_SET_MODE, 1, 3, 0))  # pymavlink set_mode('AUTO')
    assert trap.accepted and c.mode is M.POSCTL and texts(trap) == "mode: Position"
    assert c.set_mode_message(1, int(M.STABILIZED)).accepted and c.mode is M.STABILIZED
    assert c.handle_command(Command(mav.MAV_CMD_DO_SET_STANDARD_MODE, mav.MAV_STANDARD_MODE_LAND)).accepted
    assert c.mode is M.AUTO_LAND
    assert c.handle_command(Command(mav.MAV_CMD_DO_SET_MODE, 1, 9, 0)).result == mav.MAV_RESULT_UNSUPPORTED


@pytest.mark.parametrize("mode,changes,result,reason", [
    (M.POSCTL, dict(position_valid=False), mav.MAV_RESULT_TEMPORARILY_REJECTED, "no valid position"),
    (M.AUTO_LOITER, dict(position_valid=False), mav.MAV_RESULT_TEMPORARILY_REJECTED, "no valid position"),
    (M.ALTCTL, dict(position_valid=False, altitude_valid=False), mav.MAV_RESULT_TEMPORARILY_REJECTED, "no altitude"),
    (M.AUTO_RTL, dict(home=None), mav.MAV_RESULT_TEMPORARILY_REJECTED, "no home position"),
    (M.AUTO_MISSION, {}, mav.MAV_RESULT_DENIED, "no mission"),
    (M.OFFBOARD, {}, mav.MAV_RESULT_TEMPORARILY_REJECTED, "no set-point stream"),
    (M.AUTO_READY, {}, mav.MAV_RESULT_DENIED, "not selectable"),
])
def test_refused_transitions(mode, changes, result, reason):
    c = commander(M.STABILIZED, dataclasses.replace(READY, **changes))
    answer = c.set_mode(mode)
    assert answer.result == result and reason in texts(answer) and c.mode is M.STABILIZED


def test_offboard_with_a_fresh_stream_then_timeout_holds():
    c = commander(M.STABILIZED, dataclasses.replace(READY, last_offboard_setpoint_s=0.0))
    assert c.set_mode(M.OFFBOARD).accepted
    airborne(c, t=0.5, last_offboard_setpoint_s=0.4)
    out = c.step(dataclasses.replace(READY, time_s=2.0, position_ned_m=(0, 0, -10.0), thrust_of_hover=1.0,
                                     last_offboard_setpoint_s=0.4))
    assert c.mode is M.AUTO_LOITER and "offboard set-points lost" in texts(out) and out.failsafe


def test_mission_needs_a_valid_mission_and_mission_start_sets_the_first_item():
    c = commander(M.AUTO_LOITER)
    assert c.upload(0, renumber([wp(0, 10, 0, 10), wp(0, 20, 0, 10), wp(0, 30, 0, 10)])).ok
    c.step(READY)
    assert c.handle_command(Command(mav.MAV_CMD_MISSION_START, 2, 0)).accepted and c.mode is M.AUTO_MISSION
    assert c.navigator.current_seq == 2
    assert c.mission_set_current(7).result == mav.MAV_RESULT_DENIED


def test_pause_holds_and_continue_resumes_the_mission_at_its_item():
    """DO_PAUSE_CONTINUE, which MAVProxy's pause / resume send: Hold, then Mission again from the same item."""
    c = commander(M.AUTO_LOITER)
    assert c.upload(0, renumber([wp(0, 10, 0, 10), wp(0, 20, 0, 10), wp(0, 30, 0, 10)])).ok
    c.step(READY)
    refused = c.handle_command(Command(mav.MAV_CMD_DO_PAUSE_CONTINUE, 0))
    assert refused.result == mav.MAV_RESULT_DENIED and "no mission flying" in texts(refused)
    assert c.handle_command(Command(mav.MAV_CMD_MISSION_START, 1, 0)).accepted
    assert c.handle_command(Command(mav.MAV_CMD_DO_PAUSE_CONTINUE, 0)).accepted and c.mode is M.AUTO_LOITER
    assert c.handle_command(Command(mav.MAV_CMD_DO_PAUSE_CONTINUE, 1)).accepted and c.mode is M.AUTO_MISSION
    assert c.navigator.current_seq == 1
    assert c.handle_command(Command(mav.MAV_CMD_DO_PAUSE_CONTINUE, 2)).result == mav.MAV_RESULT_DENIED


def test_full_mission_through_the_commander_with_auto_disarm():
    c = commander(M.AUTO_LOITER, disarm_land_s=2.0)
    c.upload(0, renumber([at(0, mav.MAV_CMD_NAV_TAKEOFF, alt_m=10.0), wp(0, 20, 0, 10), at(0, mav.MAV_CMD_NAV_LAND)]))
    c.step(READY)
    assert c.handle_command(Command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 4)).accepted
    assert c.arm().accepted
    t, pos, reached, states, disarm_t = 0.0, (0.0, 0.0, 0.0), [], set(), None
    for _ in range(100):
        t += 0.5
        thrust = 1.0 if pos[2] < -0.1 else 0.0
        out = c.step(dataclasses.replace(READY, time_s=t, position_ned_m=pos, thrust_of_hover=thrust))
        reached += out.items_reached
        states.add(out.landed_state)
        if out.target is not None and out.target.kind is TargetKind.LAND:
            pos = (out.target.to_ned_m[0], out.target.to_ned_m[1], 0.0)
        elif out.target is not None and out.target.kind is not TargetKind.IDLE:
            pos = out.target.to_ned_m
        if "disarmed: landed" in texts(out):
            disarm_t = t
            break
    assert reached == [0, 1, 2] and not c.armed
    assert {mav.MAV_LANDED_STATE_TAKEOFF, mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_LANDING} <= states
    assert disarm_t is not None


def test_landed_detection_needs_low_thrust_for_a_while():
    c = commander(land_detect_s=1.0)
    airborne(c)
    hover = dataclasses.replace(READY, position_ned_m=(0, 0, -0.2), thrust_of_hover=1.0)
    for t in (2.0, 3.0, 4.0):
        c.step(dataclasses.replace(hover, time_s=t))
    assert not c.landed
    low = dataclasses.replace(hover, thrust_of_hover=0.2)
    c.step(dataclasses.replace(low, time_s=5.0))
    assert not c.landed
    out = c.step(dataclasses.replace(low, time_s=6.0))
    assert c.landed and out.landed_state == mav.MAV_LANDED_STATE_ON_GROUND


def test_ground_contact_when_a_commanded_descent_stops_and_while_landed_after_it():
    """PX4's ground-contact stage: asked to sink at 0.3 m/s and not sinking for 0.35 s; the position loop
    then cuts the thrust, so the landed test passes; a descent in progress or no descent asked is no contact."""
    c = commander(land_detect_s=1.0)
    airborne(c)
    sinking = dataclasses.replace(READY, position_ned_m=(0, 0, -0.5), velocity_ned_m_s=(0, 0, 0.3),
                                  thrust_of_hover=0.9, descent_sp_m_s=0.3)
    assert not any(c.step(dataclasses.replace(sinking, time_s=t)).ground_contact for t in (2.0, 2.2, 2.4, 2.6))
    stopped = dataclasses.replace(sinking, velocity_ned_m_s=(0, 0, 0.05))
    assert not c.step(dataclasses.replace(stopped, time_s=3.0)).ground_contact
    assert not c.step(dataclasses.replace(stopped, time_s=3.3)).ground_contact
    assert c.step(dataclasses.replace(stopped, time_s=3.4)).ground_contact
    hovering = dataclasses.replace(stopped, descent_sp_m_s=math.nan)
    assert not c.step(dataclasses.replace(hovering, time_s=3.5)).ground_contact
    cut = dataclasses.replace(stopped, thrust_of_hover=0.1)
    for t in (3.6, 4.0, 4.4, 4.8, 5.0):
        out = c.step(dataclasses.replace(cut, time_s=t))
    assert c.landed and out.ground_contact  # stays let go while landed and the descent is still asked


@pytest.mark.parametrize("altitude_m,frame,height_m", [
    (10.0, None, 10.0),  # MAVSDK: relative to home (below home's 488 m AMSL)
    (498.0, None, 10.0),  # QGroundControl: AMSL
    (math.nan, None, 2.5),  # MIS_TAKEOFF_ALT
    (10.0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, 10.0),
    (498.0, mav.MAV_FRAME_GLOBAL, 10.0),
])
def test_takeoff_altitude_rule(altitude_m, frame, height_m):
    assert takeoff_height_m(altitude_m, HOME.alt_m, 2.5, frame) == pytest.approx(height_m)


@pytest.mark.parametrize("p7", [10.0, 498.0])
def test_nav_takeoff_mavsdk_and_qgc(p7):
    c = commander(M.AUTO_LOITER)
    c.arm()
    result = c.handle_command(Command(mav.MAV_CMD_NAV_TAKEOFF, z=p7))
    assert result.accepted and c.mode is M.AUTO_TAKEOFF and "mode: Takeoff" in texts(result)
    out = c.step(dataclasses.replace(READY, time_s=0.1))
    assert out.target.kind is TargetKind.TAKEOFF and out.target.to_ned_m[2] == pytest.approx(-10.0)
    out = c.step(dataclasses.replace(READY, time_s=0.2, position_ned_m=(0, 0, -10.0)))
    assert c.mode is M.AUTO_LOITER and "mode: Hold" in texts(out)


def test_nav_takeoff_too_low_refused():
    c = commander()
    assert c.handle_command(Command(mav.MAV_CMD_NAV_TAKEOFF, z=488.3)).result == mav.MAV_RESULT_DENIED


def test_mode_free_land_rtl_reposition_speed():
    c = commander(M.POSCTL)
    airborne(c)
    assert c.handle_command(Command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)).accepted and c.mode is M.AUTO_RTL
    assert c.handle_command(Command(mav.MAV_CMD_NAV_LAND)).accepted and c.mode is M.AUTO_LAND
    x, y = at(0, 0, 30.0, 0.0).x, at(0, 0, 30.0, 0.0).y
    goto = Command(mav.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, x, y, HOME.alt_m + 20.0, mav.MAV_FRAME_GLOBAL)
    assert c.handle_command(goto).accepted and c.mode is M.AUTO_LOITER
    out = c.step(dataclasses.replace(READY, time_s=2.0, position_ned_m=(0, 0, -10.0), thrust_of_hover=1.0))
    assert out.target.kind is TargetKind.LEG and out.target.to_ned_m == pytest.approx((30.0, 0.0, -20.0), abs=0.02)
    assert c.handle_command(Command(mav.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0)).accepted
    assert c.navigator.cruise_speed_m_s == 3.0


def test_reposition_refused_on_the_ground():
    c = commander()
    c.arm()
    assert c.handle_command(Command(mav.MAV_CMD_DO_REPOSITION, z=500.0)).result == mav.MAV_RESULT_DENIED


def lose_link_at(c, t):
    return c.step(dataclasses.replace(READY, time_s=t, position_ned_m=(0, 0, -10.0), thrust_of_hover=1.0,
                                      last_gcs_heartbeat_s=1.0))


@pytest.mark.parametrize("action,mode", [(FailsafeAction.NONE, M.POSCTL), (FailsafeAction.HOLD, M.AUTO_LOITER),
                                         (FailsafeAction.RTL, M.AUTO_RTL), (FailsafeAction.LAND, M.AUTO_LAND)])
def test_gcs_link_loss(action, mode):
    c = commander(M.POSCTL, gcs_loss_action=action, gcs_loss_timeout_s=5.0)
    airborne(c, last_gcs_heartbeat_s=1.0)
    assert lose_link_at(c, 5.9).failsafe is None
    out = lose_link_at(c, 6.5)
    assert "GCS connection lost" in texts(out) and c.mode is mode
    out = c.step(dataclasses.replace(READY, time_s=7.0, position_ned_m=(0, 0, -10.0), thrust_of_hover=1.0,
                                     last_gcs_heartbeat_s=7.0))
    assert "regained" in texts(out)


def test_no_gcs_ever_means_no_link_failsafe():
    c = commander(M.POSCTL, gcs_loss_action=FailsafeAction.RTL)
    airborne(c)
    c.step(dataclasses.replace(READY, time_s=100.0, position_ned_m=(0, 0, -10.0), thrust_of_hover=1.0))
    assert c.mode is M.POSCTL


def battery_at(c, t, pct):
    return c.step(dataclasses.replace(READY, time_s=t, position_ned_m=(0, 0, -10.0), thrust_of_hover=1.0,
                                      battery_pct=pct))


def test_low_battery_rtl_then_critical_land():
    c = commander(M.POSCTL)
    airborne(c)
    out = battery_at(c, 2.0, 14.0)
    assert c.mode is M.AUTO_RTL and "battery low (14 %)" in texts(out)
    battery_at(c, 3.0, 13.0)
    assert c.set_mode(M.POSCTL).accepted  # the pilot may take over; low is not re-announced
    battery_at(c, 4.0, 12.0)
    assert c.mode is M.POSCTL
    out = battery_at(c, 5.0, 6.0)
    assert c.mode is M.AUTO_LAND and "battery critical" in texts(out)


def test_low_battery_warning_only():
    c = commander(M.POSCTL, low_battery_action=FailsafeAction.NONE)
    airborne(c)
    assert "continuing" in texts(battery_at(c, 2.0, 14.0)) and c.mode is M.POSCTL


def test_position_loss_lands():
    c = commander(M.AUTO_LOITER)
    airborne(c)
    out = c.step(dataclasses.replace(READY, time_s=2.0, position_ned_m=(0, 0, -10.0), thrust_of_hover=1.0,
                                     position_valid=False))
    assert c.mode is M.AUTO_LAND and "position lost" in texts(out) and out.target.kind is TargetKind.LAND


@pytest.mark.parametrize("action,mode", [(FailsafeAction.HOLD, M.AUTO_LOITER), (FailsafeAction.RTL, M.AUTO_RTL),
                                         (FailsafeAction.LAND, M.AUTO_LAND), (FailsafeAction.NONE, M.POSCTL)])
def test_geofence_breach(action, mode):
    c = commander(M.POSCTL, fence_action=action)
    assert c.upload(1, [at(0, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0.0, 1e-9, 0.0, p1=50.0)]).ok
    airborne(c)
    out = c.step(dataclasses.replace(READY, time_s=2.0, position_ned_m=(60.0, 0, -10.0), thrust_of_hover=1.0))
    assert "geofence breached" in texts(out) and c.mode is mode


def test_fence_ceiling_param():
    c = commander(M.POSCTL, fence_max_alt_m=20.0, fence_action=FailsafeAction.RTL)
    airborne(c)
    c.step(dataclasses.replace(READY, time_s=2.0, position_ned_m=(0, 0, -25.0), thrust_of_hover=1.0))
    assert c.mode is M.AUTO_RTL


def test_failsafe_never_steps_down_from_land():
    c = commander(M.POSCTL, gcs_loss_action=FailsafeAction.HOLD)
    airborne(c, last_gcs_heartbeat_s=1.0)
    c.set_mode(M.AUTO_LAND)
    lose_link_at(c, 30.0)
    assert c.mode is M.AUTO_LAND


def test_rtl_to_a_rally_point_through_the_commander():
    c = commander(M.POSCTL)
    assert c.upload(2, [at(0, mav.MAV_CMD_NAV_RALLY_POINT, 100.0, 0.0, 5.0)]).ok
    c.arm()
    c.step(dataclasses.replace(READY, time_s=1.0, position_ned_m=(90.0, 0.0, -40.0), thrust_of_hover=1.0))
    assert c.set_mode(M.AUTO_RTL).accepted
    out = c.step(dataclasses.replace(READY, time_s=2.0, position_ned_m=(90.0, 0.0, -40.0), thrust_of_hover=1.0))
    assert out.target.to_ned_m[:2] == pytest.approx((100.0, 0.0), abs=0.05)


def test_sensor_loss_is_reported_once():
    c = commander(M.STABILIZED)
    out = c.step(dataclasses.replace(READY, time_s=1.0, sensors_ok=False))
    assert "no sensor data" in texts(out)
    assert "no sensor data" not in texts(c.step(dataclasses.replace(READY, time_s=2.0, sensors_ok=False)))


def test_landed_after_return_is_ready_to_arm_again_in_hold():
    c = commander(M.AUTO_LOITER, disarm_land_s=1.0)
    airborne(c)
    assert c.set_mode(M.AUTO_RTL).accepted
    on_ground = dataclasses.replace(READY, position_ned_m=(0.0, 0.0, 0.0), thrust_of_hover=0.1)
    for k in range(40):
        c.step(dataclasses.replace(on_ground, time_s=2.0 + 0.1 * k))
    assert not c.armed
    assert c.mode is M.AUTO_LOITER  # not stuck in Return, where arming is refused
    assert c.arm().accepted


def test_do_set_home_here_and_at_a_point_only_while_disarmed():
    c = commander(status=dataclasses.replace(READY, position_ned_m=(3.0, -4.0, 0.0)))
    here = c.handle_command(Command(mav.MAV_CMD_DO_SET_HOME, 1))
    assert here.accepted and "home set" in texts(here)
    assert c.home_request.lat_deg > HOME.lat_deg and c.home_request.lon_deg < HOME.lon_deg  # 3 m N, 4 m W
    assert c.home_request.alt_m == pytest.approx(HOME.alt_m)
    c.home_request = None
    there = c.handle_command(Command(mav.MAV_CMD_DO_SET_HOME, 0, x=HOME.lat_deg * 1e7 + 100, y=HOME.lon_deg * 1e7,
                                     z=5.0, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))
    assert there.accepted and c.home_request.alt_m == pytest.approx(HOME.alt_m + 5.0)
    c.home_request = None
    for bad in (Command(mav.MAV_CMD_DO_SET_HOME, 0, x=math.nan, y=HOME.lon_deg, z=HOME.alt_m),
                Command(mav.MAV_CMD_DO_SET_HOME, 0, x=91.0, y=HOME.lon_deg, z=HOME.alt_m),
                Command(mav.MAV_CMD_DO_SET_HOME, 0, x=HOME.lat_deg + 1.0, y=HOME.lon_deg, z=HOME.alt_m)):
        refused = c.handle_command(bad)
        assert refused.result == mav.MAV_RESULT_DENIED and "set home refused" in texts(refused)
    airborne(c)
    flying = c.handle_command(Command(mav.MAV_CMD_DO_SET_HOME, 1))
    assert flying.result == mav.MAV_RESULT_DENIED and "disarm first" in texts(flying)
    assert c.home_request is None


def test_a_sustained_yaw_rate_beyond_the_commanded_one_is_a_spin_and_lands_by_default():
    """Measured only: 1 s of |r − r_sp| > COM_SPIN_RATE in the air → the COM_SPIN_ACT failsafe (Land by default);
    a commanded turn, a short burst, or a vehicle on the ground is no spin."""
    c = commander(M.AUTO_LOITER)
    airborne(c)
    fly = dataclasses.replace(READY, position_ned_m=(0.0, 0.0, -10.0), thrust_of_hover=1.0)
    turning = dataclasses.replace(fly, yaw_rate_rad_s=4.0, yaw_rate_sp_rad_s=3.8)
    assert "spinning" not in " ".join(texts(c.step(dataclasses.replace(turning, time_s=t))) for t in (2.0, 3.0, 4.0))
    burst = dataclasses.replace(fly, yaw_rate_rad_s=-17.0)
    c.step(dataclasses.replace(burst, time_s=5.0))
    c.step(dataclasses.replace(fly, time_s=5.5))
    assert "spinning" not in texts(c.step(dataclasses.replace(burst, time_s=6.2)))
    out = c.step(dataclasses.replace(burst, time_s=7.3))
    assert "spinning at 17.0 rad/s: yaw given up, -> Land" in texts(out) and c.mode is M.AUTO_LAND
    assert out.failsafe.startswith("spinning")


@pytest.mark.parametrize("action,mode", [(0, M.AUTO_MISSION), (2, M.AUTO_RTL)])
def test_the_spin_action_is_a_parameter(action, mode):
    c = commander(M.AUTO_LOITER, spin_action=action)
    assert c.upload(0, renumber([wp(0, 10, 0, 10), wp(0, 20, 0, 10)])).ok
    airborne(c)
    assert c.mission_start().accepted
    spin = dataclasses.replace(READY, position_ned_m=(0.0, 0.0, -10.0), thrust_of_hover=1.0, yaw_rate_rad_s=20.0)
    for t in (2.0, 2.5, 3.1):
        out = c.step(dataclasses.replace(spin, time_s=t))
    assert "spinning" in texts(out) and c.mode is mode


def test_a_sustained_tilt_beyond_the_failure_limit_in_the_air_terminates_the_flight():
    """PX4's failure detector as one tilt (FD_FAIL_TILT 60°, FD_FAIL_T 0.3 s): motors off rather than a flip at
    full thrust; a short excursion, a steep but legal tilt, or a vehicle on the ground does not trigger it."""
    c = commander(M.AUTO_LOITER)
    airborne(c)
    fly = dataclasses.replace(READY, position_ned_m=(0.0, 0.0, -10.0), thrust_of_hover=1.0)
    steep = dataclasses.replace(fly, tilt_rad=math.radians(55.0))
    flipped = dataclasses.replace(fly, tilt_rad=math.radians(100.0))
    for t in (2.0, 2.5, 3.0):
        c.step(dataclasses.replace(steep, time_s=t))
    c.step(dataclasses.replace(flipped, time_s=3.1))
    c.step(dataclasses.replace(fly, time_s=3.3))  # back within the limit: the timer starts over
    c.step(dataclasses.replace(flipped, time_s=3.4))
    assert c.armed
    out = c.step(dataclasses.replace(flipped, time_s=3.72))
    assert not c.armed and "attitude failure: tilt 100° for 0.3 s, flight terminated (motors off)" in texts(out)
    assert out.failsafe == "attitude failure"


def test_the_failure_detector_can_be_turned_off_and_never_acts_on_the_ground():
    off = commander(M.AUTO_LOITER, fail_tilt_deg=0.0)
    airborne(off)
    on_ground = commander(M.STABILIZED)
    assert on_ground.arm().accepted
    for t in (2.0, 2.5, 3.0, 3.5):
        flipped = dataclasses.replace(READY, time_s=t, position_ned_m=(0.0, 0.0, -10.0), tilt_rad=math.radians(120))
        off.step(flipped)
        on_ground.step(dataclasses.replace(flipped, position_ned_m=(0.0, 0.0, 0.0)))
    assert off.armed and on_ground.armed
