"""The cached per-output path (estimator terms, delay pair terms) against the reference
computation that refits every segment at every output: same A_v, interval, dof, measured PSD
and delay speed to 1e-12 relative, under eviction, band/corner/speed changes and restarts."""

from __future__ import annotations

import numpy as np
import pytest

from beam_comfort_ros.core.estimator import NoEstimate, TrackEstimate, TrackEstimator
from beam_comfort_ros.core.params import EstimationParams, Settings, TrackParams
from beam_comfort_ros.core.pipeline import ComfortPipeline
from beam_comfort_ros.core.speed_estimation import DelayCache, estimate_delay
from beam_comfort_ros.core.synth import synthesize
from beam_comfort_ros.core.welch import StreamingWelch

REL = 1e-12


@pytest.fixture(scope="module")
def rec():
    # speed ramp so that segment speeds differ, 200 Hz to keep it fast
    return synthesize(seconds=70.0, rate_hz=200.0, seed=5,
                      speed_profile=([0.0, 70.0], [60.0, 80.0]))


@pytest.fixture(scope="module")
def segments(rec):
    out = []
    for ch, x in (("front", rec.front_mps2), ("rear", rec.rear_mps2)):
        for s in StreamingWelch(4.0, 0.5).push(rec.imu_stamps_s, x):
            inside = (rec.imu_stamps_s >= s.start_s) & (rec.imu_stamps_s <= s.end_s)
            out.append((ch, s, float(np.mean(rec.imu_speed_mps[inside]))))
    return sorted(out, key=lambda it: (it[1].end_s, it[0]))


def _close(a: float, b: float) -> bool:
    return a == b or abs(a - b) <= REL * max(abs(a), abs(b))


def _assert_same_estimate(a: TrackEstimate, b: TrackEstimate) -> None:
    for name in ("a_v_m_rad", "dof", "fit_residual", "speed_mps", "omega_c_rad_m",
                 "omega_r_rad_m"):
        x, y = getattr(a, name), getattr(b, name)
        assert _close(x, y), (name, x, y)
    assert a.segments == b.segments
    for x, y in zip(a.a_v_ci95, b.a_v_ci95, strict=True):
        assert _close(x, y), ("a_v_ci95", x, y)
    np.testing.assert_array_equal(a.omega_rad_m, b.omega_rad_m)
    np.testing.assert_allclose(a.spatial_psd, b.spatial_psd, rtol=REL, atol=0)


def _stream(estimators, segments, stamps, configure=None):
    """Add segments as they end and estimate at each stamp; returns the estimates."""
    out: list[list[TrackEstimate | str]] = [[] for _ in estimators]
    i = 0
    for t in stamps:
        if configure is not None:
            for est in estimators:
                configure(est, t)
        while i < len(segments) and segments[i][1].end_s <= t:
            ch, s, v = segments[i]
            for est in estimators:
                est.add(ch, s, v)
            i += 1
        for k, est in enumerate(estimators):
            est.evict(t)
            out[k].append(est.estimate(t))
    return out


def test_cached_estimator_equals_reference_over_a_sliding_window(rec, segments):
    p = EstimationParams(window_s=20.0)
    cached = TrackEstimator(p, TrackParams(), 13.0)
    ref = TrackEstimator(p, TrackParams(), 13.0, cache=False)
    stamps = rec.imu_stamps_s[0] + np.arange(1.0, 71.0)
    a, b = _stream([cached, ref], segments, stamps)
    n_est = 0
    for x, y in zip(a, b, strict=True):
        assert type(x) is type(y)
        if isinstance(x, NoEstimate):
            assert x == y
            continue
        n_est += 1
        _assert_same_estimate(x, y)
    assert n_est >= 45
    # the cache holds only what the window still holds
    assert len(cached._fit_cache) <= len(cached.kept)


