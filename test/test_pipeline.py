"""ComfortPipeline: determinism, comfort from fit and measured PSD, settings, speed sources,
drops and status."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from beam_comfort_ros.core.errors import DataError, ParameterError
from beam_comfort_ros.core.model import CarBodyModel
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.pipeline import (
    ComfortOutput,
    ComfortPipeline,
    PipelineStatus,
    TrackEstimate,
)
from beam_comfort_ros.core.synth import synthesize

FAST = {"estimation.window_s": 20.0}


def _feed(p: ComfortPipeline, rec, speed=True):
    p.push_imu("front", rec.imu_stamps_s, rec.front_mps2)
    p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    if speed:
        p.push_speed(rec.speed_stamps_s, rec.speed_mps)
    return p.pop_outputs()


def _feed_interleaved(p: ComfortPipeline, rec, seed=0):
    rng = np.random.default_rng(seed)
    outs: list[ComfortOutput] = []
    n = rec.imu_stamps_s.size
    i = j = 0
    while i < n:
        c = int(rng.integers(1, 150))
        order = ["front", "rear"] if rng.random() < 0.5 else ["rear", "front"]
        for ch in order:
            x = rec.front_mps2 if ch == "front" else rec.rear_mps2
            p.push_imu(ch, rec.imu_stamps_s[i:i + c], x[i:i + c])
            outs += p.pop_outputs()
        t_end = rec.imu_stamps_s[min(i + c, n) - 1]
        k = int(np.searchsorted(rec.speed_stamps_s, t_end + rng.uniform(-0.5, 0.5)))
        if k > j:
            p.push_speed(rec.speed_stamps_s[j:k], rec.speed_mps[j:k])
            j = k
        outs += p.pop_outputs()
        i += c
    p.push_speed(rec.speed_stamps_s[j:], rec.speed_mps[j:])
    return outs + p.pop_outputs()


def test_outputs_independent_of_chunking_and_interleaving():
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=1)
    s = Settings().replace(FAST)
    big = _feed(ComfortPipeline(s), rec)
    small = _feed_interleaved(ComfortPipeline(s), rec)
    assert len(big) > 10
    assert [o.stamp_s for o in big] == [o.stamp_s for o in small]
    for a, b in zip(big, small, strict=True):
        ea, eb = a.estimate, b.estimate
        assert ea.a_v_m_rad == eb.a_v_m_rad
        assert ea.a_v_ci95 == eb.a_v_ci95
        assert ea.dof == eb.dof and ea.segments == eb.segments
        assert ea.speed_mps == eb.speed_mps
        np.testing.assert_array_equal(ea.spatial_psd, eb.spatial_psd)
        np.testing.assert_array_equal(a.comfort_index, b.comfort_index)
        np.testing.assert_array_equal(a.comfort_index_measured_psd,
                                      b.comfort_index_measured_psd)


def test_boundaries_settled_without_a_lagging_stream_are_counted():
    """A box held back by more than GRACE_S: the boundaries the others settle without it are
    counted per stream (and the outputs differ from the like-for-like run); none otherwise."""
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=1)
    s = Settings().replace(FAST)
    like = ComfortPipeline(s)
    outs_like = _feed_interleaved(like, rec)
    assert like.settled_without == {}
    late = ComfortPipeline(s)
    half = rec.imu_stamps_s.size // 2
    late.push_imu("front", rec.imu_stamps_s, rec.front_mps2)
    late.push_imu("rear", rec.imu_stamps_s[:half], rec.rear_mps2[:half])
    late.push_speed(rec.speed_stamps_s, rec.speed_mps)
    outs = late.pop_outputs()  # rear stops before 20 s: boundaries 20 to 37 s settle without it
    late.push_imu("rear", rec.imu_stamps_s[half:], rec.rear_mps2[half:])
    outs += late.pop_outputs()
    assert set(late.settled_without) == {"rear"}
    assert late.settled_without["rear"] == 37 - 20 + 1
    assert [o.stamp_s for o in outs] == [o.stamp_s for o in outs_like]
    assert any(a.estimate.segments != b.estimate.segments
               for a, b in zip(outs, outs_like, strict=True))


def test_speed_running_ahead_does_not_settle_boundaries():
    """After a backlog the 10 Hz speed topic is seconds ahead of the 200 Hz boxes: that alone
    settles nothing, and the outputs are those of the like-for-like run."""
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=1)
    s = Settings().replace(FAST)
    outs_like = _feed_interleaved(ComfortPipeline(s), rec)
    ahead = ComfortPipeline(s)
    ahead.push_speed(rec.speed_stamps_s, rec.speed_mps)  # all 40 s of speed first
    outs = []
    for lo in range(0, rec.imu_stamps_s.size, 400):  # then the boxes, 2 s at a time
        for ch, x in (("front", rec.front_mps2), ("rear", rec.rear_mps2)):
            ahead.push_imu(ch, rec.imu_stamps_s[lo:lo + 400], x[lo:lo + 400])
        outs += ahead.pop_outputs()
        boxes_reached_s = rec.imu_stamps_s[min(lo + 400, rec.imu_stamps_s.size) - 1]
        assert not outs or outs[-1].stamp_s <= boxes_reached_s
    assert ahead.settled_without == {}
    assert [o.stamp_s for o in outs] == [o.stamp_s for o in outs_like]
    for a, b in zip(outs, outs_like, strict=True):
        assert a.estimate.a_v_m_rad == b.estimate.a_v_m_rad
        np.testing.assert_array_equal(a.comfort_index, b.comfort_index)


def test_output_fields_and_stamps():
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=2)
    s = Settings().replace(FAST)
    outs = _feed(ComfortPipeline(s), rec)
    stamps = [o.stamp_s for o in outs]
    assert all(abs(t - round(t)) < 1e-6 for t in stamps)  # multiples of 1 s
    assert np.all(np.diff(stamps) == pytest.approx(1.0))
    o = outs[-1]
    e = o.estimate
    assert isinstance(e, TrackEstimate)
    assert e.stamp_s == o.stamp_s
    lo, hi = e.a_v_ci95
    assert lo < e.a_v_m_rad < hi
    assert e.speed_source == "topic"
    assert e.speed_mps == pytest.approx(83.333, rel=1e-9)
    assert e.delay_speed_mps == pytest.approx(83.333, rel=0.01)
    assert 0.8 < e.delay_coherence <= 1.0
    np.testing.assert_array_equal(o.positions_m, s.comfort.positions_m)
    # comfort from the ORE fit equals the model's ORE comfort at that A_v
    model = CarBodyModel(s.car, s.suspension, s.structure, s.comfort.positions_m)
    ref = model.comfort_index_ore(round(e.speed_mps, 2), e.a_v_m_rad)
    np.testing.assert_allclose(o.comfort_index, ref.comfort_index, rtol=1e-12)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.stamp_s = 0.0  # type: ignore[misc]


@pytest.mark.parametrize("seed", [0, 1])
def test_measured_psd_comfort_matches_ore_fit_on_an_ore_track(seed):
    rec = synthesize(seconds=1210.0, rate_hz=100.0, seed=seed)
    s = Settings().replace({"estimation.window_s": 1200.0, "publish_period_s": 60.0})
    o = _feed(ComfortPipeline(s), rec)[-1]
    np.testing.assert_allclose(o.comfort_index_measured_psd, o.comfort_index, rtol=0.02)


def test_measured_psd_comfort_departs_on_a_periodic_feature():
    """Same long window as the ORE test above (where the two agree within 2 %): a 10.4 m
    wavelength at 300 km/h (8 Hz, the first bending mode) is seen by the measured PSD only."""
    rec = synthesize(seconds=1210.0, rate_hz=100.0, seed=0, feature_wavelength_m=83.333 / 8,
                     feature_amplitude_m=0.3e-3)
    s = Settings().replace({"estimation.window_s": 1200.0, "publish_period_s": 60.0})
    o = _feed(ComfortPipeline(s), rec)[-1]
    ratio = o.comfort_index_measured_psd / o.comfort_index
    assert np.max(ratio) > 1.10
    # the line stands out of the measured spectrum at Omega = 2 pi / wavelength
    e = o.estimate
    i = int(np.argmin(np.abs(np.log(e.omega_rad_m / (2 * np.pi * 8 / 83.333)))))
    assert e.spatial_psd[i] / e.spatial_psd_function(e.omega_rad_m[i:i + 1])[0] > 1.4


def test_apply_settings_loss_factor_keeps_estimate_changes_comfort():
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=3)
    half = rec.imu_stamps_s < rec.imu_stamps_s[0] + 30.0
    s = Settings().replace(FAST)
    p = ComfortPipeline(s)
    sp = rec.speed_stamps_s < rec.imu_stamps_s[0] + 30.0
    p.push_imu("front", rec.imu_stamps_s[half], rec.front_mps2[half])
    p.push_imu("rear", rec.imu_stamps_s[half], rec.rear_mps2[half])
    p.push_speed(rec.speed_stamps_s[sp], rec.speed_mps[sp])
    before = p.pop_outputs()[-1]
    kept = p.status().segments_in_window
    p.apply_settings(s.replace({"structure.loss_factor": 0.2}))
    rest = ~half
    p.push_imu("front", rec.imu_stamps_s[rest], rec.front_mps2[rest])
    p.push_imu("rear", rec.imu_stamps_s[rest], rec.rear_mps2[rest])
    p.push_speed(rec.speed_stamps_s[~sp], rec.speed_mps[~sp])
    after = p.pop_outputs()
    ref_outs = {o.stamp_s: o for o in _feed(ComfortPipeline(s), rec)}
    first = after[0]
    assert first.stamp_s == before.stamp_s + 1.0
    assert kept > 0
    r = ref_outs[first.stamp_s]
    # the track estimate is the one the old settings give: segments were kept
    assert first.estimate.a_v_m_rad == r.estimate.a_v_m_rad
    assert first.estimate.segments == r.estimate.segments
    # the comfort is not: the car changed
    assert np.max(np.abs(first.comfort_index / r.comfort_index - 1)) > 0.01


def test_window_change_reevaluates_from_kept_segments():
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=4)
    s = Settings().replace(FAST)
    p = ComfortPipeline(s)
    cut = rec.imu_stamps_s < rec.imu_stamps_s[0] + 35.0
    p.push_imu("front", rec.imu_stamps_s[cut], rec.front_mps2[cut])
    p.push_imu("rear", rec.imu_stamps_s[cut], rec.rear_mps2[cut])
    sp = rec.speed_stamps_s < rec.imu_stamps_s[0] + 35.0
    p.push_speed(rec.speed_stamps_s[sp], rec.speed_mps[sp])
    n_before = p.pop_outputs()[-1].estimate.segments
    p.apply_settings(s.replace({"estimation.window_s": 10.0, "estimation.band_hz": [2, 20]}))
    p.push_imu("front", rec.imu_stamps_s[~cut][:200], rec.front_mps2[~cut][:200])
    p.push_imu("rear", rec.imu_stamps_s[~cut][:200], rec.rear_mps2[~cut][:200])
    p.push_speed(rec.speed_stamps_s[~sp], rec.speed_mps[~sp])
    out = p.pop_outputs()[0]
    assert out.estimate.segments < n_before
    assert out.estimate.segments >= 6
    om = out.estimate.omega_rad_m
    assert om.max() <= 2 * np.pi * 20 / 83.333 * 1.1


def test_segment_change_restarts_streams():
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=5)
    s = Settings().replace(FAST)
    p = ComfortPipeline(s)
    _feed(p, rec)
    assert p.status().segments_in_window > 0
    p.apply_settings(s.replace({"estimation.segment_s": 2.0}))
    assert p.status().channels["front"].segments == 0
    more = synthesize(seconds=30.0, rate_hz=200.0, seed=5, start_stamp_s=rec.imu_stamps_s[-1]
                      + 0.005)
    outs = _feed(p, more)
    assert outs and outs[-1].estimate.segments > 0


def test_fixed_and_delay_speed_sources():
    rec = synthesize(seconds=30.0, rate_hz=500.0, speed_mps=70.0, seed=6)
    fixed = _feed(ComfortPipeline(Settings().replace(
        {**FAST, "speed.source": "fixed", "speed.fixed_mps": 70.0})), rec, speed=False)
    assert fixed and fixed[-1].estimate.speed_mps == 70.0
    assert fixed[-1].estimate.speed_source == "fixed"
    delay = _feed(ComfortPipeline(Settings().replace({**FAST, "speed.source": "delay"})),
                  rec, speed=False)
    assert delay and delay[-1].estimate.speed_source == "delay"
    assert delay[-1].estimate.speed_mps == pytest.approx(70.0, rel=0.01)
    assert delay[-1].estimate.a_v_m_rad == pytest.approx(fixed[-1].estimate.a_v_m_rad,
                                                         rel=0.05)


def test_stale_speed_stops_outputs_and_says_why():
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=7)
    s = Settings().replace(FAST)
    p = ComfortPipeline(s)
    early = rec.speed_stamps_s < rec.speed_stamps_s[0] + 25.0
    p.push_speed(rec.speed_stamps_s[early], rec.speed_mps[early])
    p.push_imu("front", rec.imu_stamps_s, rec.front_mps2)
    p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    outs = p.pop_outputs()
    last_speed = rec.speed_stamps_s[early][-1]
    assert outs and max(o.stamp_s for o in outs) <= last_speed + 2.0
    st = p.status()
    assert st.estimate is None and "stale" in st.reason
    assert st.speed.age_s == pytest.approx(rec.imu_stamps_s[-1] - last_speed)
    assert p.drops["front"].get("no_speed", 0) > 0


def test_no_speed_at_all_and_no_data():
    p = ComfortPipeline(Settings().replace(FAST))
    assert p.pop_outputs() == []
    assert p.status().reason
    rec = synthesize(seconds=15.0, rate_hz=200.0, seed=8)
    assert _feed(p, rec, speed=False) == []
    assert "no speed" in p.status().reason


def test_low_speed_and_bad_speed_samples_are_counted():
    rec = synthesize(seconds=30.0, rate_hz=200.0, speed_mps=3.0, seed=9)
    p = ComfortPipeline(Settings().replace(FAST))
    p.push_speed([rec.speed_stamps_s[0] - 0.05, rec.speed_stamps_s[0] - 0.04,
                  rec.speed_stamps_s[0] - 0.03], [np.nan, -1.0, np.inf])
    assert _feed(p, rec) == []
    p.push_speed([rec.speed_stamps_s[-1], rec.speed_stamps_s[-1] - 0.5], [3.0, 3.0])
    drops = p.drops
    assert set(drops) == {"front", "rear", "speed", "fix"} and drops["fix"] == {}
    assert drops["front"]["low_speed"] > 0 and drops["rear"]["low_speed"] > 0
    assert drops["speed"] == {"nan": 1, "negative": 1, "inf": 1, "duplicate": 1,
                              "out_of_order": 1}
    assert "min_speed" in p.status().reason


def test_imu_drops_reach_the_pipeline():
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=10)
    x = rec.front_mps2.copy()
    x[3000] = np.nan
    p = ComfortPipeline(Settings().replace(FAST))
    p.push_imu("front", rec.imu_stamps_s, x)
    p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    p.push_speed(rec.speed_stamps_s, rec.speed_mps)
    outs = p.pop_outputs()
    assert outs
    assert p.drops["front"] == {"nan": 2}
    assert p.drops["rear"] == {}


def test_status_snapshot():
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=11)
    p = ComfortPipeline(Settings().replace(FAST))
    _feed(p, rec)
    st = p.status(now_s=rec.imu_stamps_s[-1] + 1.0)
    assert isinstance(st, PipelineStatus)
    ch = st.channels["front"]
    assert ch.sample_rate_hz == 200.0
    assert ch.last_stamp_s == rec.imu_stamps_s[-1]
    assert ch.samples_used == rec.imu_stamps_s.size
    assert st.speed.source == "topic"
    assert st.speed.value_mps == pytest.approx(83.333)
    assert st.speed.age_s == pytest.approx(rec.imu_stamps_s[-1] + 1.0 - rec.speed_stamps_s[-1])
    assert st.estimate is not None and st.reason is None
    assert st.segments_in_window == st.estimate.segments
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.reason = "x"  # type: ignore[misc]


def test_bad_calls():
    p = ComfortPipeline(Settings())
    with pytest.raises(ParameterError):
        p.push_imu("middle", [0.0], [1.0])
    with pytest.raises(DataError):
        p.push_speed([0.0, 1.0], [1.0])
    with pytest.raises(ParameterError):
        ComfortPipeline({"car.length_m": 13})  # type: ignore[arg-type]


def test_one_stamp_far_behind_loses_nothing_else():
    """One journal-box or speed stamp 2-5 s behind (a glitch of one sample) is an
    out_of_order drop of that stream: the other streams and the outputs go on."""
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=12)
    ref = _feed_interleaved(ComfortPipeline(Settings().replace(FAST)), rec, seed=1)
    imu = rec.imu_stamps_s.copy()
    imu[2000] -= 2.0
    spd = rec.speed_stamps_s.copy()
    spd[100] -= 5.0
    bad = type(rec)(**{**rec.__dict__, "imu_stamps_s": imu, "speed_stamps_s": spd})
    p = ComfortPipeline(Settings().replace(FAST))
    p.push_imu("front", bad.imu_stamps_s, bad.front_mps2)
    p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    p.push_speed(bad.speed_stamps_s, bad.speed_mps)
    got = p.pop_outputs()
    drops = p.drops
    assert "time_jump" not in drops["front"] and "time_jump" not in drops["rear"]
    assert drops["front"]["out_of_order"] >= 1 and drops["speed"] == {"out_of_order": 1}
    assert len(got) >= len(ref) - 2 and got[-1].stamp_s == ref[-1].stamp_s


def test_stamps_jumping_back_restart_the_estimation():
    """A recording played twice (stamps jump back): the second pass gives the first pass's
    outputs again, and the jump is counted."""
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=12)
    p = ComfortPipeline(Settings().replace(FAST))
    first = _feed_interleaved(p, rec, seed=1)
    second = _feed_interleaved(p, rec, seed=2)
    assert first and len(second) == len(first)
    for a, b in zip(first, second, strict=True):
        assert a.stamp_s == b.stamp_s
        assert a.estimate.a_v_m_rad == b.estimate.a_v_m_rad
        np.testing.assert_array_equal(a.comfort_index, b.comfort_index)
    drops = p.drops
    assert drops["front"]["time_jump"] >= 1 and drops["rear"]["time_jump"] >= 1
    assert drops["speed"]["time_jump"] == 1


def _outputs(rec, settings):
    p = ComfortPipeline(settings)
    p.push_speed(rec.speed_stamps_s, rec.speed_mps)
    p.push_imu("front", rec.imu_stamps_s, rec.front_mps2)
    p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    return p, p.pop_outputs()


def test_delay_speed_follows_a_braking_train_segment_by_segment():
    """speed.source = delay while braking 300 -> 150 km/h: each segment takes its own
    front/rear pair's delay speed, so A_v follows the speed topic's (one window speed for
    every segment read 45 % low and a speed twice the train's at the end), and the speed at
    the stamp the train's."""
    t = np.array([0.0, 10.0, 55.0, 70.0])
    v = np.array([83.33, 83.33, 41.67, 41.67])
    rec = synthesize(seconds=70.0, rate_hz=200.0, seed=21, speed_profile=(t, v))
    _, topic = _outputs(rec, Settings().replace({"estimation.window_s": 30.0}))
    _, delay = _outputs(rec, Settings().replace({"estimation.window_s": 30.0,
                                                 "speed.source": "delay"}))
    assert len(delay) == len(topic) > 50
    for a, b in zip(topic, delay, strict=True):
        assert a.stamp_s == b.stamp_s
        assert b.estimate.a_v_m_rad == pytest.approx(a.estimate.a_v_m_rad, rel=0.03)
        truth = float(np.interp(b.stamp_s - rec.imu_stamps_s[0], t, v))
        assert b.estimate.speed_mps == pytest.approx(truth, rel=0.05)
    braking = [b for b in delay if 20.0 < b.stamp_s - rec.imu_stamps_s[0] < 53.0]
    assert braking and all(abs(b.estimate.speed_mps / float(np.interp(
        b.stamp_s - rec.imu_stamps_s[0], t, v)) - 1) < 0.015 for b in braking)


def test_delay_speed_gives_no_output_where_there_is_no_delay_to_measure():
    """A stop, and a speed below 2 l / T (6.5 m/s with 4 s segments): no front/rear pair's
    phase follows a delay, so no output says a speed there (one window speed published the
    stop at 40 m/s, and 5.5 m/s as 7.9 m/s with A_v a third of the truth)."""
    t = np.array([0.0, 20.0, 30.0, 50.0, 60.0, 90.0])
    v = np.array([40.0, 40.0, 0.0, 0.0, 40.0, 40.0])
    rec = synthesize(seconds=90.0, rate_hz=200.0, seed=22, speed_profile=(t, v))
    p, outs = _outputs(rec, Settings().replace({"estimation.window_s": 20.0,
                                                "speed.source": "delay"}))
    t0 = rec.imu_stamps_s[0]
    assert outs and not [o for o in outs if 32.0 < o.stamp_s - t0 < 50.0]
    for o in outs:
        assert o.estimate.speed_mps > 5.0
        assert 0.85 < o.estimate.a_v_m_rad / 6e-7 < 1.2
    slow = synthesize(seconds=40.0, rate_hz=200.0, seed=23, speed_mps=5.5)
    p, outs = _outputs(slow, Settings().replace({"speed.source": "delay"}))
    assert outs == [] and "2 l / T = 6.5 m/s" in (p.status().reason or "")


def test_a_low_sample_rate_clips_the_headline_and_sigma_band_as_the_a_v_fit():
    """50 Hz journal boxes: the A_v fit uses 1-20 Hz (0.4 x the rate), and so must the
    headline's spectrum, the delay and sigma_D1. The headline used the bins up to 25 Hz,
    where the recording holds only noise: 24 % low at 3.25 m with its interval off the
    truth at 6 of 9 positions, and sigma_D1 published where 3 m (27.8 Hz at 300 km/h) is
    beyond the band."""
    from beam_comfort_ros.core.model import CarBodyModel
    from beam_comfort_ros.core.spectra import OreSpectrum

    s = Settings()
    model = CarBodyModel(s.car, s.suspension, s.structure, s.comfort.positions_m, 30.0)
    rec = synthesize(seconds=80.0, rate_hz=50.0, seed=1)
    _, outs = _outputs(rec, s)
    last = outs[-1]
    truth = np.asarray(model.comfort_index(last.estimate.speed_mps,
                                           OreSpectrum()).comfort_index)
    lo, hi = (np.asarray(b) for b in last.comfort_index_ci95)
    np.testing.assert_allclose(last.comfort_index, truth, rtol=0.04)
    assert np.all((lo <= truth) & (truth <= hi))
    assert math.isnan(last.sigma_d1_mm)
    assert any("20 Hz" in n for n in last.along.quality.notes)


@pytest.mark.parametrize("stream", ["front", "speed"])
@pytest.mark.parametrize(("first", "count", "how"), [
    (0.40, 1, 1e7),     # one stamp ~4 months ahead (the node looped over every boundary)
    (0.40, 1, 3.0),     # one stamp 3 s ahead (a jump back after it restarted the time line)
    (0.40, 0.05, 3.0),  # 5 % of the stream 3 s ahead (stamp nanoseconds overflowed)
    (0.40, 0.05, 0.0),  # stamps of 0 s (epoch 0: boundaries from 1970 on)
])
@pytest.mark.parametrize("one_stream_after_another", [False, True])
def test_a_stretch_of_bad_stamps_loses_only_itself(stream, first, count, how,
                                                   one_stream_after_another):
    """Bad stamps in one stream, ahead of it or at 0 s, then good ones again: that stream
    drops the stretch, every other stream and the outputs go on (before: all outputs lost,
    or the node looping over 1e7 boundaries), in whatever order the streams arrive."""
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=24)
    ref = _outputs(rec, Settings().replace(FAST))[1]
    t = {"front": rec.imu_stamps_s.copy(), "speed": rec.speed_stamps_s.copy()}[stream]
    a = int(first * t.size)
    b = a + max(1, int(count * t.size)) if count < 1 else a + int(count)
    t[a:b] = t[a:b] + how if how else 0.0
    p = ComfortPipeline(Settings().replace(FAST))
    front = t if stream == "front" else rec.imu_stamps_s
    speed = t if stream == "speed" else rec.speed_stamps_s
    if one_stream_after_another:
        p.push_imu("front", front, rec.front_mps2)
        p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
        p.push_speed(speed, rec.speed_mps)
        outs = p.pop_outputs()
    else:
        outs = []
        n = rec.imu_stamps_s.size
        for i in range(0, n, 200):
            s0, s1 = rec.imu_stamps_s[i], rec.imu_stamps_s[min(i + 199, n - 1)]
            k = (rec.speed_stamps_s >= s0) & (rec.speed_stamps_s <= s1)
            p.push_speed(speed[k], rec.speed_mps[k])
            p.push_imu("front", front[i:i + 200], rec.front_mps2[i:i + 200])
            p.push_imu("rear", rec.imu_stamps_s[i:i + 200], rec.rear_mps2[i:i + 200])
            outs += p.pop_outputs()
    assert len(outs) >= len(ref) - 8, (len(outs), len(ref), p.drops)
    assert outs[-1].stamp_s == ref[-1].stamp_s
    assert all(o.stamp_s >= ref[0].stamp_s for o in outs)
    assert "time_jump" not in p.drops["rear"]


