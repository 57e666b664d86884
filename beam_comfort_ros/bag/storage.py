"""Storage plugins: which reader reads a bag, and what every reader offers.

rosbag2 stores a bag's messages in one of two formats, named by ``storage_identifier`` in
``metadata.yaml``: ``mcap`` (the default since Iron, :class:`~.reader.BagReader`) and
``sqlite3`` (the default before Iron, :class:`~.sqlite3_reader.Sqlite3Reader`). Both implement
:class:`StorageReader`; :func:`open_bag` picks the one a path needs:

* a bag directory with ``metadata.yaml``: its ``storage_identifier`` (absent = ``mcap``);
* a bag directory without ``metadata.yaml``: its ``.mcap`` files, else its ``.db3`` files;
* a bag's ``metadata.yaml`` itself: the bag directory it is in (:func:`bag_root`);
* another single file: ``.db3`` or a file starting with SQLite's magic bytes is ``sqlite3``,
  anything else is read as MCAP (which checks its own magic bytes).

A compressed bag (``compression_mode`` ``FILE`` or ``MESSAGE`` in ``metadata.yaml``, or a
single ``.zstd`` file) is read through :mod:`.compression`.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

from ..core.errors import BagError

if TYPE_CHECKING:  # pragma: no cover
    from .compression import Compression
    from .reader import MessageBatch, RawMessage, TopicInfo

SQLITE_MAGIC = b"SQLite format 3\x00"
#: storage identifiers this package reads, with the suffix of their files
STORAGE_SUFFIXES = {"mcap": ".mcap", "sqlite3": ".db3"}
#: a single message larger than this is not read (a rosbag2 message of the inputs is a few
#: hundred bytes; SQLite's own limit is 1 GB); it is counted and reported instead
MAX_MESSAGE_BYTES = 64 * 1024 * 1024
#: the first bytes of a zstd frame (a file that rosbag2 compressed in ``FILE`` mode)
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
#: the magic numbers of zstd's skippable frames (RFC 8878, 3.1.2), little-endian
ZSTD_SKIPPABLE = range(0x184D2A50, 0x184D2A60)
#: the suffix rosbag2 gives such a file
ZSTD_SUFFIX = ".zstd"


class StorageReader(Protocol):
    """What replay, play and campaign need of a bag reader, whatever the storage."""

    path: Path
    #: what could not be read, in words (grows while the messages are read)
    problems: list[str]
    #: ``rosbag2_bagfile_information`` of ``metadata.yaml`` (None without one)
    metadata: dict[str, Any] | None
    topics: dict[str, TopicInfo]
    start_time_ns: int | None
    end_time_ns: int | None

    @property
    def message_count(self) -> int: ...

    @property
    def duration_ns(self) -> int: ...

    @property
    def files(self) -> list[Path]: ...

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]: ...

    def message_batches(self, topics: Iterable[str] | None = None
                        ) -> Iterator[MessageBatch]: ...


class _Span(Protocol):
    """What a storage file knows of its time span (ns, None when it holds no message)."""

    @property
    def start_ns(self) -> int | None: ...

    @property
    def end_ns(self) -> int | None: ...


def files_span(files: Iterable[_Span]) -> tuple[int | None, int | None]:
    """The first and last log time over a bag's files, ns (None where no file has one)."""
    spans = list(files)
    starts = [s.start_ns for s in spans if s.start_ns is not None]
    ends = [s.end_ns for s in spans if s.end_ns is not None]
    return (min(starts) if starts else None), (max(ends) if ends else None)


def metadata_topics(metadata: dict[str, Any] | None) -> dict[str, dict[str, Any]]:
    """The ``topic_metadata`` entries of a bag's ``rosbag2_bagfile_information`` by topic
    name (empty without metadata; malformed entries are left out)."""
    out: dict[str, dict[str, Any]] = {}
    for entry in (metadata or {}).get("topics_with_message_count") or []:
        tm = entry.get("topic_metadata", {}) if isinstance(entry, dict) else {}
        if isinstance(tm, dict) and "name" in tm:
            out[str(tm["name"])] = tm
    return out


