"""Reading rosbag2 MCAP recordings: bag directories or bare ``.mcap`` files.

:class:`BagReader` accepts a bag directory (``metadata.yaml`` and the files it lists; without
``metadata.yaml``, the ``.mcap`` files in it, and says so) or a single ``.mcap`` file (which
bag is MCAP, sqlite3 or compressed is :func:`~.storage.open_bag`'s to say). It is
tolerant of damaged files and reports, in :attr:`BagReader.problems`, what it could not read:

* a file without a summary (cut short, e.g. the recorder was killed) is read record by record
  up to the cut: "truncated at byte N; read M messages";
* a chunk that cannot be decompressed or fails its CRC is skipped: "chunk at byte N ...
  skipped (K messages lost)";
* a chunk that declares or decompresses to more than :data:`MAX_CHUNK_BYTES` is skipped
  without being decompressed further, and reading goes on with the next chunk: memory and
  time stay those of the bag's real messages whatever a file declares;
* a chunk whose records stop making sense (an invalid opcode, a record past the chunk's
  end) is read up to there, and it is reported (with how many messages came before);
* QoS strings with integer (metadata version <= 8) or string (version 9) enums.

Errors that prevent reading at all (no such path, not an MCAP file, a directory with neither
``metadata.yaml`` nor ``.mcap`` files) raise :class:`~beam_comfort_ros.core.errors.BagError`
with the path and the problem in one line.

Two ways to get messages: :meth:`BagReader.messages` yields :class:`RawMessage` one by one in
file order; :meth:`BagReader.message_batches` yields one :class:`MessageBatch` per topic and
chunk (arrays of times and a list of payloads) for callers that decode in bulk.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import BagError
from . import schemas
from .arrays import first_seen, value_counts
from .schemas import QosProfile
from .storage import (
    ReaderTotals,
    ResolvedBag,
    bag_root,
    files_span,
    metadata_topics,
    resolve_bag,
    topic_info,
    two_types_problem,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_MESSAGE_INDEX, _OP_METADATA, _OP_DATA_END = 7, 0x0C, 0x0F
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQII")

#: A chunk that declares, or decompresses to, more than this many bytes is not read (its
#: messages are reported lost; reading goes on with the next chunk). rosbag2 writes chunks of
#: 768 KiB (MCAP storage default) and a few MiB at most when configured; a chunk this large is
#: a damaged or hostile file, and decompressing it would cost its size in memory and time.
MAX_CHUNK_BYTES = 256 * 1024 * 1024
#: MCAP opcodes a chunk may hold (0x80-0xFF are user records, skipped); any other opcode, 0
#: included, ends the walk of a chunk's records: what follows is not records
_CHUNK_OPCODES = frozenset(range(0x01, 0x10)) | frozenset(range(0x80, 0x100))


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a recording.

    ``offered_qos_profiles`` is parsed (empty if the bag has none or it could not be parsed,
    which is then listed in the reader's problems); ``offered_qos_text`` is the raw string.
    """

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: tuple[QosProfile, ...]
    type_hash: str
    offered_qos_text: str = ""


@dataclass(frozen=True)
class RawMessage:
    """One recorded message, still serialized (CDR)."""

    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0


