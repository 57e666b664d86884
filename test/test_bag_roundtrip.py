"""BagWriter -> BagReader round trips, file structure, damaged files and user errors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from rclpy.serialization import deserialize_message, serialize_message
from ref_paths import REF_BAGS
from sensor_msgs.msg import JointState

from beam_comfort_ros.bag import cdr, schemas
from beam_comfort_ros.bag.reader import BagReader, iter_typed
from beam_comfort_ros.bag.writer import BagWriter
from beam_comfort_ros.core.errors import BagError

T0 = 1_700_000_000_000_000_000
FRONT, SPEED, STATE = "/journal_box/front/imu", "/speed", "/comfort/profile"


def _write_example(path: Path, n: int = 2000, **kw) -> list[tuple[str, int, bytes]]:
    """A bag of three topics; returns what was written, in order."""
    rng = np.random.default_rng(0)
    written = []
    with BagWriter(path, **kw) as bag:
        bag.add_topic(FRONT, "sensor_msgs/msg/Imu")
        bag.add_topic(SPEED, "geometry_msgs/TwistStamped")
        bag.add_topic(STATE, "sensor_msgs/msg/JointState")
        stamps = T0 + np.arange(n, dtype=np.int64) * 1_000_000
        imu = cdr.encode_imu_batch(stamps, "front", rng.normal(size=n))
        for i in range(n):
            bag.write(FRONT, imu[i], int(stamps[i]))
            written.append((FRONT, int(stamps[i]), imu[i]))
            if i % 100 == 0:
                data = cdr.encode_twist_stamped(int(stamps[i]), "", 20.0 + i)
                bag.write(SPEED, data, int(stamps[i]), publish_time_ns=int(stamps[i]) + 5)
                written.append((SPEED, int(stamps[i]), data))
            if i % 500 == 0:
                js = JointState(name=["x=0m"], position=[0.0], effort=[float(i)])
                data = bytes(serialize_message(js))
                bag.write(STATE, data, int(stamps[i]))
                written.append((STATE, int(stamps[i]), data))
    return written


def test_round_trip_directory(tmp_path: Path) -> None:
    written = _write_example(tmp_path / "run")
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["metadata.yaml",
                                                                     "run_0.mcap"]
    reader = BagReader(tmp_path / "run")
    assert reader.problems == []
    assert {k: (v.msgtype, v.message_count) for k, v in reader.topics.items()} == {
        FRONT: ("sensor_msgs/msg/Imu", 2000), SPEED: ("geometry_msgs/msg/TwistStamped", 20),
        STATE: ("sensor_msgs/msg/JointState", 4)}
    got = list(reader.messages())
    assert [(m.topic, m.log_time_ns, m.data) for m in got] == written
    assert reader.start_time_ns == T0 and reader.end_time_ns == T0 + 1999 * 1_000_000
    speed = [m for m in got if m.topic == SPEED]
    assert [m.publish_time_ns - m.log_time_ns for m in speed] == [5] * 20
    assert [m.sequence for m in speed] == list(range(20))
    assert reader.topics[FRONT].type_hash == schemas.type_hash("sensor_msgs/msg/Imu")
    assert reader.topics[FRONT].offered_qos_profiles[0].reliability == "best_effort"
    assert reader.topics[SPEED].offered_qos_profiles[0].reliability == "reliable"
    # only some topics
    assert [m.data for m in reader.messages([SPEED])] == [d for t, _, d in written
                                                          if t == SPEED]
    # the chunk-wise API gives the same messages per topic, in order
    per_topic: dict[str, list[bytes]] = {}
    for batch in reader.message_batches():
        assert batch.log_times_ns.dtype == np.int64 and len(batch.log_times_ns) == len(batch)
        per_topic.setdefault(batch.topic, []).extend(batch.datas)
    for topic in (FRONT, SPEED, STATE):
        assert per_topic[topic] == [d for t, _, d in written if t == topic]
    # typed iteration deserializes with rclpy
    typed = [(m.topic, msg) for m, msg in iter_typed(reader, [STATE])]
    assert [msg.effort[0] for _, msg in typed] == [0.0, 500.0, 1000.0, 1500.0]


def test_write_many_equals_write(tmp_path: Path) -> None:
    stamps = T0 + np.arange(500, dtype=np.int64) * 2_000_000
    datas = cdr.encode_imu_batch(stamps, "rear", np.linspace(-1, 1, 500))
    with BagWriter(tmp_path / "a.mcap", bare_mcap=True) as a:
        a.add_topic(FRONT, "sensor_msgs/msg/Imu")
        for d, s in zip(datas, stamps, strict=True):
            a.write(FRONT, d, int(s))
    with BagWriter(tmp_path / "b.mcap", bare_mcap=True) as b:
        b.add_topic(FRONT, "sensor_msgs/msg/Imu")
        b.write_many(FRONT, datas, stamps)
    ra, rb = BagReader(tmp_path / "a.mcap"), BagReader(tmp_path / "b.mcap")
    assert [(m.log_time_ns, m.data, m.sequence) for m in ra.messages()] == [
        (m.log_time_ns, m.data, m.sequence) for m in rb.messages()]
    assert list(tmp_path.iterdir()) and not (tmp_path / "metadata.yaml").exists()


def test_mcap_structure_like_rosbag2(tmp_path: Path) -> None:
    """What ros2 bag info/play look at, checked with the mcap package's own reader."""
    _write_example(tmp_path / "run")
    with open(tmp_path / "run" / "run_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        meta = list(reader.iter_metadata())
        n_read = sum(1 for _ in reader.iter_messages())
    with open(REF_BAGS / "only_topics.mcap", "rb") as fh:
        ref = make_reader(fh)
        ref_summary = ref.get_summary()
        ref_meta = list(ref.iter_metadata())
    assert header.profile == "ros2"
    stats = summary.statistics
    assert stats.message_count == n_read == 2024
    assert stats.channel_count == 3 and stats.schema_count == 3
    by_topic = {c.topic: c for c in summary.channels.values()}
    assert {t: stats.channel_message_counts[c.id] for t, c in by_topic.items()} == {
        FRONT: 2000, SPEED: 20, STATE: 4}
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        assert set(ch.metadata) == set(next(iter(ref_summary.channels.values())).metadata)
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
        assert schemas.parse_qos_profiles(ch.metadata["offered_qos_profiles"])
        sch = summary.schemas[ch.schema_id]
        assert sch.encoding == "ros2msg" and "/msg/" in sch.name
        assert sch.data.decode() == schemas.message_definition(sch.name)
    assert summary.chunk_indexes and all(c.compression == "zstd"
                                         for c in summary.chunk_indexes)
    assert stats.chunk_count == len(summary.chunk_indexes)
    assert [m.name for m in meta] == ["rosbag2"] and ref_meta[-1].name == "rosbag2"
    assert set(meta[0].metadata) == set(ref_meta[-1].metadata) == {"serialized_metadata"}
    inner = yaml.safe_load(meta[0].metadata["serialized_metadata"])
    on_disk = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    assert inner == on_disk["rosbag2_bagfile_information"]
    # every key rosbag2 (v8) put in the ref bag's serialized metadata is there
    ref_inner = yaml.safe_load(ref_meta[-1].metadata["serialized_metadata"])
    assert set(ref_inner) <= set(inner)
    assert set(ref_inner["topics_with_message_count"][0]["topic_metadata"]) <= set(
        inner["topics_with_message_count"][0]["topic_metadata"])


def test_metadata_yaml_fields(tmp_path: Path) -> None:
    _write_example(tmp_path / "run")
    doc = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    talker = yaml.safe_load((REF_BAGS / "talker" / "metadata.yaml").read_text())
    info = doc["rosbag2_bagfile_information"]
    assert set(talker["rosbag2_bagfile_information"]) <= set(info)
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["run_0.mcap"]
    assert info["message_count"] == 2024
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == 1999 * 1_000_000
    assert info["files"] == [{"path": "run_0.mcap", "starting_time": info["starting_time"],
                              "duration": info["duration"], "message_count": 2024}]
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["ros_distro"] == "jazzy" and "custom_data" in info
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {n: t["message_count"] for n, t in topics.items()} == {FRONT: 2000, SPEED: 20,
                                                                  STATE: 4}
    front = topics[FRONT]["topic_metadata"]
    assert front["type"] == "sensor_msgs/msg/Imu" and front["serialization_format"] == "cdr"
    assert front["type_description_hash"] == schemas.type_hash("sensor_msgs/msg/Imu")
    qos = front["offered_qos_profiles"]  # version 9: a list of mappings with string enums
    assert isinstance(qos, list) and qos[0]["reliability"] == "best_effort"
    assert qos[0]["history"] == "unknown" and qos[0]["durability"] == "volatile"


#: How metadata version 9 (ours) differs in type from the older versions of the reference bags:
#: ``offered_qos_profiles`` became a YAML list of mappings instead of a string holding YAML,
#: and the QoS enums strings (``best_effort``) instead of integers.
_V9_TYPE_CHANGES = {
    "topics_with_message_count[].topic_metadata.offered_qos_profiles": (str, list),
    **{f"topics_with_message_count[].topic_metadata.offered_qos_profiles[].{key}": (int, str)
       for key in ("history", "reliability", "durability", "liveliness")},
}
#: Keys that must carry the same value as in a bag rosbag2 wrote to MCAP.
_SAME_VALUE = {"storage_identifier", "compression_format", "compression_mode",
               "serialization_format"}


def _compare_structure(ref: object, ours: object, path: str, diffs: list[str],
                       extra: set[str]) -> None:
    """Compare ``ours`` with ``ref`` key by key: same keys, same types (``_V9_TYPE_CHANGES``
    aside), the values of ``_SAME_VALUE`` equal; keys only in ``ours`` go to ``extra``."""
    changed = _V9_TYPE_CHANGES.get(path)
    if changed is not None and (type(ref), type(ours)) == changed:
        if isinstance(ref, str):  # the older string form holds the same YAML
            ref = yaml.safe_load(ref)
        else:
            return
    if type(ref) is not type(ours):
        diffs.append(f"{path}: {type(ours).__name__} where rosbag2 has {type(ref).__name__}")
    elif isinstance(ref, dict):
        assert isinstance(ours, dict)
        for key, value in ref.items():
            where = f"{path}.{key}" if path else key
            if key not in ours:
                diffs.append(f"{where}: missing")
                continue
            if key in _SAME_VALUE and ours[key] != value:
                diffs.append(f"{where}: {ours[key]!r} where rosbag2 has {value!r}")
            _compare_structure(value, ours[key], where, diffs, extra)
        extra.update(f"{path}.{key}" if path else key for key in ours if key not in ref)
    elif isinstance(ref, list):
        assert isinstance(ours, list)
        if ref and not ours:
            diffs.append(f"{path}: empty where rosbag2 has {len(ref)} elements")
        for r in ref:  # every element has the layout of every reference element
            for o in ours:
                _compare_structure(r, o, f"{path}[]", diffs, extra)


def test_metadata_yaml_matches_rosbag2_key_by_key(tmp_path: Path) -> None:
    """Our metadata.yaml against ones rosbag2 wrote: the talker bag's file (version 4) and the
    serialized metadata of only_topics.mcap (version 8). Every key rosbag2 writes is there
    with the same type and nesting; what version 9 adds or changes is named, nothing else."""
    _write_example(tmp_path / "run")
    text = (tmp_path / "run" / "metadata.yaml").read_text()
    ours = yaml.safe_load(text)
    assert text == yaml.safe_dump(ours, sort_keys=False, default_flow_style=False,
                                  width=2**31 - 1)  # written by safe_dump, keys in order
    talker = yaml.safe_load((REF_BAGS / "talker" / "metadata.yaml").read_text())
    assert list(ours) == list(talker) == ["rosbag2_bagfile_information"]
    ours = ours["rosbag2_bagfile_information"]
    diffs: list[str] = []
    extra: set[str] = set()
    _compare_structure(talker["rosbag2_bagfile_information"], ours, "", diffs, extra)
    assert diffs == []
    assert extra == {"files", "custom_data", "ros_distro",  # added by rosbag2 after version 4
                     "topics_with_message_count[].topic_metadata.type_description_hash"}

    with open(REF_BAGS / "only_topics.mcap", "rb") as fh:
        ref_meta = [m for m in make_reader(fh).iter_metadata() if m.name == "rosbag2"]
    v8 = yaml.safe_load(ref_meta[-1].metadata["serialized_metadata"])
    assert v8["version"] == 8
    diffs, extra = [], set()
    _compare_structure(v8, ours, "", diffs, extra)
    assert diffs == [] and extra == set()
    # the comparison does see a wrong type, a missing key and a changed value
    info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    info["message_count"] = str(info["message_count"])
    del info["files"][0]["duration"]
    info["topics_with_message_count"][0]["topic_metadata"]["serialization_format"] = "ros1"
    diffs, extra = [], set()
    _compare_structure(v8, info, "", diffs, extra)
    assert sorted(set(diffs)) == [  # (each reference topic entry reports the one changed)
        "files[].duration: missing", "message_count: str where rosbag2 has int",
        "topics_with_message_count[].topic_metadata.serialization_format: 'ros1' where "
        "rosbag2 has 'cdr'"]


def test_writer_refuses_to_clobber(tmp_path: Path) -> None:
    _write_example(tmp_path / "run", n=10)
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "run")
    _write_example(tmp_path / "run", n=20, overwrite=True)
    assert BagReader(tmp_path / "run").topics[FRONT].message_count == 20
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(BagError, match="not a bag directory"):
        BagWriter(tmp_path / "other", overwrite=True)
    # a bag beside a file of another kind: refused before any of the bag's files is removed
    (tmp_path / "run" / "zz_notes.txt").write_text("x")
    before = sorted(p.name for p in (tmp_path / "run").iterdir())
    with pytest.raises(BagError, match=r"not a bag directory \(zz_notes.txt in it\)"):
        BagWriter(tmp_path / "run", overwrite=True)
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == before
    # an empty directory is taken as a new one, without overwrite
    (tmp_path / "empty").mkdir()
    _write_example(tmp_path / "empty", n=5)
    assert BagReader(tmp_path / "empty").topics[FRONT].message_count == 5
    with BagWriter(tmp_path / "t.mcap", bare_mcap=True) as bag:
        bag.add_topic(FRONT, "sensor_msgs/msg/Imu")
        with pytest.raises(BagError, match="not declared"):
            bag.write("/nope", b"", 0)
        with pytest.raises(BagError, match="already declared"):
            bag.add_topic(FRONT, "sensor_msgs/msg/JointState")