@pytest.mark.parametrize("bad", [300.0, 1e30])
def test_speed_samples_no_train_reaches_are_dropped_one_by_one(bad):
    """2 s of speed at 300 m/s or 1e30 m/s (above MAX_SPEED_MPS): dropped and counted as
    high_speed like NaN or negative samples. Kept, they were the speed at the stamp (1e30:
    c_I 0 'very comfortable'; 300: 356 m/s, then 15 m/s by the trend, A_v halved) and the
    distance (2e30 m to the end)."""
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=25)
    v = rec.speed_mps.copy()
    k = (rec.speed_stamps_s - rec.speed_stamps_s[0] > 12.0) & (
        rec.speed_stamps_s - rec.speed_stamps_s[0] <= 14.0)
    v[k] = bad
    clean = _outputs(rec, Settings().replace(FAST))[1]
    p, outs = _outputs(dataclasses.replace(rec, speed_mps=v), Settings().replace(FAST))
    assert p.drops["speed"] == {"high_speed": int(k.sum())}
    assert len(outs) == len(clean)
    for a, b in zip(clean, outs, strict=True):
        assert b.estimate.speed_mps == pytest.approx(a.estimate.speed_mps, rel=0.02)
        assert b.estimate.a_v_m_rad == pytest.approx(a.estimate.a_v_m_rad, rel=0.05)
        assert b.distance_m == pytest.approx(a.distance_m, rel=0.01)


