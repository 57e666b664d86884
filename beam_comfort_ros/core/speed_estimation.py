"""Train speed from the delay between the front and rear journal boxes.

Both journal boxes run over the same rail, the rear one ``tau = l / v`` later, so the rear
acceleration is the front one delayed by ``tau`` (plus independent noise). From Welch segments
of the two channels cut at (nearly) the same times, the averaged cross-spectrum
``G(f) = <X_front(f)* X_rear(f)>`` has phase ``-2 pi f tau``.

1. Coarse delay: the peak of the phase-transform cross-correlation (``G/|G|`` in the band,
   inverse transform, zero-padded until its lags are at most ``1 / (8 f_max)`` apart,
   ``f_max`` the band's top), searched over ``|tau| < T/2`` (``T`` the segment length).
2. Refinement: a weighted least-squares slope of the residual phase ``angle(G e^{i 2 pi f
   tau0})`` against ``f`` (no wrapping left), weights ``gamma^2 / (1 - gamma^2)`` (the
   inverse phase variance, ``gamma^2`` the magnitude-squared coherence), twice.

The coherence averaged over the band is the confidence figure; ``delay_std_s`` is the standard
deviation of the slope from the per-bin phase variance ``(1 - gamma^2) / (2 n gamma^2)``
(``n`` the number of segment pairs). Speeds below ``2 l / T`` cannot be measured (the delay
would exceed half a segment).

:func:`trusted_speed` is the one rule for when a delay speed may be used: the refined delay
still inside the lags searched, the speed at most :data:`~.params.MAX_SPEED_MPS` (a delay of a
few samples is what vibration common to both boxes, or a delay beyond the lags searched, gives:
at ``T`` shorter than ``2 l / v`` the true delay is not among them), and, for one front/rear
pair, a phase that follows the delay better than unrelated channels would by chance
(:data:`PAIR_MIN_PHASE_CONSISTENCY`, :func:`chance_consistency`).
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from operator import attrgetter

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError
from .params import MAX_SPEED_MPS
from .welch import WelchSegment, band_mask
from .window_rows import RowStack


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
    phase_consistency : float
        ``|mean over the band of exp(i (phase(G) + 2 pi f delay))|``: 1 when the
        cross-spectrum's phase is the line of the delay at every bin, about 0.2 for unrelated
        channels (the largest over the lags searched). Unlike ``coherence``, it means
        something for a single pair (whose coherence is 1 by construction).
    """

    delay_s: float
    speed_mps: float
    coherence: float
    delay_std_s: float
    speed_std_mps: float
    pairs: int
    phase_consistency: float = math.nan
    #: the largest delay measured (half a segment: the lags searched), s
    max_delay_s: float = math.inf
    #: in-band frequency bins the delay is fitted on
    bins: int = 0


#: a front/rear pair's own delay speed is its segments' speed when the pair's cross-spectrum
#: phase follows the delay's line (phase consistency at least this, and at least
#: :func:`chance_consistency`; with 4 s segments unrelated channels reach about 0.26 at the
#: best lag, a pair at 40 m/s and above 0.86, at 10 m/s 0.3-0.5)
PAIR_MIN_PHASE_CONSISTENCY = 0.35
#: the share of unrelated front/rear pairs that :func:`chance_consistency` lets through
CHANCE_FALSE_ALARM = 0.01


def chance_consistency(bins: int) -> float:
    """The phase consistency that a pair of unrelated channels exceeds at the best of the lags
    searched with probability :data:`CHANCE_FALSE_ALARM`, over ``bins`` in-band bins.

    For random phases ``|mean exp(i phi)|`` over ``N`` bins is Rayleigh-distributed with
    ``P(> c) = exp(-N c^2)``; the lags searched (half a segment each way) hold about ``N``
    independent ones, so ``P(max > c) ~ N exp(-N c^2)`` and ``c = sqrt(ln(N / p) / N)``:
    0.28 with 4 s segments over 1-30 Hz (117 bins), 0.52 with 1 s segments (29 bins), 0.97
    with 0.25 s segments (7 bins), where any delay then fits the few bins' phases.
    """
    if bins < 1:
        return math.inf
    return math.sqrt(math.log(bins / CHANCE_FALSE_ALARM) / bins)


