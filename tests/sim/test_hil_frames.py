"""The sim's compiled sensor datagram is what pymavlink packs from the World's own readings and state."""
import math

import pytest

from autopilot.control import load_profile
from autopilot.geo import geodetic_from_ned
from autopilot.mavio import SIM_COMPONENT_ID, EndpointSpec, UdpLink, clamp_int16, mav
from sim.link import SimServer
from sim.sensors import FIELDS_BARO, FIELDS_IMU_MAG, SensorNoise
from sim.wind import WindSpec
from sim.world import World, WorldConfig

NOISE = SensorNoise(gyro_rad_s=0.01, accel_m_s2=0.2, mag_gauss=0.01, gyro_bias_rad_s=(0.01, -0.02, 0.005),
                    baro_hpa=0.012, baro_temperature_c=0.1)


def _world(plant: str, noise: SensorNoise) -> World:
    return World(load_profile("tri1").airframe, WorldConfig(plant=plant, noise=noise, seed=3,
                                                            wind=WindSpec((2.0, -1.0, 0.0), gust_std_m_s=0.5)))


def _reference(world: World, seq: int) -> bytes:
    """HIL_SENSOR + HIL_STATE_QUATERNION as pymavlink packs them from the World's Python accessors."""
    link = mav.MAVLink(None, srcSystem=1, srcComponent=SIM_COMPONENT_ID)
    link.seq = seq
    r = world.read_sensors()
    baro, fresh = world.read_baro()
    truth = geodetic_from_ned(world.position_ned(), world.config.home)
    vn, ve, vd = world.velocity_ned()
    sensor = mav.MAVLink_hil_sensor_message(r.time_usec, *r.accel, *r.gyro, *r.mag, baro.pressure_hpa, 0.0,
                                            baro.pressure_alt_m, baro.temperature_c,
                                            FIELDS_IMU_MAG | (FIELDS_BARO if fresh else 0), 0)
    state = mav.MAVLink_hil_state_quaternion_message(
        r.time_usec, world.quaternion(), *world.omega(), int(round(truth.lat_deg * 1e7)),
        int(round(truth.lon_deg * 1e7)), int(round(truth.alt_m * 1000)), clamp_int16(vn * 100), clamp_int16(ve * 100),
        clamp_int16(vd * 100), 0, 0, 0, 0, 0)
    data = sensor.pack(link)
    link.seq = (seq + 1) % 256  # pymavlink's send counts, its pack does not
    return data + state.pack(link)


@pytest.mark.parametrize("plant,delay", [("free", 0), ("stand", 0), ("ideal", 0), ("free", 3)])
def test_sensor_datagram_is_pymavlink_s_packing_of_the_world(plant, delay):
    noise = SensorNoise(**{**vars(NOISE), "delay_steps": delay})
    compiled, reference = _world(plant, noise), _world(plant, noise)
    server = SimServer(compiled, UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, SIM_COMPONENT_ID),
                       log=lambda _text: None)
    try:
        for k in range(400):  # climbing, tilting, some steps with GPS, battery or servo frames after the two
            seq = server.link.mav.seq
            datagram = server._sensor_datagram()
            expected = _reference(reference, seq)
            assert datagram[:len(expected)] == expected, f"step {k}"
            assert server.link.mav.seq == (seq + len(mav.MAVLink(None).parse_buffer(datagram))) % 256  # one a frame
            forces, tilt = (9.0 + 0.5 * math.sin(k / 20), 9.0, 9.5), 0.1 * math.sin(k / 50)
            for world in (compiled, reference):
                world.step(forces, tilt)
        assert compiled.velocity_ned() == reference.velocity_ned()
        if plant == "free":
            assert compiled.position_ned()[2] < -0.05  # it flew: positions and velocities were not all zero
    finally:
        server.link.close()


def test_a_diverged_state_gives_nan_floats_and_zero_integers_instead_of_killing_the_sim():
    world = _world("free", SensorNoise())
    server = SimServer(world, UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, SIM_COMPONENT_ID),
                       log=lambda _text: None)
    try:
        world.state[:] = math.nan
        sensor, state = mav.MAVLink(None).parse_buffer(server._sensor_datagram())[:2]
        assert state.get_type() == "HIL_STATE_QUATERNION" and math.isnan(state.attitude_quaternion[0])
        assert (state.lat, state.lon, state.alt, state.vx, state.vy, state.vz) == (0, 0, 0, 0, 0, 0)
        assert sensor.get_type() == "HIL_SENSOR" and math.isnan(sensor.xgyro)
    finally:
        server.link.close()