def topic_info(name: str, msgtype: str, count: int, qos_raw: Any, type_hash: str,
               problems: list[str]) -> TopicInfo:
    """A topic as every reader reports it: its QoS profiles parsed (a QoS that cannot be
    parsed, or an unknown type, is added to ``problems``; the topic is kept)."""
    from . import schemas
    from .reader import TopicInfo

    try:
        qos = tuple(schemas.parse_qos_profiles(qos_raw))
    except BagError as exc:
        problems.append(f"topic {name}: {exc}")
        qos = ()
    qos_text = qos_raw if isinstance(qos_raw, str) else schemas.qos_profiles_yaml(list(qos))
    if not msgtype:
        problems.append(f"topic {name}: no type recorded, message type unknown")
    return TopicInfo(name=name, msgtype=msgtype, message_count=count,
                     offered_qos_profiles=qos, type_hash=type_hash, offered_qos_text=qos_text)


def two_types_problem(name: str, first: str, other: str) -> str:
    """The problem of a topic recorded with two message types."""
    return f"topic {name}: recorded with two types, {first} and {other}"


def span_duration_ns(start_ns: int | None, end_ns: int | None) -> int:
    """``end_ns - start_ns``, 0 when either is unknown."""
    if start_ns is None or end_ns is None:
        return 0
    return end_ns - start_ns


class _File(_Span, Protocol):
    path: Path


_FileT = TypeVar("_FileT", bound=_File)


class ReaderTotals(Generic[_FileT]):
    """The totals every reader derives alike from its topics, time span and files (one rule
    for MCAP and sqlite3): :attr:`message_count`, :attr:`duration_ns`, :attr:`files`."""

    topics: dict[str, TopicInfo]
    start_time_ns: int | None
    end_time_ns: int | None
    _files: Sequence[_FileT]

    @property
    def message_count(self) -> int:
        """Messages of every topic (from the summaries, tables or scan)."""
        return sum(t.message_count for t in self.topics.values())

    @property
    def duration_ns(self) -> int:
        """Last minus first log time, ns (0 when unknown)."""
        return span_duration_ns(self.start_time_ns, self.end_time_ns)

    @property
    def files(self) -> list[Path]:
        """The storage files read, in order."""
        return [f.path for f in self._files]


@dataclass(frozen=True)
class ResolvedBag:
    """Where a bag's files are and in which storage."""

    storage: str
    files: tuple[Path, ...]
    metadata: dict[str, Any] | None = None
    problems: tuple[str, ...] = field(default=())
    #: how the bag is compressed (None: not compressed)
    compression: Compression | None = None


def _head(path: Path) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(len(SQLITE_MAGIC))
    except OSError as exc:
        raise BagError(f"{path}: cannot read: {exc}") from None


def plain_name(path: Path) -> str:
    """The name of ``path`` once decompressed: ``x_0.db3.zstd`` -> ``x_0.db3``."""
    return path.name[:-len(ZSTD_SUFFIX)] if path.name.endswith(ZSTD_SUFFIX) else path.name


def storage_suffix(path: Path) -> str:
    """The suffix of ``path`` once decompressed: ``x_0.db3.zstd`` -> ``.db3`` (a storage
    file's when it is one of :data:`STORAGE_SUFFIXES`)."""
    return Path(plain_name(path)).suffix


def looks_like_storage_file(path: Path) -> bool:
    """Whether the file ``path`` is one a bag is read from: by its name
    (:func:`storage_suffix`) or by its first bytes (MCAP's, SQLite's or zstd's magic), as
    :func:`open_bag` takes a single file; one that cannot be read counts (reading it says
    why)."""
    if storage_suffix(path) in STORAGE_SUFFIXES.values():
        return True
    try:
        head = _head(path)
    except BagError:
        return True
    from .reader import MCAP_MAGIC

    return head.startswith((MCAP_MAGIC, SQLITE_MAGIC)) or is_zstd_head(head)


