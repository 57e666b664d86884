"""Fast CDR codecs of ``sensor_msgs/msg/Imu`` and ``geometry_msgs/msg/TwistStamped``
(and an encoder of ``sensor_msgs/msg/JointState``, the type of the outputs).

Both types have a fixed layout once the length of ``header.frame_id`` is known (XCDR1,
little endian, what ``rmw_fastrtps`` and ``rclpy.serialization`` produce):

====================  ==========================================================
bytes                 content (offsets after the 4-byte encapsulation header)
====================  ==========================================================
``00 01 00 00``       encapsulation: CDR_LE, options 0
0 .. 4                ``header.stamp.sec`` (int32)
4 .. 8                ``header.stamp.nanosec`` (uint32)
8 .. 12               ``s`` = ``len(frame_id.encode()) + 1`` (uint32)
12 .. 12+s            ``frame_id`` and its NUL
pad to 8              zero bytes, so that the float64 fields start on a multiple of 8
then                  Imu: orientation (4 float64), orientation_covariance (9),
                      angular_velocity (3), angular_velocity_covariance (9),
                      linear_acceleration (3), linear_acceleration_covariance (9):
                      296 bytes. TwistStamped: twist.linear (3), twist.angular (3): 48.
====================  ==========================================================

The batch decoders group messages by total length, so that within a group every field is at
a fixed offset and the whole group is decoded with a few numpy operations. Every message is
checked (encapsulation kind, string length against the total length, NUL terminator); a
message that fails is reported in ``errors`` with its index and the reason,
never decoded into a wrong number. Padding written by this module is zero (``rclpy`` leaves
whatever was in memory there, which no reader looks at).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import DataError
from ..core.stamps import NS_PER_S, SEC_MAX, SEC_MIN
from ..core.streams import IMU_TYPE as IMU_TYPE  # the types this module codes
from ..core.streams import TWIST_STAMPED_TYPE as TWIST_STAMPED_TYPE
from .arrays import distinct

#: Encapsulation header of CDR, little endian (XCDR1), options 0.
CDR_LE_HEADER = b"\x00\x01\x00\x00"
_ENCAPSULATION_KINDS = {
    b"\x00\x00": "CDR_BE", b"\x00\x01": "CDR_LE", b"\x00\x02": "PL_CDR_BE",
    b"\x00\x03": "PL_CDR_LE", b"\x00\x06": "CDR2_BE", b"\x00\x07": "CDR2_LE",
    b"\x00\x08": "D_CDR2_BE", b"\x00\x09": "D_CDR2_LE", b"\x00\x0a": "PL_CDR2_BE",
    b"\x00\x0b": "PL_CDR2_LE",
}

_IMU_TAIL = 296  # 37 float64 after the header
_TWIST_TAIL = 48  # 6 float64

#: Covariance with element 0 = -1: "no estimate of this quantity" (sensor_msgs/Imu convention).
NO_ESTIMATE = (-1.0,) + (0.0,) * 8
UNKNOWN_COVARIANCE = (0.0,) * 9


def _align8(n: int) -> int:
    return (n + 7) & ~7


def _header_bytes(frame_id: str) -> tuple[bytes, int]:
    """Encoded frame id with NUL, and the offset (after the encapsulation) of the body."""
    raw = frame_id.encode("utf-8") + b"\x00"
    return raw, _align8(12 + len(raw))


def split_stamp_ns(stamp_ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> ``(sec, nanosec)`` of builtin_interfaces/Time (floor division).

    Raises
    ------
    DataError
        If ``sec`` does not fit an int32.
    """
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    if not SEC_MIN <= sec <= SEC_MAX:
        raise DataError(f"stamp {stamp_ns} ns: seconds {sec} do not fit builtin_interfaces/Time")
    return sec, nanosec


