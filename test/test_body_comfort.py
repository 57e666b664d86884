"""Measured and predicted comfort on the car body: c_I, digital W_b, EN 12299 N_MV."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beam_comfort_ros.core.body_comfort import (
    BlockRms,
    WbFilter,
    block_mean_square,
    measured_comfort_index,
    predicted_n_mv,
    sample_percentile_level,
    sos_response,
    weighting_sos,
)
from beam_comfort_ros.core.errors import DataError, ParameterError
from beam_comfort_ros.core.model import CarBodyModel, _trapezoid_weights
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.track_spectrum import ore_psd
from beam_comfort_ros.core.weighting import wb


@pytest.mark.parametrize(("fs", "tol_band", "tol_high"), [(500.0, 0.007, 0.06),
                                                          (1000.0, 0.0015, 0.015)])
def test_digital_wb_matches_the_analog_magnitude(fs: float, tol_band: float,
                                                 tol_high: float) -> None:
    f = np.linspace(0.1, 80.0, 3000)
    ratio = np.abs(sos_response(weighting_sos(fs), f, fs)) / np.abs(wb(f))
    band = f <= 30.0
    assert np.max(np.abs(ratio[band] - 1.0)) < tol_band
    assert np.max(np.abs(ratio - 1.0)) < tol_high
    # low frequencies, where warping is negligible: the same as the analog W_b
    h = sos_response(weighting_sos(fs), [0.4, 1.0], fs)
    np.testing.assert_allclose(np.abs(h), np.abs(wb([0.4, 1.0])), rtol=1e-4)


def test_digital_wb_at_low_rates_leaves_out_the_band_limit() -> None:
    with pytest.raises(ParameterError, match="fs_hz=50.0.*above 64 Hz"):
        weighting_sos(50.0)
    sos = weighting_sos(200.0)  # f2 = 100 Hz = Nyquist: no band-limiting section
    assert sos.shape == (3, 6) and weighting_sos(500.0).shape == (4, 6)
    f = np.linspace(0.5, 30.0, 300)
    ratio = np.abs(sos_response(sos, f, 200.0)) / np.abs(wb(f))
    assert np.max(np.abs(ratio - 1.0)) < 0.05  # 4.5 % low at 30 Hz: warping of H_t


def test_wb_filter_is_streaming_and_starts_without_a_gravity_transient() -> None:
    scipy_signal = pytest.importorskip("scipy.signal")
    fs = 500.0
    rng = np.random.default_rng(3)
    x = 9.80665 + rng.standard_normal(5000)
    whole = WbFilter(fs)(x)
    filt = WbFilter(fs)
    parts = np.concatenate([filt(x[:1234]), filt(x[1234:1235]), filt(x[1235:])])
    np.testing.assert_allclose(parts, whole, rtol=0, atol=1e-12)
    # the same as filtering the zero-mean signal from rest, once the start has decayed
    ref = scipy_signal.sosfilt(weighting_sos(fs), x - 9.80665)
    gravity_only = WbFilter(fs)(np.full(2000, 9.80665))
    assert np.max(np.abs(gravity_only)) < 1e-9
    assert np.max(np.abs(whole[2500:] - ref[2500:])) < 1e-3 * np.std(ref)


def test_measured_comfort_index_of_a_sine_is_six_times_its_weighted_rms() -> None:
    fs, n = 400.0, 4000  # 10 s, 0.1 Hz bins
    f0, amp = 5.0, 0.3   # on a bin: the Hann-window periodogram integrates exactly
    t = np.arange(n) / fs
    x = amp * np.sin(2 * np.pi * f0 * t)
    spec = np.fft.rfft(x * (0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)))
    psd = 2 * np.abs(spec) ** 2 / (fs * np.sum((0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n)
                                                                    / n)) ** 2))
    freq = np.fft.rfftfreq(n, 1 / fs)
    ci = measured_comfort_index(freq, psd, 30.0)
    # the Hann window puts 2/3 of a bin-centred sine's power in its bin, 1/6 in each
    # neighbour
    df = freq[1]
    w2 = np.abs(wb([f0 - df, f0, f0 + df])) ** 2
    expected = 6 * amp / math.sqrt(2) * math.sqrt(w2 @ [1 / 6, 2 / 3, 1 / 6])
    assert ci == pytest.approx(expected, rel=1e-9)
    assert ci == pytest.approx(6 * amp / math.sqrt(2) * abs(wb(f0)), rel=1e-3)
    assert measured_comfort_index(freq, psd, 4.0) < 1e-3 * ci  # outside the band
    with pytest.raises(DataError, match="negative or non-finite"):
        measured_comfort_index(freq, -psd, 30.0)


def test_block_rms_blocks_end_at_the_stamp_and_skip_incomplete_ones() -> None:
    fs = 100.0
    t = np.arange(0, 60.0, 1 / fs) + 1000.0
    y = np.where((t - 1000.0) % 10.0 < 5.0, 1.0, 2.0)  # rms 1 and 2 in alternate 5 s
    br = BlockRms(window_s=30.0)
    for i in range(0, t.size, 777):
        br.push(t[i:i + 777], y[i:i + 777])
    end = t[-1] + 0.5 / fs  # (end - 5k, end - 5(k-1)] aligned to the pattern
    rms = br.block_rms(end)
    np.testing.assert_allclose(rms, [2, 1, 2, 1, 2, 1])
    res = br.n_mv(end)
    assert res.blocks == 6 and res.n_mv == pytest.approx(6 * np.percentile(rms, 95))
    # 12 s after the start only two complete blocks exist
    assert BlockRms(30.0).n_mv(0.0).blocks == 0
    early = BlockRms(30.0)
    early.push(t[:1200], y[:1200])
    assert early.block_rms(t[1199] + 0.5 / fs).size == 2
    # a gap of 1 s inside a block removes that block only
    gap = BlockRms(30.0)
    keep = ~((t > 1042.0) & (t < 1043.0))
    gap.push(t[keep], y[keep])
    assert gap.block_rms(end).size == 5


def _model_weighted_psd(position: float, speed: float = 83.333):
    s = Settings()
    m = CarBodyModel(s.car, s.suspension, s.structure, [position], 30.0)
    w = _trapezoid_weights(m.freq_hz)
    lines = m.weighted_response_power(speed)[0] * ore_psd(2 * np.pi * m.freq_hz / speed,
                                                          6e-7)
    return m, w, lines / w


def test_block_mean_square_mean_is_the_comfort_integral_and_long_blocks_give_the_limit() -> None:
    m, w, g = _model_weighted_psd(6.5)
    d = block_mean_square(m.freq_hz, w, g)
    assert 6 * math.sqrt(d.mean) == pytest.approx(m.comfort_index_ore(83.333, 6e-7)
                                                  .comfort_index[0], rel=1e-12)
    # long blocks: Var -> (1/T) int G^2 df, on a grid fine against 1/T
    f = np.arange(1, 2001) * 1e-2
    gs = 1.0 / (1.0 + ((f - 5.0) / 2.0) ** 2)
    long = block_mean_square(f, np.full(f.size, 1e-2), gs, block_s=40.0)
    assert long.variance * 40.0 == pytest.approx(np.sum(gs * gs) * 1e-2, rel=0.01)
    assert long.dof == pytest.approx(2 * (np.sum(gs) * 1e-2) ** 2 * 40
                                     / (np.sum(gs * gs) * 1e-2), rel=0.01)


def test_predicted_block_rms_quantile_matches_monte_carlo() -> None:
    """Gaussian process of the model's weighted spectrum at mid-car: 5 s block rms."""
    m, w, g = _model_weighted_psd(6.5)
    fs, n_rec = 100.0, 2 ** 15
    fu = np.fft.rfftfreq(n_rec, 1 / fs)
    gu = np.interp(fu, m.freq_hz, g, left=0.0, right=0.0)
    rng = np.random.default_rng(7)
    block = int(5 * fs)
    rms_all, p95_of_60 = [], []
    for _ in range(80):
        a = rng.standard_normal(fu.size) + 1j * rng.standard_normal(fu.size)
        x = np.fft.irfft(a * np.sqrt(gu * fs * n_rec / 4), n_rec)
        rms = np.sqrt((x[: (n_rec // block) * block].reshape(-1, block) ** 2).mean(axis=1))
        rms_all.extend(rms)
        p95_of_60.append(np.percentile(rms[:60], 95))
    rms_all = np.asarray(rms_all)  # 5 200 blocks
    dist = block_mean_square(m.freq_hz, w, g)
    assert np.mean(rms_all ** 2) == pytest.approx(dist.mean, rel=0.01)
    assert np.var(rms_all ** 2) == pytest.approx(dist.variance, rel=0.06)
    # Satterthwaite's chi-square: within 1 % up to the 95th percentile, 2 % at the 99th
    for p, rel in ((0.5, 0.01), (0.9, 0.01), (0.95, 0.01), (0.99, 0.02)):
        assert np.quantile(rms_all, p) == pytest.approx(dist.rms_quantile(p), rel=rel)
    # what the sample percentile of 60 blocks estimates
    pred60 = predicted_n_mv(m.freq_hz, w, g, n_blocks=60) / 6
    assert np.mean(p95_of_60) == pytest.approx(pred60, rel=0.01)
    assert pred60 < predicted_n_mv(m.freq_hz, w, g) / 6


def test_sample_percentile_level() -> None:
    assert sample_percentile_level(0) == 0.95
    assert sample_percentile_level(60) == pytest.approx((0.95 * 59 + 1) / 61)
    assert sample_percentile_level(10 ** 9) == pytest.approx(0.95, abs=1e-8)