def _chunk_spans(path: Path) -> list[tuple[int, int, int]]:
    """(start offset, length, message count) of each chunk, from the intact file."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    spans = []
    for ci in summary.chunk_indexes:
        with open(path, "rb") as fh:
            count = sum(1 for _ in make_reader(fh).iter_messages(
                starting_at=ci.message_start_time, ending_at=ci.message_end_time))
        spans.append((ci.chunk_start_offset, ci.chunk_length, count))
    return spans


def _write_chunked_imu_bag(path: Path) -> list[bytes]:
    """A bare .mcap of 3000 front Imu messages in 64 KiB chunks; returns the payloads."""
    stamps = T0 + np.arange(3000, dtype=np.int64) * 1_000_000
    datas = cdr.encode_imu_batch(stamps, "front", np.arange(3000, dtype=float))
    with BagWriter(path, bare_mcap=True, chunk_size=64 * 1024) as bag:
        bag.add_topic(FRONT, "sensor_msgs/msg/Imu")
        bag.write_many(FRONT, datas, stamps)
    return datas


def test_truncated_file_recovers_everything_before_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "cut.mcap"
    datas = _write_chunked_imu_bag(path)
    spans = _chunk_spans(path)
    assert len(spans) >= 6
    start, length, _ = spans[4]
    cut = start + length // 2  # in the middle of the fifth chunk
    blob = path.read_bytes()[:cut]
    path.write_bytes(blob)
    expected = sum(c for _, _, c in spans[:4])
    reader = BagReader(path)
    got = list(reader.messages())
    assert [m.data for m in got] == datas[:expected]
    assert reader.topics[FRONT].message_count == expected
    assert any(f"truncated at byte {cut}" in p and f"read {expected} messages" in p
               for p in reader.problems), reader.problems
    # mcap's own stream reader yields the same messages before it gives up at the cut
    stream_msgs = []
    with pytest.raises(Exception):  # noqa: B017, PT011 - whatever mcap raises at the cut
        for record in StreamReader(BytesIOFile(blob)).records:
            if type(record).__name__ == "Message":
                stream_msgs.append(record.data)
    assert stream_msgs == datas[:expected]


class BytesIOFile:
    """A readable stream over bytes (what StreamReader wants)."""

    def __init__(self, blob: bytes) -> None:
        import io

        self._io = io.BytesIO(blob)

    def read(self, n: int = -1) -> bytes:
        return self._io.read(n)


def test_corrupt_chunk_is_skipped_and_reported(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    datas = _write_chunked_imu_bag(path)
    spans = _chunk_spans(path)
    start, length, lost = spans[2]
    blob = bytearray(path.read_bytes())
    middle = start + length // 2
    blob[middle:middle + 64] = bytes(64)  # zero a stretch of compressed data
    path.write_bytes(bytes(blob))
    before = sum(c for _, _, c in spans[:2])
    expected = datas[:before] + datas[before + lost:]
    for reader in (BagReader(path), ):
        got = [m.data for m in reader.messages()]
        assert got == expected
        assert any(f"chunk at byte {start}" in p and f"{lost} messages lost" in p
                   for p in reader.problems), reader.problems
    batches = BagReader(path)
    assert sum(len(b) for b in batches.message_batches()) == len(expected)
    # the same damage in a file without summary (cut after the last chunk)
    cut = spans[-1][0] + spans[-1][1] - 10
    path.write_bytes(bytes(blob[:cut]))
    reader = BagReader(path)
    assert [m.data for m in reader.messages()] == expected[:len(expected) - spans[-1][2]]
    assert any(f"chunk at byte {start}" in p for p in reader.problems)
    assert any("truncated" in p for p in reader.problems)


_KILLED_WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from beam_comfort_ros.bag import cdr
    from beam_comfort_ros.bag.writer import BagWriter
    w = BagWriter(sys.argv[1], chunk_size=32 * 1024)
    w.add_topic("/journal_box/front/imu", "sensor_msgs/msg/Imu")
    i = 0
    while True:
        stamps = 1_700_000_000_000_000_000 + (i + np.arange(100)) * 1_000_000
        w.write_many("/journal_box/front/imu",
                     cdr.encode_imu_batch(stamps, "front", (i + np.arange(100)).astype(float)),
                     stamps)
        i += 100
        if i == 3000:
            print("ready", flush=True)
        time.sleep(0.001)
""")


