"""The fast CDR codecs against rclpy.serialization (the reference implementation)."""

from __future__ import annotations

import glob
import struct

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from ref_paths import REF_BAGS
from sensor_msgs.msg import Imu

from beam_comfort_ros.bag import cdr
from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.bag.writer import BagWriter
from beam_comfort_ros.core.errors import DataError

FRAME_IDS = ["", "a", "ab", "abc", "abcd", "abcde", "abcdef", "abcdefg", "abcdefgh",
             "abcdefghi", "journal_box_front_left_axle_1", "x" * 100, "wagen_é", "日本"]


def _imu(stamp_ns: int, frame_id: str, rng: np.random.Generator) -> Imu:
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.header.frame_id = frame_id
    q = rng.normal(size=4)
    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = q.tolist()
    m.orientation_covariance = rng.normal(size=9).tolist()
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = rng.normal(size=3)
    m.angular_velocity_covariance = rng.normal(size=9).tolist()
    a = rng.normal(scale=3.0, size=3)
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = a.tolist()
    m.linear_acceleration_covariance = rng.normal(size=9).tolist()
    return m


def _twist(stamp_ns: int, frame_id: str, rng: np.random.Generator) -> TwistStamped:
    m = TwistStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.header.frame_id = frame_id
    v = rng.normal(size=6) * 10
    m.twist.linear.x, m.twist.linear.y, m.twist.linear.z = v[:3].tolist()
    m.twist.angular.x, m.twist.angular.y, m.twist.angular.z = v[3:].tolist()
    return m


def _padding_mask(data: bytes) -> np.ndarray:
    """True for every byte that is not alignment padding after the frame id."""
    (strlen,) = struct.unpack_from("<I", data, 12)
    keep = np.ones(len(data), dtype=bool)
    keep[16 + strlen:4 + ((12 + strlen + 7) & ~7)] = False
    return keep


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.mark.parametrize("frame_id", FRAME_IDS)
def test_encode_imu_equals_rclpy(frame_id: str) -> None:
    stamp_ns = 1_700_000_123_456_789_012
    data = cdr.encode_imu(stamp_ns, frame_id, -9.80665, accel_x_mps2=0.25, accel_y_mps2=-1.5)
    msg = deserialize_message(data, Imu)
    assert msg.header.frame_id == frame_id
    assert _stamp_ns(msg) == stamp_ns
    assert (msg.linear_acceleration.x, msg.linear_acceleration.y,
            msg.linear_acceleration.z) == (0.25, -1.5, -9.80665)
    assert msg.orientation.w == 1.0 and msg.orientation_covariance[0] == -1.0
    assert msg.angular_velocity_covariance[0] == -1.0
    assert list(msg.linear_acceleration_covariance) == [0.0] * 9
    reference = bytes(serialize_message(msg))
    assert len(reference) == len(data)
    keep = _padding_mask(reference)
    assert (np.frombuffer(reference, np.uint8)[keep] == np.frombuffer(data, np.uint8)[keep]).all()
    assert set(np.frombuffer(data, np.uint8)[~keep].tolist()) <= {0}


@pytest.mark.parametrize("frame_id", FRAME_IDS)
def test_encode_twist_stamped_equals_rclpy(frame_id: str) -> None:
    data = cdr.encode_twist_stamped(42_000_000_007, frame_id, 83.333)
    msg = deserialize_message(data, TwistStamped)
    assert (msg.header.frame_id, _stamp_ns(msg), msg.twist.linear.x) == (frame_id,
                                                                         42_000_000_007, 83.333)
    assert (msg.twist.linear.y, msg.twist.angular.z) == (0.0, 0.0)
    reference = bytes(serialize_message(msg))
    keep = _padding_mask(reference)
    assert len(reference) == len(data)
    assert (np.frombuffer(reference, np.uint8)[keep] == np.frombuffer(data, np.uint8)[keep]).all()


def test_batch_encoders_equal_single_encoders() -> None:
    rng = np.random.default_rng(1)
    stamps = 1_600_000_000_000_000_000 + np.cumsum(rng.integers(1, 2_000_000, size=50))
    accel = rng.normal(size=50)
    for frame_id in ("", "abc", "front_box"):
        batch = cdr.encode_imu_batch(stamps, frame_id, accel, accel_x_mps2=0.5)
        assert batch == [cdr.encode_imu(int(s), frame_id, float(a), accel_x_mps2=0.5)
                         for s, a in zip(stamps, accel, strict=True)]
        tw = cdr.encode_twist_stamped_batch(stamps, frame_id, accel * 10)
        assert tw == [cdr.encode_twist_stamped(int(s), frame_id, float(a) * 10)
                      for s, a in zip(stamps, accel, strict=True)]


