"""The lockstep's compiled answer against the Python path it stands for: the same bytes, the same state.

tri-sim's SimServer and tri-autopilot's Autopilot in one process over real loopback sockets, taking turns as
the lockstep does (benchmarks/bench_link.py's harness): one pair answers through `answer_kernels`, the
other through `FlightStack.step`, on the same seeded world. Every answer, the attitude filter's state, the
law's state and the plant's state must agree bit for bit, and the compiled path must really have answered.
"""
import numpy as np
import pytest

from autopilot.control import load_profile
from autopilot.flight.modes import FlightMode
from autopilot.loop import Autopilot
from autopilot.mavio import SIM_COMPONENT_ID, EndpointSpec, SpinWait, UdpLink, mav
from autopilot.mavlink import telemetry
from sim.cli import DEFAULT_NOISE
from sim.link import SimServer
from sim.world import World, WorldConfig

SETTLE_STEPS = 600  # the attitude filter settles before the commander lets it arm


def _pair(controller: str, estimator: str, compiled: bool, airframe: str, plant: str):
    profile = load_profile(airframe)
    world = World(profile.airframe, WorldConfig(plant=plant, seed=3, noise=DEFAULT_NOISE))
    sim = SimServer(world, UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, SIM_COMPONENT_ID), log=lambda _t: None)
    ap = Autopilot(profile, UdpLink(EndpointSpec("udpout", "127.0.0.1", sim.link.local_address[1]), 1, 1), [],
                   controller=controller, estimator=estimator, log=lambda _t: None, compiled_answer=compiled)
    ap._hello_sim(mav.MAV_STATE_STANDBY)
    sim._poll(0.0)
    return sim, ap


def _step(sim: SimServer, ap: Autopilot) -> None:
    """One lockstep step, as the daemons' loops take it."""
    t_usec = int(round(sim.world.t_s * 1e6))
    sim.link.send_bytes(sim._sensor_datagram())
    ap._service_sockets(0.1)
    while sim.reply_time_usec != t_usec:
        sim._poll(0.1, sim._reply_wait)
    sim._apply_controls_and_step()


def _close(sim: SimServer, ap: Autopilot) -> None:
    sim.link.close()
    ap.sim.close()


def _fly(controller, estimator, compiled, airframe, plant, steps, before_arming=None):
    sim, ap = _pair(controller, estimator, compiled, airframe, plant)
    try:
        for _ in range(SETTLE_STEPS):
            _step(sim, ap)
        if before_arming is not None:
            before_arming(ap)
        assert ap.stack.commander.arm().accepted
        answers = []
        for _ in range(steps):
            _step(sim, ap)
            answers.append(ap.last_actuators)
        controller_state = {k: v for k, v in vars(ap.stack.controller).items() if isinstance(v, (tuple, float))}
        # what the GCS gets relayed from the datagram's other frames: the truth, the servo angle
        truth = telemetry.stream_messages(ap, mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)[0].pack(mav.MAVLink(None, 1, 1))
        return dict(answers=answers, eta=ap.stack.eta, omega=ap.stack.omega, output=ap.stack.output,
                    mahony=ap.stack.mahony.state_array.copy(), q=ap.stack.mahony.q, controller=controller_state,
                    plant=sim.world.state.copy(), compiled=ap.compiled_answers, steps=ap.stack._steps,
                    truth=truth, sim_tilt_deg=ap.sim_tilt_deg, position=ap.stack.position_estimator._buf.copy(),
                    position_ned=ap.stack.position_ned, velocity_ned=ap.stack.velocity_ned)
    finally:
        _close(sim, ap)


def _assert_same(python, compiled, steps):
    assert python["compiled"] == 0
    assert compiled["compiled"] == steps - 1  # the first armed step restarts the loops: the Python path's
    assert compiled["answers"] == python["answers"]
    assert compiled["sim_tilt_deg"] is not None
    for key in ("eta", "omega", "output", "q", "controller", "steps", "truth", "sim_tilt_deg", "position_ned",
                "velocity_ned"):
        assert compiled[key] == python[key], key
    assert np.array_equal(compiled["mahony"], python["mahony"])
    assert np.array_equal(compiled["position"], python["position"], equal_nan=True)  # the prediction in the call
    assert np.array_equal(compiled["plant"], python["plant"])


