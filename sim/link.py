"""The simulator's MAVLink side (PX4 HIL convention, DESIGN §1).

sim -> autopilot: HIL_SENSOR (IMU, mag, barometer; `fields_updated` marks the fresh ones) +
HIL_STATE_QUATERNION (truth; lat/lon/alt AMSL about the home) in one datagram per step, HIL_GPS and
BATTERY_STATUS at 10 Hz, the true servo angle as NAMED_VALUE_FLOAT "sim_tilt" at 50 Hz; STATUSTEXT
when a fault starts and at a touchdown (with NAMED_VALUE_FLOAT "touchdown", its speed in m/s).
autopilot -> sim: HIL_ACTUATOR_CONTROLS (controls[0..2] motors of f_max, controls[3] tilt of
±α_max; time_usec echoes the sensor time it answers), COMMAND_LONG MAV_CMD_INJECT_FAILURE,
and the parameter protocol for the SIM_ parameters.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from autopilot.daemon import DEFAULT_SPIN_US
from autopilot.fastlink import BATTERY_STATUS, HIL_ACTUATOR_CONTROLS, HIL_GPS, NAMED_VALUE_FLOAT
from autopilot.frame_kernels import ACTUATOR_CODES, SENSOR_CODES, STATE_CODES, read_frame
from autopilot.kernel_call import DirectCall
from autopilot.mavio import (BLOCKING_READ_S, SIM_TILT, SpinWait, UdpLink, clamp_int16, mav, safe_int,
                            statustext_messages)

from .faults import Fault
from .hil_frames import (ANSWER_STEP, DATAGRAM_BYTES, NOT_AN_ANSWER, OTHER_STEP, load_answer_step, message_ids,
                         sensor_datagram)
from .sensors import FIELDS_BARO, FIELDS_IMU_MAG, BaroReading
from .world import World

FAILURE_UNIT_MOTOR = mav.FAILURE_UNIT_SYSTEM_MOTOR  # 101
FAILURE_UNIT_SERVO = mav.FAILURE_UNIT_SYSTEM_SERVO  # 102
BATTERY_EVERY_STEPS = 50  # 10 Hz at 2 ms
TILT_EVERY_STEPS = 10  # the servo angle at 50 Hz
# The rarer frames ride in the sensor datagrams of different steps: GPS (and the barometer's fresh sample) at
# step 0 of their period, so that the first datagram has them, the servo angle at 5 of 10, the battery at 21
# of 50. Each makes the autopilot's work of its step longer; on one step (with the autopilot's commander,
# which keeps off them too: `flight_stack.COMMANDER_PHASE`) they kept the lockstep waiting for it.
TILT_PHASE = 5
BATTERY_PHASE = 21
UINT16_UNKNOWN = 65535
_sensor_datagram = DirectCall(sensor_datagram)
_read_frame = DirectCall(read_frame)
NO_BARO = BaroReading(0.0, 0.0, 0.0)  # `answer_step` writes no datagram: its barometer is not read


@dataclass
class SimParam:
    value: float
    lo: float
    hi: float
    integer: bool = False
    doc: str = ""

    def refusal(self, value: float) -> str | None:
        """Why `value` cannot be set (None: it can) — the wording the autopilot's registry uses."""
        if not math.isfinite(value):
            return f"{value} is not a finite number"
        if not self.lo <= value <= self.hi:
            return f"{value:g} outside {self.lo:g}..{self.hi:g}"
        if self.integer and value != round(value):
            return "must be an integer"
        return None


