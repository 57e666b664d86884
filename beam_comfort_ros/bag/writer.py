"""Writing rosbag2-compatible MCAP recordings.

A bag is a directory ``NAME/`` holding ``NAME_0.mcap`` and ``metadata.yaml`` (rosbag2
metadata version 9, as written by ROS 2 Jazzy); ``bare_mcap=True`` writes a single ``.mcap``
file instead. The MCAP file follows the ``ros2`` profile: message encoding ``cdr``, schemas
``pkg/msg/Type`` in ``ros2msg`` encoding with the full definition text, channel metadata
``offered_qos_profiles`` and ``topic_type_hash``, zstd-compressed chunks with message indexes,
a summary (schemas, channels, statistics, chunk indexes, summary offsets) and a ``rosbag2``
metadata record whose ``serialized_metadata`` is the bag's metadata YAML.

Chunks go to the file as soon as they fill (every write reaches the operating system at
once), so a writer that is killed leaves a file whose complete chunks can be read back with
:class:`~beam_comfort_ros.bag.reader.BagReader`; only the chunk being filled is lost.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, cast

from ..core.errors import BagError
from . import schemas
from .schemas import QosProfile

#: Chunk size rosbag2's MCAP storage uses by default (768 KiB of uncompressed records).
DEFAULT_CHUNK_SIZE = 768 * 1024
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
_COMPRESSIONS = ("zstd", "lz4", "none")


def _library() -> str:
    try:
        from importlib.metadata import version

        return f"beam_comfort_ros {version('beam_comfort_ros')}; mcap-python {version('mcap')}"
    except Exception:  # noqa: BLE001 - the library string is informative only
        return "beam_comfort_ros; mcap-python"


def foreign_entries(path: Path) -> list[str]:
    """The names in the directory ``path`` that are not a bag's (neither ``metadata.yaml``
    nor an ``.mcap`` file), sorted: a directory holding any is not replaced by
    ``overwrite``."""
    return sorted(child.name for child in path.iterdir()
                  if child.name != "metadata.yaml" and child.suffix != ".mcap")


def _is_empty_dir(path: Path) -> bool:
    """Whether ``path`` is a directory with nothing in it (the writer takes one as new)."""
    try:
        return path.is_dir() and not any(path.iterdir())
    except OSError:
        return False


class _UnbufferedStream:
    """File wrapper that hands every write to the OS at once (for crash tolerance)."""

    def __init__(self, fh: IO[bytes]) -> None:
        self._fh = fh

    def write(self, data: bytes) -> int:
        n = self._fh.write(data)
        self._fh.flush()
        return n

    def tell(self) -> int:
        return self._fh.tell()

    def flush(self) -> None:
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


@dataclass
class _Topic:
    name: str
    msgtype: str
    channel_id: int
    qos_yaml: str
    qos: list[QosProfile]
    type_hash: str
    message_count: int = 0
    sequence: int = 0


@dataclass
class _Times:
    start_ns: int | None = None
    end_ns: int | None = None
    count: int = 0

    def add(self, lo: int, hi: int, n: int) -> None:
        self.start_ns = lo if self.start_ns is None else min(self.start_ns, lo)
        self.end_ns = hi if self.end_ns is None else max(self.end_ns, hi)
        self.count += n


@dataclass(frozen=True)
class WrittenBag:
    """What :meth:`BagWriter.close` wrote."""

    path: Path
    mcap_path: Path
    message_count: int
    topics: dict[str, int] = field(default_factory=dict)


class BagWriter:
    """Write a rosbag2 bag (directory with ``metadata.yaml`` and ``NAME_0.mcap``) or one .mcap.

    Parameters
    ----------
    path : str or Path
        The bag directory to create, or an empty one (``bare_mcap=False``), or the ``.mcap``
        file.
    bare_mcap : bool
        Write a single MCAP file instead of a bag directory.
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    chunk_size : int
        Uncompressed bytes after which a chunk is closed and written, > 0.
    overwrite : bool
        Replace an existing bag (a directory must contain only a previous bag's files).

    Examples
    --------
    >>> with BagWriter(tmp / "run") as bag:              # doctest: +SKIP
    ...     bag.add_topic("/speed", "geometry_msgs/msg/TwistStamped")
    ...     bag.write("/speed", data, log_time_ns=stamp_ns)
    """

    def __init__(self, path: str | Path, *, bare_mcap: bool = False, compression: str = "zstd",
                 chunk_size: int = DEFAULT_CHUNK_SIZE, overwrite: bool = False) -> None:
        from mcap.writer import CompressionType, Writer

        if compression not in _COMPRESSIONS:
            raise BagError(f"compression {compression!r}: must be one of {list(_COMPRESSIONS)}")
        if int(chunk_size) <= 0:
            raise BagError(f"chunk_size {chunk_size!r}: must be a positive number of bytes")
        self.path = Path(path)
        self.bare_mcap = bare_mcap
        self.compression = compression
        if bare_mcap:
            self.mcap_path = self.path
            if self.path.exists() and not overwrite:
                raise BagError(f"{self.path}: already exists (choose another name)")
            if not self.path.parent.is_dir():
                raise BagError(f"{self.path}: folder {self.path.parent} does not exist")
        else:
            name = self.path.name or "bag"
            self.mcap_path = self.path / f"{name}_0.mcap"
            if self.path.exists() and not _is_empty_dir(self.path):
                if not overwrite:
                    raise BagError(f"{self.path}: already exists (choose another name)")
                if not self.path.is_dir():
                    raise BagError(f"{self.path}: exists and is not a directory")
                foreign = foreign_entries(self.path)
                if foreign:  # checked before anything is removed
                    raise BagError(f"{self.path}: not a bag directory ({foreign[0]} in it)"
                                   ", refusing to overwrite")
                for child in self.path.iterdir():
                    child.unlink()
            try:
                self.path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise BagError(f"{self.path}: cannot create bag directory: {exc}") from None
        try:
            self._fh = open(self.mcap_path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise BagError(f"{self.mcap_path}: cannot create file: {exc}") from None
        kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}[compression]
        # mcap's Writer only calls write, tell and flush on its output
        self._mcap = Writer(cast(IO[bytes], _UnbufferedStream(self._fh)),
                            chunk_size=int(chunk_size),
                            compression=kind)
        self._mcap.start(profile="ros2", library=_library())
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._times = _Times()
        self._closed = False
        self._written: WrittenBag | None = None

    # -- context manager ------------------------------------------------------------------
    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- topics ---------------------------------------------------------------------------
    def add_topic(self, name: str, msgtype: str,
                  offered_qos_profiles: str | QosProfile | Sequence[QosProfile] | None = None,
                  ) -> None:
        """Declare a topic (one MCAP channel) before writing to it.

        Parameters
        ----------
        name : str
            Topic name, e.g. ``"/journal_box/front/imu"``.
        msgtype : str
            ``pkg/msg/Type`` (``pkg/Type`` is accepted).
        offered_qos_profiles : str, QosProfile, list of QosProfile, or None
            The publisher's offered QoS: a ready YAML string, or profiles. ``None`` means the
            sensor-data profile (best effort) for ``sensor_msgs/msg/Imu`` and a reliable
            profile for every other type.

        Raises
        ------
        BagError
            If the topic was declared with another type, or the type's definition is not
            installed.
        """
        self._check_open()
        msgtype = schemas.full_type_name(msgtype)
        if name in self._topics:
            if self._topics[name].msgtype != msgtype:
                raise BagError(f"topic {name}: already declared as {self._topics[name].msgtype}"
                               f", not {msgtype}")
            return
        if offered_qos_profiles is None:
            offered_qos_profiles = (schemas.SENSOR_DATA_QOS if msgtype == "sensor_msgs/msg/Imu"
                                    else schemas.RELIABLE_QOS)
        if isinstance(offered_qos_profiles, str):
            qos_yaml = offered_qos_profiles
            qos = schemas.parse_qos_profiles(qos_yaml)
        else:
            qos = ([offered_qos_profiles] if isinstance(offered_qos_profiles, QosProfile)
                   else list(offered_qos_profiles))
            qos_yaml = schemas.qos_profiles_yaml(qos)
        if msgtype not in self._schemas:
            definition = schemas.message_definition(msgtype)
            self._schemas[msgtype] = self._mcap.register_schema(
                name=msgtype, encoding="ros2msg", data=definition.encode("utf-8"))
        try:
            hash_string = schemas.type_hash(msgtype)
        except BagError:
            hash_string = ""
        channel_id = self._mcap.register_channel(
            topic=name, message_encoding="cdr", schema_id=self._schemas[msgtype],
            metadata={"offered_qos_profiles": qos_yaml, "topic_type_hash": hash_string})
        self._topics[name] = _Topic(name=name, msgtype=msgtype, channel_id=channel_id,
                                    qos_yaml=qos_yaml, qos=qos, type_hash=hash_string)

    @property
    def topics(self) -> dict[str, str]:
        """Declared topics: ``{name: msgtype}``."""
        return {t.name: t.msgtype for t in self._topics.values()}

    # -- messages -------------------------------------------------------------------------
    def _topic(self, topic: str) -> _Topic:
        self._check_open()
        try:
            return self._topics[topic]
        except KeyError:
            raise BagError(f"topic {topic}: not declared (call add_topic first)") from None

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message.

        Parameters
        ----------
        log_time_ns : int
            Receive/log time, integer nanoseconds (>= 0); readers deliver messages in file
            order, which is the order of the calls.
        publish_time_ns : int, optional
            Publish time; defaults to ``log_time_ns``.
        """
        t = self._topic(topic)
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise BagError(f"topic {topic}: log time {log_time_ns} ns is negative")
        self._mcap.add_message(channel_id=t.channel_id, log_time=log_time_ns, data=data,
                               publish_time=log_time_ns if publish_time_ns is None
                               else int(publish_time_ns), sequence=t.sequence)
        t.sequence = (t.sequence + 1) & 0xFFFFFFFF
        t.message_count += 1
        self._times.add(log_time_ns, log_time_ns, 1)

    def write_many(self, topic: str, datas: Sequence[bytes], log_times_ns: Iterable[int],
                   publish_times_ns: Iterable[int] | None = None) -> None:
        """Append many messages of one topic (same as calling :meth:`write` for each)."""
        t = self._topic(topic)
        times = [int(x) for x in log_times_ns]
        if len(times) != len(datas):
            raise BagError(f"topic {topic}: {len(datas)} messages but {len(times)} log times")
        if not times:
            return
        lo, hi = min(times), max(times)
        if lo < 0:
            raise BagError(f"topic {topic}: log time {lo} ns is negative")
        pubs = times if publish_times_ns is None else [int(x) for x in publish_times_ns]
        if len(pubs) != len(times):
            raise BagError(f"topic {topic}: {len(pubs)} publish times for {len(times)} "
                           "messages")
        add = self._mcap.add_message
        cid, seq = t.channel_id, t.sequence
        for data, log_ns, pub_ns in zip(datas, times, pubs, strict=True):
            add(channel_id=cid, log_time=log_ns, data=data, publish_time=pub_ns,
                sequence=seq)
            seq = (seq + 1) & 0xFFFFFFFF
        t.sequence = seq
        t.message_count += len(times)
        self._times.add(lo, hi, len(times))

    # -- closing --------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: bag already closed")

    def metadata(self) -> dict[str, Any]:
        """The bag's rosbag2 metadata (version 9) as a plain mapping."""
        start = self._times.start_ns or 0
        duration = 0 if self._times.end_ns is None else self._times.end_ns - start
        file_name = self.mcap_path.name
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self._times.count,
            "topics_with_message_count": [
                {"topic_metadata": {
                    "name": t.name, "type": t.msgtype, "serialization_format": "cdr",
                    "offered_qos_profiles": [q.to_dict() for q in t.qos],
                    "type_description_hash": t.type_hash},
                 "message_count": t.message_count}
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [file_name],
            "files": [{"path": file_name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration},
                       "message_count": self._times.count}],
            "custom_data": None,
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> WrittenBag:
        """Finish the MCAP file (summary, statistics, indexes) and write ``metadata.yaml``.

        Calling it again returns the same result.
        """
        if self._written is not None:
            return self._written
        self._closed = True
        meta = self.metadata()
        text = dump_yaml(meta)
        try:
            self._mcap.flush()
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": text})
            self._mcap.finish()
            self._fh.close()
            if not self.bare_mcap:
                (self.path / "metadata.yaml").write_text(
                    dump_yaml({"rosbag2_bagfile_information": meta}), encoding="utf-8")
        except OSError as exc:
            raise BagError(f"{self.path}: cannot finish the bag: {exc}") from None
        self._written = WrittenBag(path=self.path, mcap_path=self.mcap_path,
                                   message_count=self._times.count,
                                   topics={t.name: t.message_count
                                           for t in self._topics.values()})
        return self._written


# --- metadata YAML ----------------------------------------------------------------------------

def dump_yaml(doc: dict[str, Any]) -> str:
    """``doc`` as block YAML with PyYAML's ``safe_dump``, keys in the order given.

    The layout differs from yaml-cpp's (rosbag2's emitter: sequences are not indented under
    their key, ``null`` instead of ``~``), the document is the same to any YAML reader. Lines
    are not folded, so that long strings stay on one line.
    """
    import yaml  # here, not at import: writing a bag's metadata is the only use

    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False, allow_unicode=True,
                          width=2**31 - 1)
