"""The settle rule (core/readiness.py), the stream registry (core/streams.py) and the stamp
conversion (core/stamps.py), on their own."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beam_comfort_ros.core import readiness, stamps
from beam_comfort_ros.core import streams as reg
from beam_comfort_ros.core.errors import DataError, ParameterError
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.pipeline import ComfortPipeline
from beam_comfort_ros.core.readiness import GRACE_S, LAG_S, Reach
from beam_comfort_ros.core.streams import Role
from beam_comfort_ros.core.synth import synthesize

S, A, IGN = Role.SETTLES, Role.AWAITED, Role.IGNORED


def _due(next_k: int, period: float, *reaches: Reach) -> list[tuple[int, float, tuple]]:
    return list(readiness.due_boundaries(next_k, period, reaches))


def test_boundary_after_counts_a_stamp_on_a_boundary_as_on_it() -> None:
    assert readiness.boundary_after(10.0, 1.0) == 11
    assert readiness.boundary_after(10.999, 1.0) == 11
    assert readiness.boundary_after(11.0 - 1e-12, 1.0) == 12  # within 1e-9 period
    assert readiness.boundary_after(0.3, 0.1) == 4  # 0.3 / 0.1 = 2.9999999999999996


def test_a_boundary_waits_for_every_awaited_stream() -> None:
    got = _due(11, 1.0, Reach("front", 14.0, S), Reach("rear", 13.2, S),
               Reach("speed", 12.25, A))
    assert [(k, t, m) for k, t, m in got] == [(11, 11.0, ()), (12, 12.0, ())]
    # an ignored stream holds nothing back
    got = _due(11, 1.0, Reach("front", 15.5, S), Reach("rear", 14.0, S),
               Reach("speed", -math.inf, IGN))
    assert [k for k, _, _ in got] == [11, 12, 13, 14]


def test_a_settling_stream_far_ahead_settles_without_the_others() -> None:
    front = 20.0
    got = _due(11, 1.0, Reach("front", front, S), Reach("rear", 12.0, S),
               Reach("speed", 30.0, A))
    # boundaries up to the rear's reach with everyone, then by the grace time without it
    assert [k for k, _, m in got if not m] == [11, 12]
    late = [(k, m) for k, _, m in got if m]
    assert late == [(k, ("rear",)) for k in range(13, 18)]
    assert all(front - GRACE_S > t for _, t, m in got if m)


def test_an_awaited_stream_ahead_settles_nothing() -> None:
    got = _due(11, 1.0, Reach("front", 12.0, S), Reach("rear", 12.0, S),
               Reach("speed", 500.0, A))
    assert [k for k, _, _ in got] == [11, 12]


def test_nothing_before_a_settling_stream_has_data() -> None:
    assert _due(1, 1.0, Reach("front", -math.inf, S), Reach("rear", -math.inf, S),
                Reach("speed", 100.0, A)) == []


def test_wake_stamp_is_the_first_boundary_past_both_boxes() -> None:
    reaches = [Reach("front", 12.4, S), Reach("rear", 11.7, S), Reach("speed", 99.0, A)]
    assert readiness.wake_stamp_ns(0.5, reaches) == 12_000_000_000
    assert readiness.wake_stamp_ns(0.5, [Reach("front", 12.4, S),
                                         Reach("rear", -math.inf, S)]) is None


def test_offline_hold_back() -> None:
    reaches = [Reach("front", 0, S), Reach("rear", 0, S), Reach("speed", 0, A)]
    heads = {"front": 20.0, "rear": 20.0 - LAG_S - 0.5, "speed": 20.0}
    assert not readiness.may_settle_offline(heads, reaches, {"rear"})
    assert readiness.may_settle_offline(heads, reaches, set())  # the rear has ended
    heads["rear"] = 20.0 - LAG_S
    assert readiness.may_settle_offline(heads, reaches, {"front", "rear", "speed"})
    # an ignored stream with data to come holds nothing back
    ignored = [Reach("front", 0, S), Reach("rear", 0, S), Reach("speed", 0, IGN)]
    assert readiness.may_settle_offline({"front": 20.0, "rear": 20.0}, ignored, {"speed"})


def test_pipeline_holds_back_while_a_stream_with_data_to_come_lags() -> None:
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=2)
    p = ComfortPipeline(Settings().replace({"estimation.window_s": 12.0}))
    p.push("front", rec.imu_stamps_s, rec.front_mps2)
    p.push("speed", rec.speed_stamps_s, rec.speed_mps)
    half = rec.imu_stamps_s.size // 2
    p.push("rear", rec.imu_stamps_s[:half], rec.rear_mps2[:half])
    assert p.pop_outputs(more_to_come={"rear"}) == []
    assert p.settled_without == {}
    p.push("rear", rec.imu_stamps_s[half:], rec.rear_mps2[half:])
    outs = p.pop_outputs(more_to_come=set())
    assert len(outs) >= 20 and p.settled_without == {} and p.settle_note() is None
    assert p.wake_stamp_ns() == round((outs[-1].stamp_s + 1.0) * 1e9)


def test_end_of_input_settles_what_both_boxes_reached_without_the_awaited() -> None:
    reaches = (Reach("front", 14.0, S), Reach("rear", 13.2, S), Reach("speed", 11.25, A),
               Reach("car_body/imu_0", -math.inf, A), Reach("fix", -math.inf, IGN))
    # while data may come: only the grace rule (14 - GRACE_S > t_k)
    assert [(k, m) for k, _, m in _due(11, 1.0, *reaches)] == [
        (11, ("car_body/imu_0",))]
    got = list(readiness.due_boundaries(11, 1.0, reaches, end_of_input=True))
    assert [(k, m) for k, _, m in got] == [
        (11, ("car_body/imu_0",)), (12, ("speed", "car_body/imu_0")),
        (13, ("speed", "car_body/imu_0"))]
    # a boundary one box has not reached stays unsettled; nothing before the boxes have data
    assert [k for k, _, _ in readiness.due_boundaries(11, 1.0, reaches[:2], end_of_input=True)
            ] == [11, 12, 13]
    assert list(readiness.due_boundaries(1, 1.0, (Reach("front", -math.inf, S),
                                                  Reach("speed", 50.0, A)),
                                         end_of_input=True)) == []


def test_pipeline_at_end_of_input_settles_without_an_absent_car_body_stream() -> None:
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=2)
    base = Settings().replace({"estimation.window_s": 12.0})

    def run(settings: Settings) -> tuple[ComfortPipeline, list, list]:
        p = ComfortPipeline(settings)
        p.push("front", rec.imu_stamps_s, rec.front_mps2)
        p.push("rear", rec.imu_stamps_s, rec.rear_mps2)
        p.push("speed", rec.speed_stamps_s, rec.speed_mps)
        return p, p.pop_outputs(), p.pop_outputs(end_of_input=True)

    _, plain, plain_end = run(base)
    assert plain and plain_end == []  # every stream reached the last boundaries already
    p, live, end = run(base.replace({"car_body.positions_m": [6.5]}))
    # live (no end of input): the boundaries within GRACE_S of the boxes' end wait
    assert len(live) == len(plain) - round(GRACE_S / base.publish_period_s)
    assert [o.stamp_s for o in live + end] == [o.stamp_s for o in plain]
    assert [o.estimate.a_v_m_rad for o in live + end] == [
        o.estimate.a_v_m_rad for o in plain]
    assert list(p.settled_without) == ["car_body/imu_0"]  # every boundary, with output or not
    assert p.settled_without["car_body/imu_0"] >= len(plain)
    with pytest.raises(ParameterError, match="end_of_input"):
        p.pop_outputs({"front"}, end_of_input=True)


def test_registry_refuses_a_second_stream_of_a_name_or_topic() -> None:
    r = reg.StreamRegistry()
    box = reg.stream("front")
    r.register(box)
    with pytest.raises(ParameterError, match="front"):
        r.register(box)
    with pytest.raises(ParameterError, match="registered already"):
        r.register(reg.StreamSpec(**{**vars(box), "name": "other"}))
    with pytest.raises(ParameterError, match="channel='nope'"):
        r.stream("nope")


def test_package_registry_is_the_contract() -> None:
    body = [f"car_body/imu_{i}" for i in range(reg.MAX_CAR_BODY_CHANNELS)]
    assert [s.name for s in reg.streams()] == ["front", "rear", "speed", *body, "fix"]
    assert [s.topic for s in reg.streams()] == ["journal_box/front/imu",
                                                "journal_box/rear/imu", "speed", *body, "fix"]
    topic, fixed = Settings(), Settings().replace({"speed.source": "fixed"})
    n_body = reg.MAX_CAR_BODY_CHANNELS
    assert [s.role(topic) for s in reg.streams()] == [S, S, A] + [IGN] * n_body + [IGN]
    assert [s.role(fixed) for s in reg.streams()] == [S, S, IGN] + [IGN] * n_body + [IGN]
    # car-body channels: awaited (outputs wait for them) up to car_body.positions_m, and
    # only those are subscribed to / read
    two = Settings().replace({"car_body.positions_m": [1.0, 6.5]})
    assert [s.role(two) for s in reg.streams()][3:6] == [A, A, IGN]
    assert [s.name for s in reg.active_streams(two)] == ["front", "rear", "speed", *body[:2],
                                                          "fix"]
    assert [s.name for s in reg.active_streams(topic)] == ["front", "rear", "speed", "fix"]


def test_fix_stream_is_registered_and_ignored_by_the_readiness_rule() -> None:
    fix = reg.stream("fix")
    assert (fix.kind, fix.topic, fix.bag_topic, fix.msgtype) == (
        "fix", "fix", "/fix", "sensor_msgs/msg/NavSatFix")
    assert fix.drop_unit is reg.DropUnit.SAMPLES and not fix.required
    assert fix.listed_when_absent is False
    assert all(s.listed_when_absent for s in reg.streams() if s.name != "fix")
    for settings in (Settings(), Settings().replace({"speed.source": "delay"})):
        assert fix.role(settings) is IGN
    # pushed through the registry: fixes neither settle a boundary nor hold one back
    p = ComfortPipeline(Settings().replace({"speed.source": "fixed"}))
    t = 100.0 + np.arange(0, 12.0, 1 / 200)
    rng = np.random.default_rng(4)
    for box in ("front", "rear"):
        p.push(box, t, 9.81 + rng.normal(0, 0.3, t.size))
    fix_t = np.arange(100.0, 140.0)  # runs 28 s ahead of the boxes
    rows = np.column_stack((52.0 + 1e-4 * np.arange(fix_t.size), np.full(fix_t.size, 10.0),
                            np.ones(fix_t.size)))
    rows[3, 2] = 0.0  # a no-fix status: dropped and counted
    p.push("fix", fix_t, rows)
    assert p.drops["fix"] == {"invalid_fix": 1} and p.fix_drops == 1
    outs = p.pop_outputs(more_to_come={"fix"})
    assert outs and outs[-1].stamp_s <= t[-1] and "fix" not in p.settled_without
    assert outs[-1].lat_deg == pytest.approx(52.0 + 1e-4 * (outs[-1].stamp_s - 100.0))
    with pytest.raises(DataError, match="latitude, longitude, valid"):
        p.push("fix", fix_t, rows[:, :2])


def test_drain_takes_every_buffer_before_returning() -> None:
    taken: list[str] = []
    buffers = {"speed": [3], "rear": [2], "front": [1]}

    def taker(name: str):
        def take() -> list[int]:
            taken.append(name)
            return buffers[name]
        return take

    out = reg.drain({n: taker(n) for n in buffers})
    assert taken == ["front", "rear", "speed"] and list(out) == taken
    assert out == {"front": [1], "rear": [2], "speed": [3]}


def test_merge_counts() -> None:
    assert reg.merge_counts({"gap": 1}, {"nan": np.int64(2), "gap": 3}) == {"gap": 4, "nan": 2}
    assert type(reg.merge_counts({"gap": np.int64(2)})["gap"]) is int


def test_seconds_of_a_stamp_equals_seconds_of_its_nanoseconds() -> None:
    rng = np.random.default_rng(1)
    ns = rng.integers(0, 2**62, 2000, dtype=np.int64)
    arr = stamps.seconds(ns)
    one = np.array([stamps.seconds(int(x)) for x in ns])
    pairs = np.array([stamps.seconds_of(*divmod(int(x), stamps.NS_PER_S)) for x in ns])
    assert arr.tobytes() == one.tobytes() == pairs.tobytes()
    # what sec + nanosec * 1e-9 would give is not always the same double
    sums = np.array([float(s) + n * 1e-9 for s, n in (divmod(int(x), 10**9) for x in ns)])
    assert np.any(sums != arr)


@pytest.mark.parametrize("period", [1.0, 0.5, 0.2, 3.0])
def test_boundary_at_or_after_and_after(period: float) -> None:
    """Closed forms: the first boundary at or after t is ceil(t / p), the first after it
    floor(t / p) + 1; a stamp a hair past a boundary (float rounding) counts as on it."""
    from beam_comfort_ros.core.readiness import boundary_after, boundary_at_or_after

    for k in range(-3, 50):
        on = k * period
        assert boundary_at_or_after(on, period) == k
        assert boundary_at_or_after(on * (1 + 1e-13) + 1e-13, period) == k
        assert boundary_after(on, period) == k + 1
        assert boundary_at_or_after(on + 0.5 * period, period) == k + 1
        assert boundary_after(on + 0.5 * period, period) == k + 1
