"""Schema texts, type hashes and QoS strings against the real rosbag2 bags."""

from __future__ import annotations

import re

import pytest
import yaml
from mcap.reader import make_reader
from ref_paths import REF_BAGS

from beam_comfort_ros.bag import schemas
from beam_comfort_ros.core.errors import BagError

ONLY_TOPICS = str(REF_BAGS / "only_topics.mcap")
SEP = "\n" + "=" * 80 + "\nMSG: "


def _ref_summary(path: str = ONLY_TOPICS):
    with open(path, "rb") as fh:
        return make_reader(fh).get_summary()


def _sections(text: str) -> list[tuple[str, str]]:
    """Split a ros2msg definition into (type name, text); the root has name ''."""
    parts = text.split(SEP)
    out = [("", parts[0])]
    for part in parts[1:]:
        name, _, body = part.partition("\n")
        out.append((name, body))
    return out


def _installed(name: str) -> str:
    pkg, _, typ = name.partition("/")
    return (schemas.share_directories()[0] / pkg / "msg" / f"{typ}.msg").read_text()


@pytest.mark.parametrize("msgtype", ["rcl_interfaces/msg/Log",
                                     "rcl_interfaces/msg/ParameterEvent"])
def test_definition_layout_equals_rosbag2(msgtype: str) -> None:
    """Same sections in the same order as rosbag2 wrote; each section is the installed .msg
    text, so the files differ only where the installed .msg files are newer."""
    ref = next(s for s in _ref_summary().schemas.values() if s.name == msgtype)
    assert ref.encoding == "ros2msg"
    ref_sections = _sections(ref.data.decode())
    mine = schemas.message_definition(msgtype)
    my_sections = _sections(mine)
    assert [n for n, _ in my_sections] == [n for n, _ in ref_sections]
    assert my_sections[0][1] == ref_sections[0][1]  # root text identical to the ref bag's
    for name, body in my_sections[1:]:
        assert body == _installed(name)
    # rebuilding the ref text from its own sections with our separator gives it back
    rebuilt = ref_sections[0][1] + "".join(f"{SEP}{n}\n{b}" for n, b in ref_sections[1:])
    assert rebuilt.encode() == ref.data
    # separator: blank line (root ends with a newline), 80 '=', MSG: builtin_interfaces/Time
    assert "\n\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\n" in mine


def test_imu_and_twist_definitions() -> None:
    imu = _sections(schemas.message_definition("sensor_msgs/msg/Imu"))
    assert [n for n, _ in imu] == ["", "geometry_msgs/Quaternion", "geometry_msgs/Vector3",
                                   "std_msgs/Header", "builtin_interfaces/Time"]
    assert imu[0][1] == _installed("sensor_msgs/Imu")
    tw = _sections(schemas.message_definition("geometry_msgs/TwistStamped"))
    # 'Twist twist' has no package: it is geometry_msgs/Twist; Vector3 once, after Twist
    assert [n for n, _ in tw] == ["", "geometry_msgs/Twist", "geometry_msgs/Vector3",
                                  "std_msgs/Header", "builtin_interfaces/Time"]
    js = _sections(schemas.message_definition("sensor_msgs/msg/JointState"))
    assert [n for n, _ in js] == ["", "std_msgs/Header", "builtin_interfaces/Time"]


def test_dependency_parser() -> None:
    text = ("# geometry_msgs/Point commented out\nPoint[] points\n  std_msgs/Header header\n"
            "float64[9] cov\nstring<=8 name\nuint8 A=1\n\nPose pose  # comment\n")
    assert schemas.msg_dependencies(text, "geometry_msgs") == [
        "geometry_msgs/Point", "geometry_msgs/Pose", "std_msgs/Header"]


def test_type_hashes_equal_recorded_ones() -> None:
    summary = _ref_summary()
    checked = 0
    for ch in summary.channels.values():
        name = summary.schemas[ch.schema_id].name
        try:
            mine = schemas.type_hash(name)
        except BagError:
            assert name == "rosbag2_interfaces/msg/WriteSplitEvent"  # not installed here
            continue
        assert mine == ch.metadata["topic_type_hash"]
        assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", mine)
        checked += 1
    assert checked == 2


