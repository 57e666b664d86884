"""comfort/validation and car/identified JointStates, and the car-body diagnostic status."""

from __future__ import annotations

import math

import numpy as np

from beam_comfort_ros.core.car_body import CarBodyOutput
from beam_comfort_ros.core.identification import IDENTIFIED, Identification, IdentifiedValue
from beam_comfort_ros.ros.car_body_msgs import (
    IDENTIFIED_NAMES,
    identified_fields,
    identified_from_msg,
    validation_fields,
    validation_from_msg,
)
from beam_comfort_ros.ros.diagnostics import OK, STALE, WARN, car_body_status


def _out(predicted, ident=None) -> CarBodyOutput:
    return CarBodyOutput(1_700_000_100.5, np.array([1.0, 6.5]), np.array([2.0, 1.0]),
                         np.asarray(predicted, dtype=float), np.array([2.4, 1.2]),
                         np.array([2.5, 1.3]), np.array([60, 60]), np.array([29, 29]), ident)


def _ident() -> Identification:
    vals = (IdentifiedValue(IDENTIFIED[0], 9.4, 9.3, 9.5),
            IdentifiedValue(IDENTIFIED[1], math.nan, math.nan, math.nan, "not determined"),
            IdentifiedValue(IDENTIFIED[2], 1.1, 1.09, 1.11),
            IdentifiedValue(IDENTIFIED[3], 0.07, 0.065, 0.075))
    return Identification(vals, 30, 1.1, 5, True)


def test_validation_joint_state() -> None:
    f = validation_fields(_out([2.1, 1.5]))
    assert f.names == ("x=1m", "x=6.5m") and f.position == (1.0, 6.5)
    assert f.effort == (2.0, 1.0) and f.velocity == (2.1, 1.5)
    assert (f.sec, f.nanosec) == (1_700_000_100, 500_000_000)
    msg = f.to_msg()
    assert validation_from_msg(msg) == ([1.0, 6.5], [2.0, 1.0], [2.1, 1.5])


def test_identified_joint_state_has_values_then_intervals() -> None:
    assert IDENTIFIED_NAMES[:4] == IDENTIFIED
    assert IDENTIFIED_NAMES[4] == "structure.first_bending_frequency_hz_low"
    assert IDENTIFIED_NAMES[-1] == "suspension.damping_ratio_high"
    f = identified_fields(1_700_000_100.5, _ident())
    values = identified_from_msg(f.to_msg())
    assert values[IDENTIFIED[0]] == 9.4 and values[IDENTIFIED[0] + "_high"] == 9.5
    assert math.isnan(values[IDENTIFIED[1]]) and math.isnan(values[IDENTIFIED[1] + "_low"])
    before = identified_fields(1.0, None)
    assert len(before.position) == 12 and all(math.isnan(v) for v in before.position)


def test_car_body_status_levels() -> None:
    assert car_body_status("n", None, 0.2).level == STALE
    ok = car_body_status("n", _out([2.1, 1.1], _ident()), 0.2)
    assert ok.level == OK and ok.name == "n: car body"
    values = dict(ok.values)
    assert "ratio 1.050" in values["c_I at x=1 m"]
    assert "not identifiable: not determined" in values[f"identified {IDENTIFIED[1]}"]
    assert values[f"identified {IDENTIFIED[0]}"] == "9.4 [9.3, 9.5]"
    warn = car_body_status("n", _out([2.1, 1.5]), 0.2)
    assert warn.level == WARN and "6.5 m (1.50)" in warn.message
    nothing = car_body_status("n", _out([math.nan, math.nan]), 0.2)
    assert nothing.level == WARN


def test_monitor_shows_measured_beside_predicted() -> None:
    from beam_comfort_ros.cli.monitor import MonitorState, render

    state = MonitorState()
    f = validation_fields(_out([2.1, 1.5]))
    state.validation = validation_from_msg(f.to_msg())
    state.identified = identified_from_msg(identified_fields(1.0, _ident()).to_msg())
    text = render(state)
    assert "car body (accelerometers)" in text
    row = next(line for line in text.splitlines() if line.strip().startswith("6.500"))
    assert row.split()[1:] == ["1.000", "1.500", "1.500"]
    assert "identified structure.first_bending_frequency_hz 9.4  95 % [9.3, 9.5]" in text
    assert "waiting" not in render(state).split("car body")[1].split("diagnostics")[0]
