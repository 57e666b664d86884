"""Diagnostics evaluation (no DDS): each concern's level follows its condition, and the
DiagnosticArray conversion keeps levels, names, hardware id and values."""

from __future__ import annotations

import dataclasses

import pytest

from beam_comfort_ros.core.weighting import comfort_class
from beam_comfort_ros.ros import diagnostics as d


def chan(channel: str, silent_s: float | None, drops: dict[str, int] | None = None,
         received: int = 100) -> d.ChannelActivity:
    return d.ChannelActivity(channel=channel, topic=f"/{channel}", received=received,
                             received_in_period=received, silent_s=silent_s, rate_hz=500.0,
                             drops_in_period=drops or {}, drops_total=drops or {})


def test_inputs_levels() -> None:
    never = [chan("front", None, received=0), chan("rear", None, received=0)]
    assert d.inputs_status("n", never, 2.0).level == d.STALE
    both_silent = [chan("front", 5.0), chan("rear", 5.0)]
    assert d.inputs_status("n", both_silent, 2.0).level == d.ERROR
    one_silent = d.inputs_status("n", [chan("front", 0.1), chan("rear", 3.0)], 2.0)
    assert one_silent.level == d.ERROR and "rear" in one_silent.message
    one_never = d.inputs_status("n", [chan("front", 0.1), chan("rear", None, received=0)], 2.0)
    assert one_never.level == d.ERROR and "rear" in one_never.message
    dropped = d.inputs_status("n", [chan("front", 0.1, {"gap": 2}), chan("rear", 0.1),
                                    chan("speed", 0.1, {"nan": 1})], 2.0)
    assert dropped.level == d.WARN
    assert "front gap: 2" in dropped.message and "speed nan: 1" in dropped.message
    # A box not heard yet is not an error while the other has only just started.
    starting = dataclasses.replace(chan("front", 0.1), streaming_for_s=0.5)
    late = d.inputs_status("n", [starting, chan("rear", None, received=0)], 2.0)
    assert late.level == d.OK
    streaming = dataclasses.replace(chan("front", 0.1), streaming_for_s=3.0)
    missing = d.inputs_status("n", [streaming, chan("rear", None, received=0)], 2.0)
    assert missing.level == d.ERROR and "rear" in missing.message
    ok = d.inputs_status("n", [chan("front", 0.1), chan("rear", 0.1)], 2.0)
    assert ok.level == d.OK and ok.name == "n: inputs"


def speed(speed_mps: float | None, age_s: float | None, source: str = "topic",
          active: bool = True) -> d.SpeedSnapshot:
    return d.SpeedSnapshot(source, speed_mps, age_s, 5.0, active)


@pytest.mark.parametrize(("snap", "level"), [
    (speed(None, None, active=False), d.STALE),
    (speed(None, None), d.ERROR),
    (speed(50.0, 0.1), d.OK),
    (speed(50.0, 3.0), d.WARN),
    (speed(50.0, 30.0), d.ERROR),
    (speed(2.0, 0.1), d.WARN),
    (speed(200.0, 0.1), d.OK),
    (speed(250.0, 0.1), d.WARN),
    (speed(83.3, None, source="fixed"), d.OK),
    (speed(None, None, source="delay"), d.WARN),
])
def test_speed_levels(snap: d.SpeedSnapshot, level: int) -> None:
    assert d.speed_status("n", snap, stale_s=2.0, lost_s=10.0).level == level


def test_speed_disagreeing_with_the_delay_speed_warns() -> None:
    note = "speed check: the front/rear delay speed is 1.67 x the speed topic's"
    for source in ("topic", "fixed"):
        snap = d.SpeedSnapshot(source, 50.0, 0.1 if source == "topic" else None, 5.0, True,
                               check_note=note)
        got = d.speed_status("n", snap, stale_s=2.0, lost_s=10.0)
        assert got.level == d.WARN and got.message == note
    lost = d.SpeedSnapshot("topic", 50.0, 30.0, 5.0, True, check_note=note)
    assert d.speed_status("n", lost, stale_s=2.0, lost_s=10.0).level == d.ERROR


def fit(a_v: float | None, segments: int, residual: float | None = 0.1) -> d.FitSnapshot:
    return d.FitSnapshot(a_v, None if a_v is None else (0.8 * a_v, 1.2 * a_v), segments, 29,
                         residual, dof=4.0 * segments)


def test_fit_levels() -> None:
    assert d.fit_status("n", fit(None, 0), inputs_active=False).level == d.STALE
    assert d.fit_status("n", fit(None, 0), inputs_active=True).level == d.WARN
    few = d.fit_status("n", fit(6e-7, 3))
    assert few.level == d.WARN and "too few segments" in few.message
    poor = d.fit_status("n", fit(6e-7, 29, residual=2.0))
    assert poor.level == d.WARN and "poor" in poor.message
    good = d.fit_status("n", fit(6e-7, 29))
    assert good.level == d.OK and "6e-07" in good.message
    assert ("A_v 95 % interval", "[4.8e-07, 7.2e-07] m rad") in good.values
    shape = dict(shape_best="power_law", ore_misfit=0.12, shape_residuals={"ore": 0.16},
                 sigma_d1_mm=1.2, sigma_d2_mm=float("nan"), notes=("25-70 m not covered",))
    base = fit(6e-7, 29)
    bad = d.fit_status("n", d.FitSnapshot(**{**base.__dict__, **shape}))
    assert bad.level == d.WARN and "ORE shape does not fit" in bad.message
    vals = dict(bad.values)
    assert vals["best shape fit"] == "power_law" and vals["sigma D2 25-70 m"] == "not covered"
    assert vals["note"] == "25-70 m not covered" and vals["sigma D1 3-25 m"] == "1.200 mm"
    small = d.fit_status("n", d.FitSnapshot(**{**base.__dict__, **shape, "ore_misfit": 0.02}))
    assert small.level == d.OK


def test_comfort_values_carry_en12299_classes() -> None:
    positions = (0.0, 6.5, 13.0)
    ci = (1.2, 2.0, 4.8)
    report = d.comfort_status("n", d.ComfortSnapshot(10.0, positions, ci, ci))
    assert report.level == d.OK
    for x, c in zip(positions, ci, strict=True):
        value = dict(report.values)[f"c_I at x={x:g} m"]
        assert comfort_class(c) in value
    assert "4.80" in report.message and "13 m" in report.message
    differ = d.comfort_status("n", d.ComfortSnapshot(10.0, positions, ci, (1.2, 3.5, 4.8)))
    assert differ.level == d.WARN and "6.5 m" in differ.message
    assert d.comfort_status("n", d.ComfortSnapshot(None, (), (), ())).level == d.STALE


def test_diagnostic_array_round_trip() -> None:
    from builtin_interfaces.msg import Time

    reports = [d.StatusReport("n: inputs", d.WARN, "dropped", (("front drops", "gap: 1"),)),
               d.StatusReport("n: fit", d.STALE, "no estimate yet")]
    array = d.to_diagnostic_array(reports, Time(sec=12, nanosec=5), "/ns/beam_comfort")
    assert array.header.stamp.sec == 12
    assert [s.hardware_id for s in array.status] == ["/ns/beam_comfort"] * 2
    assert [d.from_diagnostic_status(s) for s in array.status] == reports
