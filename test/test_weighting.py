"""EN 12299 / ISO 8041 weightings and comfort classes (core/weighting.py)."""

from __future__ import annotations

import numpy as np
import pytest

from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.weighting import comfort_class, comfort_class_or_na, wb, wd

# ISO 8041-1 Annex B test vectors (SPEC section 2)
WB_VECTORS = [(1.000, 0.3853), (1.995, 0.4168), (3.981, 0.885), (7.943, 1.026),
              (15.85, 0.8144), (31.62, 0.4906), (100.0, 0.1154)]
WD_VECTORS = [(1.000, 1.011), (1.995, 0.8913), (3.981, 0.5143), (7.943, 0.255),
              (15.85, 0.1266)]


def test_wb_matches_iso8041_vectors():
    f, expected = np.array(WB_VECTORS).T
    np.testing.assert_allclose(np.abs(wb(f)), expected, rtol=2e-3)


def test_wd_matches_iso8041_vectors():
    f, expected = np.array(WD_VECTORS).T
    np.testing.assert_allclose(np.abs(wd(f)), expected, rtol=2e-3)


def test_weightings_are_complex_vectorised_and_band_limited():
    f = np.array([[0.0, 0.01], [1000.0, 5.0]])
    h = wb(f)
    assert h.shape == f.shape and np.iscomplexobj(h)
    assert h[0, 0] == 0 and abs(h[0, 1]) < 1e-3 and abs(h[1, 0]) < 0.01
    # a minimum-phase causal filter: the phase is not identically zero
    assert abs(np.angle(wb(5.0))) > 0.1


def test_bad_frequencies_named():
    with pytest.raises(ParameterError) as err:
        wb([1.0, float("nan")])
    assert err.value.name == "freq_hz"
    with pytest.raises(ParameterError):
        wd([-1.0])


@pytest.mark.parametrize("value,label", [
    (0.0, "very comfortable"), (1.49, "very comfortable"), (1.5, "comfortable"),
    (2.49, "comfortable"), (2.5, "medium"), (3.5, "uncomfortable"),
    (4.49, "uncomfortable"), (4.5, "very uncomfortable"), (12.0, "very uncomfortable"),
])
def test_comfort_classes(value, label):
    assert comfort_class(value) == label


@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf"), "x"])
def test_comfort_class_rejects_bad_values(value):
    with pytest.raises(ParameterError):
        comfort_class(value)
    # where a table shows a missing value
    assert comfort_class_or_na(value) == "n/a"


def test_comfort_class_or_na_is_the_class_of_a_value() -> None:
    assert comfort_class_or_na(None) == "n/a"
    assert [comfort_class_or_na(c) for c in (1.0, 2.0, 3.0, 4.0, 5.0)] == \
        [comfort_class(c) for c in (1.0, 2.0, 3.0, 4.0, 5.0)]