class MessageBatch:
    """The messages of one topic in one chunk, in file order.

    The payloads stay in the chunk's decompressed buffer: payload ``i`` is
    ``buffer[data_offsets[i]:data_offsets[i] + data_lengths[i]]`` (what the bulk decoders of
    :mod:`.cdr` take); :attr:`datas` gives them as a list of ``bytes``.
    """

    __slots__ = ("topic", "msgtype", "log_times_ns", "publish_times_ns", "buffer",
                 "data_offsets", "data_lengths", "block", "_datas")

    def __init__(self, topic: str, msgtype: str, log_times_ns: np.ndarray,
                 publish_times_ns: np.ndarray, buffer: bytes, data_offsets: np.ndarray,
                 data_lengths: np.ndarray, block: int = 0) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.log_times_ns = log_times_ns
        self.publish_times_ns = publish_times_ns
        self.buffer = buffer
        self.data_offsets = data_offsets
        self.data_lengths = data_lengths
        #: number of the chunk (counted over the whole bag) the messages come from
        self.block = block
        self._datas: list[bytes] | None = None

    @property
    def datas(self) -> list[bytes]:
        if self._datas is None:
            buf = self.buffer
            self._datas = [buf[o:o + n] for o, n in zip(self.data_offsets.tolist(),
                                                        self.data_lengths.tolist(),
                                                        strict=True)]
        return self._datas

    def __len__(self) -> int:
        return int(self.data_offsets.size)

    def __repr__(self) -> str:
        return f"MessageBatch({self.topic!r}, {self.msgtype!r}, {len(self)} messages)"


@dataclass(frozen=True)
class _Block:
    """Messages of one chunk (or of a run of unchunked records), as arrays over a buffer."""

    buffer: bytes
    channel_ids: np.ndarray
    sequences: np.ndarray
    log_times_ns: np.ndarray
    publish_times_ns: np.ndarray
    data_offsets: np.ndarray
    data_lengths: np.ndarray


