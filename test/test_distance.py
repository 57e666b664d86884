"""Distance along the line and segments on equal distance steps."""

from __future__ import annotations

import numpy as np
import pytest

from beam_comfort_ros.core.distance import (
    DistanceTracker,
    integrate_distance,
    resample_to_distance,
    spatial_periodogram,
)
from beam_comfort_ros.core.errors import DataError
from beam_comfort_ros.core.estimator import spatial_psd_of_segment
from beam_comfort_ros.core.synth import synthesize
from beam_comfort_ros.core.track_spectrum import ore_shape
from beam_comfort_ros.core.welch import segment_periodograms


def test_distance_of_a_linear_ramp_is_exact():
    ts = np.arange(0.0, 60.0, 0.1)
    vs = 40.0 + 0.5 * ts
    t = np.array([0.0, 10.0, 33.3, 59.9])
    s = integrate_distance(0.0, t, ts, vs)
    np.testing.assert_allclose(s, 40.0 * t + 0.25 * t ** 2, rtol=1e-12, atol=1e-9)
    # held outside the samples, and from a start between samples
    assert integrate_distance(0.05, [70.0], ts, vs)[0] == pytest.approx(
        (40.0 * 59.9 + 0.25 * 59.9 ** 2) - (40.0 * 0.05 + 0.25 * 0.05 ** 2)
        + (40.0 + 0.5 * 59.9) * 10.1)


def test_tracker_matches_the_pure_integral_however_chunked_and_restarts():
    rng = np.random.default_rng(1)
    ts = np.sort(rng.uniform(0.0, 100.0, 900))
    vs = 50.0 + 10.0 * np.sin(ts / 7.0)
    tr = DistanceTracker()
    assert tr.at(1.0) != tr.at(1.0)  # NaN before start and speed
    tr.start(0.0)
    cuts = np.sort(rng.choice(np.arange(1, ts.size), 40, replace=False))
    for a, b in zip(np.concatenate(([0], cuts)), np.concatenate((cuts, [ts.size])),
                    strict=True):
        tr.add_speed(ts[a:b], vs[a:b])
        tr.add_speed(ts[a:b], vs[a:b])  # repeated samples are ignored
    assert tr.at(float(ts[-1])) == pytest.approx(
        integrate_distance(0.0, [ts[-1]], ts, vs)[0], rel=1e-12)
    tr.start(500.0)
    tr.add_speed([500.0, 501.0], [10.0, 10.0])
    assert tr.at(502.0) == pytest.approx(20.0)


def test_constant_speed_spatial_periodogram_equals_the_time_conversion():
    rate, v = 200.0, 70.0
    rec = synthesize(seconds=4.0, rate_hz=rate, speed_mps=v, seed=3)
    t, x = rec.imu_stamps_s, rec.front_mps2
    om, sz = spatial_periodogram(t, x, rec.speed_stamps_s, rec.speed_mps)
    p = segment_periodograms(x[None, :], rate)[2][0]
    f = np.fft.rfftfreq(x.size, 1 / rate)
    om_t, sz_t = spatial_psd_of_segment(f[1:-1], p[1:-1], v)
    np.testing.assert_allclose(om, om_t, rtol=1e-6)
    np.testing.assert_allclose(sz, sz_t, rtol=1e-6)


def test_resampling_needs_uniform_stamps_and_a_moving_train():
    t = np.arange(100) / 100.0
    with pytest.raises(DataError, match="uniformly"):
        resample_to_distance(np.r_[t[:50], t[50:] + 0.3], t, [0.0], [10.0])
    with pytest.raises(DataError, match="> 0"):
        resample_to_distance(t, t, [0.0], [0.0])


