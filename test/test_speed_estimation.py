"""Speed from the front/rear delay."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.params import MAX_SPEED_MPS
from beam_comfort_ros.core.speed_estimation import (
    PAIR_MIN_PHASE_CONSISTENCY,
    DelayEstimate,
    chance_consistency,
    estimate_delay,
    trusted_speed,
)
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


def test_chance_consistency_closed_form_and_unrelated_pairs():
    """``sqrt(ln(N / 0.01) / N)``; unrelated white channels pass it in about 1 % of pairs (at
    most a few of 400), over the bins of 4 s, 1 s and 0.25 s segments."""
    assert chance_consistency(117) == pytest.approx(math.sqrt(math.log(11700) / 117))
    assert chance_consistency(117) < PAIR_MIN_PHASE_CONSISTENCY < chance_consistency(29)
    assert chance_consistency(7) > 0.95 and chance_consistency(0) == math.inf
    rng = np.random.default_rng(5)
    for segment_s in (4.0, 1.0, 0.25):
        t = 1.7e9 + np.arange(int(400 * segment_s * 200)) / 200.0
        front = _segs(t, rng.normal(size=t.size), segment_s)[::2]  # not overlapping
        rear = _segs(t, rng.normal(size=t.size), segment_s)[::2]
        passed = sum(np.isfinite(trusted_speed(estimate_delay([f], [r], 13.0),
                                               PAIR_MIN_PHASE_CONSISTENCY))
                     for f, r in zip(front, rear, strict=True))
        assert passed <= 0.03 * len(front), (segment_s, passed, len(front))


def test_trusted_speed_rules():
    good = DelayEstimate(0.156, 83.3, 0.9, 1e-4, 0.05, 1, 0.9, max_delay_s=2.0, bins=117)
    assert trusted_speed(good, PAIR_MIN_PHASE_CONSISTENCY) == 83.3
    assert trusted_speed(None) != trusted_speed(None)  # NaN
    for bad in (replace(good, speed_mps=MAX_SPEED_MPS * 1.01),  # a few samples of delay
                replace(good, speed_mps=math.inf, delay_s=0.0),
                replace(good, delay_s=2.0),  # refined out of the lags searched
                replace(good, phase_consistency=0.3),
                replace(good, bins=7, phase_consistency=0.93)):  # any delay fits 7 bins
        assert math.isnan(trusted_speed(bad, PAIR_MIN_PHASE_CONSISTENCY)), bad
    # a window's estimate: no phase test
    assert trusted_speed(replace(good, phase_consistency=0.1)) == 83.3


def test_short_segments_give_no_delay_speed_rather_than_a_wrong_one():
    """At 300 km/h with 13 m between the boxes the delay is 0.156 s: 0.25 s segments cannot
    measure it (their lags reach 0.125 s) and their 7 bins fit any delay; replay with
    speed.source = delay has no output and says why, instead of speeds of thousands of m/s.
    With 2 s segments the speeds stay within 3 %."""
    from beam_comfort_ros.core.params import Settings
    from beam_comfort_ros.core.pipeline import ComfortPipeline

    rec = synthesize(seconds=40.0, rate_hz=500.0, speed_mps=83.333, seed=11)
    for segment_s, want in ((0.25, False), (2.0, True)):
        settings = Settings().replace({"estimation.segment_s": segment_s,
                                       "estimation.window_s": 20.0,
                                       "speed.source": "delay"})
        pipe = ComfortPipeline(settings)
        pipe.push("front", rec.imu_stamps_s, rec.front_mps2)
        pipe.push("rear", rec.imu_stamps_s, rec.rear_mps2)
        outs = pipe.pop_outputs(end_of_input=True)
        if want:
            speeds = np.array([o.estimate.speed_mps for o in outs])
            assert speeds.size > 10 and np.all(np.abs(speeds / 83.333 - 1) < 0.03), speeds
        else:
            assert not outs
            assert "no delay that can be used" in str(pipe.status().reason)


@pytest.mark.parametrize("source", ["delay", "topic"])
def test_a_new_car_length_takes_every_pair_speed_from_the_next_output(source):
    """``car.length_m`` 13 -> 10 m mid-run (a parameter set live): every delay speed after it
    is 10 / delay, none is kept from before (delay source: the speed used is 64.1 m/s at once,
    no transient; topic source: the speed check's ratio is that of 10 m at once)."""
    from beam_comfort_ros.core.params import Settings
    from beam_comfort_ros.core.pipeline import ComfortPipeline

    rec = synthesize(seconds=60.0, rate_hz=200.0, speed_mps=83.333, seed=12)
    settings = Settings().replace({"estimation.window_s": 20.0, "speed.source": source})
    pipe = ComfortPipeline(settings)
    t, n = rec.imu_stamps_s, rec.imu_stamps_s.size // 2
    ts, vs = rec.speed_stamps_s, rec.speed_mps
    ns = int(np.searchsorted(ts, t[n]))
    pipe.push("front", t[:n], rec.front_mps2[:n])
    pipe.push("rear", t[:n], rec.rear_mps2[:n])
    pipe.push_speed(ts[:ns], vs[:ns])
    before = pipe.pop_outputs()
    pipe.apply_settings(settings.replace({"car.length_m": 10.0}))
    pipe.push("front", t[n:], rec.front_mps2[n:])
    pipe.push("rear", t[n:], rec.rear_mps2[n:])
    pipe.push_speed(ts[ns:], vs[ns:])
    after = pipe.pop_outputs(end_of_input=True)
    assert before and len(after) > 10
    if source == "delay":
        speeds = np.array([o.estimate.speed_mps for o in after])
        assert np.all(np.abs(speeds / (83.333 * 10 / 13) - 1) < 0.03), speeds
    else:
        notes = [o.estimate.speed_note for o in after]
        assert all("is 0.769 x the speed used" in note for note in notes), notes


def test_a_short_window_still_checks_the_speed():
    """window_s = 10 s holds 4 front/rear pairs of 4 s segments (5 needed before): a speed
    topic 40 % off is still noted, over the pairs the window holds."""
    from beam_comfort_ros.core.params import Settings
    from beam_comfort_ros.core.pipeline import ComfortPipeline

    rec = synthesize(seconds=40.0, rate_hz=200.0, speed_mps=83.333, seed=14)
    pipe = ComfortPipeline(Settings().replace({"estimation.window_s": 10.0,
                                               "speed.source": "fixed",
                                               "speed.fixed_mps": 60.0}))
    pipe.push("front", rec.imu_stamps_s, rec.front_mps2)
    pipe.push("rear", rec.imu_stamps_s, rec.rear_mps2)
    outs = pipe.pop_outputs(end_of_input=True)
    late = [o.estimate.speed_note for o in outs if o.estimate.segments >= 8]
    assert late and all("median over the newest 4 front/rear pairs" in n for n in late), late