def file_storage(path: Path) -> str:
    """The storage of a single file: ``sqlite3`` for ``.db3`` or SQLite's magic bytes, else
    ``mcap``; a zstd-compressed file by the suffix before ``.zstd``."""
    if plain_name(path).endswith(STORAGE_SUFFIXES["sqlite3"]):
        return "sqlite3"
    return "sqlite3" if _head(path) == SQLITE_MAGIC else "mcap"


def is_zstd_head(head: bytes) -> bool:
    """Whether a file starting with ``head`` (4 bytes or more) starts with a zstd frame or a
    skippable frame."""
    return head[:4] == ZSTD_MAGIC or (
        len(head) >= 4 and int.from_bytes(head[:4], "little") in ZSTD_SKIPPABLE)


def _is_zstd_file(path: Path) -> bool:
    return path.name.endswith(ZSTD_SUFFIX) or is_zstd_head(_head(path))


#: how many file names an error lists before "and N more"
LISTED_NAMES = 3


def bag_root(path: str | Path) -> Path:
    """The bag that ``path`` names: the folder of a ``metadata.yaml`` given as the bag (the
    bag the user meant), else ``path`` itself."""
    path = Path(path)
    if path.name == "metadata.yaml" and path.is_file():
        return path.parent
    return path


def _names(items: Sequence[str], limit: int = LISTED_NAMES) -> str:
    """``a, b, c and 2 more``: the first ``limit`` of ``items``, then how many are left."""
    shown = ", ".join(items[:limit])
    return shown + (f" and {len(items) - limit} more" if len(items) > limit else "")


def _storage_files(folder: Path) -> list[Path]:
    """The storage files in ``folder`` (``.mcap``, ``.db3`` and their ``.zstd``), sorted."""
    try:
        entries = list(folder.iterdir())
    except OSError:
        return []
    return sorted(p for p in entries if p.is_file()
                  and storage_suffix(p) in STORAGE_SUFFIXES.values())