@pytest.mark.parametrize("controller, estimator, airframe, plant", [
    ("ftc", "mahony", "paper", "ideal"),
    ("ftc", "truth", "paper", "ideal"),
    ("smc", "mahony", "paper", "ideal"),
    ("ftc_wls", "mahony", "tri1", "stand"),
    ("ftc_relaxed", "truth", "tri1", "stand"),
])
def test_the_compiled_answer_is_the_python_step_bit_for_bit(controller, estimator, airframe, plant):
    def roll_step(ap):  # a 5° roll set-point: the law works
        ap.params.params["SP_ROLL_DEG"].put(5.0)

    steps = 400
    python = _fly(controller, estimator, False, airframe, plant, steps, roll_step)
    compiled = _fly(controller, estimator, True, airframe, plant, steps, roll_step)
    _assert_same(python, compiled, steps)
    assert max(abs(a[2] - a[3]) for a in compiled["answers"]) > 1e-3  # the law rolled: f1 ≠ f2


def test_the_compiled_answer_flies_the_position_loop_s_set_points_bit_for_bit():
    """Free flight in POSCTL: the set-points come from the position loop (the thrust direction the relaxed law
    reads), the attitude filter trusts the accelerometer less, GPS and baro frames ride along."""
    steps = 600
    runs = []
    for compiled in (False, True):
        sim, ap = _pair("ftc_relaxed", "mahony", compiled, "tri1", "free")
        try:
            for _ in range(SETTLE_STEPS):
                _step(sim, ap)
            for _ in range(3000):
                _step(sim, ap)
                if ap.stack.position_valid() and ap.stack.commander.set_mode(FlightMode.POSCTL).accepted:
                    break
            assert ap.stack.mode is FlightMode.POSCTL
            assert ap.stack.commander.arm().accepted
            answers = []
            for _ in range(steps):
                _step(sim, ap)
                answers.append(ap.last_actuators)
            runs.append(dict(answers=answers, plant=sim.world.state.copy(), compiled=ap.compiled_answers,
                             mahony=ap.stack.mahony.state_array.copy(), sp=ap.stack.attitude_setpoint))
        finally:
            _close(sim, ap)
    python, compiled = runs
    assert python["compiled"] == 0 and compiled["compiled"] >= steps - 2
    assert compiled["answers"] == python["answers"]
    assert compiled["sp"] == python["sp"]
    assert np.isfinite(compiled["sp"].body_z_ned).all()  # the position loop's thrust direction flew
    assert np.array_equal(compiled["mahony"], python["mahony"])
    assert np.array_equal(compiled["plant"], python["plant"])


def test_steps_the_compiled_answer_does_not_take_go_the_python_way():
    """A re-sent step gets the same answer again and no second step; a bad frame is the general parser's
    (counted, survived); a time jump (forward, or back from beyond the kernel's integers) resets the estimator
    and controller, as the Python path does."""
    sim, ap = _pair("ftc", "mahony", True, "paper", "ideal")
    try:
        for _ in range(SETTLE_STEPS):
            _step(sim, ap)
        assert ap.stack.commander.arm().accepted
        for _ in range(5):
            _step(sim, ap)
        answered, steps = ap.compiled_answers, ap.stack._steps
        datagram = sim._sensor_datagram()
        for _ in range(2):
            sim.link.send_bytes(datagram)
            ap._service_sockets(0.1)
        assert ap.compiled_answers == answered + 1 and ap.stack._steps == steps + 1  # the re-sent one: no step
        repeated = ap.last_actuators
        sim._poll(0.1)
        sim._apply_controls_and_step()

        bad = bytearray(sim._sensor_datagram())
        bad[20] ^= 0xFF  # inside HIL_SENSOR's payload: its checksum fails
        before = ap.sim.bad_datagrams
        sim.link.send_bytes(bytes(bad))
        ap._service_sockets(0.1)
        assert ap.sim.bad_datagrams == before + 1
        assert ap.compiled_answers == answered + 1 and ap.last_actuators == repeated

        sim.world.steps += 100  # the sim's clock jumps 0.2 s
        sim.world.t_s = sim.world.steps * sim.world.config.dt_s
        sim.link.send_bytes(sim._sensor_datagram())
        ap._service_sockets(0.1)
        assert ap.compiled_answers == answered + 1
        assert ap.sensor_time_usec == int(round(sim.world.t_s * 1e6))
        assert ap.stack._steps == 1  # the flight stack was reset, then took this step

        ap.sensor_time_usec = 2 ** 63  # a last time beyond the kernel's integers: the Python path, no crash
        sim.link.send_bytes(sim._sensor_datagram())
        ap._service_sockets(0.1)
        assert ap.compiled_answers == answered + 1 and ap.stack._steps == 1  # a jump back: reset, one step
        assert ap.sensor_time_usec == int(round(sim.world.t_s * 1e6))
    finally:
        _close(sim, ap)