def sim_parameters(world: World) -> dict[str, SimParam]:
    tilt_max = world.airframe.tilt_max_deg
    stuck = world.config.stuck_angle_deg
    wind = world.wind.spec
    return {
        "SIM_SRV_STK_EN": SimParam(0.0 if stuck is None else 1.0, 0, 1, True,
                                   "1: a stuck servo holds SIM_SRV_STK_DEG; 0: where it is"),
        "SIM_SRV_STK_DEG": SimParam(0.0 if stuck is None else stuck, -tilt_max, tilt_max, False,
                                    "stuck servo angle, deg"),
        "SIM_MOT_LOSS_F": SimParam(0.5, 0.0, 1.0, False, "remaining thrust fraction of a motor-loss fault"),
        "SIM_FLT_AT_S": SimParam(0.0, 0.0, 1e6, False,
                                 "sim time, s, a MAV_CMD_INJECT_FAILURE takes effect at; earlier (0): at once"),
        **{f"SIM_WIND_{axis}": SimParam(wind.mean_ned_m_s[i], -30.0, 30.0, False, f"mean wind, {name}, m/s")
           for i, (axis, name) in enumerate((("N", "towards north"), ("E", "towards east"), ("D", "downwards")))},
        "SIM_WIND_GUST": SimParam(wind.gust_std_m_s, 0.0, 15.0, False, "gust standard deviation per axis, m/s"),
        "SIM_BAT_DRAIN": SimParam(1.0, 0.0, 1000.0, False, "battery drain time factor (1 = real time)"),
        "SIM_GYR_RANGE": SimParam(world.imu.noise.gyro_range_deg_s, 125.0, 4000.0, False,
                                  "gyro full scale, deg/s: readings saturate beyond it"),
        "SIM_SPEEDUP": SimParam(0.0, 0.0, 1000.0, False,
                                "lockstep: at most this many times real time (0: as fast as the autopilot answers)"),
    }


def _apply_sim_parameters(world: World, params: dict[str, SimParam]) -> None:
    """The live SIM_ parameters that shape the plant: wind, battery drain and the gyro's range."""
    spec = world.wind.spec
    spec.mean_ned_m_s = (params["SIM_WIND_N"].value, params["SIM_WIND_E"].value, params["SIM_WIND_D"].value)
    spec.gust_std_m_s = params["SIM_WIND_GUST"].value
    if world.battery is not None:
        world.battery.drain_factor = params["SIM_BAT_DRAIN"].value
    world.imu.noise.gyro_range_deg_s = params["SIM_GYR_RANGE"].value



def _gps_values(world: World, time_usec: int) -> tuple:
    """HIL_GPS of this period, in its constructor's order (no fix while a gps_loss fault is active)."""
    g = world.read_gps()
    if not g.fix_type:
        return (time_usec, 0, 0, 0, 0, UINT16_UNKNOWN, UINT16_UNKNOWN, UINT16_UNKNOWN, 0, 0, 0, UINT16_UNKNOWN, 0, 0, 0)
    vn, ve, vd = g.vel_ned_m_s
    return (time_usec, g.fix_type, int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)), int(round(g.alt_m * 1000)),
            min(UINT16_UNKNOWN - 1, int(round(g.eph_m * 100))), min(UINT16_UNKNOWN - 1, int(round(g.epv_m * 100))),
            min(UINT16_UNKNOWN - 1, int(round(g.ground_speed_m_s * 100))), clamp_int16(vn * 100), clamp_int16(ve * 100),
            clamp_int16(vd * 100), int(round(g.course_deg * 100)) % 36000, g.satellites, 0, 0)


def _battery_values(world: World) -> tuple:
    """BATTERY_STATUS of the pack now, in its constructor's order."""
    b = world.battery
    mv = min(UINT16_UNKNOWN - 1, int(round(b.voltage_v * 1000 / b.spec.cells)))
    cells = [mv] * b.spec.cells + [UINT16_UNKNOWN] * (10 - b.spec.cells)
    return (0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 32767, cells,
            min(32767, int(round(b.current_a * 100))), int(round(b.consumed_mah)), -1, b.remaining_pct, 0,
            mav.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)


def battery_due(steps: int) -> bool:
    """Whether the datagram of this step (the World's step count) carries BATTERY_STATUS."""
    return steps % BATTERY_EVERY_STEPS == BATTERY_PHASE


