"""``beam-comfort monitor``: the rendered view carries c_I with EN 12299 classes, A_v with its
interval, speed, segments and every diagnostic status; as a separate process over DDS it
prints the first complete view with ``--once``, gives up with exit 1 after ``--timeout``,
appends one block per new profile when its output is not a terminal and redraws in place,
throttled, on one."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from conftest import BEAM_COMFORT, Feed, ros_env

from beam_comfort_ros.cli.monitor import MonitorState, render
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.pipeline import ComfortPipeline
from beam_comfort_ros.core.weighting import comfort_class
from beam_comfort_ros.ros import conversions
from beam_comfort_ros.ros import diagnostics as d


@pytest.fixture(scope="module")
def outputs() -> list:
    feed = Feed(seconds=14.0, rate_hz=100.0, seed=2)
    pipeline = ComfortPipeline(Settings())
    feed.into_pipeline(pipeline, 0.0, 14.0)
    outs = pipeline.pop_outputs()
    assert len(outs) >= 3
    return outs


REPORTS = [d.StatusReport("beam_comfort: inputs", d.OK, "both journal boxes streaming"),
           d.StatusReport("beam_comfort: fit", d.WARN, "too few segments: 4 of 58"),
           d.StatusReport("other_node: thing", d.ERROR, "not ours")]


def test_render_shows_everything(outputs: list) -> None:
    out = outputs[-1]
    state = MonitorState(
        profile=conversions.profile_from_msg(conversions.comfort_profile_msg(out)),
        estimate=conversions.estimate_from_msg(conversions.track_estimate_msg(out)),
        statuses={r.name: r for r in REPORTS[:2]},
    )
    text = render(state)
    for x, ci, cm in zip(out.positions_m, out.comfort_index, out.comfort_index_ore_fit,
                         strict=True):
        row = next(line for line in text.splitlines() if line.strip().startswith(f"{x:.3f}"))
        assert f"{ci:.3f}" in row and comfort_class(ci) in row
        assert f"{cm:.3f}" in row and comfort_class(cm) in row
    lo, hi = out.estimate.a_v_ci95
    assert f"{out.estimate.a_v_m_rad:.4g}" in text
    assert f"[{lo:.4g}, {hi:.4g}]" in text
    assert f"{out.estimate.speed_mps:.2f} m/s" in text
    assert f"segments {out.estimate.segments}" in text
    assert "WARN   beam_comfort: fit: too few segments: 4 of 58" in text
    assert "OK     beam_comfort: inputs" in text
    assert "waiting" not in text
    assert "waiting" in render(MonitorState())


def test_elapsed_time_and_distance(outputs: list) -> None:
    """Time counts from the first estimate received; km from the speeds integrated, or from
    the estimates' distance_m when they carry it."""
    from beam_comfort_ros.ros.conversions import EstimateReading

    state = MonitorState()
    for t, v in ((100.0, 50.0), (101.0, 50.0), (103.0, 70.0)):
        state.add_estimate(EstimateReading(stamp_s=t, stamp_ns=int(t * 1e9), frame_id="",
                                           values={"speed_mps": v}))
    assert state.elapsed_s(103.0) == 3.0
    assert state.distance_m == pytest.approx(50.0 + 2 * 60.0)  # trapezoids
    text = render(state)
    assert "track estimate @ 103.000 s: +3.0 s, 0.170 km since the first output received, " \
           "speed integrated" in text
    with_d = MonitorState()
    for t, d_m in ((10.0, 500.0), (11.0, 580.0)):
        with_d.add_estimate(EstimateReading(stamp_s=t, stamp_ns=int(t * 1e9), frame_id="",
                                            values={"speed_mps": 1.0, "distance_m": d_m}))
    assert with_d.distance_m == 80.0 and with_d.distance_source.startswith("distance_m")
    # the profile line carries the elapsed time too
    with_d.profile = conversions.profile_from_msg(conversions.comfort_profile_msg(outputs[0]))
    assert f"comfort profile @ {outputs[0].stamp_s:.3f} s (+" in render(with_d)


def test_render_says_when_a_topic_has_no_publisher() -> None:
    state = MonitorState(publishers={"profile": 1, "estimate": 1, "diagnostics": 0})
    text = render(state)
    assert "diagnostics: waiting for /diagnostics ... (no publisher)" in text
    assert "comfort profile: waiting for /comfort/profile ... (1 publisher, nothing yet)" in text
    assert "(no publisher)" not in render(MonitorState(publishers={
        "profile": 1, "estimate": 1, "diagnostics": 2}))