def test_cache_follows_band_corner_and_speed_changes(rec, segments):
    t_start = float(rec.imu_stamps_s[0])

    def configure(est: TrackEstimator, t: float) -> None:
        k = int(round(t - t_start))
        band = (1.0, 30.0) if k % 3 else (2.0, 20.0)
        track = TrackParams() if k % 2 else TrackParams(omega_c_rad_m=0.6, omega_r_rad_m=0.03)
        est.configure(EstimationParams(window_s=15.0, band_hz=band), track, 13.0)

    cached = TrackEstimator(EstimationParams(window_s=15.0), TrackParams(), 13.0)
    ref = TrackEstimator(EstimationParams(window_s=15.0), TrackParams(), 13.0, cache=False)
    stamps = t_start + np.arange(1.0, 71.0)
    a, b = _stream([cached, ref], segments, stamps, configure)
    values = set()
    for x, y in zip(a, b, strict=True):
        if isinstance(x, NoEstimate):
            assert x == y
            continue
        _assert_same_estimate(x, y)
        values.add(round(x.dof))
    assert len(values) > 5
    # a speed override changes every segment's terms
    for v in (61.0, 75.5, 61.0):
        x = cached.estimate(stamps[-1], speed_override_mps=v)
        y = ref.estimate(stamps[-1], speed_override_mps=v)
        assert isinstance(x, TrackEstimate) and isinstance(y, TrackEstimate)
        _assert_same_estimate(x, y)
    assert not _close(cached.estimate(stamps[-1], speed_override_mps=61.0).a_v_m_rad,
                      cached.estimate(stamps[-1], speed_override_mps=75.5).a_v_m_rad)


def test_delay_cache_equals_reference_and_stays_bounded(rec, segments):
    cache = DelayCache()
    t0 = float(rec.imu_stamps_s[0])
    n = 0
    for k, t in enumerate(t0 + np.arange(6.0, 71.0)):
        win = [(c, s) for c, s, _ in segments if t - 20.0 <= s.start_s and s.end_s <= t]
        front = [s for c, s in win if c == "front"]
        rear = [s for c, s in win if c == "rear"]
        band = (1.0, 30.0) if k % 4 else (3.0, 25.0)
        a = estimate_delay(front, rear, 13.0, band, cache=cache)
        b = estimate_delay(front, rear, 13.0, band)
        assert (a is None) == (b is None)
        if a is None or b is None:
            continue
        n += 1
        assert a.pairs == b.pairs
        assert len(cache) == a.pairs
        for name in ("delay_s", "speed_mps", "coherence", "delay_std_s", "speed_std_mps"):
            x, y = getattr(a, name), getattr(b, name)
            assert _close(x, y), (name, x, y)
    assert n >= 50
    # the last window (50-70 s of a 60 -> 80 m/s ramp) runs at ~77 m/s on average
    inside = rec.imu_stamps_s >= rec.imu_stamps_s[-1] - 20.0
    true_v = float(np.mean(rec.imu_speed_mps[inside]))
    assert b is not None and b.speed_mps == pytest.approx(true_v, rel=0.01)


@pytest.mark.parametrize("source", ["topic", "delay"])
def test_pipeline_cached_equals_reference(rec, source):
    settings = Settings().replace({"estimation.window_s": 20.0, "speed.source": source})
    outs = []
    for cache in (True, False):
        p = ComfortPipeline(settings, cache=cache)
        got = []
        n = rec.imu_stamps_s.size
        for i in range(0, n, 700):
            sl = slice(i, i + 700)
            p.push_imu("front", rec.imu_stamps_s[sl], rec.front_mps2[sl])
            p.push_imu("rear", rec.imu_stamps_s[sl], rec.rear_mps2[sl])
            last = rec.imu_stamps_s[min(i + 700, n) - 1]
            m = (rec.speed_stamps_s > last - 3.5) & (rec.speed_stamps_s <= last)
            if i + 700 >= n:
                m = rec.speed_stamps_s > last - 3.5
            p.push_speed(rec.speed_stamps_s[m], rec.speed_mps[m])
            got += p.pop_outputs()
        outs.append(got)
    a, b = outs
    assert len(a) == len(b) >= 40
    for x, y in zip(a, b, strict=True):
        assert x.stamp_s == y.stamp_s
        _assert_same_estimate(x.estimate, y.estimate)
        assert _close(x.estimate.delay_speed_mps, y.estimate.delay_speed_mps)
        assert _close(x.estimate.delay_coherence, y.estimate.delay_coherence)
        np.testing.assert_allclose(x.comfort_index, y.comfort_index, rtol=1e-10)
        np.testing.assert_allclose(x.comfort_index_measured_psd, y.comfort_index_measured_psd,
                                   rtol=1e-10)
        assert x.estimate.speed_source == source
