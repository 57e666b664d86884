"""``beam-comfort param list|get|set`` against a live ``beam-comfort node`` over localhost DDS
(the node's rclpy parameter services): values read back, accepted changes applied, a refused
value printed with the node's reason, unknown names and a missing node as one-line errors."""

from __future__ import annotations

import subprocess
import time

import pytest
from conftest import BEAM_COMFORT, ros_env

from beam_comfort_ros.cli.param import format_value, local_reason, node_path, parse_value
from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.params import PARAMETERS, default_positions_m


def test_parse_value_follows_the_current_type() -> None:
    assert parse_value("14", 13.0) == 14.0 and isinstance(parse_value("14", 13.0), float)
    assert parse_value("6", 6) == 6 and isinstance(parse_value("6", 6), int)
    assert parse_value("[0, 6.5, 13]", [0.0, 1.0]) == [0.0, 6.5, 13.0]
    assert parse_value("true", False) is True
    assert parse_value("viscous", "complex") == "viscous"
    with pytest.raises(ParameterError):
        parse_value("[1, 2", 1.0)
    assert format_value([0.0, 6.5]) == "[0.0, 6.5]" and format_value("complex") == "complex"
    assert node_path("car1/beam_comfort/") == "/car1/beam_comfort"


def test_parse_value_keeps_a_number_written_with_an_underscore_a_string() -> None:
    """YAML 1.1 reads 1_3 as 13, rcl as the string '1_3': param set sends the string, which the
    node refuses for a double (not 13 without a word)."""
    assert parse_value("1_3", 13.0) == "1_3"
    assert parse_value("[0, 1_3]", [0.0, 1.0]) == [0, "1_3"]
    assert parse_value("1_3", "complex") == "1_3"
    assert parse_value("13", 13.0) == 13.0 and parse_value("[0, 13]", [0.0]) == [0.0, 13.0]


def _param(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([BEAM_COMFORT, "param", *args], env=env, capture_output=True,
                          text=True, timeout=60)


@pytest.fixture
def live_node(children, domain_id: int):
    env = ros_env(domain_id)
    node = children([BEAM_COMFORT, "node", "--ros-args", "-r", "__ns:=/car1"], env, "node")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and "listening on" not in node.stderr:
        time.sleep(0.05)
    assert "listening on" in node.stderr, node.stderr
    return env, node


def test_list_get_set_against_a_live_node(live_node) -> None:
    env, node = live_node
    at = ["--node", "/car1/beam_comfort"]
    listed = _param(env, "list", *at)
    assert listed.returncode == 0, listed.stderr
    names = listed.stdout.split()
    assert set(PARAMETERS) <= set(names) and "use_sim_time" in names
    got = _param(env, "get", "car.length_m", *at)
    assert (got.returncode, got.stdout.strip()) == (0, "13.0"), got.stderr
    # a whole number for a double; positions left at their default follow the length
    done = _param(env, "set", "car.length_m", "14", *at)
    assert (done.returncode, done.stdout.strip()) == (0, "car.length_m = 14.0"), done.stderr
    assert _param(env, "get", "car.length_m", *at).stdout.strip() == "14.0"
    positions = _param(env, "get", "comfort.positions_m", *at).stdout.strip()
    assert positions == format_value(list(default_positions_m(14.0)))
    assert _param(env, "set", "structure.damping_model", "viscous", *at).returncode == 0
    assert _param(env, "get", "structure.damping_model", *at).stdout.strip() == "viscous"
    assert node.proc.poll() is None


@pytest.mark.parametrize(("name", "value", "words"), [
    ("car.mass_kg", "-1", "out of range"),
    ("estimation.segment_s", "2", "read-only"),
    ("car.mass_kg", "heavy", "type"),
    ("comfort.positions_m", "[0, 20]", "outside the car"),  # a cross-parameter rule
    # rclpy's type error names no rule: the package's reason is added
    ("car.length_m", "1_3", "written without '_'"),
    ("structure.flexible_modes", "6.0", "must be an integer"),
])
def test_refused_value_prints_the_nodes_reason(live_node, name: str, value: str,
                                               words: str) -> None:
    env, _node = live_node
    before = _param(env, "get", name, "--node", "car1/beam_comfort").stdout
    out = _param(env, "set", name, value, "--node", "car1/beam_comfort")
    err = out.stderr.strip()
    assert out.returncode == 1, err
    assert err.startswith(f"beam-comfort param: error: node /car1/beam_comfort refused "
                          f"{name}={value}: ")
    assert words.lower() in err.split(f"refused {name}={value}: ", 1)[1].lower()
    assert "\n" not in err
    assert "no reason given" not in err
    assert _param(env, "get", name, "--node", "car1/beam_comfort").stdout == before


def test_unknown_name_and_missing_node(live_node) -> None:
    env, _node = live_node
    out = _param(env, "get", "car.lenght_m", "--node", "/car1/beam_comfort")
    assert out.returncode == 1
    assert out.stderr.strip() == ("beam-comfort param: error: node /car1/beam_comfort has no "
                                  "parameter 'car.lenght_m'; did you mean car.length_m or "
                                  "sections.length_m?")
    gone = _param(env, "list", "--timeout", "1")  # /beam_comfort: not this namespace
    assert gone.returncode == 1
    assert "node /beam_comfort did not answer within 1 s" in gone.stderr
    assert "Traceback" not in gone.stderr + out.stderr


def test_usage_errors_exit_2(domain_id: int) -> None:
    env = ros_env(domain_id)
    for args, words in ((["get"], "needs a parameter name"), (["set", "car.mass_kg"],
                                                              "needs a value")):
        out = _param(env, *args)
        assert out.returncode == 2 and words in out.stderr, out.stderr


def test_parse_value_of_a_contract_parameter_is_converted_as_set_converts_it() -> None:
    """``param set`` converts one of the package's parameters as ``--set`` does (YAML 1.1
    reads ``1e1`` as a string; rcl and --set read 10.0); a value --set would refuse goes as
    typed, for the node to refuse, and :func:`local_reason` says why."""
    assert parse_value("1e1", 13.0, "car.length_m") == 10.0
    assert parse_value("[0, 6.5]", [0.0], "comfort.positions_m") == [0.0, 6.5]
    assert parse_value("7", 6, "structure.flexible_modes") == 7
    assert parse_value("1_3", 13.0, "car.length_m") == "1_3"
    assert parse_value("6.0", 6, "structure.flexible_modes") == 6.0
    assert parse_value("1e1", None, "use_sim_time") == "1e1"  # not the package's: as typed
    assert "written without '_'" in str(local_reason("car.length_m", "1_3"))
    assert "must be an integer" in str(local_reason("structure.flexible_modes", "6.0"))
    assert local_reason("car.length_m", "14") is None
    assert local_reason("use_sim_time", "x") is None