@dataclass
class _Channel:
    id: int
    topic: str
    schema_id: int
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class _FileState:
    """What is known about one .mcap file of the bag."""

    path: Path
    size: int
    schemas: dict[int, str] = field(default_factory=dict)  # id -> type name
    channels: dict[int, _Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    chunk_offsets: list[tuple[int, int, dict[int, int], int]] | None = None  # summary
    problems: list[str] = field(default_factory=list)


class BagReader(ReaderTotals[_FileState]):
    """Read a rosbag2 bag directory or a bare ``.mcap`` file (see the module docstring).

    Parameters
    ----------
    path : str or Path
        Bag directory or ``.mcap`` file.

    Raises
    ------
    BagError
        If the path does not exist, is not an MCAP file, or is a directory without
        ``metadata.yaml`` and without ``.mcap`` files.
    """

    def __init__(self, path: str | Path, resolved: ResolvedBag | None = None) -> None:
        self.path = bag_root(path)  # a metadata.yaml stands for its folder
        resolved = resolve_bag(self.path) if resolved is None else resolved
        if resolved.storage != "mcap":
            raise BagError(f"{self.path}: storage {resolved.storage!r} is not MCAP (open it "
                           "with beam_comfort_ros.bag.storage.open_bag)")
        self.problems: list[str] = list(resolved.problems)
        self.metadata: dict[str, Any] | None = resolved.metadata
        self._files = [self._open_file(f) for f in resolved.files]
        self._build_topics()

    # -- opening ------------------------------------------------------------------------
    def _open_file(self, path: Path) -> _FileState:
        try:
            with open(path, "rb") as fh:
                magic = fh.read(8)
                size = fh.seek(0, 2)
        except OSError as exc:
            raise BagError(f"{path}: cannot read: {exc}") from None
        if magic != MCAP_MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic bytes)")
        state = _FileState(path=path, size=size)
        if not self._read_summary(state):
            self._scan(state)
        return state

    def _read_summary(self, state: _FileState) -> bool:
        """Fill ``state`` from the file's summary; False if there is no usable summary."""
        from mcap.reader import SeekingReader

        try:
            with open(state.path, "rb") as fh:
                with fh:
                    summary = SeekingReader(fh).get_summary()
        except Exception:  # noqa: BLE001 - any failure means: no usable footer/summary
            return False
        if summary is None or summary.statistics is None:
            return False
        stats = summary.statistics
        if stats.message_count and not summary.chunk_indexes:
            return False  # unchunked file: read it record by record
        state.schemas = {sid: s.name for sid, s in summary.schemas.items()}
        state.channels = {cid: _Channel(c.id, c.topic, c.schema_id, c.message_encoding,
                                        dict(c.metadata))
                          for cid, c in summary.channels.items()}
        state.counts = dict(stats.channel_message_counts)
        if stats.message_count:
            state.start_ns, state.end_ns = stats.message_start_time, stats.message_end_time
        state.chunk_offsets = [
            (ci.chunk_start_offset, ci.chunk_length, dict(ci.message_index_offsets),
             ci.message_index_length)
            for ci in summary.chunk_indexes
        ]
        return True

    def _scan(self, state: _FileState) -> None:
        """Read a file without summary to the end (or the cut) to learn topics and counts."""
        n = 0
        for block in self._blocks(state, scanning=True):
            if block.channel_ids.size == 0:
                continue
            for cid, count in value_counts(block.channel_ids).items():
                state.counts[cid] = state.counts.get(cid, 0) + count
            lo, hi = int(block.log_times_ns.min()), int(block.log_times_ns.max())
            state.start_ns = lo if state.start_ns is None else min(state.start_ns, lo)
            state.end_ns = hi if state.end_ns is None else max(state.end_ns, hi)
            n += int(block.channel_ids.size)
        if state.problems:
            self.problems.extend(p.replace("{M}", str(n)) for p in state.problems)
        else:
            self.problems.append(f"{state.path}: no summary (footer missing); read "
                                 f"{n} messages record by record")

    def _build_topics(self) -> None:
        meta_topics = metadata_topics(self.metadata)
        topics: dict[str, dict[str, Any]] = {}
        for state in self._files:
            for cid, ch in state.channels.items():
                msgtype = state.schemas.get(ch.schema_id, "")
                if not msgtype:
                    msgtype = str(meta_topics.get(ch.topic, {}).get("type", ""))
                entry = topics.setdefault(ch.topic, {"msgtype": msgtype, "count": 0,
                                                     "metadata": ch.metadata})
                if entry["msgtype"] != msgtype:
                    self.problems.append(two_types_problem(ch.topic, entry["msgtype"], msgtype))
                entry["count"] += state.counts.get(cid, 0)
        self.topics: dict[str, TopicInfo] = {}
        for name, entry in topics.items():
            md = entry["metadata"]
            meta = meta_topics.get(name, {})
            qos_raw: Any = md.get("offered_qos_profiles", meta.get("offered_qos_profiles", ""))
            hash_string = md.get("topic_type_hash") or str(meta.get("type_description_hash")
                                                           or "")
            self.topics[name] = topic_info(name, entry["msgtype"], entry["count"], qos_raw,
                                           hash_string, self.problems)
        self.start_time_ns, self.end_time_ns = files_span(self._files)

    # -- record walking -----------------------------------------------------------------
    def _blocks(self, state: _FileState, scanning: bool = False) -> Iterator[_Block]:
        """The file's messages, one :class:`_Block` per chunk, in file order."""
        with open(state.path, "rb") as fh:
            if state.chunk_offsets is not None and not scanning:
                for offset, length, index_offsets, index_length in state.chunk_offsets:
                    if length > MAX_CHUNK_BYTES:
                        self._refused(state, offset, fh, index_offsets, index_length,
                                      f"the record is {length} bytes, more than the "
                                      f"{MAX_CHUNK_BYTES} byte cap")
                        continue
                    fh.seek(offset)
                    record = fh.read(length)
                    block = self._chunk_block(state, record, offset, fh, index_offsets,
                                              index_length, scanning)
                    if block is not None:
                        yield block
                return
            yield from self._walk(state, fh, scanning)

    def _walk(self, state: _FileState, fh: Any, scanning: bool) -> Iterator[_Block]:
        """Read the file record by record (no summary needed); stop at the end or the cut."""
        pos = 8
        fh.seek(pos)
        loose: list[tuple[int, int, int, int, bytes]] = []  # messages outside chunks

        def flush() -> Iterator[_Block]:
            if loose:
                yield _loose_block(loose)
                loose.clear()

        while True:
            head = fh.read(9)
            if len(head) < 9:
                if scanning:
                    state.problems.append(
                        f"{state.path}: truncated at byte {state.size} (no footer); read "
                        "{M} messages")
                break
            op, length = _REC.unpack(head)
            if pos + 9 + length > state.size:
                if scanning:
                    state.problems.append(
                        f"{state.path}: truncated at byte {state.size} (a record of "
                        f"{length} bytes starts at byte {pos}); read {{M}} messages")
                break
            if length > MAX_CHUNK_BYTES:
                yield from flush()
                self._note(f"{state.path}: record at byte {pos} (opcode {op:#04x}) is "
                           f"{length} bytes, more than the {MAX_CHUNK_BYTES} byte cap; "
                           "skipped (its messages lost)")
                fh.seek(length, 1)
                pos += 9 + length
                continue
            body = fh.read(length)
            if op == _OP_CHUNK:
                yield from flush()
                block = self._chunk_block(state, head + body, pos, None, {}, 0, scanning)
                if block is not None:
                    yield block
            elif op == _OP_MESSAGE:
                cid, seq, log_ns, pub_ns = _MSG.unpack_from(body, 0)
                loose.append((cid, seq, log_ns, pub_ns, body[22:]))
                if len(loose) >= 4096:
                    yield from flush()
            elif op in (_OP_SCHEMA, _OP_CHANNEL):
                if scanning:
                    self._inner_record(state, op, body)
            elif op in (_OP_DATA_END, _OP_FOOTER):
                break
            pos += 9 + length
        yield from flush()

    def _inner_record(self, state: _FileState, op: int, body: bytes) -> None:
        from mcap.data_stream import ReadDataStream
        from mcap.records import Channel, Schema

        stream = ReadDataStream(BytesIO(body))
        if op == _OP_SCHEMA:
            s = Schema.read(stream)
            state.schemas.setdefault(s.id, s.name)
        else:
            c = Channel.read(stream)
            state.channels.setdefault(c.id, _Channel(c.id, c.topic, c.schema_id,
                                                     c.message_encoding, dict(c.metadata)))

    @staticmethod
    def _chunk_payload(record: bytes) -> bytes:
        """Decompressed records of a chunk record (opcode, length, body); raises ValueError,
        or :class:`_ChunkTooLarge` past :data:`MAX_CHUNK_BYTES` (never decompressing more
        than the smaller of the declared size and the cap, plus one byte)."""
        if len(record) < 9 + _CHUNK_HEAD.size or record[0] != _OP_CHUNK:
            raise ValueError("not a chunk record")
        _start, _end, size, crc, clen = _CHUNK_HEAD.unpack_from(record, 9)
        if size > MAX_CHUNK_BYTES:
            raise _ChunkTooLarge(f"declares {size} bytes uncompressed, more than the "
                                 f"{MAX_CHUNK_BYTES} byte cap")
        p = 9 + _CHUNK_HEAD.size
        compression = record[p:p + clen].decode("utf-8", "replace")
        p += clen
        (dlen,) = struct.unpack_from("<Q", record, p)
        p += 8
        data = record[p:p + dlen]
        if len(data) != dlen:
            raise ValueError("chunk data shorter than its length field")
        out = _decompress(compression, data, size)
        if len(out) > size:
            raise ValueError(f"decompresses to more than its declared {size} bytes")
        if len(out) != size:
            raise ValueError(f"decompressed to {len(out)} bytes, expected {size}")
        if crc and zlib.crc32(out) != crc:
            raise ValueError("CRC mismatch")
        return out

    def _note(self, problem: str) -> None:
        if problem not in self.problems:
            self.problems.append(problem)

    def _refused(self, state: _FileState, offset: int, fh: Any, index_offsets: dict[int, int],
                 index_length: int, why: str) -> None:
        index = _read_message_index(fh, index_offsets, index_length)
        lost = None if index is None else int(index[1].size)
        what = f"{lost} messages lost" if lost is not None else "its messages lost"
        self._note(f"{state.path}: chunk at byte {offset} {why}; skipped ({what})")

    def _chunk_block(self, state: _FileState, record: bytes, offset: int, fh: Any,
                     index_offsets: dict[int, int], index_length: int, scanning: bool
                     ) -> _Block | None:
        """The messages of one chunk record, or None (reported) if it cannot be read."""
        try:
            buf = self._chunk_payload(record)
        except _ChunkTooLarge as exc:
            self._refused(state, offset, fh, index_offsets, index_length, str(exc))
            return None
        except (ValueError, struct.error) as exc:
            self._refused(state, offset, fh, index_offsets, index_length,
                          f"unreadable ({exc})")
            return None
        checked = None
        if not scanning:
            index = _read_message_index(fh, index_offsets, index_length)
            if index is not None:
                checked = _check_positions(buf, *index)
        if checked is None:
            return _block_at(buf, self._record_positions(state, buf, offset, scanning))
        return _block_at(buf, *checked)

    def _record_positions(self, state: _FileState, buf: bytes, offset: int,
                          scanning: bool) -> np.ndarray:
        """Offsets of the message records in a decompressed chunk (walking its records).

        The walk stops at a record that cannot be one (an opcode MCAP does not define, a
        length past the chunk's end): the rest of the chunk is not records, and it is
        reported with what was found before it."""
        pos, n = 0, len(buf)
        unpack_rec = _REC.unpack_from
        out: list[int] = []
        others = 0
        while pos + 9 <= n:
            op, length = unpack_rec(buf, pos)
            if op not in _CHUNK_OPCODES or pos + 9 + length > n:
                what = (f"an invalid opcode {op:#04x}" if op not in _CHUNK_OPCODES else
                        f"a record of {length} bytes past its end")
                self._note(f"{state.path}: chunk at byte {offset}: {what} at byte {pos} of "
                           f"its {n} decompressed bytes; {len(out)} messages read before it, "
                           "the rest of the chunk is skipped")
                break
            if op == _OP_MESSAGE and length >= 22:
                out.append(pos)
            elif op in (_OP_SCHEMA, _OP_CHANNEL):
                if scanning:
                    self._inner_record(state, op, buf[pos + 9:pos + 9 + length])
            else:
                others += 1
            pos += 9 + length
        else:
            if pos != n:
                self._note(f"{state.path}: chunk at byte {offset}: {n - pos} bytes after its "
                           "last record are not a record; skipped")
        if not out and n and others:
            self._note(f"{state.path}: chunk at byte {offset}: its {n} decompressed bytes "
                       f"hold no message ({others} other records)")
        return np.array(out, dtype=np.int64)

    # -- public iteration ---------------------------------------------------------------
    def _channel_filter(self, state: _FileState, topics: Iterable[str] | None
                        ) -> dict[int, tuple[str, str]]:
        wanted = None if topics is None else set(topics)
        out = {}
        for cid, ch in state.channels.items():
            if wanted is not None and ch.topic not in wanted:
                continue
            msgtype = state.schemas.get(ch.schema_id, "")
            if not msgtype and ch.topic in self.topics:
                msgtype = self.topics[ch.topic].msgtype
            out[cid] = (ch.topic, msgtype)
        return out

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Messages (of ``topics``, or all) one by one, in file order."""
        topics = None if topics is None else list(topics)
        for state in self._files:
            chans = self._channel_filter(state, topics)
            if not chans:
                continue
            for block in self._blocks(state):
                buf = block.buffer
                for cid, seq, log_ns, pub_ns, o, n in zip(
                        block.channel_ids.tolist(), block.sequences.tolist(),
                        block.log_times_ns.tolist(), block.publish_times_ns.tolist(),
                        block.data_offsets.tolist(), block.data_lengths.tolist(), strict=True):
                    info = chans.get(cid)
                    if info is not None:
                        yield RawMessage(topic=info[0], msgtype=info[1], log_time_ns=log_ns,
                                         publish_time_ns=pub_ns, data=buf[o:o + n],
                                         sequence=seq)

    def message_batches(self, topics: Iterable[str] | None = None
                        ) -> Iterator[MessageBatch]:
        """Per chunk, one :class:`MessageBatch` per topic (in the order of their first
        message in the chunk). Messages outside chunks come in batches of up to 4096."""
        topics = None if topics is None else list(topics)
        number = -1
        for state in self._files:
            chans = self._channel_filter(state, topics)
            if not chans:
                continue
            for block in self._blocks(state):
                number += 1
                cids = block.channel_ids
                present = first_seen(cids)
                for cid in present:
                    info = chans.get(cid)
                    if info is None:
                        continue
                    sel = cids == cid if len(present) > 1 else slice(None)
                    yield MessageBatch(info[0], info[1], block.log_times_ns[sel],
                                       block.publish_times_ns[sel], block.buffer,
                                       block.data_offsets[sel], block.data_lengths[sel],
                                       number)


class _ChunkTooLarge(ValueError):
    """A chunk past :data:`MAX_CHUNK_BYTES`."""


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """Decompress a chunk's data, never producing more than ``size + 1`` bytes (``size`` is
    at most :data:`MAX_CHUNK_BYTES`), so that a chunk that decompresses past its declared
    size costs no more than that; raises ValueError."""
    if compression == "zstd":
        import zstandard

        try:
            if zstandard.frame_content_size(data) == size:
                # the frame says its size: one call into a buffer of that size (bounded)
                return zstandard.ZstdDecompressor().decompress(data)
            with zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True
                                                            ) as reader:
                return reader.read(size + 1)
        except zstandard.ZstdError as exc:
            raise ValueError(f"zstd: {exc}") from None
    if compression == "lz4":
        import lz4.frame

        try:
            out: bytes = lz4.frame.LZ4FrameDecompressor().decompress(data,
                                                                     max_length=size + 1)
            return out
        except RuntimeError as exc:
            raise ValueError(f"lz4: {exc}") from None
    if compression == "":
        return bytes(data)
    raise ValueError(f"unknown compression {compression!r}")


def _read_message_index(fh: Any, index_offsets: dict[int, int], index_length: int
                        ) -> tuple[np.ndarray, np.ndarray] | None:
    """(channel ids, record offsets) of a chunk's messages from its message index records."""
    if fh is None or not index_offsets or index_length <= 0:
        return None
    try:
        first = min(index_offsets.values())
        fh.seek(first)
        blob = fh.read(index_length)
        cids: list[np.ndarray] = []
        offs: list[np.ndarray] = []
        pos = 0
        while pos + 9 <= len(blob):
            op, length = _REC.unpack_from(blob, pos)
            if op == _OP_MESSAGE_INDEX and pos + 9 + length <= len(blob):
                cid, nbytes = struct.unpack_from("<HI", blob, pos + 9)
                pairs = np.frombuffer(blob, dtype="<u8", count=2 * (nbytes // 16),
                                      offset=pos + 15).reshape(-1, 2)
                offs.append(pairs[:, 1].astype(np.int64))
                cids.append(np.full(pairs.shape[0], cid, dtype=np.int64))
            pos += 9 + length
    except (OSError, struct.error, ValueError):
        return None
    if not offs:
        return None
    return np.concatenate(cids), np.concatenate(offs)


def _check_positions(buf: bytes, cids: np.ndarray, offsets: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    """Message record offsets from the index, sorted, and the records' first 31 bytes, if
    they all point at messages."""
    from .cdr import gather_bytes

    order = np.argsort(offsets, kind="stable")
    offsets, cids = offsets[order], cids[order]
    arr = np.frombuffer(buf, dtype=np.uint8)
    if offsets.size == 0 or offsets[0] < 0 or offsets[-1] + 31 > arr.size:
        return None
    head = gather_bytes(arr, offsets, _RECORD_HEAD)
    lengths = head[:, 1:9].view("<u8").ravel().astype(np.int64)
    channel = head[:, 9:11].view("<u2").ravel()
    if (head[:, 0] != _OP_MESSAGE).any() or (channel != cids).any() or \
            (lengths < 22).any() or (offsets + 9 + lengths > arr.size).any():
        return None
    if offsets.size > 1 and (offsets[1:] < offsets[:-1] + 9 + lengths[:-1]).any():
        return None
    return offsets, head


_RECORD_HEAD = np.arange(31)  # opcode, length, channel, sequence, log time, publish time


def _block_at(buf: bytes, positions: np.ndarray, head: np.ndarray | None = None) -> _Block:
    """Header fields of the message records at ``positions`` (vectorised); ``head`` are
    their first 31 bytes when already gathered."""
    from .cdr import gather_bytes

    if head is None:
        arr = np.frombuffer(buf, dtype=np.uint8)
        head = gather_bytes(arr, positions, _RECORD_HEAD) if positions.size else \
            np.zeros((0, 31), dtype=np.uint8)
    lengths = head[:, 1:9].view("<u8").ravel().astype(np.int64)
    return _Block(
        buffer=buf,
        channel_ids=head[:, 9:11].view("<u2").ravel().astype(np.int64),
        sequences=head[:, 11:15].view("<u4").ravel().astype(np.int64),
        log_times_ns=head[:, 15:23].view("<u8").ravel().astype(np.int64),
        publish_times_ns=head[:, 23:31].view("<u8").ravel().astype(np.int64),
        data_offsets=positions + 31,
        data_lengths=lengths - 22,
    )


def _loose_block(messages: list[tuple[int, int, int, int, bytes]]) -> _Block:
    datas = [m[4] for m in messages]
    lengths = np.array([len(d) for d in datas], dtype=np.int64)
    offsets = np.zeros(len(datas), dtype=np.int64)
    if len(datas) > 1:
        np.cumsum(lengths[:-1], out=offsets[1:])
    return _Block(buffer=b"".join(datas),
                  channel_ids=np.array([m[0] for m in messages], dtype=np.int64),
                  sequences=np.array([m[1] for m in messages], dtype=np.int64),
                  log_times_ns=np.array([m[2] for m in messages], dtype=np.int64),
                  publish_times_ns=np.array([m[3] for m in messages], dtype=np.int64),
                  data_offsets=offsets, data_lengths=lengths)


def message_class(msgtype: str) -> Any | None:
    """The installed Python message class of ``pkg/msg/Type`` (None if not installed)."""
    import importlib

    try:
        pkg, namespace, name = schemas.split_type_name(msgtype)
        return getattr(importlib.import_module(f"{pkg}.{namespace}"), name)
    except (BagError, ImportError, AttributeError):
        return None


def iter_typed(reader: BagReader, topics: Iterable[str] | None = None,
               problems: list[str] | None = None) -> Iterator[tuple[RawMessage, Any]]:
    """Messages with their deserialized ROS message, skipping types that are not installed.

    Each skipped topic is reported once in ``problems`` (default: ``reader.problems``), and
    each message that fails to deserialize is reported with its topic and log time.
    """
    from rclpy.serialization import deserialize_message

    sink = reader.problems if problems is None else problems
    classes: dict[str, Any] = {}
    for msg in reader.messages(topics):
        if msg.topic not in classes:
            cls = message_class(msg.msgtype) if msg.msgtype else None
            classes[msg.topic] = cls
            if cls is None:
                count = reader.topics[msg.topic].message_count if msg.topic in reader.topics \
                    else 0
                sink.append(f"topic {msg.topic}: type {msg.msgtype or '(unknown)'} is not "
                            f"installed; {count} messages skipped")
        cls = classes[msg.topic]
        if cls is None:
            continue
        try:
            yield msg, deserialize_message(msg.data, cls)
        except Exception as exc:  # noqa: BLE001 - rclpy raises its own error types
            sink.append(f"topic {msg.topic}: message at {msg.log_time_ns} ns does not "
                        f"deserialize as {msg.msgtype}: {exc}")
