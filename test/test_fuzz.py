"""Property-based parameter fuzzing of the model and the estimator: every input gives finite
results or a :class:`ParameterError` whose ``.name`` names the parameter at fault (one that
was given, or the other side of a cross-parameter check). Values are drawn inside, at and far
outside each parameter's range, of the right and the wrong kind (NaN, inf, strings, bools).
Example counts keep the file well under a minute."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.estimator import NoEstimate, TrackEstimator, fit_a_v
from beam_comfort_ros.core.model import CarBodyModel, comfort_profile
from beam_comfort_ros.core.params import (
    MAX_SPEED_MPS,
    PARAMETERS,
    EstimationParams,
    Settings,
    TrackParams,
)
from beam_comfort_ros.core.track_spectrum import ore_psd
from beam_comfort_ros.core.welch import StreamingWelch

FAST = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

#: names a failed cross-parameter check may blame when one of the group is given
RELATED = (
    {"estimation.window_s", "estimation.segment_s", "estimation.overlap"},
    {"track.omega_c_rad_m", "track.omega_r_rad_m"},
    {"comfort.positions_m", "car.length_m"},
    {"structure.rigid", "structure.flexible_modes"},
    {"estimation.band_hz"},
)

MODEL_NAMES = [n for n in PARAMETERS if n.split(".")[0] in
               ("car", "suspension", "structure", "comfort", "track", "speed")]
ESTIMATION_NAMES = [n for n in PARAMETERS if n.startswith(("estimation.", "track.omega"))]

_weird = st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, -0.0, 1e-300, 1e300,
                          True, False, "abc", "", None, "1e3", [1.0], "nan"])


def value_for(name: str, valid_only: bool = False) -> st.SearchStrategy:
    """Values for one parameter: in range (log-uniform where the range spans decades), at
    the edges, a little outside, and of the wrong kind (only the first two with
    ``valid_only``)."""
    spec = PARAMETERS[name]
    if spec.kind == "bool":
        return st.booleans() if valid_only else st.one_of(st.booleans(), _weird)
    if spec.kind == "str":
        if valid_only:
            return st.sampled_from(spec.choices)
        return st.one_of(st.sampled_from(spec.choices), st.text(max_size=8), _weird)
    lo = spec.minimum if spec.minimum is not None else -1e6
    hi = spec.maximum if spec.maximum is not None else 1e6
    if spec.kind == "int":
        inside = st.integers(int(lo), int(hi))
        if valid_only:
            return inside
        return st.one_of(inside, inside, st.integers(-5, int(hi) + 5), _weird)
    in_edges = st.sampled_from([lo, hi] if not spec.exclusive_minimum else [hi])
    edges = st.sampled_from([lo, hi, lo * (1 - 1e-9) - 1e-12, hi * (1 + 1e-9) + 1e-12])
    if lo > 0 and hi / lo > 100:
        inside = st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0 ** e)
    else:
        inside = st.floats(lo, hi, allow_nan=False, exclude_min=spec.exclusive_minimum)
    if spec.kind == "float_array":
        n_lo, n_hi = spec.length
        if valid_only:
            return st.lists(st.one_of(inside, in_edges), min_size=n_lo,
                            max_size=min(n_hi, 12)).map(sorted)
        arr = st.lists(st.one_of(inside, inside, edges), min_size=max(0, n_lo - 1),
                       max_size=n_hi + 1)
        return st.one_of(arr, arr.map(sorted), _weird)
    if valid_only:
        return st.one_of(inside, inside, inside, in_edges)
    return st.one_of(inside, inside, edges, st.floats(allow_nan=True, allow_infinity=True),
                     _weird)


def assignments(names: list[str], valid_only: bool = False) -> st.SearchStrategy:
    return st.lists(st.sampled_from(names), min_size=1, max_size=5, unique=True).flatmap(
        lambda chosen: st.fixed_dictionaries({n: value_for(n, valid_only) for n in chosen}))


def blamed_ok(exc: ParameterError, given: set[str]) -> bool:
    allowed = set(given)
    for group in RELATED:
        if group & given:
            allowed |= group
    return exc.name in allowed


def settings_or_error(values: dict) -> Settings | None:
    try:
        return Settings().replace(values)
    except ParameterError as exc:
        assert blamed_ok(exc, set(values)), (exc.name, values)
        assert exc.name in str(exc)
        return None


@FAST
@given(assignments(MODEL_NAMES), st.floats(0.1, 200.0))
def test_model_parameters_give_finite_comfort_or_a_named_error(values: dict,
                                                               speed_mps: float) -> None:
    s = settings_or_error(values)
    if s is None:
        return
    profile = comfort_profile(s, speed_mps=speed_mps)
    ci = np.asarray(profile.comfort_index)
    assert ci.shape == (len(s.comfort.positions_m),)
    assert np.all(np.isfinite(ci)) and np.all(ci >= 0), (values, speed_mps, ci)


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(assignments(MODEL_NAMES, valid_only=True), st.floats(0.1, 200.0))
def test_model_in_range_parameters_give_finite_comfort(values: dict,
                                                       speed_mps: float) -> None:
    """Values inside every range (edges included): the only errors left are the documented
    cross-parameter checks, and the comfort index is finite everywhere."""
    s = settings_or_error(values)
    if s is None:
        return
    profile = comfort_profile(s, speed_mps=speed_mps)
    ci = np.asarray(profile.comfort_index)
    assert np.all(np.isfinite(ci)) and np.all(ci >= 0), (values, speed_mps, ci)


@settings(max_examples=40, deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), _weird))
def test_model_speed_and_frequency_arguments(bad) -> None:
    s = Settings()
    model = CarBodyModel(s.car, s.suspension, s.structure, s.comfort.positions_m)
    try:
        v = float(bad)
    except (TypeError, ValueError):
        v = math.nan
    for call, name in ((lambda: model.comfort_index(bad, lambda om: ore_psd(om, 6e-7)),
                        "speed_mps"),
                       (lambda: model.transfer_function([1.0, bad], 80.0), "freq_hz")):
        try:
            out = call()
        except ParameterError as exc:
            assert exc.name == name
            continue
        if name == "speed_mps":
            assert math.isfinite(v) and v > 0 and not isinstance(bad, bool)
            assert np.all(np.isfinite(out.comfort_index))
        else:
            assert np.all(np.isfinite(out))


# -- estimator -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def accel() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from beam_comfort_ros.core.synth import synthesize

    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=9)
    return rec.imu_stamps_s, rec.front_mps2, rec.rear_mps2


@settings(max_examples=120, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.one_of(assignments(ESTIMATION_NAMES), assignments(ESTIMATION_NAMES, True)),
       st.one_of(st.floats(0.01, 200.0), _weird))
# found by exploring: Omega^2 + Omega_r^2 underflowed to 0 at 1e300 m/s and gave A_v = 0
@example(values={"track.omega_r_rad_m": 3.215461309911882e-201}, speed=1e300)
def test_estimator_parameters_give_finite_estimates_or_a_named_error(accel, values: dict,
                                                                     speed) -> None:
    s = settings_or_error(values)
    if s is None:
        return
    est = s.estimation
    t, front, rear = accel
    segs = []
    for x in (front, rear):
        w = StreamingWelch(est.segment_s, est.overlap)
        segs.append(w.push(t, x))
    try:
        v = float(speed)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(speed, bool):
        v = math.nan
    estimator = TrackEstimator(est, s.track, s.car.length_m)
    for channel, ss in zip(("front", "rear"), segs, strict=True):
        for seg in ss:
            estimator.add(channel, seg, v)
    stamp = float(t[-1]) + 1e-3
    result = estimator.estimate(stamp)
    if isinstance(result, NoEstimate):
        assert result.reason  # a reason in words
        return
    assert est.min_speed_mps <= v <= MAX_SPEED_MPS and v > 0
    assert math.isfinite(result.a_v_m_rad) and result.a_v_m_rad > 0, (values, speed)
    lo, hi = result.a_v_ci95
    assert math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= result.a_v_m_rad <= hi
    assert math.isfinite(result.dof) and result.dof > 0
    assert np.all(np.isfinite(result.spatial_psd))


@FAST
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), _weird),
       st.one_of(st.floats(allow_nan=True, allow_infinity=True), _weird))
def test_welch_geometry_arguments(segment_s, overlap) -> None:
    try:
        w = StreamingWelch(segment_s, overlap)
    except ParameterError as exc:
        assert exc.name in ("estimation.segment_s", "estimation.overlap")
        return
    except TypeError as exc:  # not a number at all
        pytest.fail(f"TypeError instead of a named ParameterError: {exc}")
    assert w.segment_s > 0 and 0 <= w.overlap < 1


@FAST
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=2, max_size=2),
       st.floats(allow_nan=True, allow_infinity=True))
def test_fit_band_and_speed(band, speed) -> None:
    from beam_comfort_ros.core.synth import synthesize

    rec = _small_recording()
    w = StreamingWelch(2.0, 0.5)
    segs = w.push(rec[0], rec[1])
    try:
        params = EstimationParams(band_hz=tuple(band))
    except ParameterError as exc:
        assert exc.name == "estimation.band_hz"
        return
    del synthesize
    if not (math.isfinite(speed) and speed > 0):
        return  # the estimator never hands such a speed to the fit (see usable())
    fit = fit_a_v([("front", s, speed) for s in segs], tuple(params.band_hz), 13.0,
                  TrackParams().omega_c_rad_m, TrackParams().omega_r_rad_m)
    if fit is None:
        return
    assert math.isfinite(fit.a_v_m_rad) and fit.a_v_m_rad >= 0
    assert all(math.isfinite(c) for c in fit.a_v_ci95)


_SMALL: list = []


def _small_recording() -> tuple[np.ndarray, np.ndarray]:
    if not _SMALL:
        from beam_comfort_ros.core.synth import synthesize

        rec = synthesize(seconds=12.0, rate_hz=200.0, seed=4)
        _SMALL.append((rec.imu_stamps_s, rec.front_mps2))
    return _SMALL[0]
