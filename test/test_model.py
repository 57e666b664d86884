"""Car-body model (core/model.py) against closed forms, limits and an independent solve."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beam_comfort_ros.core.errors import DataError, ParameterError
from beam_comfort_ros.core.model import (
    CarBodyModel,
    ComfortProfile,
    comfort_profile,
    stiff_support_transfer,
)
from beam_comfort_ros.core.modes import bending_roots, modal_masses_kg, mode_shapes
from beam_comfort_ros.core.params import CarParams, Settings, StructureParams
from beam_comfort_ros.core.track_spectrum import ore_psd
from beam_comfort_ros.core.weighting import wb

V300 = 300.0 / 3.6
S = Settings().replace({"speed.fixed_mps": V300})
POS = S.comfort.positions_m


def model(settings: Settings = S, positions=POS, **kw) -> CarBodyModel:
    return CarBodyModel(settings.car, settings.suspension, settings.structure, positions,
                        settings.comfort.f_max_hz, **kw)


def reference_h2(settings: Settings, positions, freq_hz, speed_mps, viscous=False):
    """Paper Eq. 10 / Eq. 18 assembled in full and solved one frequency at a time."""
    car, sus, st = settings.car, settings.suspension, settings.structure
    n_b = st.bending_modes
    length, mass = car.length_m, car.mass_kg
    mu = mass / length
    k, c = sus.stiffness_n_m(mass), sus.damping_n_s_m(mass)
    w0, wl = mode_shapes([0.0], length, n_b)[:, 0], mode_shapes([length], length, n_b)[:, 0]
    a = np.outer(w0, w0) + np.outer(wl, wl)
    m = np.diag(modal_masses_kg(mass, length, n_b))
    beta = np.concatenate([[0.0, 0.0], bending_roots(n_b) / length])
    b = np.diag(beta**4)
    e_r = st.storage_modulus_pa
    inertia = ((2 * math.pi * st.first_bending_frequency_hz) ** 2 * mu
               / (e_r * (bending_roots(1)[0] / length) ** 4))
    nu = st.loss_factor / (math.pi / length) ** 2 * math.sqrt(e_r * mu / inertia)
    shapes = mode_shapes(positions, length, n_b)
    out = np.empty((len(positions), len(freq_hz)), dtype=complex)
    for j, f in enumerate(freq_hz):
        om = 2 * math.pi * f
        if viscous:
            d = (k * a + 1j * om * c * a + e_r * inertia / mu * b @ m
                 + 1j * om * nu * inertia * length * b - om**2 * m)
        else:
            e = e_r * (1 + 1j * st.loss_factor)
            d = k * a + 1j * om * c * a + e * inertia / mu * b @ m - om**2 * m
        rhs = (k + 1j * om * c) * (w0 + np.exp(-1j * om * length / speed_mps) * wl)
        out[:, j] = shapes.T @ np.linalg.solve(d, rhs)
    return out


@pytest.mark.parametrize("damping", ["complex", "viscous"])
def test_transfer_function_equals_independent_full_solve(damping):
    s = S.replace({"structure.damping_model": damping, "structure.loss_factor": 0.03})
    f = np.linspace(0.05, 30.0, 97)
    got = model(s).transfer_function(f, 70.0)
    ref = reference_h2(s, POS, f, 70.0, viscous=damping == "viscous")
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


def test_comfort_index_equals_brute_force_integral():
    m = model()
    f = np.linspace(1e-4, 30.0, 200_001)
    h = m.transfer_function(f, V300)
    om = 2 * np.pi * f
    s_ww = np.abs(h * wb(f)) ** 2 * om**4 * ore_psd(om / V300, 6e-7) / V300
    # trapezoidal rule written out (np.trapezoid is numpy >= 2.0 only, np.trapz deprecated there)
    c_ref = 6 * np.sqrt(np.sum(0.5 * (s_ww[:, 1:] + s_ww[:, :-1]) * np.diff(om), axis=1))
    c = np.array(m.comfort_index_ore(V300, 6e-7).comfort_index)
    np.testing.assert_allclose(c, c_ref, rtol=1e-3)


def test_grid_convergence_below_0p1_percent():
    c1 = np.array(model().comfort_index_ore(V300, 6e-7).comfort_index)
    c2 = np.array(model(grid_refinement=2.0).comfort_index_ore(V300, 6e-7).comfort_index)
    assert np.max(np.abs(c2 / c1 - 1)) < 1e-3
    assert model().freq_hz.size < 2000
    assert model().freq_hz[-1] == pytest.approx(30.0) and model().freq_hz[0] > 0


def test_mode_convergence_below_0p1_percent():
    c6 = np.array(comfort_profile(S).comfort_index)
    c12 = np.array(comfort_profile(S.replace({"structure.flexible_modes": 12})).comfort_index)
    assert np.max(np.abs(c12 / c6 - 1)) < 1e-3
    # and a single bending mode is not enough (the test can tell modes apart)
    c1 = np.array(comfort_profile(S.replace({"structure.flexible_modes": 1})).comfort_index)
    assert np.max(np.abs(c1 / c6 - 1)) > 1e-2


def test_rigid_limit_equals_rigid_car():
    rigid = comfort_profile(S.replace({"structure.rigid": True}))
    stiff = comfort_profile(S.replace({"structure.first_bending_frequency_hz": 1e6}))
    np.testing.assert_allclose(stiff.comfort_index, rigid.comfort_index, rtol=1e-6)
    flexible = comfort_profile(S)
    assert np.max(np.abs(np.array(flexible.comfort_index) / rigid.comfort_index - 1)) > 0.1


def test_stiff_supports_closed_form_and_model_limit():
    f = np.linspace(0.0, 30.0, 301)
    rigid = S.replace({"structure.rigid": True})
    m = model(rigid, positions=[0.0, 3.25, 6.5, 13.0], support_stiffness_n_m=1e14,
              support_damping_n_s_m=0.0)
    h = m.transfer_function(f, V300)
    closed = stiff_support_transfer([0.0, 3.25, 6.5, 13.0], f, V300, 13.0)
    np.testing.assert_allclose(h, closed, atol=1e-5)
    np.testing.assert_allclose(np.abs(h[[0, 3]]), 1.0, atol=1e-5)
    filtered = [(n + 0.5) * V300 / 13.0 for n in range(10)]
    filtered = [x for x in filtered if x < 30.0]
    assert len(filtered) == 5
    mid = m.transfer_function(filtered, V300)[2]
    np.testing.assert_allclose(np.abs(mid), 0.0, atol=1e-5)
    # elsewhere the mid-car is not at rest, and l/4 never cancels
    assert np.abs(m.transfer_function([V300 / 13.0], V300)[2, 0]) == pytest.approx(1, abs=1e-5)
    assert np.min(np.abs(h[1])) > 0.49


def test_rigid_bounce_resonance_in_phase_input():
    # Speed so high that both supports move in phase: a base-excited oscillator with
    # w_n = 2 pi f_b and damping ratio xi_b, the same at every position.
    rigid = S.replace({"structure.rigid": True})
    m = model(rigid, positions=[0.0, 6.5, 13.0])
    f_b, xi = 1.3, 0.05
    f = np.linspace(0.5, 3.0, 2001)
    h = m.transfer_function(f, 1e13)
    r = f / f_b
    closed = (1 + 2j * xi * r) / (1 - r**2 + 2j * xi * r)
    np.testing.assert_allclose(h, np.broadcast_to(closed, h.shape), rtol=1e-6)
    r_peak = math.sqrt((math.sqrt(1 + 8 * xi**2) - 1) / (4 * xi**2))
    assert f[np.argmax(np.abs(h[1]))] == pytest.approx(r_peak * f_b, abs=2e-3)
    # the model's own resonance list has the bounce at f_b
    assert m.resonances[0].freq_hz == pytest.approx(f_b * math.sqrt(1 - xi**2), rel=1e-9)


def test_viscous_and_complex_imaginary_stiffness():
    comp = model(S)
    visc_s = S.replace({"structure.damping_model": "viscous"})
    f3 = S.structure.first_bending_frequency_hz
    ratio = (bending_roots(1)[0] / math.pi) ** 2
    # exact-match variant: same imaginary stiffness at the free-free f3, for every mode
    visc_f3 = model(visc_s, viscous_reference="first_bending")
    np.testing.assert_allclose(visc_f3.modal_stiffness([f3]).imag,
                               comp.modal_stiffness([f3]).imag, rtol=1e-12)
    np.testing.assert_allclose(visc_f3.transfer_function([f3], V300),
                               comp.transfer_function([f3], V300), rtol=1e-12)
    # the paper's Eq. 17 (pi/l)^2: equal at the pinned-pinned first bending frequency
    visc_paper = model(visc_s)
    f_pp = f3 / ratio
    np.testing.assert_allclose(visc_paper.modal_stiffness([f_pp]).imag,
                               comp.modal_stiffness([f_pp]).imag, rtol=1e-12)
    np.testing.assert_allclose(visc_paper.modal_stiffness([f3]).imag[0, 2],
                               ratio * comp.modal_stiffness([f3]).imag[0, 2], rtol=1e-9)
    # complex modulus: loss proportional to the elastic stiffness, frequency independent
    k = comp.modal_stiffness([1.0, 20.0])
    np.testing.assert_allclose(k[0], k[1])
    np.testing.assert_allclose(k[0, 2:].imag, 0.01 * k[0, 2:].real)


def test_speed_cache_and_second_spectrum():
    m = model()
    k1 = m.weighted_response_power(V300)
    assert m.weighted_response_power(V300) is k1
    with pytest.raises(ValueError):
        k1[0, 0] = 1.0
    p_a = m.comfort_index_ore(V300, 6e-7)
    p_b = m.comfort_index(V300, lambda om: ore_psd(om, 4 * 6e-7))
    np.testing.assert_allclose(p_b.comfort_index, 2 * np.array(p_a.comfort_index), rtol=1e-12)
    fresh = model().comfort_index_ore(V300, 6e-7)
    np.testing.assert_allclose(p_a.comfort_index, fresh.comfort_index, rtol=1e-12)
    for v in np.linspace(20, 90, 12):
        m.weighted_response_power(float(v))
    assert len(m._power_cache) <= 8


def test_comfort_profile_uses_settings_and_overrides():
    p = comfort_profile(S)
    assert isinstance(p, ComfortProfile)
    assert p.positions_m == tuple(POS) and p.speed_mps == V300
    assert len(p.classes) == len(POS) and p.classes[0] == "very uncomfortable"
    q = comfort_profile(S, a_v_m_rad=4 * 6e-7)
    np.testing.assert_allclose(q.comfort_index, 2 * np.array(p.comfort_index), rtol=1e-12)
    r = comfort_profile(S, speed_mps=50.0)
    assert r.speed_mps == 50.0 and r.comfort_index != p.comfort_index
    # symmetric ends of a rigid car on a delayed input: front and rear differ only slightly
    assert p.comfort_index[0] == pytest.approx(p.comfort_index[-1], rel=0.05)


@pytest.mark.parametrize("build,name,value", [
    (lambda: CarParams(mass_kg=-5.0), "car.mass_kg", "-5.0"),
    (lambda: StructureParams(loss_factor=float("nan")), "structure.loss_factor", "nan"),
    (lambda: StructureParams(rigid=False, flexible_modes=0), "structure.flexible_modes", "0"),
    (lambda: model(positions=[0.0, 14.0]), "comfort.positions_m", "14.0"),
    (lambda: model(positions=[float("inf")]), "comfort.positions_m", "inf"),
    (lambda: model().transfer_function([1.0], 0.0), "speed_mps", "0.0"),
    (lambda: model().comfort_index_ore(float("nan"), 6e-7), "speed_mps", "nan"),
    (lambda: model().transfer_function([1.0, float("nan")], 50.0), "freq_hz", "nan"),
    (lambda: model(viscous_reference="other"), "viscous_reference", "other"),
])
def test_validation_errors_name_parameter_and_value(build, name, value):
    with pytest.raises(ParameterError) as err:
        build()
    assert err.value.name == name
    assert value in str(err.value)


def test_bad_spatial_psd_is_a_data_error():
    m = model()
    with pytest.raises(DataError):
        m.comfort_index(V300, lambda om: np.ones(3))
    with pytest.raises(DataError):
        m.comfort_index(V300, lambda om: -np.ones_like(om))
