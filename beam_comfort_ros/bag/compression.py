"""Compressed rosbag2 bags: ``ros2 bag record --compression-mode file|message
--compression-format zstd``.

rosbag2 names a bag's compression in ``metadata.yaml`` (``compression_format``,
``compression_mode``; both empty for a plain bag) and ships one format, ``zstd``:

``FILE``
    every storage file is compressed whole once it is closed (``<name>_0.db3.zstd``,
    ``<name>_0.mcap.zstd``). A file is decompressed into a temporary folder of its own
    (removed when the reader is collected or the process ends), then read like any other.
    A listed file that is not compressed (the last file of a recording that was stopped
    before it could compress it) is read as it is.
``MESSAGE``
    each message's serialized data is a zstd frame of its own; the storage files are plain.
    The payloads are decompressed as they are read.

A single file ending in ``.zstd`` (``x.mcap.zstd``, ``x.db3.zstd``) is read as a ``FILE`` bag
of one file.

Bounds, for bags nobody here wrote (a zstd "bomb" costs a few bytes per gigabyte): a file
is not decompressed past :data:`MAX_RATIO` times its compressed size (but at least
:data:`~.reader.MAX_CHUNK_BYTES`), nor past the free space of the temporary folder; the
part decompressed before such a limit, or before a damaged or truncated stream ends, is
still read, and a problem says where it stopped. A message is not decompressed past
:data:`~.storage.MAX_MESSAGE_BYTES` nor past :data:`MAX_RATIO` times its compressed size
(but at least :data:`MESSAGE_FLOOR_BYTES`); such a message, or one whose frame is damaged,
is dropped and counted per topic in the reader's problems.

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
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np

from ..core.errors import BagError
from .storage import (
    MAX_MESSAGE_BYTES,
    ZSTD_MAGIC,
    ResolvedBag,
    StorageReader,
    file_storage,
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


_SKIPPABLE = range(0x184D2A50, 0x184D2A60)
_FCS_BYTES = (0, 2, 4, 8)
_DICT_BYTES = (0, 1, 2, 4)


def walk_frames(fh: BinaryIO, size: int) -> tuple[int | None, str | None]:
    """Walk the frame and block headers of the zstd file ``fh`` (``size`` bytes) without
    decompressing: the content size its first frame declares (None if it declares none),
    and where the file stops being whole frames (None if it is).

    Format: RFC 8878, sections 3.1.1 (frames, blocks) and 3.1.2 (skippable frames).
    """
    first: int | None = None
    pos = 0
    frames = 0
    while pos < size:
        fh.seek(pos)
        head = fh.read(18)
        if len(head) < 4:
            break
        magic = int.from_bytes(head[:4], "little")
        if magic in _SKIPPABLE:
            if len(head) < 8:
                break
            pos += 8 + int.from_bytes(head[4:8], "little")
            continue
        if head[:4] != ZSTD_MAGIC:
            return first, (f"byte {pos} is not the start of a zstd frame (after {frames} "
                           "whole frames)")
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
                return first, _cut(pos, size, frames)
            header = int.from_bytes(block, "little")
            kind, length = (header >> 1) & 3, header >> 3
            if kind == 3:
                return first, f"byte {pos} holds a reserved zstd block type (a damaged frame)"
            pos += 3 + (1 if kind == 1 else length)
            if header & 1:
                break
        pos += 4 if (fhd >> 2) & 1 else 0
        if pos > size:
            return first, _cut(pos, size, frames)
        frames += 1
    return first, (None if pos == size else _cut(pos, size, frames))


def _cut(pos: int, size: int, frames: int) -> str:
    return f"the file ends at byte {size} inside zstd frame {frames + 1} (cut short)"


def decompress_file(src: Path, dst: Path, *, free_bytes: int | None = None) -> str | None:
    """Decompress the zstd file ``src`` into ``dst`` (a plain copy if ``src`` is not zstd).

    Stops at the limits of the module docstring. Returns None when the whole file was
    decompressed, else the problem in words (naming ``src``, what was decompressed and why
    it stopped); ``dst`` then holds what came before.

    Raises
    ------
    BagError
        ``src`` cannot be read or ``dst`` cannot be written.
    """
    import zstandard

    from .reader import MAX_CHUNK_BYTES

    if free_bytes is None:
        free_bytes = shutil.disk_usage(dst.parent).free
    room = free_bytes - _SPARE_BYTES
    try:
        size = src.stat().st_size
        with open(src, "rb") as fh:
            is_zstd = fh.read(len(ZSTD_MAGIC)) == ZSTD_MAGIC
            declared, damage = walk_frames(fh, size) if is_zstd else (None, None)
    except OSError as exc:
        raise BagError(f"{src}: cannot read: {exc}") from None
    if not is_zstd:
        if size > room:
            raise BagError(f"{src}: {size} bytes do not fit in the {free_bytes} bytes free "
                           f"in {dst.parent}")
        try:
            shutil.copyfile(src, dst)
        except OSError as exc:
            raise BagError(f"{dst}: cannot write: {exc}") from None
        return None
    cap = max(MAX_RATIO * size, MAX_CHUNK_BYTES)
    limit = min(cap, room)
    why_limit = (f"more than {MAX_RATIO} times its {size} compressed bytes" if limit == cap
                 else f"more than the {free_bytes} bytes free in {dst.parent}")
    if declared is not None and declared > limit:
        return f"{src}: its zstd frame declares {declared} bytes, {why_limit}; not read"
    written = 0
    try:
        with open(src, "rb") as fh, open(dst, "wb") as out, \
                zstandard.ZstdDecompressor().stream_reader(fh, read_across_frames=True
                                                           ) as stream:
            while True:
                block = stream.read(min(_BLOCK_BYTES, limit + 1 - written))
                if not block:
                    break
                written += len(block)
                if written > limit:
                    out.write(block[:len(block) - (written - limit)])
                    return (f"{src}: decompresses to {why_limit}; only its first {limit} "
                            "bytes are read")
                out.write(block)
    except zstandard.ZstdError as exc:
        return (f"{src}: the compressed stream is damaged after {written} decompressed "
                f"bytes (zstd: {exc}); what came before is read")
    except OSError as exc:
        raise BagError(f"{dst}: cannot write: {exc}") from None
    if damage is not None:
        return f"{src}: {damage}; the {written} bytes decompressed before are read"
    return None


def _remove(folder: str, owner: int) -> None:
    if os.getpid() == owner:  # not in a forked child that inherited the reader
        shutil.rmtree(folder, ignore_errors=True)


class CompressedBag:
    """A compressed bag, read through the reader of its storage (a
    :class:`~.storage.StorageReader` itself). ``files`` are the bag's own (compressed) files;
    ``problems`` are the inner reader's list, to which this adds its own, and in which the
    temporary copies are named by the files they come from."""

    def __init__(self, inner: StorageReader, compression: Compression,
                 files: Sequence[Path], folder: str | None = None,
                 copies: dict[str, str] | None = None) -> None:
        self.inner = inner
        self.compression = compression
        self.path = inner.path
        self.problems = inner.problems
        self.metadata = inner.metadata
        self.topics: dict[str, TopicInfo] = inner.topics
        self.start_time_ns = inner.start_time_ns
        self.end_time_ns = inner.end_time_ns
        self._files = list(files)
        self._copies = {} if copies is None else dict(copies)
        self._unpacker = _Unpacker(self.problems) if compression.mode == "message" else None
        if folder is not None:
            weakref.finalize(self, _remove, folder, os.getpid())
        self._tidy()

    @property
    def message_count(self) -> int:
        return self.inner.message_count

    @property
    def duration_ns(self) -> int:
        return self.inner.duration_ns

    @property
    def files(self) -> list[Path]:
        return list(self._files)

    def _tidy(self) -> None:
        """Name the bag's files in the problems, not their temporary copies (in place)."""
        for i, problem in enumerate(self.problems):
            for copy, src in self._copies.items():
                problem = problem.replace(copy, f"{src} (decompressed)")
            self.problems[i] = problem

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        unpacker = self._unpacker
        try:
            if unpacker is None:
                yield from self.inner.messages(topics)
                return
            for msg in self.inner.messages(topics):
                data = unpacker.unpack(msg.topic, msg.data)
                if data is not None:
                    yield replace(msg, data=data)
        finally:
            if unpacker is not None:
                unpacker.report()
            self._tidy()

    def message_batches(self, topics: Iterable[str] | None = None
                        ) -> Iterator[MessageBatch]:
        unpacker = self._unpacker
        try:
            if unpacker is None:
                yield from self.inner.message_batches(topics)
                return
            for batch in self.inner.message_batches(topics):
                yield unpacker.unpack_batch(batch)
        finally:
            if unpacker is not None:
                unpacker.report()
            self._tidy()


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

    def unpack_batch(self, batch: MessageBatch) -> MessageBatch:
        from .reader import MessageBatch

        outs = [self.unpack(batch.topic, d) for d in batch.datas]
        keep = np.fromiter((o is not None for o in outs), dtype=bool, count=len(outs))
        kept = [o for o in outs if o is not None]
        lengths = np.fromiter((len(o) for o in kept), dtype=np.int64, count=len(kept))
        offsets = np.zeros_like(lengths)
        if lengths.size > 1:
            np.cumsum(lengths[:-1], out=offsets[1:])
        return MessageBatch(batch.topic, batch.msgtype, batch.log_times_ns[keep],
                            batch.publish_times_ns[keep], b"".join(kept), offsets, lengths,
                            batch.block)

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
    folder = tempfile.mkdtemp(prefix="beam-comfort-unzstd-")
    try:
        plain: list[Path] = []
        copies: dict[str, str] = {}
        problems = list(resolved.problems)
        for src in resolved.files:
            dst = Path(folder) / plain_name(src)
            problem = decompress_file(src, dst)
            if problem is not None:
                problems.append(problem)
            if dst.is_file() and dst.stat().st_size > 0:
                plain.append(dst)
                copies[str(dst)] = str(src)
        if not plain:
            raise BagError(f"{path}: no file could be decompressed: {'; '.join(problems)}")
        storage = resolved.storage if resolved.metadata is not None else file_storage(plain[0])
        inner = open_plain(path, replace(resolved, storage=storage, files=tuple(plain),
                                         problems=tuple(problems)))
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return CompressedBag(inner, compression, resolved.files, folder, copies)
