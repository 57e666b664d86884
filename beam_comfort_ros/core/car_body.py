"""Car-body accelerometers in the stream: measured comfort, N_MV, validation, identification.

:class:`CarBodyAnalysis` is fed, like the pipeline, chunks of samples of any size: the
car-body channels (``car_body/imu_<i>`` at ``car_body.positions_m``), their Welch segments
(cut by the same :class:`~.welch.StreamingWelch` rules as the journal boxes, so the same
faults drop the same way), and the front journal box. At each output boundary ``t_k`` it
gives (:meth:`CarBodyAnalysis.boundary`):

* measured c_I per position: the Welch PSD of the segments of the estimation window (ending
  at or before ``t_k``, starting at or after ``t_k - estimation.window_s``) weighted by
  ``|W_b|^2`` (:func:`.body_comfort.measured_comfort_index`);
* measured N_MV (vertical): the digital W_b filter runs on the samples as they come (reset at
  a gap, non-finite samples and stamps that do not increase skipped), the 5 s block rms values
  ending at ``t_k`` over ``comfort.n_mv_window_s`` give ``6 a_ZP95``;
* predicted c_I and N_MV from the caller's car and track spectrum: c_I up to
  ``comfort.f_max_hz``, N_MV up to :data:`N_MV_F_MAX_HZ` (EN 12299 does not cut the weighted
  signal at ``f_max``, and at mid-car a symmetric bending mode near 5.4 f3 can lie above it),
  for as many blocks as were measured;
* identification (:mod:`.identification`): 16 s segments of the front box and the car-body
  channels (body samples interpolated onto the front stamps; a segment with a gap, a
  non-finite value or no speed is skipped and counted) accumulate cross-spectra; a fit starts
  when a segment was added since the last fit began, warm-started from the previous fit.
  The work is done in steps of about a millisecond each -- transforming one cut segment
  into the cross-spectra, or one step of the fit (setting it up, one model evaluation, the
  last one with the intervals) -- and each boundary
  runs at most :data:`STEPS_PER_OUTPUT` of them, so the cost per output is bounded
  whatever lands on it, and the results depend on the data and the boundaries only (live =
  replay).

Only samples stamped at or before ``t_k`` are used at ``t_k``, so the outputs do not depend
on how the data were chunked, as for the journal boxes.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Generator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .band import USABLE_FRACTION
from .body_comfort import (
    BLOCK_S,
    BlockRms,
    WbFilter,
    block_mean_square,
    measured_comfort_index,
    sample_percentile_level,
)
from .errors import DataError, ParameterError
from .identification import (
    IDENTIFIED,
    OVERLAP,
    SEGMENT_S,
    CrossSpectra,
    Identification,
    identify_steps,
    segment_samples,
)
from .params import Settings
from .welch import GAP_FACTOR, WelchSegment

#: identification steps per output boundary (each about 1 ms: one segment's cross-spectra,
#: a fit's set-up, or one model evaluation of the fit)
STEPS_PER_OUTPUT = 2
#: upper end of the predicted N_MV's integral (W_b's band limit f2), Hz
N_MV_F_MAX_HZ = 100.0

SpeedFn = Callable[[float, float], float]


@dataclass(frozen=True, eq=False)
class CarBodyOutput:
    """Car-body results of one output boundary (arrays in the order of the positions).

    Attributes
    ----------
    stamp_s : float
        The boundary, s.
    positions_m : ndarray
        Car-body channel positions, m.
    comfort_index_measured, comfort_index_predicted : ndarray
        c_I measured (NaN without a segment in the window) and predicted, m/s^2.
    n_mv_measured, n_mv_predicted : ndarray
        EN 12299 vertical ``6 a_ZP95``, measured (NaN without a complete block) and
        predicted, m/s^2.
    n_mv_blocks : ndarray of int
        5 s blocks of each measured N_MV.
    segments : ndarray of int
        Welch segments of each measured c_I.
    identification : Identification or None
        The latest finished fit.
    comfort_band_hz : float
        Upper end of both c_I, measured and predicted, Hz: ``comfort.f_max_hz``, or
        :data:`~.band.USABLE_FRACTION` of the car-body sample rate when that is lower (what
        the accelerometers measured: the two c_I compared over the same band).
    notes : tuple of str
        What limits the comparison (a band cut by the sample rate, an N_MV not measured).
    """

    stamp_s: float
    positions_m: NDArray[np.float64]
    comfort_index_measured: NDArray[np.float64]
    comfort_index_predicted: NDArray[np.float64]
    n_mv_measured: NDArray[np.float64]
    n_mv_predicted: NDArray[np.float64]
    n_mv_blocks: NDArray[np.int64]
    segments: NDArray[np.int64]
    identification: Identification | None = None
    comfort_band_hz: float = math.nan
    notes: tuple[str, ...] = ()

    @property
    def ratio(self) -> NDArray[np.float64]:
        """Predicted over measured c_I (NaN where nothing was measured)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.comfort_index_predicted / self.comfort_index_measured


