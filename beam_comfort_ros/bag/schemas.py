"""Message definitions, type hashes and QoS strings as rosbag2 stores them in MCAP files.

* :func:`message_definition` gives the ``ros2msg`` schema text of a type: the root ``.msg``
  text, then each dependency once, depth first, dependencies of one message in sorted order,
  each preceded by a newline, a line of 80 ``=`` and ``MSG: pkg/Type`` (the layout rosbag2
  Jazzy writes, so that the schema records of this package's files equal those of
  ``ros2 bag record``).
* :func:`type_hash` gives the ``RIHS01_...`` type description hash from the installed
  ``share/<pkg>/msg/<Type>.json``.
* :func:`qos_profiles_yaml` / :func:`parse_qos_profiles` write and read the
  ``offered_qos_profiles`` string of a channel; the parser accepts the integer enums of older
  bags as well as the string enums of metadata version 9.

No rclpy import: the ``.msg`` and ``.json`` files are read from the ``share/`` folders of the
prefixes in ``AMENT_PREFIX_PATH`` (falling back to ``sys.prefix``).
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import BagError

SEPARATOR = "=" * 80

#: Field types of the .msg language that are not messages.
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})

# A field line starts (after optional blanks, possibly after blank lines) with its type,
# optionally an array suffix, then white space: "std_msgs/Header header", "Point[] points".
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_TYPE_NAME = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/(?:([a-zA-Z][a-zA-Z0-9_]*)/)?"
                        r"([a-zA-Z][a-zA-Z0-9_]*)$")


def split_type_name(msgtype: str) -> tuple[str, str, str]:
    """``"sensor_msgs/msg/Imu"`` (or ``"sensor_msgs/Imu"``) -> ``("sensor_msgs", "msg", "Imu")``.

    Raises
    ------
    BagError
        If the name is not of the form ``pkg/Type`` or ``pkg/msg/Type``.
    """
    match = _TYPE_NAME.match(msgtype)
    if not match:
        raise BagError(f"message type {msgtype!r}: not of the form pkg/msg/Type")
    pkg, namespace, name = match.groups()
    return pkg, namespace or "msg", name


def share_directories() -> list[Path]:
    """The ``share`` folders searched for message files, in priority order."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in prefixes]


@functools.lru_cache(maxsize=512)
def _find_interface_file(pkg: str, namespace: str, name: str, suffix: str) -> Path:
    for share in share_directories():
        candidate = share / pkg / namespace / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    searched = ", ".join(str(s) for s in share_directories())
    raise BagError(f"no {pkg}/{namespace}/{name}{suffix} in the share folders ({searched}); "
                   "is the message package installed and AMENT_PREFIX_PATH set?")


@functools.lru_cache(maxsize=512)
def _msg_text(pkg: str, namespace: str, name: str) -> str:
    return _find_interface_file(pkg, namespace, name, ".msg").read_text(encoding="utf-8")


def msg_dependencies(text: str, package: str) -> list[str]:
    """Message types a ``.msg`` text refers to, as ``pkg/Type``, sorted and without repeats.

    A type without a package (``Twist`` in ``geometry_msgs``) belongs to ``package``.
    """
    deps: set[str] = set()
    for match in _FIELD_TYPE.finditer(text):
        type_name = match.group(1)
        if type_name in PRIMITIVE_TYPES:
            continue
        deps.add(type_name if "/" in type_name else f"{package}/{type_name}")
    return sorted(deps)


