"""The SciPy-free chi-square quantile of the A_v interval against SciPy and closed forms."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.special import gammainc, gammaincc
from scipy.stats import chi2

from beam_comfort_ros.core.chi2 import (
    chi2_quantile,
    gamma_quantile,
    regularized_lower_gamma,
    regularized_upper_gamma,
)

DOFS = [0.05, 0.3, 1.0, 2.0, 3.3, 7.5, 19.9, 20.0, 21.0, 59.0, 61.0, 120.0, 500.0, 3200.0,
        3300.7, 1e4, 1e5]
PROBS = [1e-300, 1e-12, 1e-6, 0.001, 0.025, 0.3, 0.5, 0.7, 0.975, 0.999, 1 - 1e-9, 1 - 1e-15]


@pytest.mark.parametrize("dof", DOFS)
def test_quantile_matches_scipy_on_a_grid(dof: float) -> None:
    for p in PROBS:
        ref = float(chi2.ppf(p, dof))
        got = chi2_quantile(p, dof)
        if ref == 0.0:  # below the smallest double
            assert got == 0.0
        else:
            assert got == pytest.approx(ref, rel=1e-13), (dof, p)


def test_quantile_matches_scipy_at_random_points() -> None:
    rng = np.random.default_rng(2026)
    for _ in range(2000):
        dof = 10 ** rng.uniform(-1.0, 5.0)
        p = rng.uniform(0.0, 1.0)
        assert chi2_quantile(p, dof) == pytest.approx(float(chi2.ppf(p, dof)), rel=1e-13)


def test_closed_forms_and_edges() -> None:
    # dof = 2 is exponential with mean 2: quantile -2 ln(1 - p)
    for p in (1e-9, 0.025, 0.5, 0.975, 1 - 1e-12):
        assert chi2_quantile(p, 2.0) == pytest.approx(-2.0 * math.log1p(-p), rel=1e-13)
    assert chi2_quantile(0.0, 5.0) == 0.0
    assert chi2_quantile(1.0, 5.0) == math.inf
    for p, dof in ((1.5, 10.0), (-0.1, 10.0), (math.nan, 10.0), (0.5, 0.0), (0.5, -1.0),
                   (0.5, math.nan)):
        assert math.isnan(chi2_quantile(p, dof))
    assert math.isnan(gamma_quantile(0.0, 0.5))


def test_quantile_is_increasing_in_p_and_inverts_the_distribution() -> None:
    for dof in (0.7, 12.0, 3100.0):
        qs = [chi2_quantile(p, dof) for p in np.linspace(0.001, 0.999, 301)]
        assert all(b > a for a, b in zip(qs, qs[1:], strict=False))
        for p in (0.025, 0.975):
            a = 0.5 * dof
            x = 0.5 * chi2_quantile(p, dof)
            assert regularized_lower_gamma(a, x) == pytest.approx(p, rel=1e-13)


@pytest.mark.parametrize("a", [0.1, 0.5, 3.0, 9.99, 10.0, 10.01, 29.0, 31.0, 100.0, 1600.0,
                               1e5])
def test_incomplete_gamma_matches_scipy(a: float) -> None:
    for ratio in (1e-3, 0.1, 0.5, 0.9, 1.0, 1.1, 1.2, 2.0, 5.0, 30.0):
        x = ratio * a
        p_ref, q_ref = float(gammainc(a, x)), float(gammaincc(a, x))
        p, q = regularized_lower_gamma(a, x), regularized_upper_gamma(a, x)
        for got, ref in ((p, p_ref), (q, q_ref)):
            if ref > 1e-290:
                assert got == pytest.approx(ref, rel=2e-12), (a, x)
    assert regularized_lower_gamma(2.0, 0.0) == 0.0
    assert regularized_upper_gamma(2.0, math.inf) == 0.0


def test_estimator_interval_needs_no_scipy() -> None:
    """The A_v interval is computed without importing SciPy (a fresh interpreter)."""
    code = ("import sys\n"
            "from beam_comfort_ros.core.estimator import chi2_interval\n"
            "lo, hi = chi2_interval(1.0, 3000.0)\n"
            "assert 0.9 < lo < 1.0 < hi < 1.1\n"
            "print(any(m.split('.')[0] == 'scipy' for m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
