"""ComfortPipeline: journal-box accelerations and speed in, track estimate and comfort out.

The one object both the live node and the offline replay drive. It is fed numpy chunks of any
size, in any interleaving of the front, rear and speed streams, and produces one
:class:`ComfortOutput` per publish boundary ``t_k = k * publish_period_s`` (data time).

Inputs
    The streams of :mod:`.streams` (``front``, ``rear``: journal boxes; ``speed``), pushed
    with :meth:`ComfortPipeline.push` (or :meth:`~ComfortPipeline.push_imu` /
    :meth:`~ComfortPipeline.push_speed`).

Finality of a boundary
    Boundaries are settled in :meth:`ComfortPipeline.pop_outputs` (never in the pushes), so a
    caller that pushes a whole recording and then pops gets the same outputs as one that pops
    after every small push. The rule is that of :mod:`.readiness`: ``t_k`` is final when both
    journal-box streams have data at or past ``t_k`` and, when ``speed.source`` is
    ``"topic"``, the speed stream has data at or past ``t_k - SPEED_LOOKBACK_S`` (see Speed),
    and so have the configured car-body streams (role ``AWAITED``), or when a journal-box
    stream is more than :data:`~.readiness.GRACE_S` past it. The
    boundaries settled before a stream reached them are counted per stream in
    :attr:`ComfortPipeline.settled_without`. A driver reading a recording passes the streams
    that still have messages to come to :meth:`~ComfortPipeline.pop_outputs` (the offline
    hold-back), and ``end_of_input`` once it has read them all (the boundaries both journal
    boxes reached are settled then, without the streams that stopped or never came); a live
    driver may wake at :meth:`~ComfortPipeline.wake_stamp_ns`.

What a boundary does
    Welch segments (see :mod:`.welch`) that end at or before ``t_k`` get their speed and join
    the :class:`~.estimator.TrackEstimator` (with ``"topic"``, with the speed samples too: a
    segment over a speed change is taken on equal distance steps, :mod:`.distance`); segments
    that start before ``t_k - window_s`` are forgotten; A_v is fitted to the window; comfort
    is predicted at the speed at the stamp (``"topic"``: :func:`~.along_line.speed_at_stamp`;
    ``"delay"``: the line through the newest pair speeds taken to ``t_k``; ``"fixed"``:
    ``speed.fixed_mps``), rounded to 0.01 m/s (so the model's per-speed cache
    is hit at steady speed): the headline c_I with its 95 % interval from the best shape fit of
    the measured spectrum (:mod:`.along_line`, :mod:`.headline`), the ORE-fit c_I, and the c_I
    of the grid-averaged measured S_z; with EN 13848-5 sigma, the shape fits, the distance and
    the GNSS position. The output stamp is ``t_k``, the end of the data window.

Speed
    ``"topic"``: a segment's speed is the time average over the segment of the linearly
    interpolated speed samples stamped at or before ``t_k - SPEED_LOOKBACK_S`` (the last of them
    held to the segment's end); it needs samples no more than :data:`SPEED_STALE_S` apart
    over the segment (else the segment is counted as ``"no_speed"`` and not used). With no
    such speed sample within :data:`SPEED_STALE_S` before ``t_k``, there is no output (the
    speed is stale). The look-back lets a boundary settle as soon as the journal boxes pass
    it, instead of waiting up to a speed period for the next speed sample (which would add
    that wait to the live latency), while live and offline runs still use the same
    samples. ``"fixed"``: ``speed.fixed_mps``. ``"delay"``: each segment's speed is the delay
    speed of its own front/rear pair (:mod:`.speed_estimation`), so that a train braking over
    the window has each segment at its own speed; a segment whose pair's phase does not
    follow a delay (:data:`PAIR_MIN_PHASE_CONSISTENCY`) has none and is not used. The delay
    speed of the window is computed in every mode as a cross-check.

Settings changes (:meth:`ComfortPipeline.apply_settings`)
    car, suspension, structure, comfort: the model is rebuilt at the next output, the kept
    segments stay. track corners, estimation window/band/minimum speed, speed source: the
    next output is evaluated from the kept segments with the new values (segments already
    forgotten by a shorter window do not come back). estimation.segment_s/overlap: the Welch
    streams restart and the kept segments are cleared (their geometry no longer matches).
    publish_period_s: boundaries continue on the new period after the last one settled.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import readiness
from .along_line import AlongLine, AlongLineResult, speed_at_stamp
from .band import usable_band
from .car_body import CarBodyAnalysis, CarBodyOutput
from .errors import DataError, ParameterError
from .estimator import CHANNELS, KeptSegment, NoEstimate, TrackEstimate, TrackEstimator
from .params import MAX_SPEED_MPS, EstimationParams, Settings, TrackParams
from .speed_estimation import (
    PAIR_MIN_PHASE_CONSISTENCY,
    SPEED_CHECK_PAIRS,
    DelayCache,
    DelayEstimate,
    estimate_delay,
    pair_segments,
    speed_check_note,
    trusted_speed,
)
from .streams import Role, StreamSpec, car_body_index, car_body_name, merge_counts, stream, streams
from .time_line import (
    Verdict,
    far_ahead,
    far_behind,
    judge_ahead,
    judge_behind,
    returns_from_ahead,
)
from .welch import StreamingWelch, WelchSegment

if TYPE_CHECKING:  # pragma: no cover
    from .model import CarBodyModel

__all__ = ["ChannelStatus", "ComfortOutput", "ComfortPipeline", "EstimatorFactory",
           "PipelineStatus", "SpeedStatus", "TrackEstimate", "SPEED_LOOKBACK_S",
           "SPEED_STALE_S"]



class EstimatorFactory(Protocol):
    """Makes the pipeline's estimator (:class:`~.estimator.TrackEstimator` or a subclass)."""

    def __call__(self, estimation: EstimationParams, track: TrackParams, car_length_m: float,
                 *, cache: bool) -> TrackEstimator: ...


#: speed samples further apart than this (or older at a boundary) are stale, s
SPEED_STALE_S = 2.0
#: a boundary t_k uses the speed samples stamped at or before t_k - this, s (>= the period of
#: the speed source, so that a boundary never waits for the speed topic)
SPEED_LOOKBACK_S = 0.25
#: speed.source = delay: the pairs the speed at the stamp is extrapolated from
DELAY_TREND_PAIRS = 2


