"""Writing a bag in rosbag2's sqlite3 storage (schema version 4, as rosbag2 Jazzy writes it)
from the messages of another bag: what ``ros2 bag convert`` to sqlite3 gives, for tests."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import yaml

from beam_comfort_ros.bag import schemas
from beam_comfort_ros.bag.storage import open_bag

#: the tables of rosbag2_storage_sqlite3 (sqlite_storage.cpp), schema version 4
DDL = """
CREATE TABLE schema(schema_version INTEGER PRIMARY KEY,ros_distro TEXT NOT NULL);
CREATE TABLE metadata(id INTEGER PRIMARY KEY,metadata_version INTEGER NOT NULL,
                      metadata TEXT NOT NULL);
CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,
                    serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL,
                    type_description_hash TEXT NOT NULL);
CREATE TABLE message_definitions(id INTEGER PRIMARY KEY,topic_type TEXT NOT NULL,
                                 encoding TEXT NOT NULL,
                                 encoded_message_definition TEXT NOT NULL,
                                 type_description_hash TEXT NOT NULL);
CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,
                      timestamp INTEGER NOT NULL, data BLOB NOT NULL);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
"""


def convert_to_sqlite3(src: str | Path, out: Path, *, metadata_yaml: bool = True) -> Path:
    """Write the messages of bag ``src`` as the sqlite3 bag directory ``out``
    (``out/<name>_0.db3`` and, with ``metadata_yaml``, ``out/metadata.yaml``)."""
    reader = open_bag(src)
    out.mkdir(parents=True)
    db = out / f"{out.name}_0.db3"
    con = sqlite3.connect(db)
    con.executescript(DDL)
    con.execute("INSERT INTO schema VALUES (4, 'jazzy')")
    ids = {}
    for i, (name, info) in enumerate(reader.topics.items(), start=1):
        ids[name] = i
        con.execute("INSERT INTO topics VALUES (?, ?, ?, 'cdr', ?, ?)",
                    (i, name, info.msgtype, info.offered_qos_text, info.type_hash))
        con.execute("INSERT INTO message_definitions VALUES (?, ?, 'ros2msg', ?, ?)",
                    (i, info.msgtype, schemas.message_definition(info.msgtype),
                     info.type_hash))
    con.executemany("INSERT INTO messages(topic_id, timestamp, data) VALUES (?, ?, ?)",
                    ((ids[m.topic], m.log_time_ns, m.data) for m in reader.messages()))
    info = {
        "version": 9, "storage_identifier": "sqlite3",
        "duration": {"nanoseconds": reader.duration_ns},
        "starting_time": {"nanoseconds_since_epoch": reader.start_time_ns or 0},
        "message_count": reader.message_count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msgtype,
                                "serialization_format": "cdr",
                                "offered_qos_profiles": t.offered_qos_text,
                                "type_description_hash": t.type_hash},
             "message_count": t.message_count} for t in reader.topics.values()],
        "compression_format": "", "compression_mode": "",
        "relative_file_paths": [db.name],
    }
    text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
    con.execute("INSERT INTO metadata VALUES (1, 9, ?)", (text,))
    con.commit()
    con.close()
    if metadata_yaml:
        (out / "metadata.yaml").write_text(text)
    return out
