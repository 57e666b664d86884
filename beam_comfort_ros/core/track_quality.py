"""EN 13848-5 track quality: standard deviation of the longitudinal level per wavelength band.

``sigma = sqrt(integral of S_z(Omega) dOmega)`` over ``2 pi / lambda_max < Omega <=
2 pi / lambda_min`` (one-sided S_z in m^2/(rad/m)), in mm, for

- D1: 3 m < lambda <= 25 m,
- D2: 25 m < lambda <= 70 m,

from the headline spectrum (:class:`~.headline.HeadlineSpectrum`), with the 95 % interval of
its :meth:`~.headline.HeadlineSpectrum.linear_functional` (sigma^2 is linear in S).

Coverage
    A band is measured at speed ``v`` only when its temporal frequencies ``f = v / lambda``
    lie inside ``estimation.band_hz``: ``v / lambda_max >= f_lo`` and ``v / lambda_min <= f_hi``.
    Otherwise sigma is NaN and :attr:`TrackQuality.notes` says which end is missing (a value
    extrapolated from the ORE fit would look measured and is not).

The integral is Simpson's rule in log Omega on :data:`QUADRATURE_POINTS` points (relative
error below 1e-5 for the ORE and power-law spectra, tested against their closed forms).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError

#: EN 13848-5 wavelength bands (lambda_min, lambda_max], m
D1_M: tuple[float, float] = (3.0, 25.0)
D2_M: tuple[float, float] = (25.0, 70.0)
QUADRATURE_POINTS = 201


@lru_cache(maxsize=16)
def band_quadrature(wavelength_min_m: float, wavelength_max_m: float,
                    points: int = QUADRATURE_POINTS
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Nodes (rad/m) and Simpson weights (rad/m, in log Omega) of ``integral dOmega`` over
    the band (read-only arrays, cached)."""
    lo, hi = float(wavelength_min_m), float(wavelength_max_m)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ParameterError("wavelength_m", [wavelength_min_m, wavelength_max_m],
                             "need 0 < lambda_min < lambda_max (finite, m)")
    if points < 3:
        raise ParameterError("points", points, "need at least 3")
    n = int(points) | 1  # Simpson needs an odd count
    # Simpson's rule in x = log Omega: integral S dOmega = integral S Omega dx
    x = np.linspace(math.log(2 * math.pi / hi), math.log(2 * math.pi / lo), n)
    om = np.exp(x)
    h = x[1] - x[0]
    simpson = np.ones(n)
    simpson[1:-1:2] = 4.0
    simpson[2:-1:2] = 2.0
    w = simpson * h / 3.0 * om
    om.setflags(write=False)
    w.setflags(write=False)
    return om, w


def band_sigma(spatial_psd: Callable[[NDArray[np.float64]], NDArray[np.float64]],
               wavelength_min_m: float, wavelength_max_m: float) -> float:
    """sigma of ``spatial_psd`` (Omega rad/m -> m^2/(rad/m)) over the band, m."""
    om, w = band_quadrature(wavelength_min_m, wavelength_max_m)
    return float(math.sqrt(float(w @ np.asarray(spatial_psd(om), dtype=float))))


def band_coverage(wavelength_min_m: float, wavelength_max_m: float, speed_mps: float,
                  band_hz: tuple[float, float]) -> str | None:
    """None when ``f = v / lambda`` lies in ``band_hz`` over the whole band, else why not."""
    lo_hz, hi_hz = float(band_hz[0]), float(band_hz[1])
    if not (math.isfinite(speed_mps) and speed_mps > 0):
        return f"no speed ({speed_mps!r} m/s)"
    f_long = speed_mps / wavelength_max_m
    f_short = speed_mps / wavelength_min_m
    name = f"{wavelength_min_m:g}-{wavelength_max_m:g} m"
    if f_long < lo_hz:
        return (f"{name} not covered at {speed_mps:.1f} m/s: {wavelength_max_m:g} m is "
                f"{f_long:.2f} Hz, below estimation.band_hz low edge {lo_hz:g} Hz")
    if f_short > hi_hz:
        return (f"{name} not covered at {speed_mps:.1f} m/s: {wavelength_min_m:g} m is "
                f"{f_short:.1f} Hz, above estimation.band_hz high edge {hi_hz:g} Hz")
    return None


@dataclass(frozen=True)
class TrackQuality:
    """EN 13848-5 longitudinal level of one window (NaN where not covered).

    Attributes
    ----------
    sigma_d1_mm, sigma_d2_mm : float
        sigma in D1 (3-25 m) and D2 (25-70 m), mm.
    sigma_d1_ci95, sigma_d2_ci95 : (float, float)
        95 % intervals, mm.
    notes : tuple of str
        Why a band is NaN.
    """

    sigma_d1_mm: float
    sigma_d2_mm: float
    sigma_d1_ci95: tuple[float, float]
    sigma_d2_ci95: tuple[float, float]
    notes: tuple[str, ...]


def track_quality(spectrum: object, speed_mps: float, band_hz: tuple[float, float],
                  level: float = 0.95) -> TrackQuality:
    """sigma_D1, sigma_D2 (mm) of a :class:`~.headline.HeadlineSpectrum` at ``speed_mps``."""
    out: list[tuple[float, tuple[float, float]]] = []
    notes = []
    for lam in (D1_M, D2_M):
        why = band_coverage(lam[0], lam[1], speed_mps, band_hz)
        if why is not None:
            notes.append(why)
            out.append((math.nan, (math.nan, math.nan)))
            continue
        om, w = band_quadrature(*lam)
        e, lo, hi = spectrum.linear_functional(om, w, level)  # type: ignore[attr-defined]
        out.append((1e3 * math.sqrt(float(e)),
                    (1e3 * math.sqrt(float(lo)), 1e3 * math.sqrt(float(hi)))))
    return TrackQuality(sigma_d1_mm=out[0][0], sigma_d2_mm=out[1][0],
                        sigma_d1_ci95=out[0][1], sigma_d2_ci95=out[1][1], notes=tuple(notes))