def test_after_a_jump_back_the_old_time_lines_output_is_not_current():
    """A recording played again into a running pipeline: once the stamps jump back, the
    status has no last output until the new time line gives one (the node's comfort
    diagnostic read the first pass's c_I during the second pass's window fill)."""
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=12)
    p = ComfortPipeline(Settings().replace(FAST))
    assert _feed_interleaved(p, rec, seed=1)
    assert p.status().last_output_stamp_s is not None
    n = 400  # 2 s of the second pass: no output yet
    p.push_imu("front", rec.imu_stamps_s[:n], rec.front_mps2[:n])
    p.push_imu("rear", rec.imu_stamps_s[:n], rec.rear_mps2[:n])
    assert p.pop_outputs() == []
    status = p.status()
    assert status.last_output_stamp_s is None and status.estimate is None


def _push_with_a_glitch(p: ComfortPipeline, rec, stream: str, batch_s: float,
                        at_s: float = 30.0) -> list[ComfortOutput]:
    """Feed ``rec`` in batches of ``batch_s`` (front, rear, speed), with ``stream``'s stamps
    5 s behind for 0.1 s at ``at_s`` (two speed samples), then right again."""
    t, ts = rec.imu_stamps_s, rec.speed_stamps_s
    t0 = float(t[0])
    outs: list[ComfortOutput] = []
    for a in np.arange(0.0, float(t[-1] - t0) + batch_s, batch_s):
        i, j = np.searchsorted(t, [t0 + a, t0 + a + batch_s])
        k, m = np.searchsorted(ts, [t0 + a, t0 + a + batch_s])
        front_t, speed_t, speed_v = t[i:j].copy(), ts[k:m].copy(), rec.speed_mps[k:m]
        g = int(np.searchsorted(front_t, t0 + at_s))
        h = int(np.searchsorted(speed_t, t0 + at_s))
        if stream == "front" and g < front_t.size and front_t[g] < t0 + at_s + 0.005:
            front_t[g:g + 20] -= 5.0
        if stream == "speed" and h < speed_t.size and speed_t[h] < t0 + at_s + 0.05:
            speed_t = np.concatenate((speed_t[:h], speed_t[h:h + 1] - 5.0,
                                      speed_t[h:h + 1] - 4.95, speed_t[h:]))
            speed_v = np.concatenate((speed_v[:h], speed_v[h:h + 1], speed_v[h:h + 1],
                                      speed_v[h:]))
        p.push_imu("front", front_t, rec.front_mps2[i:j])
        p.push_imu("rear", t[i:j], rec.rear_mps2[i:j])
        p.push_speed(speed_t, speed_v)
        outs += p.pop_outputs()
    return outs + p.pop_outputs(end_of_input=True)


