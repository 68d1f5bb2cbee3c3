"""The thin module that wires the sim link -> estimator -> controller -> actuators, and the GCS server.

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

from .control import CONTROLLERS, AttitudeSetpoint, make_controller
from .control.model import euler_to_quat, quat_to_euler
from .control.profiles import Profile
from .daemon import DEFAULT_SPIN_US
from .estimator import ESTIMATORS, MahonyEstimator, TruthEstimator
from .mavio import SIM_COMPONENT_ID, UdpLink, mav, wait_readable
from .mavlink_server import MSG_HIL_STATE_QUATERNION, GcsServer
from .params import ParamRegistry, Settings

DT_S = 0.002  # 500 Hz
LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS.flags: lockstep
REALTIME_SPIN_S = 0.0004  # real time: busy-wait this long before each 2 ms deadline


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
                 spin_s: float = DEFAULT_SPIN_US * 1e-6):
        self.profile = profile
        self.settings = Settings(controller=CONTROLLERS.index(controller),
                                 estimator=ESTIMATORS.index(estimator),
                                 hover_thrust_n=round(profile.airframe.mass_kg * 9.80665, 3))
        self.params = ParamRegistry(profile, self.settings)
        self.params.guards["CTL_MODE"] = lambda v: "disarm first to switch controllers" if self.armed else None
        self.sim = sim_link
        self.lockstep = lockstep
        self.spin_s = spin_s  # lockstep: poll this long for the next sensor packet before blocking
        self.log = log
        self.server = GcsServer(self, gcs_links, signing_key)
        self.armed = False
        self.failsafe = False
        self.failsafe_count = 0
        self.load_permille = 0.0
        self.running = True
        self.home_lat_e7, self.home_lon_e7 = 473977420, 85455940
        self.stats = LoopStats()
        self._controller_index = None
        self.controller = None
        self._select_controller()
        self.truth = TruthEstimator()
        self.mahony = MahonyEstimator()
        self.sensor_time_usec: int | None = None
        self.last_sensor_wall_s = None
        self.last_sensor = None
        self.last_actuators = None
        self.output = None
        self.eta = (0.0, 0.0, 0.0)
        self.omega = (0.0, 0.0, 0.0)
        self.truth_msg = None
        self.sim_tilt_deg = None
        self._realtime_clock_s = 0.0
        self._sim_params_total = None

    # --- control ------------------------------------------------------------------------------
    def _select_controller(self) -> None:
        if self._controller_index != self.settings.controller:
            self._controller_index = self.settings.controller
            self.controller = make_controller(CONTROLLERS[self.settings.controller], self.profile)

    def setpoint(self) -> AttitudeSetpoint:
        sp = self.settings.setpoint_deg
        return AttitudeSetpoint((math.radians(sp[0]), math.radians(sp[1]), math.radians(sp[2])),
                                thrust_n=self.settings.hover_thrust_n)

    def _estimate(self, reading, dt_s: float):
        if self.settings.estimator == 0:
            return self.truth.update(*reading, dt_s)
        return self.mahony.update(*reading, dt_s)

    def control_step(self, dt_s: float) -> list[float]:
        """Estimator + controller on the latest sample; the HIL_ACTUATOR_CONTROLS.controls it implies."""
        self._select_controller()
        self.eta, self.omega = self._estimate(self.last_sensor, dt_s)
        out = self.controller.step(self.eta, self.omega, self.setpoint(), dt_s)
        self.output = out
        controls = [0.0] * 16
        if self.armed and not self.failsafe and out.finite:
            af = self.profile.airframe
            for i in range(3):
                controls[i] = max(-1.0, min(1.0, out.forces_n[i] / af.f_max_n))
            controls[3] = max(-1.0, min(1.0, out.tilt_cmd_rad / math.radians(af.tilt_max_deg)))
        return controls

    def _reset_state(self) -> None:
        self.controller.reset()
        self.mahony.reset()
        self.truth.reset()

    # --- sim link ---------------------------------------------------------------------------------
    def _on_sim_message(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HIL_SENSOR":
            self._on_sensor(msg)
        elif kind == "HIL_STATE_QUATERNION":
            self.truth.set_truth(msg.attitude_quaternion, (msg.rollspeed, msg.pitchspeed, msg.yawspeed))
            self.truth_msg = msg
        elif kind == "NAMED_VALUE_FLOAT" and msg.name == "sim_tilt":
            self.sim_tilt_deg = msg.value
        elif kind == "COMMAND_ACK":
            self.server.on_sim_ack(msg.command, msg.result)
        elif kind == "PARAM_VALUE":
            name = msg.param_id
            known = name in self.params.remote
            self.params.remote[name] = msg.param_value
            self.params.remote_types[name] = msg.param_type
            self._sim_params_total = msg.param_count
            if known:
                self.server.broadcast_param(name)
        elif kind == "STATUSTEXT":
            self.server.send_all(msg)

    def _on_sensor(self, msg) -> None:
        now = time.monotonic()
        t = msg.time_usec
        if self.failsafe:
            self.failsafe = False
            self.server.statustext("sim link restored", mav.MAV_SEVERITY_NOTICE)
            self.log("sim link restored")
        previous = self.sensor_time_usec
        self.last_sensor_wall_s = now
        if previous is not None and t == previous and self.lockstep:
            if self.last_actuators is not None:
                self.sim.send(self.last_actuators)  # the sim re-sent this step: same answer, no second step
            return
        if previous is not None and (t < previous or t - previous > 10 * DT_S * 1e6):
            self._reset_state()
            self.server.statustext("sim time jumped: estimator and controller reset", mav.MAV_SEVERITY_NOTICE)
        self.sensor_time_usec = t
        self.last_sensor = ((msg.xgyro, msg.ygyro, msg.zgyro), (msg.xacc, msg.yacc, msg.zacc),
                            (msg.xmag, msg.ymag, msg.zmag))
        if not self.lockstep:
            return
        dt = DT_S if previous is None or t <= previous else min((t - previous) * 1e-6, 10 * DT_S)
        started = time.perf_counter()
        controls = self.control_step(dt)
        self.last_actuators = mav.MAVLink_hil_actuator_controls_message(t, controls, 0, LOCKSTEP_FLAG)
        self.sim.send(self.last_actuators)
        self.server.stream_tick(t * 1e-6)
        self.load_permille = 0.99 * self.load_permille + 0.01 * (time.perf_counter() - started) / DT_S * 1000

    def relay_command(self, msg, command: int, p: tuple) -> bool:
        if self.sim.peer is None:
            return False
        self.sim.send(mav.MAVLink_command_long_message(1, SIM_COMPONENT_ID, command, 0, *p))
        return True

    def relay_param_set(self, name: str, value: float, ptype: int) -> None:
        self.sim.send(mav.MAVLink_param_set_message(1, SIM_COMPONENT_ID, name.encode(), value, ptype))

    # --- GCS-facing state -----------------------------------------------------------------------
    def arm(self, arm: bool) -> int:
        if arm and self.failsafe:
            self.server.statustext("cannot arm: no sensor data (failsafe)", mav.MAV_SEVERITY_WARNING)
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        if arm and not self.armed:
            self.controller.reset()
        self.armed = arm
        self.server.statustext("armed" if arm else "disarmed", mav.MAV_SEVERITY_INFO)
        self.server.send_all(self.server.heartbeat())  # ground stations see the new state at once
        return mav.MAV_RESULT_ACCEPTED

    def on_param_changed(self, name: str) -> None:
        if name == "EST_MODE":
            self.mahony.reset()

    def set_attitude_target(self, msg) -> None:
        """SET_ATTITUDE_TARGET writes the SP_* parameters: one source of truth for the set-point."""
        q = msg.q
        if not all(math.isfinite(c) for c in q) or not math.isfinite(msg.thrust):
            self.server.statustext("SET_ATTITUDE_TARGET with NaN ignored", mav.MAV_SEVERITY_WARNING)
            return
        if not msg.type_mask & mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            norm = math.sqrt(sum(c * c for c in q))
            if norm < 1e-6:
                return
            eta = quat_to_euler(tuple(c / norm for c in q))
            for i, name in enumerate(("SP_ROLL_DEG", "SP_PITCH_DEG", "SP_YAW_DEG")):
                p = self.params.params[name]
                p.put(max(p.lo, min(p.hi, math.degrees(eta[i]))))
        if not msg.type_mask & mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            self.settings.hover_thrust_n = max(0.0, min(1.0, msg.thrust)) * 3 * self.profile.airframe.f_max_n

    def time_usec(self) -> int:
        return self.sensor_time_usec or 0

    def stream_messages(self, msg_id: int) -> list:
        t_ms = (self.sensor_time_usec or 0) // 1000
        eta, omega = self.eta, self.omega
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            return [mav.MAVLink_attitude_message(t_ms, *eta, *omega)]
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return [mav.MAVLink_attitude_quaternion_message(t_ms, *euler_to_quat(eta), *omega)]
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE_TARGET:
            sp = self.setpoint()
            thrust = sp.thrust_n / (3 * self.profile.airframe.f_max_n)
            return [mav.MAVLink_attitude_target_message(t_ms, 0, list(euler_to_quat(sp.eta_rad)), 0.0, 0.0, 0.0,
                                                        thrust)]
        if msg_id == mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            return [self._servo_output_raw()]
        if msg_id == mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            out = self.output
            if out is None:
                return []
            s_norm = math.sqrt(sum(x * x for x in out.sliding))
            msgs = [mav.MAVLink_named_value_float_message(t_ms, b"lambda1", out.lambda_hat[0]),
                    mav.MAVLink_named_value_float_message(t_ms, b"lambda2", out.lambda_hat[1]),
                    mav.MAVLink_named_value_float_message(t_ms, b"s_norm", s_norm),
                    mav.MAVLink_named_value_float_message(t_ms, b"tilt_cmd", math.degrees(out.tilt_cmd_rad))]
            if self.sim_tilt_deg is not None:
                msgs.append(mav.MAVLink_named_value_float_message(t_ms, b"sim_tilt", self.sim_tilt_deg))
            return msgs
        if msg_id == mav.MAVLINK_MSG_ID_DEBUG_VECT:
            out = self.output
            if out is None:
                return []
            return [mav.MAVLink_debug_vect_message(b"forces_n", self.sensor_time_usec or 0, *out.forces_n)]
        if msg_id == MSG_HIL_STATE_QUATERNION:
            return [self.truth_msg] if self.truth_msg is not None else []
        return []

    def _servo_output_raw(self):
        af = self.profile.airframe
        out = self.output
        pwm = [1000, 1000, 1000, 1500]
        if out is not None and self.armed and not self.failsafe:
            for i in range(3):
                pwm[i] = int(1000 + 1000 * max(0.0, min(1.0, out.forces_n[i] / af.f_max_n)))
            pwm[3] = int(1500 + 500 * max(-1.0, min(1.0, out.tilt_cmd_rad / math.radians(af.tilt_max_deg))))
        return mav.MAVLink_servo_output_raw_message((self.sensor_time_usec or 0) & 0xFFFFFFFF, 0, *pwm,
                                                    0, 0, 0, 0)

    # --- main loop --------------------------------------------------------------------------------
    def _hello_sim(self, state: int) -> None:
        """A heartbeat on the sim link, so the sim learns (or re-learns) where we are."""
        self.sim.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_TRICOPTER, mav.MAV_AUTOPILOT_GENERIC, 0, 0, state, 3))

    def fetch_sim_parameters(self, timeout_s: float = 2.0) -> None:
        """Ask the sim for its SIM_ parameters before serving GCSs, so param_count stays fixed."""
        deadline = time.monotonic() + timeout_s
        next_ask = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_ask:
                self._hello_sim(mav.MAV_STATE_BOOT)
                self.sim.send(mav.MAVLink_param_request_list_message(1, SIM_COMPONENT_ID))
                next_ask = time.monotonic() + 0.3
            select.select([self.sim.sock], [], [], 0.05)
            for msg in self.sim.recv():
                if msg.get_type() == "PARAM_VALUE":
                    self._on_sim_message(msg)
            if self._sim_params_total is not None and len(self.params.remote) >= self._sim_params_total:
                return
        self.log("simulator did not list its parameters; SIM_* parameters unavailable")

    def _check_failsafe(self, now_s: float) -> None:
        if self.failsafe or self.last_sensor_wall_s is None:
            return
        if now_s - self.last_sensor_wall_s > self.settings.failsafe_timeout_ms * 1e-3:
            self.failsafe = True
            self.failsafe_count += 1
            self.server.statustext("failsafe: no sensor data, motors idle", mav.MAV_SEVERITY_CRITICAL)
            self.log("failsafe: no sensor data, motors idle")
            if not self.lockstep:
                self.sim.send(mav.MAVLink_hil_actuator_controls_message(self.time_usec(), [0.0] * 16, 0, 0))

    def _service_sockets(self, timeout_s: float, spin_s: float = 0.0) -> None:
        socks = [self.sim.sock] + [g.link.sock for g in self.server.links]
        readable = wait_readable(socks, max(0.0, timeout_s), spin_s)
        if self.sim.sock in readable or not readable:
            for msg in self.sim.recv(64):
                self._on_sim_message(msg)
        for i, g in enumerate(self.server.links):
            if g.link.sock in readable:
                self.server.poll(i)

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
        next_hello = 0.0
        while self.running:
            now = time.monotonic()
            if now >= next_hello:  # let the sim learn our address (and re-learn it after a restart)
                if self.sensor_time_usec is None or self.failsafe:
                    self._hello_sim(mav.MAV_STATE_STANDBY)
                next_hello = now + 0.5
            self.server.wall_tick(now)
            self._check_failsafe(now)
            if self.lockstep:
                self._service_sockets(0.02, self.spin_s)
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
        if self.last_sensor is None or self.failsafe:
            return
        controls = self.control_step(DT_S)
        self.sim.send(mav.MAVLink_hil_actuator_controls_message(self.time_usec(), controls, 0, 0))
        self.server.stream_tick(self._realtime_clock_s)
