"""Faults fed straight into the ComfortPipeline (no ROS): nothing raises, no output rests on a
segment holding bad data, every fault is counted under its reason, the estimate recovers
within one window, and the outputs do not depend on how the faulty streams are chunked.

The cases are those of the node's fault table (:mod:`fault_cases`); the closed-form checks
below pin the drop counts of single bad samples to the Welch segment grid.
"""

from __future__ import annotations

import math

import fault_cases as fc
import numpy as np
import pytest
from conftest import outputs_equal

from beam_comfort_ros.core.errors import DataError
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.pipeline import ComfortPipeline


@pytest.mark.parametrize("case", fc.CASES, ids=[c.name for c in fc.CASES])
def test_fault_case_in_pipeline(case: fc.FaultCase) -> None:
    obs = fc.run_pipeline_case(case)
    verdict = fc.check(obs, node_level=False)
    assert verdict.ok, verdict.failures
    if case.pipeline_drop is not None:
        channel, reason = case.pipeline_drop
        assert obs.drops.get(channel, {}).get(reason, 0) > 0, obs.drops


def _outputs(case: fc.FaultCase, tick_s: float) -> list:
    """Outputs of ``case`` pushed in ``tick_s`` chunks (stream by stream per tick)."""
    streams = case.streams()
    pipe = ComfortPipeline(Settings().replace(dict(fc.COMMON_SETTINGS + case.settings)))
    out = []
    edges = np.arange(0.0, case.t_end_s + tick_s, tick_s)
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        for k in ("front", "rear", "speed"):
            st = streams[k]
            sel = (st.deliver_s >= lo) & (st.deliver_s < hi)
            if not np.any(sel):
                continue
            if k == "speed":
                pipe.push_speed(st.stamps_ns[sel] / 1e9, st.values[sel])
            else:
                pipe.push_imu(k, st.stamps_ns[sel] / 1e9, st.values[sel])
        out.extend(pipe.pop_outputs())
    return out


@pytest.mark.parametrize("name", ["nan_samples", "out_of_order", "dropout_0_5s", "speed_nan",
                                  "clipped", "burst_10x"])
def test_faulty_outputs_do_not_depend_on_chunking(name: str) -> None:
    case = fc.CASES_BY_NAME[name]
    fine = _outputs(case, 0.05)
    coarse = _outputs(case, 1.0)
    assert len(fine) > 10
    assert outputs_equal(fine, coarse)


def _segments_holding(i: int, nperseg: int, hop: int) -> int:
    """Number of segments of the grid k * hop (k >= 0) that hold sample ``i``."""
    k_lo = max(0, math.ceil((i - nperseg + 1) / hop))
    k_hi = i // hop
    return k_hi - k_lo + 1


@pytest.mark.parametrize(("bad_value", "reason"), [(math.nan, "nan"), (math.inf, "inf"),
                                                   (-math.inf, "inf")])
@pytest.mark.parametrize("index", [0, 399, 400, 401, 1234, 3999])
def test_one_bad_sample_drops_exactly_the_segments_holding_it(bad_value: float, reason: str,
                                                              index: int) -> None:
    base = fc.base_recording()
    n = 4000  # 20 s at 200 Hz: segments of 800 samples, hop 400
    t = base.imu_ns[:n] / 1e9
    x = base.front[:n].copy()
    x[index] = bad_value
    pipe = ComfortPipeline(Settings())
    pipe.push_imu("front", t, x)
    nperseg, hop = 800, 400
    total = (n - nperseg) // hop + 1
    held = min(_segments_holding(index, nperseg, hop),
               total - max(0, math.ceil((index - nperseg + 1) / hop)))
    drops = pipe.drops["front"]
    assert drops == {reason: held}
    status = pipe.status()
    assert status.channels["front"].segments == total - held
    assert status.channels["front"].samples_in == n


def test_bad_speed_samples_are_counted_by_reason() -> None:
    pipe = ComfortPipeline(Settings())
    t = np.array([0.0, 0.1, 0.2, 0.2, 0.15, 0.3, 0.4, np.nan, 0.6, 0.7])
    v = np.array([80.0, np.nan, -1.0, 80.0, 80.0, np.inf, 80.0, 80.0, 80.0, 0.0])
    pipe.push_speed(t + 1e9, v)
    # sample 2 (t=0.2) is negative: the later t=0.2 is therefore the first good one there
    assert pipe.drops["speed"] == {"nan": 1, "negative": 1, "inf": 1, "out_of_order": 1,
                                   "bad_stamp": 1}
    status = pipe.status()
    assert status.speed.value_mps == 0.0  # 0 is a valid (standing) speed


def test_mismatched_lengths_are_a_data_error_not_a_crash() -> None:
    pipe = ComfortPipeline(Settings())
    with pytest.raises(DataError):
        pipe.push_imu("front", np.arange(5.0), np.arange(4.0))
    with pytest.raises(DataError):
        pipe.push_speed(np.arange(5.0), np.arange(4.0))
    pipe.push_imu("front", np.arange(0.0, 1.0, 0.005), np.full(200, 9.81))
    assert pipe.pop_outputs() == []


def test_all_bad_first_samples_do_not_fix_a_rate() -> None:
    """Stamps that never advance (a frozen DAQ clock) give no sample rate and no segment."""
    pipe = ComfortPipeline(Settings())
    for _ in range(5):
        pipe.push_imu("front", np.full(100, 1e9), np.full(100, 9.81))
    status = pipe.status().channels["front"]
    assert status.segments == 0
    assert status.sample_rate_hz is None
    assert sum(pipe.drops["front"].values()) > 0
