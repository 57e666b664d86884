"""The one rule for stamps far from their stream (core/time_line.py), and that the journal-box
and speed streams both follow it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beam_comfort_ros.core import pipeline as pipeline_mod
from beam_comfort_ros.core import time_line, welch
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.time_line import (
    TIME_JUMP_S,
    Verdict,
    far_ahead,
    far_behind,
    judge_ahead,
    judge_behind,
    returns_from_ahead,
)


def test_far_is_strictly_beyond_the_threshold_and_never_for_bad_stamps() -> None:
    assert far_behind(10.0 - TIME_JUMP_S - 1e-9, 10.0)
    assert not far_behind(10.0 - TIME_JUMP_S, 10.0)
    assert far_ahead(10.0 + TIME_JUMP_S + 1e-9, 10.0)
    assert not far_ahead(10.0 + TIME_JUMP_S, 10.0)
    for bad in (math.nan, -math.inf, math.inf):
        assert not far_behind(bad, 10.0)
        assert not far_ahead(bad, 10.0)
    assert not far_ahead(50.0, math.nan)  # nothing before it
    got = far_behind(np.array([0.0, 8.5, 9.5, math.nan, -math.inf]), 10.0)
    assert got.tolist() == [True, True, False, False, False]
    assert far_ahead(np.array([12.0, 10.5]), np.array([10.0, 10.0])).tolist() == [True, False]


@pytest.mark.parametrize(("stamp", "following", "verdict"), [
    (2.0, None, Verdict.HOLD),            # the last of its batch: the next one decides
    (2.0, 2.001, Verdict.JUMP),           # behind, and the stream goes on from there
    (2.0, 10.001, Verdict.OUT_OF_PLACE),  # the next one is back on the old line
    (2.0, 2.0, Verdict.OUT_OF_PLACE),     # a run of equal bad stamps confirms nothing
    (2.0, 1.999, Verdict.OUT_OF_PLACE),   # the next one is earlier still
    (2.0, 9.5, Verdict.OUT_OF_PLACE),     # after it, but within the threshold of the line
    (2.0, math.nan, Verdict.OUT_OF_PLACE),
])
def test_judge_behind(stamp: float, following: float | None, verdict: Verdict) -> None:
    assert judge_behind(stamp, following, latest_s=10.0) is verdict


@pytest.mark.parametrize(("following", "verdict"), [
    (None, Verdict.HOLD), (50.001, Verdict.JUMP), (10.002, Verdict.OUT_OF_PLACE),
    (50.0, Verdict.OUT_OF_PLACE), (math.nan, Verdict.OUT_OF_PLACE),
])
def test_judge_ahead(following: float | None, verdict: Verdict) -> None:
    assert judge_ahead(50.0, following) is verdict


def test_returns_from_ahead() -> None:
    assert returns_from_ahead(10.0, 10.0)
    assert returns_from_ahead(10.5, 10.0)
    assert not returns_from_ahead(9.9, 10.0)
    assert not returns_from_ahead(10.0, -math.inf)  # no jump ahead since the last jump back


def test_the_streams_hold_no_threshold_of_their_own() -> None:
    for module in (welch, pipeline_mod):
        assert not hasattr(module, "TIME_JUMP_S")
    assert time_line.TIME_JUMP_S == 1.0


def _stamps(pattern: str) -> np.ndarray:
    t = np.arange(2000) / 100.0  # 20 s at 100 Hz
    if pattern == "one behind":
        t[700] -= 2.0
    elif pattern == "jump back":
        t[1200:] -= 10.0
    elif pattern == "one ahead":
        t[700] += 5.0
    elif pattern == "pause":
        t[700:] += 5.0
    elif pattern == "zeros":
        t[700:710] = 0.0
    return t


def _welch_verdict(t: np.ndarray, chunk: int) -> tuple[bool, bool]:
    w = welch.StreamingWelch(4.0, 0.5)
    for i in range(0, t.size, chunk):
        w.push(t[i:i + chunk], np.sin(t[i:i + chunk]))
    return w.restarts > 0, w.drops.get("out_of_order", 0) > 0


def _speed_verdict(t: np.ndarray, chunk: int) -> tuple[bool, bool]:
    p = pipeline_mod.ComfortPipeline(Settings())
    for i in range(0, t.size, chunk):
        p.push_speed(t[i:i + chunk], np.full(min(chunk, t.size - i), 50.0))
    d = p.drops["speed"]
    return d.get("time_jump", 0) > 0, d.get("out_of_order", 0) > 0


@pytest.mark.parametrize(("pattern", "restart", "dropped"), [
    ("one behind", False, True), ("jump back", True, False), ("one ahead", False, True),
    ("pause", False, False), ("zeros", False, True), ("clean", False, False),
])
@pytest.mark.parametrize("chunk", [1, 7, 2000])
def test_journal_box_and_speed_streams_judge_far_stamps_alike(
        pattern: str, restart: bool, dropped: bool, chunk: int) -> None:
    t = _stamps(pattern)
    assert _welch_verdict(t, chunk) == (restart, dropped)
    assert _speed_verdict(t, chunk) == (restart, dropped)


class _CountingPipeline(pipeline_mod.ComfortPipeline):
    """Stops a test at the thousandth boundary instead of hanging on 1.7e9 of them."""

    def __init__(self, settings: Settings) -> None:
        super().__init__(settings)
        self.boundaries = 0

    def _boundary(self, t_k: float) -> None:
        self.boundaries += 1
        assert self.boundaries < 1000, "walking the boundaries of a pause one by one"
        super()._boundary(t_k)


@pytest.mark.parametrize("stream", ["front", "speed"])
def test_a_stream_whose_first_stamps_are_zeros_does_not_walk_from_zero(stream: str) -> None:
    """A driver that publishes before its clock is set: the first stamps are 0, then
    ROS-epoch stamps. Taken as a pause of 1.7e9 s, the first boundary was at 1 s and every
    one of the 1.7e9 s after it was settled one by one (the node and replay hung); the
    boundaries whose window holds no segment are passed over at once."""
    from beam_comfort_ros.core.synth import synthesize

    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=1)
    clean = pipeline_mod.ComfortPipeline(Settings())
    p = _CountingPipeline(Settings())
    for pipe, zeros in ((clean, False), (p, True)):
        imu = rec.imu_stamps_s.copy()
        spd = rec.speed_stamps_s.copy()
        if zeros:
            (imu if stream == "front" else spd)[:3] = 0.0
        pipe.push_imu("front", imu, rec.front_mps2)
        pipe.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
        pipe.push_speed(spd, rec.speed_mps)
    ref = clean.pop_outputs()
    got = p.pop_outputs()
    assert p.boundaries < 100
    assert [o.stamp_s for o in got] == [o.stamp_s for o in ref] and ref


def test_speed_samples_dropped_for_their_value_do_not_move_the_time_line() -> None:
    """A NaN (or negative) speed is counted by its value; its stamp neither moves the stream
    ahead nor is judged. 0-20 s with NaN values over 10-12 s, then 11-20 s again: the
    stream without the NaN samples, in one push or one message at a time alike (the NaN
    stamps moved the time line within a push only: a new time line in one push, a return
    from a stretch ahead one message at a time)."""
    t1 = np.round(np.arange(0.0, 20.0, 0.1), 6)
    v1 = np.where((t1 >= 10) & (t1 < 12), np.nan, 50.0)
    t2 = np.round(np.arange(11.0, 20.0, 0.1), 6)
    results = []
    for with_nan in (True, False):
        keep = np.ones(t1.size, dtype=bool) if with_nan else np.isfinite(v1)
        t = np.concatenate((t1[keep], t2))
        v = np.concatenate((v1[keep], np.full(t2.size, 50.0)))
        for chunk in (t.size, 1, 7):
            p = pipeline_mod.ComfortPipeline(Settings())
            for i in range(0, t.size, chunk):
                p.push_speed(t[i:i + chunk], v[i:i + chunk])
            drops = dict(p.drops["speed"])
            assert drops.pop("nan", 0) == (20 if with_nan else 0)
            results.append((drops, p._speed_t.tolist()))
    assert all(r == results[0] for r in results)


def test_a_far_stamp_with_a_bad_value_is_counted_by_its_value() -> None:
    p = pipeline_mod.ComfortPipeline(Settings())
    p.push_speed([0.0, 0.1, 5.0, 0.2, 0.3], [50.0, 50.0, float("nan"), 50.0, 50.0])
    assert p.drops["speed"] == {"nan": 1}


def test_a_speed_sample_held_at_the_end_of_the_input_is_counted() -> None:
    p = pipeline_mod.ComfortPipeline(Settings())
    p.push_speed([0.0, 0.1, 0.2, 5.0], [50.0] * 4)  # the last one, far ahead, waits
    p.pop_outputs()
    assert p.drops["speed"] == {}
    p.pop_outputs(end_of_input=True)
    assert p.drops["speed"] == {"out_of_order": 1}
    q = pipeline_mod.ComfortPipeline(Settings())  # the samples after it have NaN values
    q.push_speed([0.0, 0.1, 0.2, 5.0, 5.1], [50.0] * 4 + [float("nan")])
    q.pop_outputs(end_of_input=True)
    assert q.drops["speed"] == {"out_of_order": 1, "nan": 1}