def test_the_compiled_call_takes_the_sim_s_servo_angle_and_leaves_other_named_values_to_python():
    """The servo angle's NAMED_VALUE_FLOAT after the truth is read in the call (one step in ten: its Python
    decode had made those steps the lockstep's slowest); another name, or one that only starts with
    "sim_tilt", stays in the datagram for the Python path, which ignores it as before."""
    from autopilot.answer_kernels import A_HAS_NAMED
    from autopilot.fastlink import NAMED_VALUE_FLOAT

    sim, ap = _pair("ftc", "mahony", True, "paper", "ideal")
    try:
        for _ in range(SETTLE_STEPS):
            _step(sim, ap)
        assert ap.stack.commander.arm().accepted
        _step(sim, ap)  # the first armed step is the Python path's (every loop starts from rest)
        for name, value, taken in ((b"sim_tilt", 12.5, True), (b"touchdown", 0.8, False),
                                   (b"sim_tiltX", -3.0, False), (b"sim_tilt", -7.25, True)):
            while sim.world.steps % 10 in (4, 5):  # not on a step whose datagram brings the sim's own angle
                _step(sim, ap)
            answered, before = ap.compiled_answers, ap.sim_tilt_deg
            t_usec = int(round(sim.world.t_s * 1e6))
            datagram = sim._sensor_datagram()
            sim.link.send_bytes(datagram + sim.link.frame(NAMED_VALUE_FLOAT, (t_usec // 1000, name, value)))
            ap._service_sockets(0.1)
            assert ap.compiled_answers == answered + 1, name
            assert ap._sample[A_HAS_NAMED] == (1.0 if taken else 0.0), name
            assert ap.sim_tilt_deg == (value if taken else before), name
            while sim.reply_time_usec != t_usec:
                sim._poll(0.1, sim._reply_wait)
            sim._apply_controls_and_step()
    finally:
        _close(sim, ap)


def test_the_sims_gps_and_battery_taken_as_plain_fields_are_what_pymavlinks_messages_give():
    """HIL_GPS and BATTERY_STATUS go to their handlers as wire-order fields (`Autopilot._sim_hot`), not as
    message objects: the flight stack gets the same fix and reading either way."""
    sim, ap = _pair("ftc", "mahony", True, "paper", "ideal")
    try:
        gps = mav.MAVLink_hil_gps_message(123456789, 3, 473977123, 85455321, 488250, 80, 120, 150, 123, -45, 7, 9000,
                                          11)
        battery = mav.MAVLink_battery_status_message(0, 1, 1, 2500, [4100, 4090, 4080] + [65535] * 7, 1234, 321, -1,
                                                     87)
        data = gps.pack(mav.MAVLink(None, 1, SIM_COMPONENT_ID)) + battery.pack(mav.MAVLink(None, 1, SIM_COMPONENT_ID))
        assert list(ap.sim.messages(data, ("127.0.0.1", 9), ap._sim_hot)) == []  # both taken by their handlers
        hot = (ap.stack.gps, ap.stack.battery)
        assert hot[0].point.lat_deg == pytest.approx(47.3977123) and hot[0].velocity_ned_m_s == (1.23, -0.45, 0.07)
        assert hot[1].voltage_v == pytest.approx(12.27) and hot[1].remaining_pct == 87
        for msg in mav.MAVLink(None).parse_buffer(data):  # the same through pymavlink's message objects
            ap._on_sim_message(msg)
        assert (ap.stack.gps, ap.stack.battery) == hot
    finally:
        _close(sim, ap)


def test_a_switch_to_the_truth_estimator_in_flight_takes_the_truth_the_compiled_steps_kept():
    """Flying Mahony, the compiled answer keeps the sim's truth without giving it to the flight stack; when EST_MODE
    switches to the truth, its next step must see the latest truth, as the Python path (which takes it every step)."""
    runs = {}
    for compiled in (False, True):
        sim, ap = _pair("ftc", "mahony", compiled, "paper", "ideal")
        try:
            for _ in range(SETTLE_STEPS):
                _step(sim, ap)
            assert ap.stack.commander.arm().accepted
            answers = []
            for i in range(300):
                if i == 150:
                    ap.params.params["EST_MODE"].put(0.0)  # as a PARAM_SET does (its GCS poll drops the inputs)
                    ap._next_inputs = None
                _step(sim, ap)
                answers.append(ap.last_actuators)
            runs[compiled] = dict(answers=answers, eta=ap.stack.eta, q=ap.stack.truth.q, compiled=ap.compiled_answers)
        finally:
            _close(sim, ap)
    assert runs[True]["compiled"] >= 290 and runs[False]["compiled"] == 0
    assert runs[True]["answers"] == runs[False]["answers"]
    assert runs[True]["eta"] == runs[False]["eta"] and runs[True]["q"] == runs[False]["q"]


def test_waiting_in_the_sim_links_read_the_lockstep_still_answers_its_ground_station(monkeypatch):
    """At --spin-us 0 the autopilot waits for the sim's next datagram in the read itself (`UdpLink.recv_first`
    with `block`, no select): a datagram that comes during the wait is answered by the compiled call, and with
    the sim silent the wait ends and the ground station's request is served in the same call."""
    import select
    import socket
    import threading

    profile = load_profile("paper")
    world = World(profile.airframe, WorldConfig(plant="ideal", seed=3, noise=DEFAULT_NOISE))
    sim = SimServer(world, UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, SIM_COMPONENT_ID), log=lambda _t: None)
    gcs_link = UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, 1)
    ap = Autopilot(profile, UdpLink(EndpointSpec("udpout", "127.0.0.1", sim.link.local_address[1]), 1, 1),
                   [gcs_link], log=lambda _t: None, spin_s=0.0)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.settimeout(1.0)
    try:
        ap._hello_sim(mav.MAV_STATE_STANDBY)
        sim._poll(0.0)
        for _ in range(SETTLE_STEPS):
            _step(sim, ap)
        assert ap.stack.commander.arm().accepted
        _step(sim, ap)  # the first armed step is the Python path's
        answered, t_usec = ap.compiled_answers, int(round(sim.world.t_s * 1e6))
        sender = threading.Timer(0.002, sim.link.send_bytes, (sim._sensor_datagram(),))
        selects, real = [], select.select
        monkeypatch.setattr(select, "select", lambda r, w, x, t: selects.append(t) or real(r, w, x, t))
        sender.start()  # sent while the autopilot waits
        ap._service_sockets(0.02, ap._lockstep_wait)
        sender.join()
        assert ap.compiled_answers == answered + 1 and ap.sensor_time_usec == t_usec
        assert selects == []
        request = mav.MAVLink_param_request_read_message(1, 1, b"SP_ROLL_DEG", -1).pack(mav.MAVLink(None, 255, 190))
        gcs.sendto(request, gcs_link.local_address)
        ap._service_sockets(0.02, ap._lockstep_wait)  # the sim says nothing: the wait ends, the GCS is read
        assert selects == [0.0]
        replies = mav.MAVLink(None).parse_buffer(gcs.recv(4096)) or []
        assert [(m.get_type(), m.param_id) for m in replies] == [("PARAM_VALUE", "SP_ROLL_DEG")]
        sim._reply_wait = SpinWait(0.0)  # and the sim waits for the answer in its read too
        sim._poll(0.0)
        t_usec = int(round(sim.world.t_s * 1e6))
        sim.link.send_bytes(sim._sensor_datagram())
        answering = threading.Timer(0.002, ap._service_sockets, (0.02, ap._lockstep_wait))
        selects.clear()
        answering.start()
        sim._poll(0.1, sim._reply_wait)
        answering.join()
        assert sim.reply_time_usec == t_usec and selects == []
    finally:
        _close(sim, ap)
        gcs_link.close()
        gcs.close()
