"""Speed from the front/rear delay."""

from __future__ import annotations

import numpy as np
import pytest

from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.speed_estimation import estimate_delay
from beam_comfort_ros.core.synth import synthesize
from beam_comfort_ros.core.welch import StreamingWelch


def _segs(stamps, x, segment_s=4.0):
    return StreamingWelch(segment_s, 0.5).push(stamps, x)


# 500 Hz: the coarse correlation on the sample grid; 200 and 100 Hz: zero-padded 2x and 3x
@pytest.mark.parametrize("speed_mps,rate_hz", [(83.333, 500.0), (83.333, 200.0),
                                               (41.667, 200.0), (83.333, 100.0)])
def test_delay_speed_within_one_percent(speed_mps, rate_hz):
    rec = synthesize(seconds=30.0, rate_hz=rate_hz, speed_mps=speed_mps, seed=7)
    d = estimate_delay(_segs(rec.imu_stamps_s, rec.front_mps2),
                       _segs(rec.imu_stamps_s, rec.rear_mps2), 13.0)
    assert d is not None
    assert d.delay_s == pytest.approx(13.0 / speed_mps, rel=0.01)
    assert d.speed_mps == pytest.approx(speed_mps, rel=0.01)
    assert d.coherence > 0.8
    assert d.speed_std_mps < 0.01 * speed_mps


def test_rear_stream_cut_at_other_times():
    """Segment grids that start 0.3 s apart are paired and the offset is compensated."""
    rec = synthesize(seconds=30.0, rate_hz=500.0, speed_mps=83.333, seed=8)
    k = 150  # 0.3 s
    front = _segs(rec.imu_stamps_s, rec.front_mps2)
    rear = _segs(rec.imu_stamps_s[k:], rec.rear_mps2[k:])
    d = estimate_delay(front, rear, 13.0)
    assert d is not None and d.pairs > 5
    assert d.speed_mps == pytest.approx(83.333, rel=0.01)


def test_unrelated_channels_have_low_coherence():
    rng = np.random.default_rng(0)
    t = 1.7e9 + np.arange(15000) / 500.0
    d = estimate_delay(_segs(t, rng.normal(size=t.size)), _segs(t, rng.normal(size=t.size)),
                       13.0)
    assert d is not None
    assert d.coherence < 0.2


def test_no_pairs_and_bad_length():
    rec = synthesize(seconds=10.0, rate_hz=200.0, seed=1)
    assert estimate_delay(_segs(rec.imu_stamps_s, rec.front_mps2), [], 13.0) is None
    with pytest.raises(ParameterError):
        estimate_delay([], [], 0.0)


def test_speed_check_note_closed_cases():
    from beam_comfort_ros.core.speed_estimation import (
        SPEED_CHECK_PAIRS,
        SPEED_CHECK_TOLERANCE,
        speed_check_note,
    )

    n = SPEED_CHECK_PAIRS
    used = [80.0] * n
    assert speed_check_note(used, [80.0] * n, "topic", 13.0) == ""
    inside = 80.0 * (1 + 0.9 * SPEED_CHECK_TOLERANCE)
    assert speed_check_note(used, [inside] * n, "topic", 13.0) == ""
    # too few pairs with a delay speed: no check, however far off
    assert speed_check_note(used, [50.0] * (n - 1) + [float("nan")], "topic", 13.0) == ""
    note = speed_check_note(used, [50.0] * n, "topic", 13.0)
    assert "0.625 x the speed used (the speed topic)" in note and "car.length_m = 13 m" in note
    assert "speed.fixed_mps" in speed_check_note(used, [100.0] * n, "fixed", 13.0)
    # the median: one wild pair does not raise the note, nor hide it
    assert speed_check_note(used * 2, [80.0] * (2 * n - 1) + [500.0], "topic", 13.0) == ""
    assert speed_check_note(used * 2, [50.0] * (2 * n - 1) + [80.0], "topic", 13.0) != ""
    # the newest pairs decide: a speed put right (or gone wrong) shows within n pairs
    assert speed_check_note(used * 2, [50.0] * n + [80.0] * n, "topic", 13.0) == ""
    assert speed_check_note(used * 2, [80.0] * n + [50.0] * n, "topic", 13.0) != ""


@pytest.mark.parametrize(("scale", "noted"), [(1.0, False), (0.9, True), (1.08, True)])
def test_a_speed_topic_off_by_a_factor_is_noted_on_the_estimate(scale, noted):
    """A miscalibrated odometer (the speed topic off by 10 % / 8 %): the front/rear delay
    speed disagrees and every estimate with enough pairs says so; a right one is not noted
    (A_v, which goes with the speed to the power -3, is what the note warns about)."""
    from beam_comfort_ros.core.params import Settings
    from beam_comfort_ros.core.pipeline import ComfortPipeline
    from beam_comfort_ros.core.speed_estimation import SPEED_CHECK_PAIRS

    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=3)
    p = ComfortPipeline(Settings())
    p.push_imu("front", rec.imu_stamps_s, rec.front_mps2)
    p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    p.push_speed(rec.speed_stamps_s, rec.speed_mps * scale)
    outs = p.pop_outputs()
    assert len(outs) > 10
    late = [o for o in outs if o.estimate.segments >= 2 * SPEED_CHECK_PAIRS]
    assert late
    assert all(bool(o.estimate.speed_note) is noted for o in late)
    if noted:
        assert f"{1 / scale:.3g} x the speed used" in late[-1].estimate.speed_note
