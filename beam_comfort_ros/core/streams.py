"""The input streams of the pipeline: a registry of what each one is and how it is handled.

Each input stream (``"front"``, ``"rear"``, ``"speed"``, the car-body accelerometers
``car_body/imu_<i>``, the GNSS ``"fix"``) is one :class:`StreamSpec`: its name, its topic, its
message type and the field its value comes from (the decoding), what it does for the readiness
of an output boundary (its :class:`Role`, see :mod:`.readiness`), and in which unit its drops
are counted. The live node subscribes to, the offline replay reads, and the pipeline settles
boundaries over, exactly the streams listed here, in this order. Adding a stream kind is
registering it (:func:`register`) and giving the pipeline a consumer for it; no settle code
changes (``docs/architecture.md``, "Adding an input stream").

No rclpy here: message types are named by their ROS type string, values by their field path.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

from .errors import ParameterError
from .params import PARAMETERS, Settings
from .topics import bag_topic

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np
    from numpy.typing import NDArray

__all__ = ["IMU_TYPE", "MAX_CAR_BODY_CHANNELS", "NAVSATFIX_TYPE", "REGISTRY",
           "TWIST_STAMPED_TYPE", "DropUnit", "Role", "StreamRegistry", "StreamSamples",
           "StreamSpec",
           "active_streams", "car_body_index", "car_body_name", "drain", "merge_counts",
           "names", "register", "stream", "streams", "streams_of_kind"]

IMU_TYPE = "sensor_msgs/msg/Imu"
TWIST_STAMPED_TYPE = "geometry_msgs/msg/TwistStamped"
NAVSATFIX_TYPE = "sensor_msgs/msg/NavSatFix"

_T = TypeVar("_T")


@dataclass(frozen=True)
class StreamSamples:
    """Header stamps and values of one batch of a stream's messages, in input order, as the
    decoders of the node and of replay hand them to the pipeline.

    Attributes
    ----------
    stamps_ns : int64 array, shape (n,)
        Header stamps, nanoseconds.
    values : float64 array, shape (n,) or (n, k)
        The stream's value (:attr:`StreamSpec.value_field`: ``linear_acceleration.z`` in m/s²
        of Imu messages, ``twist.linear.x`` in m/s of TwistStamped messages), or one row per
        message for a stream of several values (the GNSS fixes: ``(latitude_deg,
        longitude_deg, valid)``, ``valid`` 1.0 or 0.0; the pipeline drops and counts the
        invalid ones).
    failed : tuple of str
        Why each message that could not be decoded was left out (one entry per message).
    """

    stamps_ns: NDArray[np.int64]
    values: NDArray[np.float64]
    failed: tuple[str, ...] = ()


class Role(enum.Enum):
    """What a stream does for the readiness of an output boundary (:mod:`.readiness`)."""

    #: a boundary waits for this stream, and this stream being far past a boundary settles it
    #: (the journal boxes)
    SETTLES = "settles"
    #: a boundary waits for this stream, but its being ahead settles nothing (the speed topic:
    #: after a backlog its few samples run ahead of the boxes' many)
    AWAITED = "awaited"
    #: boundaries neither wait for it nor are settled by it
    IGNORED = "ignored"


class DropUnit(enum.Enum):
    """What the pipeline's drop counters of a stream count."""

    #: Welch segments (a stream analysed in segments: the journal boxes)
    SEGMENTS = "segments"
    #: samples, i.e. messages (a stream used sample by sample: the speed, the GNSS fixes)
    SAMPLES = "samples"


def _always(role: Role) -> Callable[[Settings], Role]:
    def role_of(settings: Settings) -> Role:
        return role

    return role_of


