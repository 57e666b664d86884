"""``beam-comfort play`` and ``beam-comfort record`` over real localhost DDS, as separate
processes: what is recorded is what was played (topics, types, counts, payloads, order),
paced by the rate, with ``/clock`` in the bag's time range; remaps, topic selection and start
offset (up to the recording's duration, an offset that plays nothing is an error), and the
warning about topics nobody subscribes to (only when messages are published)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from conftest import BEAM_COMFORT, ros_env

from beam_comfort_ros.bag import cdr
from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.bag.schemas import RELIABLE_QOS, SENSOR_DATA_QOS
from beam_comfort_ros.bag.writer import BagWriter

T0_NS = 1_700_000_000_000_000_000
IMU_HZ = 1000
SECONDS = 2.0
SPEED_HZ = 10


def make_bag(path: Path, imu_hz: int = IMU_HZ, seconds: float = SECONDS) -> None:
    """Two journal boxes at ``imu_hz`` (1 kHz), a speed topic at 10 Hz, interleaved by time."""
    rng = np.random.default_rng(7)
    n = int(imu_hz * seconds)
    stamps = T0_NS + np.arange(n, dtype=np.int64) * (1_000_000_000 // imu_hz)
    front = cdr.encode_imu_batch(stamps, "front", 9.81 + rng.normal(size=n))
    rear = cdr.encode_imu_batch(stamps, "rear", 9.81 + rng.normal(size=n))
    sp_stamps = T0_NS + np.arange(int(seconds * SPEED_HZ), dtype=np.int64) * 100_000_000
    speed = cdr.encode_twist_stamped_batch(sp_stamps, "base",
                                           50.0 + np.arange(sp_stamps.size, dtype=float))
    with BagWriter(path) as w:
        w.add_topic("/journal_box/front/imu", "sensor_msgs/msg/Imu", SENSOR_DATA_QOS)
        w.add_topic("/journal_box/rear/imu", "sensor_msgs/msg/Imu", SENSOR_DATA_QOS)
        w.add_topic("/speed", "geometry_msgs/msg/TwistStamped", RELIABLE_QOS)
        j = 0
        for i in range(n):
            while j < sp_stamps.size and sp_stamps[j] <= stamps[i]:
                w.write("/speed", speed[j], int(sp_stamps[j]))
                j += 1
            w.write("/journal_box/front/imu", front[i], int(stamps[i]))
            w.write("/journal_box/rear/imu", rear[i], int(stamps[i]))


def by_topic(reader: BagReader) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in reader.messages():
        out.setdefault(m.topic, []).append(m)
    return out


def wait_for_file(path: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not path.exists():
        time.sleep(0.05)


def test_record_what_play_publishes(tmp_path: Path, children, domain_id: int) -> None:
    env = ros_env(domain_id)
    src = tmp_path / "src"
    make_bag(src)
    out = tmp_path / "rec"
    rec = children([BEAM_COMFORT, "record", str(out), "--discovery-period", "0.2", "--quiet"],
                   env, "record")
    time.sleep(1.0)
    rate = 2.0
    play = children([BEAM_COMFORT, "play", str(src), "--rate", str(rate), "--clock",
                     "--wait-for-subscribers", "10", "--quiet"], env, "play")
    assert play.wait(60) == 0, play.stderr
    time.sleep(0.5)
    assert rec.stop() == 130, rec.stderr  # SIGINT: interrupted
    assert "Traceback" not in rec.stderr + play.stderr
    assert "warning" not in play.stderr  # the recorder subscribed

    played = BagReader(src)
    recorded = BagReader(out)
    assert (out / "metadata.yaml").exists()
    want = by_topic(played)
    got = by_topic(recorded)
    # Every played topic, plus /clock; nothing of the graph's housekeeping topics.
    assert set(got) == set(want) | {"/clock"}
    for topic, msgs in want.items():
        assert recorded.topics[topic].msgtype == played.topics[topic].msgtype
        assert len(got[topic]) == len(msgs), topic
        assert [m.data for m in got[topic]] == [m.data for m in msgs], topic
    # The recorded QoS is what the player offered: the bag's own reliability.
    assert {p.reliability for p in recorded.topics["/journal_box/front/imu"]
            .offered_qos_profiles} == {"best_effort"}
    assert {p.reliability for p in recorded.topics["/speed"].offered_qos_profiles} \
        == {"reliable"}
    # Never ahead of the rate: 2 s of bag at rate 2 take at least about 1 s of wall time
    # (at 4 000 messages/s a loaded machine may take longer: test_play_paces_by_rate checks
    # the pace itself on a light bag).
    logs = np.array([m.log_time_ns for m in got["/journal_box/front/imu"]]) / 1e9
    assert logs[-1] - logs[0] > 0.8, logs[-1] - logs[0]
    # /clock: monotonic bag time inside the bag's range, ~100 Hz of wall time or more.
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock

    clocks = [deserialize_message(m.data, Clock).clock for m in got["/clock"]]
    ns = np.array([c.sec * 1_000_000_000 + c.nanosec for c in clocks])
    assert np.all(np.diff(ns) > 0)
    assert ns[0] >= played.start_time_ns and ns[-1] <= played.end_time_ns
    assert len(ns) >= 80


@pytest.mark.parametrize("rate", [0.5, 4.0])
def test_play_paces_by_rate(tmp_path: Path, children, domain_id: int, rate: float) -> None:
    """Arrival time against bag time has slope 1/rate (a light bag, 2 x 50 Hz + 10 Hz, so
    that the machine's load does not set the pace)."""
    env = ros_env(domain_id)
    src = tmp_path / "src"
    seconds = 1.5 if rate < 1 else 6.0
    make_bag(src, imu_hz=50, seconds=seconds)
    out = tmp_path / "rec"
    rec = children([BEAM_COMFORT, "record", str(out), "/journal_box/front/imu",
                    "--discovery-period", "0.2", "--quiet"], env, "record")
    time.sleep(1.0)
    play = children([BEAM_COMFORT, "play", str(src), "--rate", str(rate),
                     "--wait-for-subscribers", "10", "--quiet"], env, "play")
    assert play.wait(60) == 0, play.stderr
    time.sleep(0.5)
    assert rec.stop() == 130, rec.stderr  # SIGINT: interrupted
    got = by_topic(BagReader(out))["/journal_box/front/imu"]
    assert len(got) == int(50 * seconds)
    bag_s = cdr.decode_imu_batch([m.data for m in got]).stamps_ns / 1e9
    wall_s = np.array([m.log_time_ns for m in got]) / 1e9
    slope = np.polyfit(bag_s - bag_s[0], wall_s - wall_s[0], 1)[0]
    # at the other rate, or with the rate ignored, the slope would be 1.0 or 8x away
    assert 0.8 / rate < slope < 1.25 / rate, slope
    # and steady: three quarters of the messages within 50 ms of their schedule (its start
    # taken as the median offset; the first messages may arrive late while the link settles)
    lag = wall_s - bag_s / rate
    lag -= np.median(lag)
    assert np.mean(np.abs(lag) < 0.05) >= 0.75, np.round(lag, 3)


def test_play_remap_topic_selection_and_offset(tmp_path: Path, children,
                                               domain_id: int) -> None:
    env = ros_env(domain_id)
    src = tmp_path / "src"
    make_bag(src)
    out = tmp_path / "rec"
    rec = children([BEAM_COMFORT, "record", str(out), "/train/speed", "/speed",
                    "/journal_box/front/imu", "--discovery-period", "0.2", "--quiet"],
                   env, "record")
    time.sleep(1.0)
    play = children([BEAM_COMFORT, "play", str(src), "--rate", "4", "--topics", "/speed",
                     "--remap", "/speed:=/train/speed", "--start-offset", "1.0",
                     "--wait-for-subscribers", "10", "--quiet"], env, "play")
    assert play.wait(60) == 0, play.stderr
    time.sleep(0.5)
    assert rec.stop() == 130, rec.stderr  # SIGINT: interrupted
    got = by_topic(BagReader(out))
    assert set(got) == {"/train/speed"}
    want = [m for m in BagReader(src).messages(["/speed"])
            if m.log_time_ns >= T0_NS + 1_000_000_000]
    assert len(want) == int(SPEED_HZ * (SECONDS - 1.0))
    assert [m.data for m in got["/train/speed"]] == [m.data for m in want]


@pytest.mark.parametrize("wait", ["0.5", "0"])
def test_play_warns_when_nobody_subscribes(tmp_path: Path, children, domain_id: int,
                                           wait: str) -> None:
    """After the wait for subscribers (with no wait: one second into the playback) the
    player names what plays to nobody, and still plays to the end (exit 0)."""
    make_bag(tmp_path / "src", imu_hz=50, seconds=2.0)
    play = children([BEAM_COMFORT, "play", str(tmp_path / "src"), "--quiet",
                     "--wait-for-subscribers", wait], ros_env(domain_id), "play")
    assert play.wait(60) == 0, play.stderr
    lines = [ln for ln in play.stderr.splitlines() if "warning" in ln]
    assert lines == ["beam-comfort play: warning: nobody subscribes to "
                     "/journal_box/front/imu, /journal_box/rear/imu, /speed after "
                     f"{max(float(wait), 1.0):g} s; playing anyway (the messages are lost)"]


def test_play_start_offset_at_the_duration_plays_the_last_instant(tmp_path: Path, children,
                                                                 domain_id: int) -> None:
    """An offset equal to the recording's duration is not past its end: the messages of the
    last instant are played, and only they."""
    env = ros_env(domain_id)
    src = tmp_path / "src"
    stamps = [T0_NS, T0_NS + 500_000_000, T0_NS + 1_000_000_000, T0_NS + 1_000_000_000]
    speed = cdr.encode_twist_stamped_batch(np.array(stamps, dtype=np.int64), "base",
                                           np.arange(4, dtype=float))
    with BagWriter(src) as w:
        w.add_topic("/speed", "geometry_msgs/msg/TwistStamped", RELIABLE_QOS)
        for data, stamp in zip(speed, stamps, strict=True):
            w.write("/speed", data, stamp)
    out = tmp_path / "rec"
    rec = children([BEAM_COMFORT, "record", str(out), "/speed", "--discovery-period", "0.2",
                    "--quiet"], env, "record")
    time.sleep(1.0)
    play = children([BEAM_COMFORT, "play", str(src), "--start-offset", "1.0",
                     "--wait-for-subscribers", "10", "--quiet"], env, "play")
    assert play.wait(60) == 0, play.stderr
    time.sleep(0.5)
    assert rec.stop() == 130, rec.stderr
    assert "warning" not in play.stderr and "error" not in play.stderr
    assert [m.data for m in BagReader(out).messages(["/speed"])] == list(speed[2:])


def test_play_offset_past_the_chosen_topics_is_exit_2_without_warning(tmp_path: Path,
                                                                      children,
                                                                      domain_id: int) -> None:
    """/speed ends at 1.9 s of a 1.98 s recording: an offset of 1.95 s plays nothing of it,
    which is said after the pass (exit 2, naming the offset and both times), not as
    messages lost for want of subscribers."""
    src = tmp_path / "src"
    make_bag(src, imu_hz=50, seconds=2.0)
    play = children([BEAM_COMFORT, "play", str(src), "--topics", "/speed", "--start-offset",
                     "1.95", "--wait-for-subscribers", "0.3", "--quiet"],
                    ros_env(domain_id), "play")
    assert play.wait(60) == 2, play.stderr
    assert play.stderr.strip() == (
        f"beam-comfort play: error: --start-offset=1.95: no message of /speed at or after it "
        f"in {src} (the last one is 1.9 s into the recording, which lasts 1.98 s)")


def test_play_of_a_bag_without_messages_says_nothing_to_play(tmp_path: Path, children,
                                                             domain_id: int) -> None:
    src = tmp_path / "src"
    with BagWriter(src) as w:
        w.add_topic("/speed", "geometry_msgs/msg/TwistStamped", RELIABLE_QOS)
    play = children([BEAM_COMFORT, "play", str(src), "--wait-for-subscribers", "0.3",
                     "--quiet"], ros_env(domain_id), "play")
    assert play.wait(60) == 0, play.stderr
    assert play.stderr.strip() == f"beam-comfort play: nothing to play: {src} holds no message"


def test_unsubscribed_warning_names_the_topics() -> None:
    from beam_comfort_ros.cli.play import unsubscribed_warning

    assert unsubscribed_warning(["/speed", "/a"], 2, 1.0) == (
        "beam-comfort play: warning: nobody subscribes to /a, /speed after 1 s; playing "
        "anyway (the messages are lost)")
    assert unsubscribed_warning(["/speed"], 3, 2.5).startswith(
        "beam-comfort play: warning: no subscriber on /speed after 2.5 s;")


def test_record_stopped_by_sigterm_exits_0(tmp_path: Path, children, domain_id: int) -> None:
    import signal

    rec = children([BEAM_COMFORT, "record", str(tmp_path / "rec"), "--quiet"],
                   ros_env(domain_id), "record")
    time.sleep(2.0)
    assert rec.stop(signal.SIGTERM) == 0, rec.stderr
    assert (tmp_path / "rec" / "metadata.yaml").exists()  # closed cleanly
    assert "Traceback" not in rec.stderr


def test_a_tool_session_gives_rcl_no_command_line(domain_id: int, monkeypatch) -> None:
    """play's own ``--remap FROM:=TO`` is not a ROS argument: rcl must not see the tool's
    command line (it applied such rules as global remaps, with a deprecation warning, so a
    swap of two topics did nothing and a chain applied twice)."""
    from sensor_msgs.msg import Imu

    from beam_comfort_ros.ros.session import tool_session

    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    monkeypatch.setattr("sys.argv", ["beam-comfort", "play", "bag", "--remap",
                                     "/journal_box/front/imu:=/journal_box/rear/imu"])
    with tool_session("beam_comfort_test_tool") as (node, _):
        pub = node.create_publisher(Imu, "/journal_box/front/imu", 10)
        assert pub.topic_name == "/journal_box/front/imu"
