"""Distance along the line, and segments taken on equal distance steps.

Distance
    ``s(t) = integral of v dt`` from the first journal-box sample, the speed linearly
    interpolated between its samples (trapezoid), held before the first and after the last.
    :func:`integrate_distance` is the pure form; :class:`DistanceTracker` the streaming one
    (fed the speed samples a boundary may use; restarted when the stamps jump back).

Segments in distance
    Under acceleration a segment of ``T`` seconds is not a segment of constant length in
    metres: converting its time periodogram with the mean speed smears each spatial frequency
    over ``Omega (1 +- a T / (2 v))``. :func:`resample_to_distance` maps the segment's
    uniformly timed samples onto equal distance steps (``s(t)`` from the speed samples,
    inverted by interpolation; the signal evaluated by band-limited interpolation, a Lanczos
    kernel of :data:`LANCZOS_TAPS` samples each side), and :func:`spatial_periodogram` takes
    the Hann periodogram in distance of ``z''(s) = (a(t) - mean) / v(t)^2`` and returns
    ``S_z(Omega) = P_z''(Omega) / Omega^4`` (one-sided, m^2/(rad/m)). At constant speed it
    equals the time conversion ``P_a(f) v / (2 pi) / (2 pi f)^4``.

Welch segments in distance (the estimator's path)
    :func:`distance_segment` takes a finished :class:`~.welch.WelchSegment` (its raw samples)
    onto ``N`` equal distance steps ``dx = v_bar / fs`` (``v_bar`` = distance run over the
    segment / its duration, the segment's mean speed) and returns it as the segment of a train
    that ran the same rail at the constant speed ``v_bar``: the samples become
    ``v_bar^2 z''(s_j) = (v_bar / v(t_j))^2 (a(t_j) - mean)``, ``t_j`` the time the axle is at
    ``s_j = j dx``, and go through the same Hann periodogram as every segment. Its bins
    ``f_k = k fs / N`` are then the spatial frequencies ``Omega_k = 2 pi f_k / v_bar =
    2 pi k / (N dx)`` of the distance grid, and the estimator's conversion at ``v_bar`` gives
    the spatial periodogram ``P_z''(Omega) / Omega^4`` unchanged: fit, cells, degrees of
    freedom, front/rear pairing and the per-segment cache need nothing new. The speed is the
    piecewise-linear interpolation of the speed samples (the last one held), as for the
    segment's mean speed. :func:`speed_range` gives the relative speed change that switches a
    segment to this path (:data:`DISTANCE_SPEED_CHANGE`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DataError, ParameterError
from .welch import WelchSegment, segment_periodograms

#: half-width of the band-limited interpolation kernel, samples
LANCZOS_TAPS = 8
#: a segment whose speed range (max - min over the segment, of the interpolated speed
#: samples) exceeds this fraction of its mean speed is taken on equal distance steps by the
#: estimator; below it the time periodogram at the mean speed is kept (bit for bit). 1 %: a
#: spatial frequency smeared over +-0.5 % (a fifth of a bin of a 4 s segment at 10 Hz), 0.2
#: m/s^2 over 4 s at 80 m/s; far above the jitter of a speed sensor at constant speed.
DISTANCE_SPEED_CHANGE = 0.01
#: lowest speed over a segment, as a fraction of its mean, that it is taken in distance at:
#: the samples are weighted by (v_bar / v)^2, which grows without bound as the train comes to
#: a stop (a segment that starts or ends at standstill); below it the segment stays in time.
#: Trains accelerate at under 1.5 m/s^2: only a start or a stop brings a 4 s segment this low.
DISTANCE_MIN_SPEED_FRACTION = 0.5


def _arrays(name: str, t: ArrayLike, v: ArrayLike) -> tuple[NDArray[np.float64],
                                                            NDArray[np.float64]]:
    ta = np.asarray(t, dtype=float).ravel()
    va = np.asarray(v, dtype=float).ravel()
    if ta.size != va.size or ta.size == 0:
        raise DataError(f"{name}: need matching, non-empty stamp and value arrays "
                        f"({ta.size} stamps, {va.size} values)")
    if not (np.all(np.isfinite(ta)) and np.all(np.isfinite(va))):
        raise DataError(f"{name}: stamps and values must be finite")
    return ta, va


def integrate_distance(t0_s: float, stamps_s: ArrayLike, speed_stamps_s: ArrayLike,
                       speed_mps: ArrayLike) -> NDArray[np.float64]:
    """Distance run from ``t0_s`` to each of ``stamps_s`` (increasing), m.

    The speed is linearly interpolated between its samples (increasing stamps) and held
    outside them; stamps before ``t0_s`` give negative distances.
    """
    ts, vs = _arrays("speed", speed_stamps_s, speed_mps)
    if np.any(np.diff(ts) <= 0):
        raise DataError("speed: stamps must increase strictly")
    t = np.asarray(stamps_s, dtype=float)
    # knots: t0, the speed samples, the query stamps; cumulative trapezoid over all of them
    knots = np.unique(np.concatenate(([t0_s], ts, t.ravel())))
    vk = np.interp(knots, ts, vs)
    cum = np.concatenate(([0.0], np.cumsum(0.5 * (vk[1:] + vk[:-1]) * np.diff(knots))))
    cum -= np.interp(t0_s, knots, cum)
    return np.asarray(np.interp(t, knots, cum), dtype=np.float64)


class DistanceTracker:
    """Streaming distance since a start stamp (see the module docstring).

    The distance up to the last speed sample is committed; beyond it the last speed is held
    without committing, so a later sample corrects it.
    """

    def __init__(self) -> None:
        self._t0: float | None = None
        self._t_last = math.nan
        self._v_last = math.nan
        self._s = 0.0

    @property
    def started(self) -> bool:
        return self._t0 is not None

    def start(self, t0_s: float) -> None:
        """(Re)start at ``t0_s`` with distance 0."""
        if not math.isfinite(t0_s):
            raise ParameterError("t0_s", t0_s, "must be finite")
        self._t0 = float(t0_s)
        self._t_last = float(t0_s)
        self._v_last = math.nan
        self._s = 0.0

    def add_speed(self, stamps_s: ArrayLike, speed_mps: ArrayLike) -> None:
        """Integrate speed samples later than the last one added (earlier ones are ignored)."""
        if self._t0 is None:
            raise DataError("distance: start() before adding speed")
        t, v = _arrays("speed", stamps_s, speed_mps)
        keep = t > self._t_last if math.isfinite(self._v_last) else t >= self._t0
        t, v = t[keep], v[keep]
        if t.size == 0:
            return
        if not math.isfinite(self._v_last):
            # speed before the first sample: held at its first value
            self._s += float(v[0]) * (float(t[0]) - self._t_last)
        else:
            self._s += 0.5 * (self._v_last + float(v[0])) * (float(t[0]) - self._t_last)
        if t.size > 1:
            self._s += float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)))
        self._t_last, self._v_last = float(t[-1]), float(v[-1])

    def at(self, stamp_s: float) -> float:
        """Distance at ``stamp_s`` (>= the last speed sample: the last speed held), m; NaN
        before a speed."""
        if self._t0 is None or not math.isfinite(self._v_last):
            return math.nan
        return self._s + self._v_last * (float(stamp_s) - self._t_last)


@dataclass(frozen=True, eq=False)
class DistanceSeries:
    """A segment on equal distance steps.

    Attributes
    ----------
    dx_m : float
        Step, m.
    s_m : ndarray
        Distance of each sample from the segment's first sample, m.
    values : ndarray
        The signal at those distances.
    speed_mps : ndarray
        The speed there, m/s.
    """

    dx_m: float
    s_m: NDArray[np.float64]
    values: NDArray[np.float64]
    speed_mps: NDArray[np.float64]


def _lanczos(x: NDArray[np.float64], u: NDArray[np.float64], a: int) -> NDArray[np.float64]:
    """Band-limited value of the uniform samples ``x`` at fractional indices ``u``."""
    n0 = np.floor(u).astype(np.int64)
    k = np.arange(-a + 1, a + 1)
    idx = n0[:, None] + k[None, :]
    d = u[:, None] - idx
    w = np.sinc(d) * np.sinc(d / a)
    # reflect at the ends (the edges are windowed away by the Hann taper)
    last = x.size - 1
    idx = np.abs(idx)
    idx = np.where(idx > last, 2 * last - idx, idx)
    idx = np.clip(idx, 0, last)
    return np.asarray(np.sum(w * x[idx], axis=1) / np.sum(w, axis=1), dtype=np.float64)


def resample_to_distance(stamps_s: ArrayLike, values: ArrayLike, speed_stamps_s: ArrayLike,
                         speed_mps: ArrayLike, n: int | None = None) -> DistanceSeries:
    """Uniformly timed samples -> ``n`` (default: as many) samples on equal distance steps.

    Parameters
    ----------
    stamps_s : array
        Sample stamps, s (uniform spacing within 1 %).
    values : array
        Samples.
    speed_stamps_s, speed_mps : array
        Speed samples, s and m/s (> 0 over the segment).
    """
    t, x = _arrays("samples", stamps_s, values)
    if t.size < 4:
        raise DataError(f"samples: need at least 4, got {t.size}")
    dt = np.diff(t)
    period = float(t[-1] - t[0]) / (t.size - 1)
    if not period > 0 or np.max(np.abs(dt - period)) > 0.01 * period:
        raise DataError("samples: stamps must be uniformly spaced (within 1 %)")
    ts, vs = _arrays("speed", speed_stamps_s, speed_mps)
    t0 = float(t[0])
    # the samples' own grid (a Welch segment's), relative: epoch seconds carry 2e-7 s of
    # float rounding that would otherwise read as timing jitter
    rel = np.arange(t.size) * period
    s = integrate_distance(0.0, rel, ts - t0, vs)
    if np.any(np.diff(s) <= 0):
        raise DataError("speed: must be > 0 over the segment to resample in distance")
    m = t.size if n is None else int(n)
    if m < 4:
        raise ParameterError("n", n, "need at least 4 samples")
    grid = np.linspace(0.0, float(s[-1]), m)
    u = np.interp(grid, s, np.arange(t.size, dtype=float))
    return DistanceSeries(dx_m=float(grid[1] - grid[0]), s_m=grid,
                          values=_lanczos(x, u, LANCZOS_TAPS),
                          speed_mps=np.interp(t[0] + u * period, ts, vs))


def spatial_periodogram(stamps_s: ArrayLike, accel_mps2: ArrayLike, speed_stamps_s: ArrayLike,
                        speed_mps: ArrayLike) -> tuple[NDArray[np.float64],
                                                       NDArray[np.float64]]:
    """``(Omega, S_z)`` of one journal-box segment taken on equal distance steps.

    The segment's mean (gravity) is removed, the acceleration resampled in distance and
    divided by ``v^2`` (``z'' = a / v^2``; the ``z' dv/dt`` term is below 1e-3 of it at
    1 m/s^2), Hann-windowed and transformed. Returns Omega > 0 (rad/m, DC and Nyquist
    dropped) and the one-sided S_z (m^2/(rad/m)).
    """
    t, a = _arrays("samples", stamps_s, accel_mps2)
    series = resample_to_distance(t, a - float(np.mean(a)), speed_stamps_s, speed_mps)
    z2 = series.values / series.speed_mps ** 2
    n = z2.size
    w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)
    spec = np.fft.rfft(w * z2)
    dx = series.dx_m
    # one-sided density per (cycle/m), then per (rad/m)
    p = 2.0 * np.abs(spec) ** 2 * dx / float(np.sum(w * w)) / (2 * np.pi)
    om = 2 * np.pi * np.fft.rfftfreq(n, dx)
    sel = slice(1, n // 2 if n % 2 == 0 else n // 2 + 1)
    return (np.asarray(om[sel], dtype=np.float64),
            np.asarray(p[sel] / om[sel] ** 4, dtype=np.float64))


def speed_range(start_s: float, end_s: float, speed_stamps_s: ArrayLike,
                speed_mps: ArrayLike) -> float:
    """``(max - min) / mean`` of the piecewise-linear speed over ``[start_s, end_s]``.

    The speed samples (increasing stamps) are interpolated linearly and held outside them,
    so the extremes lie at the ends or at the samples inside; the mean is the time average
    (distance / duration). NaN when the mean is not > 0.
    """
    ts, vs = _arrays("speed", speed_stamps_s, speed_mps)
    inner = ts[(ts > start_s) & (ts < end_s)]
    xs = np.concatenate(([start_s], inner, [end_s]))
    vx = np.interp(xs, ts, vs)
    if end_s > start_s:
        mean = float(np.sum(0.5 * (vx[1:] + vx[:-1]) * np.diff(xs)) / (end_s - start_s))
    else:
        mean = float(vx[0])
    if not mean > 0:
        return math.nan
    return float((np.max(vx) - np.min(vx)) / mean)


def distance_segment(segment: WelchSegment, speed_stamps_s: ArrayLike,
                     speed_mps: ArrayLike) -> tuple[WelchSegment, float]:
    """The segment taken on equal distance steps, and its mean speed ``v_bar`` (m/s).

    See the module docstring. The returned segment keeps the stamps, rate, length, mean and
    raw samples of ``segment``; its ``psd`` and ``spectrum`` are those of the constant-speed
    equivalent ``(v_bar / v)^2 (a - mean)`` on the distance grid, to be converted at
    ``v_bar``.

    Raises
    ------
    DataError
        If the segment kept no samples, or the speed is not > 0 over it, or falls below
        :data:`DISTANCE_MIN_SPEED_FRACTION` of its mean (a start or a stop).
    """
    if segment.samples is None or segment.samples.size != segment.nperseg:
        raise DataError("distance segment: the segment kept no raw samples")
    n, fs = segment.nperseg, segment.fs_hz
    ts, vs = _arrays("speed", speed_stamps_s, speed_mps)
    if np.any(np.diff(ts) <= 0):
        raise DataError("speed: stamps must increase strictly")
    # relative to the segment's first sample, on the Welch grid of the segment
    rel = np.arange(n) / fs
    trel = ts - segment.start_s
    s = integrate_distance(0.0, rel, trel, vs)
    if np.any(np.diff(s) <= 0):
        raise DataError("speed: must be > 0 over the segment to resample in distance")
    v_bar = float(s[-1] / rel[-1])
    grid = np.arange(n) * (v_bar / fs)
    u = np.interp(grid, s, np.arange(n, dtype=float))
    x = np.asarray(segment.samples, dtype=float) - segment.mean
    v_at = np.interp(u / fs, trel, vs)
    if not (np.all(np.isfinite(v_at)) and float(np.min(v_at)) >= (
            DISTANCE_MIN_SPEED_FRACTION * v_bar)):
        raise DataError(f"speed: falls to {float(np.min(v_at)):g} m/s over the segment, "
                        f"below {DISTANCE_MIN_SPEED_FRACTION:g} x its mean {v_bar:g} m/s "
                        "(a start or a stop): not taken in distance")
    equiv = _lanczos(x, u, LANCZOS_TAPS) * (v_bar / v_at) ** 2
    freq, spectra, psd, _ = segment_periodograms(equiv[None, :], fs)
    if not np.all(np.isfinite(psd)):
        raise DataError("distance segment: the resampled periodogram is not finite")
    return (WelchSegment(start_s=segment.start_s, end_s=segment.end_s, fs_hz=fs,
                         freq_hz=freq, psd=psd[0], spectrum=spectra[0], mean=segment.mean,
                         nperseg=n, samples=segment.samples), v_bar)
