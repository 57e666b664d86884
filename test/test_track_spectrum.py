"""ORE B176 spectrum (core/track_spectrum.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.track_spectrum import (
    ORE_HIGH,
    ORE_HIGH_A_V_M_RAD,
    ORE_LOW,
    ORE_LOW_A_V_M_RAD,
    ORE_MID_A_V_M_RAD,
    band_sigma_m,
    ore_psd,
    ore_shape,
)


def test_presets():
    assert ORE_LOW_A_V_M_RAD == 4.032e-7
    assert ORE_MID_A_V_M_RAD == 6.0e-7
    assert ORE_HIGH_A_V_M_RAD == 1.080e-6
    assert ORE_LOW.a_v_m_rad < ORE_HIGH.a_v_m_rad


@pytest.mark.parametrize("a_v,band,sigma_mm", [
    (ORE_LOW_A_V_M_RAD, (3.0, 25.0), 0.98), (ORE_HIGH_A_V_M_RAD, (3.0, 25.0), 1.61),
    (ORE_LOW_A_V_M_RAD, (25.0, 70.0), 1.65), (ORE_HIGH_A_V_M_RAD, (25.0, 70.0), 2.70),
])
def test_band_sigma_check_values(a_v, band, sigma_mm):
    assert round(band_sigma_m(a_v, *band) * 1e3, 2) == pytest.approx(sigma_mm, abs=1e-9)


def test_band_sigma_equals_quadrature():
    lo, hi = 2 * math.pi / 25.0, 2 * math.pi / 3.0
    var, _ = quad(lambda om: float(ore_psd(om, 6e-7)), lo, hi, epsabs=0, epsrel=1e-12)
    assert band_sigma_m(6e-7, 3.0, 25.0) == pytest.approx(math.sqrt(var), rel=1e-10)


def test_psd_formula_and_shape():
    om = np.array([0.0, 0.0206, 0.8246, 5.0])
    wc, wr = 0.8246, 0.0206
    expected = 6e-7 * wc**2 / ((om**2 + wr**2) * (om**2 + wc**2))
    np.testing.assert_allclose(ore_psd(om, 6e-7), expected, rtol=1e-14)
    np.testing.assert_allclose(ore_shape(om) * 6e-7, expected, rtol=1e-14)
    # high-frequency slope -4 on log-log axes
    a, b = ore_psd([100.0, 1000.0], 1e-6)
    assert math.log10(a / b) == pytest.approx(4.0, abs=1e-3)


@pytest.mark.parametrize("call,name", [
    (lambda: ore_psd([1.0], -1e-7), "track.a_v_m_rad"),
    (lambda: ore_psd([-1.0], 1e-7), "omega_rad_m"),
    (lambda: ore_shape([1.0], 0.01, 0.02), "track.omega_r_rad_m"),
    (lambda: band_sigma_m(6e-7, 25.0, 3.0), "wavelength_min_m"),
    (lambda: band_sigma_m(float("nan"), 3.0, 25.0), "track.a_v_m_rad"),
])
def test_bad_inputs_named(call, name):
    with pytest.raises(ParameterError) as err:
        call()
    assert err.value.name == name
