"""Fault injection over standard MAVLink: MAV_CMD_INJECT_FAILURE (DESIGN §5).

The stuck angle and the motor-loss factor are simulator parameters (SIM_SRV_STK_*,
SIM_MOT_LOSS_F) set just before the command, so any GCS can do the same by hand.
"""
from __future__ import annotations

from .connection import CommandResult, GcsClient, GcsError, mav

SERVO, MOTOR = mav.FAILURE_UNIT_SYSTEM_SERVO, mav.FAILURE_UNIT_SYSTEM_MOTOR


def _set(client: GcsClient, name: str, value: float) -> None:
    _, reason = client.param_set(name, value)
    if reason:
        raise GcsError(f"{name}={value:g} refused: {reason}")


def configure_servo_stuck(client: GcsClient, angle_deg: float | None) -> None:
    """Where a stuck servo will hold: `angle_deg`, or None for wherever it is at that instant."""
    if angle_deg is None:
        _set(client, "SIM_SRV_STK_EN", 0)
    else:
        _set(client, "SIM_SRV_STK_DEG", angle_deg)
        _set(client, "SIM_SRV_STK_EN", 1)


def send_servo_stuck(client: GcsClient, instance: int = 1) -> CommandResult:
    return client.command(mav.MAV_CMD_INJECT_FAILURE, (SERVO, mav.FAILURE_TYPE_STUCK, instance))


def servo_stuck(client: GcsClient, instance: int = 1, angle_deg: float | None = None) -> CommandResult:
    configure_servo_stuck(client, angle_deg)
    return send_servo_stuck(client, instance)


def motor_loss(client: GcsClient, instance: int, factor: float) -> CommandResult:
    """factor = remaining thrust fraction; 0 switches the motor off (FAILURE_TYPE_OFF)."""
    if factor <= 0.0:
        return client.command(mav.MAV_CMD_INJECT_FAILURE, (MOTOR, mav.FAILURE_TYPE_OFF, instance))
    _set(client, "SIM_MOT_LOSS_F", factor)
    return client.command(mav.MAV_CMD_INJECT_FAILURE, (MOTOR, mav.FAILURE_TYPE_WRONG, instance))


def clear(client: GcsClient) -> CommandResult:
    return client.command(mav.MAV_CMD_INJECT_FAILURE, (SERVO, mav.FAILURE_TYPE_OK, 0))


def apply_fault(client: GcsClient, fault, configured: bool = False) -> int:
    """One scenario fault (`sim.scenario`'s FaultSpec) now. `configured`: the SIM_ parameters were set ahead,
    so only the command is sent (no latency)."""
    if fault.kind == "servo_stuck":
        if configured:
            return send_servo_stuck(client, fault.instance)
        return servo_stuck(client, fault.instance, fault.angle_deg)
    if fault.kind == "motor_loss":
        return motor_loss(client, fault.instance, fault.factor)
    if fault.kind == "motor_off":
        return motor_loss(client, fault.instance, 0.0)
    return clear(client)


class FaultInjector:
    """A scenario's faults, injected when the vehicle's clock reaches their times. The next stuck angle is
    set ahead (SIM_SRV_STK_*), so that when it is due the injection is a single command: its latency in sim
    time is one command's round trip at the lockstep's speed, not three."""

    def __init__(self, client: GcsClient, faults):
        self.client = client
        self.pending = sorted(faults, key=lambda f: f.t_s)
        self.configured = self._configure_next()

    def _configure_next(self):
        upcoming = [f for f in self.pending if f.kind == "servo_stuck"]
        if not upcoming:
            return None
        configure_servo_stuck(self.client, upcoming[0].angle_deg)
        return upcoming[0]

    def inject_due(self, sim_time_s: float) -> None:
        """Every fault due by `sim_time_s`, in time order; raises GcsError when one is refused."""
        while self.pending and sim_time_s >= self.pending[0].t_s:
            fault = self.pending.pop(0)
            result = apply_fault(self.client, fault, configured=fault is self.configured)
            if result != mav.MAV_RESULT_ACCEPTED:
                raise GcsError(f"fault {fault.kind} at {fault.t_s:g}s refused: MAV_RESULT {result}")
            if fault is self.configured:
                self.configured = self._configure_next()
