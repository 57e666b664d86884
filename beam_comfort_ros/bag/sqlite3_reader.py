"""Reading rosbag2 bags in ``sqlite3`` storage (``.db3``, the default before ROS 2 Iron).

A ``.db3`` file is an SQLite database with the tables rosbag2 writes (schema versions 1-4):

``topics``
    ``id, name, type, serialization_format, offered_qos_profiles`` and, from schema 4,
    ``type_description_hash``.
``messages``
    ``id, topic_id, timestamp, data``: one row per message; ``timestamp`` is the receive
    time in ns (sqlite3 storage keeps no publish time: it is reported equal).
``schema``
    ``schema_version, ros_distro`` (from schema 3; absent = older).
``metadata``
    ``id, metadata_version, metadata``: the bag's metadata YAML, the last row is current
    (from schema 3; used when the bag has no ``metadata.yaml``).
``message_definitions``
    ``topic_type, encoding, encoded_message_definition, type_description_hash`` (schema 4).

Messages are read in ``timestamp`` order (ties by ``id``, the order they were written), as
rosbag2 plays them. The files are opened read-only and, unless a non-empty ``-wal`` file
lies beside one (its messages are read through SQLite then), as immutable: nothing is
written next to the bag. Problems met while reading (a
message larger than :data:`MAX_MESSAGE_BYTES`, a damaged database) go to
:attr:`Sqlite3Reader.problems`, as for MCAP.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from ..core.errors import BagError
from . import schemas
from .arrays import first_seen
from .reader import MessageBatch, RawMessage, TopicInfo
from .storage import (
    MAX_MESSAGE_BYTES,
    SQLITE_MAGIC,
    ReaderTotals,
    ResolvedBag,
    bag_root,
    files_span,
    metadata_topics,
    resolve_bag,
    topic_info,
    two_types_problem,
)

#: rows fetched from SQLite at a time; one :class:`MessageBatch` per topic and such a block
BLOCK_ROWS = 8192


@dataclass
class _Topic:
    id: int
    name: str
    msgtype: str
    serialization_format: str
    qos_text: str
    type_hash: str


@dataclass
class _DbFile:
    path: Path
    schema_version: int | None
    stored_metadata: str | None = None
    topics: dict[int, _Topic] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None


def _connect(path: Path) -> sqlite3.Connection:
    """A read-only connection. Without a non-empty ``-wal`` file beside it, the database is
    opened as immutable (no locks, no ``-shm``/``-wal`` files created next to the bag, which
    may be on read-only or shared storage); with one (a recorder stopped before it merged
    its write-ahead log), read-only through SQLite's WAL, so that those messages are read."""
    uri = f"file:{quote(str(path.resolve()))}?mode=ro"
    wal = path.with_name(path.name + "-wal")
    if not (wal.is_file() and wal.stat().st_size > 0):
        uri += "&immutable=1"
    con = sqlite3.connect(uri, uri=True, check_same_thread=False)
    con.execute("SELECT count(*) FROM sqlite_master").fetchone()
    return con


def _columns(con: sqlite3.Connection, table: str) -> list[str]:
    return [str(row[1]) for row in con.execute(f"PRAGMA table_info({table})")]


