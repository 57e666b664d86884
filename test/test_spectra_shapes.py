"""Track spectra other than ORE, and the shape fits (ORE, free corners, power law)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beam_comfort_ros.core.errors import DataError, ParameterError
from beam_comfort_ros.core.estimator import fit_a_v
from beam_comfort_ros.core.shape_fit import (
    SMOOTHING,
    cells_from_pairs,
    cells_from_segments,
    fit_ore_free,
    fit_power_law,
    fit_shapes,
    power_law_knots,
)
from beam_comfort_ros.core.spectra import (
    CHINA_HSR_PIECES,
    FraSpectrum,
    PiecewisePowerLaw,
    load_power_law_csv,
    named_spectrum,
)
from beam_comfort_ros.core.synth import synthesize
from beam_comfort_ros.core.track_spectrum import ore_psd, ore_shape
from beam_comfort_ros.core.welch import StreamingWelch

WC, WR = 0.8246, 0.0206
PL = PiecewisePowerLaw((0.05, 0.25, 1.0), (2.0, 3.3, 2.2), 2e-4)


def _items(rec, speed):
    items = []
    for ch, x in (("front", rec.front_mps2), ("rear", rec.rear_mps2)):
        w = StreamingWelch(4.0, 0.5)
        items += [(ch, s, speed) for s in w.push(rec.imu_stamps_s, x)]
    return items


def test_power_law_is_continuous_and_integrates_in_closed_form():
    b = np.array(PL.breakpoints_rad_m)
    left, right = PL(b[1:] * (1 - 1e-12)), PL(b[1:])
    np.testing.assert_allclose(left, right, rtol=1e-9)
    assert PL(np.array([0.05]))[0] == pytest.approx(2e-4)
    # S ~ Omega^-n inside a piece
    assert PL(np.array([0.2]))[0] / PL(np.array([0.1]))[0] == pytest.approx(2 ** -2.0)
    om = np.geomspace(0.01, 5.0, 200001)
    s = PL(om)
    num = float(np.sum(0.5 * (s[1:] + s[:-1]) * np.diff(om)))
    assert PL.integral(0.01, 5.0) == pytest.approx(num, rel=1e-6)


def test_power_law_exponent_one_piece():
    p = PiecewisePowerLaw((0.1,), (1.0,), 1e-6)
    assert p.integral(0.1, 1.0) == pytest.approx(1e-6 * 0.1 * math.log(10.0))


def test_power_law_csv(tmp_path):
    f = tmp_path / "pl.csv"
    f.write_text("omega_rad_m,exponent,psd_m2_rad_m\n# a comment\n0.05,2.0,2e-4\n0.25,3.3\n"
                 "1.0,2.2\n")
    p = load_power_law_csv(f)
    assert p.breakpoints_rad_m == PL.breakpoints_rad_m and p.exponents == PL.exponents
    f.write_text("omega_rad_m,exponent\n0.05,2.0\n")
    with pytest.raises(DataError, match="psd_m2_rad_m"):
        load_power_law_csv(f)
    f.write_text("0.05,2.0,2e-4\n0.01,3\n")
    with pytest.raises(DataError, match="increasing"):
        load_power_law_csv(f)
    f.write_text("0.05,2.0,2e-4\n0.1,x\n")
    with pytest.raises(DataError, match=":2: expected"):
        load_power_law_csv(f)


@pytest.mark.parametrize(("text", "match"), [
    ("omega_rad_m,exponent\n0.01,2\n0.5,4\n", r":2: the first row needs psd_m2_rad_m"),
    ("0.01,2\n0.5,4\n", r":1: the first row needs psd_m2_rad_m"),
    ("# spectrum\n0.01\n", r":2: expected 'omega_rad_m,exponent', got '0.01' \(no exponent\)"),
    ("omega_rad_m,exponent,psd_m2_rad_m\n0.01,2,1e-4\n0.5\n", r":3: .*no exponent"),
    ("0.01,2,x\n", r":1: expected a number for psd_m2_rad_m, got 'x'"),
    ("omega,exponent,psd\nomega,exponent,psd\n", r":2: expected a number for omega_rad_m"),
])
def test_power_law_csv_names_the_row_and_what_is_missing(tmp_path, text, match):
    f = tmp_path / "pl.csv"
    f.write_text(text)
    with pytest.raises(DataError, match=match):
        load_power_law_csv(f)


def test_named_spectra():
    assert named_spectrum("ore-mid")(np.array([0.3]))[0] == pytest.approx(
        ore_psd(0.3, 6e-7))
    fra = named_spectrum("fra-6")
    assert isinstance(fra, FraSpectrum)
    om = 0.5
    assert fra(np.array([om]))[0] == pytest.approx(
        0.25 * 0.0339e-4 * 0.8245 ** 2 / (om ** 2 * (om ** 2 + 0.8245 ** 2)))
    with pytest.raises(ParameterError, match="unknown"):
        named_spectrum("fra-9")


def _exact_cells(spectrum, lo=0.08, hi=2.2, n=4000, dof=4000.0):
    om = np.linspace(lo, hi, n)
    return cells_from_pairs([om], [spectrum(om)], dof, WC, WR)


def test_free_corners_recover_an_ore_shape_with_other_corners():
    cells = _exact_cells(lambda om: ore_psd(om, 3e-7, 0.5, 0.05))
    fit = fit_ore_free(cells)
    assert fit is not None
    assert fit.params["omega_c_rad_m"] == pytest.approx(0.5, rel=1e-3)
    assert fit.params["omega_r_rad_m"] == pytest.approx(0.05, rel=1e-3)
    assert fit.params["a_m_rad"] == pytest.approx(3e-7, rel=1e-3)
    assert fit.residual < 1e-3


def test_power_law_recovers_exponents_when_knots_are_the_breakpoints():
    lo, hi = 0.05, 0.05 * 10 ** 1.5
    knots = power_law_knots((lo, hi), 2.0)
    bp = tuple(float(k) for k in np.exp(knots[:-1]))
    truth = PiecewisePowerLaw(bp, (2.0, 3.5, 1.5), 1e-4)
    cells = _exact_cells(truth, lo, hi, 20000)
    fit = fit_power_law(cells, 2.0, smoothing=0.0)
    assert fit is not None and fit.parameters == 4.0
    np.testing.assert_allclose(fit.params["exponents"], [2.0, 3.5, 1.5], atol=0.02)
    om = np.geomspace(lo * 1.05, hi * 0.95, 50)
    np.testing.assert_allclose(fit.psd(om), truth(om), rtol=0.01)


def test_china_hsr_matches_the_published_coefficients_of_every_piece():
    """TB/T 3352-2014 publishes A_k per piece (S = A_k f^-n_k, mm^2/(1/m)); the spectrum is
    built from A_1 and continuity, so the other A_k agree to the rounding of the table."""
    spec = named_spectrum("china-hsr")
    published = (1.0544e-5, 3.5588e-3, 1.9784e-2, 3.9488e-4)
    for (f0, n), a in zip(CHINA_HSR_PIECES, published, strict=True):
        for f in (f0 * 1.01, f0 * 1.2):
            s_f = spec(np.array([2 * math.pi * f]))[0] * 2 * math.pi * 1e6
            assert s_f == pytest.approx(a * f ** -n, rel=0.005)


@pytest.mark.parametrize("smoothing", [SMOOTHING, 1e3])
def test_penalty_leaves_a_single_power_law_alone(smoothing):
    """A pure power law has no second difference of log S: the penalised fit is the power
    law, whatever the smoothing, and its effective parameter count lies in (2, knots]."""
    truth = PiecewisePowerLaw((0.05,), (2.7,), 3e-4)
    cells = _exact_cells(truth, 0.08, 2.2, 8000)
    fit = fit_power_law(cells, smoothing=smoothing)
    assert fit is not None
    # (to the cells' discretisation: the model is evaluated at each cell's mean log Omega)
    np.testing.assert_allclose(fit.params["exponents"], 2.7, atol=2e-3)
    om = np.geomspace(0.09, 2.1, 30)
    np.testing.assert_allclose(fit.psd(om), truth(om), rtol=1e-3)
    knots = len(fit.params["breakpoints_rad_m"])
    assert 2.0 < fit.parameters < knots
    assert fit_power_law(cells, smoothing=0.0).parameters == knots


def test_more_smoothing_less_roughness_more_deviance():
    """Penalised likelihood: as the smoothing grows, the roughness of the fit (sum of the
    squared second differences of log S at the knots) cannot grow and the deviance cannot
    fall; the effective parameter count falls towards 2 (one power law)."""
    cells = _exact_cells(PL, 0.08, 2.2, 8000)
    fits = [fit_power_law(cells, smoothing=s) for s in (0.0, SMOOTHING, 10.0, 1e4)]
    rough = [float(np.sum(np.diff(f.theta, 2) ** 2)) for f in fits]
    dev = [f.deviance for f in fits]
    count = [f.parameters for f in fits]
    assert rough == sorted(rough, reverse=True) and rough[-1] < 1e-3 * rough[0]
    assert dev == sorted(dev)
    assert count == sorted(count, reverse=True) and count[-1] < 2.1
    with pytest.raises(ParameterError, match="smoothing"):
        fit_power_law(cells, smoothing=-1.0)


def test_outside_level_continues_the_best_fit_and_is_a_v_on_ore():
    v = 83.333
    pl = fit_shapes(cells_from_segments(
        _items(synthesize(seconds=60, rate_hz=200, speed_mps=v, seed=3, spatial_psd=PL), v),
        (1.0, 30.0), 13.0, WC, WR))
    assert pl.best == "power_law"
    level, nu = pl.outside_level(6e-7, 1000.0)
    lo = pl.cells.omega_range_rad_m[0]
    assert level * ore_shape(np.array([lo]), WC, WR)[0] == pytest.approx(
        pl.best_fit.psd(lo)[0], rel=1e-12)
    # nu: the variance of log S at the edge from the fit's covariance
    _, jac = pl.best_fit.log_psd(lo)
    assert nu == pytest.approx(2.0 / float(jac[0] @ pl.best_fit.cov @ jac[0]), rel=1e-12)
    assert 10.0 < nu < pl.cells.dof
    ore = fit_shapes(cells_from_segments(
        _items(synthesize(seconds=60, rate_hz=200, speed_mps=v, seed=3), v),
        (1.0, 30.0), 13.0, WC, WR))
    assert ore.best == "ore" and ore.outside_level(6.1e-7, 1234.0) == (6.1e-7, 1234.0)


def test_ore_form_is_the_mean_of_ratios_of_fit_a_v():
    rec = synthesize(seconds=40, rate_hz=200, speed_mps=60.0, seed=4)
    items = _items(rec, 60.0)
    ref = fit_a_v(items, (1.0, 30.0), 13.0, WC, WR)
    cells = cells_from_segments(items, (1.0, 30.0), 13.0, WC, WR)
    fits = fit_shapes(cells)
    assert fits.fits["ore"].params["a_v_m_rad"] == pytest.approx(ref.a_v_m_rad, rel=1e-12)
    assert cells.dof == pytest.approx(ref.dof, rel=1e-12)
    # the Fisher variance of log A_v is 2 / dof
    assert fits.fits["ore"].cov[0, 0] == pytest.approx(2.0 / ref.dof, rel=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_best_form_ore_on_ore_tracks_power_law_otherwise(seed):
    v = 83.333
    ore = fit_shapes(cells_from_segments(
        _items(synthesize(seconds=60, rate_hz=200, speed_mps=v, seed=seed), v),
        (1.0, 30.0), 13.0, WC, WR))
    assert ore.best == "ore" and ore.ore_fits and ore.ore_misfit == 0.0
    pl = fit_shapes(cells_from_segments(
        _items(synthesize(seconds=60, rate_hz=200, speed_mps=v, seed=seed, spatial_psd=PL), v),
        (1.0, 30.0), 13.0, WC, WR))
    assert pl.best == "power_law" and not pl.ore_fits
    assert pl.fits["power_law"].residual < pl.fits["ore"].residual / 2
    summary = pl.summary()
    assert summary["best"] == "power_law" and set(summary["forms"]) == {
        "ore", "ore_free", "power_law"}


def test_cells_of_segments_at_one_speed_are_those_of_each_segment_bit_for_bit():
    """The delay speed gives every segment of the window one speed: their cells are taken
    together, with the same values as one by one, also beside a segment with a bin that
    cannot be used (zero, NaN), which keeps its own pairs."""
    import dataclasses

    from beam_comfort_ros.core.shape_fit import _batch_segment_cells, _segment_cells

    rec = synthesize(seconds=30, rate_hz=200, speed_mps=60.0, seed=5)
    segs = [seg for _, seg, _ in _items(rec, 60.0)]
    zero, nan = segs[1].psd.copy(), segs[2].psd.copy()
    zero[10], nan[20] = 0.0, math.nan
    segs[1] = dataclasses.replace(segs[1], psd=zero)
    segs[2] = dataclasses.replace(segs[2], psd=nan)
    got = _batch_segment_cells(segs, 58.5, (1.0, 30.0), WC, WR)
    want = [_segment_cells(seg, 58.5, (1.0, 30.0), WC, WR) for seg in segs]
    assert len(got) == len(want) == len(segs)
    for g, w in zip(got, want, strict=True):
        assert g is not None and w is not None
        np.testing.assert_array_equal(g[0], w[0])
        assert g[1:] == w[1:]
    # the unusable bins left their segment's pairs: one pair fewer than a clean segment
    assert got[1][0][0].sum() == got[2][0][0].sum() == got[0][0][0].sum() - 1
    # a band with no bin: no pairs for any segment, as one by one
    assert _batch_segment_cells(segs[:3], 58.5, (200.0, 300.0), WC, WR) == [None] * 3


def test_cell_cache_equals_the_reference_cells():
    from beam_comfort_ros.core.shape_fit import CellCache

    rec = synthesize(seconds=40, rate_hz=200, speed_mps=60.0, seed=4)
    items = _items(rec, 60.0)
    ref = cells_from_segments(items, (1.0, 30.0), 13.0, WC, WR)
    cache = CellCache()
    slower = [(c, g, 55.0) for c, g, _ in items]
    # a sliding window (segments join and leave), all at once, and a new speed for all
    for part in [items[i:i + 12] for i in range(0, 30, 2)] + [items, items[5:], slower[3:]]:
        got = cache.cells(part, (1.0, 30.0), WC, WR, ref.dof)
        want = cells_from_segments(part, (1.0, 30.0), 13.0, WC, WR)
        np.testing.assert_allclose(got.ratio, want.ratio, rtol=1e-12)
        np.testing.assert_allclose(got.omega_rad_m, want.omega_rad_m, rtol=1e-12)
        np.testing.assert_array_equal(got.count, want.count)
        assert got.omega_range_rad_m == want.omega_range_rad_m and got.pairs == want.pairs
