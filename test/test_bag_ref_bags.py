"""Every real rosbag2 bag in ref-bags/ is read; our files have the same structure."""

from __future__ import annotations

import glob
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from ref_paths import REF_BAGS
from std_msgs.msg import String

from beam_comfort_ros.bag import cdr
from beam_comfort_ros.bag.reader import BagReader, iter_typed
from beam_comfort_ros.bag.writer import BagWriter

REF = REF_BAGS
REF_BAGS = sorted(glob.glob(str(REF / "*.mcap"))) + [str(REF / "talker"),
                                                      str(REF / "talker" / "talker.mcap")]


def _mcap_of(path: str) -> str:
    p = Path(path)
    return str(next(p.glob("*.mcap"))) if p.is_dir() else path


def _mcap_view(path: str) -> tuple[dict[str, tuple[str, int]], list[tuple[str, int, bytes]]]:
    """Topics and messages as the mcap package's own reader sees them."""
    with open(_mcap_of(path), "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        counts = summary.statistics.channel_message_counts
        topics = {c.topic: (summary.schemas[c.schema_id].name, counts.get(c.id, 0))
                  for c in summary.channels.values()}
        messages = [(ch.topic, m.log_time, m.data)
                    for _, ch, m in reader.iter_messages(log_time_order=False)]
    return topics, messages


@pytest.mark.parametrize("path", REF_BAGS)
def test_every_ref_bag_is_read(path: str) -> None:
    reader = BagReader(path)
    assert reader.problems == []
    topics, messages = _mcap_view(path)
    assert {k: (v.msgtype, v.message_count) for k, v in reader.topics.items()} == topics
    assert [(m.topic, m.log_time_ns, m.data) for m in reader.messages()] == messages
    assert reader.start_time_ns == min(t for _, t, _ in messages)
    for info in reader.topics.values():
        assert info.offered_qos_profiles, info.name  # integer enums parsed
        assert info.offered_qos_text


def test_unknown_types_are_skipped_and_listed() -> None:
    """cdr_test_0 holds test_msgs types, which are not installed here: skipped, said so."""
    reader = BagReader(REF / "cdr_test_0.mcap")
    typed = list(iter_typed(reader))
    assert typed == []
    assert sorted(reader.problems) == [
        "topic /array_topic: type test_msgs/msg/Arrays is not installed; 4 messages skipped",
        "topic /test_topic: type test_msgs/msg/BasicTypes is not installed; 3 messages "
        "skipped"]


def test_talker_contents() -> None:
    reader = BagReader(REF / "talker")
    assert reader.metadata is not None and reader.metadata["version"] == 4
    assert reader.files == [REF / "talker" / "talker.mcap"]
    texts = [deserialize_message(m.data, String).data for m in reader.messages(["/topic"])]
    assert texts == [f"Hello, world! {i}" for i in range(10)]  # the demo talker counts
    typed = list(iter_typed(reader))
    assert len(typed) == 20 and reader.problems == []
    assert reader.duration_ns == reader.metadata["duration"]["nanoseconds"]


def test_no_ref_bag_holds_the_input_types() -> None:
    """Said plainly: the reference bags have no Imu or TwistStamped topic, so the fast decoders
    are checked against rclpy on our own bags (test_cdr.py)."""
    types = {t.msgtype for p in REF_BAGS for t in BagReader(p).topics.values()}
    assert cdr.IMU_TYPE not in types and cdr.TWIST_STAMPED_TYPE not in types
    assert "rcl_interfaces/msg/Log" in types


def test_our_file_has_the_record_structure_of_a_rosbag2_file(tmp_path: Path) -> None:
    """Record kinds in the data section and summary: those of rosbag2's only_topics bag."""
    from mcap.records import Chunk, DataEnd, Footer, Header, Metadata
    from mcap.stream_reader import StreamReader

    with BagWriter(tmp_path / "ours") as bag:
        bag.add_topic("/rosout", "rcl_interfaces/msg/Log")
        bag.write("/rosout", b"\x00\x01\x00\x00" + b"\x00" * 40, 1)

    def kinds(path: str) -> list[str]:
        with open(path, "rb") as fh:
            names = [type(r).__name__ for r in StreamReader(fh, emit_chunks=True).records]
        # collapse repeats: the sequence of record kinds
        return [n for i, n in enumerate(names) if i == 0 or names[i - 1] != n]

    ours = kinds(str(tmp_path / "ours" / "ours_0.mcap"))
    ref = kinds(str(REF / "only_topics.mcap"))
    assert ours[0] == ref[0] == Header.__name__
    assert ours[-1] == ref[-1] == Footer.__name__
    for needed in (Chunk, Metadata, DataEnd):
        assert needed.__name__ in ours and needed.__name__ in ref
    summary_kinds = ("Schema", "Channel", "Statistics", "ChunkIndex", "MetadataIndex",
                     "SummaryOffset")
    assert [k for k in ours if k in summary_kinds] == [k for k in ref if k in summary_kinds]