@dataclass(frozen=True, eq=False)
class ComfortOutput:
    """One published result.

    Attributes
    ----------
    stamp_s : float
        End of the data window, s.
    estimate : TrackEstimate
        The track estimate it rests on.
    positions_m : ndarray
        Positions along the car, m.
    comfort_index : ndarray
        Headline c_I at each position (best shape fit of the measured spectrum, the ORE fit
        outside the measured range), at the speed at the stamp ``estimate.speed_mps``
        rounded to 0.01 m/s.
    comfort_index_measured_psd : ndarray
        c_I from the grid-averaged measured spatial PSD at each position.
    comfort_index_ore_fit : ndarray
        c_I from the ORE fit at each position (``comfort_index`` when not given).
    along : AlongLineResult or None
        Interval of the headline c_I, sigma_D1/D2, shape fits, distance, position.
    car_body : CarBodyOutput or None
        Measured and predicted comfort at the car-body accelerometers, and the identified
        car (None without ``car_body.positions_m``).
    """

    stamp_s: float
    estimate: TrackEstimate
    positions_m: NDArray[np.float64]
    comfort_index: NDArray[np.float64]
    comfort_index_measured_psd: NDArray[np.float64]
    comfort_index_ore_fit: NDArray[np.float64] = None  # type: ignore[assignment]
    along: AlongLineResult | None = None
    car_body: CarBodyOutput | None = None

    def __post_init__(self) -> None:
        if self.comfort_index_ore_fit is None:
            object.__setattr__(self, "comfort_index_ore_fit", self.comfort_index)

    @property
    def comfort_index_ci95(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """95 % interval of the headline c_I (NaN without)."""
        if self.along is None:
            nan = np.full(np.shape(self.comfort_index), math.nan)
            return nan, nan
        return self.along.comfort.ci95_low, self.along.comfort.ci95_high

    def _along(self, name: str) -> float:
        return math.nan if self.along is None else float(getattr(self.along, name))

    @property
    def distance_m(self) -> float:
        """Distance since the first journal-box sample of the time line, m."""
        return self._along("distance_m")

    @property
    def lat_deg(self) -> float:
        return self._along("lat_deg")

    @property
    def lon_deg(self) -> float:
        return self._along("lon_deg")

    @property
    def sigma_d1_mm(self) -> float:
        """EN 13848-5 sigma of the longitudinal level, 3-25 m, mm (NaN: not covered)."""
        return math.nan if self.along is None else self.along.quality.sigma_d1_mm

    @property
    def sigma_d2_mm(self) -> float:
        """EN 13848-5 sigma of the longitudinal level, 25-70 m, mm (NaN: not covered)."""
        return math.nan if self.along is None else self.along.quality.sigma_d2_mm


@dataclass(frozen=True)
class ChannelStatus:
    """State of one journal-box stream."""

    last_stamp_s: float | None
    sample_rate_hz: float | None
    samples_used: int
    samples_in: int
    segments: int
    drops: dict[str, int] = field(default_factory=dict)
    #: samples flagged nan / inf / clipped as they arrived (since start)
    samples_flagged: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class SpeedStatus:
    """State of the speed input."""

    source: str
    value_mps: float | None
    age_s: float | None
    last_stamp_s: float | None
    delay_speed_mps: float | None
    delay_coherence: float | None
    drops: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class PipelineStatus:
    """Snapshot for diagnostics.

    ``reason`` says why there is no estimate (None when the latest boundary had one).
    """

    channels: dict[str, ChannelStatus]
    speed: SpeedStatus
    segments_in_window: int
    estimate: TrackEstimate | None
    reason: str | None
    last_output_stamp_s: float | None
    outputs: int


def _speed_value_drops(v: NDArray[np.float64]) -> list[tuple[str, NDArray[np.bool_]]]:
    """Why speed values are dropped, by reason (a mask each; above MAX_SPEED_MPS, 720 km/h:
    no train, a corrupt sample; kept, it would be the speed at the stamp and the
    distance's)."""
    return [("nan", np.isnan(v)), ("inf", np.isinf(v)), ("negative", v < 0),
            ("high_speed", v > MAX_SPEED_MPS)]


def _speed_value_ok(v: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Speed values that are kept (none of :func:`_speed_value_drops`)."""
    ok = np.ones(v.shape, dtype=bool)
    for _, mask in _speed_value_drops(v):
        ok &= ~mask
    return ok


class ComfortPipeline:
    """Streaming track estimation and comfort prediction (see the module docstring).

    Parameters
    ----------
    settings : Settings
        All settings; see :meth:`apply_settings` for changes while running.
    cache : bool
        Keep per-segment fit terms and per-pair cross-spectra from one output to the next
        (default). False recomputes everything at every output (the reference path; same
        results to rounding).
    estimator_factory : callable
        Makes the :class:`~.estimator.TrackEstimator` (called as ``TrackEstimator``); tests
        give a subclass that records what each estimate used.
    """

    def __init__(self, settings: Settings, *, cache: bool = True,
                 estimator_factory: EstimatorFactory = TrackEstimator) -> None:
        if not isinstance(settings, Settings):
            raise ParameterError("settings", type(settings).__name__, "must be a Settings")
        self._settings = settings
        self._welch: dict[str, StreamingWelch] = {}
        self._old_drops: dict[str, dict[str, int]] = {c: {} for c in CHANNELS}
        self._old_flagged: dict[str, dict[str, int]] = {c: {} for c in CHANNELS}
        self._new_streams()
        self._pending: dict[str, list[WelchSegment]] = {c: [] for c in CHANNELS}
        self._cache = bool(cache)
        self._estimator = estimator_factory(settings.estimation, settings.track,
                                            settings.car.length_m, cache=self._cache)
        self._speed_t = np.empty(0)
        self._speed_v = np.empty(0)
        self._speed_last_t = -math.inf
        #: a last speed sample far behind or ahead (time_line), held for the next one to decide
        self._speed_suspect: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        #: the last speed stamp before the latest jump ahead (time_line; -inf: none since the
        #: last jump back)
        self._speed_ahead_from = -math.inf
        self._speed_received = 0
        self._speed_drops: dict[str, int] = {}
        self._seg_drops: dict[str, dict[str, int]] = {c: {} for c in CHANNELS}
        self._next_k: int | None = None
        self._first_stamp: float | None = None
        #: start of the earliest journal-box segment of the run (any time line)
        self._first_segment_s: float | None = None
        self._settled_stamp: float | None = None
        self._outputs: list[ComfortOutput] = []
        self._n_outputs = 0
        self._last_output_stamp: float | None = None
        self._latest: TrackEstimate | None = None
        self._reason: str | None = "no data yet"
        self._delay: DelayEstimate | None = None
        self._delay_cache: DelayCache | None = DelayCache() if self._cache else None
        #: speed.source = delay: each front/rear pair's own delay speed (NaN: not reliable),
        #: kept while the pair is in the window, and the segments' speeds of the last boundary
        self._pair_speeds: dict[tuple[WelchSegment, WelchSegment], float] = {}
        self._segment_delay_speeds: dict[WelchSegment, float] = {}
        #: the speed check's pair speeds (``speed.source`` topic or fixed), newest pairs only
        self._check_speeds: dict[tuple[WelchSegment, WelchSegment], float] = {}
        self._model: CarBodyModel | None = None
        self._model_key: tuple[object, ...] | None = None
        self._epoch = 0
        self._stream_epoch = {s.name: 0 for s in streams()}
        #: latest stamp handed to :meth:`push` per stream (the offline hold-back)
        self._heads: dict[str, float] = {}
        self._along = AlongLine()
        self._fix_drops = 0
        self._car_body: CarBodyAnalysis | None = None
        self._body_welch: dict[str, StreamingWelch] = {}
        self._new_car_body()
        #: boundaries settled by the grace rule before this stream ("front", "rear", "speed")
        #: reached them (silent, or more than GRACE_S behind the latest journal box): outputs
        #: that may differ from a run on the whole recording
        self.settled_without: dict[str, int] = {}

    # -- inputs --------------------------------------------------------------------------
    def push(self, name: str, stamps_s: ArrayLike, values: ArrayLike) -> None:
        """Add samples of the registered stream ``name`` (:mod:`.streams`): journal-box
        specific force (m/s^2, :meth:`push_imu`), speed (m/s, :meth:`push_speed`), car-body
        specific force (:meth:`push_car_body`) or GNSS fixes (``values`` rows
        ``(latitude_deg, longitude_deg, valid)``, :meth:`push_fix`).

        Raises
        ------
        ParameterError
            For a stream nobody registered.
        DataError
            For arrays of different lengths.
        """
        spec = stream(name)
        t = np.asarray(stamps_s, dtype=np.float64)
        fin = t[np.isfinite(t)]
        if fin.size:
            self._heads[name] = max(self._heads.get(name, -math.inf), float(np.max(fin)))
        if spec.kind == "speed":
            self.push_speed(t, values)
        elif spec.kind == "journal_box":
            self.push_imu(name, t, values)
        elif spec.kind == "car_body":
            self.push_car_body(name, t, values)
        elif spec.kind == "fix":
            rows = np.asarray(values, dtype=np.float64)
            if rows.ndim != 2 or rows.shape[1] != 3:
                raise DataError(f"fix: expected rows of (latitude, longitude, valid), got an "
                                f"array of shape {rows.shape}")
            self.push_fix(t, rows[:, 0], rows[:, 1], rows[:, 2] > 0)
        else:
            raise ParameterError("channel", name, f"the pipeline has no consumer for streams "
                                 f"of kind {spec.kind!r}")

    def push_imu(self, channel: str, stamps_s: ArrayLike, accel_z_mps2: ArrayLike) -> None:
        """Add journal-box samples (specific force, gravity included, m/s^2).

        Raises
        ------
        ParameterError
            For an unknown channel.
        DataError
            For arrays of different lengths.
        """
        if channel not in CHANNELS:
            raise ParameterError("channel", channel, f"must be one of {list(CHANNELS)}")
        w = self._welch[channel]
        restarts = w.restarts
        before = w.last_stamp_s
        segs = w.push(stamps_s, accel_z_mps2)
        if w.restarts > restarts:
            last = w.last_stamp_s if w.last_stamp_s is not None else -math.inf
            if self._stream_epoch[channel] == self._epoch and w.last_jump_returned:
                # back to where it was before a stretch stamped ahead (StreamingWelch.
                # last_jump_returned): the same time line; the stretch's segments are not used
                ahead = [g for g in self._pending[channel] + segs if g.end_s > last]
                for _ in ahead:
                    self._count_seg(channel, "time_jump")
                self._pending[channel] = [g for g in self._pending[channel] if g.end_s <= last]
                segs = [g for g in segs if g.end_s <= last]
            else:
                # stamps jumped back: only what follows the jump belongs to the new time line
                segs = [g for g in segs if g.end_s <= last]
                self._pending[channel] = []
                self._restart_stream(channel, stamps_s)
        elif self._stream_epoch[channel] < self._epoch and not self._rejoins(channel,
                                                                              stamps_s):
            # this stream has not jumped back yet: its data belong to the old time line
            for _ in segs:
                self._count_seg(channel, "time_jump")
            return
        if w.restarts > restarts:
            self._note_first(stamps_s)
        else:
            # not the stamps far behind the stream (out of place, e.g. zeros): they would
            # put the first boundary at the epoch
            t = np.asarray(stamps_s, dtype=np.float64).ravel()
            lead = np.maximum.accumulate(np.concatenate((
                [before if before is not None else -math.inf], np.where(np.isfinite(t), t,
                                                                       -math.inf))))[:-1]
            self._note_first(t[~far_behind(t, lead)])
        if segs:
            start = min(g.start_s for g in segs)
            self._along.note_first_segment(start)
            if self._first_segment_s is None or start < self._first_segment_s:
                self._first_segment_s = start
        self._pending[channel].extend(segs)
        if channel == "front" and self._car_body is not None:
            self._car_body.push_front(stamps_s, accel_z_mps2)

    def push_car_body(self, name: str, stamps_s: ArrayLike, accel_z_mps2: ArrayLike) -> None:
        """Add car-body accelerometer samples (``car_body/imu_<i>``, specific force, m/s^2).

        A channel beyond ``car_body.positions_m`` is not analysed (its samples are counted
        as ``"not_configured"`` drops).
        """
        w = self._body_welch.get(name)
        if w is None or self._car_body is None:
            n = int(np.asarray(stamps_s).size)
            d = self._seg_drops.setdefault(name, {})
            d["not_configured"] = d.get("not_configured", 0) + n
            return
        index = car_body_index(name)
        restarts = w.restarts
        segs = w.push(stamps_s, accel_z_mps2)
        if w.restarts > restarts:
            self._stream_epoch[name] = self._epoch  # jumped back: joins the current time line
        self._car_body.push_body(index, stamps_s, accel_z_mps2)
        self._car_body.push_body_segments(index, segs)

    def push_speed(self, stamps_s: ArrayLike, speed_mps: ArrayLike) -> None:
        """Add speed samples (m/s). Samples that are NaN, infinite, negative or above
        :data:`~.params.MAX_SPEED_MPS` (``nan``, ``inf``, ``negative``, ``high_speed``), with a
        stamp that is not finite (``bad_stamp``), duplicate or out of order, or far from the
        stream's time line (``time_jump``, :mod:`.time_line`) are dropped and counted
        (:attr:`drops`)."""
        t = np.asarray(stamps_s, dtype=np.float64).ravel()
        v = np.asarray(speed_mps, dtype=np.float64).ravel()
        if t.shape != v.shape:
            raise DataError(f"speed stamps ({t.size}) and values ({v.size}) differ in length")
        if t.size == 0:
            return
        self._speed_received += t.size
        if self._speed_suspect is not None:
            t = np.concatenate((self._speed_suspect[0], t))
            v = np.concatenate((self._speed_suspect[1], v))
            self._speed_suspect = None
        self._push_speed_stamped(t, v)

    def _push_speed_stamped(self, t: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        """:meth:`push_speed` after the counting: each stamp far behind or ahead of the
        stream is judged by the next one (:mod:`.time_line`), in stamp order as a journal
        box's are; one out of place is an ``out_of_order`` drop."""
        # a sample whose value is dropped (NaN, negative, ...) neither moves the stream's
        # time line nor is judged by it: it is counted by its value
        good = _speed_value_ok(v)
        latest = self._speed_last_t  # the stream's latest stamp
        line = np.maximum.accumulate(np.concatenate(([latest], np.where(
            np.isfinite(t) & good, t, -np.inf))))[:-1]
        far = np.flatnonzero(good & (far_behind(t, line) | far_ahead(t, line)))
        if far.size == 0:  # the usual case: nothing to judge
            self._accept_speed(t, v)
            return
        first = int(far[0])
        self._accept_speed(t[:first], v[:first])
        latest = float(line[first])
        stamps = t.tolist()
        ok = good.tolist()
        goods = np.flatnonzero(good)
        start = first  # the samples from here to the current one are kept unless out
        out: list[int] = []
        i = first
        while i < t.size:
            ti = stamps[i]
            behind = ok[i] and far_behind(ti, latest)
            if not (behind or (ok[i] and far_ahead(ti, latest))):
                if ok[i] and math.isfinite(ti):
                    latest = max(latest, ti)
                i += 1
                continue
            n = int(goods.searchsorted(i, side="right"))  # the next sample with a value
            following = stamps[int(goods[n])] if n < goods.size else None
            verdict = (judge_behind(ti, following, latest) if behind
                       else judge_ahead(ti, following))
            if verdict is Verdict.OUT_OF_PLACE:
                # (dropped; one kept far ahead would make every sample after it look late)
                out.append(i)
                i += 1
                continue
            self._accept_speed_except(t[start:i], v[start:i], [j - start for j in out])
            out, start = [], i
            if verdict is Verdict.HOLD:  # the next sample decides
                self._speed_suspect = (t[i:], v[i:])
                return
            if not behind:  # a pause (or a stretch stamped ahead): where it began
                self._speed_ahead_from = latest
                latest = ti
                i += 1
                continue
            returned = returns_from_ahead(ti, self._speed_ahead_from)
            self._speed_ahead_from = -math.inf
            if self._stream_epoch["speed"] == self._epoch and returned:
                # back to where it was before a stretch stamped ahead: the same time line;
                # the samples of the stretch are dropped
                keep = self._speed_t < ti
                self._count_speed("time_jump", int(np.count_nonzero(~keep)))
                self._speed_t, self._speed_v = self._speed_t[keep], self._speed_v[keep]
                self._speed_last_t = (float(self._speed_t[-1]) if self._speed_t.size
                                      else -math.inf)
            else:
                self._count_speed("time_jump", 1)
                self._speed_t = np.empty(0)
                self._speed_v = np.empty(0)
                self._speed_last_t = -math.inf
                self._restart_stream("speed", t[i:])
            latest = self._speed_last_t  # the sample is judged again on the new line
        self._accept_speed_except(t[start:], v[start:], [j - start for j in out])

    def _accept_speed_except(self, t: NDArray[np.float64], v: NDArray[np.float64],
                             out: list[int]) -> None:
        """:meth:`_accept_speed` of the samples but those at ``out`` (out of place, counted
        as ``out_of_order``)."""
        if out:
            self._count_speed("out_of_order", len(out))
            keep = np.ones(t.size, dtype=bool)
            keep[out] = False
            t, v = t[keep], v[keep]
        self._accept_speed(t, v)

    def _accept_speed(self, t: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        """Speed samples the time-line rule has passed (:meth:`_push_speed_stamped`): kept, or
        counted as ``time_jump`` while the speed stream is still on an old time line."""
        if self._stream_epoch["speed"] < self._epoch and not self._rejoins("speed", t):
            self._count_speed("time_jump", int(t.size))
            return
        self._push_speed_samples(t, v)

    def _push_speed_samples(self, t: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        if t.size == 0:
            return
        ok = np.ones(t.size, dtype=bool)
        for reason, mask in (("bad_stamp", ~np.isfinite(t)), *_speed_value_drops(v)):
            mask = mask & ok
            self._count_speed(reason, int(np.sum(mask)))
            ok &= ~mask
        idx = np.flatnonzero(ok)
        tt, vv = t[idx], v[idx]
        prev = np.maximum.accumulate(np.concatenate(([self._speed_last_t], tt)))[:-1]
        dup = tt == prev
        late = tt < prev
        self._count_speed("duplicate", int(np.sum(dup)))
        self._count_speed("out_of_order", int(np.sum(late)))
        good = ~(dup | late)
        self._note_first(tt[good])
        if np.any(good):
            self._speed_t = np.concatenate((self._speed_t, tt[good]))
            self._speed_v = np.concatenate((self._speed_v, vv[good]))
            self._speed_last_t = float(self._speed_t[-1])

    def push_fix(self, stamps_s: ArrayLike, latitude_deg: ArrayLike, longitude_deg: ArrayLike,
                 valid: ArrayLike | None = None) -> None:
        """Add GNSS fixes (degrees; ``valid`` False for a no-fix status). Invalid, out of
        range and not increasing fixes are dropped and counted (:attr:`fix_drops`)."""
        self._fix_drops += self._along.push_fix(stamps_s, latitude_deg, longitude_deg, valid)

    @property
    def first_segment_start_s(self) -> float | None:
        """Start of the earliest journal-box Welch segment (data time, s; None before one):
        where the data of the run begin, stamps out of place before them (a driver's zeros
        before its clock was set) not counted."""
        return self._first_segment_s

    @property
    def fix_drops(self) -> int:
        """Fixes dropped (invalid, out of range, not later than the previous one)."""
        return self._fix_drops

    # -- outputs -------------------------------------------------------------------------
    def pop_outputs(self, more_to_come: Collection[str] = (), *,
                    end_of_input: bool = False) -> list[ComfortOutput]:
        """Settle every boundary the data has passed; return their outputs (oldest first).

        ``more_to_come``: offline, the streams of which the recording still holds messages.
        While one of them lags the others by more than :data:`~.readiness.LAG_S`, nothing is
        settled and the list is empty (:func:`~.readiness.may_settle_offline`): a live run
        would have had that stream's data in time.

        ``end_of_input``: offline, the recording has been read to its end (no stream has data
        to come): the boundaries both journal boxes have reached are settled without the
        streams that stopped before them or never came (counted in :attr:`settled_without`;
        :mod:`.readiness`, "End of input"). A live driver never passes it. A last speed sample
        held for the next one to judge (:mod:`.time_line`) has none: it is an
        ``out_of_order`` drop.
        """
        if end_of_input and more_to_come:
            raise ParameterError("more_to_come", sorted(more_to_come),
                                 "must be empty with end_of_input (nothing is to come)")
        if end_of_input and self._speed_suspect is not None:
            # the held sample is out of place; those after it only have values to drop
            (t, v), self._speed_suspect = self._speed_suspect, None
            self._count_speed("out_of_order", 1)
            self._accept_speed(t[1:], v[1:])
        if more_to_come and not readiness.may_settle_offline(self._heads, self._reaches(),
                                                             more_to_come):
            return []
        self._settle(end_of_input)
        out, self._outputs = self._outputs, []
        return out

    def wake_stamp_ns(self) -> int | None:
        """Stamp (integer ns) of the first boundary past what both journal boxes delivered:
        a journal-box sample stamped at or after it may make an output ready (None until
        both have data). See :func:`~.readiness.wake_stamp_ns`."""
        return readiness.wake_stamp_ns(self._settings.publish_period_s, self._reaches())

    def settle_note(self) -> str | None:
        """:attr:`settled_without` in words, None when every boundary had every stream."""
        return readiness.settled_without_note(self.settled_without)

    @property
    def estimator(self) -> TrackEstimator:
        """The track estimator (read it; the pipeline feeds it)."""
        return self._estimator

    @property
    def drops(self) -> dict[str, dict[str, int]]:
        """``{channel: {reason: count}}`` for ``"front"``, ``"rear"``, ``"speed"``, ``"fix"``
        and the configured car-body channels.

        IMU counts are in segments (see :mod:`.welch` for the reasons, plus ``"no_speed"`` and
        ``"low_speed"``); speed and fix counts are in samples (``"invalid_fix"``).
        """
        out: dict[str, dict[str, int]] = {}
        for spec in streams():
            c = spec.name
            if spec.kind == "speed":
                out[c] = merge_counts(self._speed_drops)
            elif spec.kind == "journal_box":
                out[c] = merge_counts(self._old_drops[c], self._welch[c].drops,
                                      self._seg_drops[c], self._estimator.drops[c])
            elif spec.kind == "car_body" and c in self._body_welch:
                out[c] = merge_counts(self._old_drops.get(c, {}), self._body_welch[c].drops,
                                      self._seg_drops.get(c, {}))
            elif spec.kind == "fix":
                out[c] = {"invalid_fix": self._fix_drops} if self._fix_drops else {}
        return out

    @property
    def car_body(self) -> CarBodyAnalysis | None:
        """The car-body analysis (None without ``car_body.positions_m``)."""
        return self._car_body

    def status(self, now_s: float | None = None) -> PipelineStatus:
        """A snapshot; ages are relative to ``now_s`` (default: the latest data stamp)."""
        drops = self.drops
        chans = {}
        welches = {**self._welch, **self._body_welch}
        for c in (*CHANNELS, *self._body_welch):
            w = welches[c]
            flagged = merge_counts(self._old_flagged.get(c, {}), w.samples_flagged)
            chans[c] = ChannelStatus(last_stamp_s=w.last_stamp_s, sample_rate_hz=w.fs_hz,
                                     samples_used=w.samples_used, samples_in=w.samples_in,
                                     segments=w.segments_out, drops=drops[c],
                                     samples_flagged=flagged)
        stamps = [s for s in (self._welch["front"].last_stamp_s,
                              self._welch["rear"].last_stamp_s) if s is not None]
        if math.isfinite(self._speed_last_t):
            stamps.append(self._speed_last_t)
        ref = now_s if now_s is not None else (max(stamps) if stamps else None)
        src = self._settings.speed.source
        if src == "fixed":
            value: float | None = self._settings.speed.fixed_mps
            age = None
            last = None
        elif src == "delay":
            value = self._window_delay_speed()
            last = self._settled_stamp
            age = None if (ref is None or last is None) else ref - last
        else:
            have = self._speed_v.size > 0
            value = float(self._speed_v[-1]) if have else None
            last = self._speed_last_t if have else None
            age = None if (ref is None or last is None) else ref - last
        d = self._delay
        speed = SpeedStatus(source=src, value_mps=value, age_s=age, last_stamp_s=last,
                            delay_speed_mps=self._window_delay_speed(),
                            delay_coherence=None if d is None else d.coherence,
                            drops=drops["speed"])
        win = 0 if self._settled_stamp is None else len(
            self._estimator.window(self._settled_stamp))
        return PipelineStatus(channels=chans, speed=speed, segments_in_window=win,
                              estimate=self._latest, reason=self._reason,
                              last_output_stamp_s=self._last_output_stamp,
                              outputs=self._n_outputs)

    @property
    def settings(self) -> Settings:
        return self._settings

    # -- settings ------------------------------------------------------------------------
    def apply_settings(self, settings: Settings) -> None:
        """Adopt new settings (see the module docstring for what each change does)."""
        if not isinstance(settings, Settings):
            raise ParameterError("settings", type(settings).__name__, "must be a Settings")
        old = self._settings
        self._settings = settings
        if (old.estimation.segment_s != settings.estimation.segment_s
                or old.estimation.overlap != settings.estimation.overlap):
            for c in CHANNELS:
                self._old_drops[c] = merge_counts(self._old_drops[c], self._welch[c].drops)
                self._old_flagged[c] = merge_counts(self._old_flagged[c],
                                                    self._welch[c].samples_flagged)
            for c, w in self._body_welch.items():
                self._old_drops[c] = merge_counts(self._old_drops.get(c, {}), w.drops)
                self._old_flagged[c] = merge_counts(self._old_flagged.get(c, {}),
                                                    w.samples_flagged)
            self._new_streams()
            self._pending = {c: [] for c in CHANNELS}
            self._estimator.clear()
            self._new_car_body()
        elif self._car_body is not None:
            self._car_body.apply_settings(settings)
        self._estimator.configure(settings.estimation, settings.track, settings.car.length_m)
        if (old.car.length_m != settings.car.length_m
                or old.estimation.band_hz != settings.estimation.band_hz):
            # each pair's delay speed is l / delay over the band: none is kept from before
            self._pair_speeds, self._check_speeds, self._segment_delay_speeds = {}, {}, {}
        if old.publish_period_s != settings.publish_period_s and self._settled_stamp is not None:
            self._next_k = readiness.boundary_after(self._settled_stamp,
                                                    settings.publish_period_s)

    # -- internals -----------------------------------------------------------------------
    def _new_streams(self) -> None:
        est = self._settings.estimation
        self._welch = {c: StreamingWelch(est.segment_s, est.overlap) for c in CHANNELS}

    def _new_car_body(self) -> None:
        """Car-body analysis and its channels' Welch streams (none without positions); an
        identification already made is kept (the car has not changed)."""
        s = self._settings
        n = len(s.car_body.positions_m)
        if n == 0:
            self._car_body, self._body_welch = None, {}
            return
        old = self._car_body
        self._car_body = CarBodyAnalysis(s, self._span_speed_now)
        if old is not None:
            self._car_body.keep_identification(old)
        self._body_welch = {car_body_name(i): StreamingWelch(s.estimation.segment_s,
                                                             s.estimation.overlap)
                            for i in range(n)}

    def _rejoins(self, stream: str, stamps_s: ArrayLike) -> bool:
        """Whether ``stream``, still on an old time line, joins the current one with these
        stamps (and joins it if so): when the stream has stamps of its own line already and
        the current line has reached these, i.e. its latest stamp lies within
        :data:`~.time_line.TIME_JUMP_S` of their span (the first not far ahead of it, the last
        not far behind it).

        That is where the others are after a short stretch of one stream stamped far behind
        and then right again (a timestamp glitch), or after old messages of one stream sent
        again (its line runs through them up to the present): the others carry on with it
        instead of being dropped for good. After a true jump back (a recording played again,
        a clock reset) a stream that has not jumped yet runs ahead of the new line by the
        jump and stays out until it jumps too, which it does within the same batch offline
        and within moments live, long before the line could reach it."""
        t = np.asarray(stamps_s, dtype=np.float64).ravel()
        t = t[np.isfinite(t)]
        latest = [self._latest_stamp(name) for name, epoch in self._stream_epoch.items()
                  if epoch == self._epoch and name in (*CHANNELS, "speed")]
        current = max((x for x in latest if math.isfinite(x)), default=math.nan)
        own = self._latest_stamp(stream)  # a stream going on along its own line
        if (t.size == 0 or not math.isfinite(current) or not math.isfinite(own)
                or far_ahead(float(t[0]), current) or far_behind(float(t[-1]), current)):
            return False
        self._stream_epoch[stream] = self._epoch
        return True

    def _latest_stamp(self, stream: str) -> float:
        """The latest accepted stamp of a journal box or of the speed (NaN: none)."""
        if stream == "speed":
            return self._speed_last_t if math.isfinite(self._speed_last_t) else math.nan
        last = self._welch[stream].last_stamp_s
        return math.nan if last is None else float(last)

    def _restart_stream(self, stream: str, stamps_s: ArrayLike) -> None:
        """A stream's stamps jumped back. The first stream to do so starts a new time line:
        kept segments, pending segments and speeds of the old one are forgotten, boundaries
        start again; the other streams join it when they jump back too (until then they count
        as silent, and their data as ``"time_jump"`` drops)."""
        if self._stream_epoch[stream] == self._epoch:
            self._epoch += 1
            self._estimator.clear()
            for c in CHANNELS:
                for _ in self._pending[c]:
                    self._count_seg(c, "time_jump")
                self._pending[c] = []
            self._next_k = None
            self._first_stamp = None
            self._last_output_stamp = None  # the old line's outputs are no longer current
            self._settled_stamp = None
            self._along.restart()
            est = self._settings.estimation
            for c in self._body_welch:
                self._body_welch[c] = StreamingWelch(est.segment_s, est.overlap)
            if self._car_body is not None:
                old = self._car_body
                self._car_body = CarBodyAnalysis(self._settings, self._span_speed_now)
                self._car_body.keep_identification(old)
            self._fail("input stamps jumped back: estimation restarted")
        self._stream_epoch[stream] = self._epoch
        self._note_first(stamps_s)

    def _note_first(self, stamps_s: ArrayLike) -> None:
        t = np.asarray(stamps_s, dtype=np.float64).ravel()
        t = t[np.isfinite(t)]
        if t.size:
            first = float(np.min(t))
            if self._first_stamp is None or first < self._first_stamp:
                self._first_stamp = first

    def _count_speed(self, reason: str, n: int) -> None:
        if n > 0:
            self._speed_drops[reason] = self._speed_drops.get(reason, 0) + n

    def _count_seg(self, channel: str, reason: str) -> None:
        d = self._seg_drops[channel]
        d[reason] = d.get(reason, 0) + 1

    def _reached_s(self, spec: StreamSpec) -> float:
        """How far stream ``spec`` settles boundaries (-inf while silent or on an old time
        line): a journal box its last stamp, the speed its last stamp plus the look-back."""
        if self._stream_epoch.get(spec.name, self._epoch) < self._epoch:
            return -math.inf
        if spec.kind == "speed":
            return self._speed_last_t + SPEED_LOOKBACK_S
        if spec.kind == "journal_box":
            e = self._welch[spec.name].last_stamp_s
            return -math.inf if e is None else e
        if spec.kind == "car_body":
            w = self._body_welch.get(spec.name)
            e = None if w is None else w.last_stamp_s
            return -math.inf if e is None else e
        if spec.kind == "fix":  # Role.IGNORED: settles nothing
            return -math.inf
        raise ParameterError("channel", spec.name, f"the pipeline has no consumer for streams "
                             f"of kind {spec.kind!r}")

    def _reaches(self) -> list[readiness.Reach]:
        return [readiness.Reach(s.name, self._reached_s(s), s.role(self._settings))
                for s in streams()]

    def _settle(self, end_of_input: bool = False) -> None:
        reaches = self._reaches()
        settling = [r.reached_s for r in reaches
                    if r.role is Role.SETTLES and math.isfinite(r.reached_s)]
        if not settling:
            return
        p = self._settings.publish_period_s
        if self._next_k is None:
            first = self._first_stamp if self._first_stamp is not None else max(settling)
            self._next_k = readiness.boundary_after(first, p)
        self._next_k = max(self._next_k,
                           self._first_boundary_with_data(self._next_k, p, settling))
        for k, t_k, missing in readiness.due_boundaries(self._next_k, p, reaches,
                                                        end_of_input=end_of_input):
            for name in missing:
                self.settled_without[name] = self.settled_without.get(name, 0) + 1
            self._boundary(t_k)
            self._next_k = k + 1
        self._trim_speed()

    def _first_boundary_with_data(self, next_k: int, period_s: float,
                                  settling: Sequence[float]) -> int:
        """The first boundary from ``next_k`` whose window can hold a segment.

        A boundary whose window holds no segment gives no output. After a pause longer than
        the window (a recording stopped for an hour; a stream whose first stamps are zeros,
        before its clock was set) the boundaries of the pause are passed over at once, not
        one by one: 1.7e9 s of them from a stamp of 0 would never end. ``settling``: how far
        the streams that settle boundaries (the journal boxes) have reached, s.
        """
        if self._estimator.window(next_k * period_s):
            return next_k
        # no segment kept reaches that far: the next one to come ends at the earliest among
        # those pending, or after a journal box's last stamp (a segment still in progress)
        ends = [seg.end_s for c in CHANNELS for seg in self._pending[c]] + list(settling)
        return max(next_k, readiness.boundary_at_or_after(min(ends), period_s))

    def _trim_speed(self) -> None:
        if self._speed_t.size < 2 or self._settled_stamp is None:
            return
        oldest = self._settled_stamp - self._settings.estimation.segment_s - SPEED_STALE_S
        for c in CHANNELS:
            if self._pending[c]:
                oldest = min(oldest, self._pending[c][0].start_s - SPEED_STALE_S)
        if self._car_body is not None:
            oldest = min(oldest, self._car_body.speed_needed_from_s() - SPEED_STALE_S)
        i = int(np.searchsorted(self._speed_t, oldest)) - 1
        if i > 0:
            self._speed_t = self._speed_t[i:]
            self._speed_v = self._speed_v[i:]

    def _speed_samples(self, t_k: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The speed samples boundary ``t_k`` may use (stamped <= t_k - SPEED_LOOKBACK_S)."""
        n = int(np.searchsorted(self._speed_t, t_k - SPEED_LOOKBACK_S, side="right"))
        return self._speed_t[:n], self._speed_v[:n]

    def _segment_speed(self, seg: WelchSegment, t_k: float) -> float:
        return self._span_speed(seg.start_s, seg.end_s, t_k)

    def _span_speed_now(self, a: float, b: float) -> float:
        """Mean speed over ``[a, b]`` as the boundary being settled sees it (the car-body
        identification's segments); with ``speed.source = delay``, the mean of the pair
        speeds of the segments that overlap ``[a, b]``, else the delay speed of the window."""
        if self._settled_stamp is None:
            return math.nan
        if self._settings.speed.source == "delay":
            near = [v for seg, v in self._segment_delay_speeds.items()
                    if seg.start_s < b and seg.end_s > a]
            if near:
                return float(np.mean(near))
            return trusted_speed(self._delay)
        return self._span_speed(a, b, self._settled_stamp)

    def _window_delay_speed(self) -> float | None:
        """The window's delay speed where it can be used (:func:`.trusted_speed`), else
        None."""
        v = trusted_speed(self._delay)
        return v if math.isfinite(v) else None

    def _delay_speed_at(self, t_k: float, latest: float) -> float:
        """``speed.source = delay``: the speed at the stamp ``t_k``, the line through the
        reliable pair speeds of the last :data:`DELAY_TREND_PAIRS` pairs (at their segments'
        middles) taken to ``t_k``: a segment's middle lies half a segment before the stamp,
        2 s of braking at 1 m/s^2. ``latest`` (the most recent segment's speed) with fewer."""
        recent = sorted(((0.5 * (f.start_s + f.end_s), v) for (f, _), v in
                         self._pair_speeds.items() if math.isfinite(v)))[-DELAY_TREND_PAIRS:]
        # consecutive pairs only (not one from before a stop)
        reach = 1.5 * (DELAY_TREND_PAIRS - 1) * self._settings.estimation.hop_s
        recent = [(m, v) for m, v in recent if recent[-1][0] - m <= reach]
        if len(recent) < 2:
            return latest
        t = np.array([m for m, _ in recent])
        v = np.array([x for _, x in recent])
        if float(t[-1] - t[0]) <= 0:
            return latest
        slope, at = np.polyfit(t - t[-1], v, 1)
        return float(at + slope * (t_k - t[-1]))

    def _delay_speeds(self, win: Sequence[KeptSegment], band: tuple[float, float],
                      ) -> dict[WelchSegment, float]:
        """``speed.source = delay``: the speed of each segment of the window from the delay
        of its own front/rear pair, so that a train braking or accelerating over the window
        has each segment at its own speed; a segment without a pair whose phase follows its
        delay (:data:`PAIR_MIN_PHASE_CONSISTENCY`: a standstill, a speed below the method's
        2 l / T, noise) has none, and is not used."""
        pairs = self._pair_delay_speeds(
            pair_segments([k.segment for k in win if k.channel == "front"],
                          [k.segment for k in win if k.channel == "rear"]),
            self._pair_speeds, band)
        out: dict[WelchSegment, float] = {}
        for pair, v in pairs.items():
            if math.isfinite(v):
                out[pair[0]] = out[pair[1]] = v
        self._pair_speeds = pairs
        self._segment_delay_speeds = out
        return out

    def _pair_delay_speeds(self, pairs: Iterable[tuple[WelchSegment, WelchSegment]],
                           known: Mapping[tuple[WelchSegment, WelchSegment], float],
                           band: tuple[float, float]
                           ) -> dict[tuple[WelchSegment, WelchSegment], float]:
        """:meth:`_pair_delay_speed` of each pair, those in ``known`` (the last boundary's)
        taken from there."""
        out = {}
        for pair in pairs:
            v = known.get(pair)
            out[pair] = self._pair_delay_speed(pair, band) if v is None else v
        return out

    def _pair_delay_speed(self, pair: tuple[WelchSegment, WelchSegment],
                          band: tuple[float, float]) -> float:
        """The delay speed of one front/rear pair, m/s; NaN where it cannot be used
        (:func:`.speed_estimation.trusted_speed` with :data:`PAIR_MIN_PHASE_CONSISTENCY`)."""
        one = estimate_delay([pair[0]], [pair[1]], self._settings.car.length_m, band)
        return trusted_speed(one, PAIR_MIN_PHASE_CONSISTENCY)

    def _speed_check(self, items: Sequence[tuple[str, WelchSegment, float]],
                     band: tuple[float, float]) -> str:
        """:func:`.speed_estimation.speed_check_note` of the newest front/rear pairs of the
        window (each pair's delay speed computed once, as for ``speed.source = delay``)."""
        length = self._settings.car.length_m
        # the newest pairs only (a few more than the check takes: some have no delay speed)
        n = SPEED_CHECK_PAIRS + 4
        used = {seg: v for c, seg, v in items if c == "front"}
        front = sorted(used, key=lambda seg: seg.end_s)[-n:]
        rear = sorted((seg for c, seg, _ in items if c == "rear"),
                      key=lambda seg: seg.end_s)[-(n + 2):]
        pairs = self._pair_delay_speeds(pair_segments(front, rear), self._check_speeds, band)
        self._check_speeds = pairs
        newest = sorted(pairs, key=lambda p: p[0].end_s)
        # a window too short for SPEED_CHECK_PAIRS pairs (window_s < 12 s with 4 s segments)
        # takes the pairs it holds
        held = self._settings.estimation.segments_in_window // 2
        return speed_check_note([used[f] for f, _ in newest], [pairs[p] for p in newest],
                                self._settings.speed.source, length, held)

    def _span_speed(self, a: float, b: float, t_k: float) -> float:
        s = self._settings.speed
        if s.source == "fixed":
            return float(s.fixed_mps)
        if s.source == "delay":
            return math.nan
        ts, vs = self._speed_samples(t_k)
        lo = int(ts.searchsorted(a - SPEED_STALE_S, side="left"))
        hi = int(ts.searchsorted(b + SPEED_STALE_S, side="right"))
        q = ts[lo:hi]
        if q.size == 0:
            return math.nan
        # a gap longer than SPEED_STALE_S: before the first sample, between two, after the last
        if (float(q[0]) - a > SPEED_STALE_S or b - float(q[-1]) > SPEED_STALE_S
                or (q.size > 1 and float((q[1:] - q[:-1]).max()) > SPEED_STALE_S)):
            return math.nan
        # the samples strictly inside (a, b) (q ascending)
        inner = q[int(q.searchsorted(a, side="right")):int(q.searchsorted(b, side="left"))]
        xs = np.concatenate(([a], inner, [b]))
        vx = np.interp(xs, ts, vs)
        if b <= a:
            return float(vx[0])
        return float(np.sum(0.5 * (vx[1:] + vx[:-1]) * np.diff(xs)) / (b - a))

    def _boundary(self, t_k: float) -> None:
        settings = self._settings
        for c in CHANNELS:
            pend = self._pending[c]
            done = [s for s in pend if s.end_s <= t_k]
            if not done:
                continue
            self._pending[c] = [s for s in pend if s.end_s > t_k]
            # the speed samples the segments' speeds come from (segments in distance)
            samples = self._speed_samples(t_k) if settings.speed.source == "topic" else None
            for seg in done:
                v = self._segment_speed(seg, t_k)
                if settings.speed.source == "topic" and not math.isfinite(v):
                    self._count_seg(c, "no_speed")
                self._estimator.add(c, seg, v, speed_samples=samples)
        self._estimator.evict(t_k)
        self._settled_stamp = t_k
        win = self._estimator.window(t_k)
        band = (float(settings.estimation.band_hz[0]), float(settings.estimation.band_hz[1]))
        if win:
            # the band the recording supports (the A_v fit clips it by the same rule): the
            # delay, the headline's cells and sigma must not read the bins above it either
            clipped = usable_band(band, min(k.segment.fs_hz for k in win)).band_hz
            if clipped is not None:
                band = clipped
        self._delay = estimate_delay([k.segment for k in win if k.channel == "front"],
                                     [k.segment for k in win if k.channel == "rear"],
                                     settings.car.length_m, band, cache=self._delay_cache)
        d = self._delay
        d_speed = trusted_speed(d)
        d_coh = d.coherence if d is not None else math.nan
        override: dict[WelchSegment, float] | None = None
        src = settings.speed.source
        if src == "topic":
            usable, usable_v = self._speed_samples(t_k)
            if usable.size:
                self._along.add_speed(usable, usable_v)
            if self._speed_t.size == 0:
                if self._speed_received == 0:
                    self._fail("no speed received on the speed topic")
                else:
                    why = ", ".join(f"{n} {r}" for r, n in sorted(self._speed_drops.items()))
                    if "high_speed" in self._speed_drops:
                        why += f"; high_speed: above {MAX_SPEED_MPS:g} m/s"
                    self._fail(f"no usable speed: {self._speed_received} samples received on "
                               f"the speed topic, every one dropped ({why})")
                return
            age = t_k - float(usable[-1]) if usable.size else math.inf
            if age > SPEED_STALE_S:
                self._fail(f"speed is stale: no speed sample in the {SPEED_STALE_S:g} s "
                           f"before {t_k:.3f} s")
                return
        elif src == "delay":
            if d is None:
                self._fail("no front/rear segment pairs for the delay speed")
                return
            by_segment = self._delay_speeds(win, band)
            newest = max(self._pair_speeds, key=lambda p: p[0].end_s, default=None)
            if newest is None or not math.isfinite(self._pair_speeds[newest]):
                # no delay: the train stands or runs below 2 l / T; the distance counts it
                # as standing (rather than running on at the last speed through a stop)
                self._along.add_speed([t_k], [0.0])
                limit = 2.0 * settings.car.length_m / settings.estimation.segment_s
                self._fail("delay speed: the most recent front/rear pair has no delay that "
                           "can be used (its phase does not follow a delay better than "
                           "unrelated channels would by chance over the band's bins, phase "
                           f"consistency < {PAIR_MIN_PHASE_CONSISTENCY:g} or more with short "
                           "segments, or its delay speed is outside 2 l / T = "
                           f"{limit:.3g} m/s to {MAX_SPEED_MPS:g} m/s): a standstill, a speed "
                           "the segments cannot measure, or noise")
                return
            override = by_segment
            v_delay = self._delay_speed_at(t_k, self._pair_speeds[newest])
            self._along.add_speed([t_k], [v_delay])
        else:
            self._along.add_speed([t_k], [settings.speed.fixed_mps])
        if src == "topic":
            v_stamp = speed_at_stamp(usable, usable_v, t_k)
        elif src == "delay":
            v_stamp = v_delay
        else:
            v_stamp = float(settings.speed.fixed_mps)
        est = self._estimator.estimate(t_k, speed_override_mps=override, speed_source=src,
                                       delay_speed_mps=d_speed, delay_coherence=d_coh,
                                       speed_mps=v_stamp)
        if isinstance(est, NoEstimate):
            self._fail(est.reason)
            return
        car = settings if self._car_body is None else self._car_body.car_settings(settings)
        model = self._model_for(car)
        v = round(v_stamp, 2)
        if not v > 0:
            self._fail(f"speed at the stamp is {v_stamp:g} m/s: no comfort prediction")
            return
        items = self._estimator.usable(t_k, override)
        if src != "delay":  # the speed used, checked against the front/rear delay
            note = self._speed_check(items, band)
            if note:
                est = replace(est, speed_note=note)
        along = self._along.evaluate(model, items, est, band, v, t_k)
        self._along.trim_fixes(t_k - settings.estimation.window_s)
        body = None
        if self._car_body is not None:
            # validated against the prediction from the measured track spectrum (the ORE fit
            # outside the measured range): the estimate closest to the track under the car
            body = self._car_body.boundary(t_k, car, v, est.measured_psd_function)
        self._latest = est
        self._reason = None
        self._last_output_stamp = t_k
        self._n_outputs += 1
        self._outputs.append(ComfortOutput(
            stamp_s=t_k, estimate=est, positions_m=np.array(model.positions_m, dtype=float),
            comfort_index=np.asarray(along.comfort.comfort_index, dtype=float),
            comfort_index_measured_psd=along.comfort_index_measured_psd,
            comfort_index_ore_fit=along.comfort_index_ore_fit, along=along,
            car_body=body))

    def _fail(self, reason: str) -> None:
        self._reason = reason
        self._latest = None

    def _model_for(self, settings: Settings) -> CarBodyModel:
        key = (settings.car, settings.suspension, settings.structure, settings.comfort)
        if self._model is None or key != self._model_key:
            from .model import CarBodyModel

            self._model = CarBodyModel(settings.car, settings.suspension, settings.structure,
                                       settings.comfort.positions_m,
                                       f_max_hz=settings.comfort.f_max_hz)
            self._model_key = key
        return self._model