def _av_errors(profile, seconds, seed, rate=200.0):
    """Whole-record A_v error, and the peak of a 4 m line, by the time conversion at each
    segment's mean speed and by segments on equal distance steps."""
    rec = synthesize(seconds=seconds, rate_hz=rate, speed_profile=profile, seed=seed)
    t = rec.imu_stamps_s
    n, hop = int(4 * rate), int(2 * rate)
    f = np.fft.rfftfreq(n, 1 / rate)[1:-1]
    ratios_t, ratios_d = [], []
    for x in (rec.front_mps2, rec.rear_mps2):
        for i0 in range(0, t.size - n + 1, hop):
            tt, xx = t[i0:i0 + n], x[i0:i0 + n]
            vb = float(np.mean(np.interp(tt, rec.speed_stamps_s, rec.speed_mps)))
            band = (2 * np.pi / vb, 2 * np.pi * 30.0 / vb)
            om, sz = spatial_psd_of_segment(f, segment_periodograms(xx[None, :], rate)[2][0][1:-1],
                                            vb)
            sel = (om >= band[0]) & (om <= band[1])
            ratios_t.append(sz[sel] / ore_shape(om[sel]))
            om, sz = spatial_periodogram(tt, xx, rec.speed_stamps_s, rec.speed_mps)
            sel = (om >= band[0]) & (om <= band[1])
            ratios_d.append(sz[sel] / ore_shape(om[sel]))
    return (np.mean(np.concatenate(ratios_t)) / 6e-7 - 1,
            np.mean(np.concatenate(ratios_d)) / 6e-7 - 1)


@pytest.mark.parametrize(("profile", "seconds"), [
    ((np.array([0.0, 45.0]), np.array([300.0, 150.0]) / 3.6), 45.0),   # braking
    ((np.array([0.0, 120.0]), np.array([160.0, 290.0]) / 3.6), 120.0),  # ramp
])
def test_distance_segments_keep_a_v_unbiased_under_acceleration(profile, seconds):
    errs = np.array([_av_errors(profile, seconds, seed) for seed in range(6)])
    # both unbiased within the noise (the smearing of a smooth spectrum is second order)
    for k in (0, 1):
        assert abs(errs[:, k].mean()) < 0.02
    # and the two agree track by track: at +-1 m/s^2 over 4 s segments the smearing of a
    # smooth spectrum is second order (measured: differences of 0.1-0.3 % rms, mean ~0)
    assert np.max(np.abs(errs[:, 1] - errs[:, 0])) < 0.01


def test_distance_segments_keep_a_spatial_line_sharp_under_braking():
    rate = 200.0
    rec = synthesize(seconds=45, rate_hz=rate, seed=3, feature_wavelength_m=4.0,
                     feature_amplitude_m=0.3e-3,
                     speed_profile=(np.array([0.0, 45.0]), np.array([300.0, 150.0]) / 3.6))
    n = int(4 * rate)
    kf = 2 * np.pi / 4.0
    gains = []
    for i0 in (0, 3000, 7000):
        tt, xx = rec.imu_stamps_s[i0:i0 + n], rec.front_mps2[i0:i0 + n]
        vb = float(np.mean(np.interp(tt, rec.speed_stamps_s, rec.speed_mps)))
        f = np.fft.rfftfreq(n, 1 / rate)[1:-1]
        om_t, sz_t = spatial_psd_of_segment(f, segment_periodograms(xx[None, :], rate)[2][0][1:-1],
                                            vb)
        om_d, sz_d = spatial_periodogram(tt, xx, rec.speed_stamps_s, rec.speed_mps)
        peak_t = sz_t[np.abs(om_t - kf) < 0.3].max()
        peak_d = sz_d[np.abs(om_d - kf) < 0.3].max()
        gains.append(peak_d / peak_t)
    assert min(gains) > 1.05 and max(gains) > 1.3, gains


# -- Welch segments in distance (the estimator's path) -----------------------------------------

def _one_segment(accel, fs=200.0, start=1000.0):
    """The first Welch segment (4 s, as the estimator gets it) of ``accel`` sampled at fs."""
    from beam_comfort_ros.core.welch import StreamingWelch

    t = start + np.arange(accel.size) / fs
    return StreamingWelch(4.0, 0.5).push(t, accel)[0]


