"""Fault-injection cases of the ``beam_comfort`` node, shared by the tests and the table.

Each :class:`FaultCase` turns one clean synthetic recording (two journal boxes at
:data:`RATE_HZ`, speed at :data:`SPEED_HZ`, a known ORE track) into the message streams a node
would receive, with one fault injected at :data:`T_FAULT_S`: what is delivered, when (wall time
relative to the start), with which header stamp and value. :func:`run_node_case` plays those
streams into an in-process :class:`~beam_comfort_ros.ros.node.ComfortNode` on a simulated wall
clock (data and wall time advance together, as on the train, but as fast as the machine
allows), draining the buffers every :data:`TICK_S` and evaluating the diagnostics once a second
as the node's worker does. :func:`run_pipeline_case` pushes the same streams straight into a
:class:`~beam_comfort_ros.core.pipeline.ComfortPipeline`.

What is observed (:class:`Observation`): every diagnostics evaluation, every output, and for
every output the Welch segments its estimate rests on (a recording subclass of the
pipeline's :class:`~beam_comfort_ros.core.estimator.TrackEstimator`). :func:`check` compares
that with the case's expectations:

1. no exception from a callback or the processing;
2. the expected diagnostics level and message (a substring) within :data:`DIAG_DEADLINE_S`
   of the moment the fault is observable (its onset; for silence, the onset plus the node's
   ``input_timeout_s``; for a stale speed, the onset plus the stale age);
3. no output rests on a segment overlapping a bad stretch of data (stamps in data time), and
   every output is finite;
4. recovery: once good data is back (``t_good_s``), an output within one averaging window
   (``estimation.window_s``), and at the end every concern at its level before the fault.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from types import SimpleNamespace

import numpy as np

from beam_comfort_ros.core.estimator import TrackEstimate, TrackEstimator
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.pipeline import ComfortPipeline

RATE_HZ = 200.0
SPEED_HZ = 10.0
SPEED_MPS = 83.333
A_V_M_RAD = 6.0e-7
SEED = 11
#: data time (s from the first sample) at which the fault starts
T_FAULT_S = 24.0
#: simulated wall-clock step between two drains of the node's buffers
TICK_S = 0.1
#: diagnostics period (as the node's worker)
DIAG_PERIOD_S = 1.0
#: the diagnostics must show the fault this long after it is observable
DIAG_DEADLINE_S = 2.0
#: node input timeout (wall time): its default
INPUT_TIMEOUT_S = 2.0
WINDOW_S = 30.0
#: settings of every case (a shorter averaging window than the default keeps the runs short)
COMMON_SETTINGS: tuple[tuple[str, object], ...] = (("estimation.window_s", WINDOW_S),)
START_STAMP_S = 1_700_000_000.0

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVELS = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
CONCERNS = ("inputs", "speed", "fit", "comfort")


# -- the clean recording ----------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Base:
    """A clean recording: IMU stamps (ns), front/rear values, speed stamps (ns) and values."""

    imu_ns: np.ndarray
    front: np.ndarray
    rear: np.ndarray
    speed_ns: np.ndarray
    speed: np.ndarray

    @property
    def t0_ns(self) -> int:
        return int(self.imu_ns[0])

    def imu_slice(self, t_from_s: float, t_to_s: float) -> slice:
        lo, hi = np.searchsorted(self.imu_ns - self.t0_ns, [t_from_s * 1e9, t_to_s * 1e9])
        return slice(int(lo), int(hi))

    def speed_slice(self, t_from_s: float, t_to_s: float) -> slice:
        lo, hi = np.searchsorted(self.speed_ns - self.t0_ns, [t_from_s * 1e9, t_to_s * 1e9])
        return slice(int(lo), int(hi))


@lru_cache(maxsize=4)
def base_recording(seconds: float = 240.0, rate_hz: float = RATE_HZ, seed: int = SEED) -> Base:
    from beam_comfort_ros.core.synth import synthesize

    rec = synthesize(seconds=seconds, rate_hz=rate_hz, seed=seed, speed_mps=SPEED_MPS,
                     a_v_m_rad=A_V_M_RAD, speed_rate_hz=SPEED_HZ, start_stamp_s=START_STAMP_S)
    imu_ns = np.round(rec.imu_stamps_s * 1e9).astype(np.int64)
    speed_ns = np.round(rec.speed_stamps_s * 1e9).astype(np.int64)
    return Base(imu_ns, np.asarray(rec.front_mps2, float), np.asarray(rec.rear_mps2, float),
                speed_ns, np.asarray(rec.speed_mps, float))


@dataclass(frozen=True, eq=False)
class Stream:
    """One input's messages in delivery order: wall time of delivery (s from the start),
    header stamp (ns), value (m/s^2 or m/s), and optionally the raw payloads (IMU)."""

    deliver_s: np.ndarray
    stamps_ns: np.ndarray
    values: np.ndarray
    blobs: list[bytes] | None = None

    @staticmethod
    def of(t0_ns: int, stamps_ns: np.ndarray, values: np.ndarray,
           deliver_s: np.ndarray | None = None) -> Stream:
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        if deliver_s is None:
            deliver_s = (stamps_ns - t0_ns) / 1e9
        return Stream(np.asarray(deliver_s, float), stamps_ns, np.asarray(values, float))

    def __len__(self) -> int:
        return int(self.stamps_ns.size)


def concat(*parts: Stream) -> Stream:
    blobs = None
    if any(p.blobs is not None for p in parts):
        blobs = []
        for p in parts:
            blobs.extend(p.blobs if p.blobs is not None else _encode(p, "x"))
    return Stream(np.concatenate([p.deliver_s for p in parts]),
                  np.concatenate([p.stamps_ns for p in parts]),
                  np.concatenate([p.values for p in parts]), blobs)


def _encode(stream: Stream, frame_id: str) -> list[bytes]:
    from beam_comfort_ros.bag import cdr

    return cdr.encode_imu_batch(stream.stamps_ns, frame_id, stream.values)


def clean_streams(base: Base, t_end_s: float) -> dict[str, Stream]:
    i, s = base.imu_slice(0, t_end_s), base.speed_slice(0, t_end_s)
    return {"front": Stream.of(base.t0_ns, base.imu_ns[i], base.front[i]),
            "rear": Stream.of(base.t0_ns, base.imu_ns[i], base.rear[i]),
            "speed": Stream.of(base.t0_ns, base.speed_ns[s], base.speed[s])}


def cut(stream: Stream, t0_ns: int, t_from_s: float, t_to_s: float) -> Stream:
    """``stream`` without the messages stamped in [t_from, t_to) s."""
    rel = (stream.stamps_ns - t0_ns) / 1e9
    keep = ~((rel >= t_from_s) & (rel < t_to_s))
    return Stream(stream.deliver_s[keep], stream.stamps_ns[keep], stream.values[keep],
                  None if stream.blobs is None else
                  [b for b, k in zip(stream.blobs, keep, strict=True) if k])


def with_values(stream: Stream, t0_ns: int, t_from_s: float, t_to_s: float,
                fn: Callable[[np.ndarray], np.ndarray]) -> Stream:
    rel = (stream.stamps_ns - t0_ns) / 1e9
    sel = (rel >= t_from_s) & (rel < t_to_s)
    values = stream.values.copy()
    values[sel] = fn(values[sel])
    return Stream(stream.deliver_s, stream.stamps_ns, values)


# -- cases ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Expect:
    """A diagnostics status that must appear: concern, level, and a message substring."""

    concern: str
    level: int
    text: str

    def describe(self) -> str:
        return f"{self.concern} {LEVELS[self.level]} \"{self.text}\""


@dataclass(frozen=True)
class FaultCase:
    """One fault (see the module docstring).

    ``bad_s`` are the stretches of data time (s from the first sample) whose samples must not
    reach an output; a used segment may overlap them by ``overlap_ok_s`` (the speed of a
    segment is interpolated between good samples up to the pipeline's stale limit).
    ``detect_delay_s`` is how long after ``t_fault_s`` the fault is observable at all.
    ``t_good_s`` is when good data is back (recovery is judged from there); ``t_end_s`` is the
    end of the run.
    """

    name: str
    title: str
    build: Callable[[Base], dict[str, Stream]]
    expect: tuple[Expect, ...]
    t_good_s: float
    bad_s: tuple[tuple[float, float], ...] = ()
    overlap_ok_s: float = 0.0
    bad_channels: tuple[str, ...] = ("front", "rear")
    t_fault_s: float = T_FAULT_S
    detect_delay_s: float = 0.0
    settings: tuple[tuple[str, object], ...] = ()
    outputs_during_fault: bool | None = None
    #: the node's output stamps may restart (a bag played again)
    stamps_restart: bool = False
    #: a (channel, reason) the pipeline's drop counters must show afterwards
    pipeline_drop: tuple[str, str] | None = None

    @property
    def t_end_s(self) -> float:
        return self.t_good_s + WINDOW_S + 4.0

    def streams(self) -> dict[str, Stream]:
        return self.build(base_recording())


TF = T_FAULT_S


def _nan(base: Base) -> dict[str, Stream]:
    c = CASES_BY_NAME["nan_samples"]
    s = clean_streams(base, c.t_end_s)
    s["front"] = with_values(s["front"], base.t0_ns, TF, TF + 0.2, lambda v: v * np.nan)
    return s


def _inf(base: Base) -> dict[str, Stream]:
    c = CASES_BY_NAME["inf_samples"]
    s = clean_streams(base, c.t_end_s)
    s["rear"] = with_values(s["rear"], base.t0_ns, TF, TF + 0.2,
                            lambda v: np.where(np.arange(v.size) % 2, np.inf, -np.inf))
    return s


def _out_of_order(base: Base) -> dict[str, Stream]:
    c = CASES_BY_NAME["out_of_order"]
    s = clean_streams(base, c.t_end_s)
    f = s["front"]
    rel = (f.stamps_ns - base.t0_ns) / 1e9
    idx = np.flatnonzero((rel >= TF) & (rel < TF + 1.0))
    order = np.arange(len(f))
    sw = idx[: idx.size // 2 * 2].reshape(-1, 2)
    order[sw[:, 0]], order[sw[:, 1]] = sw[:, 1], sw[:, 0]  # swap neighbours
    s["front"] = Stream(f.deliver_s, f.stamps_ns[order], f.values[order])
    return s


def _duplicate(base: Base) -> dict[str, Stream]:
    c = CASES_BY_NAME["duplicate"]
    s = clean_streams(base, c.t_end_s)
    f = s["front"]
    rel = (f.stamps_ns - base.t0_ns) / 1e9
    reps = np.where((rel >= TF) & (rel < TF + 1.0), 2, 1)
    s["front"] = Stream(np.repeat(f.deliver_s, reps), np.repeat(f.stamps_ns, reps),
                        np.repeat(f.values, reps))
    return s


def _loop(base: Base) -> dict[str, Stream]:
    """A bag of TF seconds played with --loop: the stamps jump back to the start."""
    c = CASES_BY_NAME["loop_backwards"]
    first = clean_streams(base, TF)
    again = clean_streams(base, c.t_end_s - TF)
    out = {}
    for k in first:
        a, b = first[k], again[k]
        out[k] = Stream(np.concatenate([a.deliver_s, b.deliver_s + TF]),
                        np.concatenate([a.stamps_ns, b.stamps_ns]),
                        np.concatenate([a.values, b.values]))
    return out


def _dropout(duration_s: float) -> Callable[[Base], dict[str, Stream]]:
    def build(base: Base) -> dict[str, Stream]:
        s = clean_streams(base, TF + duration_s + WINDOW_S + 4.0)
        for k in ("front", "rear"):
            s[k] = cut(s[k], base.t0_ns, TF, TF + duration_s)
        return s
    return build


def _silent(channels: tuple[str, ...], duration_s: float) -> Callable[[Base], dict[str, Stream]]:
    def build(base: Base) -> dict[str, Stream]:
        s = clean_streams(base, TF + duration_s + WINDOW_S + 4.0)
        for k in channels:
            s[k] = cut(s[k], base.t0_ns, TF, TF + duration_s)
        return s
    return build


def lowpass(values: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """Ideal (FFT) low-pass: what a DAQ's anti-alias filter does before a lower rate."""
    spec = np.fft.rfft(values)
    spec[np.fft.rfftfreq(values.size, 1.0 / rate_hz) > cutoff_hz] = 0.0
    return np.fft.irfft(spec, n=values.size)


def _rate_change(base: Base) -> dict[str, Stream]:
    """From TF on, both boxes sample at half the rate (every second sample, after an
    anti-alias filter at 40 % of the new rate)."""
    c = CASES_BY_NAME["rate_change"]
    s = clean_streams(base, c.t_end_s)
    for k in ("front", "rear"):
        st = s[k]
        rel = (st.stamps_ns - base.t0_ns) / 1e9
        i = np.arange(len(st))
        first_after = int(np.searchsorted(rel, TF))
        keep = (rel < TF) | ((i - first_after) % 2 == 0)
        values = st.values.copy()
        values[first_after:] = lowpass(values, RATE_HZ, 0.4 * RATE_HZ / 2)[first_after:]
        s[k] = Stream(st.deliver_s[keep], st.stamps_ns[keep], values[keep])
    return s


def _clipped(base: Base) -> dict[str, Stream]:
    """The front accelerometer saturates at +8 g (above any sample before) for 0.3 s."""
    c = CASES_BY_NAME["clipped"]
    s = clean_streams(base, c.t_end_s)
    s["front"] = with_values(s["front"], base.t0_ns, TF, TF + 0.3,
                             lambda v: np.full(v.size, 8 * 9.80665))
    return s


def _speed_values(value: float, duration_s: float) -> Callable[[Base], dict[str, Stream]]:
    def build(base: Base) -> dict[str, Stream]:
        s = clean_streams(base, TF + duration_s + WINDOW_S + 4.0)
        s["speed"] = with_values(s["speed"], base.t0_ns, TF, TF + duration_s,
                                 lambda v: np.full(v.size, value))
        return s
    return build


def _speed_never(base: Base) -> dict[str, Stream]:
    c = CASES_BY_NAME["speed_never"]
    s = clean_streams(base, c.t_end_s)
    s["speed"] = cut(s["speed"], base.t0_ns, 0.0, c.t_good_s)
    return s


def _burst(base: Base) -> dict[str, Stream]:
    """For 2 s both boxes publish at 10x the nominal rate (stamps 10x denser)."""
    c = CASES_BY_NAME["burst_10x"]
    s = clean_streams(base, c.t_end_s)
    for k in ("front", "rear"):
        st = s[k]
        before = cut(st, base.t0_ns, TF, 1e9)
        after = cut(st, base.t0_ns, 0.0, TF + 2.0)
        i = base.imu_slice(TF, TF + 2.0 + 1e-9)
        t = base.imu_ns[i]
        dense = np.arange(t[0], t[-1], int(1e9 / RATE_HZ / 10), dtype=np.int64)
        vals = np.interp(dense, t, (base.front if k == "front" else base.rear)[i])
        s[k] = concat(before, Stream.of(base.t0_ns, dense, vals), after)
    return s


def _long_frame_id(base: Base) -> dict[str, Stream]:
    """For 1 s the front box's messages carry a 64 KiB frame_id (valid messages)."""
    c = CASES_BY_NAME["frame_id_long"]
    s = clean_streams(base, c.t_end_s)
    st = s["front"]
    from beam_comfort_ros.bag import cdr

    rel = (st.stamps_ns - base.t0_ns) / 1e9
    blobs = cdr.encode_imu_batch(st.stamps_ns, "journal_box_front", st.values)
    sel = np.flatnonzero((rel >= TF) & (rel < TF + 1.0))
    long = cdr.encode_imu_batch(st.stamps_ns[sel], "f" * 65536, st.values[sel])
    for j, b in zip(sel, long, strict=True):
        blobs[j] = b
    s["front"] = Stream(st.deliver_s, st.stamps_ns, st.values, blobs)
    return s


def corrupt_frame_length(blob: bytes, length: int = 0xFFFFFFF0) -> bytes:
    """An Imu payload whose frame_id length field claims ``length`` bytes."""
    return blob[:12] + int(length).to_bytes(4, "little") + blob[16:]


def _corrupt_frame_id(base: Base) -> dict[str, Stream]:
    """For 1 s the front box's messages claim a frame_id of ~4 GiB (malformed CDR)."""
    c = CASES_BY_NAME["frame_id_corrupt"]
    s = clean_streams(base, c.t_end_s)
    st = s["front"]
    from beam_comfort_ros.bag import cdr

    rel = (st.stamps_ns - base.t0_ns) / 1e9
    blobs = cdr.encode_imu_batch(st.stamps_ns, "journal_box_front", st.values)
    for j in np.flatnonzero((rel >= TF) & (rel < TF + 1.0)):
        blobs[j] = corrupt_frame_length(blobs[j])
    s["front"] = Stream(st.deliver_s, st.stamps_ns, st.values, blobs)
    return s


def _w(concern: str, text: str) -> Expect:
    return Expect(concern, WARN, text)


CASES: tuple[FaultCase, ...] = (
    FaultCase("nan_samples", "NaN samples (front, 0.2 s)", _nan,
              (_w("inputs", "front nan"),), t_good_s=TF + 0.2, bad_s=((TF, TF + 0.2),),
              bad_channels=("front",),
              pipeline_drop=("front", "nan")),
    FaultCase("inf_samples", "+/-inf samples (rear, 0.2 s)", _inf,
              (_w("inputs", "rear inf"),), t_good_s=TF + 0.2, bad_s=((TF, TF + 0.2),),
              bad_channels=("rear",),
              pipeline_drop=("rear", "inf")),
    FaultCase("out_of_order", "out-of-order stamps (front, 1 s of swapped pairs)",
              _out_of_order, (_w("inputs", "front out_of_order"),), t_good_s=TF + 1.0,
              bad_s=((TF, TF + 1.0),), bad_channels=("front",),
              pipeline_drop=("front", "out_of_order")),
    FaultCase("duplicate", "duplicate stamps (front, 1 s, each message twice)", _duplicate,
              (_w("inputs", "front duplicate"),), t_good_s=TF + 1.0, bad_s=((TF, TF + 1.0),),
              bad_channels=("front",),
              pipeline_drop=("front", "duplicate")),
    FaultCase("loop_backwards", "stamps jump back 24 s (a bag played with --loop)", _loop,
              (_w("inputs", "jump"),), t_good_s=TF, stamps_restart=True,
              pipeline_drop=("front", "time_jump")),
    FaultCase("dropout_0_5s", "sensor dropout 0.5 s (both boxes)", _dropout(0.5),
              (_w("inputs", "gap"),), t_good_s=TF + 0.5, bad_s=((TF, TF + 0.5),),
              pipeline_drop=("front", "gap")),
    FaultCase("dropout_30s", "sensor dropout 30 s (both boxes)", _dropout(30.0),
              (Expect("inputs", ERROR, "journal boxes silent"),), t_good_s=TF + 30.0,
              bad_s=((TF, TF + 30.0),), detect_delay_s=INPUT_TIMEOUT_S,
              pipeline_drop=("rear", "gap")),
    FaultCase("front_silent", "one journal box silent (front, 30 s)",
              _silent(("front",), 30.0),
              (Expect("inputs", ERROR, "front journal box silent"),), t_good_s=TF + 30.0,
              bad_s=((TF, TF + 30.0),), bad_channels=("front",),
              detect_delay_s=INPUT_TIMEOUT_S,
              pipeline_drop=("front", "gap")),
    FaultCase("both_silent", "both journal boxes silent (45 s, longer than the window)",
              _silent(("front", "rear"), 45.0),
              (Expect("inputs", ERROR, "journal boxes silent"),), t_good_s=TF + 45.0,
              bad_s=((TF, TF + 45.0),), detect_delay_s=INPUT_TIMEOUT_S,
              pipeline_drop=("rear", "gap")),
    FaultCase("rate_change", "sample rate 200 -> 100 Hz (both boxes)", _rate_change,
              (_w("inputs", "rate_change"),), t_good_s=TF, bad_s=(),
              pipeline_drop=("front", "rate_change")),
    FaultCase("clipped", "clipped run: front saturated at +8 g for 0.3 s", _clipped,
              (_w("inputs", "front clipped"),), t_good_s=TF + 0.3, bad_s=((TF, TF + 0.3),),
              bad_channels=("front",),
              pipeline_drop=("front", "clipped")),
    FaultCase("speed_zero", "speed 0 for 10 s", _speed_values(0.0, 10.0),
              (_w("speed", "below estimation.min_speed_mps"),), t_good_s=TF + 10.0,
              bad_s=((TF, TF + 10.0),), overlap_ok_s=2.0,
              pipeline_drop=("rear", "low_speed")),
    FaultCase("speed_negative", "speed negative (-83 m/s) for 10 s",
              _speed_values(-SPEED_MPS, 10.0), (_w("inputs", "speed negative"),),
              t_good_s=TF + 10.0, bad_s=((TF, TF + 10.0),), overlap_ok_s=2.0,
              pipeline_drop=("speed", "negative")),
    FaultCase("speed_nan", "speed NaN for 10 s", _speed_values(math.nan, 10.0),
              (_w("inputs", "speed nan"),), t_good_s=TF + 10.0, bad_s=((TF, TF + 10.0),),
              overlap_ok_s=2.0,
              pipeline_drop=("speed", "nan")),
    FaultCase("speed_stale", "speed stale: no speed message for 5 s",
              _silent(("speed",), 5.0), (_w("speed", "stale"),), t_good_s=TF + 5.0,
              bad_s=((TF, TF + 5.0),), overlap_ok_s=2.0, detect_delay_s=2.0,
              pipeline_drop=("front", "no_speed")),
    FaultCase("speed_never", "speed topic never appears (appears at 40 s)", _speed_never,
              (Expect("speed", ERROR, "never received"),), t_fault_s=0.0, t_good_s=40.0,
              outputs_during_fault=False,
              pipeline_drop=("rear", "no_speed")),
    FaultCase("burst_10x", "burst: 2 s at 10x the nominal rate (both boxes)", _burst,
              (_w("inputs", "rate_change"),), t_good_s=TF + 2.0, bad_s=((TF, TF + 2.0),),
              pipeline_drop=("rear", "rate_change")),
    FaultCase("frame_id_long", "valid messages with a 64 KiB frame_id (front, 1 s)",
              _long_frame_id, (), t_good_s=TF, outputs_during_fault=True),
    FaultCase("frame_id_corrupt", "frame_id length field 0xFFFFFFF0 (front, 1 s)",
              _corrupt_frame_id, (_w("inputs", "front undecodable"),), t_good_s=TF + 1.0,
              bad_s=((TF, TF + 1.0),), bad_channels=("front",),
              pipeline_drop=("front", "gap")),
)
CASES_BY_NAME = {c.name: c for c in CASES}


# -- observing ---------------------------------------------------------------------------------
CHANNEL_CODE = {"front": 0.0, "rear": 1.0}


class RecordingEstimator(TrackEstimator):
    """A TrackEstimator that remembers, per estimate, the segments it used."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.used: dict[float, np.ndarray] = {}

    def estimate(self, stamp_s, **kwargs):
        items = self.usable(stamp_s, kwargs.get("speed_override_mps"))
        result = super().estimate(stamp_s, **kwargs)
        if isinstance(result, TrackEstimate):
            self.used[float(stamp_s)] = np.array(
                [(s.start_s, s.end_s, v, CHANNEL_CODE[c]) for c, s, v in items], dtype=float)
        return result


def recording_pipeline(settings: Settings) -> ComfortPipeline:
    """A ComfortPipeline whose estimator records the segments of every estimate."""
    return ComfortPipeline(settings, estimator_factory=RecordingEstimator)


def estimator_of(pipeline: ComfortPipeline) -> RecordingEstimator:
    estimator = pipeline.estimator
    assert isinstance(estimator, RecordingEstimator), "the pipeline holds no RecordingEstimator"
    return estimator


@dataclass(frozen=True)
class DiagSample:
    wall_s: float  # simulated wall time since the start
    levels: dict[str, int]
    messages: dict[str, str]


@dataclass(frozen=True)
class OutputSample:
    stamp_rel_s: float
    a_v_m_rad: float
    finite: bool
    used: np.ndarray  # (n, 4) start, end (s from first sample), speed, channel code


@dataclass
class Observation:
    case: FaultCase
    diagnostics: list[DiagSample] = field(default_factory=list)
    outputs: list[OutputSample] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    error_counts: dict[str, int] = field(default_factory=dict)
    drops: dict[str, dict[str, int]] = field(default_factory=dict)
    wall_s: float = 0.0

    def error(self, text: str) -> None:
        """Note an exception (each distinct text once, with a count)."""
        if text not in self.error_counts:
            self.errors.append(text)
        self.error_counts[text] = self.error_counts.get(text, 0) + 1


class SimClock:
    """A simulated monotonic clock, given to the node as its ``clock``."""

    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now


def _settings(case: FaultCase) -> Settings:
    return Settings().replace(dict(COMMON_SETTINGS + case.settings))


def _ticks(streams: dict[str, Stream], t_end_s: float):
    """Per tick: {channel: index array of the messages delivered in it}."""
    edges = np.arange(0.0, t_end_s + TICK_S, TICK_S)
    cuts = {k: np.searchsorted(s.deliver_s, edges, side="left") for k, s in streams.items()}
    order = {k: np.argsort(s.deliver_s, kind="stable") for k, s in streams.items()}
    for k, s in streams.items():
        cuts[k] = np.searchsorted(s.deliver_s[order[k]], edges, side="left")
    for j in range(edges.size - 1):
        yield edges[j + 1], {k: order[k][cuts[k][j]:cuts[k][j + 1]] for k in streams}


def _collect_outputs(obs: Observation, outs, estimator: RecordingEstimator, t0_s: float):
    for out in outs:
        used = estimator.used.get(float(out.stamp_s), np.empty((0, 4)))
        rel = used.copy()
        if rel.size:
            rel[:, :2] -= t0_s
        finite = bool(np.isfinite(out.estimate.a_v_m_rad)
                      and np.all(np.isfinite(out.comfort_index))
                      and np.all(np.isfinite(out.comfort_index_measured_psd))
                      and all(np.isfinite(out.estimate.a_v_ci95)))
        obs.outputs.append(OutputSample(out.stamp_s - t0_s, float(out.estimate.a_v_m_rad),
                                        finite, rel))


def run_node_case(case: FaultCase, context, *, raw_imu: bool = True,
                  diag_phase_s: float = 0.0) -> Observation:
    """Play ``case`` into an in-process node (worker not started) on a simulated clock.

    The diagnostics are evaluated at ``k * DIAG_PERIOD_S + diag_phase_s`` (the phase of the
    worker's diagnostics timer relative to the data is arbitrary on a real train)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu

    from beam_comfort_ros.ros import node as node_mod

    base = base_recording()
    t0_s = base.t0_ns / 1e9
    streams = case.streams()
    obs = Observation(case)
    clock = SimClock()
    wall0 = _time.perf_counter()
    node = None
    try:
        # the node reads its clock for silence and receive times
        node = node_mod.ComfortNode(context=context, start_worker=False, raw_imu=raw_imu,
                                    pipeline_factory=recording_pipeline, clock=clock.monotonic,
                                    parameter_overrides=_overrides(case))
        estimator = estimator_of(node.pipeline)
        pending: list = []
        node.output_listeners.append(pending.append)
        subs = node.input_subscriptions
        blobs = {}
        for k in ("front", "rear"):
            st = streams[k]
            blobs[k] = st.blobs if st.blobs is not None else _encode(st, f"journal_box_{k}")
        speed_msgs = _speed_msgs(streams["speed"])
        next_diag = DIAG_PERIOD_S + diag_phase_s
        start_now = clock.now
        for t_wall, idx in _ticks(streams, case.t_end_s):
            for k in ("front", "rear"):
                cb = subs[k].callback
                for j in idx[k]:
                    try:
                        if raw_imu:
                            cb(blobs[k][j])
                        else:
                            cb(deserialize_message(blobs[k][j], Imu))
                    except Exception as exc:  # noqa: BLE001 - what the test looks for
                        obs.error(f"{k} callback: {type(exc).__name__}: {exc}")
            cb = subs["speed"].callback
            for j in idx["speed"]:
                try:
                    cb(speed_msgs[j])
                except Exception as exc:  # noqa: BLE001
                    obs.error(f"speed callback: {type(exc).__name__}: {exc}")
            clock.now = start_now + t_wall
            try:
                node.process_pending()
            except Exception as exc:  # noqa: BLE001
                obs.error(f"process_pending: {type(exc).__name__}: {exc}")
            _collect_outputs(obs, pending, estimator, t0_s)
            pending.clear()
            if t_wall >= next_diag - 1e-9:
                next_diag += DIAG_PERIOD_S
                try:
                    reports = node.publish_diagnostics()
                except Exception as exc:  # noqa: BLE001
                    obs.error(f"diagnostics: {type(exc).__name__}: {exc}")
                    continue
                levels, messages = {}, {}
                for r in reports:
                    concern = r.name.rsplit(": ", 1)[-1]
                    levels[concern] = int(r.level)
                    messages[concern] = r.message
                obs.diagnostics.append(DiagSample(t_wall, levels, messages))
        if node.worker_errors:
            obs.error(f"worker errors: {node.worker_errors}")
        obs.drops = {k: dict(v) for k, v in node.pipeline.drops.items()}
    finally:
        if node is not None:
            node.destroy_node()
    obs.wall_s = _time.perf_counter() - wall0
    return obs


def _overrides(case: FaultCase) -> list:
    from rclpy.parameter import Parameter

    out = []
    for name, value in COMMON_SETTINGS + case.settings:
        out.append(Parameter(name, value=value))
    return out


def _speed_msgs(stream: Stream) -> list:
    from geometry_msgs.msg import TwistStamped

    msgs = []
    for t, v in zip(stream.stamps_ns.tolist(), stream.values.tolist(), strict=True):
        m = TwistStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t), 1_000_000_000)
        m.twist.linear.x = float(v)
        msgs.append(m)
    return msgs


