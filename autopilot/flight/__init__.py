"""Flight logic as pure state machines: modes (PX4 encoding), missions, geofence and rally points, the
navigator (where to fly) and the commander (arming, modes, failsafes). No sockets, no clocks."""