def test_unknown_types_are_errors() -> None:
    with pytest.raises(BagError, match="no_such_pkg"):
        schemas.message_definition("no_such_pkg/msg/Thing")
    with pytest.raises(BagError, match="pkg/msg/Type"):
        schemas.split_type_name("not a type")


def test_share_folder_fallback(monkeypatch) -> None:
    import sys

    monkeypatch.setenv("AMENT_PREFIX_PATH", "")
    assert schemas.share_directories()[-1].parent == __import__("pathlib").Path(sys.prefix)


def test_qos_yaml_layout_equals_rosbag2() -> None:
    """Our string has rosbag2's keys, order and indentation; int enums become strings."""
    ref = _ref_summary().channels[1].metadata["offered_qos_profiles"]  # /rosout
    parsed = schemas.parse_qos_profiles(ref)
    assert len(parsed) == 1
    p = parsed[0]
    assert (p.history, p.reliability, p.durability, p.liveliness) == (
        "unknown", "reliable", "transient_local", "automatic")
    assert p.lifespan == (10, 0) and p.deadline == (9223372036, 854775807)
    mine = schemas.qos_profiles_yaml(parsed)
    mine_lines, ref_lines = mine.splitlines(), ref.splitlines()
    assert [ln.split(":")[0] for ln in mine_lines] == [ln.split(":")[0] for ln in ref_lines]
    numeric = {"unknown": "3", "reliable": "1", "transient_local": "1", "automatic": "1"}
    assert [re.sub(r": ([a-z_]+)$", lambda m: ": " + numeric.get(m.group(1), m.group(1)), ln)
            for ln in mine_lines] == ref_lines
    assert schemas.parse_qos_profiles(mine) == parsed
    # two profiles in one string (as /parameter_events in the ref bag)
    two = _ref_summary().channels[2].metadata["offered_qos_profiles"]
    assert len(schemas.parse_qos_profiles(two)) == 2


def test_qos_parser_tolerates_int_and_string_enums() -> None:
    as_int = "- history: 1\n  depth: 5\n  reliability: 2\n  durability: 2\n  liveliness: 1\n"
    as_str = ("- history: keep_last\n  depth: 5\n  reliability: best_effort\n"
              "  durability: volatile\n  liveliness: automatic\n")
    as_quoted_int = as_int.replace("reliability: 2", "reliability: '2'")
    a, b, c = (schemas.parse_qos_profiles(t) for t in (as_int, as_str, as_quoted_int))
    assert a == b == c
    assert a[0].reliability == "best_effort" and a[0].depth == 5
    assert schemas.parse_qos_profiles("") == []
    assert schemas.parse_qos_profiles(yaml.safe_load(as_str)) == a  # already-parsed lists
    assert schemas.parse_qos_profiles(tuple(a)) == a  # profiles (TopicInfo holds a tuple)
    for bad in ("- reliability: 9\n", "- reliability: sometimes\n", "just text", "- [1, 2]"):
        with pytest.raises(BagError):
            schemas.parse_qos_profiles(bad)


def test_sensor_data_profile_is_best_effort() -> None:
    text = schemas.qos_profiles_yaml(schemas.SENSOR_DATA_QOS)
    assert "reliability: best_effort" in text and "durability: volatile" in text
    assert "reliability: reliable" in schemas.qos_profiles_yaml(schemas.RELIABLE_QOS)


def test_foxy_infinite_durations_read_as_infinite() -> None:
    """The talker bag (Foxy era) writes infinity as 2147483647 s 4294967295 ns."""
    with open(REF_BAGS / "talker" / "talker.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    text = next(c for c in summary.channels.values() if c.topic == "/topic").metadata[
        "offered_qos_profiles"]
    assert "sec: 2147483647" in text
    (p,) = schemas.parse_qos_profiles(text)
    assert p.deadline == p.lifespan == p.liveliness_lease_duration == (
        schemas.INFINITE_SEC, schemas.INFINITE_NSEC)
    (q,) = schemas.parse_qos_profiles("- deadline: {sec: 1, nsec: 5}\n")
    assert q.deadline == (1, 5)
