"""The autopilot's MAVLink side, one module per protocol (see `server.py`)."""
from .server import GcsServer

__all__ = ["GcsServer"]