class Sqlite3Reader(ReaderTotals[_DbFile]):
    """Read a rosbag2 bag in sqlite3 storage: a bag directory or a bare ``.db3`` file.

    Implements :class:`~beam_comfort_ros.bag.storage.StorageReader` like the MCAP
    :class:`~beam_comfort_ros.bag.reader.BagReader`.

    Parameters
    ----------
    path : str or Path
        Bag directory (``metadata.yaml`` with ``storage_identifier: sqlite3``, or ``.db3``
        files) or ``.db3`` file.
    resolved : ResolvedBag, optional
        The bag's files, when already resolved by :func:`~.storage.resolve_bag`.
    max_message_bytes : int
        A message larger than this is skipped and reported (default
        :data:`~.storage.MAX_MESSAGE_BYTES`).

    Raises
    ------
    BagError
        If a file is not an SQLite database or has no rosbag2 ``topics``/``messages`` tables.
    """

    def __init__(self, path: str | Path, resolved: ResolvedBag | None = None, *,
                 max_message_bytes: int = MAX_MESSAGE_BYTES) -> None:
        self.path = bag_root(path)  # a metadata.yaml stands for its folder
        #: a message larger than this is skipped and reported (bytes)
        self.max_message_bytes = max_message_bytes
        resolved = resolve_bag(self.path) if resolved is None else resolved
        if resolved.storage != "sqlite3":
            raise BagError(f"{self.path}: storage {resolved.storage!r} is not sqlite3")
        self.problems: list[str] = list(resolved.problems)
        self.metadata: dict[str, Any] | None = resolved.metadata
        #: ``message_definitions`` rows: type -> (encoding, definition text)
        self.definitions: dict[str, tuple[str, str]] = {}
        self._files = [self._open_file(f) for f in resolved.files]
        if self.metadata is None:
            self.metadata = self._stored_metadata()
        self._build_topics()

    # -- opening ------------------------------------------------------------------------
    def _open_file(self, path: Path) -> _DbFile:
        try:
            with open(path, "rb") as fh:
                magic = fh.read(len(SQLITE_MAGIC))
        except OSError as exc:
            raise BagError(f"{path}: cannot read: {exc}") from None
        if magic != SQLITE_MAGIC:
            raise BagError(f"{path}: not an SQLite database (bad magic bytes)")
        try:
            con = _connect(path)
            tables = {str(r[0]) for r in con.execute(
                "SELECT name FROM sqlite_master WHERE type='table'")}
            missing = [t for t in ("topics", "messages") if t not in tables]
            if missing:
                con.close()
                raise BagError(f"{path}: not a rosbag2 sqlite3 bag (no table "
                               f"{' or '.join(missing)})")
            version = None
            if "schema" in tables:
                row = con.execute("SELECT max(schema_version) FROM schema").fetchone()
                version = None if row is None or row[0] is None else int(row[0])
            state = _DbFile(path, version)
            has_hash = "type_description_hash" in _columns(con, "topics")
            query = ("SELECT id, name, type, serialization_format, offered_qos_profiles"
                     + (", type_description_hash" if has_hash else ", ''") + " FROM topics")
            for tid, name, msgtype, fmt, qos, thash in con.execute(query):
                state.topics[int(tid)] = _Topic(int(tid), str(name), str(msgtype or ""),
                                                str(fmt or ""), str(qos or ""),
                                                str(thash or ""))
            # (only integer stamps bound the bag: a row with another one is skipped when read)
            for tid, count, lo, hi in con.execute(
                    "SELECT topic_id, count(*), "
                    "min(CASE WHEN typeof(timestamp) = 'integer' THEN timestamp END), "
                    "max(CASE WHEN typeof(timestamp) = 'integer' THEN timestamp END) "
                    "FROM messages WHERE typeof(topic_id) = 'integer' GROUP BY topic_id"):
                state.counts[int(tid)] = int(count)
                if lo is None or hi is None:
                    continue
                state.start_ns = int(lo) if state.start_ns is None else min(state.start_ns,
                                                                             int(lo))
                state.end_ns = int(hi) if state.end_ns is None else max(state.end_ns, int(hi))
            if "message_definitions" in tables:
                for msgtype, encoding, text in con.execute(
                        "SELECT topic_type, encoding, encoded_message_definition "
                        "FROM message_definitions"):
                    self.definitions.setdefault(str(msgtype), (str(encoding), str(text)))
            if "metadata" in tables:
                row = con.execute(
                    "SELECT metadata FROM metadata ORDER BY id DESC LIMIT 1").fetchone()
                state.stored_metadata = None if row is None else str(row[0])
            con.close()
        except sqlite3.DatabaseError as exc:
            raise BagError(f"{path}: not a readable rosbag2 sqlite3 bag ({exc})") from None
        unknown = sorted(set(state.counts) - set(state.topics))
        if unknown:
            lost = sum(state.counts.pop(t) for t in unknown)
            self.problems.append(f"{path}: {lost} messages of topic ids {unknown} that the "
                                 "topics table does not list are skipped")
        return state

    def _stored_metadata(self) -> dict[str, Any] | None:
        """The last ``metadata`` row of the first file that has one (schema 3+)."""
        for state in self._files:
            if state.stored_metadata is None:
                continue
            try:
                doc = schemas.safe_load_yaml(state.stored_metadata)
            except Exception:  # noqa: BLE001 - informative only: topics come from the tables
                continue
            if isinstance(doc, dict):
                return dict(doc.get("rosbag2_bagfile_information", doc))
        return None

    def _build_topics(self) -> None:
        meta_topics = metadata_topics(self.metadata)
        merged: dict[str, dict[str, Any]] = {}
        for state in self._files:
            for tid, topic in state.topics.items():
                entry = merged.setdefault(topic.name, {"topic": topic, "count": 0})
                if entry["topic"].msgtype != topic.msgtype:
                    self.problems.append(two_types_problem(topic.name, entry["topic"].msgtype,
                                                           topic.msgtype))
                entry["count"] += state.counts.get(tid, 0)
        self.topics: dict[str, TopicInfo] = {}
        for name, entry in merged.items():
            first: _Topic = entry["topic"]
            meta = meta_topics.get(name, {})
            qos_raw: Any = first.qos_text or meta.get("offered_qos_profiles", "")
            if first.serialization_format not in ("cdr", ""):
                self.problems.append(f"topic {name}: serialization format "
                                     f"{first.serialization_format!r}, not cdr")
            type_hash = first.type_hash or str(meta.get("type_description_hash") or "")
            self.topics[name] = topic_info(name, first.msgtype, entry["count"], qos_raw,
                                           type_hash, self.problems)
        self.start_time_ns, self.end_time_ns = files_span(self._files)

    # -- properties ---------------------------------------------------------------------
    @property
    def schema_versions(self) -> list[int | None]:
        """The rosbag2 sqlite3 schema version of each file (None: older than version 3)."""
        return [s.schema_version for s in self._files]

    # -- reading ------------------------------------------------------------------------
    def _rows(self, state: _DbFile, topics: Iterable[str] | None
              ) -> Iterator[list[tuple[int, int, bytes | None]]]:
        """Blocks of ``(topic_id, timestamp, data)`` rows in timestamp order; a message too
        large is yielded with data None (after being reported)."""
        wanted = None if topics is None else set(topics)
        ids = [tid for tid, t in state.topics.items() if wanted is None or t.name in wanted]
        if not ids:
            return
        marks = ",".join("?" * len(ids))
        query = (f"SELECT topic_id, timestamp, CASE WHEN length(data) <= ? THEN data END, "
                 f"length(data) FROM messages WHERE topic_id IN ({marks}) "
                 "ORDER BY timestamp, id")
        read = 0
        malformed = 0
        con = None
        try:
            # a connection per pass: a reader may be iterated in a forked process
            con = _connect(state.path)
            cursor = con.execute(query, [self.max_message_bytes, *ids])
            while True:
                rows = cursor.fetchmany(BLOCK_ROWS)
                if not rows:
                    break
                block = []
                for tid, stamp, data, size in rows:
                    if not isinstance(stamp, int) or not isinstance(data, bytes | None) or (
                            data is None and not isinstance(size, int)):
                        malformed += 1  # a row rosbag2 does not write: counted, skipped
                        continue
                    if data is None:
                        self.problems.append(
                            f"{state.path}: message of topic {state.topics[int(tid)].name} at "
                            f"{stamp} ns is {size} bytes, more than {self.max_message_bytes}; "
                            "skipped")
                    block.append((int(tid), int(stamp),
                                  None if data is None else bytes(data)))
                read += len(block)
                yield block
        except sqlite3.DatabaseError as exc:
            self.problems.append(f"{state.path}: database error after {read} messages "
                                 f"({exc}); the rest of the file is not read")
        finally:
            if con is not None:
                con.close()
            if malformed:
                self.problems.append(
                    f"{state.path}: {malformed} message row{'s' if malformed > 1 else ''} "
                    "with a timestamp that is not an integer or data that is not a blob; "
                    "skipped")

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Messages (of ``topics``, or all) one by one, in timestamp order per file."""
        topics = None if topics is None else list(topics)
        for state in self._files:
            for block in self._rows(state, topics):
                for tid, stamp, data in block:
                    if data is None:
                        continue
                    topic = state.topics[tid]
                    msgtype = self.topics[topic.name].msgtype
                    yield RawMessage(topic=topic.name, msgtype=msgtype, log_time_ns=stamp,
                                     publish_time_ns=stamp, data=data)

    def message_batches(self, topics: Iterable[str] | None = None
                        ) -> Iterator[MessageBatch]:
        """Per block of :data:`BLOCK_ROWS` rows, one :class:`MessageBatch` per topic (in the
        order of their first message in the block); ``block`` numbers them over the bag."""
        topics = None if topics is None else list(topics)
        number = -1
        for state in self._files:
            for block in self._rows(state, topics):
                number += 1
                kept = [row for row in block if row[2] is not None]
                if not kept:
                    continue
                tids = np.fromiter((r[0] for r in kept), dtype=np.int64, count=len(kept))
                stamps = np.fromiter((r[1] for r in kept), dtype=np.int64, count=len(kept))
                datas = [r[2] for r in kept]
                lengths = np.fromiter((len(d) for d in datas), dtype=np.int64,  # type: ignore[arg-type]
                                      count=len(kept))
                offsets = np.zeros(len(kept), dtype=np.int64)
                np.cumsum(lengths[:-1], out=offsets[1:])
                buffer = b"".join(datas)  # type: ignore[arg-type]
                present = first_seen(tids)
                for tid in present:
                    sel = tids == tid if len(present) > 1 else slice(None)
                    topic = state.topics[tid]
                    yield MessageBatch(topic.name, self.topics[topic.name].msgtype,
                                       stamps[sel], stamps[sel], buffer, offsets[sel],
                                       lengths[sel], number)