def test_writer_killed_leaves_a_readable_file(tmp_path: Path) -> None:
    bag = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(bag)],
                            stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)  # no DDS in this process: nothing left in /dev/shm
        proc.wait(timeout=10)
    assert not (bag / "metadata.yaml").exists()
    reader = BagReader(bag)
    assert any("no metadata.yaml" in p for p in reader.problems)
    assert any("truncated" in p or "no summary" in p for p in reader.problems)
    got = list(reader.messages())
    n = len(got)
    # 3000 messages (>= 30 chunks of 32 KiB) were written before "ready": at most the chunk
    # being filled is lost, and what is read is the exact prefix of what was written
    assert n >= 3000 - 110
    accel = cdr.decode_imu_batch([m.data for m in got]).accel_mps2[:, 2]
    assert accel.tolist() == list(map(float, range(n)))


def test_user_errors_are_one_line(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "readme.txt").write_text("no bag here")
    (tmp_path / "text.mcap").write_text("this is not mcap")
    cases = {tmp_path / "missing": "no such file",
             tmp_path / "empty": "without metadata.yaml and without .mcap",
             tmp_path / "junk": "without metadata.yaml and without .mcap",
             tmp_path / "text.mcap": "not an MCAP file"}
    for path, words in cases.items():
        with pytest.raises(BagError) as info:
            BagReader(path)
        message = str(info.value)
        assert words in message and str(path) in message and "\n" not in message