@pytest.mark.parametrize("batch_s", [0.5, 16.0])  # the node's pushes; replay's batches
@pytest.mark.parametrize("stream", ["front", "speed"])
def test_a_short_stretch_of_one_stream_stamped_behind_does_not_stop_the_estimate(
        stream: str, batch_s: float):
    """One stream's stamps read 5 s behind for 0.1 s at 30 s (a glitch; or old messages sent
    again), then right again. The stretch starts a time line (a jump back confirmed by its
    next stamp), but once the stream is back where the others are, they carry on with it:
    the outputs resume within a window (they used to stop for good, every later sample of
    the other streams dropped as ``time_jump``)."""
    rec = synthesize(seconds=80.0, rate_hz=200.0, seed=21)
    p = ComfortPipeline(Settings().replace(FAST))
    outs = _push_with_a_glitch(p, rec, stream, batch_s)
    t0 = float(rec.imu_stamps_s[0])
    late = [o for o in outs if o.stamp_s > t0 + 30.0 + 20.0 + 5.0]
    assert len(late) >= 20, [o.stamp_s - t0 for o in outs[-5:]]
    drops = p.drops
    for c in (c for c in ("front", "rear") if c != stream):
        # the segments of one batch at the jump, not every one after it
        assert drops[c].get("time_jump", 0) <= 2 + 2 * batch_s, drops
    if stream != "speed":
        assert drops["speed"].get("time_jump", 0) <= 10 * (1 + batch_s), drops