@dataclass
class _Samples:
    """Clean samples of one stream since the last segment start (for identification)."""

    t: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))
    x: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))

    def push(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> None:
        ok = np.isfinite(t) & np.isfinite(x)
        t, x = t[ok], x[ok]
        if t.size == 0:
            return
        last = self.t[-1] if self.t.size else -math.inf
        inc = np.concatenate(([t[0] > last], np.diff(t) > 0))
        # keep a strictly increasing sequence: drop what does not move time forward
        keep = inc & (t > last)
        run_max = np.maximum.accumulate(np.concatenate(([last], t)))[:-1]
        keep &= t > run_max
        self.t = np.concatenate([self.t, t[keep]])
        self.x = np.concatenate([self.x, x[keep]])

    def drop_before(self, t0: float) -> None:
        i = int(np.searchsorted(self.t, t0))
        if i:
            self.t, self.x = self.t[i:], self.x[i:]


class CarBodyAnalysis:
    """Streaming car-body analysis (see the module docstring).

    Parameters
    ----------
    settings : Settings
        ``car_body.positions_m`` (non-empty), the estimation window, ``comfort.*`` and the
        car to start the identification from.
    speed_fn : callable
        ``speed_fn(start_s, end_s) -> float``: mean speed over a span (m/s), NaN if unknown.
    clock : callable
        Seconds of a monotonic clock, for :attr:`identify_seconds` only (the results never
        depend on it).
    cpu_clock : callable
        CPU seconds of the calling thread, for :attr:`identify_cpu_seconds` only.
    """

    def __init__(self, settings: Settings, speed_fn: SpeedFn,
                 clock: Callable[[], float] = time.perf_counter,
                 cpu_clock: Callable[[], float] = time.thread_time) -> None:
        positions = tuple(settings.car_body.positions_m)
        if not positions:
            raise ParameterError("car_body.positions_m", [], "needs at least one position")
        self.positions_m = positions
        self._settings = settings
        self._speed_fn = speed_fn
        n = len(positions)
        self._psd: list[list[WelchSegment]] = [[] for _ in range(n)]
        self._filters: list[WbFilter | None] = [None] * n
        self._last_t = [-math.inf] * n
        self._blocks = [BlockRms(settings.comfort.n_mv_window_s) for _ in range(n)]
        self._front = _Samples()
        self._body = [_Samples() for _ in range(n)]
        self._cs: CrossSpectra | None = None
        #: segments cut but not yet in the cross-spectra: (front, body, speed)
        self._pending: deque[tuple[NDArray[np.float64], NDArray[np.float64], float]] = deque()
        self._next_seg: float | None = None
        self._fs: float | None = None
        self._fit: Generator[None, None, Identification] | None = None
        self._fit_segments = 0
        self.identification: Identification | None = None
        self._first: dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        #: channels without N_MV, and why (a sample rate too low for the digital W_b)
        self.n_mv_unavailable: dict[int, str] = {}
        #: identification segments not used, by reason
        self.skipped: dict[str, int] = {}
        #: fit steps run (set-ups and model evaluations)
        self.fit_evaluations = 0
        #: segments added to the cross-spectra
        self.segments_added = 0
        self._clock = clock
        self._cpu_clock = cpu_clock
        #: time the identification took at each boundary, s (the last 10 000)
        self.identify_seconds: deque[float] = deque(maxlen=10_000)
        #: CPU time of this thread the identification took at each boundary, s (the wall
        #: time less what other threads and processes took meanwhile)
        self.identify_cpu_seconds: deque[float] = deque(maxlen=10_000)

    def keep_identification(self, old: CarBodyAnalysis) -> None:
        """Carry over ``old``'s cross-spectra, fit in progress and identification (after a
        restart of the streams: the car is the same)."""
        self._cs, self._fit, self._fit_segments = old._cs, old._fit, old._fit_segments
        self._pending = old._pending
        self.segments_added = old.segments_added
        self.identification = old.identification
        self._fs = old._fs
        self.skipped = dict(old.skipped)

    # -- input ---------------------------------------------------------------------------
    def push_body(self, index: int, stamps_s: ArrayLike, accel_mps2: ArrayLike) -> None:
        """Samples of car-body channel ``index`` (specific force, m/s^2)."""
        if not 0 <= index < len(self.positions_m):
            raise ParameterError("car_body channel", index,
                                 f"must be in [0, {len(self.positions_m) - 1}]")
        t = np.asarray(stamps_s, dtype=float).ravel()
        x = np.asarray(accel_mps2, dtype=float).ravel()
        if t.shape != x.shape:
            raise DataError(f"stamps ({t.size}) and values ({x.size}) differ in length")
        self._body[index].push(t, x)
        self._weight(index, t, x)

    def push_body_segments(self, index: int, segments: list[WelchSegment]) -> None:
        """Welch segments of car-body channel ``index`` (from its StreamingWelch)."""
        self._psd[index].extend(segments)

    def push_front(self, stamps_s: ArrayLike, accel_mps2: ArrayLike) -> None:
        """Front journal-box samples (specific force, m/s^2)."""
        t = np.asarray(stamps_s, dtype=float).ravel()
        x = np.asarray(accel_mps2, dtype=float).ravel()
        if t.shape != x.shape:
            raise DataError(f"stamps ({t.size}) and values ({x.size}) differ in length")
        self._front.push(t, x)

    def _weight(self, i: int, t: NDArray[np.float64], x: NDArray[np.float64]) -> None:
        ok = np.isfinite(t) & np.isfinite(x)
        t, x = t[ok], x[ok]
        keep = t > np.maximum.accumulate(np.concatenate(([self._last_t[i]], t)))[:-1]
        t, x = t[keep], x[keep]
        if t.size == 0 or self.n_mv_unavailable.get(i):
            return
        if self._filters[i] is None:
            pt, px = self._first.pop(i, (np.empty(0), np.empty(0)))
            t, x = np.concatenate([pt, t]), np.concatenate([px, x])
            if t.size < 2:
                self._first[i] = (t, x)  # the rate needs two samples
                return
            fs = 1.0 / float(np.median(np.diff(t[:65])))
            try:
                self._filters[i] = WbFilter(fs)
            except ParameterError as exc:
                self.n_mv_unavailable[i] = exc.reason
                return
        filt = self._filters[i]
        assert filt is not None
        d = np.diff(np.concatenate(([self._last_t[i]], t)))
        starts = np.flatnonzero(d > GAP_FACTOR / filt.fs_hz)  # runs after a gap
        edges = [0, *[int(c) for c in starts if c > 0], t.size]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            if a in starts:
                filt.reset()
            self._blocks[i].push(t[a:b], filt(x[a:b]))
        self._last_t[i] = float(t[-1])

    # -- output --------------------------------------------------------------------------
    def apply_settings(self, settings: Settings) -> None:
        """New settings (same positions; the pipeline rebuilds the analysis otherwise)."""
        if tuple(settings.car_body.positions_m) != self.positions_m:
            raise ParameterError("car_body.positions_m", list(settings.car_body.positions_m),
                                 "changes need a new CarBodyAnalysis")
        if settings.comfort.n_mv_window_s != self._settings.comfort.n_mv_window_s:
            for b in self._blocks:
                b.window_s = float(settings.comfort.n_mv_window_s)
        self._settings = settings

    def car_settings(self, settings: Settings) -> Settings:
        """``settings`` with the identified car where identified and ``use_identified`` set."""
        if not settings.car_body.use_identified or self.identification is None:
            return settings
        values = {}
        for name, value in self.identification.settings_values().items():
            try:
                settings.replace({name: value})
            except ParameterError:
                continue  # outside the parameter's range: keep the configured value
            values[name] = value
        return settings.replace(values)

    def boundary(self, t_k: float, car: Settings | None = None, speed_mps: float = math.nan,
                 spatial_psd: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None
                 ) -> CarBodyOutput:
        """Results at boundary ``t_k``.

        Parameters
        ----------
        t_k : float
            Boundary, s.
        car : Settings or None
            The car to predict with (:meth:`car_settings` of the pipeline's settings); None:
            no prediction (NaN).
        speed_mps : float
            Speed the prediction is made at, m/s.
        spatial_psd : callable or None
            Track spectrum of the prediction (``Omega`` rad/m -> m^2/(rad/m)).
        """
        s = self._settings
        n = len(self.positions_m)
        ci = np.full(n, math.nan)
        nseg = np.zeros(n, dtype=np.int64)
        lo = t_k - s.estimation.window_s
        windows = []
        for i in range(n):
            segs = [g for g in self._psd[i] if lo <= g.start_s and g.end_s <= t_k]
            self._psd[i] = [g for g in self._psd[i] if g.start_s >= lo]
            windows.append(segs)
        # one band for every position and for the prediction: what the accelerometers
        # measured (above 0.4 fs an IMU's anti-alias filter takes the signal away)
        rates = [segs[-1].fs_hz for segs in windows if segs]
        top = min([s.comfort.f_max_hz] + [USABLE_FRACTION * r for r in rates])
        notes = []
        if top < s.comfort.f_max_hz:
            notes.append(f"car-body c_I measured and predicted up to {top:g} Hz "
                         f"({USABLE_FRACTION:g} x the car-body sample rate), not "
                         f"comfort.f_max_hz={s.comfort.f_max_hz:g} Hz")
        for i, segs in enumerate(windows):
            if segs:
                ref = segs[-1]
                same = [g for g in segs if g.nperseg == ref.nperseg and g.fs_hz == ref.fs_hz]
                psd = np.mean([g.psd for g in same], axis=0)
                ci[i] = measured_comfort_index(ref.freq_hz, psd, top)
                nseg[i] = len(same)
        for i, why in sorted(self.n_mv_unavailable.items()):
            notes.append(f"N_MV at {self.positions_m[i]:g} m not measured: {why}")
        nmv = np.full(n, math.nan)
        blocks = np.zeros(n, dtype=np.int64)
        for i, b in enumerate(self._blocks):
            res = b.n_mv(t_k)
            nmv[i], blocks[i] = res.n_mv, res.blocks
        pred_ci = np.full(n, math.nan)
        pred_nmv = np.full(n, math.nan)
        if car is not None and spatial_psd is not None and math.isfinite(speed_mps):
            pred_ci, pred_nmv = self._predict(car, speed_mps, spatial_psd, blocks, top)
        t0, c0 = self._clock(), self._cpu_clock()
        self._identify(t_k)
        self.identify_seconds.append(self._clock() - t0)
        self.identify_cpu_seconds.append(self._cpu_clock() - c0)
        return CarBodyOutput(t_k, np.asarray(self.positions_m, dtype=float), ci, pred_ci, nmv,
                             pred_nmv, blocks, nseg, self.identification, top, tuple(notes))

    def n_mv_band_hz(self) -> float:
        """Upper end of the predicted N_MV's integral: W_b's 100 Hz band limit, or 45 % of
        the car-body sample rate when that is lower, Hz."""
        rates = [f.fs_hz for f in self._filters if f is not None]
        return min([N_MV_F_MAX_HZ] + [0.45 * r for r in rates])

    def _predict(self, car: Settings, v: float,
                 spatial_psd: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                 blocks: NDArray[np.int64], top_hz: float,
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        from .model import model_for

        # c_I up to ``top_hz``, the band the measured one covers
        comfort = model_for(car if top_hz >= car.comfort.f_max_hz else
                            car.replace({"comfort.f_max_hz": top_hz}), self.positions_m)
        ci = np.asarray(comfort.comfort_index(v, spatial_psd).comfort_index, dtype=float)
        wide = model_for(car.replace({"comfort.f_max_hz": self.n_mv_band_hz()}),
                         self.positions_m)
        kernel = wide.weighted_response_power(v)
        lines = kernel * np.asarray(spatial_psd(wide.spatial_frequencies_rad_m(v)),
                                    dtype=float)[None, :]
        weights = wide.weights_hz
        nmv = np.empty(lines.shape[0])
        default_blocks = int(self._settings.comfort.n_mv_window_s // BLOCK_S)
        for i in range(lines.shape[0]):
            dist = block_mean_square(wide.freq_hz, weights, lines[i] / weights)
            k = int(blocks[i]) if blocks[i] > 0 else default_blocks
            nmv[i] = 6.0 * dist.rms_quantile(sample_percentile_level(k))
        return ci, nmv

    # -- identification ------------------------------------------------------------------
    def _skip(self, reason: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1

    def _cut_segments(self, t_k: float) -> None:
        front = self._front
        if front.t.size < 64:
            return
        if self._fs is None:
            self._fs = 1.0 / float(np.median(np.diff(front.t[:65])))
        fs = self._fs
        nper = segment_samples(fs, SEGMENT_S)
        hop = max(1, int(round(nper * (1.0 - OVERLAP))))
        if self._cs is None:
            self._cs = CrossSpectra(self.positions_m, fs, nper, self._settings.car.length_m,
                                    self._settings.comfort.f_max_hz)
        if self._next_seg is None:
            self._next_seg = float(front.t[0])
        while True:
            i0 = int(np.searchsorted(front.t, self._next_seg - 0.5 / fs))
            if i0 + nper > front.t.size:
                break
            seg_t = front.t[i0:i0 + nper]
            if seg_t[-1] > t_k:
                break
            gaps = np.flatnonzero(np.diff(seg_t) > GAP_FACTOR / fs)
            if gaps.size:
                self._skip("gap")
                self._next_seg = float(seg_t[gaps[-1] + 1])
                continue
            t0, t1 = float(seg_t[0]), float(seg_t[-1])
            self._next_seg = float(front.t[i0 + hop]) if i0 + hop < front.t.size else t1
            body = np.empty((len(self.positions_m), nper))
            ok = True
            for j, b in enumerate(self._body):
                lo = int(np.searchsorted(b.t, t0 - 1.0 / fs))
                hi = int(np.searchsorted(b.t, t1 + 1.0 / fs, side="right"))
                bt = b.t[lo:hi]
                if (bt.size < 2 or bt[0] > t0 + 0.5 / fs or bt[-1] < t1 - 0.5 / fs
                        or np.max(np.diff(bt)) > GAP_FACTOR / fs):
                    ok = False
                    break
                body[j] = np.interp(seg_t, bt, b.x[lo:hi])
            if not ok:
                self._skip("car_body_gap")
                continue
            v = self._speed_fn(t0, t1)
            if not (math.isfinite(v) and v >= max(self._settings.estimation.min_speed_mps,
                                                   1e-3)):
                self._skip("no_speed" if not math.isfinite(v) else "low_speed")
                continue
            # transformed by a later step (_step), at most STEPS_PER_OUTPUT per boundary
            self._pending.append((front.x[i0:i0 + nper].copy(), body, float(v)))
        keep_from = self._next_seg - 1.0 / fs
        front.drop_before(keep_from)
        for b in self._body:
            b.drop_before(keep_from - 1.0)

    def speed_needed_from_s(self) -> float:
        """Earliest stamp whose speed the next identification segment needs, s."""
        if self._next_seg is not None:
            return self._next_seg
        return float(self._front.t[0]) if self._front.t.size else math.inf

    def _identify(self, t_k: float) -> None:
        self._cut_segments(t_k)
        for _ in range(STEPS_PER_OUTPUT):
            if not self._step():
                break

    def _step(self) -> bool:
        """One bounded piece of the identification: add the oldest cut segment to the
        cross-spectra, else run one step of the fit in progress, else start a fit when a
        segment was added since the last one started. False when there was nothing to do."""
        cs = self._cs
        if cs is None:
            return False
        if self._pending:
            front, body, v = self._pending.popleft()
            cs.add_segment(front, body, v)
            self.segments_added += 1
            return True
        if self._fit is None:
            if cs.segments <= self._fit_segments:
                return False
            start = None
            if self.identification is not None and self.identification.theta:
                start = self.identification.theta
            self._fit = identify_steps(cs, self._settings, start=start)
            self._fit_segments = cs.segments
        try:
            next(self._fit)
            self.fit_evaluations += 1
        except StopIteration as stop:
            self.identification = stop.value
            self._fit = None
        return True

    def finish(self) -> Identification | None:
        """Run the fit in progress (and one on every segment) to its end; for the end of a
        replay."""
        while self._step():
            pass
        return self.identification


__all__ = ["CarBodyAnalysis", "CarBodyOutput", "IDENTIFIED", "STEPS_PER_OUTPUT"]
