"""Spherical geodesy for positions along the line (mean Earth radius; metres, degrees).

Accurate to ~0.3 % in distance against the ellipsoid, far below what a section or a GNSS fix
of a train needs.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError

#: mean Earth radius (IUGG), m
EARTH_RADIUS_M = 6_371_008.8


def _check(latitude_deg: float, longitude_deg: float) -> None:
    for name, value, lim in (("latitude_deg", latitude_deg, 90.0),
                             ("longitude_deg", longitude_deg, 180.0)):
        if not (math.isfinite(value) and abs(value) <= lim):
            raise ParameterError(name, value, f"must lie in [-{lim:g}, {lim:g}]")


def destination(latitude_deg: float, longitude_deg: float, bearing_deg: float,
                distance_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points ``distance_m`` along the great circle leaving ``(lat, lon)`` at ``bearing_deg``
    (clockwise from north); degrees."""
    _check(latitude_deg, longitude_deg)
    if not math.isfinite(bearing_deg):
        raise ParameterError("bearing_deg", bearing_deg, "must be finite")
    d = np.asarray(distance_m, dtype=float) / EARTH_RADIUS_M
    p1, l1, th = map(math.radians, (latitude_deg, longitude_deg, bearing_deg))
    p2 = np.arcsin(math.sin(p1) * np.cos(d) + math.cos(p1) * np.sin(d) * math.cos(th))
    l2 = l1 + np.arctan2(math.sin(th) * np.sin(d) * math.cos(p1),
                         np.cos(d) - math.sin(p1) * np.sin(p2))
    lon = (np.degrees(l2) + 540.0) % 360.0 - 180.0
    return np.degrees(p2), lon


def bearing_deg(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Initial great-circle bearing from point 1 to point 2, degrees clockwise from north."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dl = math.radians(lon2_deg - lon1_deg)
    y = math.sin(dl) * math.cos(p2)
    x = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    return math.degrees(math.atan2(y, x)) % 360.0


def distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Great-circle (haversine) distance, m."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dp, dl = p2 - p1, math.radians(lon2_deg - lon1_deg)
    h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(h)))