class Publisher:
    """Publishes the node's three outputs from the test process."""

    def __init__(self, ctx, namespace: str = "", diagnostics: bool = True) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        from beam_comfort_ros.ros.qos import output_qos

        self.node = rclpy.create_node("beam_comfort", context=ctx, namespace=namespace)
        self.hardware_id = self.node.get_fully_qualified_name()
        self.profile = self.node.create_publisher(JointState, "comfort/profile", output_qos())
        self.estimate = self.node.create_publisher(JointState, "track/estimate", output_qos())
        self.diag = self.node.create_publisher(DiagnosticArray, "/diagnostics", output_qos()) \
            if diagnostics else None

    def send(self, out) -> None:
        from builtin_interfaces.msg import Time

        self.profile.publish(conversions.comfort_profile_msg(out))
        self.estimate.publish(conversions.track_estimate_msg(out))
        if self.diag is not None:
            self.diag.publish(d.to_diagnostic_array(REPORTS, Time(sec=5), self.hardware_id))


def test_once_prints_first_complete_view(ros_context, children, domain_id: int,
                                         outputs: list) -> None:
    pub = Publisher(ros_context)
    try:
        mon = children([BEAM_COMFORT, "monitor", "--once", "--timeout", "30"],
                       ros_env(domain_id), "monitor")
        deadline = time.monotonic() + 40
        while mon.proc.poll() is None and time.monotonic() < deadline:
            pub.send(outputs[-1])
            time.sleep(0.2)
        assert mon.wait(5) == 0, mon.stderr
    finally:
        pub.node.destroy_node()
    text = mon.stdout
    out = outputs[-1]
    assert f"{out.estimate.a_v_m_rad:.4g}" in text
    for ci in out.comfort_index:
        assert f"{ci:.3f}" in text
    assert "too few segments" in text
    assert "not ours" not in text  # statuses of other nodes are not shown
    assert text.count("comfort profile @") == 1
    assert "\x1b[" not in text  # not a terminal: no control codes


def test_namespace_selects_one_node(ros_context, children, domain_id: int,
                                    outputs: list) -> None:
    ours, other = Publisher(ros_context, "car1"), Publisher(ros_context, "car2")
    try:
        mon = children([BEAM_COMFORT, "monitor", "--once", "--timeout", "30", "--namespace",
                        "car1"], ros_env(domain_id), "monitor")
        deadline = time.monotonic() + 40
        while mon.proc.poll() is None and time.monotonic() < deadline:
            ours.send(outputs[-1])
            other.send(outputs[0])
            time.sleep(0.2)
        assert mon.wait(5) == 0, mon.stderr
    finally:
        ours.node.destroy_node()
        other.node.destroy_node()
    text = mon.stdout
    assert f"comfort profile @ {outputs[-1].stamp_s:.3f} s" in text
    assert f"{outputs[0].stamp_s:.3f}" not in text
    assert "beam_comfort: fit: too few segments" in text


def test_timeout_without_node(children, domain_id: int) -> None:
    mon = children([BEAM_COMFORT, "monitor", "--once", "--timeout", "1"], ros_env(domain_id),
                   "monitor")
    assert mon.wait(30) == 1
    assert "missing: comfort/profile, track/estimate, /diagnostics" in mon.stderr


def test_waiting_line_names_what_has_not_come() -> None:
    from beam_comfort_ros.cli.monitor import waiting_line

    state = MonitorState(publishers={"profile": 0, "estimate": 0, "diagnostics": 1})
    assert waiting_line(state) == (
        "waiting for /track/estimate ... (no publisher); waiting for /comfort/profile ... "
        "(no publisher); waiting for /diagnostics ... (1 publisher, nothing of this node yet)")
    state.statuses = {"beam_comfort: inputs": REPORTS[0]}
    assert waiting_line(state) is not None and "/diagnostics" not in waiting_line(state)


def test_says_once_on_a_pipe_what_it_waits_for(children, domain_id: int) -> None:
    """No node: on a terminal the view says "waiting for ..."; on a pipe a single line does,
    not repeated while the wait goes on."""
    mon = children([BEAM_COMFORT, "monitor"], ros_env(domain_id), "monitor")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and "waiting for" not in mon.stdout:
        time.sleep(0.1)
    time.sleep(2.5)  # two more looks at the graph
    assert mon.stop(signal.SIGINT) == 0, mon.stderr
    assert mon.stdout.strip() == (
        "waiting for /track/estimate ... (no publisher); waiting for /comfort/profile ... "
        "(no publisher); waiting for /diagnostics ... (no publisher)")


