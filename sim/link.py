"""The simulator's MAVLink side (PX4 HIL convention, DESIGN §1).

sim -> autopilot: HIL_SENSOR + HIL_STATE_QUATERNION in one datagram per step, plus the
true servo angle as NAMED_VALUE_FLOAT "sim_tilt" at 50 Hz; STATUSTEXT when a fault starts.
autopilot -> sim: HIL_ACTUATOR_CONTROLS (controls[0..2] motors of f_max, controls[3] tilt of
±α_max; time_usec echoes the sensor time it answers), COMMAND_LONG MAV_CMD_INJECT_FAILURE,
and the parameter protocol for the SIM_ parameters.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

from autopilot.daemon import DEFAULT_SPIN_US
from autopilot.mavio import UdpLink, mav, wait_readable

from .faults import Fault
from .world import World

FAILURE_UNIT_MOTOR = mav.FAILURE_UNIT_SYSTEM_MOTOR  # 101
FAILURE_UNIT_SERVO = mav.FAILURE_UNIT_SYSTEM_SERVO  # 102
HOME_LAT_DEG, HOME_LON_DEG = 47.397742, 8.545594  # PX4's default SITL home
EARTH_RADIUS_M = 6378137.0


@dataclass
class SimParam:
    value: float
    lo: float
    hi: float
    integer: bool = False
    doc: str = ""


def sim_parameters(world: World) -> dict[str, SimParam]:
    tilt_max = world.airframe.tilt_max_deg
    stuck = world.config.stuck_angle_deg
    return {
        "SIM_SRV_STK_EN": SimParam(0.0 if stuck is None else 1.0, 0, 1, True,
                                   "1: a stuck servo holds SIM_SRV_STK_DEG; 0: where it is"),
        "SIM_SRV_STK_DEG": SimParam(0.0 if stuck is None else stuck, -tilt_max, tilt_max, False,
                                    "stuck servo angle, deg"),
        "SIM_MOT_LOSS_F": SimParam(0.5, 0.0, 1.0, False, "remaining thrust fraction of a motor-loss fault"),
    }


class SimServer:
    def __init__(self, world: World, link: UdpLink, lockstep: bool = True, log=print,
                 resend_s: float = 0.1, spin_s: float = DEFAULT_SPIN_US * 1e-6):
        self.world = world
        self.link = link
        self.lockstep = lockstep
        self.log = log
        self.resend_s = resend_s
        self.spin_s = spin_s  # lockstep: poll this long for the reply before blocking
        self.params = sim_parameters(world)
        self.controls = [0.0, 0.0, 0.0, 0.0]
        self.reply_time_usec: int | None = None
        self.running = True
        self.steps_without_autopilot = 0

    # --- messages ------------------------------------------------------------------------
    def _sensor_datagram(self) -> bytes:
        w = self.world
        reading = w.read_sensors()
        q = w.quaternion()
        omega = w.omega()
        pn, pe, pd = w.position_ned()
        vn, ve, vd = w.velocity_ned()
        lat = HOME_LAT_DEG + math.degrees(pn / EARTH_RADIUS_M)
        lon = HOME_LON_DEG + math.degrees(pe / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG))))
        m = self.link.mav
        sensor = mav.MAVLink_hil_sensor_message(
            reading.time_usec, *reading.accel, *reading.gyro, *reading.mag, 1013.25, 0.0, -pd, 20.0,
            0x1FFF, 0)
        clamp16 = lambda x: max(-32768, min(32767, int(x)))  # noqa: E731
        state = mav.MAVLink_hil_state_quaternion_message(
            reading.time_usec, list(q), *omega, int(lat * 1e7), int(lon * 1e7), int(-pd * 1000),
            clamp16(vn * 100), clamp16(ve * 100), clamp16(vd * 100), 0, 0, 0, 0, 0)
        data = sensor.pack(m) + state.pack(m)
        if w.steps % 10 == 0:
            data += mav.MAVLink_named_value_float_message(
                reading.time_usec // 1000, b"sim_tilt", math.degrees(w.servo_rad)).pack(m)
        return data

    def _statustext(self, text: str, severity=mav.MAV_SEVERITY_NOTICE) -> None:
        self.link.send(mav.MAVLink_statustext_message(severity, text.encode()[:50]))
        self.log(text)

    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            self.controls = [float(c) if math.isfinite(c) else 0.0 for c in msg.controls[:4]]
            self.reply_time_usec = msg.time_usec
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

    def _send_param(self, name: str, index: int) -> None:
        p = self.params[name]
        ptype = mav.MAV_PARAM_TYPE_INT32 if p.integer else mav.MAV_PARAM_TYPE_REAL32
        self.link.send(mav.MAVLink_param_value_message(name.encode(), p.value, ptype, len(self.params), index))

    def _param_set(self, msg) -> None:
        name = msg.param_id
        if name not in self.params:
            self._statustext(f"SIM: unknown parameter {name}", mav.MAV_SEVERITY_WARNING)
            return
        p = self.params[name]
        value = msg.param_value
        if not math.isfinite(value) or not p.lo <= value <= p.hi or (p.integer and value != round(value)):
            self._statustext(f"SIM: {name}={value} rejected, range {p.lo}..{p.hi}", mav.MAV_SEVERITY_WARNING)
        else:
            p.value = float(value)
        self._send_param(name, list(self.params).index(name))

    def _command(self, msg) -> None:
        result = mav.MAV_RESULT_UNSUPPORTED
        if msg.command == mav.MAV_CMD_INJECT_FAILURE:
            result = self._inject(int(msg.param1), int(msg.param2), int(msg.param3))
        self.link.send(mav.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.target_system,
                                                       msg.target_component))

    def _inject(self, unit: int, ftype: int, instance: int) -> int:
        w = self.world
        t = w.t_s
        if ftype == mav.FAILURE_TYPE_OK:
            if unit not in (FAILURE_UNIT_MOTOR, FAILURE_UNIT_SERVO):
                return mav.MAV_RESULT_UNSUPPORTED
            w.faults.clear(t)
            self._statustext(f"SIM: faults cleared at t={t:.3f}s")
            return mav.MAV_RESULT_ACCEPTED
        try:
            if unit == FAILURE_UNIT_SERVO and ftype == mav.FAILURE_TYPE_STUCK:
                angle = self.params["SIM_SRV_STK_DEG"].value if self.params["SIM_SRV_STK_EN"].value else None
                fault = Fault("servo_stuck", instance, t, angle_deg=angle)
                w.faults.add(fault)
                held = math.degrees(w.faults.servo_angle(t, w.servo_rad))
                self._statustext(f"SIM: servo {instance} stuck at {held:.2f} deg t={t:.3f}s")
                return mav.MAV_RESULT_ACCEPTED
            if unit == FAILURE_UNIT_MOTOR and ftype in (mav.FAILURE_TYPE_OFF, mav.FAILURE_TYPE_WRONG):
                factor = 0.0 if ftype == mav.FAILURE_TYPE_OFF else self.params["SIM_MOT_LOSS_F"].value
                kind = "motor_off" if ftype == mav.FAILURE_TYPE_OFF else "motor_loss"
                w.faults.add(Fault(kind, instance, t, factor=factor))
                self._statustext(f"SIM: motor {instance} at {factor:.2f} thrust t={t:.3f}s")
                return mav.MAV_RESULT_ACCEPTED
        except ValueError as exc:
            self._statustext(f"SIM: {exc}", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_DENIED
        return mav.MAV_RESULT_UNSUPPORTED

    # --- stepping ------------------------------------------------------------------------
    def _apply_controls_and_step(self) -> None:
        af = self.world.airframe
        c = self.controls
        forces = (c[0] * af.f_max_n, c[1] * af.f_max_n, c[2] * af.f_max_n)
        self.world.step(forces, max(-1.0, min(1.0, c[3])) * math.radians(af.tilt_max_deg))

    def _poll(self, timeout_s: float, spin_s: float = 0.0) -> None:
        if timeout_s > 0:
            wait_readable([self.link.sock], timeout_s, spin_s)
        for msg in self.link.recv():
            self.handle(msg)

    def run_lockstep(self, max_steps: int | None = None) -> None:
        """Never advances without the autopilot's reply to the current sensor time."""
        steps = 0
        while self.running and (max_steps is None or steps < max_steps):
            if self.link.peer is None:
                self._poll(0.2)
                continue
            t_usec = int(round(self.world.t_s * 1e6))
            datagram = self._sensor_datagram()
            self.link.send_bytes(datagram)
            deadline = time.monotonic() + self.resend_s
            while self.running and self.reply_time_usec != t_usec:
                remaining = deadline - time.monotonic()
                if remaining <= 0:  # lost packet or restarted autopilot: send the same step again
                    self.link.send_bytes(datagram)
                    deadline = time.monotonic() + self.resend_s
                    continue
                self._poll(remaining, self.spin_s)
            if not self.running:
                break
            self._apply_controls_and_step()
            steps += 1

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