@functools.lru_cache(maxsize=256)
def message_definition(msgtype: str) -> str:
    """The complete ``ros2msg`` definition of ``msgtype`` as rosbag2 writes it in a schema.

    Parameters
    ----------
    msgtype : str
        ``pkg/msg/Type``.

    Raises
    ------
    BagError
        If a ``.msg`` file of the type or of one of its dependencies is not installed.
    """
    seen: set[str] = set()

    def expand(pkg: str, namespace: str, name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message type {msgtype!r}: dependencies nest too deep")
        text = _msg_text(pkg, namespace, name)
        parts = [text]
        for dep in msg_dependencies(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            dep_pkg, dep_ns, dep_name = split_type_name(dep)
            parts.append(f"\n{SEPARATOR}\nMSG: {dep}\n")
            parts.append(expand(dep_pkg, dep_ns, dep_name, depth - 1))
        return "".join(parts)

    return expand(*split_type_name(msgtype), depth=50)


@functools.lru_cache(maxsize=256)
def type_hash(msgtype: str) -> str:
    """The ``RIHS01_...`` type description hash of ``msgtype`` (from its installed .json).

    Raises
    ------
    BagError
        If the .json file is missing or does not list a hash for the type.
    """
    pkg, namespace, name = split_type_name(msgtype)
    path = _find_interface_file(pkg, namespace, name, ".json")
    full_name = f"{pkg}/{namespace}/{name}"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        for entry in doc["type_hashes"]:
            if entry["type_name"] == full_name:
                return str(entry["hash_string"])
    except (ValueError, KeyError, TypeError) as exc:
        raise BagError(f"{path}: cannot read type_hashes: {exc}") from None
    raise BagError(f"{path}: no type hash for {full_name}")


def full_type_name(msgtype: str) -> str:
    """``"sensor_msgs/Imu"`` or ``"sensor_msgs/msg/Imu"`` -> ``"sensor_msgs/msg/Imu"``."""
    pkg, namespace, name = split_type_name(msgtype)
    return f"{pkg}/{namespace}/{name}"


# --- QoS -------------------------------------------------------------------------------------

#: rmw enum values (rmw/types.h) and the strings of rmw_qos_*_to_str.
HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
               4: "best_available"}
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
              4: "best_available"}
LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
              5: "best_available"}

