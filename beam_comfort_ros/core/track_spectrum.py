"""ORE B176 vertical track irregularity spectrum.

One-sided in spatial frequency Omega (rad/m):

    S(Omega) = A_v Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2))   [m^2/(rad/m)]

with A_v in m rad. ``ore_shape`` is ``g(Omega) = S / A_v`` in (rad/m)^-2, the shape the
estimator fits A_v against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError

OMEGA_C_RAD_M = 0.8246
OMEGA_R_RAD_M = 0.0206

ORE_LOW_A_V_M_RAD = 4.032e-7
ORE_MID_A_V_M_RAD = 6.0e-7
ORE_HIGH_A_V_M_RAD = 1.080e-6


@dataclass(frozen=True)
class OrePreset:
    """A named ORE track level."""

    name: str
    a_v_m_rad: float


ORE_LOW = OrePreset("ORE low", ORE_LOW_A_V_M_RAD)
ORE_MID = OrePreset("ORE mid", ORE_MID_A_V_M_RAD)
ORE_HIGH = OrePreset("ORE high", ORE_HIGH_A_V_M_RAD)
ORE_PRESETS: tuple[OrePreset, ...] = (ORE_LOW, ORE_MID, ORE_HIGH)


def _positive(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a number") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ParameterError(name, value, "must be a finite number > 0")
    return v


def _corners(omega_c_rad_m: float, omega_r_rad_m: float) -> tuple[float, float]:
    wc = _positive("track.omega_c_rad_m", omega_c_rad_m)
    wr = _positive("track.omega_r_rad_m", omega_r_rad_m)
    if wr >= wc:
        raise ParameterError("track.omega_r_rad_m", omega_r_rad_m,
                             f"must be below track.omega_c_rad_m={wc:g}")
    return wc, wr


def _omega(omega_rad_m: ArrayLike) -> NDArray[np.float64]:
    try:
        om = np.asarray(omega_rad_m, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError("omega_rad_m", omega_rad_m, "must be numbers in rad/m") from None
    if not np.all(np.isfinite(om)) or np.any(om < 0.0):
        raise ParameterError("omega_rad_m", om[~(np.isfinite(om) & (om >= 0))].tolist(),
                             "spatial frequencies must be finite and >= 0 rad/m")
    return om


def ore_shape(omega_rad_m: ArrayLike, omega_c_rad_m: float = OMEGA_C_RAD_M,
              omega_r_rad_m: float = OMEGA_R_RAD_M) -> NDArray[np.float64]:
    """``g(Omega) = Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2))``, (rad/m)^-2.

    Parameters
    ----------
    omega_rad_m : array_like
        Spatial frequencies Omega, rad/m (>= 0).
    omega_c_rad_m, omega_r_rad_m : float
        ORE corner spatial frequencies, rad/m (0 < Omega_r < Omega_c).
    """
    wc, wr = _corners(omega_c_rad_m, omega_r_rad_m)
    om2 = _omega(omega_rad_m) ** 2
    return wc * wc / ((om2 + wr * wr) * (om2 + wc * wc))


def ore_psd(omega_rad_m: ArrayLike, a_v_m_rad: float, omega_c_rad_m: float = OMEGA_C_RAD_M,
            omega_r_rad_m: float = OMEGA_R_RAD_M) -> NDArray[np.float64]:
    """One-sided ORE B176 vertical irregularity PSD ``A_v g(Omega)``, m^2/(rad/m).

    Parameters
    ----------
    omega_rad_m : array_like
        Spatial frequencies Omega, rad/m.
    a_v_m_rad : float
        Track level A_v, m rad (ORE low 4.032e-7, mid 6.0e-7, high 1.080e-6).
    """
    a_v = _positive("track.a_v_m_rad", a_v_m_rad)
    return a_v * ore_shape(omega_rad_m, omega_c_rad_m, omega_r_rad_m)


def _shape_primitive(omega: float, wc: float, wr: float) -> float:
    # g = wc^2/(wc^2 - wr^2) [1/(W^2 + wr^2) - 1/(W^2 + wc^2)]
    return wc * wc / (wc * wc - wr * wr) * (math.atan(omega / wr) / wr
                                            - math.atan(omega / wc) / wc)


def band_sigma_m(a_v_m_rad: float, wavelength_min_m: float, wavelength_max_m: float,
                 omega_c_rad_m: float = OMEGA_C_RAD_M,
                 omega_r_rad_m: float = OMEGA_R_RAD_M) -> float:
    """Standard deviation of the ORE irregularity within a wavelength band (closed form).

    ``sigma^2 = integral of S(Omega) dOmega`` over ``2 pi / lambda_max <= Omega <=
    2 pi / lambda_min``.

    Parameters
    ----------
    a_v_m_rad : float
        Track level A_v, m rad.
    wavelength_min_m, wavelength_max_m : float
        Band edges, m (0 < min < max).

    Returns
    -------
    float
        sigma, m.
    """
    lo = _positive("wavelength_min_m", wavelength_min_m)
    hi = _positive("wavelength_max_m", wavelength_max_m)
    if lo >= hi:
        raise ParameterError("wavelength_min_m", wavelength_min_m,
                             f"must be below wavelength_max_m={hi:g} m")
    a_v = _positive("track.a_v_m_rad", a_v_m_rad)
    wc, wr = _corners(omega_c_rad_m, omega_r_rad_m)
    om_hi, om_lo = 2.0 * math.pi / lo, 2.0 * math.pi / hi
    var = a_v * (_shape_primitive(om_hi, wc, wr) - _shape_primitive(om_lo, wc, wr))
    return math.sqrt(var)
