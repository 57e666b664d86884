"""``beam-comfort play`` and ``beam-comfort record`` over real localhost DDS, as separate
processes: what is recorded is what was played (topics, types, counts, payloads, order),
paced by the rate, with ``/clock`` in the bag's time range; remaps, topic selection and start
offset."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from conftest import BEAM_COMFORT, ros_env

from beam_comfort_ros.bag import cdr
from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.bag.schemas import RELIABLE_QOS, SENSOR_DATA_QOS
from beam_comfort_ros.bag.writer import BagWriter

T0_NS = 1_700_000_000_000_000_000
IMU_HZ = 1000
SECONDS = 2.0
SPEED_HZ = 10


def make_bag(path: Path) -> None:
    """Two journal boxes at 1 kHz, a speed topic at 10 Hz, interleaved by time."""
    rng = np.random.default_rng(7)
    n = int(IMU_HZ * SECONDS)
    stamps = T0_NS + np.arange(n, dtype=np.int64) * (1_000_000_000 // IMU_HZ)
    front = cdr.encode_imu_batch(stamps, "front", 9.81 + rng.normal(size=n))
    rear = cdr.encode_imu_batch(stamps, "rear", 9.81 + rng.normal(size=n))
    sp_stamps = T0_NS + np.arange(int(SECONDS * SPEED_HZ), dtype=np.int64) * 100_000_000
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
    assert rec.stop() == 0, rec.stderr
    assert "Traceback" not in rec.stderr + play.stderr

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
    # Pacing: 2 s of bag at rate 2 arrive over about 1 s of wall time.
    logs = np.array([m.log_time_ns for m in got["/journal_box/front/imu"]]) / 1e9
    span = logs[-1] - logs[0]
    assert 0.8 < span < 1.6, span
    # /clock: monotonic bag time inside the bag's range, ~100 Hz of wall time or more.
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock

    clocks = [deserialize_message(m.data, Clock).clock for m in got["/clock"]]
    ns = np.array([c.sec * 1_000_000_000 + c.nanosec for c in clocks])
    assert np.all(np.diff(ns) > 0)
    assert ns[0] >= played.start_time_ns and ns[-1] <= played.end_time_ns
    assert len(ns) >= 80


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
    assert rec.stop() == 0, rec.stderr
    got = by_topic(BagReader(out))
    assert set(got) == {"/train/speed"}
    want = [m for m in BagReader(src).messages(["/speed"])
            if m.log_time_ns >= T0_NS + 1_000_000_000]
    assert len(want) == int(SPEED_HZ * (SECONDS - 1.0))
    assert [m.data for m in got["/train/speed"]] == [m.data for m in want]
