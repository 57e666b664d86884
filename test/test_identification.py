"""Identification of the car from synthetic car-body and journal-box recordings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beam_comfort_ros.core.body_comfort import measured_comfort_index
from beam_comfort_ros.core.car_body_synth import synthesize_with_car_body
from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.identification import (
    IDENTIFIED,
    CrossSpectra,
    identifiability,
    identify,
    identify_steps,
    segment_samples,
    segments_from_arrays,
)
from beam_comfort_ros.core.model import CarBodyModel
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.welch import welch_segments

#: goals of the issue: relative error allowed per parameter
GOALS = {"structure.first_bending_frequency_hz": 0.03, "structure.loss_factor": 0.30,
         "suspension.bounce_frequency_hz": 0.05, "suspension.damping_ratio": 0.25}


def _run(truth: dict, positions, seed: int, **kw):
    car = Settings().replace(truth)
    rec, body = synthesize_with_car_body(car, positions, rate_hz=500, seed=seed, **kw)
    cs = segments_from_arrays(rec.front_mps2, body.accel_mps2, rec.imu_speed_mps, 500.0,
                              positions, 13.0, 30.0)
    return car, rec, body, cs


@pytest.mark.parametrize(("truth", "positions", "kw"), [
    ({"structure.first_bending_frequency_hz": 10.3, "structure.loss_factor": 0.018,
      "suspension.bounce_frequency_hz": 1.05, "suspension.damping_ratio": 0.09},
     [1.0, 6.5, 11.0], {"seconds": 240, "noise_mps2": 0.02}),
    ({"structure.first_bending_frequency_hz": 7.1, "structure.loss_factor": 0.006,
      "suspension.bounce_frequency_hz": 1.45, "suspension.damping_ratio": 0.035},
     [0.0, 6.5, 13.0], {"seconds": 240, "noise_mps2": 0.05,
                        "speed_profile": ([0, 240], [60, 80])}),
], ids=["stiff-constant-speed", "soft-accelerating"])
def test_identified_car_meets_the_goals_and_truth_is_inside_the_interval(truth, positions,
                                                                        kw) -> None:
    car, rec, body, cs = _run(truth, positions, seed=11, **kw)
    res = identify(cs, Settings())  # starts from the default car
    assert res.converged
    for v in res.values:
        assert v.reason == ""
        assert abs(v.value / truth[v.name] - 1) < GOALS[v.name], v
        assert v.low <= truth[v.name] <= v.high, v
        assert v.low < v.value < v.high
    # the prediction with the identified car matches the measured comfort (mid-car)
    ident = Settings().replace(res.settings_values())
    m = CarBodyModel(ident.car, ident.suspension, ident.structure, positions, 30.0)
    v_mean = float(np.mean(rec.imu_speed_mps))
    if "speed_profile" not in kw:
        f, p = welch_segments(body.accel_mps2[1], 500.0, 2000, 1000)
        measured = measured_comfort_index(f, p.mean(axis=0), 30.0)
        predicted_true_car = CarBodyModel(car.car, car.suspension, car.structure, positions,
                                          30.0).comfort_index_ore(v_mean, 6e-7)
        predicted = m.comfort_index_ore(v_mean, 6e-7)
        assert predicted.comfort_index[1] == pytest.approx(
            predicted_true_car.comfort_index[1], rel=0.01)
        assert predicted.comfort_index[1] == pytest.approx(measured, rel=0.06)


def test_positions_at_the_bending_nodes_still_give_f3_through_the_higher_modes() -> None:
    truth = {"structure.first_bending_frequency_hz": 9.0, "structure.loss_factor": 0.015,
             "suspension.bounce_frequency_hz": 1.2, "suspension.damping_ratio": 0.06}
    nodes = [0.2242 * 13, 0.7758 * 13]
    hints = identifiability(Settings().replace(truth), nodes, 83.333)
    assert "nodes of the first bending mode" in hints[IDENTIFIED[0]]
    _, _, _, cs = _run(truth, nodes, seed=3, seconds=200, noise_mps2=0.02)
    res = identify(cs, Settings()).as_dict()
    f3 = res[IDENTIFIED[0]]
    assert f3.low <= 9.0 <= f3.high and abs(f3.value / 9.0 - 1) < 0.03


def test_not_identifiable_is_nan_with_a_reason() -> None:
    s = Settings()
    assert identifiability(s, [], 80.0) == {n: "no car-body channels (car_body.positions_m "
                                            "is empty)" for n in IDENTIFIED}
    rigid = identifiability(s.replace({"structure.rigid": True}), [6.5], 80.0)
    assert set(rigid) == set(IDENTIFIED[:2]) and "rigid" in rigid[IDENTIFIED[0]]
    # f3 = 8 Hz at v = 2 l f3 / (2 n + 1): the symmetric input vanishes at f3
    filtered = identifiability(s, [6.5], 2 * 13 * 8.0 / 3)
    assert "filtered" in filtered[IDENTIFIED[0]]
    low = identifiability(s.replace({"suspension.bounce_frequency_hz": 0.3}), [6.5], 80.0)
    assert "below the fitted band" in low[IDENTIFIED[2]]
    # too few segments: nothing fitted yet
    cs = CrossSpectra([6.5], 200.0, 3200, 13.0, 30.0)
    res = identify(cs, s)
    assert all(math.isnan(v.value) and "segments so far" in v.reason for v in res.values)
    # a rigid car: bending parameters NaN, suspension fitted
    truth = {"structure.rigid": True, "suspension.bounce_frequency_hz": 1.2}
    _, _, _, cs = _run(truth, [0.0, 13.0], seed=2, seconds=120, noise_mps2=0.02)
    out = identify(cs, Settings().replace({"structure.rigid": True})).as_dict()
    assert math.isnan(out[IDENTIFIED[0]].value) and "rigid" in out[IDENTIFIED[0]].reason
    assert out[IDENTIFIED[2]].value == pytest.approx(1.2, rel=0.01)


def test_fit_as_steps_equals_the_fit_and_warm_start_continues() -> None:
    _, _, _, cs = _run({"structure.first_bending_frequency_hz": 9.0}, [6.5], seed=5,
                       seconds=100, noise_mps2=0.02)
    direct = identify(cs, Settings())
    steps = identify_steps(cs, Settings())
    n = 0
    with pytest.raises(StopIteration) as stop:
        while True:
            next(steps)
            n += 1
    assert stop.value.value.values == direct.values and n > 10
    again = identify(cs, Settings(), start=direct.theta, max_iterations=3)
    assert again.values[0].value == pytest.approx(direct.values[0].value, rel=1e-4)


@pytest.mark.parametrize("over", [{}, {"structure.damping_model": "viscous"},
                                  {"structure.rigid": True}, {"structure.flexible_modes": 20}])
def test_transfer_model_closed_form_equals_the_solved_model(over) -> None:
    from beam_comfort_ros.core.model import TransferModel

    s = Settings().replace(over)
    f = np.concatenate([[0.0], np.linspace(0.01, 200.0, 4000)])  # f = 0: the solve fallback
    a = CarBodyModel(s.car, s.suspension, s.structure, [0, 3.1, 6.5, 13], 30.0)
    b = TransferModel(s.car, s.suspension, s.structure, [0, 3.1, 6.5, 13], 30.0)
    for x, y in zip(a.support_transfer_functions(f), b.support_transfer_functions(f),
                    strict=True):
        np.testing.assert_allclose(y, x, rtol=1e-10, atol=0)
    with pytest.raises(NotImplementedError):
        b.weighted_response_power(80.0)
    # retuned (what the fit evaluates): equal to a model built for the new car
    t = s.replace({"structure.first_bending_frequency_hz": 7.3, "structure.loss_factor": 0.031,
                   "suspension.bounce_frequency_hz": 1.37, "suspension.damping_ratio": 0.12})
    c = TransferModel(t.car, t.suspension, t.structure, [0, 3.1, 6.5, 13], 30.0)
    r = b.retuned(t.suspension, t.structure)
    for x, y in zip(c.support_transfer_functions(f), r.support_transfer_functions(f),
                    strict=True):
        np.testing.assert_array_equal(y, x)
    for x, y in zip(a.support_transfer_functions(f), b.support_transfer_functions(f),
                    strict=True):  # b itself unchanged
        np.testing.assert_allclose(y, x, rtol=1e-10, atol=0)
    other = s.replace({"structure.flexible_modes": 2, "structure.rigid": False})
    with pytest.raises(ParameterError, match="bending_modes"):
        b.retuned(other.suspension, other.structure)


def test_segment_length_is_fft_friendly_and_near_16_s() -> None:
    # the usual rates give exactly 16 s; a rate estimated from float stamps (1000.07 Hz:
    # 16 001 samples, a prime) gives 16 000
    for fs in (100.0, 200.0, 250.0, 500.0, 1000.0, 2000.0):
        assert segment_samples(fs) == int(16 * fs)
    assert segment_samples(1000.07) == segment_samples(999.83) == 16000
    for n in range(1000, 40000, 7):
        m = segment_samples(n / 16.0)
        assert m % 2 == 0 and abs(m / n - 1) <= 0.0132, (n, m)
        for p in (2, 3, 5, 7, 11):
            while m % p == 0:
                m //= p
        assert m == 1, n
    with pytest.raises(ParameterError, match="fs_hz"):
        segment_samples(float("nan"))


def test_the_fit_stays_within_the_parameters_ranges() -> None:
    """A fit pushed beyond what the settings accept (a warm start below the damping ratio's
    0.001 and above f3's range, as a lightly damped car's steps went) stays inside the
    ranges instead of stopping the replay with a ParameterError."""
    from beam_comfort_ros.core.params import PARAMETERS

    _, _, _, cs = _run({"suspension.damping_ratio": 0.002}, [6.5], seed=5, seconds=100,
                       noise_mps2=0.02)
    start = [math.log(2e7), math.log(1e-7), math.log(0.01), math.log(1e-5)]
    res = identify(cs, Settings(), start=start, max_iterations=5)
    for v, theta in zip(res.values, res.theta, strict=True):
        spec = PARAMETERS[v.name]
        assert spec.minimum is not None and spec.maximum is not None
        assert max(spec.minimum, 1e-6) * (1 - 1e-12) <= math.exp(theta) <= spec.maximum * (
            1 + 1e-12), v
    Settings().replace(res.settings_values())  # what the pipeline does with it
