"""Free-free beam roots and mode shapes (core/modes.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.modes import bending_roots, modal_masses_kg, mode_shapes

LENGTH_M = 13.0
# SPEC section 2 (the 5th root is given to 8 decimals).
SPEC_ROOTS = [(4.730040745, 1e-9), (7.853204624, 1e-9), (10.995607838, 1e-9),
              (14.137165491, 1e-9), (17.27875966, 5e-9)]


def gauss_nodes(length_m: float, panels: int = 40, order: int = 40):
    """Composite Gauss-Legendre nodes and weights on [0, length_m] (exact to round-off for
    the smooth mode shapes used here)."""
    x, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0.0, length_m, panels + 1)
    xs = [(b - a) / 2 * x + (a + b) / 2 for a, b in zip(edges[:-1], edges[1:], strict=True)]
    ws = [(b - a) / 2 * w for a, b in zip(edges[:-1], edges[1:], strict=True)]
    return np.concatenate(xs), np.concatenate(ws)


def test_first_five_roots_match_spec():
    roots = bending_roots(5)
    for root, (expected, tol) in zip(roots, SPEC_ROOTS, strict=True):
        assert abs(root - expected) < tol


def test_all_roots_satisfy_frequency_equation_and_approach_asymptote():
    roots = bending_roots(40)
    for i, r in enumerate(roots):
        assert abs(math.cos(r) - 1.0 / math.cosh(r)) < 1e-14
        asymptote = (2 * (i + 3) - 3) * math.pi / 2
        assert abs(r - asymptote) < 0.02
    assert np.all(np.diff(roots) > 3.0)
    # the asymptote is not used: the first root differs from 3 pi / 2 by ~0.0177
    assert abs(roots[0] - 1.5 * math.pi) > 0.01


@pytest.mark.parametrize("n_bending", [20, 40])
def test_bending_modes_orthonormal_and_orthogonal_to_rigid_modes(n_bending):
    x, w = gauss_nodes(LENGTH_M)
    shapes = mode_shapes(x, LENGTH_M, n_bending)
    gram = (shapes * w) @ shapes.T
    bend = gram[2:, 2:]
    assert np.max(np.abs(bend - LENGTH_M * np.eye(n_bending))) / LENGTH_M < 1e-9
    # orthogonal to bounce (W1 = 1) and pitch (W2 = x - l/2), relative to their norms
    norm_rigid = np.sqrt(np.diag(gram)[:2] * LENGTH_M)
    assert np.max(np.abs(gram[:2, 2:]) / norm_rigid[:, None]) < 1e-9


def test_stable_form_equals_textbook_form_where_that_is_accurate():
    x = np.linspace(0.0, LENGTH_M, 101)
    shapes = mode_shapes(x, LENGTH_M, 4)
    for i, r in enumerate(bending_roots(4)):
        b = r / LENGTH_M
        sigma = (math.cos(r) - math.cosh(r)) / (math.sin(r) - math.sinh(r))
        naive = (np.cos(b * x) + np.cosh(b * x)
                 - sigma * (np.sin(b * x) + np.sinh(b * x)))
        np.testing.assert_allclose(shapes[2 + i], naive, atol=1e-8)


def test_free_free_end_values_and_rigid_modes():
    shapes = mode_shapes([0.0, LENGTH_M / 2, LENGTH_M], LENGTH_M, 40)
    np.testing.assert_allclose(shapes[0], 1.0)
    np.testing.assert_allclose(shapes[1], [-LENGTH_M / 2, 0.0, LENGTH_M / 2])
    np.testing.assert_allclose(np.abs(shapes[2:, 0]), 2.0, rtol=1e-12)
    np.testing.assert_allclose(np.abs(shapes[2:, 2]), 2.0, rtol=1e-12)
    # alternately symmetric and antisymmetric about mid-car; antisymmetric ones vanish there
    signs = shapes[2:, 2] / shapes[2:, 0]
    np.testing.assert_allclose(signs, [(-1) ** i for i in range(40)], rtol=1e-12)
    np.testing.assert_allclose(shapes[3::2, 1], 0.0, atol=1e-10)


def test_free_free_boundary_conditions_by_differentiation():
    # W'' and W''' vanish at free ends, W'''' = beta^4 W inside (finite differences).
    r = bending_roots(1)[0]
    b = r / LENGTH_M
    h = 1e-3
    x = np.array([2 * h, 3 * h, 4 * h, 5 * h, 6 * h]) - 2 * h  # 0 .. 4h
    w = mode_shapes(x, LENGTH_M, 1)[2]
    second = (2 * w[0] - 5 * w[1] + 4 * w[2] - w[3]) / h**2  # one-sided, O(h^2)
    assert abs(second) < 1e-4 * b**2 * 2
    mid = np.array([-2, -1, 0, 1, 2]) * 0.05 + 3.0
    wm = mode_shapes(mid, LENGTH_M, 1)[2]
    fourth = (wm[0] - 4 * wm[1] + 6 * wm[2] - 4 * wm[3] + wm[4]) / 0.05**4
    assert fourth == pytest.approx(b**4 * wm[2], rel=1e-3)


def test_modal_masses_match_quadrature():
    x, w = gauss_nodes(LENGTH_M)
    mass = 13370.0
    mu = mass / LENGTH_M
    masses = modal_masses_kg(mass, LENGTH_M, 3)
    shapes = mode_shapes(x, LENGTH_M, 3)
    np.testing.assert_allclose(masses, mu * (shapes**2) @ w, rtol=1e-10)
    assert masses[1] == pytest.approx(mass * LENGTH_M**2 / 12)


@pytest.mark.parametrize("positions", [[-0.1], [13.5], [float("nan")], [[1.0, 2.0]]])
def test_bad_positions_named(positions):
    with pytest.raises(ParameterError) as err:
        mode_shapes(positions, LENGTH_M, 2)
    assert err.value.name == "positions_m"


@pytest.mark.parametrize("n", [-1, 41, 2.5])
def test_bad_mode_count_named(n):
    with pytest.raises(ParameterError) as err:
        bending_roots(n)
    assert err.value.name == "structure.flexible_modes"
    assert str(n) in str(err.value)