def test_decode_imu_batch_equals_rclpy_on_mixed_lengths() -> None:
    rng = np.random.default_rng(7)
    msgs = []
    for i in range(600):
        frame_id = FRAME_IDS[int(rng.integers(len(FRAME_IDS)))]
        stamp = int(rng.integers(0, 2**31 - 1)) * 1_000_000_000 + int(rng.integers(0, 10**9))
        msgs.append(_imu(stamp if i % 50 else 0, frame_id, rng))
    datas = [bytes(serialize_message(m)) for m in msgs]  # rclpy bytes, garbage in the padding
    batch = cdr.decode_imu_batch(datas)
    assert batch.errors == ()
    assert batch.index.tolist() == list(range(len(msgs)))
    for k in range(len(msgs)):
        ref = deserialize_message(datas[k], Imu)
        assert batch.stamps_ns[k] == _stamp_ns(ref)
        assert batch.frame_ids[k] == ref.header.frame_id
        assert batch.accel_mps2[k].tolist() == [ref.linear_acceleration.x,
                                                ref.linear_acceleration.y,
                                                ref.linear_acceleration.z]
        assert batch.angular_velocity_rad_s[k].tolist() == [ref.angular_velocity.x,
                                                            ref.angular_velocity.y,
                                                            ref.angular_velocity.z]
        assert batch.orientation_xyzw[k].tolist() == [ref.orientation.x, ref.orientation.y,
                                                      ref.orientation.z, ref.orientation.w]
        single = cdr.decode_imu(datas[k])
        assert single.linear_acceleration_covariance == tuple(
            ref.linear_acceleration_covariance)
        assert single.orientation_covariance == tuple(ref.orientation_covariance)


def test_decode_twist_stamped_batch_equals_rclpy() -> None:
    rng = np.random.default_rng(3)
    msgs = [_twist(int(rng.integers(0, 2**62)) % (2**31 * 10**9), FRAME_IDS[i % len(FRAME_IDS)],
                   rng) for i in range(200)]
    datas = [bytes(serialize_message(m)) for m in msgs]
    batch = cdr.decode_twist_stamped_batch(datas)
    assert batch.errors == () and len(batch) == len(msgs)
    for k in range(len(msgs)):
        ref = deserialize_message(datas[k], TwistStamped)
        assert batch.stamps_ns[k] == _stamp_ns(ref)
        assert batch.frame_ids[k] == ref.header.frame_id
        assert batch.linear_mps[k].tolist() == [ref.twist.linear.x, ref.twist.linear.y,
                                                ref.twist.linear.z]
        assert batch.angular_rad_s[k].tolist() == [ref.twist.angular.x, ref.twist.angular.y,
                                                   ref.twist.angular.z]
        single = cdr.decode_twist_stamped(datas[k])
        assert single.linear_mps == tuple(batch.linear_mps[k])


def _corruptions(good: bytes) -> dict[str, bytes]:
    strlen_plus = bytearray(good)
    struct.pack_into("<I", strlen_plus, 12, struct.unpack_from("<I", good, 12)[0] + 8)
    no_nul = bytearray(good)
    (strlen,) = struct.unpack_from("<I", good, 12)
    no_nul[16 + strlen - 1] = ord("x")
    zero_len = bytearray(good)
    struct.pack_into("<I", zero_len, 12, 0)
    return {
        "cut": good[:-8], "extra": good + b"\x00" * 8, "big_endian": b"\x00\x00" + good[2:],
        "xcdr2": b"\x00\x07" + good[2:], "strlen": bytes(strlen_plus), "no_nul": bytes(no_nul),
        "zero_len": bytes(zero_len), "tiny": good[:3], "empty": b"",
    }


