"""The thin module that wires the sim link -> flight stack (`flight_stack.py`) -> actuators, and the GCS server.

Lockstep: one control step per HIL_SENSOR, answered with HIL_ACTUATOR_CONTROLS echoing its
time. Real time: a 500 Hz timer steps the controller on the latest sensor sample.
Failsafe: no sensor packet for FS_TIMEOUT_MS -> motors idle, STATUSTEXT, SYS_STATUS health.
"""
from __future__ import annotations

import gc
import math
import os
import select
import time

import numpy as np

from .answer_kernels import (A_CONTROLS, A_DT, A_HAS_NAMED, A_HAS_TRUTH, A_NAMED, A_REST, A_SIZE, A_TIME_USEC,
                             A_TRUTH, ANSWER_BYTES, BARO_ALT_FRESH, LOCKSTEP_FLAG, message_ids, wire_of)
from .control import CONTROLLERS, AttitudeSetpoint
from .control.model import quat_to_euler
from .control.profiles import Profile
from .daemon import DEFAULT_SPIN_US
from .estimator import ESTIMATORS
from .fastlink import (BATTERY_STATUS, HIL_ACTUATOR_CONTROLS, HIL_GPS, HIL_SENSOR, HIL_STATE_QUATERNION,
                       NAMED_VALUE_FLOAT)
from .flight.modes import FlightMode
from .flight_stack import BatteryReading, FlightStack, GpsFix
from .geo import GeoPoint
from .mavio import BLOCKING_READ_S, SIM_COMPONENT_ID, SIM_TILT, SpinWait, UdpLink, mav
from .mavlink import GcsServer
from .params import Settings
from .storage import Storage, apply_params, changed_params, param_values, preflight_storage, restore_missions

DT_S = 0.002  # 500 Hz
MAX_DT_S = 10 * DT_S  # a longer gap between sensor samples is a jump: estimator and controller reset
MAX_STEP_USEC = MAX_DT_S * 1e6
UNUSED_CONTROLS = (0.0,) * 12  # HIL_ACTUATOR_CONTROLS.controls[4:]
REALTIME_SPIN_S = 0.0004  # real time: busy-wait this long before each 2 ms deadline
READS_WITHOUT_SELECT = 8  # lockstep: sim datagrams read straight, before a select looks at every socket again
WALL_TICK_S = 0.005  # the wall-clock timers' grain: 1 Hz heartbeat, retries after 0.5 s and more, FS_TIMEOUT_MS
# where the sim's 10 Hz messages' fields are among their wire-order values (`Layout.unpack`)
_GPS_AT = tuple(HIL_GPS.at(name) for name in ("time_usec", "lat", "lon", "alt", "eph", "epv", "vn", "ve", "vd",
                                               "fix_type", "satellites_visible"))
_CELLS_AT, _CURRENT_AT, _REMAINING_AT, _CONSUMED_AT = (BATTERY_STATUS.at(name) for name in (
    "voltages", "current_battery", "battery_remaining", "current_consumed"))


class LoopStats:
    """Real-time loop periods, for `--stats-json` (benchmarks/bench_realtime.py)."""

    def __init__(self):
        self.periods_us: list[float] = []
        self.missed = 0
        self._last = None

    def tick(self, now_s: float) -> None:
        if self._last is not None:
            self.periods_us.append((now_s - self._last) * 1e6)
        self._last = now_s

    def summary(self) -> dict:
        p = sorted(self.periods_us) or [0.0]
        pick = lambda q: p[min(len(p) - 1, int(q * len(p)))]  # noqa: E731
        worst = max(range(len(self.periods_us)), key=self.periods_us.__getitem__) if self.periods_us else 0
        period_us = DT_S * 1e6
        return {"ticks": len(self.periods_us), "worst_at_tick": worst,
                "period_us_p50": pick(0.5), "period_us_p99": pick(0.99), "period_us_max": p[-1],
                "jitter_us_p99": max(abs(pick(0.99) - period_us), abs(pick(0.01) - period_us)),
                "missed_deadlines": self.missed}


