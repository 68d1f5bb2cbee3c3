"""The sim's compiled sensor datagram is what pymavlink packs from the World's own readings and state."""
import math

import numpy as np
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


def _answer(time_usec: int, k: int) -> bytes:
    """An autopilot's HIL_ACTUATOR_CONTROLS for step k: varying motors, now and then a NaN or a tilt past ±1."""
    controls = [0.62 + 0.04 * math.sin(k / 9), 0.61, 0.61 + 0.03 * math.cos(k / 13), 0.3 * math.sin(k / 40)]
    if k % 97 == 3:
        controls[1] = math.nan
    if k % 89 == 5:
        controls[3] = 1.7
    return mav.MAVLink_hil_actuator_controls_message(time_usec, controls + [0.0] * 12, 0, 1).pack(
        mav.MAVLink(None, 1, 1))


def _inject(server: SimServer, k: int) -> None:
    """The faults both runs get at the same steps: a motor loss at once, a servo stuck from a later sim time
    (its own time inside a period: that period's faults are resolved in Python), a clear."""
    command = {150: (mav.FAILURE_UNIT_SYSTEM_MOTOR, mav.FAILURE_TYPE_WRONG, 2),
               220: (mav.FAILURE_UNIT_SYSTEM_SERVO, mav.FAILURE_TYPE_STUCK, 1),
               500: (mav.FAILURE_UNIT_SYSTEM_MOTOR, mav.FAILURE_TYPE_OK, 0)}.get(k)
    if k == 220:
        assert server.set_param("SIM_FLT_AT_S", 0.4813) is None
    if command:
        server.handle(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_INJECT_FAILURE, 0, *command, 0, 0, 0, 0))


@pytest.mark.parametrize("plant", ["free", "stand"])
def test_the_lockstep_step_in_the_answer_s_call_is_the_python_path_bit_for_bit(plant):
    """The lockstep loop steps the world and writes the next datagram in the answer's compiled call, with what
    the step needs besides the answer drawn while it waits; the Python path (read the answer, `World.step`,
    `_sensor_datagram`) must give the same datagrams, bytes and all, and the same world, faults included."""
    from sim.disturbances import Disturbance

    def server(texts: list) -> SimServer:
        world = World(load_profile("tri1").airframe, WorldConfig(
            plant=plant, noise=NOISE, seed=5, wind=WindSpec((2.0, -1.0, 0.0), gust_std_m_s=0.5)),
            disturbance=Disturbance(random_std=(0.2, 0.2, 0.1), seed=5))
        link = UdpLink(EndpointSpec("udpout", "127.0.0.1", peer.getsockname()[1]), 1, SIM_COMPONENT_ID)
        return SimServer(world, link, log=texts.append)

    import socket
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    python_texts, compiled_texts = [], []
    python, compiled = server(python_texts), server(compiled_texts)
    addr = ("127.0.0.1", peer.getsockname()[1])
    try:
        steps, highest = 700, 0.0
        for k in range(steps):
            expected = python._sensor_datagram()
            t_usec = compiled._send_step(ahead=k + 1 < steps)
            assert compiled._datagram_sent == expected, f"step {k}"
            for s in (python, compiled):
                _inject(s, k)
                if k % 61 == 7:  # a late answer to the step before: read, no step
                    data = _answer(t_usec - 2000, k - 1)
                    s._rx[:len(data)] = np.frombuffer(data, dtype=np.uint8)
                    assert s._take_answer(len(data), addr) and s.reply_time_usec == t_usec - 2000
                data = _answer(t_usec, k)
                s._rx[:len(data)] = np.frombuffer(data, dtype=np.uint8)
                assert s._take_answer(len(data), addr)
            python._apply_controls_and_step()
            assert compiled._await_step(t_usec)
            assert compiled.world.steps == python.world.steps == k + 1
            highest = min(highest, compiled.world.position_ned()[2])
        assert compiled.world.state.tolist() == python.world.state.tolist()
        assert compiled.world.servo_rad == python.world.servo_rad
        if plant == "free":
            assert highest < -0.05  # it took off (open loop, it tumbles later): not a vehicle at rest
        assert compiled.world.motor_force_n == python.world.motor_force_n
        assert compiled_texts == python_texts and len(python_texts) >= 4  # the faults (a landing), at the same steps
        # the compiled call really stepped: all steps but the last one and the period the servo fault starts in
        assert steps - 10 < compiled.compiled_steps < steps
        assert python.compiled_steps == 0
    finally:
        for s in (python, compiled):
            s.link.close()
        peer.close()