def trusted_speed(d: DelayEstimate | None, min_phase_consistency: float = 0.0) -> float:
    """The speed of the delay estimate ``d`` where it can be used, else NaN, m/s.

    Parameters
    ----------
    d : DelayEstimate or None
        A delay estimate (:func:`estimate_delay`).
    min_phase_consistency : float
        The least ``phase_consistency`` taken (:data:`PAIR_MIN_PHASE_CONSISTENCY` for one
        front/rear pair; 0 for a window's estimate, whose pairs are averaged: no phase
        test).

    Returns
    -------
    float
        ``d.speed_mps`` when it is finite and at most :data:`~.params.MAX_SPEED_MPS`, the
        delay lies inside the lags searched (``|delay_s| < max_delay_s``, half a segment) and,
        with ``min_phase_consistency > 0``, the phase consistency is at least that and at
        least :func:`chance_consistency` of its bins; NaN otherwise.
    """
    if d is None or not (math.isfinite(d.speed_mps) and d.speed_mps <= MAX_SPEED_MPS):
        return math.nan
    if not abs(d.delay_s) < d.max_delay_s:
        return math.nan
    if min_phase_consistency > 0 and not d.phase_consistency >= max(
            min_phase_consistency, chance_consistency(d.bins)):
        return math.nan
    return float(d.speed_mps)


def pair_segments(front: Sequence[WelchSegment], rear: Sequence[WelchSegment],
                  ) -> list[tuple[WelchSegment, WelchSegment]]:
    """Pair each front segment with the rear segment of the same geometry starting nearest to
    it, within a quarter of the segment length."""
    pairs: list[tuple[WelchSegment, WelchSegment]] = []
    if not front or not rear:
        return pairs
    rear_sorted = list(rear)
    rear_starts = [s.start_s for s in rear_sorted]
    if any(b < a for a, b in zip(rear_starts, rear_starts[1:], strict=False)):
        order = sorted(range(len(rear_sorted)), key=rear_starts.__getitem__)
        rear_sorted = [rear_sorted[i] for i in order]
        rear_starts = [rear_starts[i] for i in order]
    last = len(rear_starts) - 1
    for f in front:
        t = f.start_s
        # the nearest rear start (the earlier one on a tie)
        hi = bisect_left(rear_starts, t)
        if hi > last:
            hi = last
        lo = hi - 1 if hi > 0 else 0
        r = rear_sorted[lo if abs(rear_starts[lo] - t) <= abs(rear_starts[hi] - t) else hi]
        if r.nperseg != f.nperseg or r.fs_hz != f.fs_hz:
            continue
        if abs(r.start_s - f.start_s) <= 0.25 * f.nperseg / f.fs_hz:
            pairs.append((f, r))
    return pairs


@dataclass(frozen=True, eq=False)
class _PairTerms:
    """In-band cross-spectrum (offset compensated) and auto-spectra of one segment pair."""

    key: tuple[float, float]  # band low/high edge, Hz
    cross: NDArray[np.complex128]
    pff: NDArray[np.float64]
    prr: NDArray[np.float64]


def _pair_terms(f: WelchSegment, r: WelchSegment, band: NDArray[np.bool_],
                key: tuple[float, float]) -> _PairTerms:
    freq = f.freq_hz[band]
    xf = f.spectrum[band]
    xr = r.spectrum[band]
    shift = np.exp(-2j * np.pi * (r.start_s - f.start_s) * freq)
    return _PairTerms(key, np.conj(xf) * xr * shift, xf.real ** 2 + xf.imag ** 2,
                      xr.real ** 2 + xr.imag ** 2)


@dataclass(frozen=True, eq=False)
class _BandTerms:
    """The band's bins of one frequency grid (they depend on the grid and the band only)."""

    freq_grid: NDArray[np.float64]
    fs_hz: float
    band_hz: tuple[float, float]
    band: NDArray[np.bool_]
    bins: int
    freq: NDArray[np.float64]
    two_pi_freq: NDArray[np.float64]


def _band_terms(freq: NDArray[np.float64], fs_hz: float, band_hz: tuple[float, float]
                ) -> _BandTerms:
    b = (float(band_hz[0]), float(band_hz[1]))
    band = band_mask(freq, fs_hz, b)
    fb = freq[band]
    return _BandTerms(freq, fs_hz, b, band, int(np.count_nonzero(band)), fb, 2 * np.pi * fb)