@pytest.mark.parametrize("batch_s", [0.5, 16.0])
def test_old_messages_of_one_stream_sent_again_do_not_stop_the_estimate(batch_s: float):
    """At 30 s the front box sends its first 30 s again (a driver's buffer flushed), then goes
    on: its line runs through them up to the present, where the rear box and the speed are,
    and they carry on with it: outputs resume within a window."""
    rec = synthesize(seconds=80.0, rate_hz=200.0, seed=23)
    p = ComfortPipeline(Settings().replace(FAST))
    t, ts = rec.imu_stamps_s, rec.speed_stamps_s
    t0 = float(t[0])
    n30 = int(np.searchsorted(t, t0 + 30.0))
    outs: list[ComfortOutput] = []
    for a in np.arange(0.0, 80.0, batch_s):
        i, j = np.searchsorted(t, [t0 + a, t0 + a + batch_s])
        k, m = np.searchsorted(ts, [t0 + a, t0 + a + batch_s])
        front_t, front_x = t[i:j], rec.front_mps2[i:j]
        if i <= n30 < j:  # the old messages, then this batch's
            front_t = np.concatenate((t[:n30], t[n30:j]))
            front_x = np.concatenate((rec.front_mps2[:n30], rec.front_mps2[n30:j]))
        p.push_imu("front", front_t, front_x)
        p.push_imu("rear", t[i:j], rec.rear_mps2[i:j])
        p.push_speed(ts[k:m], rec.speed_mps[k:m])
        outs += p.pop_outputs()
    outs += p.pop_outputs(end_of_input=True)
    late = [o for o in outs if o.stamp_s > t0 + 30.0 + 20.0 + 5.0]
    assert len(late) >= 20, [o.stamp_s - t0 for o in outs[-5:]]