@dataclass(frozen=True)
class StreamSpec:
    """One input stream.

    Attributes
    ----------
    name : str
        The pipeline's name of the stream (``"front"``); the key of every per-stream count.
    kind : str
        What consumes it in the pipeline: ``"journal_box"`` (Welch segments, the track fit),
        ``"speed"`` (the speed of the segments), ``"car_body"`` (measured comfort and
        identification, :mod:`.car_body`) or ``"fix"`` (the position of each output,
        :mod:`.along_line`).
    topic : str
        Relative topic of the live node (``journal_box/front/imu``); replay reads it with a
        leading ``/`` by default.
    msgtype : str
        ROS message type; it chooses the decoder (node and replay alike): the fast CDR
        decoders of ``bag/cdr.py`` for ``Imu`` and ``TwistStamped``, ``bag/navsat.py`` for
        ``NavSatFix``.
    value_field : str
        Dotted path of the value in the message (``linear_acceleration.z``); the stamp is
        always ``header.stamp``. Comma-separated where a sample is a row of values: a
        NavSatFix sample is ``(latitude, longitude, valid)``, ``valid`` being 1.0 for
        ``status.status >= 0`` with both finite (``NavSatFixSample.valid`` of
        ``bag/navsat.py``), else 0.0.
    unit : str
        Unit of the value.
    role : callable
        ``role(settings) -> Role``: the stream's part in the readiness of a boundary under
        these settings (the speed topic counts only with ``speed.source = "topic"``).
    drop_unit : DropUnit
        What its drop counters count.
    required : bool
        Replay refuses a recording without it.
    listed_when_absent : bool
        Replay lists it in ``summary.json`` ``inputs`` (zero messages) when the recording
        does not hold it; False for an optional extra (the GNSS fixes), which appears there
        only when recorded. The node subscribes to it either way.
    """

    name: str
    kind: str
    topic: str
    msgtype: str
    value_field: str
    unit: str
    role: Callable[[Settings], Role]
    drop_unit: DropUnit
    required: bool = False
    listed_when_absent: bool = True

    @property
    def bag_topic(self) -> str:
        """The topic as recorded by ``ros2 bag record`` (absolute)."""
        return bag_topic(self.topic)


def _speed_role(settings: Settings) -> Role:
    return Role.AWAITED if settings.speed.source == "topic" else Role.IGNORED


class StreamRegistry:
    """Input streams by name, in registration order (the package's is :data:`REGISTRY`)."""

    def __init__(self) -> None:
        self._specs: dict[str, StreamSpec] = {}

    def register(self, spec: StreamSpec) -> StreamSpec:
        """Add a stream after those already there; returns it.

        Raises
        ------
        ParameterError
            If a stream of that name or topic is registered already.
        """
        if spec.name in self._specs:
            raise ParameterError("stream", spec.name, "is registered already")
        if any(s.topic == spec.topic for s in self._specs.values()):
            raise ParameterError("stream topic", spec.topic, "is registered already")
        self._specs[spec.name] = spec
        return spec

    def streams(self) -> tuple[StreamSpec, ...]:
        """Every registered stream, in registration order."""
        return tuple(self._specs.values())

    def stream(self, name: str) -> StreamSpec:
        """The registered stream ``name``.

        Raises
        ------
        ParameterError
            For a name nobody registered.
        """
        try:
            return self._specs[name]
        except KeyError:
            raise ParameterError("channel", name,
                                 f"must be one of {list(self._specs)}") from None

    def of_kind(self, kind: str) -> tuple[StreamSpec, ...]:
        """The registered streams of one kind, in registration order."""
        return tuple(s for s in self._specs.values() if s.kind == kind)


#: the package's streams: what the node subscribes to, replay reads and the pipeline settles
#: boundaries over
REGISTRY = StreamRegistry()
register = REGISTRY.register
streams = REGISTRY.streams
stream = REGISTRY.stream
streams_of_kind = REGISTRY.of_kind


for _name in ("front", "rear"):
    register(StreamSpec(name=_name, kind="journal_box", topic=f"journal_box/{_name}/imu",
                        msgtype=IMU_TYPE, value_field="linear_acceleration.z", unit="m/s^2",
                        role=_always(Role.SETTLES), drop_unit=DropUnit.SEGMENTS,
                        required=True))
