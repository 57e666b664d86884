"""Fault injection into the in-process ``beam_comfort`` node (its own rclpy Context, its
subscription callbacks fed directly, the worker's drain/diagnostics cycle driven on a
simulated wall clock): for every case of :mod:`fault_cases` no exception escapes a callback or
the processing, the diagnostics show the right level and message within 2 s, no output rests
on bad data, and the node recovers within one averaging window."""

from __future__ import annotations

import re

import fault_cases as fc
import numpy as np
import pytest


@pytest.fixture
def domain_id() -> int:
    return 41


@pytest.mark.parametrize("case", fc.CASES, ids=[c.name for c in fc.CASES])
def test_fault_case_on_node(case: fc.FaultCase, ros_context) -> None:
    obs = fc.run_node_case(case, ros_context)
    verdict = fc.check(obs)
    assert verdict.ok, verdict.failures


@pytest.mark.parametrize("name", ["nan_samples", "out_of_order", "speed_stale"])
def test_fault_case_on_node_with_message_callbacks(name: str, ros_context) -> None:
    """The same with ``raw_imu=False`` (deserialized Imu messages, the reference path)."""
    obs = fc.run_node_case(fc.CASES_BY_NAME[name], ros_context, raw_imu=False)
    verdict = fc.check(obs)
    assert verdict.ok, verdict.failures


@pytest.mark.parametrize("name", ["nan_samples", "inf_samples", "clipped"])
def test_bad_values_are_reported_within_2_s_whatever_the_timer_phase(name: str,
                                                                     ros_context) -> None:
    """The diagnostics timer runs 0.9 s out of phase with the Welch segment grid: a bad
    sample must still show within 2 s, not only once a segment holding it is complete."""
    obs = fc.run_node_case(fc.CASES_BY_NAME[name], ros_context, diag_phase_s=0.9)
    verdict = fc.check(obs)
    assert verdict.ok, verdict.failures


def test_one_silent_box_is_reported_consistently_with_the_outputs(ros_context) -> None:
    """While the front box is silent the node keeps estimating from the rear box; the
    diagnostics must say so instead of claiming that there is no estimate."""
    case = fc.CASES_BY_NAME["front_silent"]
    obs = fc.run_node_case(case, ros_context)
    during = [o for o in obs.outputs if case.t_fault_s + 5 < o.stamp_rel_s < case.t_good_s]
    assert during, "outputs continue from the rear box"
    for o in during:
        front = o.used[o.used[:, 3] == fc.CHANNEL_CODE["front"]]
        assert np.all(front[:, 1] <= case.t_fault_s), "front segments from before the silence"
        assert np.any(o.used[:, 3] == fc.CHANNEL_CODE["rear"])
    msgs = {d.messages["inputs"] for d in obs.diagnostics
            if case.t_fault_s + 3 < d.wall_s < case.t_good_s}
    assert msgs and all("front journal box silent" in m and "no estimate" not in m
                        for m in msgs), msgs


def test_undecodable_payloads_are_counted(ros_context) -> None:
    """Malformed Imu payloads (a frame_id length beyond the message) are dropped and counted
    under their own reason (the hole they leave is then also a gap for the segments)."""
    case = fc.CASES_BY_NAME["frame_id_corrupt"]
    obs = fc.run_node_case(case, ros_context)
    counted = sum(int(n) for d in obs.diagnostics
                  for n in re.findall(r"front undecodable: (\d+)", d.messages["inputs"]))
    assert counted == int(fc.RATE_HZ * 1.0), [d.messages["inputs"] for d in obs.diagnostics]


def test_ten_minutes_at_2x1khz_memory_flat_and_no_drift(ros_context) -> None:
    """Ten minutes of 2 x 1 kHz data through the node's raw callbacks, as fast as possible:
    RSS grows by at most 5 MB after the first window, and the mean A_v over one period of
    the (periodic) track is the same in the first and the last full period."""
    run = fc.run_long(ros_context, 600.0, rate_hz=1000.0, rss_every_s=10.0)
    window_s = 60.0
    assert run.worker_errors == 0
    assert len(run.a_v) >= 600 - window_s - 10
    assert run.growth_after(window_s) <= 5e6, (run.data_s, run.rss)
    means = run.period_means(window_s)
    assert len(means) >= 3
    assert abs(run.a_v_drift(window_s)) < 0.005, means
    assert all(0.85 < m / fc.A_V_M_RAD < 1.15 for m in means), means
    assert run.last_levels == {"inputs": fc.OK, "speed": fc.OK, "fit": fc.OK,
                               "comfort": fc.OK}