def test_speed_range_closed_forms():
    from beam_comfort_ros.core.distance import speed_range

    ts = np.arange(0.0, 10.0, 0.1)
    # a linear ramp: (v1 - v0) / mean
    assert speed_range(2.0, 6.0, ts, 50.0 + 0.5 * ts) == pytest.approx(2.0 / 52.0, rel=1e-12)
    assert speed_range(2.0, 6.0, ts, np.full(ts.size, 70.0)) == 0.0
    # a peak inside the segment counts, though the ends are equal
    v = 60.0 - np.abs(ts - 4.0)
    assert speed_range(2.0, 6.0, ts, v) == pytest.approx(2.0 / 59.0, rel=1e-12)
    # held after the last sample
    assert speed_range(9.0, 13.0, ts, 50.0 + ts) == pytest.approx(0.9 / (59.9 - 0.405 / 4),
                                                                  rel=1e-12)
    assert np.isnan(speed_range(2.0, 6.0, ts, np.zeros(ts.size)))


def test_distance_segment_at_constant_speed_is_the_time_segment():
    from beam_comfort_ros.core.distance import distance_segment

    fs, v = 200.0, 60.0
    x = 9.8 + np.random.default_rng(4).standard_normal(1000)
    seg = _one_segment(x, fs)
    ts = seg.start_s + np.arange(-10, 60) * 0.1
    d, v_bar = distance_segment(seg, ts, np.full(ts.size, v))
    assert v_bar == pytest.approx(v, rel=1e-12)
    # the distance grid falls on the samples: the same periodogram to the interpolation's
    # rounding (measured 3e-8 relative)
    np.testing.assert_allclose(d.psd[1:], seg.psd[1:], rtol=1e-6)
    assert (d.start_s, d.end_s, d.nperseg, d.fs_hz, d.mean) == (
        seg.start_s, seg.end_s, seg.nperseg, seg.fs_hz, seg.mean)
    np.testing.assert_array_equal(d.freq_hz, seg.freq_hz)


def test_a_chirp_in_time_that_is_a_tone_in_distance_becomes_one_line():
    from beam_comfort_ros.core.distance import distance_segment

    fs, n, v0, acc = 200.0, 800, 60.0, -1.0  # braking at 1 m/s^2 over the 4 s segment
    t = np.arange(n) / fs
    s = v0 * t + 0.5 * acc * t ** 2
    v = v0 + acc * t
    k = 58  # the tone on bin 58 of the distance grid: Omega_0 = 2 pi k / (N dx)
    v_bar = s[-1] / t[-1]
    om0 = 2 * np.pi * k * fs / (n * v_bar)
    z2 = np.cos(om0 * s)  # z'' of the rail, unit amplitude
    seg = _one_segment(9.80665 + v ** 2 * z2, fs)
    ts = seg.start_s + np.arange(-10, 60) * 0.1
    d, vb = distance_segment(seg, ts, v0 + acc * (ts - seg.start_s))
    assert vb == pytest.approx(v_bar, rel=1e-9)
    # in time the chirp spreads over +-3.4 % of its frequency; in distance it is one line:
    # the bin and its two Hann neighbours at a quarter of it (the Hann window's closed form)
    p_t, p_d = seg.psd[1:], d.psd[1:]
    assert int(np.argmax(p_d)) + 1 == k
    np.testing.assert_allclose(d.psd[[k - 1, k + 1]] / d.psd[k], 0.25, rtol=2e-3)
    main = slice(k - 2, k + 1)  # bins k-1..k+1 of p_d
    assert np.sum(p_d[main]) / np.sum(p_d) > 1 - 1e-5
    assert np.sum(p_t[main]) / np.sum(p_t) < 0.96
    # and its level is the rail's: the estimator's conversion at v_bar gives
    # sum S_z Omega^4 dOmega = var z'' = 1/2
    om, sz = spatial_psd_of_segment(d.freq_hz[1:], d.psd[1:], vb)
    assert np.sum(sz * om ** 4) * (om[1] - om[0]) == pytest.approx(0.5, rel=1e-3)