def _split_stamps_ns(stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sec, nanosec = np.divmod(stamps_ns, NS_PER_S)
    if sec.size and (sec.min() < SEC_MIN or sec.max() > SEC_MAX):
        raise DataError("stamps: seconds do not fit builtin_interfaces/Time (int32)")
    return sec.astype("<i4"), nanosec.astype("<u4")


def _vec(values: Sequence[float], n: int, name: str) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if len(out) != n:
        raise DataError(f"{name}: expected {n} values, got {len(out)}")
    return out


# --- encoding --------------------------------------------------------------------------------

def encode_imu(stamp_ns: int, frame_id: str, accel_z_mps2: float, *,
               accel_x_mps2: float = 0.0, accel_y_mps2: float = 0.0,
               orientation_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
               orientation_covariance: Sequence[float] = NO_ESTIMATE,
               angular_velocity_rad_s: Sequence[float] = (0.0, 0.0, 0.0),
               angular_velocity_covariance: Sequence[float] = NO_ESTIMATE,
               linear_acceleration_covariance: Sequence[float] = UNKNOWN_COVARIANCE) -> bytes:
    """Serialize one ``sensor_msgs/msg/Imu`` (CDR, as ``rclpy.serialization`` would).

    The defaults describe a journal-box accelerometer: no orientation and no angular velocity
    estimate (element 0 of their covariances is -1), acceleration covariance unknown (zeros).

    Parameters
    ----------
    stamp_ns : int
        Header stamp, integer nanoseconds since the epoch.
    frame_id : str
        Header frame id.
    accel_z_mps2 : float
        ``linear_acceleration.z`` in m/s^2.
    """
    raw, body = _header_bytes(frame_id)
    sec, nanosec = split_stamp_ns(stamp_ns)
    values = (
        _vec(orientation_xyzw, 4, "orientation_xyzw")
        + _vec(orientation_covariance, 9, "orientation_covariance")
        + _vec(angular_velocity_rad_s, 3, "angular_velocity_rad_s")
        + _vec(angular_velocity_covariance, 9, "angular_velocity_covariance")
        + (float(accel_x_mps2), float(accel_y_mps2), float(accel_z_mps2))
        + _vec(linear_acceleration_covariance, 9, "linear_acceleration_covariance")
    )
    pad = body - 12 - len(raw)
    return b"".join((CDR_LE_HEADER, struct.pack("<iII", sec, nanosec, len(raw)), raw,
                     b"\x00" * pad, struct.pack("<37d", *values)))


def encode_twist_stamped(stamp_ns: int, frame_id: str, linear_x_mps: float, *,
                         linear_yz_mps: Sequence[float] = (0.0, 0.0),
                         angular_rad_s: Sequence[float] = (0.0, 0.0, 0.0)) -> bytes:
    """Serialize one ``geometry_msgs/msg/TwistStamped`` with ``twist.linear.x`` in m/s."""
    raw, body = _header_bytes(frame_id)
    sec, nanosec = split_stamp_ns(stamp_ns)
    values = ((float(linear_x_mps),) + _vec(linear_yz_mps, 2, "linear_yz_mps")
              + _vec(angular_rad_s, 3, "angular_rad_s"))
    pad = body - 12 - len(raw)
    return b"".join((CDR_LE_HEADER, struct.pack("<iII", sec, nanosec, len(raw)), raw,
                     b"\x00" * pad, struct.pack("<6d", *values)))


def _encode_batch(stamps_ns: np.ndarray, frame_id: str, template_tail: np.ndarray,
                  columns: dict[int, np.ndarray | float]) -> list[bytes]:
    """Serialize ``n`` messages of one type that differ only in stamp and some float64s."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64).ravel()
    n = stamps_ns.size
    raw, body = _header_bytes(frame_id)
    tail_n = template_tail.size
    length = 4 + body + 8 * tail_n
    rows = np.zeros((n, length), dtype=np.uint8)
    rows[:, 0:4] = np.frombuffer(CDR_LE_HEADER, dtype=np.uint8)
    sec, nanosec = _split_stamps_ns(stamps_ns)
    rows[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    rows[:, 8:12] = nanosec.view(np.uint8).reshape(n, 4)
    rows[:, 12:16] = np.frombuffer(struct.pack("<I", len(raw)), dtype=np.uint8)
    rows[:, 16:16 + len(raw)] = np.frombuffer(raw, dtype=np.uint8)
    tail = np.empty((n, tail_n), dtype="<f8")
    tail[:] = template_tail
    for index, column in columns.items():
        col = np.asarray(column, dtype=np.float64).ravel()
        if col.size not in (1, n):
            raise DataError(f"batch encode: a column has {col.size} values for {n} stamps")
        tail[:, index] = col
    rows[:, 4 + body:] = tail.view(np.uint8).reshape(n, 8 * tail_n)
    buf = rows.tobytes()
    return [buf[i:i + length] for i in range(0, n * length, length)]


_IMU_TEMPLATE = np.array((0.0, 0.0, 0.0, 1.0) + NO_ESTIMATE + (0.0, 0.0, 0.0) + NO_ESTIMATE
                         + (0.0, 0.0, 0.0) + UNKNOWN_COVARIANCE, dtype=np.float64)
_IMU_ACCEL = 4 + 9 + 3 + 9  # index of linear_acceleration.x in the float64 tail


def encode_imu_batch(stamps_ns: np.ndarray, frame_id: str, accel_z_mps2: np.ndarray, *,
                     accel_x_mps2: np.ndarray | float = 0.0,
                     accel_y_mps2: np.ndarray | float = 0.0) -> list[bytes]:
    """Serialize many Imu messages at once (same frame id; same defaults as :func:`encode_imu`).

    Parameters
    ----------
    stamps_ns : array of int64
        Header stamps, nanoseconds.
    accel_z_mps2, accel_x_mps2, accel_y_mps2 : array or float
        Linear acceleration components, m/s^2 (scalars are broadcast).

    Returns
    -------
    list of bytes
        One CDR payload per stamp, equal to :func:`encode_imu` of each.
    """
    return _encode_batch(stamps_ns, frame_id, _IMU_TEMPLATE, {
        _IMU_ACCEL: accel_x_mps2, _IMU_ACCEL + 1: accel_y_mps2, _IMU_ACCEL + 2: accel_z_mps2,
    })


def encode_twist_stamped_batch(stamps_ns: np.ndarray, frame_id: str,
                               linear_x_mps: np.ndarray) -> list[bytes]:
    """Serialize many TwistStamped messages (``twist.linear.x`` in m/s, the rest zero)."""
    return _encode_batch(stamps_ns, frame_id, np.zeros(6), {0: linear_x_mps})


# --- decoding --------------------------------------------------------------------------------

@dataclass(frozen=True)
class ImuSample:
    """One decoded ``sensor_msgs/msg/Imu`` (SI units; covariances row major)."""

    stamp_ns: int
    frame_id: str
    orientation_xyzw: tuple[float, float, float, float]
    orientation_covariance: tuple[float, ...]
    angular_velocity_rad_s: tuple[float, float, float]
    angular_velocity_covariance: tuple[float, ...]
    linear_acceleration_mps2: tuple[float, float, float]
    linear_acceleration_covariance: tuple[float, ...]


@dataclass(frozen=True)
class TwistStampedSample:
    """One decoded ``geometry_msgs/msg/TwistStamped``."""

    stamp_ns: int
    frame_id: str
    linear_mps: tuple[float, float, float]
    angular_rad_s: tuple[float, float, float]


@dataclass(frozen=True)
class ImuBatch:
    """Decoded Imu messages of a batch, in input order, without the ones that failed.

    Attributes
    ----------
    index : int64 array (n,)
        Position of each decoded message in the input list.
    stamps_ns : int64 array (n,)
        Header stamps, nanoseconds.
    accel_mps2 : float64 array (n, 3)
        ``linear_acceleration`` x, y, z.
    angular_velocity_rad_s : float64 array (n, 3)
    orientation_xyzw : float64 array (n, 4)
    frame_ids : tuple of str (n,)
    errors : tuple of (int, str)
        Input position and reason of every message that could not be decoded.
    """

    index: np.ndarray
    stamps_ns: np.ndarray
    accel_mps2: np.ndarray
    angular_velocity_rad_s: np.ndarray
    orientation_xyzw: np.ndarray
    frame_ids: tuple[str, ...]
    errors: tuple[tuple[int, str], ...] = field(default=())

    def __len__(self) -> int:
        return int(self.index.size)


@dataclass(frozen=True)
class TwistStampedBatch:
    """Decoded TwistStamped messages of a batch (see :class:`ImuBatch`)."""

    index: np.ndarray
    stamps_ns: np.ndarray
    linear_mps: np.ndarray
    angular_rad_s: np.ndarray
    frame_ids: tuple[str, ...]
    errors: tuple[tuple[int, str], ...] = field(default=())

    def __len__(self) -> int:
        return int(self.index.size)


def _check_single(data: bytes, tail: int, what: str) -> tuple[int, int, str]:
    """Validate one payload; return (stamp_ns, body offset after encapsulation, frame id)."""
    reason = _problem(data, tail)
    if reason:
        raise DataError(f"{what}: {reason}")
    sec, nanosec, strlen = struct.unpack_from("<iII", data, 4)
    frame_id = _utf8(bytes(data[16:16 + strlen - 1]))
    return sec * NS_PER_S + nanosec, _align8(12 + strlen), frame_id


def _problem(data: bytes, tail: int) -> str:
    """Why ``data`` is not a fixed-layout message with a ``tail``-byte body ('' if it is)."""
    if len(data) < 4:
        return f"{len(data)} bytes, too short for a CDR encapsulation header"
    kind = bytes(data[0:2])
    if kind != b"\x00\x01":
        name = _ENCAPSULATION_KINDS.get(kind, f"unknown 0x{kind.hex()}")
        return f"encapsulation {name}, only CDR_LE (00 01) is supported"
    if len(data) < 16:
        return f"{len(data)} bytes, too short for a header"
    (strlen,) = struct.unpack_from("<I", data, 12)
    if strlen == 0:
        return "frame_id string length 0 (a CDR string holds at least its NUL)"
    expected = 4 + _align8(12 + strlen) + tail
    if len(data) != expected:
        return (f"{len(data)} bytes, but a frame_id of {strlen - 1} bytes makes the message "
                f"{expected} bytes")
    if data[16 + strlen - 1] != 0:
        return "frame_id is not NUL-terminated"
    return ""


def decode_imu(data: bytes) -> ImuSample:
    """Decode one ``sensor_msgs/msg/Imu`` CDR payload.

    Raises
    ------
    DataError
        If the payload is not CDR_LE or its size does not match its frame id.
    """
    stamp_ns, body, frame_id = _check_single(data, _IMU_TAIL, IMU_TYPE)
    v = struct.unpack_from("<37d", data, 4 + body)
    return ImuSample(stamp_ns=stamp_ns, frame_id=frame_id, orientation_xyzw=v[0:4],
                     orientation_covariance=v[4:13], angular_velocity_rad_s=v[13:16],
                     angular_velocity_covariance=v[16:25], linear_acceleration_mps2=v[25:28],
                     linear_acceleration_covariance=v[28:37])


def decode_twist_stamped(data: bytes) -> TwistStampedSample:
    """Decode one ``geometry_msgs/msg/TwistStamped`` CDR payload (raises DataError)."""
    stamp_ns, body, frame_id = _check_single(data, _TWIST_TAIL, TWIST_STAMPED_TYPE)
    v = struct.unpack_from("<6d", data, 4 + body)
    return TwistStampedSample(stamp_ns=stamp_ns, frame_id=frame_id, linear_mps=v[0:3],
                              angular_rad_s=v[3:6])


def _cdr_string(text: str, pos: int) -> tuple[bytes, int]:
    """A CDR string (aligned length, bytes, NUL) starting at ``pos``; its end."""
    raw = text.encode("utf-8") + b"\x00"
    pad = -pos % 4
    return b"\x00" * pad + struct.pack("<I", len(raw)) + raw, pos + pad + 4 + len(raw)


def _cdr_doubles(values: Sequence[float], pos: int) -> tuple[bytes, int]:
    """A CDR sequence of float64 (aligned count, then 8-aligned values) at ``pos``."""
    pad = -pos % 4
    out = b"\x00" * pad + struct.pack("<I", len(values))
    pos += pad + 4
    if values:
        pad = -pos % 8
        out += b"\x00" * pad + struct.pack(f"<{len(values)}d", *values)
        pos += pad + 8 * len(values)
    return out, pos


def encode_joint_state(sec: int, nanosec: int, frame_id: str, names: Sequence[str],
                       position: Sequence[float], velocity: Sequence[float],
                       effort: Sequence[float]) -> bytes:
    """CDR_LE bytes of a ``sensor_msgs/msg/JointState``, without building a message object.

    Byte for byte what ``rclpy.serialization`` writes, except that padding is zero (rclpy
    leaves stale memory there) and nothing follows the last field (rclpy appends a few bytes);
    rclpy reads the result back field for field (tested).
    """
    if not (SEC_MIN <= sec <= SEC_MAX and 0 <= nanosec < NS_PER_S):
        raise DataError(f"stamp ({sec}, {nanosec}) does not fit builtin_interfaces/Time")
    parts = [struct.pack("<iI", sec, nanosec)]
    part, pos = _cdr_string(frame_id, 8)
    parts.append(part)
    parts.append(b"\x00" * (-pos % 4) + struct.pack("<I", len(names)))
    pos += -pos % 4 + 4
    for name in names:
        part, pos = _cdr_string(name, pos)
        parts.append(part)
    for values in (position, velocity, effort):
        part, pos = _cdr_doubles(values, pos)
        parts.append(part)
    return CDR_LE_HEADER + b"".join(parts)


@dataclass(frozen=True)
class _Decoded:
    index: np.ndarray
    stamps_ns: np.ndarray
    values: np.ndarray  # (n, len(fields)) float64
    frame_ids: tuple[str, ...]
    errors: tuple[tuple[int, str], ...]


def gather_bytes(arr: np.ndarray, offsets: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """``arr[offsets[i] + columns[j]]`` as an (n, len(columns)) uint8 array.

    Rows are taken from a sliding-window view of the buffer (one row copy per message
    instead of one index per byte); the caller guarantees that every row lies in ``arr``.
    """
    if columns.size == 0:
        return np.zeros((offsets.size, 0), dtype=np.uint8)
    first = int(columns.min())
    width = int(columns.max()) - first + 1
    windows: np.ndarray = np.lib.stride_tricks.as_strided(
        arr, shape=(arr.size - width + 1, width), strides=(arr.strides[0], arr.strides[0]),
        writeable=False)
    rows: np.ndarray = windows[offsets + first]
    if width != columns.size:
        rows = rows[:, columns - first]
    return rows


def _field_runs(fields: np.ndarray) -> list[tuple[int, int, int]]:
    """``(output column, first field, count)`` of each run of consecutive field indices."""
    runs: list[tuple[int, int, int]] = []
    for column, f in enumerate(fields.tolist()):
        if runs and runs[-1][1] + runs[-1][2] == f:
            runs[-1] = (runs[-1][0], runs[-1][1], runs[-1][2] + 1)
        else:
            runs.append((column, f, 1))
    return runs


def _decode_buffer(buffer: bytes | np.ndarray, offsets: np.ndarray, lengths: np.ndarray,
                   tail: int, fields: np.ndarray, with_frames: bool = True) -> _Decoded:
    """Decode payloads lying at ``buffer[offsets[i]:offsets[i] + lengths[i]]``.

    Messages are grouped by length; in a group every field sits at a fixed offset, so each
    field is gathered for the whole group at once. ``fields`` are the float64 indices of the
    fixed-size tail to return; without ``with_frames`` the frame ids are checked (length,
    NUL) but not read (``frame_ids`` is empty).
    """
    arr = np.frombuffer(buffer, dtype=np.uint8) if not isinstance(buffer, np.ndarray) \
        else buffer
    offsets = np.asarray(offsets, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    n_fields = fields.size
    runs = _field_runs(fields)
    out_index: list[np.ndarray] = []
    out_stamps: list[np.ndarray] = []
    out_values: list[np.ndarray] = []
    out_frames: list[list[str]] = []
    errors: list[tuple[int, str]] = []

    def reject(indices: np.ndarray) -> None:
        for i in indices:
            o, n = int(offsets[i]), int(lengths[i])
            errors.append((int(i), _problem(arr[o:o + n].tobytes(), tail)
                           or "inconsistent layout"))

    outside = (offsets < 0) | (lengths < 0) | (offsets + lengths > arr.size)
    if outside.any():
        for i in np.flatnonzero(outside):
            errors.append((int(i), "payload lies outside the buffer"))
        lengths = np.where(outside, -1, lengths)
        unique_lengths = distinct(lengths[lengths >= 0])
    else:
        unique_lengths = distinct(lengths)
    for length in unique_lengths:
        length = int(length)
        members = np.flatnonzero(lengths == length) if unique_lengths.size > 1 or \
            outside.any() else np.arange(lengths.size)
        body_start = length - tail  # offset of the float64 tail from byte 0
        if length < 16 + tail or body_start % 8 != 4:
            reject(members)
            continue
        off = offsets[members]
        head = gather_bytes(arr, off, _HEAD_COLUMNS)
        strlen = head[:, 12:16].view("<u4").ravel().astype(np.int64)
        good = (head[:, 0] == 0) & (head[:, 1] == 1) & (strlen >= 1)
        good &= 4 + ((12 + strlen + 7) & ~7) == body_start
        nul_pos = off + np.clip(16 + strlen - 1, 0, length - 1)
        good &= arr[nul_pos] == 0
        if not good.all():
            reject(members[~good])
            head, members, strlen, off = head[good], members[good], strlen[good], off[good]
        frames: list[str] = [""] * members.size if with_frames else []
        string_lengths = distinct(strlen) if with_frames else strlen[:0]
        for s in string_lengths:
            s = int(s)
            sel = np.flatnonzero(strlen == s) if string_lengths.size > 1 \
                else np.arange(strlen.size)
            names = gather_bytes(arr, off[sel], np.arange(16, 16 + s - 1))
            if (names == names[:1]).all():
                texts = [_utf8(names[0].tobytes())] * sel.size
            else:
                texts = [_utf8(row.tobytes()) for row in names]
            if sel.size == len(frames):
                frames = texts
            else:
                for j, text in zip(sel, texts, strict=True):
                    frames[j] = text
        stamps = (head[:, 4:8].view("<i4").ravel().astype(np.int64) * NS_PER_S
                  + head[:, 8:12].view("<u4").ravel().astype(np.int64))
        values = np.empty((members.size, n_fields), dtype=np.float64)
        for column, first, count in runs:
            # one contiguous row copy per run of adjacent float64 fields
            rows = gather_bytes(arr, off, np.arange(body_start + 8 * first,
                                                    body_start + 8 * (first + count)))
            values[:, column:column + count] = rows.view("<f8")
        out_index.append(members)
        out_stamps.append(stamps)
        out_values.append(values)
        out_frames.append(frames)
    if len(out_index) == 1:
        index, stamps_ns, values_all = out_index[0], out_stamps[0], out_values[0]
        frame_ids = tuple(out_frames[0])
    elif out_index:
        index = np.concatenate(out_index)
        order = np.argsort(index, kind="stable")
        index = index[order]
        stamps_ns = np.concatenate(out_stamps)[order]
        values_all = np.concatenate(out_values)[order]
        all_frames = [f for group in out_frames for f in group]
        frame_ids = tuple(all_frames[j] for j in order) if with_frames else ()
    else:
        index = np.zeros(0, dtype=np.int64)
        stamps_ns = np.zeros(0, dtype=np.int64)
        values_all = np.zeros((0, n_fields), dtype=np.float64)
        frame_ids = ()
    errors.sort()
    return _Decoded(index=index.astype(np.int64, copy=False),
                    stamps_ns=stamps_ns.astype(np.int64, copy=False),
                    values=values_all.astype(np.float64, copy=False), frame_ids=frame_ids,
                    errors=tuple(errors))


def _decode_list(datas: Sequence[bytes], tail: int, fields: np.ndarray) -> _Decoded:
    lengths = np.fromiter((len(d) for d in datas), dtype=np.int64, count=len(datas))
    offsets = np.zeros(len(datas), dtype=np.int64)
    if len(datas) > 1:
        np.cumsum(lengths[:-1], out=offsets[1:])
    return _decode_buffer(b"".join(datas), offsets, lengths, tail, fields)


_HEAD_COLUMNS = np.arange(16)

#: float64 indices in the Imu tail: orientation x..w, angular velocity, linear acceleration
_IMU_FIELDS = np.array([0, 1, 2, 3, 13, 14, 15, 25, 26, 27])
_TWIST_FIELDS = np.arange(6)


def _imu_batch(d: _Decoded) -> ImuBatch:
    return ImuBatch(index=d.index, stamps_ns=d.stamps_ns,
                    accel_mps2=np.ascontiguousarray(d.values[:, 7:10]),
                    angular_velocity_rad_s=np.ascontiguousarray(d.values[:, 4:7]),
                    orientation_xyzw=np.ascontiguousarray(d.values[:, 0:4]),
                    frame_ids=d.frame_ids, errors=d.errors)


def _twist_batch(d: _Decoded) -> TwistStampedBatch:
    return TwistStampedBatch(index=d.index, stamps_ns=d.stamps_ns,
                             linear_mps=np.ascontiguousarray(d.values[:, 0:3]),
                             angular_rad_s=np.ascontiguousarray(d.values[:, 3:6]),
                             frame_ids=d.frame_ids, errors=d.errors)


def decode_imu_batch(datas: Sequence[bytes]) -> ImuBatch:
    """Decode many ``sensor_msgs/msg/Imu`` payloads at once (vectorised).

    Messages that are not valid fixed-layout CDR_LE Imu payloads are left out and listed in
    ``errors``; the others come back in input order (see ``index``).
    """
    return _imu_batch(_decode_list(datas, _IMU_TAIL, _IMU_FIELDS))


def decode_imu_buffer(buffer: bytes | np.ndarray, offsets: np.ndarray,
                      lengths: np.ndarray) -> ImuBatch:
    """As :func:`decode_imu_batch`, for payloads lying in one buffer (no copies per message).

    Payload ``i`` is ``buffer[offsets[i]:offsets[i] + lengths[i]]``; ``index`` and ``errors``
    refer to ``i``.
    """
    return _imu_batch(_decode_buffer(buffer, offsets, lengths, _IMU_TAIL, _IMU_FIELDS))


def decode_twist_stamped_batch(datas: Sequence[bytes]) -> TwistStampedBatch:
    """Decode many ``geometry_msgs/msg/TwistStamped`` payloads at once (vectorised)."""
    return _twist_batch(_decode_list(datas, _TWIST_TAIL, _TWIST_FIELDS))


@dataclass(frozen=True)
class ValueBatch:
    """Header stamps and one float64 field of a batch of messages (the pipeline's input).

    ``values`` is ``linear_acceleration.z`` (m/s^2) of Imu or ``twist.linear.x`` (m/s) of
    TwistStamped messages; ``index`` and ``errors`` as in :class:`ImuBatch`.
    """

    index: np.ndarray
    stamps_ns: np.ndarray
    values: np.ndarray
    errors: tuple[tuple[int, str], ...] = field(default=())

    def __len__(self) -> int:
        return int(self.index.size)


_IMU_ACCEL_Z = np.array([27])
_TWIST_LINEAR_X = np.array([0])


def _value_batch(d: _Decoded) -> ValueBatch:
    return ValueBatch(index=d.index, stamps_ns=d.stamps_ns, values=d.values[:, 0],
                      errors=d.errors)


def decode_accel_z_buffer(buffer: bytes | np.ndarray, offsets: np.ndarray,
                          lengths: np.ndarray) -> ValueBatch:
    """Stamps and ``linear_acceleration.z`` of Imu payloads in one buffer (as
    :func:`decode_imu_buffer`, the same checks, only these fields read)."""
    return _value_batch(_decode_buffer(buffer, offsets, lengths, _IMU_TAIL, _IMU_ACCEL_Z,
                                       with_frames=False))


def decode_linear_x_buffer(buffer: bytes | np.ndarray, offsets: np.ndarray,
                           lengths: np.ndarray) -> ValueBatch:
    """Stamps and ``twist.linear.x`` of TwistStamped payloads in one buffer (as
    :func:`decode_twist_stamped_batch`, the same checks, only these fields read)."""
    return _value_batch(_decode_buffer(buffer, offsets, lengths, _TWIST_TAIL, _TWIST_LINEAR_X,
                                       with_frames=False))


def _utf8(raw: bytes) -> str:
    """A frame id as ``rclpy`` returns it: up to the first NUL, invalid UTF-8 replaced."""
    return raw.split(b"\x00", 1)[0].decode("utf-8", "replace")