def _read_metadata(path: Path) -> tuple[dict[str, Any], list[str]]:
    """``rosbag2_bagfile_information`` of the bag folder ``path``'s ``metadata.yaml``, and
    its ``relative_file_paths``.

    Raises
    ------
    BagError
        If the file cannot be read or parsed, is empty, or lacks these two entries (the
        message says which).
    """
    import yaml

    from . import schemas

    meta_path = path / "metadata.yaml"
    try:
        doc = schemas.safe_load_yaml(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        one_line = " ".join(str(exc).split())
        raise BagError(f"{meta_path}: not a rosbag2 metadata file ({one_line})") from None
    if doc is None:
        raise BagError(f"{path}: metadata.yaml is empty (remove it to read the folder's .mcap "
                       "or .db3 files)")
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        if not isinstance(doc, dict):
            found = f"it holds a {type(doc).__name__}"
        elif "rosbag2_bagfile_information" in doc:
            found = f"it holds {info!r}"
        else:
            found = f"its keys: {_names([str(k) for k in doc])}"
        raise BagError(f"{path}: metadata.yaml has no rosbag2_bagfile_information mapping "
                       f"({found}); not a rosbag2 metadata file")
    relative = info.get("relative_file_paths")
    if not isinstance(relative, list):
        raise BagError(f"{path}: metadata.yaml has no relative_file_paths list in "
                       f"rosbag2_bagfile_information (found {relative!r}); not a rosbag2 "
                       "metadata file")
    return info, [str(p) for p in relative]


def _no_listed_file(path: Path, relative: list[str]) -> BagError:
    """The error of a bag folder none of whose listed files exists: it names them, the
    storage files actually there, and what to do."""
    present = [p.name for p in _storage_files(path)]
    listed = f"it lists {_names(relative)}" if relative else "its relative_file_paths is empty"
    if present:
        fix = ("rename it back" if len(present) == 1 else "rename them back") if relative \
            else "list them in relative_file_paths"
        there = (f"the folder holds {_names(present)}: {fix}, or remove metadata.yaml to "
                 "read the folder's files")
    else:
        there = "the folder holds no .mcap or .db3 file"
    return BagError(f"{path}: none of the files listed in metadata.yaml exists ({listed}); "
                    f"{there}")


def resolve_bag(path: str | Path) -> ResolvedBag:
    """The storage and files of the bag at ``path`` (see the module docstring).

    A ``metadata.yaml`` given as ``path`` stands for its folder (:func:`bag_root`).

    Raises
    ------
    BagError
        No such path, an unreadable, empty or malformed ``metadata.yaml``, a storage this
        package does not read, no listed file present (the listed files and those in the
        folder are named), or a directory with no bag files.
    """
    path = bag_root(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_file():
        if _is_zstd_file(path):
            from .compression import Compression

            return ResolvedBag(file_storage(path), (path,), compression=Compression("file"))
        return ResolvedBag(file_storage(path), (path,))
    meta_path = path / "metadata.yaml"
    if meta_path.is_file():
        from .compression import compression_of

        info, relative = _read_metadata(path)
        storage = str(info.get("storage_identifier") or "mcap")
        if storage not in STORAGE_SUFFIXES:
            raise BagError(f"{path}: storage {storage!r} is not supported, only "
                           f"{' and '.join(STORAGE_SUFFIXES)} (convert the bag with "
                           "'ros2 bag convert')")
        files, problems = [], []
        for rel in relative:
            candidate = path / rel
            if candidate.is_file():
                files.append(candidate)
            elif (path / Path(rel).name).is_file():
                files.append(path / Path(rel).name)
            else:
                problems.append(f"{candidate}: listed in metadata.yaml but missing")
        if not files:
            raise _no_listed_file(path, relative)
        return ResolvedBag(storage, tuple(files), dict(info), tuple(problems),
                           compression_of(info, meta_path))
    for storage, suffix in STORAGE_SUFFIXES.items():
        found = sorted(p for p in path.iterdir()
                       if p.is_file() and storage_suffix(p) == suffix)
        # x.mcap beside x.mcap.zstd: rosbag2 stopped while compressing x.mcap (the
        # compressed copy may be cut); the whole file is read, once
        twins = [p for p in found if p.name.endswith(ZSTD_SUFFIX)
                 and p.with_name(plain_name(p)) in found]
        found = [p for p in found if p not in twins]
        if found:
            note = f"{path}: no metadata.yaml; reading " + ", ".join(p.name for p in found)
            if twins:
                note += " (" + ", ".join(p.name for p in twins) + \
                    " left out: the same file, compressed)"
            compression = None
            if any(p.name.endswith(ZSTD_SUFFIX) for p in found):
                from .compression import Compression

                compression = Compression("file")
            return ResolvedBag(storage, tuple(found), None, (note,), compression)
    raise BagError(f"{path}: directory without metadata.yaml and without .mcap or .db3 "
                   "files (nor their .zstd)")


def open_bag(path: str | Path) -> StorageReader:
    """A reader for the bag at ``path``, MCAP or sqlite3 (see the module docstring).

    Raises
    ------
    BagError
        If the bag cannot be opened (the message names the path and the problem).
    """
    path = bag_root(path)
    resolved = resolve_bag(path)
    if resolved.compression is not None:
        from .compression import open_compressed

        return open_compressed(path, resolved, _open_plain)
    return _open_plain(path, resolved)


def _open_plain(path: Path, resolved: ResolvedBag) -> StorageReader:
    if resolved.storage == "sqlite3":
        from .sqlite3_reader import Sqlite3Reader

        return Sqlite3Reader(path, resolved)
    from .reader import BagReader

    return BagReader(path, resolved)


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` looks like a bag: a directory with ``metadata.yaml``, an ``.mcap`` or
    ``.db3`` file (not one inside a bag directory)."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.is_file() and storage_suffix(path) in STORAGE_SUFFIXES.values() and not (
        path.parent / "metadata.yaml").is_file()