def run_pipeline_case(case: FaultCase, tick_s: float = TICK_S) -> Observation:
    """Push ``case`` straight into a recording pipeline in delivery order, ``tick_s`` chunks."""
    base = base_recording()
    t0_s = base.t0_ns / 1e9
    streams = case.streams()
    obs = Observation(case)
    pipe = recording_pipeline(_settings(case))
    est = estimator_of(pipe)
    wall0 = _time.perf_counter()
    global TICK_S  # noqa: PLW0603 - the tick of _ticks
    saved, TICK_S = TICK_S, tick_s
    try:
        for _t, idx in _ticks(streams, case.t_end_s):
            for k in ("front", "rear"):
                st, j = streams[k], idx[k]
                if j.size == 0:
                    continue
                if st.blobs is not None:
                    from beam_comfort_ros.bag import cdr

                    batch = cdr.decode_imu_batch([st.blobs[i] for i in j])
                    pipe.push_imu(k, batch.stamps_ns / 1e9, batch.accel_mps2[:, 2])
                else:
                    pipe.push_imu(k, st.stamps_ns[j] / 1e9, st.values[j])
            j = idx["speed"]
            if j.size:
                st = streams["speed"]
                pipe.push_speed(st.stamps_ns[j] / 1e9, st.values[j])
            _collect_outputs(obs, pipe.pop_outputs(), est, t0_s)
    finally:
        TICK_S = saved
    obs.drops = {k: dict(v) for k, v in pipe.drops.items()}
    obs.wall_s = _time.perf_counter() - wall0
    return obs


