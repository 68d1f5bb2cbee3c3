"""Local NED about a home point <-> WGS84 (DESIGN §10): flat earth, which is exact to millimetres
over the few hundred metres a SITL flight covers.

Shared by the simulator (GPS, HIL_STATE_QUATERNION) and the autopilot (mission items, telemetry).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6378137.0  # WGS84 equatorial radius
DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4's SITL home (Zürich), altitude AMSL in m


@dataclass(frozen=True)
class GeoPoint:
    lat_deg: float
    lon_deg: float
    alt_m: float  # above mean sea level


def parse_home(text: str) -> GeoPoint:
    """`LAT,LON,ALT_M` (the `tri-sim --home` flag); a clear ValueError for anything else."""
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--home must be LAT,LON,ALT_M (degrees, degrees, metres), got '{text}'") from None
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
        raise ValueError(f"--home values must be finite numbers, got '{text}'")
    if not (-85.0 <= lat <= 85.0 and -180.0 <= lon <= 180.0 and -500.0 <= alt <= 9000.0):
        raise ValueError(f"--home out of range (lat ±85°, lon ±180°, alt −500..9000 m), got '{text}'")
    return GeoPoint(lat, lon, alt)


def geodetic_from_ned(ned_m, home: GeoPoint) -> GeoPoint:
    return GeoPoint(*geodetic_deg(*ned_m, home.lat_deg, home.lon_deg, home.alt_m))


def geodetic_deg(n_m: float, e_m: float, d_m: float, lat0_deg: float, lon0_deg: float, alt0_m: float):
    """`geodetic_from_ned` on plain numbers, (lat °, lon °, alt m AMSL): compiled code calls it too."""
    lat = lat0_deg + math.degrees(n_m / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(e_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, lon, alt0_m - d_m


def ned_from_geodetic(point: GeoPoint, home: GeoPoint) -> tuple[float, float, float]:
    return ned_m(point.lat_deg, point.lon_deg, point.alt_m, home.lat_deg, home.lon_deg, home.alt_m)


def ned_m(lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float, lon0_deg: float, alt0_m: float):
    """`ned_from_geodetic` on plain numbers, (n, e, d) m: compiled code calls it too."""
    n = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return n, e, alt0_m - alt_m