def test_a_recording_played_again_is_not_joined_by_a_stream_that_did_not_jump():
    """A true jump back (all of the front box's stamps 24 s back from 40 s on, the rear box and
    the speed going on): the line the front box starts stays 24 s behind them and never
    reaches their stamps, so they stay out of it (their data are of another pass over the
    track) as before."""
    rec = synthesize(seconds=80.0, rate_hz=200.0, seed=22)
    p = ComfortPipeline(Settings().replace(FAST))
    t, ts = rec.imu_stamps_s, rec.speed_stamps_s
    t0 = float(t[0])
    front_t = t.copy()
    front_t[t >= t0 + 40.0] -= 24.0
    for a in np.arange(0.0, 80.0, 16.0):
        i, j = np.searchsorted(t, [t0 + a, t0 + a + 16.0])
        k, m = np.searchsorted(ts, [t0 + a, t0 + a + 16.0])
        p.push_imu("front", front_t[i:j], rec.front_mps2[i:j])
        p.push_imu("rear", t[i:j], rec.rear_mps2[i:j])
        p.push_speed(ts[k:m], rec.speed_mps[k:m])
        p.pop_outputs()
    p.pop_outputs(end_of_input=True)
    assert p.drops["rear"]["time_jump"] >= 15 and p.drops["speed"]["time_jump"] >= 300


