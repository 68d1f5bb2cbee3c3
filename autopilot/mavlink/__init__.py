"""The autopilot's MAVLink side, one module per protocol (see `server.py`)."""
from .server import GcsServer, MSG_HIL_STATE_QUATERNION

__all__ = ["GcsServer", "MSG_HIL_STATE_QUATERNION"]