def test_distance_segment_needs_its_samples_and_a_moving_train():
    import dataclasses

    from beam_comfort_ros.core.distance import distance_segment

    seg = _one_segment(9.8 + np.random.default_rng(5).standard_normal(800))
    ts = seg.start_s + np.arange(-10, 60) * 0.1
    with pytest.raises(DataError, match="no raw samples"):
        distance_segment(dataclasses.replace(seg, samples=None), ts, np.full(ts.size, 50.0))
    with pytest.raises(DataError, match="> 0"):
        distance_segment(seg, ts, 40.0 - 20.0 * (ts - seg.start_s))


def test_a_segment_from_standstill_stays_in_time_and_finite():
    """A train starting from a stop: the speed is 0 at the segment's first sample, and the
    distance weights (v_bar / v)^2 would be infinite there (the periodogram NaN, the window's
    A_v with it for a whole window). It is kept in time; the pipeline's outputs go on."""
    from beam_comfort_ros.core.distance import DISTANCE_MIN_SPEED_FRACTION, distance_segment
    from beam_comfort_ros.core.params import Settings
    from beam_comfort_ros.core.pipeline import ComfortPipeline

    seg = _one_segment(9.8 + np.random.default_rng(7).standard_normal(800))
    ts = seg.start_s + np.arange(-10, 60) * 0.1
    start = np.clip(20.0 / 3.0 * (ts - seg.start_s), 0.0, 20.0)  # 0 -> 20 m/s in 3 s
    with pytest.raises(DataError, match="a start or a stop"):
        distance_segment(seg, ts, start)
    # just above the limit: taken in distance, finite
    low = DISTANCE_MIN_SPEED_FRACTION * 1.2
    ramp = 20.0 * (low + (1 - low) * np.clip((ts - seg.start_s) / 4.0, 0.0, 1.0))
    got, v_bar = distance_segment(seg, ts, ramp)
    assert np.all(np.isfinite(got.psd)) and 0 < v_bar < 20.0
    est = _estimator()
    est.add("front", seg, 10.0, speed_samples=(ts, start))
    assert not est.kept[0].in_distance and est.distance_counts["kept_in_time"] == 1
    # from a stop to 20 m/s in 3 s, then on: outputs from the first window, A_v finite
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=3,
                     speed_profile=(np.array([0.0, 3.0, 40.0]), np.array([0.0, 20.0, 20.0])))
    p = ComfortPipeline(Settings().replace({"estimation.window_s": 20.0}))
    p.push_speed(rec.speed_stamps_s, rec.speed_mps)
    p.push_imu("front", rec.imu_stamps_s, rec.front_mps2)
    p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    outs = p.pop_outputs()
    assert len(outs) > 25
    assert all(np.isfinite(o.estimate.a_v_m_rad) for o in outs)
    assert outs[0].stamp_s - rec.imu_stamps_s[0] < 8.0


def _estimator(**kw):
    from beam_comfort_ros.core.estimator import TrackEstimator
    from beam_comfort_ros.core.params import EstimationParams, TrackParams

    return TrackEstimator(EstimationParams(), TrackParams(), 13.0, **kw)


