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
