"""The part of ``estimation.band_hz`` a recording can support.

A journal-box accelerometer sampled at ``fs`` carries nothing above the Nyquist frequency
``fs / 2``, and its anti-alias filter already cuts below it: the usable top of the spectrum is
taken as :data:`USABLE_FRACTION` ``* fs`` (40 % of the sample rate, 80 % of Nyquist, where an
IMU's anti-alias filter usually ends its flat pass band; the synthetic recordings of
:mod:`.synth` model an ideal filter there). A fit band reaching above it is clipped to it, and
the estimate says so; a band lying wholly above it leaves nothing to fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ParameterError

#: usable top of a recording's spectrum, as a fraction of its sample rate
USABLE_FRACTION = 0.4


@dataclass(frozen=True)
class UsableBand:
    """The band a fit uses at one sample rate.

    Attributes
    ----------
    band_hz : (float, float) or None
        ``[low, high]`` Hz actually fitted; None when nothing of the band is usable.
    note : str
        Empty when the configured band is used as it is; else what was clipped (or why
        nothing is left), in words.
    """

    band_hz: tuple[float, float] | None
    note: str = ""


def usable_band(band_hz: tuple[float, float], sample_rate_hz: float) -> UsableBand:
    """Clip ``band_hz`` to what a recording at ``sample_rate_hz`` supports.

    Parameters
    ----------
    band_hz : (float, float)
        Configured fit band ``[low, high]``, Hz (``estimation.band_hz``), low < high.
    sample_rate_hz : float
        Sample rate of the journal boxes, Hz (> 0).

    Returns
    -------
    UsableBand
        The band unchanged (empty note) when ``high <= USABLE_FRACTION * fs``; clipped to
        ``[low, USABLE_FRACTION * fs]`` with a note when ``low`` is below that; None with a
        note when the whole band lies above it.
    """
    lo, hi = float(band_hz[0]), float(band_hz[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ParameterError("estimation.band_hz", [lo, hi], "must be finite, 0 <= low < high")
    fs = float(sample_rate_hz)
    if not (math.isfinite(fs) and fs > 0):
        raise ParameterError("sample_rate_hz", sample_rate_hz, "must be a positive number")
    top = USABLE_FRACTION * fs
    if hi <= top:
        return UsableBand((lo, hi))
    limit = (f"{top:g} Hz that journal boxes sampled at {fs:g} Hz support "
             f"({USABLE_FRACTION:.0%} of the rate, Nyquist {fs / 2:g} Hz)")
    if lo >= top:
        return UsableBand(None, f"estimation.band_hz=[{lo:g}, {hi:g}] Hz lies above the "
                          f"{limit}: nothing to fit")
    return UsableBand((lo, top), f"estimation.band_hz=[{lo:g}, {hi:g}] Hz clipped to "
                      f"[{lo:g}, {top:g}] Hz, the {limit}")
