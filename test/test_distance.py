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
