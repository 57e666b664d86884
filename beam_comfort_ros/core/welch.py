"""Streaming Welch periodograms of one sampled channel.

:class:`StreamingWelch` takes ``(stamps_s, values)`` chunks of any size and keeps cutting the
stream into Hann-windowed segments of ``nperseg`` samples, ``hop = nperseg - noverlap`` apart.
Each finished segment becomes a :class:`WelchSegment` holding its one-sided density
periodogram (mean removed first, i.e. ``detrend='constant'``), its complex spectrum (for
cross-spectra), its raw samples (to be taken again on equal distance steps under acceleration,
:mod:`.distance`) and its first and last stamps. The mean of the periodograms of a clean stream is
exactly ``scipy.signal.welch(x, fs, window='hann', nperseg, noverlap, detrend='constant')``.

Sample rate
    The rate is taken from the header stamps of the first :attr:`StreamingWelch.rate_samples`
    samples (see :func:`estimate_period_s`). Afterwards the median of the last 16 spacings is
    watched; when it departs from the current sample period by more than ``rate_tolerance``
    (default 5 %), the rate is declared changed: the segments in progress are dropped (reason
    ``"rate_change"``), the new period is adopted and the stream restarts. ``nperseg`` follows
    the new rate (``round(segment_s * fs)``). A drop of the rate below 2/3 first shows as a
    ``"gap"`` at every sample; when the change is recognised, the segments dropped by the gap
    that began it are counted as ``"rate_change"`` instead and the one-sample runs the later
    gaps broke are not counted (they were never segments of either rate).

Drops (counted per reason in :attr:`StreamingWelch.drops`, in segments)
    ``"gap"``
        a stamp spacing larger than 1.5 sample periods. The segments in progress are dropped;
        a new segment grid starts at the first sample after the gap.
    ``"duplicate"``, ``"out_of_order"``
        a stamp equal to, or earlier than, the last accepted stamp. The sample is discarded
        (counted in :attr:`StreamingWelch.samples_discarded`), the segments in progress are
        dropped and the grid restarts with the next sample later than the last accepted one.
    ``"bad_stamp"``
        a non-finite stamp: handled like a duplicate.
    ``"nan"``, ``"inf"``, ``"out_of_range"``
        a segment holding a NaN, an infinite value, or one of magnitude above
        :data:`PLAUSIBLE_MPS2` (a corrupt sample: the grid goes on; only the segments that
        hold the sample are lost).
    ``"clipped"``
        a segment holding a clipped sample. A sample is clipped when it is the
        ``clip_run``-th or later sample of a run of exactly equal consecutive values lying at
        the running extreme of the stream (the largest or smallest finite value seen so far),
        or when ``|value| >= saturation_mps2`` (if given). The rule is causal, so the first
        ``clip_run - 1`` samples of a run are not flagged: the decision for a sample never
        depends on samples that come after it, which keeps the result independent of chunking.
    ``"rate_change"``
        see above.
    ``"time_jump"``
        a jump back (:mod:`.time_line`: a stamp more than ``TIME_JUMP_S`` earlier than the
        last accepted one, the next stamp too; a recording played again, a clock reset): the
        segments in progress are dropped and the stream restarts from that sample, keeping
        its sample rate (:attr:`StreamingWelch.restarts` counts these). Such a stamp followed
        by one on the old time line, or one far ahead not followed by a later stamp, is
        ``"out_of_order"`` (a last sample of a chunk that far off is held until the next one
        decides).

Memory is bounded by one segment plus the chunk being pushed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DataError, ParameterError
from .time_line import (
    Verdict,
    far_ahead,
    far_behind,
    judge_ahead,
    judge_behind,
    returns_from_ahead,
)

#: no accelerometer on a journal box or a car body measures this much (about 1000 g): a value
#: beyond it is a corrupt sample (m/s^2), dropped as ``"out_of_range"`` like a NaN
PLAUSIBLE_MPS2 = 1.0e4

#: spacing larger than this many sample periods is a gap
GAP_FACTOR = 1.5
_HISTORY = 16

_OK, _NAN, _INF, _RANGE, _CLIP = 0, 1, 2, 3, 4
_VALUE_REASON = {_NAN: "nan", _INF: "inf", _RANGE: "out_of_range", _CLIP: "clipped"}


@dataclass(frozen=True, eq=False)
class WelchSegment:
    """One finished Welch segment.

    Attributes
    ----------
    start_s, end_s : float
        Stamps of the first and last sample, s.
    fs_hz : float
        Sample rate the segment was cut with, Hz.
    freq_hz : ndarray
        One-sided frequency grid, Hz (``rfftfreq(nperseg, 1/fs)``).
    psd : ndarray
        One-sided density periodogram, (unit)^2/Hz.
    spectrum : ndarray
        Complex rfft of the detrended, windowed samples (for cross-spectra).
    mean : float
        Mean of the segment's samples (removed before the transform), unit.
    nperseg : int
        Samples in the segment.
    samples : ndarray or None
        The segment's raw samples (mean included), kept so that the segment can be taken
        again on equal distance steps (:func:`.distance.distance_segment`); None when not
        kept.
    """

    start_s: float
    end_s: float
    fs_hz: float
    freq_hz: NDArray[np.float64]
    psd: NDArray[np.float64]
    spectrum: NDArray[np.complex128]
    mean: float
    nperseg: int
    samples: NDArray[np.float64] | None = None



def _number(name: str, value: object) -> float:
    """``value`` as a float, or a ParameterError naming ``name``."""
    if isinstance(value, bool):
        raise ParameterError(name, value, "must be a number")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a number") from None


def hann(nperseg: int) -> NDArray[np.float64]:
    """Periodic Hann window (``scipy.signal.get_window('hann', n)``)."""
    return _hann(int(nperseg)).copy()


@lru_cache(maxsize=8)
def _hann(nperseg: int) -> NDArray[np.float64]:
    n = np.arange(nperseg)
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * n / nperseg)
    w.setflags(write=False)
    return w


@lru_cache(maxsize=8)
def _hann_power(nperseg: int) -> float:
    w = _hann(nperseg)
    return float(np.sum(w * w))


def segment_periodograms(segments: NDArray[np.float64], fs_hz: float,
                         ) -> tuple[NDArray[np.float64], NDArray[np.complex128],
                                    NDArray[np.float64], NDArray[np.float64]]:
    """One-sided density periodograms of the rows of ``segments`` (Hann, mean removed).

    Returns
    -------
    freq_hz, spectra, psd, means
        Frequency grid (Hz), complex spectra (rows), density periodograms (rows,
        unit^2/Hz) and the removed row means.
    """
    segments = np.atleast_2d(np.asarray(segments, dtype=np.float64))
    nperseg = segments.shape[1]
    win = _hann(nperseg)
    means = segments.mean(axis=1)
    spectra = np.fft.rfft((segments - means[:, None]) * win, axis=1)
    scale = 1.0 / (fs_hz * _hann_power(nperseg))
    psd = (spectra.real ** 2 + spectra.imag ** 2) * scale
    if nperseg % 2 == 0:
        psd[:, 1:-1] *= 2.0
    else:
        psd[:, 1:] *= 2.0
    freq = cast(NDArray[np.float64], np.fft.rfftfreq(nperseg, 1.0 / fs_hz))
    return freq, spectra, psd, means


def band_mask(freq_hz: NDArray[np.float64], fs_hz: float,
              band_hz: tuple[float, float]) -> NDArray[np.bool_]:
    """Bins of ``freq_hz`` (Hz) inside ``band_hz = (low, high)`` (inclusive, Hz), never the
    DC bin nor the Nyquist bin of sample rate ``fs_hz``."""
    f = freq_hz
    return (f >= band_hz[0]) & (f <= band_hz[1]) & (f > 0) & (f < fs_hz / 2)


def welch_segments(x: ArrayLike, fs_hz: float, nperseg: int, noverlap: int,
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vectorised periodograms of all full segments of one clean array.

    Returns ``(freq_hz, psd_rows)``; ``psd_rows.mean(axis=0)`` equals scipy's Welch.
    """
    x = np.asarray(x, dtype=np.float64)
    hop = nperseg - noverlap
    if x.size < nperseg:
        freq = cast(NDArray[np.float64], np.fft.rfftfreq(nperseg, 1.0 / fs_hz))
        return freq, np.empty((0, nperseg // 2 + 1))
    view = np.lib.stride_tricks.sliding_window_view(x, nperseg)[::hop]
    freq, _, psd, _ = segment_periodograms(view, fs_hz)
    return freq, psd


def _finite_median(d: NDArray[np.float64]) -> float:
    """``np.median`` of a 1-D array of finite float64 values, the same value without its NaN
    check (which imports ``numpy.ma``, about 10 ms of every replay's start)."""
    n = d.size
    if n == 0:
        return float(np.median(d))
    half = n // 2
    if n % 2:
        return float(np.partition(d, half)[half])
    part = np.partition(d, [half - 1, half])
    return float((part[half - 1] + part[half]) / 2)


def estimate_period_s(spacings_s: ArrayLike) -> float:
    """Sample period from stamp spacings (s).

    The mean of the spacings within 10 % of their median (robust to a gap or a late stamp,
    and finer than the median of stamps rounded by their float resolution). A rate within
    1e-5 relative of a whole number of hertz is snapped to it, so that recordings stamped at
    epoch times (whose float spacing carries ~1e-7 s of rounding) give exact nominal rates.
    """
    d = np.asarray(spacings_s, dtype=np.float64)
    d = d[np.isfinite(d) & (d > 0)]
    med = _finite_median(d)
    close = d[np.abs(d - med) <= 0.1 * med]
    period = float(np.mean(close)) if close.size else med
    rate = 1.0 / period
    if abs(rate - round(rate)) <= 1e-5 * rate and round(rate) > 0:
        return 1.0 / round(rate)
    return period


def segment_geometry(segment_s: float, overlap: float, fs_hz: float) -> tuple[int, int]:
    """``(nperseg, hop)`` in samples for a segment length in seconds and an overlap fraction."""
    nperseg = max(2, int(round(segment_s * fs_hz)))
    noverlap = int(round(overlap * nperseg))
    hop = max(1, nperseg - noverlap)
    return nperseg, hop


@dataclass
class _Run:
    """Samples of the current continuous run, from the oldest unfinished segment start."""

    t: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))
    x: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))
    flag: NDArray[np.int8] = field(default_factory=lambda: np.empty(0, dtype=np.int8))