class Autopilot:
    sysid, compid = 1, mav.MAV_COMP_ID_AUTOPILOT1

    def __init__(self, profile: Profile, sim_link: UdpLink, gcs_links: list[UdpLink], controller: str = "ftc",
                 lockstep: bool = True, estimator: str = "mahony", signing_key: bytes | None = None, log=print,
                 spin_s: float = DEFAULT_SPIN_US * 1e-6, storage: Storage | None = None, batched_gcs=(),
                 compiled_answer: bool = True):
        self.profile = profile
        self.settings = Settings(controller=CONTROLLERS.index(controller),
                                 estimator=ESTIMATORS.index(estimator),
                                 hover_thrust_n=round(profile.airframe.hover_thrust_n, 3))
        self.stack = FlightStack(profile, self.settings)
        self.params = self.stack.make_registry()
        self.params.guards["CTL_MODE"] = lambda v: "disarm first to switch controllers" if self.armed else None
        self.sim = sim_link
        self.lockstep = lockstep
        # lockstep: poll spin_s for the next sensor packet before blocking
        self._lockstep_wait, self._plain_wait = SpinWait(spin_s), SpinWait()
        self.log = log
        self.server = GcsServer(self, gcs_links, signing_key, batched_gcs)
        self._socks = [sim_link.sock] + [link.sock for link in gcs_links]  # what the loop waits on
        self.storage = storage
        self.param_defaults = param_values(self.params)
        self.storage_warnings: list[str] = []
        if storage is not None:  # what a previous run stored, through the same checks as a PARAM_SET
            self.storage_warnings += apply_params(self.params, storage.load_params())
            self.storage_warnings += restore_missions(self.stack.commander.store, storage.load_missions())
            self.storage_warnings += storage.take_warnings()
        self.failsafe = False
        self.failsafe_count = 0
        self.load_permille = 0.0
        self.running = True
        self.stats = LoopStats()
        self.sensor_time_usec: int | None = None
        self.last_sensor_wall_s = None
        self.last_actuators = None
        self.truth_fields = None  # the last HIL_STATE_QUATERNION's fields (wire order), relayed to GCSs for logging
        self._truth_unread = False  # truth_fields not yet given to the flight stack (`_keep_truth`)
        self._truth_point = None  # its (lat, lon, alt) and the GeoPoint made of them
        # the 2 ms step's messages go to their handlers as plain fields (`UdpLink.recv`)
        self._sim_hot = {HIL_SENSOR.id: (HIL_SENSOR, self._on_sensor),
                         HIL_STATE_QUATERNION.id: (HIL_STATE_QUATERNION, self._on_truth),
                         NAMED_VALUE_FLOAT.id: (NAMED_VALUE_FLOAT, self._on_named_value),
                         HIL_GPS.id: (HIL_GPS, self._on_gps), BATTERY_STATUS.id: (BATTERY_STATUS, self._on_battery)}
        self.sim_tilt_deg = None
        # the lockstep's compiled answer (`_answer_compiled`): its buffers, made once
        self._compiled_answer = compiled_answer
        self._reads_unselected = 0  # lockstep datagrams read without a select since the last one (`_service_sockets`)
        self.compiled_answers = 0  # steps the compiled call answered (the others took the Python path)
        self._rx = np.zeros(65535, dtype=np.uint8)
        self._tx = np.zeros(ANSWER_BYTES, dtype=np.uint8)
        self._sample = np.zeros(A_SIZE)
        self._answer_ids = message_ids(sim_link.mav.srcSystem, sim_link.mav.srcComponent)
        self._sim_tilt_name = np.frombuffer(SIM_TILT, dtype=np.uint8).copy()
        # the next step's `FlightStack.answer_inputs`, made after this step's work while the sim steps; dropped
        # (made again on the answer's path) when anything else ran in between: a GCS message, a timer
        self._next_inputs = None
        self._answer_scale = (float(profile.airframe.f_max_n), math.radians(profile.airframe.tilt_max_deg))
        self._realtime_clock_s = 0.0
        self._sim_params_total = None
        self._relayed_sets: set[str] = set()  # the sim's parameters a PARAM_SET was relayed for, until it answers

    # --- control ------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.stack.armed

    @property
    def output(self):
        return self.stack.output

    def control_step(self, dt_s: float) -> list[float]:
        """The flight stack's attitude step on the latest sample: the HIL_ACTUATOR_CONTROLS.controls it implies.
        The outer loops run after the answer is sent (`after_answer`)."""
        return self.controls_of(self.stack.step(dt_s))

    def controls_of(self, out) -> list[float]:
        """HIL_ACTUATOR_CONTROLS.controls of a step's output: the forces over f_max and the tilt over its range,
        each within ±1 (`answer_kernels._answer` writes the same); zeros for none or a non-finite one."""
        controls = [0.0] * 16
        if out is not None and not self.failsafe and out.finite:
            af = self.profile.airframe
            for i in range(3):
                controls[i] = max(-1.0, min(1.0, out.forces_n[i] / af.f_max_n))
            controls[3] = max(-1.0, min(1.0, out.tilt_cmd_rad / math.radians(af.tilt_max_deg)))
        return controls

    def after_answer(self, dt_s: float, stream_time_s: float) -> None:
        """What the step's answer need not wait for: the outer loops, their events, the telemetry streams."""
        self.stack.step_outer(dt_s)
        self.server.flush_flight_events()
        self.server.stream_tick(stream_time_s)

    # --- sim link ---------------------------------------------------------------------------------
    def _on_sim_message(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HIL_SENSOR":
            self._on_sensor(HIL_SENSOR.wire_values(msg))
        elif kind == "HIL_STATE_QUATERNION":
            self._on_truth(HIL_STATE_QUATERNION.wire_values(msg))
        elif kind == "HIL_GPS":
            self._on_gps(HIL_GPS.wire_values(msg))
        elif kind == "BATTERY_STATUS":
            self._on_battery(BATTERY_STATUS.wire_values(msg))
        elif kind == "NAMED_VALUE_FLOAT":
            self._on_named_value(NAMED_VALUE_FLOAT.wire_values(msg))
        elif kind == "COMMAND_ACK":
            self.server.on_sim_ack(msg.command, msg.result)
        elif kind == "PARAM_VALUE":
            name = msg.param_id
            before = self.params.remote.get(name)  # None the first time the sim lists it
            self.params.remote[name] = msg.param_value
            self.params.remote_types[name] = msg.param_type
            self._sim_params_total = msg.param_count
            answered = name in self._relayed_sets
            self._relayed_sets.discard(name)
            # a relayed PARAM_SET's echo (accepted or not), or a value the sim changed itself, goes to every GCS; a
            # list the sim sent again (asked twice at start-up) does not: a GCS waiting for its set's echo would
            # take the old value for a refusal
            if before is not None and (answered or msg.param_value != before):
                self.server.broadcast_param(name)
        elif kind == "STATUSTEXT":
            self.server.send_all(msg)

    def _on_gps(self, f: tuple) -> None:
        """HIL_GPS's fields in wire order (`_GPS_AT`)."""
        time_usec, lat, lon, alt, eph, epv, vn, ve, vd, fix_type, satellites = (f[i] for i in _GPS_AT)
        self.stack.on_gps(GpsFix(time_usec * 1e-6, GeoPoint(lat * 1e-7, lon * 1e-7, alt * 1e-3),
                                 (vn * 0.01, ve * 0.01, vd * 0.01), eph * 0.01, epv * 0.01, fix_type, satellites))

    def _on_battery(self, f: tuple) -> None:
        """BATTERY_STATUS's fields in wire order: the pack's voltage from its cells, the current, the charge."""
        volts = f[_CELLS_AT:_CELLS_AT + 10]
        self.stack.on_battery(BatteryReading(sum(v for v in volts if v != 65535) * 1e-3, f[_CURRENT_AT] * 0.01,
                                             f[_REMAINING_AT], f[_CONSUMED_AT]))

    def _on_named_value(self, fields: tuple) -> None:
        """NAMED_VALUE_FLOAT's fields in wire order (time_boot_ms, value, name): the sim's servo angle."""
        if fields[2].split(b"\x00", 1)[0] == SIM_TILT:
            self.sim_tilt_deg = fields[1]

    def _on_truth(self, fields: tuple) -> None:
        """HIL_STATE_QUATERNION's fields in wire order: the truth estimator's attitude and position."""
        _, q0, q1, q2, q3, p, q, r, lat, lon, alt, vx, vy, vz = fields[:14]
        if self._truth_point is None or self._truth_point[0] != (lat, lon, alt):  # the stand never moves
            self._truth_point = (lat, lon, alt), GeoPoint(lat * 1e-7, lon * 1e-7, alt * 1e-3)
        self.stack.on_truth((q0, q1, q2, q3), (p, q, r), self._truth_point[1], (vx * 0.01, vy * 0.01, vz * 0.01))
        self.truth_fields, self._truth_unread = fields, False

    def _keep_truth(self, fields) -> None:
        """The truth after a compiled answer: given to the flight stack at once when the truth estimator flies,
        else only kept, for the GCS relay and for `_catch_up_truth` (the attitude filter never reads it, and
        taking it in cost a few µs a step)."""
        if self.settings.estimator == 0:
            self._on_truth(fields)
        else:
            self.truth_fields, self._truth_unread = fields, True

    def _catch_up_truth(self) -> None:
        """The truth `_keep_truth` kept, given to the flight stack before a step once the truth estimator flies
        (EST_MODE changed since)."""
        if self._truth_unread and self.settings.estimator == 0:
            self._on_truth(self.truth_fields)

    def _on_sensor(self, fields: tuple) -> None:
        """HIL_SENSOR's fields in wire order: in lockstep, the control step and its answer."""
        (t, xacc, yacc, zacc, xgyro, ygyro, zgyro, xmag, ymag, zmag, _abs_pressure, _diff_pressure, pressure_alt,
         _temperature, fields_updated, _id) = fields
        now = time.monotonic()
        self._catch_up_truth()
        if self.failsafe:
            self.failsafe = False
            self.stack.set_sensors_ok(True)
            self.server.flush_flight_events()
            self.server.statustext("sim link restored", mav.MAV_SEVERITY_NOTICE)
            self.log("sim link restored")
        previous = self.sensor_time_usec
        self.last_sensor_wall_s = now
        if previous is not None and t == previous and self.lockstep:
            if self.last_actuators is not None:
                self.sim.send_fast(HIL_ACTUATOR_CONTROLS, self.last_actuators)  # the sim re-sent this step:
                # the same answer, no second step
            return
        if previous is not None and (t < previous or t - previous > MAX_STEP_USEC):
            self.stack.reset()
            self.server.statustext("sim time jumped: estimator and controller reset", mav.MAV_SEVERITY_NOTICE)
        self.sensor_time_usec = t
        baro = pressure_alt if fields_updated & BARO_ALT_FRESH else math.nan
        self.stack.on_sensors(t * 1e-6, (xgyro, ygyro, zgyro), (xacc, yacc, zacc), (xmag, ymag, zmag), baro)
        if not self.lockstep:
            return
        dt = DT_S if previous is None or t <= previous else min((t - previous) * 1e-6, MAX_DT_S)
        started = time.perf_counter()
        controls = self.control_step(dt)
        self.last_actuators = (t, LOCKSTEP_FLAG, *controls, 0)  # HIL_ACTUATOR_CONTROLS in wire order
        self.sim.send_fast(HIL_ACTUATOR_CONTROLS, self.last_actuators)
        self.after_answer(dt, t * 1e-6)
        self.load_permille = 0.99 * self.load_permille + 0.01 * (time.perf_counter() - started) / DT_S * 1000

    def _answer_compiled(self, size: int, addr) -> bool:
        """The lockstep step of the datagram in `_rx` in one compiled call (`answer_kernels`), when it is an
        ordinary next step the flight stack can run there: the answer goes out first, then the step is kept
        as `_on_sensor` keeps it, the outer loops run, and the datagram's other frames are taken in order.
        False (nothing done) for anything else: the caller takes the datagram's Python path."""
        self._catch_up_truth()
        inputs, self._next_inputs = self._next_inputs or self.stack.answer_inputs(), None
        if inputs is None:
            return False
        kernel, estimate, law_args = inputs
        link = self.sim
        now = time.monotonic()
        started = time.perf_counter()
        try:
            size_out, result = kernel.call(
                wire_of(self._rx, size, self._tx, self._answer_ids, link.mav.seq, self._sim_tilt_name),
                (self.sensor_time_usec, MAX_STEP_USEC, MAX_DT_S, *estimate), self._answer_scale, self._sample,
                *law_args)
        except (TypeError, OverflowError):  # an argument the kernel's types cannot take: the Python path
            return False
        if not size_out:
            return False
        truth, named = self._sample.item(A_HAS_TRUTH) > 0.0, self._sample.item(A_HAS_NAMED) > 0.0  # Python bools:
        link.heard(addr, 1 + truth + named)  # numpy's scalars cost µs each; the sender known first, as in Python
        link.take_seq(1)
        link.send_bytes(self._tx[:size_out])
        self.compiled_answers += 1
        sample = self._sample.tolist()
        self.stack.take_answer(sample, result)
        t, dt = int(sample[A_TIME_USEC]), sample[A_DT]
        self.last_sensor_wall_s = now
        self.sensor_time_usec = t
        self.last_actuators = (t, LOCKSTEP_FLAG, *sample[A_CONTROLS:A_CONTROLS + 4], *UNUSED_CONTROLS, 0)
        self.after_answer(dt, t * 1e-6)
        self.load_permille = 0.99 * self.load_permille + 0.01 * (time.perf_counter() - started) / DT_S * 1000
        # then the datagram's other frames, in order: the truth the call read, anything after it
        if truth:
            self._keep_truth(sample[A_TRUTH:])
        if named:
            self.sim_tilt_deg = sample[A_NAMED]
        rest = int(sample[A_REST])
        if rest < size:
            for msg in link.messages(self._rx[rest:size].tobytes(), addr, self._sim_hot):
                self._on_sim_message(msg)
        self._next_inputs = self.stack.answer_inputs()
        return True

    def relay_command(self, msg, command: int, p: tuple) -> bool:
        if self.sim.peer is None:
            return False
        self.sim.send(mav.MAVLink_command_long_message(1, SIM_COMPONENT_ID, command, 0, *p))
        return True

    def relay_param_set(self, name: str, value: float, ptype: int) -> None:
        self._relayed_sets.add(name)
        self.sim.send(mav.MAVLink_param_set_message(1, SIM_COMPONENT_ID, name.encode(), value, ptype))

    # --- GCS-facing state -----------------------------------------------------------------------
    def on_missions_changed(self) -> None:
        """A mission, fence or rally list was accepted or cleared: stored at once (atomically)."""
        if self.storage is not None:
            self.storage.save_missions(self.stack.commander.store.items)
            self._report_storage()

    def on_param_changed(self, name: str) -> None:
        if name == "EST_MODE":
            self.stack.mahony.reset()
        if self.storage is not None:
            self.storage.save_params(changed_params(self.params, self.param_defaults))
            self._report_storage()

    def preflight_storage(self, action: int) -> int:
        """MAV_CMD_PREFLIGHT_STORAGE param1: 0 read back, 1 write now, 2 reset to defaults (disarmed only)."""
        if self.storage is None:
            self.server.statustext("no storage (--storage) for this autopilot", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_DENIED
        if self.armed:
            self.server.statustext("preflight storage: disarm first", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_DENIED
        try:
            warnings = preflight_storage(action, self.storage, self.params, self.param_defaults)
        except ValueError as exc:
            self.server.statustext(str(exc), mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_UNSUPPORTED
        for text in warnings:
            self.server.statustext(text, mav.MAV_SEVERITY_WARNING)
        for name in self.params.names():
            self.server.broadcast_param(name)
        return mav.MAV_RESULT_ACCEPTED

    def _report_storage(self) -> None:
        for text in self.storage.take_warnings():
            self.server.statustext(text, mav.MAV_SEVERITY_WARNING)

    def set_attitude_target(self, msg) -> None:
        """SET_ATTITUDE_TARGET: in OFFBOARD the attitude set-point itself; otherwise it writes the SP_*
        parameters (STABILIZED's set-point), one source of truth for the set-point."""
        q = msg.q
        if not all(math.isfinite(c) for c in q) or not math.isfinite(msg.thrust):
            self.server.statustext("SET_ATTITUDE_TARGET with NaN ignored", mav.MAV_SEVERITY_WARNING)
            return
        norm = math.sqrt(sum(c * c for c in q))
        use_attitude = not msg.type_mask & mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE and norm > 1e-6
        use_thrust = not msg.type_mask & mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
        full_thrust_n = 3 * self.profile.airframe.f_max_n
        if self.stack.mode is FlightMode.OFFBOARD:
            if use_attitude:
                thrust = max(0.0, min(1.0, msg.thrust)) * full_thrust_n if use_thrust else self.settings.hover_thrust_n
                self.stack.offboard_attitude = AttitudeSetpoint(quat_to_euler(tuple(c / norm for c in q)),
                                                                thrust_n=thrust)
                self.stack.offboard_position = None
                self.stack.last_offboard_s = self.stack.time_s
            return
        if use_attitude:
            eta = quat_to_euler(tuple(c / norm for c in q))
            for i, name in enumerate(("SP_ROLL_DEG", "SP_PITCH_DEG", "SP_YAW_DEG")):
                p = self.params.params[name]
                p.put(max(p.lo, min(p.hi, math.degrees(eta[i]))))
        if use_thrust:
            self.settings.hover_thrust_n = max(0.0, min(1.0, msg.thrust)) * full_thrust_n

    def time_usec(self) -> int:
        return self.sensor_time_usec or 0

    # --- main loop --------------------------------------------------------------------------------
    def _hello_sim(self, state: int) -> None:
        """A heartbeat on the sim link, so the sim learns (or re-learns) where we are."""
        self.sim.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_TRICOPTER, mav.MAV_AUTOPILOT_GENERIC, 0, 0, state, 3))

    def fetch_sim_parameters(self, timeout_s: float = 2.0) -> None:
        """Ask the sim for its SIM_ parameters before serving GCSs, so param_count stays fixed. The sim starts
        beside us and may not listen yet: ask every 50 ms until it answers at all (a start waits on it), then
        give its list 0.3 s before asking again. After `timeout_s` the loop goes on asking every 0.5 s while the list
        is incomplete: on a busy machine the sim may start seconds after us."""
        deadline = time.monotonic() + timeout_s
        next_ask = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_ask:
                self._hello_sim(mav.MAV_STATE_BOOT)
                self._ask_sim_parameters()
                next_ask = time.monotonic() + (0.05 if self._sim_params_total is None else 0.3)
            select.select([self.sim.sock], [], [], 0.05)
            for msg in self.sim.recv():  # a lockstep sim that heard our hello steps at once: its first sensor
                self._on_sim_message(msg)  # datagram is answered here, or the sim would wait resend_s for it
            if self._sim_parameters_complete():
                return
        self.log("simulator did not list its parameters yet; SIM_* parameters come when it does")

    def _ask_sim_parameters(self) -> None:
        self.sim.send(mav.MAVLink_param_request_list_message(1, SIM_COMPONENT_ID))

    def _sim_parameters_complete(self) -> bool:
        return self._sim_params_total is not None and len(self.params.remote) >= self._sim_params_total

    def _check_failsafe(self, now_s: float) -> None:
        if self.failsafe or self.last_sensor_wall_s is None:
            return
        if now_s - self.last_sensor_wall_s > self.settings.failsafe_timeout_ms * 1e-3:
            self.failsafe = True
            self.failsafe_count += 1
            self.stack.set_sensors_ok(False)  # the commander says so, and refuses to arm until data is back
            self.server.flush_flight_events()
            self.log("failsafe: no sensor data, motors idle")
            if not self.lockstep:
                self.sim.send(mav.MAVLink_hil_actuator_controls_message(self.time_usec(), [0.0] * 16, 0, 0))

    def _service_sockets(self, timeout_s: float, waiter: SpinWait | None = None) -> None:
        if waiter is self._lockstep_wait and self._reads_unselected < READS_WITHOUT_SELECT \
                and self._compiled_answer_ready():
            # the next datagram is often there when a step's work ends: read it at once, else as it comes (the
            # spin), with no select between (the ground stations' sockets wait for the next select, at most
            # that many steps on)
            msgs = self._read_sim_first()
            if msgs is None:
                msgs, timeout_s = waiter.read(self._read_sim_first, timeout_s)
                if msgs is None and self.sim.blocks and timeout_s >= BLOCKING_READ_S:  # it spun (or would not):
                    msgs = self._read_sim_first(block=True)  # block in the read (`UdpLink`: one wake-up, no select)
                    timeout_s = 0.0 if msgs is None else timeout_s  # … then look at every socket at once
                waiter = self._plain_wait  # or block in the select
            if msgs is not None:
                self._reads_unselected += 1
                for msg in msgs:
                    self._on_sim_message(msg)
                return
        self._reads_unselected = 0
        readable = (waiter or self._plain_wait).wait(self._socks, max(0.0, timeout_s))
        if readable and self.sim.sock in readable and self._compiled_answer_ready():
            for msg in self._read_sim_first() or ():
                self._on_sim_message(msg)
        elif self.sim.sock in readable or not readable:
            self._next_inputs = None
            # one datagram when the select said so (the next select sees any more): no empty read per step
            for msg in self.sim.recv(1 if readable else 64, self._sim_hot):
                self._on_sim_message(msg)
        for i, g in enumerate(self.server.links):
            if g.link.sock in readable:
                self._next_inputs = None
                self.server.poll(i)

    def _compiled_answer_ready(self) -> bool:
        """Whether the sim's next datagram may go to the compiled answer (`_answer_compiled` decides the rest)."""
        return self._compiled_answer and self.lockstep and not self.failsafe and self.sensor_time_usec is not None \
            and self.sim.signing_key is None and self.sim.peer is not None

    def _read_sim_first(self, block: bool = False):
        """`UdpLink.recv_first` of the sim link with the compiled answer: None when nothing was waiting."""
        return self.sim.recv_first(self._rx, self._answer_compiled, self._sim_hot, block)

    def _realtime_priority(self) -> None:
        """Real-time scheduling where the OS allows it (as PX4 on Linux); a 2 ms loop must not wait
        behind a busy core. Start-up objects are frozen out of the garbage collector's scans."""
        gc.freeze()
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            self.log("real-time scheduling: SCHED_FIFO priority 10")
        except (PermissionError, AttributeError, OSError):
            self.log("real-time scheduling not permitted; running at normal priority")

    def run(self) -> None:
        if not self.lockstep:
            self._realtime_priority()
        next_tick = time.monotonic()
        next_hello = next_wall = 0.0
        while self.running:
            now = time.monotonic()
            if now >= next_hello:  # let the sim learn our address (and re-learn it after a restart)
                if self.sensor_time_usec is None or self.failsafe:
                    self._hello_sim(mav.MAV_STATE_STANDBY)
                if not self._sim_parameters_complete():  # a sim that started after fetch_sim_parameters gave up
                    self._ask_sim_parameters()
                next_hello = now + 0.5
            if now >= next_wall:  # wall-clock timers (heartbeat, retries, failsafe) need no finer grain
                self._next_inputs = None
                self.server.wall_tick(now)
                self._check_failsafe(now)
                next_wall = now + WALL_TICK_S
            if self.lockstep:
                self._service_sockets(0.02, self._lockstep_wait)
                continue
            if now >= next_tick:
                self._realtime_tick(now)
                next_tick += DT_S
                if now - next_tick > DT_S:  # more than a whole period late: count it and re-phase
                    self.stats.missed += int((now - next_tick) / DT_S)
                    next_tick = now + DT_S
            remaining = next_tick - time.monotonic()
            if remaining > REALTIME_SPIN_S:  # sleep in select, but wake a little early …
                self._service_sockets(min(0.02, remaining - REALTIME_SPIN_S))
            else:  # … and spin the last stretch: select() alone overshoots by up to ~0.5 ms
                self._service_sockets(0.0)
                while time.monotonic() < next_tick:
                    pass

    def _realtime_tick(self, now_s: float) -> None:
        self.stats.tick(now_s)
        self._realtime_clock_s += DT_S
        if self.sensor_time_usec is None or self.failsafe:
            return
        controls = self.control_step(DT_S)
        self.sim.send_fast(HIL_ACTUATOR_CONTROLS, (self.time_usec(), 0, *controls, 0))
        self.after_answer(DT_S, self._realtime_clock_s)