# -- judging -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Verdict:
    """What :func:`check` found; ``failures`` empty when the case passes."""

    failures: tuple[str, ...]
    detected_after_s: dict[str, float | None]
    first_output_after_good_s: float | None
    outputs_during_fault: int
    final_levels: dict[str, int]
    baseline_levels: dict[str, int]
    a_v_final_ratio: float | None

    @property
    def ok(self) -> bool:
        return not self.failures


def _overlap(used: np.ndarray, bad: tuple[tuple[float, float], ...],
             channels: tuple[str, ...]) -> float:
    """Largest overlap (s) of a used segment of ``channels`` with a bad stretch."""
    worst = 0.0
    if used.size:
        used = used[np.isin(used[:, 3], [CHANNEL_CODE[c] for c in channels])]
    for lo, hi in bad:
        if used.size == 0:
            continue
        ov = np.minimum(used[:, 1], hi) - np.maximum(used[:, 0], lo)
        worst = max(worst, float(np.max(ov)))
    return worst


def check(obs: Observation, node_level: bool = True) -> Verdict:
    c = obs.case
    failures: list[str] = [f"{e} ({obs.error_counts.get(e, 1)} times)" for e in obs.errors]
    # baseline: the diagnostics just before the fault
    before = [d for d in obs.diagnostics if d.wall_s <= c.t_fault_s]
    baseline = dict(before[-1].levels) if before else {}
    final = dict(obs.diagnostics[-1].levels) if obs.diagnostics else {}
    detected: dict[str, float | None] = {}
    if node_level:
        t_obs = c.t_fault_s + c.detect_delay_s
        for e in c.expect:
            hits = [d.wall_s for d in obs.diagnostics if d.wall_s >= c.t_fault_s
                    and d.levels.get(e.concern) == e.level
                    and e.text.lower() in d.messages.get(e.concern, "").lower()]
            detected[e.describe()] = (hits[0] - c.t_fault_s) if hits else None
            if not hits or hits[0] > t_obs + DIAG_DEADLINE_S + 1e-6:
                seen = sorted({f"{LEVELS[d.levels.get(e.concern, -1)] if d.levels.get(e.concern, -1) in LEVELS else '?'}: {d.messages.get(e.concern, '')}"  # noqa: E501
                               for d in obs.diagnostics
                               if c.t_fault_s <= d.wall_s <= t_obs + DIAG_DEADLINE_S})
                failures.append(f"{e.describe()} not within {DIAG_DEADLINE_S:g} s of "
                                f"{t_obs:g} s (first at {hits[0] if hits else None}); seen: "
                                f"{seen[:4]}")
        if baseline and any(v != OK for v in baseline.values()) and c.t_fault_s > 0:
            failures.append(f"baseline before the fault is not all OK: {baseline}")
        want_final = baseline if baseline else {k: OK for k in CONCERNS}
        for concern in ("inputs", "speed", "fit"):
            if final.get(concern) != want_final.get(concern, OK):
                failures.append(f"final {concern} level {final.get(concern)} "
                                f"({obs.diagnostics[-1].messages.get(concern)}), expected "
                                f"{want_final.get(concern, OK)}")
    # no output from bad data
    for o in obs.outputs:
        if not o.finite:
            failures.append(f"output at {o.stamp_rel_s:g} s is not finite")
        ov = _overlap(o.used, c.bad_s, c.bad_channels)
        if ov > c.overlap_ok_s + 1e-6:
            failures.append(f"output at {o.stamp_rel_s:g} s rests on a segment overlapping "
                            f"bad data by {ov:.3f} s")
            break
        if o.used.size and np.any(o.used[:, 2] < 5.0):
            failures.append(f"output at {o.stamp_rel_s:g} s uses a segment slower than "
                            "estimation.min_speed_mps")
            break
    during = [o for o in obs.outputs if c.t_fault_s < o.stamp_rel_s <= c.t_good_s
              and not c.stamps_restart]
    if c.outputs_during_fault is False and during:
        failures.append(f"{len(during)} outputs during the fault, none expected")
    if c.outputs_during_fault is True and c.t_good_s > c.t_fault_s and not during:
        failures.append("no output during the fault, outputs expected")
    # recovery
    if c.stamps_restart:
        after = [o for o in obs.outputs[_restart_index(obs):]]
        after = [o for o in after if o.stamp_rel_s <= c.t_end_s - c.t_good_s]
        first = min((o.stamp_rel_s for o in after), default=None)
    else:
        after = [o for o in obs.outputs if o.stamp_rel_s > c.t_good_s]
        first = min((o.stamp_rel_s - c.t_good_s for o in after), default=None)
    if first is None or first > WINDOW_S + 1.0:
        failures.append(f"no output within one window ({WINDOW_S:g} s) after good data "
                        f"returned at {c.t_good_s:g} s")
    ratio = None
    if obs.outputs:
        ratio = obs.outputs[-1].a_v_m_rad / A_V_M_RAD
        if not 0.7 < ratio < 1.4:
            failures.append(f"final A_v is {ratio:.2f} x the track's")
    return Verdict(tuple(failures), detected, first, len(during), final, baseline, ratio)


