"""Streaming Welch: equality with scipy, Parseval, drops, resynchronisation, rate changes."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from beam_comfort_ros.core.errors import DataError, ParameterError
from beam_comfort_ros.core.welch import StreamingWelch, estimate_period_s

FS = 200.0
T0 = 1.7e9


def _push(w: StreamingWelch, t, x, chunks):
    segs, i = [], 0
    for c in chunks:
        segs += w.push(t[i:i + c], x[i:i + c])
        i += c
    segs += w.push(t[i:], x[i:])
    return segs


def _signal(n, seed=0):
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n) / FS
    # coloured signal plus an offset like gravity
    x = ss.lfilter([1.0], [1.0, -0.7], rng.normal(size=n)) + 9.80665
    return t, x


def _scipy(x, nperseg, noverlap):
    return ss.welch(x, FS, window="hann", nperseg=nperseg, noverlap=noverlap,
                    detrend="constant")


@pytest.mark.parametrize("segment_s,overlap", [(1.0, 0.5), (1.005, 0.0), (0.8, 0.75)])
def test_equals_scipy_for_any_chunking(segment_s, overlap):
    n = 3000
    t, x = _signal(n)
    nperseg = int(round(segment_s * FS))
    noverlap = int(round(overlap * nperseg))
    f_ref, p_ref = _scipy(x, nperseg, noverlap)
    rng = np.random.default_rng(5)
    for chunks in ([n], [1] * n, list(rng.integers(1, 400, size=40))):
        w = StreamingWelch(segment_s, overlap)
        segs = _push(w, t, x, chunks)
        assert w.fs_hz == FS
        assert len(segs) == (n - nperseg) // (nperseg - noverlap) + 1
        p = np.mean([s.psd for s in segs], axis=0)
        np.testing.assert_allclose(segs[0].freq_hz, f_ref, rtol=1e-12)
        np.testing.assert_allclose(p, p_ref, rtol=1e-10, atol=0)
        assert not w.drops


def test_parseval_white_noise():
    sigma = 0.7
    n = 200 * 400
    rng = np.random.default_rng(2)
    t = T0 + np.arange(n) / FS
    x = rng.normal(0.0, sigma, n)
    w = StreamingWelch(4.0, 0.5)
    segs = w.push(t, x)
    df = FS / segs[0].nperseg
    # exact identity per segment: sum of the one-sided density = windowed mean square
    win = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(800) / 800)
    s0 = segs[0]
    xs = x[:800] - x[:800].mean()
    assert np.sum(s0.psd) * df == pytest.approx(np.sum((xs * win) ** 2) / np.sum(win ** 2),
                                                rel=1e-12)
    # statistical: the integral of the averaged PSD is the variance
    integral = np.sum(np.mean([s.psd for s in segs], axis=0)) * df
    # relative sd of one segment's windowed mean square: sqrt(2 sum w^4 / (sum w^2)^2);
    # 50 %-overlapping Hann segments: at most half of them independent
    rel_sd = np.sqrt(2 * np.sum(win ** 4) / np.sum(win ** 2) ** 2) / np.sqrt(len(segs) / 2)
    assert abs(integral / sigma ** 2 - 1) < 4 * rel_sd
    assert rel_sd < 0.02  # the tolerance is tight enough to mean something


def _clean_segments_after(t, x, start, segment_s=1.0, overlap=0.5):
    nperseg = int(round(segment_s * FS))
    hop = nperseg - int(round(overlap * nperseg))
    xs = x[start:]
    k = (xs.size - nperseg) // hop + 1
    return [ss.periodogram(xs[i * hop:i * hop + nperseg], FS, window="hann",
                           detrend="constant")[1] for i in range(k)]


def test_gap_drops_segments_and_resynchronises():
    t, x = _signal(2000)
    t = t.copy()
    t[1000:] += 0.5  # a 0.5 s gap before sample 1000
    w = StreamingWelch(1.0, 0.5)
    segs = _push(w, t, x, [7] * 300)
    assert w.drops == {"gap": 1}  # the one segment started at sample 800 (900 not started)
    after = [s for s in segs if s.start_s >= t[1000]]
    ref = _clean_segments_after(t, x, 1000)
    assert len(after) == len(ref)
    assert after[0].start_s == t[1000]
    for s, r in zip(after, ref, strict=True):
        np.testing.assert_allclose(s.psd, r, rtol=1e-10)
    before = [s for s in segs if s.end_s < t[1000]]
    assert len(before) == 9  # segments starting at 0, 100, ..., 800 -> 0..700 complete


@pytest.mark.parametrize("value,reason", [(np.nan, "nan"), (np.inf, "inf"), (-np.inf, "inf")])
def test_bad_value_drops_the_segments_holding_it(value, reason):
    t, x = _signal(2000)
    x = x.copy()
    x[1050] = value
    w = StreamingWelch(1.0, 0.5)
    segs = w.push(t, x)
    assert w.drops == {reason: 2}  # two 50 %-overlapping segments hold sample 1050
    assert len(segs) == 19 - 2
    assert all(not (s.start_s <= t[1050] <= s.end_s) for s in segs)
    assert all(np.all(np.isfinite(s.psd)) for s in segs)


def test_clipped_run_at_running_extreme():
    t, x = _signal(2000)
    x = x.copy()
    top = x.max() + 1.0
    x[1020:1030] = top  # saturated for 10 samples at a new maximum
    w = StreamingWelch(1.0, 0.5, clip_run=5)
    w.push(t, x)
    assert w.drops == {"clipped": 2}
    # the same run of equal values not at the extreme is not clipping
    y = x.copy()
    y[1020:1030] = np.median(x)
    w2 = StreamingWelch(1.0, 0.5, clip_run=5)
    w2.push(t, y)
    assert w2.drops == {}
    # a run shorter than clip_run at the extreme is kept
    z2 = _signal(2000)[1].copy()
    z2[1020:1024] = z2.max() + 1.0
    w4 = StreamingWelch(1.0, 0.5, clip_run=5)
    w4.push(t, z2)
    assert w4.drops == {}


def test_saturation_value():
    t, x = _signal(2000)
    x = x.copy()
    x[500] = 50.0
    w = StreamingWelch(1.0, 0.5, saturation_mps2=40.0)
    w.push(t, x)
    assert w.drops == {"clipped": 2}


@pytest.mark.parametrize("kind", ["duplicate", "out_of_order"])
def test_bad_stamps(kind):
    t, x = _signal(2000)
    if kind == "duplicate":
        t = np.insert(t, 1000, t[999])
    else:
        t = np.insert(t, 1000, t[990])
    x = np.insert(x, 1000, 0.0)
    w = StreamingWelch(1.0, 0.5)
    segs = _push(w, t, x, [13] * 200)
    # the segment started at 800 ended at sample 999; the one started at 900 was in progress
    assert w.drops == {kind: 1}
    assert w.samples_discarded == 1
    # resynchronised: the next segment starts at the sample after the bad one
    after = [s for s in segs if s.start_s > t[999]]
    assert after[0].start_s == t[1001]
    ref = _clean_segments_after(t, x, 1001)
    for s, r in zip(after, ref, strict=True):
        np.testing.assert_allclose(s.psd, r, rtol=1e-10)


def test_drops_independent_of_chunking():
    t, x = _signal(4000)
    t, x = t.copy(), x.copy()
    x[300] = np.nan
    x[1500:1510] = np.nanmax(x) + 2
    t[2500:] += 0.3
    t = np.insert(t, 3000, t[2990])
    x = np.insert(x, 3000, 1.0)
    results = []
    for chunks in ([t.size], [1] * t.size, [37] * 110):
        w = StreamingWelch(1.0, 0.5)
        segs = _push(w, t, x, chunks)
        results.append((dict(w.drops), [s.start_s for s in segs],
                        np.array([s.psd for s in segs])))
    for r in results[1:]:
        assert r[0] == results[0][0]
        assert r[1] == results[0][1]
        np.testing.assert_array_equal(r[2], results[0][2])
    assert set(results[0][0]) == {"nan", "clipped", "gap", "out_of_order"}


def test_rate_change_detected_and_followed():
    t1 = T0 + np.arange(2000) / 200.0
    t2 = t1[-1] + (1 + np.arange(4000)) / 400.0
    t = np.concatenate((t1, t2))
    x = np.random.default_rng(3).normal(size=t.size)
    w = StreamingWelch(1.0, 0.5)
    segs = _push(w, t, x, [50] * 120)
    assert w.rate_changes == 1
    assert w.drops.get("rate_change", 0) >= 1
    assert w.fs_hz == 400.0
    late = [s for s in segs if s.start_s > t1[-1]]
    assert late and all(s.fs_hz == 400.0 and s.nperseg == 400 for s in late)
    # no segment mixes the two rates
    for s in segs:
        assert s.end_s - s.start_s == pytest.approx((s.nperseg - 1) / s.fs_hz, rel=1e-6)


def test_rate_halving_is_not_an_endless_gap():
    t1 = T0 + np.arange(1000) / 200.0
    t2 = t1[-1] + (1 + np.arange(1000)) / 100.0
    t = np.concatenate((t1, t2))
    w = StreamingWelch(1.0, 0.5)
    segs = w.push(t, np.random.default_rng(4).normal(size=t.size))
    assert w.fs_hz == 100.0
    assert w.drops.get("gap", 0) <= 10
    assert any(s.fs_hz == 100.0 for s in segs)


def _by_chunks(t, x, size):
    w = StreamingWelch(1.0, 0.5)
    segs = _push(w, t, x, [size] * (t.size // size))
    return w, [(s.start_s, s.fs_hz, s.psd.tobytes()) for s in segs]


@pytest.mark.parametrize(("new_hz", "dropped"), [(100.0, 1), (120.0, 1), (400.0, 2)])
def test_rate_change_counted_once_whatever_the_chunking(new_hz, dropped):
    """One rate change (a drop below 2/3 first looks like a gap per sample): the same
    segments, rate and drop counts for every chunking, and no one-sample ``gap`` drops.
    The rate is taken from the first samples, also when the first chunk holds both rates."""
    t1 = T0 + np.arange(1000) / 200.0
    t2 = t1[-1] + (1 + np.arange(1000)) / new_hz
    t = np.concatenate((t1, t2))
    x = np.random.default_rng(4).normal(size=t.size)
    runs = [_by_chunks(t, x, size) for size in (1, 7, 50, 333, t.size)]
    w0, segs0 = runs[0]
    assert w0.rate_changes == 1 and w0.fs_hz == new_hz
    # its drops: the segment in progress at the change (1 s segments, 0.5 s hop, started at
    # 4.5 s), and for the rise, noticed some samples later, the one started at the change
    assert w0.drops == {"rate_change": dropped}, w0.drops
    assert {fs for _, fs, _ in segs0} == {200.0, new_hz}
    for w, segs in runs[1:]:
        assert (w.drops, w.rate_changes, w.fs_hz) == (w0.drops, 1, new_hz)
        assert segs == segs0


def test_gaps_without_a_rate_change_stay_gaps():
    """Three single missing samples in a row, then the old rate again: gaps, no rate change.
    The first drops the segment in progress (started at 4.5 s); of the one-sample runs the
    next two break, the first starts a hop after it and counts, the second a sample later
    (the same data) does not: 2 in all."""
    t = T0 + np.arange(2000) / 200.0
    keep = np.ones(t.size, bool)
    keep[[1000, 1002, 1004]] = False
    t = t[keep]
    x = np.random.default_rng(5).normal(size=t.size)
    for size in (1, 50, t.size):
        w, _ = _by_chunks(t, x, size)
        assert w.drops == {"gap": 2} and w.rate_changes == 0 and w.fs_hz == 200.0


def test_rate_from_the_first_samples_when_they_hold_no_spacing():
    """The first 32 stamps all equal: they are dropped (one ``bad_stamp``) and the rate is
    taken from the next 32, in one push as sample by sample."""
    t = np.concatenate((np.full(32, T0), T0 + 1.0 + np.arange(3000) / 200.0))
    x = np.random.default_rng(6).normal(size=t.size)
    results = [_by_chunks(t, x, size) for size in (1, 40, t.size)]
    for w, segs in results:
        assert w.fs_hz == 200.0 and w.drops == {"bad_stamp": 1} and w.samples_discarded == 32
        assert segs == results[0][1] and segs


def test_memory_bounded_by_window():
    t, x = _signal(20000)
    w = StreamingWelch(1.0, 0.5)
    for i in range(0, 20000, 250):
        w.push(t[i:i + 250], x[i:i + 250])
        assert w._run.t.size < w.nperseg + 250


def test_bad_arguments():
    with pytest.raises(DataError):
        StreamingWelch(1.0, 0.5).push(np.arange(3.0), np.arange(4.0))
    with pytest.raises(ParameterError):
        StreamingWelch(0.0, 0.5)
    with pytest.raises(ParameterError):
        StreamingWelch(1.0, 1.0)


def test_period_estimate_robust_and_snapped():
    d = np.full(31, 1 / 500.0)
    d[5] = 0.3  # a gap
    assert estimate_period_s(d) == 1 / 500.0
    assert estimate_period_s(np.full(31, 1 / 512.37)) == pytest.approx(1 / 512.37, rel=1e-12)


def test_time_jump_back_restarts_the_stream():
    t, x = _signal(2000)
    t2 = np.concatenate((t, t[:1500]))  # played again from the start
    x2 = np.concatenate((x, x[:1500]))
    w = StreamingWelch(1.0, 0.5)
    segs = _push(w, t2, x2, [64] * 60)
    assert w.restarts == 1
    assert w.drops == {"time_jump": 1}
    first = [s for s in segs[:19]]
    again = segs[19:]
    assert len(again) == 14
    for a, b in zip(first, again, strict=False):
        assert a.start_s == b.start_s
        np.testing.assert_array_equal(a.psd, b.psd)
    assert w.fs_hz == FS


def test_one_stamp_far_behind_is_out_of_place_not_a_new_time_line():
    """A single stamp 2 s behind, followed by the stream going on: an out_of_order sample
    (the segment in progress dropped), not a restart; the same wherever the chunks end,
    the odd sample last of a chunk included (the next chunk decides)."""
    t, x = _signal(2000)
    near = t.copy()
    near[700] -= 0.5  # behind, within TIME_JUMP_S: an ordinary out-of-order sample
    ordinary = StreamingWelch(1.0, 0.5)
    ref = _push(ordinary, near, x, [2000])
    t = t.copy()
    t[700] -= 2.0
    whole = StreamingWelch(1.0, 0.5)
    assert [g.start_s for g in _push(whole, t, x, [2000])] == [g.start_s for g in ref]
    assert whole.restarts == 0 and whole.drops == ordinary.drops == {"out_of_order": 1}
    assert whole.samples_discarded == 1
    for chunks in ([700, 1, 1299], [701, 1299], [64] * 40, [1] * 2000):
        w = StreamingWelch(1.0, 0.5)
        segs = _push(w, t, x, chunks)
        assert w.restarts == 0 and w.drops == whole.drops, chunks
        assert [g.start_s for g in segs] == [g.start_s for g in ref], chunks
    # two stamps behind in a row: a new time line
    t[701] -= 2.0
    w = StreamingWelch(1.0, 0.5)
    _push(w, t, x, [701, 1299])
    assert w.restarts == 1 and w.drops.get("time_jump") == 1


def test_a_value_beyond_any_accelerometer_drops_only_its_segments():
    """A corrupt sample (1e6 m/s^2, 1e160, beyond PLAUSIBLE_MPS2) is dropped like a NaN:
    the segments holding it, counted as out_of_range; the other segments are those of the
    clean signal, and it does not move the running extremes of the clipping rule."""
    from beam_comfort_ros.core.welch import PLAUSIBLE_MPS2

    t, x = _signal(2000)
    clean = _push(StreamingWelch(1.0, 0.5), t, x, [2000])
    for spike in (1e6, -1e160, 2 * PLAUSIBLE_MPS2):
        bad = x.copy()
        bad[700] = spike
        w = StreamingWelch(1.0, 0.5)
        segs = _push(w, t, bad, [333] * 6)
        assert w.drops == {"out_of_range": 2} and w.samples_flagged == {"out_of_range": 1}
        kept = {g.start_s: g for g in segs}
        for g in clean:
            if g.start_s in kept:
                np.testing.assert_array_equal(kept[g.start_s].psd, g.psd)
        assert len(kept) == len(clean) - 2
        # a run of equal values at the signal's own extreme is still clipping after it
        tail = bad.copy()
        tail[1500:1510] = x.max() + 1.0
        w = StreamingWelch(1.0, 0.5)
        _push(w, t, tail, [2000])
        assert w.drops.get("clipped", 0) >= 1
    # a value within the limit is data
    ok = x.copy()
    ok[700] = 0.5 * PLAUSIBLE_MPS2
    w = StreamingWelch(1.0, 0.5)
    _push(w, t, ok, [2000])
    assert "out_of_range" not in w.drops


def test_finite_median_is_np_median() -> None:
    """The period estimate's median (no ``numpy.ma`` import) gives np.median's value bit for bit,
    odd and even counts, ties included."""
    from beam_comfort_ros.core.welch import _finite_median

    rng = np.random.default_rng(5)
    for i in range(500):
        d = rng.random(int(rng.integers(1, 40))) * [1e-3, 1.0, 1e9][i % 3]
        if i % 2:
            d = np.round(d, 2)
        assert _finite_median(d) == float(np.median(d))
