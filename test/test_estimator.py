"""TrackEstimator / fit_a_v: closed forms, the dof, honest coverage, speed ramps, shape fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beam_comfort_ros.core.estimator import (
    OMEGA_GRID_RAD_M,
    NoEstimate,
    TrackEstimate,
    TrackEstimator,
    fit_a_v,
    hann_pair_correlation,
    spatial_psd_of_segment,
)
from beam_comfort_ros.core.params import MAX_SPEED_MPS, EstimationParams, TrackParams
from beam_comfort_ros.core.synth import synthesize
from beam_comfort_ros.core.track_spectrum import ore_shape
from beam_comfort_ros.core.welch import StreamingWelch, WelchSegment

A_V = 6.0e-7
WC, WR = 0.8246, 0.0206


def _segments(rec, speed_of=None, segment_s=4.0):
    items = []
    for ch, x in (("front", rec.front_mps2), ("rear", rec.rear_mps2)):
        w = StreamingWelch(segment_s, 0.5)
        for s in w.push(rec.imu_stamps_s, x):
            if speed_of is None:
                inside = (rec.imu_stamps_s >= s.start_s) & (rec.imu_stamps_s <= s.end_s)
                v = float(np.mean(rec.imu_speed_mps[inside]))
            else:
                v = speed_of
            items.append((ch, s, v))
    return items


def _exact_segment(start_s, v, fs=200.0, n=800, a_v=A_V):
    """A segment whose periodogram is the ORE expectation itself."""
    f = np.fft.rfftfreq(n, 1 / fs)
    om = 2 * np.pi * f / v
    with np.errstate(divide="ignore"):
        psd = a_v * ore_shape(np.where(om > 0, om, 1.0), WC, WR) * (2 * np.pi * f) ** 4 \
            * 2 * np.pi / v
    psd[0] = 0.0
    return WelchSegment(start_s=start_s, end_s=start_s + (n - 1) / fs, fs_hz=fs, freq_hz=f,
                        psd=psd, spectrum=np.zeros(f.size, complex), mean=9.8, nperseg=n)


def test_conversion_closed_form():
    f = np.array([1.0, 10.0])
    om, sz = spatial_psd_of_segment(f, np.array([2.0, 3.0]), 50.0)
    np.testing.assert_allclose(om, 2 * np.pi * f / 50.0)
    np.testing.assert_allclose(sz, np.array([2.0, 3.0]) * 50 / (2 * np.pi) / (2 * np.pi * f) ** 4)


def test_exact_spectrum_gives_exact_a_v_and_grid_psd():
    items = [("front", _exact_segment(2.0 * i, 60.0 + i), 60.0 + i) for i in range(10)]
    fit = fit_a_v(items, (1.0, 30.0), 13.0, WC, WR)
    assert fit.a_v_m_rad == pytest.approx(A_V, rel=1e-12)
    assert fit.fit_residual < 2e-3
    np.testing.assert_allclose(fit.spatial_psd, A_V * ore_shape(fit.omega_rad_m, WC, WR),
                               rtol=0.01)
    assert set(fit.omega_rad_m) <= set(OMEGA_GRID_RAD_M)
    # wrong corner -> the residual shows it
    fit2 = fit_a_v(items, (1.0, 30.0), 13.0, 0.3, WR)
    assert fit2.fit_residual > 0.1


def test_hann_correlations_closed_forms():
    # one segment, neighbouring bins: 4/9 and 1/36 (periodic Hann)
    n = 200
    total = hann_pair_correlation(np.array([0.0]), n)[0]
    assert total == pytest.approx(n + 2 * (n - 1) * 4 / 9 + 2 * (n - 2) / 36, rel=2e-3)
    # 50 % overlap, same bin: (sum w_n w_{n+N/2} / sum w^2)^2 = (1/3)^2
    one_bin = hann_pair_correlation(np.array([0.5]), 1)[0]
    assert one_bin == pytest.approx(1 / 36, rel=1e-3)
    assert hann_pair_correlation(np.array([1.0, -1.2]), 10).tolist() == [0.0, 0.0]


def test_coverage_of_the_95_percent_interval_over_100_seeds():
    """An honest interval: the truth lies inside it for >= 90 of 100 independent tracks, and
    the predicted spread matches the observed one."""
    inside = 0
    errors, predicted = [], []
    for seed in range(100):
        rec = synthesize(a_v_m_rad=A_V, seconds=60.0, rate_hz=200.0, speed_mps=83.333,
                         noise_mps2=0.02, seed=seed)
        fit = fit_a_v(_segments(rec, 83.333), (1.0, 30.0), 13.0, WC, WR)
        lo, hi = fit.a_v_ci95
        inside += lo <= A_V <= hi
        errors.append(fit.a_v_m_rad / A_V - 1)
        predicted.append(np.sqrt(2 / fit.dof))
    assert inside >= 90, inside
    ratio = np.std(errors) / np.mean(predicted)
    assert 0.75 < ratio < 1.3, ratio
    assert abs(np.mean(errors)) < 3 * np.std(errors) / 10  # unbiased


def test_rear_box_adds_almost_no_dof_on_a_long_window():
    rec = synthesize(seconds=60.0, rate_hz=200.0, speed_mps=83.333, seed=1)
    items = _segments(rec, 83.333)
    both = fit_a_v(items, (1.0, 30.0), 13.0, WC, WR)
    front = fit_a_v([i for i in items if i[0] == "front"], (1.0, 30.0), 13.0, WC, WR)
    assert both.pairs == 2 * front.pairs
    assert both.dof < 1.1 * front.dof  # not 2x: the rear repeats the front's rail


def test_speed_ramp_recovers_a_v_within_3_percent():
    """150 -> 300 km/h over the 120 s window; each segment converted at its own speed.
    The band 1-80 Hz makes the random error ~1.1 % (1 sd), so 3 % tests the conversion."""
    for seed in range(3):
        rec = synthesize(a_v_m_rad=A_V, seconds=120.0, rate_hz=500.0,
                         speed_profile=([0.0, 120.0], [41.667, 83.333]), seed=seed)
        fit = fit_a_v(_segments(rec), (1.0, 80.0), 13.0, WC, WR)
        assert abs(fit.a_v_m_rad / A_V - 1) < 0.03
        # one speed for all segments would be badly wrong: the conversion matters
        wrong = fit_a_v(_segments(rec, 62.5), (1.0, 80.0), 13.0, WC, WR)
        assert abs(wrong.a_v_m_rad / A_V - 1) > 0.05


def test_shape_fit_recovers_corners():
    rec = synthesize(seconds=600.0, rate_hz=100.0, speed_mps=20.0, seed=0, noise_mps2=0.001,
                     omega_c_rad_m=0.5, omega_r_rad_m=0.1)
    items = _segments(rec, 20.0, segment_s=32.0)
    fixed = fit_a_v(items, (0.08, 30.0), 13.0, WC, WR)
    fitted = fit_a_v(items, (0.08, 30.0), 13.0, WC, WR, fit_shape=True)
    assert fitted.omega_c_rad_m == pytest.approx(0.5, rel=0.1)
    assert fitted.omega_r_rad_m == pytest.approx(0.1, rel=0.15)
    assert fitted.a_v_m_rad == pytest.approx(A_V, rel=0.15)
    assert fitted.fit_residual < 0.5 * fixed.fit_residual


def test_estimator_window_low_speed_and_reasons():
    est = TrackEstimator(EstimationParams(window_s=20.0), TrackParams(), 13.0)
    assert "too few" in est.estimate(10.0).reason
    for i in range(12):
        est.add("front", _exact_segment(2.0 * i, 80.0), 80.0)
    est.add("rear", _exact_segment(24.0, 3.0), 3.0)  # below min_speed_mps = 5
    assert est.drops["rear"] == {"low_speed": 1}
    e = est.estimate(28.0)
    assert isinstance(e, TrackEstimate)
    assert e.a_v_m_rad == pytest.approx(A_V, rel=1e-12)
    # window 20 s ending at 28 s: starts >= 8 s, ends <= 28 s -> starts 8..22 (8 segments)
    assert e.segments == 8
    lo, hi = e.a_v_ci95
    assert lo < e.a_v_m_rad < hi
    # the low-speed segment becomes usable when the minimum is lowered
    est.configure(EstimationParams(window_s=20.0, min_speed_mps=1.0), TrackParams(), 13.0)
    assert est.estimate(28.0).segments == 9
    # only slow segments: the reason says so
    slow = TrackEstimator(EstimationParams(), TrackParams(), 13.0)
    for i in range(5):
        slow.add("front", _exact_segment(2.0 * i, 3.0), 3.0)
    assert "usable speed" in slow.estimate(20.0).reason


def test_implausible_speeds_are_counted_and_not_used():
    """Above MAX_SPEED_MPS (200 m/s) a segment is counted ``high_speed`` and never used, so a
    corrupt speed (here 1e300 m/s with a tiny Omega_r, where Omega^2 + Omega_r^2 underflowed
    and made A_v exactly 0) gives a reason instead of a number; 200 m/s itself is used."""
    track = TrackParams(omega_r_rad_m=3.2e-201)
    est = TrackEstimator(EstimationParams(window_s=20.0), track, 13.0)
    for i in range(5):
        est.add("front", _exact_segment(2.0 * i, 80.0), 1e300)
    est.add("rear", _exact_segment(2.0, 80.0), math.inf)
    assert est.drops == {"front": {"high_speed": 5}, "rear": {"high_speed": 1}}
    reason = est.estimate(12.0)
    assert isinstance(reason, NoEstimate) and "<= 200 m/s" in reason.reason
    # the delay-estimated speed goes through the same check
    ok = TrackEstimator(EstimationParams(window_s=20.0), TrackParams(), 13.0)
    for i in range(5):
        ok.add("front", _exact_segment(2.0 * i, 200.0), 200.0)
    assert ok.drops == {"front": {}, "rear": {}}
    e = ok.estimate(12.0)
    assert isinstance(e, TrackEstimate) and e.a_v_m_rad > 0
    assert isinstance(ok.estimate(12.0, speed_override_mps=MAX_SPEED_MPS * 1.01), NoEstimate)


def test_measured_psd_function_uses_fit_outside_range():
    items = [("front", _exact_segment(2.0 * i, 80.0), 80.0) for i in range(5)]
    est = TrackEstimator(EstimationParams(), TrackParams(), 13.0)
    for ch, s, v in items:
        est.add(ch, s, v)
    e = est.estimate(20.0)
    om = np.array([1e-3, 0.5, 50.0])
    np.testing.assert_allclose(e.measured_psd_function(om), e.spatial_psd_function(om),
                               rtol=0.01)


def _rho_sum_pairwise(start_s, chans, speeds, keys, nbins, car_length_m):
    """The dof pair sum written out over every pair of segments (the definition)."""
    from beam_comfort_ros.core.estimator import hann_pair_correlation

    u = [s - (car_length_m / v if c == "rear" else 0.0)
         for s, c, v in zip(start_s, chans, speeds, strict=True)]
    total = 0.0
    for i in range(len(u)):
        for j in range(len(u)):
            if keys[i] != keys[j]:
                continue  # other geometries share no bins
            d = abs(u[i] - u[j]) / (keys[i][0] / keys[i][1])
            total += float(hann_pair_correlation(np.array([d]), nbins[i])[0])
    return total


def test_dof_pair_sum_equals_the_sum_over_all_pairs() -> None:
    """The banded walk over sorted starts gives the full double sum: two geometries, equal
    starts, rear boxes delayed by l / v, pairs at and beyond one segment length."""
    from beam_comfort_ros.core.estimator import _rho_sum

    rng = np.random.default_rng(12)
    n = 40
    starts = np.sort(rng.uniform(0.0, 60.0, size=n))
    starts[5] = starts[4]  # two segments starting together
    chans = ["front" if k % 2 else "rear" for k in range(n)]
    speeds = rng.uniform(20.0, 90.0, size=n).tolist()
    keys = [(4000, 1000.0) if k % 3 else (800, 200.0) for k in range(n)]
    nbins = [117 if k % 3 else 29 for k in range(n)]
    got = _rho_sum(starts, chans, speeds, keys, nbins, 13.0)
    ref = _rho_sum_pairwise(starts.tolist(), chans, speeds, keys, nbins, 13.0)
    assert got == pytest.approx(ref, rel=1e-12)
    # one segment alone: only its own bins
    alone = _rho_sum(starts[:1], chans[:1], speeds[:1], keys[:1], nbins[:1], 13.0)
    assert alone == pytest.approx(_rho_sum_pairwise(starts[:1].tolist(), chans[:1],
                                                    speeds[:1], keys[:1], nbins[:1], 13.0))
