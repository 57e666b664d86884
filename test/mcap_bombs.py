"""MCAP files with a hostile chunk inserted: a decompression bomb (zstd-compressed zeros,
built streaming, so that the uncompressed bytes never exist in memory) or a chunk that
declares an absurd uncompressed size. The file keeps a valid summary (chunk indexes shifted,
one more for the new chunk) or, with ``summary=False``, ends after the data section."""

from __future__ import annotations

import struct
from pathlib import Path

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.reader import SeekingReader
from mcap.records import Chunk, ChunkIndex, DataEnd, Footer, Statistics

MAGIC = b"\x89MCAP0\r\n"


def zstd_zeros(nbytes: int, declared: int | None = None) -> bytes:
    """``nbytes`` zeros compressed by zstd, fed in 1 MiB pieces; the frame header says
    ``declared`` (default ``nbytes``) as its content size."""
    cobj = zstandard.ZstdCompressor(level=3).compressobj(size=nbytes if declared is None
                                                         else declared)
    piece = bytes(1 << 20)
    out = []
    left = nbytes
    while left > 0:
        n = min(left, len(piece))
        out.append(cobj.compress(piece[:n]))
        left -= n
    out.append(cobj.flush())
    return b"".join(out)


def _record(record: object) -> bytes:
    builder = RecordBuilder()
    record.write(builder)  # type: ignore[attr-defined]
    return bytes(builder.end())


def insert_chunk(src: Path, dst: Path, *, compressed: bytes, uncompressed_size: int,
                 after: int = 0, summary: bool = True) -> int:
    """Copy MCAP ``src`` to ``dst`` with a zstd chunk record (``compressed`` data,
    ``uncompressed_size`` declared) inserted after the ``after``-th chunk (and its message
    indexes). Returns the byte offset of the inserted chunk."""
    data = src.read_bytes()
    with open(src, "rb") as fh:
        summ = SeekingReader(fh).get_summary()
    assert summ is not None and summ.statistics is not None
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)
    data_end = summary_start - 13
    assert data[data_end] == 0x0F, "the data section does not end where expected"
    indexes = sorted(summ.chunk_indexes, key=lambda c: c.chunk_start_offset)
    ref = indexes[after]
    at = ref.chunk_start_offset + ref.chunk_length + ref.message_index_length
    start_ns = ref.message_end_time
    end_ns = indexes[after + 1].message_start_time if after + 1 < len(indexes) else start_ns
    bomb = _record(Chunk(message_start_time=start_ns, message_end_time=end_ns,
                         uncompressed_size=uncompressed_size, uncompressed_crc=0,
                         compression="zstd", data=compressed))
    shift = len(bomb)
    body = data[:at] + bomb + data[at:data_end] + _record(DataEnd(data_section_crc=0))
    if not summary:
        dst.write_bytes(body)
        return at
    moved = [ChunkIndex(
        message_start_time=c.message_start_time, message_end_time=c.message_end_time,
        chunk_start_offset=c.chunk_start_offset + (shift if c.chunk_start_offset >= at else 0),
        chunk_length=c.chunk_length,
        message_index_offsets={k: v + (shift if v >= at else 0)
                               for k, v in c.message_index_offsets.items()},
        message_index_length=c.message_index_length, compression=c.compression,
        compressed_size=c.compressed_size, uncompressed_size=c.uncompressed_size)
        for c in indexes]
    moved.insert(after + 1, ChunkIndex(
        message_start_time=start_ns, message_end_time=end_ns, chunk_start_offset=at,
        chunk_length=len(bomb), message_index_offsets={}, message_index_length=0,
        compression="zstd", compressed_size=len(compressed),
        uncompressed_size=uncompressed_size))
    st = summ.statistics
    parts = [_record(s) for s in summ.schemas.values()]
    parts += [_record(c) for c in summ.channels.values()]
    parts.append(_record(Statistics(
        message_count=st.message_count, schema_count=st.schema_count,
        channel_count=st.channel_count, attachment_count=st.attachment_count,
        metadata_count=st.metadata_count, chunk_count=st.chunk_count + 1,
        message_start_time=st.message_start_time, message_end_time=st.message_end_time,
        channel_message_counts=dict(st.channel_message_counts))))
    parts += [_record(c) for c in moved]
    new_summary_start = len(body)
    footer = _record(Footer(summary_start=new_summary_start, summary_offset_start=0,
                            summary_crc=0))
    dst.write_bytes(body + b"".join(parts) + footer + MAGIC)
    return at