class SimServer:
    def __init__(self, world: World, link: UdpLink, lockstep: bool = True, log=print,
                 resend_s: float = 0.1, spin_s: float = DEFAULT_SPIN_US * 1e-6):
        self.world = world
        self.link = link
        self.lockstep = lockstep
        self.log = log
        self.resend_s = resend_s
        self._reply_wait, self._plain_wait = SpinWait(spin_s), SpinWait()  # lockstep: poll spin_s for the reply
        self.params = sim_parameters(world)
        _apply_sim_parameters(world, self.params)
        self._datagram = np.zeros(DATAGRAM_BYTES, dtype=np.uint8)  # `hil_frames.sensor_datagram` writes it
        home = world.config.home
        self._home = np.array([home.lat_deg, home.lon_deg, home.alt_m])
        self._ids = message_ids(link.mav.srcSystem, link.mav.srcComponent)
        self.controls = [0.0, 0.0, 0.0, 0.0]
        self.reply_time_usec: int | None = None
        self.running = True
        self.steps_without_autopilot = 0
        self._scheduled: list = []  # (sim time, what, fault, text): faults sent ahead, said when they act
        self._pace_from = None  # SIM_SPEEDUP: (wall s, sim s) the lockstep's pace is counted from
        self._hot = {HIL_ACTUATOR_CONTROLS.id: (HIL_ACTUATOR_CONTROLS, self._on_actuators)}  # `UdpLink.recv`
        self._rx = np.zeros(65535, dtype=np.uint8)  # the answer's datagram, read by `_take_answer`
        self._answer = np.zeros(ACTUATOR_CODES.shape[0])
        # the lockstep's step in the answer's compiled call (`_answer_and_step`): when it may, the answer awaited,
        # the next datagram it sent, the IMU normals of the next datagram (drawn while the autopilot computes)
        self._ahead = False
        self.compiled_steps = 0  # lockstep steps the answer's compiled call took (the others: Python's path)
        self.resent = 0  # lockstep datagrams sent again: their answer did not come within resend_s
        self._awaited_usec = -1
        self._sent_ahead: bytes | None = None
        self._normals: tuple | None = None
        self._step_args: tuple | None = None  # `_made_step_args` of the awaited step
        self._datagram_sent = b""
        self._f_max_n, self._tilt_max_rad = float(world.airframe.f_max_n), math.radians(world.airframe.tilt_max_deg)
        self._take_answer(0, None)  # the compiled readers loaded now, not at the first step
        load_answer_step(world)

    # --- messages ------------------------------------------------------------------------
    def _sensor_datagram(self) -> bytes:
        w = self.world
        baro, baro_fresh = w.read_baro()
        time_usec = int(round(w.t_s * 1e6))
        normals, self._normals = self._normals, None
        n = _sensor_datagram.call(self._datagram, *w.imu_args(normals), time_usec, baro.pressure_hpa,
                                  baro.pressure_alt_m, baro.temperature_c,
                                  FIELDS_IMU_MAG | (FIELDS_BARO if baro_fresh else 0), self._home,
                                  self.link.take_seq(2), self._ids, SENSOR_CODES, STATE_CODES)
        return self._datagram[:n].tobytes() + self._extras(time_usec)  # HIL_SENSOR + HIL_STATE_QUATERNION, …

    def _extras(self, time_usec: int) -> bytes:
        """The sensor datagram's rarer frames after its two: GPS, battery, the servo angle, a touchdown."""
        w, link, data = self.world, self.link, b""
        gps, battery, tilt = self._rare_frames_at(w.steps)
        if gps:
            data += link.frame(HIL_GPS, _gps_values(w, time_usec))
        if battery:
            data += link.frame(BATTERY_STATUS, _battery_values(w))
        if tilt:
            data += link.frame(NAMED_VALUE_FLOAT, (time_usec // 1000, SIM_TILT, math.degrees(w.servo_rad)))
        speed = w.take_touchdown()
        if speed is not None:
            data += link.frame(NAMED_VALUE_FLOAT, (time_usec // 1000, b"touchdown", speed))
            self._report_touchdown(speed)
        return data

    def _rare_frames_at(self, steps: int) -> tuple[bool, bool, bool]:
        """Whether the datagram made at this step count carries HIL_GPS, BATTERY_STATUS, the servo angle."""
        w = self.world
        return w.gps_due(steps), w.battery is not None and battery_due(steps), steps % TILT_EVERY_STEPS == TILT_PHASE

    def _report_touchdown(self, speed_m_s: float) -> None:
        if speed_m_s > self.world.config.hard_landing_m_s:
            self._statustext(f"SIM: hard landing at {speed_m_s:.2f} m/s", mav.MAV_SEVERITY_WARNING)
        else:
            self._statustext(f"SIM: touchdown at {speed_m_s:.2f} m/s")

    def _statustext(self, text: str, severity=mav.MAV_SEVERITY_NOTICE) -> None:
        self._text_id = getattr(self, "_text_id", 0) % 32767 + 1
        for msg in statustext_messages(text, severity, 32768 + self._text_id):  # ids apart from the autopilot's
            self.link.send(msg)
        self.log(text)

    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            self._on_actuators(HIL_ACTUATOR_CONTROLS.wire_values(msg))
        elif kind == "COMMAND_LONG":
            self._command(msg)
        elif kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(self.params):
                self._send_param(name, i)
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
            names = list(self.params)
            if name in self.params:
                self._send_param(name, names.index(name))
            elif 0 <= msg.param_index < len(names):
                self._send_param(names[msg.param_index], msg.param_index)
        elif kind == "PARAM_SET":
            self._param_set(msg)

    def _on_actuators(self, fields: tuple) -> None:
        """HIL_ACTUATOR_CONTROLS' fields in wire order (time_usec, flags, controls[16], mode): the motors and
        the servo for the step whose sensor time it echoes."""
        self.controls = [c if math.isfinite(c) else 0.0 for c in fields[2:6]]
        self.reply_time_usec = int(fields[0])

    def _send_param(self, name: str, index: int) -> None:
        p = self.params[name]
        ptype = mav.MAV_PARAM_TYPE_INT32 if p.integer else mav.MAV_PARAM_TYPE_REAL32
        self.link.send(mav.MAVLink_param_value_message(name.encode(), p.value, ptype, len(self.params), index))

    def set_param(self, name: str, value: float) -> str | None:
        """Apply a SIM_ parameter (PARAM_SET or `tri-sim --param`); returns why not, or None."""
        if name not in self.params:
            return f"unknown parameter (known: {', '.join(self.params)})"
        reason = self.params[name].refusal(value)
        if reason is None:
            self.params[name].value = float(value)
            _apply_sim_parameters(self.world, self.params)
            self._pace_from = None  # a new SIM_SPEEDUP counts from now
        return reason

    def _param_set(self, msg) -> None:
        name = msg.param_id
        if name not in self.params:
            self._statustext(f"SIM: unknown parameter {name}", mav.MAV_SEVERITY_WARNING)
            return
        reason = self.set_param(name, msg.param_value)
        if reason:
            self._statustext(f"SIM: {name}: {reason}", mav.MAV_SEVERITY_WARNING)
        self._send_param(name, list(self.params).index(name))

    def _command(self, msg) -> None:
        result = mav.MAV_RESULT_UNSUPPORTED
        if msg.command == mav.MAV_CMD_INJECT_FAILURE:
            result = self._inject(safe_int(msg.param1), safe_int(msg.param2), safe_int(msg.param3))
        self.link.send(mav.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.target_system,
                                                       msg.target_component))

    def _inject(self, unit: int, ftype: int, instance: int) -> int:
        """A fault from now, or from SIM_FLT_AT_S when that is later: a GCS sends it ahead, and the sim applies it
        at its own sim time, however far a fast lockstep runs ahead of the GCS's view of it."""
        w = self.world
        t = max(w.t_s, self.params["SIM_FLT_AT_S"].value)
        if ftype == mav.FAILURE_TYPE_OK:
            if unit not in (FAILURE_UNIT_MOTOR, FAILURE_UNIT_SERVO):
                self._statustext(f"SIM: failure unit {unit} not simulated (servo 102, motor 101)",
                                 mav.MAV_SEVERITY_WARNING)
                return mav.MAV_RESULT_UNSUPPORTED
            w.faults.clear(t)
            self._announce(t, "faults cleared", None, lambda: f"SIM: faults cleared at t={t:.3f}s")
            return mav.MAV_RESULT_ACCEPTED
        try:
            if unit == FAILURE_UNIT_SERVO and ftype == mav.FAILURE_TYPE_STUCK:
                angle = self.params["SIM_SRV_STK_DEG"].value if self.params["SIM_SRV_STK_EN"].value else None
                fault = Fault("servo_stuck", instance, t, angle_deg=angle)
                w.faults.add(fault)
                self._announce(t, f"servo {instance} stuck", fault, lambda: (
                    f"SIM: servo {instance} stuck at {math.degrees(w.faults.servo_angle(t, w.servo_rad)):.2f} deg "
                    f"t={t:.3f}s"))
                return mav.MAV_RESULT_ACCEPTED
            if unit == FAILURE_UNIT_MOTOR and ftype in (mav.FAILURE_TYPE_OFF, mav.FAILURE_TYPE_WRONG):
                factor = 0.0 if ftype == mav.FAILURE_TYPE_OFF else self.params["SIM_MOT_LOSS_F"].value
                kind = "motor_off" if ftype == mav.FAILURE_TYPE_OFF else "motor_loss"
                fault = Fault(kind, instance, t, factor=factor)
                w.faults.add(fault)
                self._announce(t, f"motor {instance} at {factor:.2f} thrust", fault,
                               lambda: f"SIM: motor {instance} at {factor:.2f} thrust t={t:.3f}s")
                return mav.MAV_RESULT_ACCEPTED
        except ValueError as exc:
            self._statustext(f"SIM: {exc}", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_DENIED
        self._statustext(f"SIM: failure unit {unit} type {ftype} not simulated (servo 102: stuck 2; motor 101: "
                         "off 1, wrong 4; 0 clears)", mav.MAV_SEVERITY_WARNING)
        return mav.MAV_RESULT_UNSUPPORTED

    def _announce(self, t_s: float, what: str, fault: Fault | None, text) -> None:
        """`text()` as STATUSTEXT when `fault` takes effect (now, or at the step that reaches t_s): the report
        reads a fault's time and stuck angle from it. A scheduled fault cleared before its time says so."""
        if t_s <= self.world.t_s:
            self._statustext(text())
            return
        self._statustext(f"SIM: {what} from t={t_s:.3f}s (scheduled)")
        self._scheduled.append((t_s, what, fault, text))
        self._scheduled.sort(key=lambda item: item[0])

    def _announce_due(self) -> None:
        while self._scheduled and self._scheduled[0][0] <= self.world.t_s:
            t_s, what, fault, text = self._scheduled.pop(0)
            if fault is None or fault.active(t_s):
                self._statustext(text())
            else:
                self._statustext(f"SIM: {what} from t={t_s:.3f}s: cleared before")

    # --- stepping ------------------------------------------------------------------------
    def _apply_controls_and_step(self) -> None:
        af = self.world.airframe
        c = self.controls
        forces = (c[0] * af.f_max_n, c[1] * af.f_max_n, c[2] * af.f_max_n)
        self.world.step(forces, max(-1.0, min(1.0, c[3])) * math.radians(af.tilt_max_deg))
        if self._scheduled:
            self._announce_due()

    def _poll(self, timeout_s: float, waiter: SpinWait | None = None) -> None:
        msgs = None
        if waiter is not None and timeout_s > 0 and self.link.signing_key is None:  # the awaited answer, read as
            msgs, timeout_s = waiter.read(self._read_first, timeout_s)  # it comes
            if msgs is None and self.link.blocks and timeout_s >= BLOCKING_READ_S:  # else waited for in the read
                msgs = self._read_first(block=True)  # (`UdpLink`: one wake-up, no select)
                timeout_s -= BLOCKING_READ_S if msgs is None else 0.0
        if msgs is None:
            readable = timeout_s > 0 and self._plain_wait.wait([self.link.sock], timeout_s)
            # after a select that saw a datagram, that one only (the next select sees any more): no empty read
            if readable and self.link.signing_key is None:
                msgs = self._read_first() or ()
            else:
                msgs = self.link.recv(1 if readable else 256, self._hot)
        for msg in msgs:
            self._step_args = None  # a command or a parameter may change what the awaited step's call takes
            self.handle(msg)

    def _read_first(self, block: bool = False):
        """`UdpLink.recv_first` with `_take_answer`: None when nothing was waiting."""
        return self.link.recv_first(self._rx, self._take_answer, self._hot, block)

    def _take_answer(self, size: int, addr) -> bool:
        """A datagram that is one well-formed HIL_ACTUATOR_CONTROLS (the autopilot's lockstep answer), read by
        compiled code into its fields; False for anything else (`UdpLink.recv_first` then parses it). In the
        lockstep loop, the answer it awaits also steps the world and makes the next datagram."""
        if self._ahead:
            taken = self._answer_and_step(size, addr)
            if taken is not None:
                return taken
        if _read_frame.call(self._rx, 0, size, self._answer, ACTUATOR_CODES, HIL_ACTUATOR_CONTROLS.id,
                            HIL_ACTUATOR_CONTROLS.crc_extra) != size:
            return False
        self.link.heard(addr, 1)
        self._on_actuators(self._answer.tolist())
        return True

    def _answer_and_step(self, size: int, addr) -> bool | None:
        """`_take_answer` in one compiled call (`hil_frames.answer_step`): the answer read, the world stepped on
        it, the next sensor datagram written (its extras in Python) and sent. None when the period's faults
        need resolving in Python (the caller's path takes it)."""
        w, link = self.world, self.link
        made, self._step_args = self._step_args, None
        if made is None or made[0] != w.faults.revision or made[1] != link.mav.seq:
            made = self._made_step_args()
            if made is None:
                return None
        _, _, plain, next_usec, args = made
        n = ANSWER_STEP.call(self._rx, size, *args)
        if n == NOT_AN_ANSWER:
            return False
        link.heard(addr, 1)
        if n == OTHER_STEP:
            self._on_actuators(self._answer.tolist())
            return True
        sent = n > 0 and plain and not w.touchdown_unreported()
        if sent:  # the next datagram is the call's two frames: out at once, the autopilot waits for it
            link.take_seq(2)
            link.send_bytes(self._datagram[:n])
        self.controls = self._answer[2:6].tolist()
        self.reply_time_usec = self._awaited_usec
        self._ahead = False
        self.compiled_steps += 1
        w.end_period()
        if self._scheduled:
            self._announce_due()
        if sent:
            data = self._datagram[:n].tobytes()
        elif n:
            link.take_seq(2)
            data = self._datagram[:n].tobytes() + self._extras(next_usec)
        else:
            data = self._sensor_datagram()
        if n:
            self._normals = None
        if not sent:
            link.send_bytes(data)  # at once, the autopilot waits for it; the loop's bookkeeping comes after
        self._sent_ahead = data
        return True

    def _made_step_args(self) -> tuple | None:
        """What `answer_step` takes besides the answer, for the awaited step, made while the autopilot computes
        (`_send_step`): (the faults' revision and the link's sequence number it was made at, whether the next
        datagram is the call's two frames alone, its time, the call's arguments after the answer's size). None
        when the period's faults need resolving in Python."""
        w, link = self.world, self.link
        rows = w.standing_rows()
        if rows is None:
            return None
        rho, wind = w.begin_period()
        held = w.baro_held_next()  # a fresh sample needs the stepped altitude: then the datagram is made after
        baro = held or NO_BARO
        if self._normals is None:
            self._normals = w.imu.next_normals()
        next_usec = int(round((w.steps + 1) * w.config.dt_s * 1e6))  # `World.end_period`'s time
        args = (self._answer, self._datagram, ACTUATOR_CODES, HIL_ACTUATOR_CONTROLS.id, HIL_ACTUATOR_CONTROLS.crc_extra,
                self._awaited_usec, self._f_max_n, self._tilt_max_rad, w.battery_state(), rows, w.config.dt_s, *rho,
                *wind, *w.imu_args(self._normals), next_usec, baro.pressure_hpa, baro.pressure_alt_m,
                baro.temperature_c, FIELDS_IMU_MAG, self._home, link.mav.seq, self._ids, SENSOR_CODES, STATE_CODES,
                held is not None)
        return w.faults.revision, link.mav.seq, not any(self._rare_frames_at(w.steps + 1)), next_usec, args

    def run_lockstep(self, max_steps: int | None = None) -> None:
        """Never advances without the autopilot's reply to the current sensor time."""
        steps = 0
        while self.running and (max_steps is None or steps < max_steps):
            if self.link.peer is None:
                self._poll(0.2)
                continue
            speedup = self.params["SIM_SPEEDUP"].value
            t_usec = self._send_step(ahead=speedup == 0.0 and (max_steps is None or steps + 1 < max_steps))
            if not self._await_step(t_usec):
                break
            steps += 1
            if speedup > 0.0:
                self._pace(speedup)

    def _send_step(self, ahead: bool) -> int:
        """The step's sensor datagram out (unless the last answer's call sent it); its time. With `ahead` (a next
        step follows at once), the awaited answer steps the world and sends the next datagram in one call
        (`_answer_and_step`), and what that needs besides the answer is drawn now, while the autopilot computes."""
        t_usec = int(round(self.world.t_s * 1e6))
        datagram, self._sent_ahead = self._sent_ahead, None
        if datagram is None:
            datagram = self._sensor_datagram()
            self.link.send_bytes(datagram)
        self._datagram_sent = datagram
        self._awaited_usec, self._ahead = t_usec, ahead
        self._step_args = self._made_step_args() if ahead else None
        return t_usec

    def _await_step(self, t_usec: int) -> bool:
        """Wait for the answer to t_usec (sending the datagram again after resend_s), then the world's step on
        it; False when stopped first."""
        deadline = time.monotonic() + self.resend_s
        while self.running and self.reply_time_usec != t_usec:
            remaining = deadline - time.monotonic()
            if remaining <= 0:  # lost packet or restarted autopilot: send the same step again
                self.resent += 1
                self.link.send_bytes(self._datagram_sent)
                deadline = time.monotonic() + self.resend_s
                continue
            self._poll(remaining, self._reply_wait)
        self._ahead = False
        if not self.running:
            return False
        if self._sent_ahead is None:  # not stepped by the answer's call
            self._apply_controls_and_step()
        return True

    def _pace(self, speedup: float) -> None:
        """Hold the lockstep to `speedup` × real time (ArduPilot's SIM_SPEEDUP), for a GCS that cannot follow
        it faster; commands and parameters are served while it waits. Behind by more than 0.1 s (a slow
        autopilot), it counts from now instead of catching up in a burst."""
        now, t = time.monotonic(), self.world.t_s
        if self._pace_from is None:
            self._pace_from = (now, t)
            return
        due = self._pace_from[0] + (t - self._pace_from[1]) / speedup
        if now - due > 0.1:
            self._pace_from = (now, t)
        while self.running and due - now > 0.0:
            self._poll(due - now)
            now = time.monotonic()

    def run_realtime(self, max_steps: int | None = None) -> None:
        """Paced to the wall clock; the latest actuator command is held between steps."""
        dt = self.world.config.dt_s
        start = time.monotonic()
        steps = 0
        while self.running and (max_steps is None or steps < max_steps):
            self._poll(0.0)
            if self.link.peer is not None:
                self.link.send_bytes(self._sensor_datagram())
            self._apply_controls_and_step()
            steps += 1
            delay = start + steps * dt - time.monotonic()
            if delay > 0:
                self._poll(delay)
