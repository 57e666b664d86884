"""Compressed rosbag2 bags: ``ros2 bag record --compression-mode file|message
--compression-format zstd``.

rosbag2 names a bag's compression in ``metadata.yaml`` (``compression_format``,
``compression_mode``; both empty for a plain bag) and ships one format, ``zstd``:

``FILE``
    every storage file is compressed whole once it is closed (``<name>_0.db3.zstd``,
    ``<name>_0.mcap.zstd``). A file is decompressed into a temporary folder of its own
    (``beam-comfort-unzstd-<pid>@<host>-*``; removed when the reader is collected or the
    process ends; one a dead process left is removed by :func:`remove_stale_folders`), then
    read like any other. A listed file that is not compressed (the last file of a recording
    that was stopped before it could compress it) is read where it is.
``MESSAGE``
    each message's serialized data is a zstd frame of its own; the storage files are plain.
    The payloads are decompressed as they are read, in batches of at most
    :data:`BATCH_BYTES`.

A single file ending in ``.zstd`` (``x.mcap.zstd``, ``x.db3.zstd``) is read as a ``FILE`` bag
of one file. Problems met on a temporary copy name the bag's file (``x_0.mcap.zstd
(decompressed)``).

Bounds, for bags nobody here wrote (a zstd "bomb" costs a few bytes per gigabyte): a file
is not decompressed past :data:`MAX_RATIO` times its compressed size (skippable frames not
counted; but at least :data:`~.reader.MAX_CHUNK_BYTES`), nor past the free space of the
temporary folder; the part decompressed before such a limit, a damaged frame or the end of
a cut file is still read (all of it: see :func:`decompress_file`), and a problem says where
it stopped. A message is not decompressed past :data:`~.storage.MAX_MESSAGE_BYTES` nor past
:data:`MAX_RATIO` times its compressed size (but at least :data:`MESSAGE_FLOOR_BYTES`); such
a message, or one whose frame is damaged, is dropped and counted per topic in the reader's
problems.

References
----------
rosbag2_compression: ``SequentialCompressionReader``, ``ZstdDecompressor``
(https://github.com/ros2/rosbag2/tree/rolling/rosbag2_compression).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import weakref
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from contextlib import closing
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, SupportsIndex

import numpy as np

from ..core.errors import BagError
from .storage import (
    MAX_MESSAGE_BYTES,
    ZSTD_MAGIC,
    ZSTD_SKIPPABLE,
    ResolvedBag,
    StorageReader,
    file_storage,
    is_zstd_head,
    plain_name,
)

if TYPE_CHECKING:  # pragma: no cover
    from .reader import MessageBatch, RawMessage, TopicInfo

#: a file or message decompressing to more than this many times its compressed size is
#: refused past that size: rosbag2's own bags of accelerations compress about 16 times
MAX_RATIO = 1000
#: the smallest limit of a message (small messages: a few hundred bytes compressed)
MESSAGE_FLOOR_BYTES = 1024 * 1024
#: bytes read and written at a time while a file is decompressed
_BLOCK_BYTES = 1 << 20
#: free space left in the temporary folder (bytes) when a file is decompressed into it
_SPARE_BYTES = 64 * 1024 * 1024


@dataclass(frozen=True)
class Compression:
    """How a bag is compressed: ``mode`` ``"file"`` or ``"message"``, ``format`` ``"zstd"``."""

    mode: str
    format: str = "zstd"


def compression_of(info: dict[str, Any], where: Path) -> Compression | None:
    """The compression that ``rosbag2_bagfile_information`` ``info`` names (None: plain).

    rosbag2 writes the mode as ``FILE``, ``MESSAGE`` or ``NONE`` / empty and reads it in any
    case; the format is that of a compression plugin, and rosbag2 ships ``zstd`` only.

    Raises
    ------
    BagError
        An unknown mode, or a format other than zstd (the message names the value).
    """
    mode = str(info.get("compression_mode") or "").strip().lower()
    fmt = str(info.get("compression_format") or "").strip().lower()
    if mode in ("", "none"):
        return None
    if mode not in ("file", "message"):
        raise BagError(f"{where}: compression_mode {info.get('compression_mode')!r} is not "
                       "one rosbag2 writes (FILE, MESSAGE or NONE)")
    if fmt != "zstd":
        raise BagError(f"{where}: compression_format {info.get('compression_format')!r} is "
                       "not supported, only zstd (the format rosbag2 ships); decompress "
                       "the bag with 'ros2 bag convert'")
    return Compression(mode, fmt)


_FCS_BYTES = (0, 2, 4, 8)
_DICT_BYTES = (0, 1, 2, 4)


@dataclass(frozen=True)
class FrameWalk:
    """What the headers of a zstd file say (:func:`walk_frames`)."""

    #: content size the first frame declares (None: it declares none)
    first_declared: int | None
    #: bytes of skippable frames (padding: no content)
    skippable_bytes: int
    #: where the file stops being whole frames, in words (None: it is whole frames)
    damage: str | None


def walk_frames(fh: BinaryIO, size: int) -> FrameWalk:
    """Walk the frame and block headers of the zstd file ``fh`` (``size`` bytes) without
    decompressing (see :class:`FrameWalk`).

    Format: RFC 8878, sections 3.1.1 (frames, blocks) and 3.1.2 (skippable frames).
    """
    first: int | None = None
    pos = skipped = frames = 0

    def walk(damage: str | None) -> FrameWalk:
        return FrameWalk(first, skipped, damage)

    while pos < size:
        fh.seek(pos)
        head = fh.read(18)
        if len(head) < 4:
            break
        magic = int.from_bytes(head[:4], "little")
        if magic in ZSTD_SKIPPABLE:
            if len(head) < 8:
                break
            length = 8 + int.from_bytes(head[4:8], "little")
            pos += length
            skipped += length
            continue
        if head[:4] != ZSTD_MAGIC:
            return walk(f"byte {pos} is not the start of a zstd frame (after {frames} whole "
                        "frames)")
        if len(head) < 5:
            break
        fhd = head[4]
        single = (fhd >> 5) & 1
        fcs = _FCS_BYTES[fhd >> 6] or single  # flag 0: one byte in a single segment
        at = 5 + (0 if single else 1) + _DICT_BYTES[fhd & 3]
        if len(head) < at + fcs:
            break
        if frames == 0 and (fhd >> 6 or single):
            value = int.from_bytes(head[at:at + fcs], "little")
            first = value + 256 if fcs == 2 else value
        pos += at + fcs
        while True:
            fh.seek(pos)
            block = fh.read(3)
            if len(block) < 3:
                return walk(_cut(size, frames))
            header = int.from_bytes(block, "little")
            kind, length = (header >> 1) & 3, header >> 3
            if kind == 3:
                return walk(f"byte {pos} holds a reserved zstd block type (a damaged frame)")
            pos += 3 + (1 if kind == 1 else length)
            if header & 1:
                break
        pos += 4 if (fhd >> 2) & 1 else 0
        if pos > size:
            return walk(_cut(size, frames))
        frames += 1
    return walk(None if pos == size else _cut(size, frames))


def _cut(size: int, frames: int) -> str:
    return f"the file ends at byte {size} inside zstd frame {frames + 1} (cut short)"


@dataclass(frozen=True)
class Decompressed:
    """What :func:`decompress_file` made of a file."""

    #: the file to read: the decompressed copy, the source itself when it is not compressed,
    #: or None when nothing could be decompressed
    path: Path | None
    #: what stopped the decompression before the end, in words (None: nothing did)
    problem: str | None = None


def decompress_file(src: Path, dst: Path, *, free_bytes: int | None = None) -> Decompressed:
    """Decompress the zstd file ``src`` into ``dst``; a file that is not zstd is read where
    it is (``path`` = ``src``, nothing copied).

    Stops at the limits of the module docstring; ``free_bytes`` is the free space of
    ``dst``'s folder (measured when not given). What was decompressed before a limit, a
    damaged frame or the end of a cut file is kept, and the problem says where it stopped.

    Raises
    ------
    BagError
        ``src`` cannot be read or ``dst`` cannot be written.
    """
    from .reader import MAX_CHUNK_BYTES

    try:
        size = src.stat().st_size
        with open(src, "rb") as fh:
            if not is_zstd_head(fh.read(4)):
                return Decompressed(src)
            walk = walk_frames(fh, size)
    except OSError as exc:
        raise BagError(f"{src}: cannot read: {exc}") from None
    if free_bytes is None:
        free_bytes = shutil.disk_usage(dst.parent).free
    room = free_bytes - _SPARE_BYTES
    cap = max(MAX_RATIO * (size - walk.skippable_bytes), MAX_CHUNK_BYTES)
    limit = max(0, min(cap, room))
    why_limit = (f"more than {MAX_RATIO} times its {size - walk.skippable_bytes} compressed "
                 "bytes" if limit == cap else
                 f"more than the {limit} bytes that may be used in {dst.parent} "
                 f"({free_bytes} free, {_SPARE_BYTES} kept free)")
    if walk.first_declared is not None and walk.first_declared > limit:
        return Decompressed(None, f"{src}: its zstd frame declares {walk.first_declared} "
                                  f"bytes, {why_limit}; not read")
    try:
        written, stop = _stream(src, dst, limit)
        if stop is not None:  # a damaged frame: again, in small steps, to keep all before
            written, stop = _salvage(src, dst, limit)
    except OSError as exc:
        raise BagError(f"{dst}: cannot write: {exc}") from None
    if stop == "limit":
        problem: str | None = (f"{src}: decompresses to {why_limit}; only its first {limit} "
                               "bytes are read")
    elif stop is not None:
        problem = (f"{src}: a damaged zstd frame after {written} decompressed bytes "
                   f"(zstd: {stop}); what came before is read")
    elif walk.damage is not None:
        problem = f"{src}: {walk.damage}; the {written} bytes decompressed before are read"
    else:
        problem = None
    if written == 0:
        return Decompressed(None, problem or f"{src}: decompresses to nothing")
    return Decompressed(dst, problem)


def _write_up_to(pieces: Generator[bytes, None, None], dst: Path, limit: int
                 ) -> tuple[int, str | None]:
    """Write the decompressed ``pieces`` to ``dst``, at most ``limit`` bytes: (bytes written,
    None / ``"limit"`` / the zstd error that ended the pieces). ``pieces`` is closed (and
    its file with it) on the way out."""
    import zstandard

    written = 0
    with closing(pieces), open(dst, "wb") as out:
        try:
            for data in pieces:
                if written + len(data) > limit:
                    out.write(data[:limit - written])
                    return limit, "limit"
                out.write(data)
                written += len(data)
        except zstandard.ZstdError as exc:
            return written, str(exc)
    return written, None


def _stream(src: Path, dst: Path, limit: int) -> tuple[int, str | None]:
    """Decompress ``src`` into ``dst`` in blocks of :data:`_BLOCK_BYTES` (as
    :func:`_write_up_to`). On an error, the block being decompressed is lost (see
    :func:`_salvage`)."""
    import zstandard

    def blocks() -> Generator[bytes, None, None]:
        with open(src, "rb") as fh, zstandard.ZstdDecompressor().stream_reader(
                fh, read_across_frames=True) as stream:
            while block := stream.read(_BLOCK_BYTES):
                yield block

    return _write_up_to(blocks(), dst, limit)


def _salvage(src: Path, dst: Path, limit: int) -> tuple[int, str | None]:
    """As :func:`_stream`, feeding the decompressor :data:`_SALVAGE_BYTES` at a time, so
    that everything before a damaged frame is written (at most about 8 MiB come out of one
    feed, whatever the input)."""
    import zstandard

    def pieces() -> Generator[bytes, None, None]:
        dctx = zstandard.ZstdDecompressor()
        obj = dctx.decompressobj()
        pending = b""
        with open(src, "rb") as fh:
            while pending or (pending := fh.read(_SALVAGE_BYTES)):
                piece, pending = pending, b""
                yield obj.decompress(piece)
                if obj.eof:  # the next frame, from the bytes after this one
                    pending = obj.unused_data
                    obj = dctx.decompressobj()

    return _write_up_to(pieces(), dst, limit)


#: compressed bytes fed at a time by :func:`_salvage`
_SALVAGE_BYTES = 256
#: a temporary folder's name: this prefix, ``<pid>@<host>-`` and a random part
_FOLDER_PREFIX = "beam-comfort-unzstd-"


def _owner_tag() -> str:
    """``<pid>@<host>`` of this process, for its temporary folders' names."""
    import socket

    return f"{os.getpid()}@{socket.gethostname()}"