class DelayCache:
    """Per-pair cross-spectrum terms kept from one :func:`estimate_delay` call to the next.

    Keyed by the (front, rear) segment objects; entries of pairs absent from a call are
    dropped, an entry is recomputed when the band changes.
    """

    def __init__(self) -> None:
        self._terms: dict[tuple[WelchSegment, WelchSegment], _PairTerms] = {}
        # the window's rows kept stacked (the same sums as stacking them at every call)
        self._cross = RowStack(np.complex128)
        self._pff = RowStack()
        self._prr = RowStack()
        self._band: _BandTerms | None = None

    def band_terms(self, freq: NDArray[np.float64], fs_hz: float,
                   band_hz: tuple[float, float]) -> _BandTerms:
        """:func:`_band_terms`, kept while the grid (the same array or equal values), the
        sample rate and the band stay."""
        bt = self._band
        b = (float(band_hz[0]), float(band_hz[1]))
        if (bt is not None and bt.fs_hz == fs_hz and bt.band_hz == b
                and (bt.freq_grid is freq or np.array_equal(bt.freq_grid, freq))):
            return bt
        bt = self._band = _band_terms(freq, fs_hz, b)
        return bt

    def clear(self) -> None:
        self._terms = {}
        self._band = None
        self._cross.clear()
        self._pff.clear()
        self._prr.clear()

    def sums(self, terms: list[_PairTerms]) -> tuple[NDArray[np.complex128],
                                                     NDArray[np.float64], NDArray[np.float64]]:
        """``np.sum(np.array([t.cross ...]), axis=0)`` and the same of ``pff``, ``prr``."""
        return (self._cross.rows(terms, attrgetter("cross")).sum(axis=0),
                self._pff.rows(terms, attrgetter("pff")).sum(axis=0),
                self._prr.rows(terms, attrgetter("prr")).sum(axis=0))

    def __len__(self) -> int:
        return len(self._terms)

    def _collect(self, pairs: list[tuple[WelchSegment, WelchSegment]], band: NDArray[np.bool_],
                 key: tuple[float, float]) -> list[_PairTerms]:
        old = self._terms
        new: dict[tuple[WelchSegment, WelchSegment], _PairTerms] = {}
        out = []
        for p in pairs:
            t = old.get(p)
            if t is None or t.key != key:
                t = _pair_terms(p[0], p[1], band, key)
            new[p] = t
            out.append(t)
        self._terms = new
        return out