#: How Fast DDS reports an infinite duration through the ROS graph (rmw_time_t of INT64_MAX ns).
INFINITE_SEC, INFINITE_NSEC = 9223372036, 854775807


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile of a topic, with enums as rmw strings.

    Durations are ``(sec, nsec)``; ``(9223372036, 854775807)`` is infinite.
    """

    history: str = "unknown"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: tuple[int, int] = (INFINITE_SEC, INFINITE_NSEC)
    lifespan: tuple[int, int] = (INFINITE_SEC, INFINITE_NSEC)
    liveliness: str = "automatic"
    liveliness_lease_duration: tuple[int, int] = (INFINITE_SEC, INFINITE_NSEC)
    avoid_ros_namespace_conventions: bool = False

    def to_yaml_lines(self) -> list[str]:
        """The profile as rosbag2 (yaml-cpp) dumps one sequence element, without the dash."""
        def dur(key: str, value: tuple[int, int]) -> list[str]:
            return [f"{key}:", f"  sec: {value[0]}", f"  nsec: {value[1]}"]

        avoid = "true" if self.avoid_ros_namespace_conventions else "false"
        return [
            f"history: {self.history}",
            f"depth: {self.depth}",
            f"reliability: {self.reliability}",
            f"durability: {self.durability}",
            *dur("deadline", self.deadline),
            *dur("lifespan", self.lifespan),
            f"liveliness: {self.liveliness}",
            *dur("liveliness_lease_duration", self.liveliness_lease_duration),
            f"avoid_ros_namespace_conventions: {avoid}",
        ]

    def to_dict(self) -> dict[str, Any]:
        return {
            "history": self.history, "depth": self.depth, "reliability": self.reliability,
            "durability": self.durability,
            "deadline": {"sec": self.deadline[0], "nsec": self.deadline[1]},
            "lifespan": {"sec": self.lifespan[0], "nsec": self.lifespan[1]},
            "liveliness": self.liveliness,
            "liveliness_lease_duration": {"sec": self.liveliness_lease_duration[0],
                                          "nsec": self.liveliness_lease_duration[1]},
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }


#: What a publisher with ``qos_profile_sensor_data`` offers (as seen through the graph).
SENSOR_DATA_QOS = QosProfile(reliability="best_effort", durability="volatile")
#: What a reliable, volatile publisher (the default) offers.
RELIABLE_QOS = QosProfile(reliability="reliable", durability="volatile")


def qos_profiles_yaml(profiles: QosProfile | list[QosProfile]) -> str:
    """The ``offered_qos_profiles`` string of a channel (a YAML sequence, no final newline)."""
    if isinstance(profiles, QosProfile):
        profiles = [profiles]
    lines: list[str] = []
    for profile in profiles:
        body = profile.to_yaml_lines()
        lines.append("- " + body[0])
        lines.extend("  " + line for line in body[1:])
    return "\n".join(lines)


def _enum(value: Any, table: Mapping[int, str], what: str) -> str:
    if isinstance(value, bool):
        raise BagError(f"offered_qos_profiles: {what}={value!r} is not a QoS {what} value")
    if isinstance(value, int):
        if value not in table:
            raise BagError(f"offered_qos_profiles: {what}={value} is not a known {what} value")
        return table[value]
    text = str(value).strip().lower()
    if text.isdigit():
        return _enum(int(text), table, what)
    if text not in table.values():
        raise BagError(f"offered_qos_profiles: {what}={value!r} is not one of "
                       f"{sorted(set(table.values()))}")
    return text


#: "Infinite" durations of Foxy-era recordings (Fast DDS, Connext), read as infinite, as
#: rosbag2 does.
_FOXY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


def _duration(value: Any, what: str) -> tuple[int, int]:
    if value is None:
        return (INFINITE_SEC, INFINITE_NSEC)
    try:
        out = (int(value["sec"]), int(value["nsec"]))
    except (KeyError, TypeError, ValueError):
        raise BagError(f"offered_qos_profiles: {what}={value!r} is not a duration "
                       "{sec, nsec}") from None
    return (INFINITE_SEC, INFINITE_NSEC) if out in _FOXY_INFINITE else out


def parse_qos_profiles(text: str | Sequence[Any] | None) -> list[QosProfile]:
    """Parse an ``offered_qos_profiles`` value: a YAML string, an already parsed list of
    mappings (``metadata.yaml`` version 9), or profiles (returned as they are).

    Integer enums (metadata version <= 8: ``reliability: 1``) and string enums (version 9:
    ``reliability: reliable``) are both accepted. An empty string means no profile.

    Raises
    ------
    BagError
        If the text is not YAML, not a list of mappings, or holds an unknown enum value.
    """
    import yaml

    if text is None:
        return []
    if isinstance(text, list | tuple) and all(isinstance(p, QosProfile) for p in text):
        return list(text)
    if isinstance(text, str):
        if not text.strip():
            return []
        try:
            doc = safe_load_yaml(text)
        except yaml.YAMLError as exc:
            raise BagError(f"offered_qos_profiles is not YAML: {exc}") from None
    else:
        doc = list(text) if isinstance(text, tuple) else text
    if doc is None:
        return []
    if not isinstance(doc, list) or not all(isinstance(p, Mapping) for p in doc):
        raise BagError(f"offered_qos_profiles: expected a list of profiles, got {doc!r:.80}")
    out = []
    for p in doc:
        out.append(QosProfile(
            history=_enum(p.get("history", 3), HISTORY, "history"),
            depth=int(p.get("depth", 0) or 0),
            reliability=_enum(p.get("reliability", 1), RELIABILITY, "reliability"),
            durability=_enum(p.get("durability", 2), DURABILITY, "durability"),
            deadline=_duration(p.get("deadline"), "deadline"),
            lifespan=_duration(p.get("lifespan"), "lifespan"),
            liveliness=_enum(p.get("liveliness", 1), LIVELINESS, "liveliness"),
            liveliness_lease_duration=_duration(p.get("liveliness_lease_duration"),
                                                "liveliness_lease_duration"),
            avoid_ros_namespace_conventions=bool(p.get("avoid_ros_namespace_conventions",
                                                       False)),
        ))
    return out


def safe_load_yaml(text: str) -> Any:
    """``yaml.safe_load`` with libyaml's parser where PyYAML has it (the same documents,
    several times faster: bags carry QoS profiles as YAML text per topic)."""
    import yaml

    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
