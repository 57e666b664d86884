"""rosbag2 sqlite3 storage: the real rosbag2 bags of test/data/ref-bags-sqlite3/, and a journal-box
bag in sqlite3 storage that replays exactly as its MCAP twin."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest
from ref_paths import REF_BAGS_SQLITE3
from sqlite3_bags import convert_to_sqlite3

from beam_comfort_ros.bag.reader import BagReader, iter_typed
from beam_comfort_ros.bag.sqlite3_reader import Sqlite3Reader
from beam_comfort_ros.bag.storage import open_bag
from beam_comfort_ros.cli.main import main
from beam_comfort_ros.cli.synth import write_bag
from beam_comfort_ros.core.errors import BagError
from beam_comfort_ros.core.synth import synthesize

DATA = REF_BAGS_SQLITE3
SETS = ["--set", "estimation.window_s=12", "--set", "estimation.segment_s=2"]


def test_talker_bag_reads_as_rosbag2_wrote_it() -> None:
    reader = open_bag(DATA / "talker")
    assert isinstance(reader, Sqlite3Reader)
    assert reader.problems == []
    assert {n: (t.msgtype, t.message_count) for n, t in reader.topics.items()} == {
        "/topic": ("std_msgs/msg/String", 10), "/rosout": ("rcl_interfaces/msg/Log", 10),
        "/parameter_events": ("rcl_interfaces/msg/ParameterEvent", 0)}
    # metadata.yaml says: starting time and duration
    assert reader.start_time_ns == 1585866235112411371
    assert reader.duration_ns == 4531096768
    # QoS strings with integer enums (metadata version 4) and Foxy's "infinite" durations
    qos = reader.topics["/topic"].offered_qos_profiles
    assert len(qos) == 1 and qos[0].reliability == "reliable"
    assert qos[0].durability == "volatile" and qos[0].history == "unknown"
    assert qos[0].deadline == (9223372036, 854775807)
    assert reader.topics["/rosout"].offered_qos_profiles[0].lifespan == (10, 0)
    texts = [msg.data for _, msg in iter_typed(reader, ["/topic"])]
    assert texts == [f"Hello, world! {i}" for i in range(10)]
    stamps = [m.log_time_ns for m in reader.messages()]
    assert stamps == sorted(stamps) and len(stamps) == 20
    # the WAL-mode database was read without creating files next to it
    assert sorted(p.name for p in (DATA / "talker").iterdir()) == ["metadata.yaml",
                                                                  "talker.db3"]


def test_metadata_yaml_of_a_sqlite3_bag_reads_its_folder() -> None:
    folder = open_bag(DATA / "talker")
    for reader in (open_bag(DATA / "talker" / "metadata.yaml"),
                   Sqlite3Reader(DATA / "talker" / "metadata.yaml")):
        assert isinstance(reader, Sqlite3Reader) and reader.path == DATA / "talker"
        assert reader.problems == [] and reader.duration_ns == folder.duration_ns
        assert [(m.topic, m.data) for m in reader.messages()] == \
            [(m.topic, m.data) for m in folder.messages()]


def test_cdr_test_bag_and_bare_db3_file() -> None:
    folder = open_bag(DATA / "cdr_test")
    bare = open_bag(DATA / "cdr_test" / "cdr_test_0.db3")
    for reader in (folder, bare):
        assert {n: (t.msgtype, t.message_count) for n, t in reader.topics.items()} == {
            "/test_topic": ("test_msgs/msg/BasicTypes", 3),
            "/array_topic": ("test_msgs/msg/Arrays", 4)}
        assert reader.topics["/array_topic"].offered_qos_profiles[0].depth == 4
        assert reader.schema_versions == [4]
        assert "test_msgs/msg/Arrays" in reader.definitions
    assert folder.metadata is not None and folder.metadata["version"] == 7
    # without metadata.yaml, the metadata row stored in the database is used
    assert bare.metadata is not None and bare.metadata["message_count"] == 7
    assert [(m.topic, m.log_time_ns, m.data) for m in folder.messages()] == \
        [(m.topic, m.log_time_ns, m.data) for m in bare.messages()]
    batches = list(folder.message_batches(["/array_topic"]))
    assert sum(len(b) for b in batches) == 4
    assert [d for b in batches for d in b.datas] == \
        [m.data for m in folder.messages(["/array_topic"])]
    # test_msgs is not installed here: counted and reported, not a crash
    assert list(iter_typed(folder)) == []
    assert any("test_msgs/msg/Arrays is not installed; 4 messages" in p
               for p in folder.problems)


def test_bad_sqlite3_inputs_are_one_line_errors(tmp_path: Path) -> None:
    junk = tmp_path / "junk.db3"
    junk.write_bytes(b"not a database at all" * 10)
    other = tmp_path / "other.db3"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE something(x)")
    con.commit()
    con.close()
    bag = tmp_path / "bag"
    shutil.copytree(DATA / "talker", bag)
    text = (bag / "metadata.yaml").read_text().replace("storage_identifier: sqlite3",
                                                       "storage_identifier: rosbag_v2")
    (bag / "metadata.yaml").write_text(text)
    for path, words in ((junk, "not an SQLite database"),
                        (other, "not a rosbag2 sqlite3 bag (no table topics or messages)"),
                        (bag, "storage 'rosbag_v2' is not supported")):
        with pytest.raises(BagError, match="^" + str(path).replace(".", r"\.")) as err:
            open_bag(path)
        assert words in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(BagError, match="is not MCAP"):
        BagReader(DATA / "talker")


def test_damaged_message_table_and_huge_message_are_reported(tmp_path: Path) -> None:
    bag = tmp_path / "talker"
    shutil.copytree(DATA / "talker", bag)
    con = sqlite3.connect(bag / "talker.db3")
    con.execute("INSERT INTO messages(topic_id, timestamp, data) VALUES (3, 1585866239999999999,"
                " zeroblob(2000))")
    con.execute("INSERT INTO messages(topic_id, timestamp, data) VALUES (99, 1, x'00')")
    con.commit()
    con.close()
    reader = Sqlite3Reader(bag, max_message_bytes=1000)
    assert any("1 messages of topic ids [99]" in p for p in reader.problems)
    datas = [m.data for m in reader.messages(["/topic"])]
    assert len(datas) == 10
    assert any("/topic at 1585866239999999999 ns is 2000 bytes, more than 1000" in p
               for p in reader.problems)


def test_rows_rosbag2_does_not_write_are_counted_and_skipped(tmp_path: Path) -> None:
    """A message row whose timestamp is text, or whose data is text (a database edited or
    written by another tool), is skipped and counted; the rest reads. Without rosbag2's NOT
    NULL constraints, NULL stamps and data the same."""
    bag = tmp_path / "talker"
    shutil.copytree(DATA / "talker", bag)
    con = sqlite3.connect(bag / "talker.db3")
    for stamp, data in (("'abc'", "x'00'"), ("1585866239999999999", "'text'")):
        con.execute(f"INSERT INTO messages(topic_id, timestamp, data) VALUES (3, {stamp}, "
                    f"{data})")
    con.commit()
    con.close()
    reader = open_bag(bag)
    assert isinstance(reader.end_time_ns, int)  # only integer stamps bound the bag
    assert len(list(reader.messages(["/topic"]))) == 10
    assert any("2 message rows with a timestamp that is not an integer or data that is not "
               "a blob; skipped" in p for p in reader.problems), reader.problems
    loose = tmp_path / "loose.db3"
    con = sqlite3.connect(loose)
    con.execute("CREATE TABLE topics(id INTEGER, name TEXT, type TEXT, serialization_format "
                "TEXT, offered_qos_profiles TEXT)")
    con.execute("CREATE TABLE messages(id INTEGER, topic_id INTEGER, timestamp INTEGER, "
                "data BLOB)")
    con.execute("INSERT INTO topics VALUES (1, '/topic', 'std_msgs/msg/String', 'cdr', '')")
    con.execute("INSERT INTO messages VALUES (1, 1, NULL, x'0001'), (2, 1, 5, NULL), "
                "(3, 1, 7, x'0001')")
    con.commit()
    con.close()
    reader = open_bag(loose)
    assert [m.log_time_ns for m in reader.messages()] == [7]
    assert any("2 message rows" in p for p in reader.problems), reader.problems


@pytest.fixture(scope="module")
def twins(tmp_path_factory) -> tuple[Path, Path]:
    """A synthetic journal-box recording in MCAP, and the same messages in sqlite3."""
    root = tmp_path_factory.mktemp("twins")
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=7, a_v_m_rad=6e-7)
    mcap = write_bag(rec, root / "mcap")
    return mcap, convert_to_sqlite3(mcap, root / "sqlite3")


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_sqlite3_twin_replays_exactly_as_the_mcap_bag(twins, tmp_path: Path,
                                                      jobs: str) -> None:
    mcap, db3 = twins
    summaries = []
    for name, bag in (("mcap", mcap), ("sqlite3", db3)):
        out = tmp_path / name
        assert main(["replay", str(bag), "--out", str(out), "--no-plots", "--jobs", jobs,
                     *SETS]) == 0
        summaries.append(json.loads((out / "summary.json").read_text()))
    a, b = summaries
    assert a["timeline"] and len(a["timeline"]) >= 10
    assert a["bag"]["files"] != b["bag"]["files"]
    for key in ("positions_m", "final", "timeline", "inputs", "parameters", "notes"):
        assert a[key] == b[key], key
    assert {k: v for k, v in a["bag"].items() if k not in ("path", "files")} == \
        {k: v for k, v in b["bag"].items() if k not in ("path", "files")}
    mcap_out = [(m.topic, m.log_time_ns, m.data) for m in
                BagReader(tmp_path / "mcap" / "comfort").messages()]
    sqlite_out = [(m.topic, m.log_time_ns, m.data) for m in
                  BagReader(tmp_path / "sqlite3" / "comfort").messages()]
    assert mcap_out and mcap_out == sqlite_out


def test_bare_db3_without_metadata_replays(twins, tmp_path: Path, capsys) -> None:
    _, db3 = twins
    bare = tmp_path / "only.db3"
    shutil.copy(next(db3.glob("*.db3")), bare)
    assert main(["replay", str(bare), "--out", str(tmp_path / "o"), "--no-plots",
                 *SETS]) == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["inputs"]["/journal_box/front/imu"]["used"] == 6000


def test_play_reads_a_sqlite3_bag(twins) -> None:
    """What ``beam-comfort play`` takes from a bag (topics, QoS, times, messages in time
    order) before it publishes them; publishing itself is the same code for both storages."""
    import argparse

    from beam_comfort_ros.cli.play import Player, _offered_profiles

    mcap, db3 = twins
    players = [Player(argparse.Namespace(bag=str(b), topics=None), {}) for b in (mcap, db3)]
    a, b = players
    assert sorted(a.topics) == sorted(b.topics) == sorted(
        ["/journal_box/front/imu", "/journal_box/rear/imu", "/speed"])
    for name in a.topics:
        assert a.topics[name].msgtype == b.topics[name].msgtype
        assert _offered_profiles(a.topics[name]) == _offered_profiles(b.topics[name])
    assert a._start_time_ns() == b._start_time_ns() and a._end_time_ns() == b._end_time_ns()
    key = [(m.topic, m.log_time_ns, m.data) for m in a.reader.messages(list(a.topics))]
    got = [(m.topic, m.log_time_ns, m.data) for m in b.reader.messages(list(b.topics))]
    assert sorted(key) == sorted(got)
    times = [t for _, t, _ in got]
    assert times == sorted(times)
