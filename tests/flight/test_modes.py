import math

import pytest

from autopilot.flight.modes import (MAV_MODE_PROPERTY_NOT_USER_SELECTABLE, FlightMode, available_modes, base_mode,
                                    decode_custom_mode, decode_do_set_mode, decode_set_mode, decode_standard_mode,
                                    mode_text, standard_mode)
from autopilot.mavio import mav


@pytest.mark.parametrize("mode", list(FlightMode))
def test_custom_mode_round_trip(mode):
    assert int(mode) == mode.main_mode << 16 | mode.sub_mode << 24
    assert decode_custom_mode(int(mode)).mode is mode
    assert decode_set_mode(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode)).mode is mode
    assert decode_do_set_mode(1, mode.main_mode, mode.sub_mode).mode is mode


def test_px4_numbers():
    assert int(FlightMode.AUTO_MISSION) == 0x04040000
    assert int(FlightMode.AUTO_LOITER) == 0x03040000
    assert int(FlightMode.POSCTL) == 0x00030000
    assert int(FlightMode.STABILIZED) == 7 << 16


@pytest.mark.parametrize("p1,p2,p3,mode", [
    (129, 4, 5, FlightMode.AUTO_RTL),  # MAVSDK return_to_launch, armed
    (1, 4, 5, FlightMode.AUTO_RTL),  # disarmed
    (129, 4, 3, FlightMode.AUTO_LOITER),  # hold / pause_mission
    (129, 4, 4, FlightMode.AUTO_MISSION),  # start_mission
    (1, 4, 0, FlightMode.AUTO_MISSION),  # AUTO without sub mode, as PX4 reads it
    (1, 6, 0, FlightMode.OFFBOARD),
])
def test_mavsdk_do_set_mode_numbers(p1, p2, p3, mode):
    assert decode_do_set_mode(p1, p2, p3).mode is mode


def test_pymavlink_arducopter_auto_is_position_and_the_text_says_so():
    decoded = decode_do_set_mode(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, 0)  # conn.set_mode('AUTO')
    assert decoded.mode is FlightMode.POSCTL
    assert mode_text(decoded.mode) == "mode: Position"


@pytest.mark.parametrize("args,result", [
    ((0, 4, 4), mav.MAV_RESULT_UNSUPPORTED),  # no CUSTOM_MODE_ENABLED
    ((1, 9, 0), mav.MAV_RESULT_UNSUPPORTED),  # unknown main mode
    ((1, 5, 0), mav.MAV_RESULT_UNSUPPORTED),  # ACRO is not offered
    ((1, 4, 9), mav.MAV_RESULT_UNSUPPORTED),  # unknown AUTO sub mode
    ((1, 2.5, 0), mav.MAV_RESULT_DENIED),
    ((math.nan, 4, 4), mav.MAV_RESULT_DENIED),
])
def test_bad_do_set_mode(args, result):
    decoded = decode_do_set_mode(*args)
    assert decoded.mode is None and decoded.result == result and decoded.reason


def test_base_mode_bits():
    armed = base_mode(FlightMode.AUTO_MISSION, True)
    assert armed & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and armed & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert armed & mav.MAV_MODE_FLAG_AUTO_ENABLED
    assert not base_mode(FlightMode.STABILIZED, False) & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert not base_mode(FlightMode.STABILIZED, False) & mav.MAV_MODE_FLAG_AUTO_ENABLED


def test_standard_modes():
    assert standard_mode(FlightMode.AUTO_RTL) == mav.MAV_STANDARD_MODE_SAFE_RECOVERY
    assert standard_mode(FlightMode.POSCTL) == mav.MAV_STANDARD_MODE_POSITION_HOLD
    assert standard_mode(FlightMode.OFFBOARD) == mav.MAV_STANDARD_MODE_NON_STANDARD
    assert decode_standard_mode(mav.MAV_STANDARD_MODE_MISSION).mode is FlightMode.AUTO_MISSION
    assert decode_standard_mode(mav.MAV_STANDARD_MODE_ORBIT).mode is None
    modes = available_modes()
    assert [m.index for m in modes] == list(range(1, len(FlightMode) + 1))
    assert len({m.standard_mode for m in modes if m.standard_mode}) == len([m for m in modes if m.standard_mode])
    ready = next(m for m in modes if m.custom_mode == FlightMode.AUTO_READY)
    assert ready.properties == MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
    assert next(m for m in modes if m.custom_mode == FlightMode.AUTO_MISSION).name == "Mission"