register(StreamSpec(name="speed", kind="speed", topic="speed", msgtype=TWIST_STAMPED_TYPE,
                    value_field="twist.linear.x", unit="m/s", role=_speed_role,
                    drop_unit=DropUnit.SAMPLES))


#: car-body accelerometer streams registered (the length limit of car_body.positions_m)
MAX_CAR_BODY_CHANNELS = PARAMETERS["car_body.positions_m"].length[1]


def car_body_name(index: int) -> str:
    """Name (and relative topic) of car-body accelerometer ``index``: ``car_body/imu_<i>``."""
    return f"car_body/imu_{index}"


def _car_body_role(index: int) -> Callable[[Settings], Role]:
    def role_of(settings: Settings) -> Role:
        # awaited: a boundary waits for the channel's samples (live = replay), but a silent
        # channel settles nothing and cannot hold the outputs back beyond the boxes' grace
        return Role.AWAITED if index < len(settings.car_body.positions_m) else Role.IGNORED

    return role_of


def car_body_index(name: str) -> int:
    """The channel index of a car-body stream name (``car_body/imu_2`` -> 2)."""
    return int(name.rsplit("_", 1)[1])


for _i in range(MAX_CAR_BODY_CHANNELS):
    register(StreamSpec(name=car_body_name(_i), kind="car_body", topic=car_body_name(_i),
                        msgtype=IMU_TYPE, value_field="linear_acceleration.z", unit="m/s^2",
                        role=_car_body_role(_i), drop_unit=DropUnit.SEGMENTS))


#: GNSS fixes (sensor_msgs/NavSatFix, SPEC 8.1): the position of each output. Ignored by the
#: readiness rule (a boundary neither waits for a fix nor is settled by one: the position at
#: the stamp is interpolated, or dead-reckoned past the last fix, see :mod:`.along_line`);
#: drops, counted in messages, are ``invalid_fix`` (no-fix status, non-finite or out of range,
#: not later than the previous fix).
register(StreamSpec(name="fix", kind="fix", topic="fix", msgtype=NAVSATFIX_TYPE,
                    value_field="latitude,longitude,status.status", unit="deg",
                    role=_always(Role.IGNORED), drop_unit=DropUnit.SAMPLES,
                    listed_when_absent=False))


def active_streams(settings: Settings,
                   registry: StreamRegistry = REGISTRY) -> tuple[StreamSpec, ...]:
    """The streams a node subscribes to and a replay reads under ``settings``: every
    registered stream but the car-body channels beyond ``car_body.positions_m``."""
    n = len(settings.car_body.positions_m)
    return tuple(s for s in registry.streams()
                 if s.kind != "car_body" or car_body_index(s.name) < n)


def drain(take: Mapping[str, Callable[[], _T]],
          registry: StreamRegistry = REGISTRY) -> dict[str, _T]:
    """Take what every stream's buffer holds, all buffers before any is decoded or pushed.

    ``take[name]()`` empties the buffer of stream ``name``. Taking one buffer only after the
    samples of another were decoded and pushed would let the streams drift apart by whatever
    arrived meanwhile (seconds of data in a fast replay), and the readiness rule would then
    settle boundaries without the stream taken first. Returned in registry order, the order
    the samples are to be pushed in.
    """
    return {s.name: take[s.name]() for s in registry.streams() if s.name in take}


def merge_counts(*sources: Mapping[str, int]) -> dict[str, int]:
    """Counts by reason added up over ``sources`` (plain ints; reasons in first-seen order)."""
    out: dict[str, int] = {}
    for src in sources:
        for reason, n in src.items():
            out[str(reason)] = out.get(str(reason), 0) + int(n)
    return out


def names(specs: Iterable[StreamSpec]) -> tuple[str, ...]:
    """The names of ``specs``."""
    return tuple(s.name for s in specs)