def test_a_speed_topic_whose_every_sample_is_dropped_is_not_called_silent():
    """Speeds above 200 m/s are all dropped (high_speed): the reason says that they came and
    why they were dropped, not "no speed received"."""
    rec = synthesize(seconds=20.0, rate_hz=200.0, seed=3)
    p = ComfortPipeline(Settings().replace(FAST))
    p.push_imu("front", rec.imu_stamps_s, rec.front_mps2)
    p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    p.push_speed(rec.speed_stamps_s, np.full(rec.speed_stamps_s.size, 250.0))
    assert p.pop_outputs(end_of_input=True) == []
    reason = str(p.status().reason)
    assert reason.startswith(f"no usable speed: {rec.speed_stamps_s.size} samples received"), \
        reason
    assert f"{rec.speed_stamps_s.size} high_speed" in reason
    q = ComfortPipeline(Settings().replace(FAST))
    q.push_imu("front", rec.imu_stamps_s, rec.front_mps2)
    q.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    q.pop_outputs(end_of_input=True)
    assert q.status().reason == "no speed received on the speed topic"


def test_a_speed_topic_of_nans_is_said_without_the_speed_limit():
    rec = synthesize(seconds=20.0, rate_hz=200.0, seed=3)
    p = ComfortPipeline(Settings().replace(FAST))
    p.push_imu("front", rec.imu_stamps_s, rec.front_mps2)
    p.push_imu("rear", rec.imu_stamps_s, rec.rear_mps2)
    p.push_speed(rec.speed_stamps_s, np.full(rec.speed_stamps_s.size, np.nan))
    p.pop_outputs(end_of_input=True)
    reason = str(p.status().reason)
    assert f"every one dropped ({rec.speed_stamps_s.size} nan)" in reason, reason
