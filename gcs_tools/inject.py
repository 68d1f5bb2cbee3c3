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