@lru_cache(maxsize=8)
def _lag_grid(nfft: int, pad: int, fs_hz: float, nperseg: int,
              ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Lags (s) of an ``nfft``-point correlation and the mask ``|lag| < T/2`` (read-only)."""
    k = np.arange(nfft)
    lags: NDArray[np.float64] = np.where(k < nfft // 2, k, k - nfft) / (pad * fs_hz)
    search = np.abs(lags) < 0.5 * nperseg / fs_hz
    lags.setflags(write=False)
    search.setflags(write=False)
    return lags, search


def estimate_delay(front: Sequence[WelchSegment], rear: Sequence[WelchSegment],
                   car_length_m: float, band_hz: tuple[float, float] = (1.0, 30.0),
                   cache: DelayCache | None = None) -> DelayEstimate | None:
    """Delay and speed from front/rear segments (None when no pair or no usable bins).

    Parameters
    ----------
    front, rear : sequences of WelchSegment
        Segments of the two channels (any order; paired by start stamp).
    car_length_m : float
        Distance between the two journal boxes' axles, m (the car length l).
    band_hz : (float, float)
        Frequency band used, Hz.
    cache : DelayCache, optional
        Keeps each pair's in-band terms for the next call (same result to the last bit:
        only the summation is shared); without it every pair is computed afresh.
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
    bt = (_band_terms(freq, fs, band_hz) if cache is None
          else cache.band_terms(freq, fs, band_hz))
    band = bt.band
    if bt.bins < 4:
        return None
    n = len(pairs)
    if cache is None:
        xf = np.array([f.spectrum for f, _ in pairs])
        xr = np.array([r.spectrum for _, r in pairs])
        offset = np.array([r.start_s - f.start_s for f, r in pairs])
        shift = np.exp(-2j * np.pi * offset[:, None] * freq[None, :])
        g_all = np.sum(np.conj(xf) * xr * shift, axis=0)
        pff = np.sum(xf.real ** 2 + xf.imag ** 2, axis=0)[band]
        prr = np.sum(xr.real ** 2 + xr.imag ** 2, axis=0)[band]
        g_band = g_all[band]
    else:
        terms = cache._collect(pairs, band, (float(band_hz[0]), float(band_hz[1])))
        g_band, pff, prr = cache.sums(terms)
    power = pff * prr
    mag = np.abs(g_band)
    # 0 where a channel has no power in a bin (0/0)
    coh_band = np.divide(mag ** 2, power, out=np.zeros_like(power), where=power > 0)
    # coarse: phase-transform cross-correlation, on lags at most 1/8 of the period of the
    # band's top frequency apart (the refinement then sees residual phases below pi/8)
    fb = bt.freq
    pad = max(1, math.ceil(8.0 * float(fb[-1]) / fs))
    nfft = pad * nperseg
    spec = np.zeros(nfft // 2 + 1, dtype=np.complex128)
    spec[: freq.size][band] = np.divide(g_band, mag, out=np.zeros_like(g_band),
                                        where=mag > 0)
    # the correlation of front with rear peaks at lag +tau: R(lag) = sum G e^{+i 2 pi f lag}
    corr = np.fft.irfft(spec, n=nfft)
    lags, search = _lag_grid(nfft, pad, fs, nperseg)
    corr[~search] = -np.inf
    tau = float(lags[int(np.argmax(corr))])
    cb = np.minimum(np.maximum(coh_band, 0.0), 1.0 - 1e-12)  # np.clip without its wrapper
    w = cb / (1.0 - cb)
    wfb = w * fb
    den = float((wfb * fb).sum())
    if den <= 0:
        return None
    two_pi_fb = bt.two_pi_freq
    for _ in range(2):
        resid = np.angle(g_band * np.exp(1j * two_pi_fb * tau))
        tau += float(-(wfb * resid).sum() / (2 * np.pi * den))
    var_tau = 1.0 / (4 * np.pi ** 2 * 2 * n * den)
    std = math.sqrt(var_tau) if math.isfinite(var_tau) else math.inf
    turned = g_band * np.exp(1j * two_pi_fb * tau)
    size = np.abs(turned)
    consistency = float(np.abs(np.mean(np.divide(turned, size, out=np.zeros_like(turned),
                                                 where=size > 0))))
    half = 0.5 * nperseg / fs
    if tau == 0:
        return DelayEstimate(tau, math.inf, float(np.mean(cb)), std, math.inf, n, consistency,
                             half, bt.bins)
    speed = car_length_m / abs(tau)
    return DelayEstimate(delay_s=tau, speed_mps=speed, coherence=float(coh_band.mean()),
                         delay_std_s=std, speed_std_mps=speed * std / abs(tau), pairs=n,
                         phase_consistency=consistency, max_delay_s=half, bins=bt.bins)


#: the speed used (the speed topic's, or ``speed.fixed_mps``) and the front/rear delay speed
#: may differ by this much (median over the newest front/rear pairs of delay speed / speed
#: used, minus 1) before the estimate says so. On synthetic recordings (constant speed,
#: ramps, braking, stops, 12-83 m/s, 0.02-0.2 m/s^2 of noise) the median stays within 0.2 %;
#: a speed 5 % off puts A_v about 15 % off (A_v goes with the speed to the power -3).
SPEED_CHECK_TOLERANCE = 0.05
#: the check takes the newest this many front/rear pairs with a delay speed (fewer: no
#: check): a speed that goes wrong (a parameter set live, an odometer fault) is noted within
#: as many hops, not once it holds over most of the window
SPEED_CHECK_PAIRS = 5


#: the fewest pairs the check takes, in a window too short for :data:`SPEED_CHECK_PAIRS`
SPEED_CHECK_MIN_PAIRS = 3


def speed_check_note(used_mps: Sequence[float], delay_mps: Sequence[float], source: str,
                     car_length_m: float, pairs: int = SPEED_CHECK_PAIRS) -> str:
    """A note when the speed used disagrees with the front/rear delay speed, else ``""``.

    Parameters
    ----------
    used_mps, delay_mps : sequences of float
        Per front/rear pair of the window, oldest first: the speed the estimate used, and
        the pair's delay speed (NaN where its phase does not follow a delay), m/s.
    source : str
        ``speed.source`` of the speed used (``"topic"`` or ``"fixed"``), named in the note.
    car_length_m : float
        ``car.length_m``, which the delay speed is made from, m.
    pairs : int
        The pairs the median is taken over: :data:`SPEED_CHECK_PAIRS`, or as many as a
        short window holds (at least :data:`SPEED_CHECK_MIN_PAIRS`).

    Returns
    -------
    str
        Empty when the median ratio over the newest ``pairs`` pairs holding both is within
        :data:`SPEED_CHECK_TOLERANCE` of 1, or with fewer such pairs.
    """
    pairs = max(SPEED_CHECK_MIN_PAIRS, min(pairs, SPEED_CHECK_PAIRS))
    u = np.asarray(used_mps, dtype=np.float64)
    d = np.asarray(delay_mps, dtype=np.float64)
    newest = np.flatnonzero(np.isfinite(u) & np.isfinite(d) & (u > 0))[-pairs:]
    if newest.size < pairs:
        return ""
    r = np.sort(d[newest] / u[newest])
    ratio = 0.5 * float(r[(r.size - 1) // 2] + r[r.size // 2])  # the median (np.median
    # would import numpy.ma, which nothing else of a replay needs)
    if abs(ratio - 1.0) <= SPEED_CHECK_TOLERANCE:
        return ""
    what = "the speed topic" if source == "topic" else "speed.fixed_mps"
    return (f"speed check: the front/rear delay speed is {ratio:.3g} x the speed used "
            f"({what}), median over the newest {pairs} front/rear pairs, more "
            f"than {SPEED_CHECK_TOLERANCE:.0%} off: either the speed used is wrong, and so "
            f"are A_v and c_I, or car.length_m = {car_length_m:g} m is not the journal "
            "boxes' spacing on this recording (as in a what-if on car.length_m)")