def _restart_index(obs: Observation) -> int:
    for i in range(1, len(obs.outputs)):
        if obs.outputs[i].stamp_rel_s < obs.outputs[i - 1].stamp_rel_s:
            return i
    return len(obs.outputs)


def summary_row(obs: Observation, verdict: Verdict) -> SimpleNamespace:
    """One row of the fault table (observed behaviour)."""
    c = obs.case
    seen = []
    for e in c.expect:
        d = verdict.detected_after_s.get(e.describe())
        seen.append(f"{e.describe()} after {d:.0f} s" if d is not None else
                    f"{e.describe()} NOT seen")
    worst = {}
    for d in obs.diagnostics:
        if c.t_fault_s <= d.wall_s <= c.t_good_s + 2.0:
            for concern, level in d.levels.items():
                if level > worst.get(concern, (-1, ""))[0]:
                    worst[concern] = (level, d.messages[concern])
    shown = "; ".join(f"{k} {LEVELS[v[0]]}: {v[1]}" for k, v in worst.items()
                      if v[0] != OK) or "all OK"
    drops = "; ".join(f"{ch} " + ", ".join(f"{r} {n}" for r, n in sorted(d.items()))
                      for ch, d in sorted(obs.drops.items()) if d) or "none"
    rec = (f"{verdict.first_output_after_good_s:.0f} s"
           if verdict.first_output_after_good_s is not None else "none")
    return SimpleNamespace(name=c.name, title=c.title, expected="; ".join(
        e.describe() for e in c.expect) or "no diagnostics change", seen="; ".join(seen),
        worst=shown, drops=drops, outputs_during=verdict.outputs_during_fault,
        recovery=rec, final=" ".join(f"{k} {LEVELS.get(v, v)}" for k, v in
                                     verdict.final_levels.items()),
        a_v=f"{verdict.a_v_final_ratio:.2f}" if verdict.a_v_final_ratio else "n/a",
        verdict="pass" if verdict.ok else "FAIL: " + " | ".join(verdict.failures))