def test_estimator_switches_a_segment_to_distance_on_its_speed_change():
    from beam_comfort_ros.core.errors import ParameterError

    seg = _one_segment(9.8 + np.random.default_rng(6).standard_normal(800))
    ts = seg.start_s + np.arange(-10, 60) * 0.1
    flat = (ts, np.full(ts.size, 50.0))
    # 0.9 % over the segment: below the 1 % default, kept as it came
    slow = (ts, 50.0 + 0.1125 * (ts - seg.start_s))
    fast = (ts, 50.0 + 0.5 * (ts - seg.start_s))  # 3.9 %
    stop = (ts, 30.0 - 10.0 * (ts - seg.start_s))  # stops inside the segment
    est = _estimator()
    for samples in (None, flat, slow):
        est.add("front", seg, 50.0, speed_samples=samples)
    est.add("rear", seg, 51.0, speed_samples=fast)
    est.add("rear", seg, 20.0, speed_samples=stop)
    kept = est.kept
    assert [k.segment is seg for k in kept] == [True, True, True, False, True]
    assert [k.in_distance for k in kept] == [False, False, False, True, False]
    assert [k.speed_mps for k in kept[:3]] == [50.0, 50.0, 50.0]
    # distance / time over the segment's (N - 1) / fs
    assert kept[3].speed_mps == pytest.approx(50.0 + 0.25 * 799 / 200.0, rel=1e-12)
    assert est.distance_counts == {"distance": 1, "kept_in_time": 1}
    # a threshold of inf: never; 0: any change
    never = _estimator(distance_speed_change=np.inf)
    never.add("front", seg, 51.0, speed_samples=fast)
    assert never.kept[0].segment is seg and not never.kept[0].in_distance
    always = _estimator(distance_speed_change=0.0)
    always.add("front", seg, 50.0, speed_samples=slow)
    assert always.kept[0].in_distance
    for bad in (-0.1, float("nan"), "1%", True):
        with pytest.raises(ParameterError, match="distance_speed_change"):
            _estimator(distance_speed_change=bad)


def test_pipeline_changes_only_the_outputs_that_hold_a_segment_in_distance():
    """Constant-speed stretches give the same outputs bit for bit as segments in time only;
    the outputs whose window holds a segment taken in distance differ (a little)."""
    from functools import partial

    from beam_comfort_ros.core.estimator import TrackEstimator
    from beam_comfort_ros.core.params import EstimationParams, Settings
    from beam_comfort_ros.core.pipeline import ComfortPipeline

    rec = synthesize(seconds=50.0, rate_hz=200.0, seed=8, start_stamp_s=1000.0,
                     speed_profile=([0.0, 15.0, 25.0, 50.0], [60.0, 60.0, 70.0, 70.0]))
    settings = Settings(estimation=EstimationParams(window_s=12.0))
    pipes = {c: ComfortPipeline(settings, estimator_factory=partial(
        TrackEstimator, distance_speed_change=c)) for c in (np.inf, 0.01)}
    outs: dict[float, list] = {c: [] for c in pipes}
    distance_in_window = []
    for i in range(0, rec.imu_stamps_s.size, 200):
        t = rec.imu_stamps_s[i:i + 200]
        sel = (rec.speed_stamps_s > t[0] - 0.1) & (rec.speed_stamps_s <= t[-1])
        for c, p in pipes.items():
            p.push_speed(rec.speed_stamps_s[sel], rec.speed_mps[sel])
            p.push_imu("front", t, rec.front_mps2[i:i + 200])
            p.push_imu("rear", t, rec.rear_mps2[i:i + 200])
            got = p.pop_outputs()
            outs[c] += got
            if c == 0.01:
                for o in got:
                    distance_in_window.append(any(
                        k.in_distance for k in p.estimator.window(o.stamp_s)))
    before, after = outs[np.inf], outs[0.01]
    assert len(before) == len(after) > 30
    assert any(distance_in_window) and not all(distance_in_window)
    for a, b, dist in zip(before, after, distance_in_window, strict=True):
        same = (a.estimate.a_v_m_rad == b.estimate.a_v_m_rad
                and a.estimate.a_v_ci95 == b.estimate.a_v_ci95
                and np.array_equal(a.comfort_index_ore_fit, b.comfort_index_ore_fit))
        assert same != dist, a.stamp_s
        if not dist:
            # the headline's shape fits start from the previous output's, which may have held
            # a segment in distance: equal to the fits' convergence, not always to the bit
            np.testing.assert_allclose(b.comfort_index, a.comfort_index, rtol=1e-9)
        # the dof is that of the same bins and segment starts
        assert b.estimate.dof == pytest.approx(a.estimate.dof, rel=1e-6)
        assert abs(b.estimate.a_v_m_rad / a.estimate.a_v_m_rad - 1) < 0.02
