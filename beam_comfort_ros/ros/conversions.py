"""The node's outputs as standard ``sensor_msgs/msg/JointState`` messages, and back.

Two mappings (SPEC section 4), chosen so that ``ros2 topic echo`` shows named numbers:

``comfort/profile``
    ``name[i]`` = ``"x=<metres>m"`` (:func:`position_name`, e.g. ``"x=1.625m"``),
    ``position[i]`` = x_i in m, ``effort[i]`` = the headline comfort index c_I (from the
    best shape fit of the measured spatial spectrum, the ORE fit where nothing was measured),
    ``velocity[i]`` = c_I from the ORE fit; frame ``car_body``.
``track/estimate``
    ``name`` = :data:`ESTIMATE_NAMES`, ``position`` = the values in the same order (SI units
    as the names say; ``NaN`` where a value is not available), ``velocity`` and ``effort``
    empty; frame ``track``.

Both header stamps are the end of the data window the output covers (``output.stamp_s``),
converted to ``builtin_interfaces/Time`` by :func:`stamp_from_seconds`.
No DDS is involved: the functions build and read message objects only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.errors import DataError
from ..core.stamps import NS_PER_S, SEC_MAX, SEC_MIN, seconds_of
from ..core.streams import StreamSamples

if TYPE_CHECKING:  # pragma: no cover
    from ..core.pipeline import ComfortOutput, TrackEstimate

PROFILE_FRAME_ID = "car_body"
ESTIMATE_FRAME_ID = "track"

#: Names of ``track/estimate``, in the order of ``position``.
ESTIMATE_NAMES: tuple[str, ...] = (
    "a_v_m_rad", "a_v_low_m_rad", "a_v_high_m_rad", "speed_mps", "segments", "fit_residual",
    "dof", "omega_c_rad_m", "omega_r_rad_m", "delay_speed_mps", "delay_coherence",
    "sigma_d1_mm", "sigma_d2_mm", "distance_m", "lat_deg", "lon_deg",
)

# --- stamps ------------------------------------------------------------------------------------

def split_seconds(stamp_s: float) -> tuple[int, int]:
    """Float seconds -> ``(sec, nanosec)``, ``0 <= nanosec < 1e9``, rounded to the nearest ns.

    The fractional part is taken from the float exactly (``stamp_s - floor(stamp_s)`` is exact
    in binary floating point), so ``1.625`` gives ``(1, 625000000)`` and ``2.3`` gives
    ``(2, 300000000)``; a fraction that rounds up to a whole second carries into ``sec``.

    Raises
    ------
    DataError
        If the stamp is not finite or ``sec`` does not fit an int32.
    """
    stamp_s = float(stamp_s)
    if not math.isfinite(stamp_s):
        raise DataError(f"stamp {stamp_s!r} s is not a finite time")
    sec = math.floor(stamp_s)
    nanosec = round((stamp_s - sec) * 1e9)
    if nanosec >= NS_PER_S:
        sec, nanosec = sec + 1, nanosec - NS_PER_S
    if not SEC_MIN <= sec <= SEC_MAX:
        raise DataError(f"stamp {stamp_s!r} s does not fit builtin_interfaces/Time")
    return int(sec), int(nanosec)


def stamp_from_seconds(stamp_s: float) -> Any:
    """``builtin_interfaces.msg.Time`` of a float stamp (see :func:`split_seconds`)."""
    from builtin_interfaces.msg import Time

    sec, nanosec = split_seconds(stamp_s)
    return Time(sec=sec, nanosec=nanosec)


def seconds_from_stamp(stamp: Any) -> float:
    """Float seconds of a ``builtin_interfaces/Time`` (:func:`~..core.stamps.seconds_of`:
    the same double replay gets from the recorded integer nanoseconds)."""
    return seconds_of(stamp.sec, stamp.nanosec)


def stamp_ns(stamp: Any) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


# --- comfort/profile ---------------------------------------------------------------------------

def position_name(x_m: float) -> str:
    """``"x=<metres>m"`` with up to 6 significant digits: ``1.625 -> "x=1.625m"``."""
    return f"x={float(x_m):g}m"


@dataclass(frozen=True)
class JointStateFields:
    """The fields of one output ``sensor_msgs/msg/JointState``, ready for a message object
    (:meth:`to_msg`) or for CDR bytes written directly (:meth:`to_cdr`)."""

    sec: int
    nanosec: int
    frame_id: str
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...] = ()
    effort: tuple[float, ...] = ()

    def to_msg(self) -> Any:
        from builtin_interfaces.msg import Time
        from sensor_msgs.msg import JointState

        msg = JointState()
        msg.header.stamp = Time(sec=self.sec, nanosec=self.nanosec)
        msg.header.frame_id = self.frame_id
        msg.name = list(self.names)
        msg.position = list(self.position)
        msg.velocity = list(self.velocity)
        msg.effort = list(self.effort)
        return msg

    def to_cdr(self) -> bytes:
        """Serialized CDR_LE bytes of :meth:`to_msg` (``rclpy.serialization`` writes the same
        but for its padding; see :func:`~beam_comfort_ros.bag.cdr.encode_joint_state`)."""
        from ..bag.cdr import encode_joint_state

        return encode_joint_state(self.sec, self.nanosec, self.frame_id, self.names,
                                  self.position, self.velocity, self.effort)


def comfort_profile_fields(output: ComfortOutput,
                           frame_id: str = PROFILE_FRAME_ID) -> JointStateFields:
    """The ``comfort/profile`` JointState of a pipeline output (see the module docstring)."""
    positions = np.asarray(output.positions_m, dtype=np.float64).ravel()
    head = np.asarray(output.comfort_index, dtype=np.float64).ravel()
    ore = np.asarray(output.comfort_index_ore_fit, dtype=np.float64).ravel()
    if not head.size == ore.size == positions.size:
        raise DataError(f"comfort output: {positions.size} positions but {head.size} headline "
                        f"and {ore.size} ORE-fit comfort indices")
    sec, nanosec = split_seconds(output.stamp_s)
    return JointStateFields(sec, nanosec, frame_id,
                            tuple(position_name(x) for x in positions),
                            tuple(positions.tolist()), tuple(ore.tolist()),
                            tuple(head.tolist()))


def comfort_profile_msg(output: ComfortOutput, frame_id: str = PROFILE_FRAME_ID) -> Any:
    """``sensor_msgs/msg/JointState`` of ``comfort/profile`` from a pipeline output."""
    return comfort_profile_fields(output, frame_id).to_msg()


@dataclass(frozen=True)
class ProfileReading:
    """A ``comfort/profile`` message read back (see the module docstring)."""

    stamp_s: float
    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    positions_m: np.ndarray
    comfort_index: np.ndarray
    comfort_index_ore_fit: np.ndarray


def profile_from_msg(msg: Any) -> ProfileReading:
    """Read a ``comfort/profile`` JointState.

    Raises
    ------
    DataError
        If the arrays do not have one entry per name.
    """
    n = len(msg.name)
    if not len(msg.position) == len(msg.velocity) == len(msg.effort) == n:
        raise DataError(f"comfort/profile: {n} names but {len(msg.position)} positions, "
                        f"{len(msg.velocity)} velocities, {len(msg.effort)} efforts")
    return ProfileReading(
        stamp_s=seconds_from_stamp(msg.header.stamp), stamp_ns=stamp_ns(msg.header.stamp),
        frame_id=str(msg.header.frame_id), names=tuple(str(s) for s in msg.name),
        positions_m=np.asarray(msg.position, dtype=np.float64),
        comfort_index=np.asarray(msg.effort, dtype=np.float64),
        comfort_index_ore_fit=np.asarray(msg.velocity, dtype=np.float64),
    )


# --- track/estimate ----------------------------------------------------------------------------

def _number(value: Any) -> float:
    if value is None:
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def estimate_values(estimate: TrackEstimate,
                    output: ComfortOutput | None = None) -> dict[str, float]:
    """The named values of ``track/estimate`` (NaN for a value that is not available; sigma,
    distance and position come from the pipeline ``output`` when given)."""
    lo, hi = estimate.a_v_ci95
    values = {
        "a_v_m_rad": estimate.a_v_m_rad, "a_v_low_m_rad": lo, "a_v_high_m_rad": hi,
        "speed_mps": estimate.speed_mps, "segments": estimate.segments,
        "fit_residual": estimate.fit_residual, "dof": estimate.dof,
        "omega_c_rad_m": estimate.omega_c_rad_m, "omega_r_rad_m": estimate.omega_r_rad_m,
        "delay_speed_mps": getattr(estimate, "delay_speed_mps", None),
        "delay_coherence": getattr(estimate, "delay_coherence", None),
        "sigma_d1_mm": getattr(output, "sigma_d1_mm", None),
        "sigma_d2_mm": getattr(output, "sigma_d2_mm", None),
        "distance_m": getattr(output, "distance_m", None),
        "lat_deg": getattr(output, "lat_deg", None),
        "lon_deg": getattr(output, "lon_deg", None),
    }
    return {name: _number(values[name]) for name in ESTIMATE_NAMES}


def track_estimate_fields(output: ComfortOutput | TrackEstimate,
                          frame_id: str = ESTIMATE_FRAME_ID) -> JointStateFields:
    """The ``track/estimate`` JointState (see :func:`track_estimate_msg`)."""
    from ..core.pipeline import ComfortOutput

    if isinstance(output, ComfortOutput):
        values = estimate_values(output.estimate, output)
    else:
        values = estimate_values(output)
    sec, nanosec = split_seconds(output.stamp_s)
    return JointStateFields(sec, nanosec, frame_id, ESTIMATE_NAMES,
                            tuple(values[n] for n in ESTIMATE_NAMES))


def track_estimate_msg(output: ComfortOutput | TrackEstimate,
                       frame_id: str = ESTIMATE_FRAME_ID) -> Any:
    """``sensor_msgs/msg/JointState`` of ``track/estimate``.

    Accepts a ``ComfortOutput`` (its ``estimate`` is used, stamped with ``output.stamp_s``)
    or a ``TrackEstimate``.
    """
    return track_estimate_fields(output, frame_id).to_msg()


@dataclass(frozen=True)
class EstimateReading:
    """A ``track/estimate`` message read back: ``values[name]`` for every name it holds."""

    stamp_s: float
    stamp_ns: int
    frame_id: str
    values: dict[str, float]

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    @property
    def a_v_m_rad(self) -> float:
        return self.values.get("a_v_m_rad", math.nan)

    @property
    def a_v_ci95(self) -> tuple[float, float]:
        return (self.values.get("a_v_low_m_rad", math.nan),
                self.values.get("a_v_high_m_rad", math.nan))

    @property
    def speed_mps(self) -> float:
        return self.values.get("speed_mps", math.nan)


def estimate_from_msg(msg: Any) -> EstimateReading:
    """Read a ``track/estimate`` JointState (names may come in any order; extras are kept).

    Raises
    ------
    DataError
        If ``position`` does not have one value per name.
    """
    if len(msg.position) != len(msg.name):
        raise DataError(f"track/estimate: {len(msg.name)} names but {len(msg.position)} "
                        "values")
    return EstimateReading(
        stamp_s=seconds_from_stamp(msg.header.stamp), stamp_ns=stamp_ns(msg.header.stamp),
        frame_id=str(msg.header.frame_id),
        values={str(n): float(v) for n, v in zip(msg.name, msg.position, strict=True)},
    )


def channel_samples(decoded: Any, data_at: Any, msgtype: str) -> StreamSamples:
    """Samples from a batch of :mod:`beam_comfort_ros.bag.cdr`, completed through rclpy.

    ``decoded`` is an ``ImuBatch``, ``TwistStampedBatch`` or ``ValueBatch`` (the value
    already picked); the messages its fixed-layout
    decoder rejected (another encapsulation, extra bytes) are read with
    ``rclpy.serialization`` from ``data_at(i)`` (the i-th serialized message of the batch);
    what neither can read is listed in ``failed``. Both decoders give the same numbers.
    """
    is_speed = msgtype == "geometry_msgs/msg/TwistStamped"
    if hasattr(decoded, "values"):
        values = decoded.values
    else:
        values = decoded.linear_mps[:, 0] if is_speed else decoded.accel_mps2[:, 2]
    stamps = decoded.stamps_ns
    if not decoded.errors:
        return StreamSamples(stamps, values)
    # rclpy only for what the fast decoder left out (importing it costs ~0.1 s)
    from rclpy.serialization import deserialize_message

    if is_speed:
        from geometry_msgs.msg import TwistStamped as cls
    else:
        from sensor_msgs.msg import Imu as cls
    extra_index, extra_stamps, extra_values, failed = [], [], [], []
    for i, reason in decoded.errors:
        try:
            msg = deserialize_message(data_at(i), cls)
        except Exception:  # noqa: BLE001 - rclpy raises its own error types
            failed.append(reason)
            continue
        extra_index.append(i)
        extra_stamps.append(stamp_ns(msg.header.stamp))
        extra_values.append(msg.twist.linear.x if is_speed else msg.linear_acceleration.z)
    if not extra_index:
        return StreamSamples(stamps, values, tuple(failed))
    order = np.argsort(np.concatenate([decoded.index, np.asarray(extra_index, np.int64)]),
                       kind="stable")
    return StreamSamples(
        np.concatenate([stamps, np.asarray(extra_stamps, np.int64)])[order],
        np.concatenate([values, np.asarray(extra_values, np.float64)])[order],
        tuple(failed))