def test_metadata_listing_only_missing_files_names_them_and_the_folders_files(
        tmp_path: Path, capsys) -> None:
    """A storage file renamed after recording: the error names the listed file and the file
    that is there, and says what to do; exit 1 from the command line."""
    from beam_comfort_ros.cli.main import main

    _write_example(tmp_path / "run", n=50)
    (tmp_path / "run" / "run_0.mcap").rename(tmp_path / "run" / "renamed.mcap")
    with pytest.raises(BagError) as info:
        BagReader(tmp_path / "run")
    assert str(info.value) == (
        f"{tmp_path / 'run'}: none of the files listed in metadata.yaml exists (it lists "
        "run_0.mcap); the folder holds renamed.mcap: rename it back, or remove metadata.yaml "
        "to read the folder's files")
    assert main(["replay", str(tmp_path / "run"), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "it lists run_0.mcap" in err and "the folder holds renamed.mcap" in err
    assert err.count("\n") == 1


def test_missing_listed_files_are_named_up_to_three(tmp_path: Path) -> None:
    _write_example(tmp_path / "run", n=50)
    meta = tmp_path / "run" / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    doc["rosbag2_bagfile_information"]["relative_file_paths"] = [f"run_{i}.mcap"
                                                                 for i in range(5)]
    meta.write_text(yaml.safe_dump(doc))
    (tmp_path / "run" / "run_0.mcap").unlink()
    for name in ("a.mcap", "b.db3"):
        (tmp_path / "run" / name).write_bytes(b"")
    with pytest.raises(BagError) as info:
        BagReader(tmp_path / "run")
    assert ("(it lists run_0.mcap, run_1.mcap, run_2.mcap and 2 more); the folder holds "
            "a.mcap, b.db3: rename them back, or remove metadata.yaml") in str(info.value)
    (tmp_path / "run" / "a.mcap").unlink()
    (tmp_path / "run" / "b.db3").unlink()
    with pytest.raises(BagError) as info:
        BagReader(tmp_path / "run")
    assert str(info.value).endswith("and 2 more); the folder holds no .mcap or .db3 file")
    doc["rosbag2_bagfile_information"]["relative_file_paths"] = []
    meta.write_text(yaml.safe_dump(doc))
    with pytest.raises(BagError, match=r"\(its relative_file_paths is empty\)"):
        BagReader(tmp_path / "run")


@pytest.mark.parametrize(("text", "words"), [
    ("", "metadata.yaml is empty (remove it to read the folder's .mcap or .db3 files)"),
    ("  \n# only a comment\n", "metadata.yaml is empty"),
    ("foo: 1\nbar: 2\n", "metadata.yaml has no rosbag2_bagfile_information mapping (its "
     "keys: foo, bar)"),
    ("- 1\n", "metadata.yaml has no rosbag2_bagfile_information mapping (it holds a list)"),
    ("rosbag2_bagfile_information:\n", "has no rosbag2_bagfile_information mapping (it "
     "holds None)"),
    ("rosbag2_bagfile_information:\n  version: 9\n",
     "metadata.yaml has no relative_file_paths list in rosbag2_bagfile_information (found "
     "None)"),
    ("rosbag2_bagfile_information: [\n", "not a rosbag2 metadata file (while parsing"),
])
def test_malformed_metadata_yaml_says_what_is_wrong(tmp_path: Path, capsys, text: str,
                                                    words: str) -> None:
    from beam_comfort_ros.cli.main import main

    _write_example(tmp_path / "run", n=50)
    (tmp_path / "run" / "metadata.yaml").write_text(text)
    with pytest.raises(BagError) as info:
        BagReader(tmp_path / "run")
    message = str(info.value)
    assert words in message and str(tmp_path / "run") in message and "\n" not in message
    assert "NoneType" not in message and "subscriptable" not in message
    assert main(["replay", str(tmp_path / "run"), "--out", str(tmp_path / "out")]) == 1
    assert words in capsys.readouterr().err


def test_metadata_yaml_given_as_the_bag_reads_its_folder(tmp_path: Path) -> None:
    from beam_comfort_ros.bag.storage import bag_root, open_bag, resolve_bag

    written = _write_example(tmp_path / "run", n=300)
    meta = tmp_path / "run" / "metadata.yaml"
    assert bag_root(meta) == tmp_path / "run"
    assert resolve_bag(meta) == resolve_bag(tmp_path / "run")
    for reader in (BagReader(meta), open_bag(meta), open_bag(str(meta))):
        assert reader.path == tmp_path / "run"
        assert [m.data for m in reader.messages()] == [d for _, _, d in written]
        assert reader.problems == []
    # a metadata.yaml that does not exist is a missing path, named as given
    with pytest.raises(BagError, match="no such file"):
        BagReader(tmp_path / "other" / "metadata.yaml")


def test_directory_without_metadata_reads_the_mcap(tmp_path: Path) -> None:
    written = _write_example(tmp_path / "run", n=300)
    (tmp_path / "run" / "metadata.yaml").unlink()
    reader = BagReader(tmp_path / "run")
    assert [m.data for m in reader.messages()] == [d for _, _, d in written]
    assert reader.problems == [f"{tmp_path / 'run'}: no metadata.yaml; reading run_0.mcap"]


def test_integer_qos_enums_in_a_bag(tmp_path: Path) -> None:
    numeric = "- history: 1\n  depth: 10\n  reliability: 2\n  durability: 2\n  liveliness: 1"
    with BagWriter(tmp_path / "q") as bag:
        bag.add_topic(FRONT, "sensor_msgs/msg/Imu", offered_qos_profiles=numeric)
        bag.write(FRONT, cdr.encode_imu(T0, "f", 1.0), T0)
    reader = BagReader(tmp_path / "q")
    (profile,) = reader.topics[FRONT].offered_qos_profiles
    assert (profile.history, profile.depth, profile.reliability) == ("keep_last", 10,
                                                                     "best_effort")
    assert reader.topics[FRONT].offered_qos_text == numeric
    msg = deserialize_message(next(reader.messages()).data,
                              __import__("sensor_msgs.msg", fromlist=["Imu"]).Imu)
    assert msg.linear_acceleration.z == 1.0


def test_record_walk_equals_message_index_path(tmp_path: Path, monkeypatch) -> None:
    """Chunks are located through their message index; walking the records gives the same."""
    from beam_comfort_ros.bag import reader as reader_module

    _write_example(tmp_path / "run", n=3000, chunk_size=32 * 1024)
    fast = [(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence, m.data)
            for m in BagReader(tmp_path / "run").messages()]
    monkeypatch.setattr(reader_module, "_read_message_index", lambda *a: None)
    walked = [(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence, m.data)
              for m in BagReader(tmp_path / "run").messages()]
    assert len(fast) == 3000 + 30 + 6 and fast == walked