@pytest.mark.parametrize("frame_id", ["", "abc", "abcd", "front"])
def test_malformed_payloads_are_reported_never_decoded(frame_id: str) -> None:
    good = cdr.encode_imu(5_000_000_000, frame_id, 1.5)
    bad = _corruptions(good)
    datas = [good] + list(bad.values()) + [good]
    batch = cdr.decode_imu_batch(datas)
    assert batch.index.tolist() == [0, len(datas) - 1]
    assert batch.accel_mps2[:, 2].tolist() == [1.5, 1.5]
    assert [i for i, _ in batch.errors] == list(range(1, len(datas) - 1))
    reasons = dict(batch.errors)
    assert "CDR_BE" in reasons[3] and "CDR2_LE" in reasons[4]
    for name, data in bad.items():
        with pytest.raises(DataError):
            cdr.decode_imu(data)
        # the same bytes are no valid TwistStamped either
        assert len(cdr.decode_twist_stamped_batch([data])) == 0, name


def test_imu_payload_is_not_taken_for_a_twist() -> None:
    imu = cdr.encode_imu(1, "f", 2.0)
    twist = cdr.encode_twist_stamped(1, "f", 2.0)
    assert cdr.decode_twist_stamped_batch([imu]).errors[0][0] == 0
    assert cdr.decode_imu_batch([twist]).errors[0][0] == 0


def test_stamp_split_and_limits() -> None:
    assert cdr.split_stamp_ns(1_500_000_001) == (1, 500_000_001)
    assert cdr.split_stamp_ns(-1) == (-1, 999_999_999)
    m = deserialize_message(cdr.encode_imu(-1_700_000_000, "", 0.0), Imu)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (-2, 300_000_000)
    with pytest.raises(DataError):
        cdr.encode_imu(2**31 * 1_000_000_000, "", 0.0)
    with pytest.raises(DataError):
        cdr.encode_imu_batch(np.array([0, 2**31 * 1_000_000_000]), "", np.zeros(2))
    with pytest.raises(DataError):
        cdr.encode_imu(0, "", 0.0, orientation_covariance=(0.0,) * 8)


def _compare_bag(path: str) -> int:
    """Decode every Imu/TwistStamped of a bag both ways; return how many were compared."""
    reader = BagReader(path)
    compared = 0
    for batch in reader.message_batches():
        if batch.msgtype == cdr.IMU_TYPE:
            fast = cdr.decode_imu_batch(batch.datas)
            assert fast.errors == ()
            for k, data in enumerate(batch.datas):
                ref = deserialize_message(data, Imu)
                assert fast.stamps_ns[k] == _stamp_ns(ref)
                assert fast.accel_mps2[k, 2] == ref.linear_acceleration.z
                assert fast.frame_ids[k] == ref.header.frame_id
            compared += len(batch)
        elif batch.msgtype == cdr.TWIST_STAMPED_TYPE:
            fast_t = cdr.decode_twist_stamped_batch(batch.datas)
            assert fast_t.errors == ()
            for k, data in enumerate(batch.datas):
                ref_t = deserialize_message(data, TwistStamped)
                assert fast_t.stamps_ns[k] == _stamp_ns(ref_t)
                assert fast_t.linear_mps[k, 0] == ref_t.twist.linear.x
            compared += len(batch)
    return compared


def test_fast_paths_on_every_bag(tmp_path) -> None:
    """Every reference bag (none of them records Imu or TwistStamped) and a bag of
    rclpy-serialized messages: the fast decoders agree with rclpy on every such message."""
    rng = np.random.default_rng(11)
    with BagWriter(tmp_path / "rclpy_made") as bag:
        bag.add_topic("/imu", cdr.IMU_TYPE)
        bag.add_topic("/speed", cdr.TWIST_STAMPED_TYPE)
        for i in range(300):
            fid = FRAME_IDS[i % len(FRAME_IDS)]
            bag.write("/imu", bytes(serialize_message(_imu(i * 1_000_000, fid, rng))),
                      i * 1_000_000)
            if i % 10 == 0:
                bag.write("/speed", bytes(serialize_message(_twist(i * 1_000_000, fid, rng))),
                          i * 1_000_000)
    ref_bags = sorted(glob.glob(str(REF_BAGS / "*.mcap"))) + [str(REF_BAGS / "talker")]
    ref_counts = {p: _compare_bag(p) for p in ref_bags}
    assert len(ref_counts) == 3
    for p in ref_bags:
        types = {t.msgtype for t in BagReader(p).topics.values()}
        expected = sum(t.message_count for t in BagReader(p).topics.values()
                       if t.msgtype in (cdr.IMU_TYPE, cdr.TWIST_STAMPED_TYPE))
        assert ref_counts[p] == expected, (p, types)
    assert _compare_bag(str(tmp_path / "rclpy_made")) == 330