def _remove(folder: str, owner: int) -> None:
    if os.getpid() == owner:  # not in a forked child that inherited the reader
        shutil.rmtree(folder, ignore_errors=True)


def remove_stale_folders(root: str | Path | None = None) -> list[Path]:
    """Remove the temporary folders of processes of this host that no longer run (a replay
    killed with SIGKILL, a Dask worker ended by its nanny); returns those removed. Folders
    of other hosts (a temporary folder shared over the network) are left. ``root``: the
    temporary folder (default :func:`tempfile.gettempdir`)."""
    removed: list[Path] = []
    base = Path(root if root is not None else tempfile.gettempdir())
    host = _owner_tag().split("@", 1)[1]
    try:
        candidates = list(base.glob(f"{_FOLDER_PREFIX}*@*-*"))
    except OSError:
        return removed
    for folder in candidates:
        pid_text, _, rest = folder.name[len(_FOLDER_PREFIX):].partition("@")
        if rest.rsplit("-", 1)[0] != host or not pid_text.isdigit() or not folder.is_dir():
            continue
        try:
            os.kill(int(pid_text), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
        except (PermissionError, OverflowError):
            continue  # another user's process, or not a pid
    return removed


class _Problems(list[str]):
    """A reader's problems, with the temporary copies named by the files they come from as
    each problem is added (so that a note printed while reading names the user's file)."""

    def __init__(self, items: Iterable[str], copies: dict[str, str]) -> None:
        self._copies = dict(copies)
        super().__init__(self._named(p) for p in items)

    def _named(self, problem: str) -> str:
        for copy, src in self._copies.items():
            problem = problem.replace(copy, f"{src} (decompressed)")
        return problem

    def append(self, problem: str) -> None:
        super().append(self._named(problem))

    def extend(self, problems: Iterable[str]) -> None:
        super().extend(self._named(p) for p in problems)

    def insert(self, index: SupportsIndex, problem: str) -> None:
        super().insert(index, self._named(problem))


class CompressedBag:
    """A compressed bag, read through the reader of its storage (a
    :class:`~.storage.StorageReader` itself). ``files`` are the bag's own (compressed) files;
    ``problems`` are the inner reader's, to which this adds its own, in which the temporary
    copies are named by the files they come from."""

    def __init__(self, inner: StorageReader, compression: Compression,
                 files: Sequence[Path], folder: str | None = None,
                 copies: dict[str, str] | None = None) -> None:
        self.inner = inner
        self.compression = compression
        if copies:
            inner.problems = _Problems(inner.problems, copies)
        self.path = inner.path
        self.problems = inner.problems
        self.metadata = inner.metadata
        self.topics: dict[str, TopicInfo] = inner.topics
        self.start_time_ns = inner.start_time_ns
        self.end_time_ns = inner.end_time_ns
        self._files = list(files)
        self._unpacker = _Unpacker(self.problems) if compression.mode == "message" else None
        if folder is not None:
            weakref.finalize(self, _remove, folder, os.getpid())

    @property
    def message_count(self) -> int:
        return self.inner.message_count

    @property
    def duration_ns(self) -> int:
        return self.inner.duration_ns

    @property
    def files(self) -> list[Path]:
        return list(self._files)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        unpacker = self._unpacker
        if unpacker is None:
            yield from self.inner.messages(topics)
            return
        try:
            for msg in self.inner.messages(topics):
                data = unpacker.unpack(msg.topic, msg.data)
                if data is not None:
                    yield replace(msg, data=data)
        finally:
            unpacker.report()

    def message_batches(self, topics: Iterable[str] | None = None
                        ) -> Iterator[MessageBatch]:
        unpacker = self._unpacker
        if unpacker is None:
            yield from self.inner.message_batches(topics)
            return
        try:
            for batch in self.inner.message_batches(topics):
                yield from unpacker.unpack_batch(batch)
        finally:
            unpacker.report()


#: decompressed payload bytes of one batch of a ``MESSAGE`` bag; a batch that holds more is
#: handed on in several (memory stays about this, whatever the messages)
BATCH_BYTES = 64 * 1024 * 1024


class _Unpacker:
    """Decompresses the payloads of a ``MESSAGE`` bag and counts, per topic, those dropped."""

    def __init__(self, problems: list[str]) -> None:
        import zstandard

        self._zstd = zstandard
        self._dctx = zstandard.ZstdDecompressor()
        self._problems = problems
        #: topic -> [messages dropped, first reason]
        self._dropped: dict[str, list[Any]] = {}

    def unpack(self, topic: str, data: bytes) -> bytes | None:
        """``data`` decompressed, or None (dropped and counted)."""
        zstandard = self._zstd
        limit = min(MAX_MESSAGE_BYTES, max(MESSAGE_FLOOR_BYTES, MAX_RATIO * len(data)))
        try:
            declared = zstandard.frame_content_size(data)
            if declared > limit:
                self._drop(topic, f"a frame declares {declared} bytes, more than the {limit} "
                                  "byte limit")
                return None
            # a frame that says its size: one buffer of that size; else at most the limit
            out: bytes = self._dctx.decompress(
                data, max_output_size=0 if declared >= 0 else limit)
            return out
        except zstandard.ZstdError as exc:
            self._drop(topic, "not a zstd frame, a damaged or cut one, or one past the "
                              f"{limit} byte limit (zstd: {exc})")
            return None

    def _drop(self, topic: str, reason: str) -> None:
        entry = self._dropped.setdefault(topic, [0, reason])
        entry[0] += 1

    def unpack_batch(self, batch: MessageBatch) -> Iterator[MessageBatch]:
        """The batch with its payloads decompressed, in one or more batches of at most
        :data:`BATCH_BYTES` (or one message) each."""
        from .reader import MessageBatch

        kept: list[bytes] = []
        index: list[int] = []
        size = 0

        def flush() -> MessageBatch:
            lengths = np.fromiter((len(o) for o in kept), dtype=np.int64, count=len(kept))
            offsets = np.zeros_like(lengths)
            if lengths.size > 1:
                np.cumsum(lengths[:-1], out=offsets[1:])
            at = np.asarray(index, dtype=np.int64)
            return MessageBatch(batch.topic, batch.msgtype, batch.log_times_ns[at],
                                batch.publish_times_ns[at], b"".join(kept), offsets, lengths,
                                batch.block)

        for i, data in enumerate(batch.datas):
            out = self.unpack(batch.topic, data)
            if out is None:
                continue
            if kept and size + len(out) > BATCH_BYTES:
                yield flush()
                kept, index, size = [], [], 0
            kept.append(out)
            index.append(i)
            size += len(out)
        if kept or len(batch) == 0:
            yield flush()

    def report(self) -> None:
        """Add one problem per topic with dropped messages (once per pass over the bag)."""
        for topic, (count, reason) in self._dropped.items():
            self._problems.append(
                f"topic {topic}: {count} compressed message{'s' if count != 1 else ''} could "
                f"not be decompressed and {'are' if count != 1 else 'is'} dropped, e.g. "
                f"{reason}")
        self._dropped.clear()


def open_compressed(path: Path, resolved: ResolvedBag,
                    open_plain: Callable[[Path, ResolvedBag], StorageReader]
                    ) -> CompressedBag:
    """The reader of the compressed bag ``resolved`` (see the module docstring);
    ``open_plain`` opens the plain bag that a :class:`~.storage.ResolvedBag` describes once
    its files are readable."""
    compression = resolved.compression
    if compression is None:
        raise ValueError(f"{path}: not a compressed bag")
    if compression.mode == "message":
        return CompressedBag(open_plain(path, resolved), compression, resolved.files)
    remove_stale_folders()
    folder = tempfile.mkdtemp(prefix=f"{_FOLDER_PREFIX}{_owner_tag()}-")
    copies: dict[str, str] = {}
    problems = list(resolved.problems)
    try:
        plain: list[Path] = []
        for i, src in enumerate(resolved.files):
            # numbered: two files of the same name (in two folders) do not meet
            done = decompress_file(src, Path(folder) / f"{i}_{plain_name(src)}")
            if done.problem is not None:
                problems.append(done.problem)
            if done.path is not None:
                plain.append(done.path)
                if done.path != src:
                    copies[str(done.path)] = str(src)
        if not plain:
            raise BagError(f"{path}: no file could be decompressed: {'; '.join(problems)}")
        storage = resolved.storage if resolved.metadata is not None else file_storage(plain[0])
        try:
            inner = open_plain(path, replace(resolved, storage=storage, files=tuple(plain),
                                             problems=tuple(problems)))
        except BagError as exc:
            text = _Problems([str(exc)], copies)[0]
            told = [p for p in problems if p not in resolved.problems]
            raise BagError(text + (f" ({'; '.join(told)})" if told else "")) from None
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return CompressedBag(inner, compression, resolved.files, folder, copies)