def _next(t: NDArray[np.float64], i: int) -> float | None:
    """The stamp after ``t[i]`` (None for the last one)."""
    return float(t[i + 1]) if i + 1 < t.size else None


class StreamingWelch:
    """Streaming Welch segments of one channel.

    Parameters
    ----------
    segment_s : float
        Segment length, s.
    overlap : float
        Overlap fraction of consecutive segments, in [0, 1).
    clip_run : int
        Number of equal consecutive samples at the running extreme that marks clipping.
    saturation_mps2 : float or None
        Absolute value at or above which a sample counts as clipped (None: no such limit).
    rate_samples : int
        Number of first samples whose spacings give the sample rate
        (:func:`estimate_period_s`).
    rate_tolerance : float
        Relative change of the median spacing that counts as a change of rate.
    """

    def __init__(self, segment_s: float, overlap: float, *, clip_run: int = 5,
                 saturation_mps2: float | None = None, rate_samples: int = 32,
                 rate_tolerance: float = 0.05) -> None:
        segment_s = _number("estimation.segment_s", segment_s)
        overlap = _number("estimation.overlap", overlap)
        if not (math.isfinite(segment_s) and segment_s > 0):
            raise ParameterError("estimation.segment_s", segment_s, "must be > 0 s")
        if not (0.0 <= overlap < 1.0):
            raise ParameterError("estimation.overlap", overlap, "must be in [0, 1)")
        if clip_run < 2:
            raise ParameterError("clip_run", clip_run, "must be >= 2 samples")
        if saturation_mps2 is not None and not saturation_mps2 > 0:
            raise ParameterError("saturation_mps2", saturation_mps2, "must be > 0")
        if rate_samples < 3:
            raise ParameterError("rate_samples", rate_samples, "must be >= 3")
        self.segment_s = float(segment_s)
        self.overlap = float(overlap)
        self.clip_run = int(clip_run)
        self.saturation_mps2 = saturation_mps2
        self.rate_samples = int(rate_samples)
        self.rate_tolerance = float(rate_tolerance)
        self.drops: dict[str, int] = {}
        #: samples flagged "nan", "inf", "out_of_range" or "clipped" as they arrive (the
        #: segments holding them are counted in ``drops`` once they are complete)
        self.samples_flagged: dict[str, int] = {}
        self.samples_in = 0
        self.samples_discarded = 0
        self.samples_used = 0
        self.segments_out = 0
        self.rate_changes = 0
        self.restarts = 0
        self.last_stamp_s: float | None = None
        self.dt_s: float | None = None
        self.nperseg = 0
        self.hop = 0
        self._pre_t: list[NDArray[np.float64]] = []
        self._pre_x: list[NDArray[np.float64]] = []
        self._pre_n = 0
        self._run = _Run()
        self._hist = np.empty(0)
        self._last_t = -math.inf  # last accepted stamp
        self._last_x = math.nan
        self._eq_run = 0
        self._max = -math.inf
        self._min = math.inf
        self._out: list[WelchSegment] = []
        #: segments dropped by the gap that opened the current streak of gaps, and by the
        #: one-sample runs broken since; the streak goes on while ``samples_used`` equals
        #: the mark (nothing but the last gap's sample added since)
        self._gap_streak = [0, 0]
        self._gap_streak_mark = -1
        #: a last sample far behind or ahead of the stream (:mod:`.time_line`), held until
        #: the next one decides what it is
        self._suspect: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        #: start of the last segment in progress counted as dropped (:meth:`_break`)
        self._drop_mark = -math.inf
        #: the last stamp before the latest jump ahead (a pause, or a stretch stamped ahead),
        #: and whether the latest jump back returned to it or beyond (the stream came back
        #: from a stretch ahead: no new time line)
        self._ahead_from = -math.inf
        self.last_jump_returned = False

    # -- public --------------------------------------------------------------------------
    @property
    def fs_hz(self) -> float | None:
        """Current sample rate (Hz), None until known."""
        return None if self.dt_s is None else 1.0 / self.dt_s

    def push(self, stamps_s: ArrayLike, values: ArrayLike) -> list[WelchSegment]:
        """Add samples; return the segments finished by them (in stamp order).

        Raises
        ------
        DataError
            If the arrays are not one-dimensional or differ in length.
        """
        t = np.asarray(stamps_s, dtype=np.float64).ravel()
        x = np.asarray(values, dtype=np.float64).ravel()
        if t.shape != x.shape:
            raise DataError(f"stamps ({t.size}) and values ({x.size}) differ in length")
        if t.size == 0:
            return []
        self.samples_in += t.size
        if self.dt_s is None:
            self._pre_t.append(t)
            self._pre_x.append(x)
            self._pre_n += t.size
            while self.dt_s is None:
                if self._pre_n < self.rate_samples:
                    return []
                t = np.concatenate(self._pre_t)
                x = np.concatenate(self._pre_x)
                # the rate from the first rate_samples stamps only, however they were chunked
                head = t[:self.rate_samples]
                d = np.diff(head[np.isfinite(head)])
                d = d[d > 0]
                if d.size == 0:  # no usable spacing: drop these and try the next ones
                    self._count("bad_stamp", 1)
                    self.samples_discarded += head.size
                    t, x = t[head.size:], x[head.size:]
                    self._pre_t, self._pre_x, self._pre_n = [t], [x], t.size
                    continue
                self._pre_t, self._pre_x, self._pre_n = [], [], 0
                self._set_rate(estimate_period_s(d))
        if self._suspect is not None:
            t = np.concatenate((self._suspect[0], t))
            x = np.concatenate((self._suspect[1], x))
            self._suspect = None
        self._process(t, x)
        out, self._out = self._out, []
        return out

    # -- internals -------------------------------------------------------------------------
    def _count(self, reason: str, n: int) -> None:
        if n != 0:
            total = self.drops.get(reason, 0) + n
            if total:
                self.drops[reason] = total
            else:
                del self.drops[reason]

    def _set_rate(self, dt: float) -> None:
        self.dt_s = dt
        self.nperseg, self.hop = segment_geometry(self.segment_s, self.overlap, 1.0 / dt)

    def _break(self, reason: str, count: bool = True) -> int:
        """Drop the segments in progress and start a new grid; return how many were dropped
        (counted under ``reason`` unless ``count`` is false).

        A segment in progress counts when it starts a hop or more after the last one counted:
        runs broken again and again (every other stamp a duplicate, a sample out of order
        each second) start segments a sample apart, which hold the same stretch of data and
        count once per hop of it, not once per break.
        """
        n = self._run.t.size
        dropped = 0
        if n > 0:
            dt = self.dt_s if self.dt_s is not None else 0.0
            span = self.hop * dt - 0.5 * dt
            for start in self._run.t[::self.hop][:(n - 1) // self.hop + 1].tolist():
                if start >= self._drop_mark + span:
                    dropped += 1
                    self._drop_mark = start
        if count:
            self._count(reason, dropped)
        self._run = _Run()
        self._eq_run = 0
        self._last_x = math.nan
        return dropped

    def _gap(self, t: NDArray[np.float64], x: NDArray[np.float64], d: NDArray[np.float64],
             event: int) -> None:
        """A gap before sample ``event`` (spacing ``d[event]``): the segments in progress are
        dropped and the sample starts a new run."""
        in_streak = self._gap_streak_mark == self.samples_used
        dropped = self._break("gap")
        if not in_streak:  # a gap after good samples opens a streak
            self._gap_streak = [dropped, 0]
        else:  # the one-sample run the last gap left is broken again
            self._gap_streak[1] += dropped
        self._hist = np.concatenate((self._hist, d[event:event + 1]))[-(_HISTORY - 1):]
        self._append(t[event:event + 1], x[event:event + 1])
        self._gap_streak_mark = self.samples_used

    def _judge_gap(self, t: NDArray[np.float64], event: int) -> Verdict | None:
        """What the gap at sample ``event`` is when it lies far ahead of the stream
        (:mod:`.time_line`); None for an ordinary gap."""
        ti = float(t[event])
        return judge_ahead(ti, _next(t, event)) if far_ahead(ti, self._last_t) else None

    def _process(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> None:
        while t.size:
            dt = self.dt_s
            assert dt is not None
            finite = np.isfinite(t)
            prev_max = np.maximum.accumulate(np.concatenate(([self._last_t], t)))[:-1]
            accept = finite & (t > prev_max)
            rej = np.flatnonzero(~accept)
            stop = int(rej[0]) if rej.size else t.size
            d = np.diff(np.concatenate(([self._last_t], t[:stop])))
            d[~np.isfinite(d)] = dt  # the very first sample has no spacing
            event, kind = stop, "reject"
            gaps = np.flatnonzero(d > GAP_FACTOR * dt)
            if gaps.size:
                event, kind = int(gaps[0]), "gap"
            hist = np.concatenate((self._hist, d))
            first = max(0, _HISTORY - 1 - self._hist.size)
            # the median of spacings that all lie within the tolerance lies within it too:
            # only compute the running median when some spacing departs
            if first < stop and not bool(np.all(np.abs(hist / dt - 1.0) <= self.rate_tolerance)):
                win = np.lib.stride_tricks.sliding_window_view(hist, _HISTORY)
                rows = np.arange(first, stop) + self._hist.size - _HISTORY + 1
                med = np.median(win[rows], axis=1)
                nb = np.flatnonzero(np.abs(med / dt - 1.0) > self.rate_tolerance)
                if nb.size and first + int(nb[0]) <= event:
                    event, kind = first + int(nb[0]), "rate"
            if event > 0:
                self._append(t[:event], x[:event])
            self._hist = hist[: self._hist.size + event][-(_HISTORY - 1):]
            if event == t.size:
                return
            if kind == "reject":
                self._gap_streak_mark = -1
                ti = float(t[event])
                verdict = (judge_behind(ti, _next(t, event), self._last_t)
                           if far_behind(ti, self._last_t) else Verdict.OUT_OF_PLACE)
                if verdict is Verdict.HOLD:
                    self._suspect = (t[event:], x[event:])  # the next sample decides
                    return
                if verdict is Verdict.JUMP:
                    # a new time line (time_line: a recording played again, a clock reset)
                    self.last_jump_returned = returns_from_ahead(ti, self._ahead_from)
                    self._ahead_from = -math.inf
                    self._break("time_jump")
                    self.restarts += 1
                    self._drop_mark = -math.inf  # the new time line starts its own count
                    self._last_t = -math.inf
                    self._hist = np.empty(0)
                    self._max, self._min = -math.inf, math.inf
                    t, x = t[event:], x[event:]  # the sample starts the new stream
                    continue
                if not math.isfinite(ti):
                    reason = "bad_stamp"
                elif ti == self._last_t:
                    reason = "duplicate"
                else:
                    reason = "out_of_order"
                self._break(reason)
                self.samples_discarded += 1
            elif kind == "gap":
                ahead = self._judge_gap(t, event)
                if ahead is Verdict.HOLD:
                    self._suspect = (t[event:], x[event:])  # the next sample decides
                    return
                if ahead is Verdict.OUT_OF_PLACE:
                    # far ahead and not followed by a later sample: dropped like one behind
                    self._gap_streak_mark = -1
                    self._break("out_of_order")
                    self.samples_discarded += 1
                else:
                    if ahead is Verdict.JUMP:  # a pause, or a stretch stamped ahead
                        self._ahead_from = self._last_t
                    self._gap(t, x, d, event)
            else:  # the median spacing moved away from the sample period at sample `event`
                # more than half of the last _HISTORY spacings are new: the last half are
                window = np.concatenate((self._hist, d[event:event + 1]))[-(_HISTORY // 2):]
                if self._gap_streak_mark == self.samples_used:
                    # the spacing that opened the gap streak is the new sample period: the
                    # segments dropped then are this rate change's, and the one-sample runs
                    # since (never segments of either rate) are not counted at all
                    first, runs = self._gap_streak
                    self._count("gap", -(first + runs))
                    self._count("rate_change", first)
                    self._break("rate_change", count=False)
                else:
                    self._break("rate_change")
                self._gap_streak_mark = -1
                self.rate_changes += 1
                self._set_rate(estimate_period_s(window))
                self._hist = np.empty(0)
                self._append(t[event:event + 1], x[event:event + 1])
            t, x = t[event + 1:], x[event + 1:]

    def _flags(self, x: NDArray[np.float64]) -> NDArray[np.int8]:
        flag = np.zeros(x.size, dtype=np.int8)
        nan = np.isnan(x)
        inf = np.isinf(x)
        flag[nan] = _NAN
        flag[inf] = _INF
        with np.errstate(invalid="ignore"):
            big = np.abs(x) > PLAUSIBLE_MPS2
        big &= ~inf
        flag[big] = _RANGE
        # (an out-of-range value is kept out of the running extremes, as a non-finite one)
        fin = ~(nan | inf | big)
        runmax = np.fmax.accumulate(np.concatenate(([self._max], np.where(fin, x, -np.inf))))[1:]
        runmin = np.fmin.accumulate(np.concatenate(([self._min], np.where(fin, x, np.inf))))[1:]
        prev = np.concatenate(([self._last_x], x[:-1]))
        eq = fin & (x == prev)
        # run length of equal values ending at each sample
        idx = np.arange(x.size)
        starts = np.where(~eq, idx, -1)
        last_start = np.maximum.accumulate(starts)
        runlen = np.where(last_start >= 0, idx - last_start + 1, idx + 1 + self._eq_run)
        clip = fin & (runlen >= self.clip_run) & ((x >= runmax) | (x <= runmin))
        if self.saturation_mps2 is not None:
            clip |= fin & (np.abs(x) >= self.saturation_mps2)
        flag[clip & (flag == _OK)] = _CLIP
        self._max = float(runmax[-1])
        self._min = float(runmin[-1])
        self._eq_run = int(runlen[-1]) if fin[-1] else 0
        self._last_x = float(x[-1]) if fin[-1] else math.nan
        return flag

    def _append(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> None:
        flag = self._flags(x)
        if np.any(flag):
            for code, reason in _VALUE_REASON.items():
                n = int(np.count_nonzero(flag == code))
                if n:
                    self.samples_flagged[reason] = self.samples_flagged.get(reason, 0) + n
        self._last_t = float(t[-1])
        self.samples_used += int(t.size)
        self.last_stamp_s = self._last_t
        run = self._run
        run.t = np.concatenate((run.t, t))
        run.x = np.concatenate((run.x, x))
        run.flag = np.concatenate((run.flag, flag))
        n = run.t.size
        if n < self.nperseg:
            return
        m = (n - self.nperseg) // self.hop + 1
        starts = np.arange(m) * self.hop
        xs = np.lib.stride_tricks.sliding_window_view(run.x, self.nperseg)[starts]
        fl = np.lib.stride_tricks.sliding_window_view(run.flag, self.nperseg)[starts]
        worst = fl.max(axis=1)
        good = worst == _OK
        for code, reason in _VALUE_REASON.items():
            # a segment holding several kinds counts once: clipped > out_of_range > inf > nan
            self._count(reason, int(np.sum(worst == code)))
        if np.any(good):
            fs = 1.0 / self.dt_s  # type: ignore[operator]
            raw = xs[good]  # a copy (boolean index), rows kept with their segments
            freq, spectra, psd, means = segment_periodograms(raw, fs)
            for j, s in enumerate(starts[good]):
                self._out.append(WelchSegment(
                    start_s=float(run.t[s]), end_s=float(run.t[s + self.nperseg - 1]),
                    fs_hz=fs, freq_hz=freq, psd=psd[j], spectrum=spectra[j],
                    mean=float(means[j]), nperseg=self.nperseg, samples=raw[j]))
            self.segments_out += int(np.sum(good))
        keep = m * self.hop
        run.t, run.x, run.flag = run.t[keep:], run.x[keep:], run.flag[keep:]
