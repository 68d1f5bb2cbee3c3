"""Fault injection over standard MAVLink: MAV_CMD_INJECT_FAILURE (DESIGN §5).

The stuck angle and the motor-loss factor are simulator parameters (SIM_SRV_STK_*,
SIM_MOT_LOSS_F) set just before the command, so any GCS can do the same by hand; so is
the sim time the fault takes effect at (SIM_FLT_AT_S, 0 = at once).
"""
from __future__ import annotations

from .connection import CommandResult, GcsClient, GcsError, mav

SERVO, MOTOR = mav.FAILURE_UNIT_SYSTEM_SERVO, mav.FAILURE_UNIT_SYSTEM_MOTOR


def _set(client: GcsClient, name: str, value: float) -> None:
    _, reason = client.param_set(name, value)
    if reason:
        raise GcsError(f"{name}={value:g} refused: {reason}")


def servo_stuck(client: GcsClient, instance: int = 1, angle_deg: float | None = None) -> CommandResult:
    """The servo stuck at `angle_deg` (SIM_SRV_STK_*), or None for wherever it is at that instant."""
    if angle_deg is None:
        _set(client, "SIM_SRV_STK_EN", 0)
    else:
        _set(client, "SIM_SRV_STK_DEG", angle_deg)
        _set(client, "SIM_SRV_STK_EN", 1)
    return client.command(mav.MAV_CMD_INJECT_FAILURE, (SERVO, mav.FAILURE_TYPE_STUCK, instance))


def motor_loss(client: GcsClient, instance: int, factor: float) -> CommandResult:
    """factor = remaining thrust fraction; 0 switches the motor off (FAILURE_TYPE_OFF)."""
    if factor <= 0.0:
        return client.command(mav.MAV_CMD_INJECT_FAILURE, (MOTOR, mav.FAILURE_TYPE_OFF, instance))
    _set(client, "SIM_MOT_LOSS_F", factor)
    return client.command(mav.MAV_CMD_INJECT_FAILURE, (MOTOR, mav.FAILURE_TYPE_WRONG, instance))


def clear(client: GcsClient) -> CommandResult:
    return client.command(mav.MAV_CMD_INJECT_FAILURE, (SERVO, mav.FAILURE_TYPE_OK, 0))


def apply_fault(client: GcsClient, fault) -> int:
    """One scenario fault (`sim.scenario`'s InjectedFault), taking effect at SIM_FLT_AT_S or now."""
    if fault.kind == "servo_stuck":
        return servo_stuck(client, fault.instance, fault.angle_deg)
    if fault.kind == "motor_loss":
        return motor_loss(client, fault.instance, fault.factor)
    if fault.kind == "motor_off":
        return motor_loss(client, fault.instance, 0.0)
    return clear(client)


def schedule(client: GcsClient, faults) -> None:
    """A scenario's faults, sent ahead in time order, each with SIM_FLT_AT_S set to its time: the sim applies
    each at its own sim time, so when it happens does not depend on how far the GCS lags a fast lockstep.
    Raises GcsError when one is refused."""
    for fault in sorted(faults, key=lambda f: f.t_s):
        result = at(client, fault.t_s, lambda: apply_fault(client, fault))
        if result != mav.MAV_RESULT_ACCEPTED:
            raise GcsError(f"fault {fault.kind} at {fault.t_s:g}s refused: MAV_RESULT {result}")


def at(client: GcsClient, t_s: float, send):
    """`send()`'s injection, taking effect at sim time `t_s` (at once if that has passed); SIM_FLT_AT_S is 0 after."""
    _set(client, "SIM_FLT_AT_S", t_s)
    try:
        return send()
    finally:
        _set(client, "SIM_FLT_AT_S", 0)