# -- long runs ---------------------------------------------------------------------------------
class EndlessRecording:
    """Journal-box data of any length from one periodic ORE track realisation.

    The track is a spectral synthesis on a periodic grid (:func:`..core.synth.
    track_realisation`), sampled with periodic interpolation, so the run can go on for hours
    without a seam; the train runs at a constant speed. Chunks are generated on demand
    (memory: the track grid only). Values: ``z''(s) v^2 + g`` plus white noise.
    """

    def __init__(self, rate_hz: float = 1000.0, speed_mps: float = SPEED_MPS,
                 a_v_m_rad: float = A_V_M_RAD, seed: int = 3, grid_points: int = 2 ** 21,
                 noise_mps2: float = 0.02, car_length_m: float = 13.0) -> None:
        from beam_comfort_ros.core.synth import G_MPS2, track_realisation

        self.rate_hz = float(rate_hz)
        self.speed_mps = float(speed_mps)
        self.car_length_m = float(car_length_m)
        self.noise_mps2 = float(noise_mps2)
        self.g = G_MPS2
        omega_max = 2 * math.pi * 0.4 * rate_hz / speed_mps
        dx = math.pi / (16.0 * omega_max)
        rng = np.random.default_rng(seed)
        self.track = track_realisation(dx * (grid_points - 3), a_v_m_rad, omega_max, rng)
        self.period_m = self.track.length_m
        self._seed = seed
        self.t0_ns = int(START_STAMP_S * 1e9)

    def chunk(self, first: int, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples ``first .. first + count - 1``: stamps (ns), front and rear (m/s^2)."""
        k = np.arange(first, first + count)
        stamps = self.t0_ns + np.round(k * (1e9 / self.rate_hz)).astype(np.int64)
        s = self.speed_mps * k / self.rate_hz
        rng = np.random.default_rng((self._seed, first))
        out = []
        d2 = self.track.d2z_per_m
        n = d2.size
        for pos in (s + self.car_length_m, s):
            u = pos / self.track.dx_m
            i = np.floor(u)
            frac = u - i
            i = i.astype(np.int64) % n
            d2z = d2[i] * (1.0 - frac) + d2[(i + 1) % n] * frac  # periodic linear interp.
            out.append(d2z * self.speed_mps ** 2 + self.g
                       + rng.standard_normal(count) * self.noise_mps2)
        return stamps, out[0], out[1]


def rss_bytes() -> int:
    """Resident set size of this process, bytes (/proc/self/statm)."""
    import os

    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@dataclass
class LongRun:
    """What a long run recorded: RSS per sample time, and A_v per output."""

    data_s: list[float] = field(default_factory=list)
    rss: list[int] = field(default_factory=list)
    stamps_s: list[float] = field(default_factory=list)
    a_v: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    messages: int = 0
    worker_errors: int = 0
    last_levels: dict[str, int] = field(default_factory=dict)
    period_s: float = math.nan

    def growth_after(self, t_s: float) -> int:
        """Largest RSS minus the RSS at the first sample at or after ``t_s``, bytes."""
        i = int(np.searchsorted(np.asarray(self.data_s), t_s))
        ref = self.rss[i]
        return max(self.rss[i:]) - ref

    def period_means(self, t_from_s: float) -> list[float]:
        """Mean A_v over each full period of the track (``period_s``) from ``t_from_s`` on.

        The input repeats exactly (but for the noise) every period, so these means agree
        unless something in the processing drifts."""
        t = np.asarray(self.stamps_s)
        a = np.asarray(self.a_v)
        out = []
        lo = t_from_s
        while lo + self.period_s <= t[-1] + 1e-9:
            sel = (t >= lo) & (t < lo + self.period_s)
            out.append(float(np.mean(a[sel])))
            lo += self.period_s
        return out

    def a_v_drift(self, t_from_s: float) -> float:
        """Relative change of the period-mean A_v from the first to the last full period."""
        means = self.period_means(t_from_s)
        return (means[-1] - means[0]) / means[0]


def run_long(context, seconds: float, rate_hz: float = 1000.0, rss_every_s: float = 10.0,
             tick_s: float = 0.1, progress: Callable[[float, LongRun], None] | None = None,
             ) -> LongRun:
    """Feed ``seconds`` of 2 x ``rate_hz`` journal-box data and a 10 Hz speed into an
    in-process node (raw CDR callbacks, worker cycle on a simulated clock) as fast as the
    machine allows; sample RSS every ``rss_every_s`` of data."""
    from geometry_msgs.msg import TwistStamped

    from beam_comfort_ros.bag import cdr
    from beam_comfort_ros.ros import node as node_mod

    gen = EndlessRecording(rate_hz=rate_hz)
    run = LongRun(period_s=gen.period_m / gen.speed_mps)
    clock = SimClock()
    node = None
    t_wall = _time.perf_counter()
    try:
        node = node_mod.ComfortNode(context=context, start_worker=False, clock=clock.monotonic)
        stamps_out, a_v_out = run.stamps_s, run.a_v

        def on_output(out) -> None:
            stamps_out.append(float(out.stamp_s) - START_STAMP_S)
            a_v_out.append(float(out.estimate.a_v_m_rad))

        node.output_listeners.append(on_output)
        subs = node.input_subscriptions
        front_cb, rear_cb, speed_cb = (subs["front"].callback, subs["rear"].callback,
                                       subs["speed"].callback)
        per_tick = int(round(rate_hz * tick_s))
        ticks = int(round(seconds / tick_s))
        speed_every = max(1, int(round(0.1 / tick_s)))
        next_rss = 0.0
        next_diag = DIAG_PERIOD_S
        start_now = clock.now
        msg = TwistStamped()
        for j in range(ticks):
            stamps, front, rear = gen.chunk(j * per_tick, per_tick)
            for blob in cdr.encode_imu_batch(stamps, "journal_box_front", front):
                front_cb(blob)
            for blob in cdr.encode_imu_batch(stamps, "journal_box_rear", rear):
                rear_cb(blob)
            run.messages += 2 * per_tick
            if j % speed_every == 0:
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamps[0]),
                                                                        1_000_000_000)
                msg.twist.linear.x = gen.speed_mps
                speed_cb(msg)
                run.messages += 1
            t_data = (j + 1) * tick_s
            clock.now = start_now + t_data
            node.process_pending()
            if t_data >= next_diag - 1e-9:
                next_diag += DIAG_PERIOD_S
                reports = node.publish_diagnostics()
                run.last_levels = {r.name.rsplit(": ", 1)[-1]: int(r.level) for r in reports}
            if t_data >= next_rss - 1e-9:
                next_rss += rss_every_s
                run.data_s.append(t_data)
                run.rss.append(rss_bytes())
                if progress is not None:
                    progress(t_data, run)
        run.worker_errors = node.worker_errors
    finally:
        if node is not None:
            node.destroy_node()
    run.wall_s = _time.perf_counter() - t_wall
    return run
