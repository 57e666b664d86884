"""Train speed from the delay between the front and rear journal boxes.

Both journal boxes run over the same rail, the rear one ``tau = l / v`` later, so the rear
acceleration is the front one delayed by ``tau`` (plus independent noise). From Welch segments
of the two channels cut at (nearly) the same times, the averaged cross-spectrum
``G(f) = <X_front(f)* X_rear(f)>`` has phase ``-2 pi f tau``.

1. Coarse delay: the peak of the phase-transform cross-correlation (``G/|G|`` in the band,
   zero-padded inverse transform, 8x finer than a sample), searched over ``|tau| < T/2``
   (``T`` the segment length).
2. Refinement: a weighted least-squares slope of the residual phase ``angle(G e^{i 2 pi f
   tau0})`` against ``f`` (no wrapping left), weights ``gamma^2 / (1 - gamma^2)`` (the
   inverse phase variance, ``gamma^2`` the magnitude-squared coherence), twice.

The coherence averaged over the band is the confidence figure; ``delay_std_s`` is the standard
deviation of the slope from the per-bin phase variance ``(1 - gamma^2) / (2 n gamma^2)``
(``n`` the number of segment pairs). Speeds below ``2 l / T`` cannot be measured (the delay
would exceed half a segment).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .welch import WelchSegment


@dataclass(frozen=True)
class DelayEstimate:
    """Front/rear delay and the speed it implies.

    Attributes
    ----------
    delay_s : float
        Rear minus front delay, s (positive when the rear box follows the front one).
    speed_mps : float
        ``car_length_m / |delay_s|``, m/s.
    coherence : float
        Magnitude-squared coherence averaged over the band, 0..1.
    delay_std_s : float
        Standard deviation of ``delay_s``, s.
    speed_std_mps : float
        Standard deviation of ``speed_mps``, m/s.
    pairs : int
        Number of front/rear segment pairs averaged.
    """

    delay_s: float
    speed_mps: float
    coherence: float
    delay_std_s: float
    speed_std_mps: float
    pairs: int


def pair_segments(front: Sequence[WelchSegment], rear: Sequence[WelchSegment],
                  ) -> list[tuple[WelchSegment, WelchSegment]]:
    """Pair each front segment with the rear segment of the same geometry starting nearest to
    it, within a quarter of the segment length."""
    pairs: list[tuple[WelchSegment, WelchSegment]] = []
    if not front or not rear:
        return pairs
    order = sorted(range(len(rear)), key=lambda i: rear[i].start_s)
    rear_sorted = [rear[i] for i in order]
    starts = np.array([s.start_s for s in rear_sorted])
    fstarts = np.array([s.start_s for s in front])
    hi = np.clip(np.searchsorted(starts, fstarts), 0, starts.size - 1)
    lo = np.clip(hi - 1, 0, starts.size - 1)
    nearest = np.where(np.abs(starts[lo] - fstarts) <= np.abs(starts[hi] - fstarts), lo, hi)
    for f, j in zip(front, nearest.tolist(), strict=True):
        r = rear_sorted[j]
        if r.nperseg != f.nperseg or r.fs_hz != f.fs_hz:
            continue
        if abs(r.start_s - f.start_s) <= 0.25 * f.nperseg / f.fs_hz:
            pairs.append((f, r))
    return pairs


def estimate_delay(front: Sequence[WelchSegment], rear: Sequence[WelchSegment],
                   car_length_m: float, band_hz: tuple[float, float] = (1.0, 30.0),
                   ) -> DelayEstimate | None:
    """Delay and speed from front/rear segments (None when no pair or no usable bins).

    Parameters
    ----------
    front, rear : sequences of WelchSegment
        Segments of the two channels (any order; paired by start stamp).
    car_length_m : float
        Distance between the two journal boxes' axles, m (the car length l).
    band_hz : (float, float)
        Frequency band used, Hz.
    """
    if not car_length_m > 0:
        raise ParameterError("car.length_m", car_length_m, "must be > 0 m")
    pairs = pair_segments(front, rear)
    if not pairs:
        return None
    # one segment geometry (the most recent one, after a change of sample rate)
    f0 = max(pairs, key=lambda p: p[0].start_s)[0]
    pairs = [p for p in pairs if p[0].nperseg == f0.nperseg and p[0].fs_hz == f0.fs_hz]
    freq = f0.freq_hz
    fs = f0.fs_hz
    nperseg = f0.nperseg
    band = (freq >= band_hz[0]) & (freq <= band_hz[1]) & (freq > 0) & (freq < fs / 2)
    if np.count_nonzero(band) < 4:
        return None
    xf = np.array([f.spectrum for f, _ in pairs])
    xr = np.array([r.spectrum for _, r in pairs])
    offset = np.array([r.start_s - f.start_s for f, r in pairs])
    shift = np.exp(-2j * np.pi * offset[:, None] * freq[None, :])
    g = np.sum(np.conj(xf) * xr * shift, axis=0)
    pff = np.sum(xf.real ** 2 + xf.imag ** 2, axis=0)
    prr = np.sum(xr.real ** 2 + xr.imag ** 2, axis=0)
    n = len(pairs)
    with np.errstate(invalid="ignore", divide="ignore"):
        coh = np.abs(g) ** 2 / (pff * prr)
    coh = np.nan_to_num(coh, nan=0.0)
    # coarse: phase-transform cross-correlation
    pad = 8
    nfft = pad * nperseg
    spec = np.zeros(nfft // 2 + 1, dtype=np.complex128)
    mag = np.abs(g)
    spec[: freq.size][band] = np.where(mag[band] > 0, g[band] / np.where(mag[band] > 0,
                                                                          mag[band], 1), 0)
    # the correlation of front with rear peaks at lag +tau: R(lag) = sum G e^{+i 2 pi f lag}
    corr = np.fft.irfft(spec, n=nfft)
    lags = np.arange(nfft)
    lags = np.where(lags < nfft // 2, lags, lags - nfft) / (pad * fs)
    search = np.abs(lags) < 0.5 * nperseg / fs
    k = int(np.argmax(np.where(search, corr, -np.inf)))
    tau = float(lags[k])
    fb = freq[band]
    cb = np.clip(coh[band], 0.0, 1.0 - 1e-12)
    w = cb / (1.0 - cb)
    var_tau = math.inf
    for _ in range(2):
        resid = np.angle(g[band] * np.exp(2j * np.pi * fb * tau))
        den = float(np.sum(w * fb * fb))
        if den <= 0:
            return None
        tau += float(-np.sum(w * fb * resid) / (2 * np.pi * den))
        var_tau = 1.0 / (4 * np.pi ** 2 * 2 * n * den)
    std = math.sqrt(var_tau) if math.isfinite(var_tau) else math.inf
    if tau == 0:
        return DelayEstimate(tau, math.inf, float(np.mean(cb)), std, math.inf, n)
    speed = car_length_m / abs(tau)
    return DelayEstimate(delay_s=tau, speed_mps=speed, coherence=float(np.mean(coh[band])),
                         delay_std_s=std, speed_std_mps=speed * std / abs(tau), pairs=n)
