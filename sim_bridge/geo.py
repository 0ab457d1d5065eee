"""Local NED <-> latitude/longitude about a reference point, as PX4 projects them
(src/lib/geo/geo.cpp, ``MapProjection``: azimuthal equidistant on a sphere of radius
6 371 km), so positions, waypoints and GLOBAL_INT setpoints agree with a real PX4's to the
millimetre over the ranges a multicopter flies."""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6_371_000.0


class MapProjection:
    """The projection about (lat0, lon0) in degrees."""

    def __init__(self, lat0_deg: float, lon0_deg: float) -> None:
        self.lat0 = math.radians(lat0_deg)
        self.lon0 = math.radians(lon0_deg)
        self.sin0 = math.sin(self.lat0)
        self.cos0 = math.cos(self.lat0)

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north, east) in metres of a point given in degrees."""
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        s, c = math.sin(lat), math.cos(lat)
        cdl = math.cos(lon - self.lon0)
        arg = min(max(self.sin0 * s + self.cos0 * c * cdl, -1.0), 1.0)
        ang = math.acos(arg)
        k = 1.0 if abs(ang) < 1e-12 else ang / math.sin(ang)
        x = k * (self.cos0 * s - self.sin0 * c * cdl) * EARTH_RADIUS_M
        y = k * c * math.sin(lon - self.lon0) * EARTH_RADIUS_M
        return x, y

    def reproject(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(lat, lon) in degrees of a local (north, east) point."""
        xr, yr = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
        c = math.hypot(xr, yr)
        if c < 1e-15:
            return math.degrees(self.lat0), math.degrees(self.lon0)
        sc, cc = math.sin(c), math.cos(c)
        lat = math.asin(cc * self.sin0 + xr * sc * self.cos0 / c)
        lon = self.lon0 + math.atan2(yr * sc, c * self.cos0 * cc - xr * self.sin0 * sc)
        return math.degrees(lat), math.degrees(lon)
