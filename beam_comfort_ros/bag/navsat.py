"""CDR codec of ``sensor_msgs/msg/NavSatFix`` (XCDR1, little endian, as ``rclpy`` writes it).

Layout after the 4-byte encapsulation header (offsets from its end): the header (stamp, frame
id string), ``status.status`` (int8), ``status.service`` (uint16, aligned to 2), ``latitude``,
``longitude``, ``altitude`` and ``position_covariance[9]`` (float64, aligned to 8), then
``position_covariance_type`` (uint8). A fix arrives about once a second, so one message at a
time with :mod:`struct` is fast enough.

:func:`fix_samples` is the decoder of the ``fix`` stream (:mod:`beam_comfort_ros.core.streams`)
for the live node and for replay alike, so that both hand the pipeline the same samples.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..core.errors import DataError
from ..core.stamps import ns_of
from ..core.streams import NAVSATFIX_TYPE, StreamSamples
from .cdr import CDR_LE_HEADER, split_stamp_ns

__all__ = ["NAVSATFIX_TYPE", "NavSatFixSample", "decode_navsatfix",
           "encode_navsatfix", "fix_samples"]
STATUS_NO_FIX = -1
STATUS_FIX = 0
SERVICE_GPS = 1


def _align(n: int, k: int) -> int:
    return (n + k - 1) // k * k


@dataclass(frozen=True)
class NavSatFixSample:
    """One decoded fix (degrees, metres)."""

    stamp_ns: int
    frame_id: str
    status: int
    service: int
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    position_covariance: tuple[float, ...]
    position_covariance_type: int

    @property
    def valid(self) -> bool:
        """A fix (status >= 0) with finite latitude and longitude."""
        return (self.status >= STATUS_FIX and math.isfinite(self.latitude_deg)
                and math.isfinite(self.longitude_deg))


def encode_navsatfix(stamp_ns: int, frame_id: str, latitude_deg: float, longitude_deg: float,
                     altitude_m: float = 0.0, *, status: int = STATUS_FIX,
                     service: int = SERVICE_GPS,
                     position_covariance: tuple[float, ...] = (0.0,) * 9,
                     position_covariance_type: int = 0) -> bytes:
    """Serialize one ``sensor_msgs/msg/NavSatFix``."""
    if len(position_covariance) != 9:
        raise DataError(f"position_covariance: expected 9 values, got "
                        f"{len(position_covariance)}")
    raw = frame_id.encode("utf-8") + b"\x00"
    sec, nanosec = split_stamp_ns(stamp_ns)
    out = bytearray(struct.pack("<iII", sec, nanosec, len(raw)) + raw)
    out += struct.pack("<b", int(status))
    out += b"\x00" * (_align(len(out), 2) - len(out))
    out += struct.pack("<H", int(service))
    out += b"\x00" * (_align(len(out), 8) - len(out))
    out += struct.pack("<12d", float(latitude_deg), float(longitude_deg), float(altitude_m),
                       *(float(c) for c in position_covariance))
    out += struct.pack("<B", int(position_covariance_type))
    return CDR_LE_HEADER + bytes(out)


def decode_navsatfix(data: bytes) -> NavSatFixSample:
    """Decode one ``sensor_msgs/msg/NavSatFix``; :class:`DataError` naming what is wrong."""
    if len(data) < 16 or data[:2] != b"\x00\x01":
        raise DataError(f"NavSatFix: not little-endian CDR ({bytes(data[:4])!r}, "
                        f"{len(data)} bytes)")
    body = memoryview(data)[4:]
    sec, nanosec, slen = struct.unpack_from("<iII", body, 0)
    end = 12 + slen
    need = _align(_align(end + 1, 2) + 2, 8) + 12 * 8 + 1
    if slen == 0 or len(body) < need:
        raise DataError(f"NavSatFix: {len(data)} bytes, too short for a frame id of {slen}")
    raw = bytes(body[12:end])
    if raw[-1:] != b"\x00":
        raise DataError("NavSatFix: frame id is not NUL-terminated")
    (status,) = struct.unpack_from("<b", body, end)
    pos = _align(end + 1, 2)
    (service,) = struct.unpack_from("<H", body, pos)
    pos = _align(pos + 2, 8)
    vals = struct.unpack_from("<12d", body, pos)
    (cov_type,) = struct.unpack_from("<B", body, pos + 96)
    try:
        frame = raw[:-1].decode("utf-8")
    except UnicodeDecodeError:
        raise DataError("NavSatFix: frame id is not UTF-8") from None
    return NavSatFixSample(stamp_ns=ns_of(sec, nanosec), frame_id=frame,
                           status=int(status), service=int(service), latitude_deg=vals[0],
                           longitude_deg=vals[1], altitude_m=vals[2],
                           position_covariance=tuple(vals[3:]),
                           position_covariance_type=int(cov_type))


def fix_samples(datas: Iterable[bytes]) -> StreamSamples:
    """Decode serialized NavSatFix messages into the ``fix`` stream's samples, one row
    ``(latitude_deg, longitude_deg, valid)`` per fix (one message at a time: fixes come about
    once a second)."""
    stamps: list[int] = []
    rows: list[tuple[float, float, float]] = []
    failed: list[str] = []
    for data in datas:
        try:
            fix = decode_navsatfix(data)
        except DataError as exc:
            failed.append(str(exc))
            continue
        stamps.append(fix.stamp_ns)
        rows.append((fix.latitude_deg, fix.longitude_deg, 1.0 if fix.valid else 0.0))
    return StreamSamples(np.asarray(stamps, dtype=np.int64),
                      np.asarray(rows, dtype=np.float64).reshape(-1, 3), tuple(failed))