def test_appends_a_block_per_profile(ros_context, children, domain_id: int,
                                     outputs: list) -> None:
    pub = Publisher(ros_context)
    try:
        mon = children([BEAM_COMFORT, "monitor"], ros_env(domain_id), "monitor")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and pub.profile.get_subscription_count() == 0:
            time.sleep(0.05)
        time.sleep(0.5)
        for out in outputs[:3]:
            pub.send(out)
            time.sleep(0.5)
        time.sleep(0.5)
        assert mon.stop(signal.SIGINT) == 0, mon.stderr
    finally:
        pub.node.destroy_node()
    text = mon.stdout
    stamps = [line for line in text.splitlines() if line.startswith("comfort profile @")]
    assert len(stamps) >= 2
    assert [float(s.split("@")[1].split()[0]) for s in stamps] == sorted(
        float(s.split("@")[1].split()[0]) for s in stamps)
    assert np.isclose(float(stamps[-1].split("@")[1].split()[0]), outputs[2].stamp_s)
    assert "Traceback" not in mon.stderr


def test_redraws_in_place_on_a_terminal(ros_context, domain_id: int, outputs: list) -> None:
    """On a terminal (a pseudo-terminal here) every redraw clears the screen and draws the
    whole view again, at most once per ``--refresh``, the last one showing the last profile."""
    import os
    import pty
    import subprocess

    from beam_comfort_ros.cli.monitor import CLEAR

    pub = Publisher(ros_context)
    master, slave = pty.openpty()
    proc = subprocess.Popen([BEAM_COMFORT, "monitor", "--refresh", "0.2"], env=ros_env(domain_id),
                            stdout=slave, stderr=subprocess.PIPE)
    os.close(slave)
    chunks: list[bytes] = []

    def read_for(seconds: float) -> None:
        import select

        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ready, _, _ = select.select([master], [], [], 0.05)
            if ready:
                try:
                    chunks.append(os.read(master, 65536))
                except OSError:  # the child closed its side
                    return

    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and pub.profile.get_subscription_count() == 0:
            read_for(0.05)
        read_for(0.5)
        t_first = time.monotonic()
        for out in outputs[:3]:
            pub.send(out)
            read_for(0.6)
        # a burst: ten sends within 0.1 s are drawn at most once or twice
        for _ in range(10):
            pub.send(outputs[2])
            read_for(0.01)
        read_for(0.6)
        elapsed = time.monotonic() - t_first
        drawn = len(chunks)  # what was drawn within ``elapsed``
    finally:
        proc.send_signal(signal.SIGINT)
        # keep reading while it stops: a child that finds the terminal full blocks in its
        # next write and never gets to exit (a loaded machine stops slowly)
        end = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < end:
            read_for(0.1)
        code = proc.wait(5)
        read_for(0.2)
        os.close(master)
        pub.node.destroy_node()
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    assert code == 0, err
    assert "Traceback" not in err
    text = b"".join(chunks).decode(errors="replace")
    frames = text.split(CLEAR)[1:]
    assert len(frames) >= 3, text[:500]
    in_time = b"".join(chunks[:drawn]).decode(errors="replace").split(CLEAR)[1:]
    assert len(in_time) <= elapsed / 0.2 + 2
    stamps = [f"comfort profile @ {o.stamp_s:.3f} s" for o in outputs[:3]]
    # each frame shows one profile, never an older one than the frame before
    shown = [[i for i, s in enumerate(stamps) if s in f] for f in frames]
    shown = [i[0] for i in shown if i]
    assert shown == sorted(shown) and len(set(shown)) >= 2, shown
    last = frames[-1]
    assert stamps[2] in last and stamps[0] not in last
    assert "beam_comfort: fit: too few segments" in last


def test_node_without_diagnostics_is_named(ros_context, children, domain_id: int,
                                           outputs: list) -> None:
    """Profiles come but nobody publishes /diagnostics: the appended blocks say so (before,
    the monitor printed nothing at all)."""
    pub = Publisher(ros_context, diagnostics=False)
    try:
        mon = children([BEAM_COMFORT, "monitor"], ros_env(domain_id), "monitor")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and "comfort profile @" not in mon.stdout:
            pub.send(outputs[-1])
            time.sleep(0.3)
        assert mon.stop(signal.SIGINT) == 0, mon.stderr
    finally:
        pub.node.destroy_node()
    assert "comfort profile @" in mon.stdout
    assert "diagnostics: waiting for /diagnostics ... (no publisher)" in mon.stdout
