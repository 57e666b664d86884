"""End to end over real localhost DDS, every part its own process: ``beam-comfort play
--clock`` feeds a synthetic bag to ``beam-comfort node``; a test subscriber receives
``comfort/profile``, ``track/estimate`` and ``/diagnostics``. The comfort values equal those of
``beam-comfort replay`` on the same bag (matched by stamp); with ``use_sim_time`` the
diagnostics follow the bag's clock. The node stops cleanly on SIGINT (exit 130) and on SIGTERM
(exit 0)."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import BEAM_COMFORT, DOMAIN_IDS, ros_env

from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.ros import conversions

SECONDS = 75
RATE_HZ = 200
PLAY_RATE = 4.0  # 2 x 200 Hz x 4 = 1600 Imu messages/s: well within what the node carries


@pytest.fixture(scope="module")
def bag_and_replay(tmp_path_factory) -> tuple[Path, dict[int, object], dict]:
    base = tmp_path_factory.mktemp("e2e")
    bag = base / "synth"
    subprocess.run([BEAM_COMFORT, "synth", str(bag), "--seconds", str(SECONDS), "--rate-hz",
                    str(RATE_HZ), "--seed", "21"], check=True, capture_output=True)
    out = base / "replay"
    subprocess.run([BEAM_COMFORT, "replay", str(bag), "--out", str(out), "--no-plots"],
                   check=True, capture_output=True)
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    profiles = {}
    for m in BagReader(out / "comfort").messages(["/comfort/profile"]):
        reading = conversions.profile_from_msg(deserialize_message(m.data, JointState))
        profiles[reading.stamp_ns] = reading
    summary = json.loads((out / "summary.json").read_text())
    return bag, profiles, summary


@pytest.fixture(scope="module")
def direct(bag_and_replay) -> dict[int, object]:
    """The pipeline on the whole bag at once (decoded as the node decodes), by stamp."""
    from beam_comfort_ros.bag import cdr
    from beam_comfort_ros.core.params import Settings
    from beam_comfort_ros.core.pipeline import ComfortPipeline

    bag = bag_and_replay[0]
    reader = BagReader(bag)
    pipeline = ComfortPipeline(Settings())
    for channel in ("front", "rear"):
        datas = [m.data for m in reader.messages([f"/journal_box/{channel}/imu"])]
        batch = cdr.decode_imu_batch(datas)
        pipeline.push_imu(channel, batch.stamps_ns / 1e9, batch.accel_mps2[:, 2])
    speed = cdr.decode_twist_stamped_batch([m.data for m in reader.messages(["/speed"])])
    pipeline.push_speed(speed.stamps_ns / 1e9, speed.linear_mps[:, 0])
    return {conversions.stamp_ns(conversions.stamp_from_seconds(o.stamp_s)): o
            for o in pipeline.pop_outputs()}


class Listener:
    """The test's subscriber to the node's outputs, spinning in a thread."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState

        from beam_comfort_ros.ros.qos import output_qos

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("e2e_listener", context=self.ctx)
        self.profiles: list = []
        self.estimates: list = []
        self.diagnostics: list = []
        qos = output_qos(depth=200)
        self.node.create_subscription(JointState, "/comfort/profile", self.profiles.append, qos)
        self.node.create_subscription(JointState, "/track/estimate", self.estimates.append, qos)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append,
                                      qos)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def wait_for_publishers(self, topic: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.node.count_publishers(topic) > 0:
                return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.thread.join(5)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def run_e2e(bag: Path, domain_id: int, children, node_args: list[str]) -> Listener:
    """Play ``bag`` to a node; once more if the delivery was not like for like.

    The exact live = pipeline comparison needs every sample at the node, and no stream more
    than the pipeline's grace time (2 s of data, 0.5 s of wall time at rate 4) behind the
    others when a boundary settles. A sample lost on the way (best effort, as from a DAQ) or
    a stream held back that long (a machine starved of CPU) is the transport's or the
    machine's doing, and the node says so in its summary line: the run is repeated once, and
    a second such run fails the test in :func:`check_against_replay`.
    """
    listener = _run_once(bag, domain_id, children, node_args)
    if _delivered_like_for_like(listener.node_stderr):  # type: ignore[attr-defined]
        return listener
    said = [ln for ln in listener.node_stderr.splitlines()  # type: ignore[attr-defined]
            if "received" in ln]
    print("delivery not like for like; playing once more:", said)
    return _run_once(bag, domain_id, children, node_args)


def _delivered_like_for_like(node_stderr: str) -> bool:
    return (f"front {SECONDS * RATE_HZ}, rear {SECONDS * RATE_HZ}" in node_stderr
            and "settled without" not in node_stderr)


def _run_once(bag: Path, domain_id: int, children, node_args: list[str]) -> Listener:
    env = ros_env(domain_id)
    listener = Listener(domain_id)
    try:
        node = children([BEAM_COMFORT, "node", *node_args], env, "node")
        assert listener.wait_for_publishers("/comfort/profile", 30), node.stderr
        play = children([BEAM_COMFORT, "play", str(bag), "--clock", "--rate", str(PLAY_RATE),
                         "--wait-for-subscribers", "30", "--quiet"], env, "play")
        assert play.wait(SECONDS / PLAY_RATE + 60) == 0, play.stderr
        time.sleep(1.5)  # the node settles its last boundary; a diagnostics period passes
        assert node.stop(signal.SIGINT) == 130, node.stderr  # interrupted
        assert "Traceback" not in node.stderr + play.stderr, node.stderr + play.stderr
        time.sleep(0.3)
    finally:
        listener.close()
    listener.node_stderr = node.stderr  # type: ignore[attr-defined]
    return listener


def check_against_replay(listener: Listener, profiles: dict, summary: dict,
                         direct: dict) -> None:
    # Every journal-box message of the bag reached the node.
    for topic in ("/journal_box/front/imu", "/journal_box/rear/imu"):
        assert summary["inputs"][topic]["messages"] == SECONDS * RATE_HZ
    assert _delivered_like_for_like(listener.node_stderr), listener.node_stderr
    got = {r.stamp_ns: r for r in map(conversions.profile_from_msg, listener.profiles)}
    assert len(got) == len(listener.profiles), "one profile per stamp"
    # The live node gives exactly the outputs of the pipeline run on the whole recording ...
    assert set(got) == set(direct), listener.node_stderr
    for stamp, want in direct.items():
        np.testing.assert_allclose(got[stamp].comfort_index, want.comfort_index, rtol=1e-9)
        np.testing.assert_allclose(got[stamp].comfort_index_ore_fit,
                                   want.comfort_index_ore_fit, rtol=1e-9)
    # ... and the outputs of the offline replay: the same stamps, comfort within 1 %.
    assert len(profiles) >= 40
    assert set(profiles) == set(got)
    for stamp, want in profiles.items():
        live = got[stamp]
        np.testing.assert_allclose(live.positions_m, want.positions_m)
        np.testing.assert_allclose(live.comfort_index, want.comfort_index, rtol=0.01)
        np.testing.assert_allclose(live.comfort_index_ore_fit,
                                   want.comfort_index_ore_fit, rtol=0.01)
    estimates = {e.stamp_ns: e for e in map(conversions.estimate_from_msg, listener.estimates)}
    assert set(estimates) == set(got)
    final = summary["final"]
    last = estimates[max(profiles)]
    assert last.a_v_m_rad == pytest.approx(final["a_v_m_rad"], rel=0.01)
    assert last.a_v_ci95 == pytest.approx(tuple(final["a_v_ci95"]), rel=0.01)


def test_play_to_node_equals_replay(bag_and_replay, direct, children) -> None:
    bag, profiles, summary = bag_and_replay
    listener = run_e2e(bag, DOMAIN_IDS["test_node_e2e"], children, [])
    check_against_replay(listener, profiles, summary, direct)
    names = {s.name for a in listener.diagnostics for s in a.status}
    assert names == {f"beam_comfort: {c}" for c in ("inputs", "speed", "fit", "comfort")}


def test_play_to_node_with_sim_time(bag_and_replay, direct, children) -> None:
    bag, profiles, summary = bag_and_replay
    # on the single-threaded executor: the other e2e test runs the default (events)
    listener = run_e2e(bag, DOMAIN_IDS["test_node_e2e_sim_time"], children,
                       ["--executor", "single", "--ros-args", "-p", "use_sim_time:=true"])
    check_against_replay(listener, profiles, summary, direct)
    reader = BagReader(bag)
    start_ns, end_ns = reader.start_time_ns, reader.end_time_ns
    stamps = sorted(r.stamp_ns for r in map(conversions.profile_from_msg, listener.profiles))
    period_ns = int(summary["parameters"]["publish_period_s"] * 1e9)
    assert all(start_ns <= s <= end_ns for s in stamps)
    assert all(s % period_ns == 0 for s in stamps)
    # Diagnostics are stamped with the node clock, which follows /clock: bag time, not wall.
    diag_ns = [conversions.stamp_ns(a.header.stamp) for a in listener.diagnostics]
    in_bag = [start_ns <= s <= end_ns for s in diag_ns if s > 0]
    assert len(in_bag) >= 3 and all(in_bag)


@pytest.mark.parametrize(("executable", "sig", "extra"), [
    ("beam-comfort", signal.SIGINT, []),
    ("beam-comfort", signal.SIGTERM, []),
    ("beam-comfort", signal.SIGINT, ["--executor", "single"]),
    ("beam-comfort", signal.SIGTERM, ["--executor", "single"]),
    ("comfort_node", signal.SIGTERM, []),
    ("comfort_node", signal.SIGINT, []),
])
def test_node_stops_cleanly(executable: str, sig: int, extra: list[str], children,
                            tmp_path: Path) -> None:
    env = ros_env(DOMAIN_IDS["test_node_shutdown"])
    exe = str(Path(BEAM_COMFORT).with_name(executable))
    args = [exe, "node", *extra] if executable == "beam-comfort" else [exe]
    node = children(args, env, "node")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and "listening on" not in node.stderr:
        time.sleep(0.05)
    assert "listening on" in node.stderr, node.stderr
    time.sleep(0.5)
    t0 = time.monotonic()
    node.proc.send_signal(sig)
    code = node.wait(10)
    assert time.monotonic() - t0 < 5.0
    # SIGINT is an interruption (130, as the README says), SIGTERM a supervisor's stop (0)
    assert code == (130 if sig == signal.SIGINT else 0), node.stderr
    assert "Traceback" not in node.stderr, node.stderr
    assert "published 0 outputs" in node.stderr  # the summary of a clean shutdown


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_the_start_up_stops_the_node_without_a_traceback(sig: int) -> None:
    """SIGTERM or SIGINT while the node starts (imports, rclpy.init, the node being made: 0.2
    to 1.2 s after the start here): it stops cleanly, or dies of the signal before its
    handlers are installed, never with a traceback (rcl calls used to fail with "the given
    context is not valid" once rclpy's handler had shut the context down under them)."""
    env = ros_env(DOMAIN_IDS["test_node_shutdown"])
    for delay in np.linspace(0.2, 1.2, 6):
        proc = subprocess.Popen([BEAM_COMFORT, "node"], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(float(delay))
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
        assert "Traceback" not in err, (delay, err)
        assert proc.returncode in (0 if sig == signal.SIGTERM else 130, -sig), (delay, err)


@pytest.mark.parametrize("args", [
    ["node", "--executor=multi"],
    ["node", "--set", "car.mass_kg=-1"],
    ["node", "--ros-args", "-p", "comfort.positions_m:=[0.0, 20.0]"],
    ["node", "--set", "no.such_parameter=1"],
])
def test_node_refuses_invalid_parameters(args: list[str]) -> None:
    env = ros_env(DOMAIN_IDS["test_node_shutdown"])
    result = subprocess.run([BEAM_COMFORT, *args], env=env, capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    name = args[-1].split("=")[0].split(":")[0].removeprefix("--")
    assert name in result.stderr, result.stderr
