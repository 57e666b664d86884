"""Frequency weightings of EN 12299 / ISO 8041 and the EN 12299 comfort scale.

``wb`` is the vertical weighting W_b, ``wd`` the horizontal W_d; both are the complex
frequency responses ``K H_h H_l H_t H_s`` evaluated at ``s = i 2 pi f``:

    H_h = s^2 / (s^2 + w1 s / Q1 + w1^2)                       (high-pass, band limit)
    H_l = w2^2 / (s^2 + w2 s / Q2 + w2^2)                      (low-pass, band limit)
    H_t = (1 + s / w3) / (1 + s / (Q4 w4) + s^2 / w4^2)        (acceleration-velocity)
    H_s = (s^2 + w5 s / Q5 + w5^2) / (s^2 + w6 s / Q6 + w6^2)  (upward step, W_b only)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError


@dataclass(frozen=True)
class WeightingCoefficients:
    """Corner frequencies (Hz), quality factors and gain of one weighting."""

    f1_hz: float
    f2_hz: float
    f3_hz: float
    f4_hz: float
    q4: float
    gain: float
    f5_hz: float | None = None
    f6_hz: float | None = None
    q5: float | None = None
    q6: float | None = None
    q1: float = 1.0 / math.sqrt(2.0)
    q2: float = 1.0 / math.sqrt(2.0)


#: EN 12299 / ISO 8041 W_b (vertical).
WB = WeightingCoefficients(f1_hz=0.4, f2_hz=100.0, f3_hz=16.0, f4_hz=16.0, q4=0.55,
                           gain=1.024, f5_hz=2.5, f6_hz=4.0, q5=0.9, q6=0.95)
#: EN 12299 / ISO 8041 W_d (lateral and longitudinal).
WD = WeightingCoefficients(f1_hz=0.4, f2_hz=100.0, f3_hz=2.0, f4_hz=2.0, q4=0.63, gain=1.0)


def _check_freq(freq_hz: ArrayLike) -> NDArray[np.float64]:
    try:
        f = np.asarray(freq_hz, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError("freq_hz", freq_hz, "must be numbers in Hz") from None
    if not np.all(np.isfinite(f)) or np.any(f < 0.0):
        raise ParameterError("freq_hz", f[~(np.isfinite(f) & (f >= 0.0))].tolist(),
                             "frequencies must be finite and >= 0 Hz")
    return f


def weighting_response(freq_hz: ArrayLike,
                       coeffs: WeightingCoefficients) -> NDArray[np.complex128]:
    """Complex response of a weighting with the given coefficients.

    Parameters
    ----------
    freq_hz : array_like
        Frequencies, Hz (>= 0, any shape).
    coeffs : WeightingCoefficients
        The weighting.

    Returns
    -------
    ndarray of complex, the shape of ``freq_hz``.
    """
    f = _check_freq(freq_hz)
    s = cast(NDArray[np.complex128], 2j * np.pi * f)
    w1, w2, w3, w4 = (2.0 * np.pi * v for v in (coeffs.f1_hz, coeffs.f2_hz, coeffs.f3_hz,
                                                 coeffs.f4_hz))
    h = s**2 / (s**2 + w1 * s / coeffs.q1 + w1**2)
    h = h * w2**2 / (s**2 + w2 * s / coeffs.q2 + w2**2)
    h = h * (1.0 + s / w3) / (1.0 + s / (coeffs.q4 * w4) + s**2 / w4**2)
    if (coeffs.f5_hz is not None and coeffs.f6_hz is not None and coeffs.q5 is not None
            and coeffs.q6 is not None):
        w5, w6 = 2.0 * np.pi * coeffs.f5_hz, 2.0 * np.pi * coeffs.f6_hz
        h = h * (s**2 + w5 * s / coeffs.q5 + w5**2) / (s**2 + w6 * s / coeffs.q6 + w6**2)
    return coeffs.gain * h


def wb(freq_hz: ArrayLike) -> NDArray[np.complex128]:
    """EN 12299 / ISO 8041 vertical weighting W_b (complex), at ``freq_hz`` (Hz)."""
    return weighting_response(freq_hz, WB)


def wd(freq_hz: ArrayLike) -> NDArray[np.complex128]:
    """EN 12299 / ISO 8041 horizontal weighting W_d (complex), at ``freq_hz`` (Hz)."""
    return weighting_response(freq_hz, WD)


#: EN 12299 comfort scale: (upper bound, label), the last bound open.
COMFORT_SCALE: tuple[tuple[float, str], ...] = (
    (1.5, "very comfortable"),
    (2.5, "comfortable"),
    (3.5, "medium"),
    (4.5, "uncomfortable"),
    (math.inf, "very uncomfortable"),
)


def comfort_class(c_i: float) -> str:
    """EN 12299 label of a comfort index (< 1.5 very comfortable ... >= 4.5 very uncomfortable).

    Raises
    ------
    ParameterError
        If ``c_i`` is negative or not a finite number.
    """
    try:
        value = float(c_i)
    except (TypeError, ValueError):
        raise ParameterError("comfort_index", c_i, "must be a number") from None
    if not math.isfinite(value) or value < 0.0:
        raise ParameterError("comfort_index", c_i, "must be a finite number >= 0")
    for bound, label in COMFORT_SCALE:
        if value < bound:
            return label
    return COMFORT_SCALE[-1][1]  # pragma: no cover


def comfort_class_or_na(c_i: Any) -> str:
    """:func:`comfort_class`, or ``"n/a"`` for a missing value (NaN, None, not a number),
    as the tables and status lines show it."""
    try:
        return comfort_class(c_i)
    except ParameterError:
        return "n/a"
