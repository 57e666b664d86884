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
