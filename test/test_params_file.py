"""ROS 2 params files (core/params.py load_params_file): names checked, malformed files refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from beam_comfort_ros.cli.main import main
from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.params import (
    ROS_NODE_PARAMETERS,
    Settings,
    flatten_ros_parameters,
    is_ros_parameter,
    load_params_file,
    settings_from_params_file,
)

CONFIG = Path(__file__).resolve().parents[1] / "config"
HEAD = "beam_comfort:\n  ros__parameters:\n"


def _file(tmp_path: Path, body: str, head: str = HEAD) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(head + body)
    return path


@pytest.mark.parametrize("path", sorted(CONFIG.glob("*.yaml")), ids=lambda p: p.name)
def test_every_config_file_of_the_package_loads(path: Path) -> None:
    assert isinstance(settings_from_params_file(path), Settings)


@pytest.mark.parametrize(("body", "name", "suggestion"), [
    ("    car:\n      lenght_m: 20\n", "car.lenght_m", "did you mean car.length_m"),
    ("    car.lenght_m: 20\n", "car.lenght_m", "did you mean car.length_m"),
    ("    structure: {loss_factr: 0.2}\n", "structure.loss_factr",
     "did you mean structure.loss_factor"),
    ("    publish_perod_s: 2.0\n", "publish_perod_s", "did you mean publish_period_s"),
    ("    comfort: {positions_m: {a: 1}}\n", "comfort.positions_m.a",
     "did you mean comfort.positions_m"),
])
def test_an_unknown_name_is_refused_naming_it_the_file_and_the_closest_names(
        tmp_path: Path, body: str, name: str, suggestion: str) -> None:
    path = _file(tmp_path, body)
    for load in (load_params_file, settings_from_params_file):
        with pytest.raises(ParameterError) as info:
            load(path)
        text = str(info.value)
        assert f"unknown parameter '{name}'" in text and suggestion in text, text
        assert str(path) in text and "\n" not in text


def test_a_value_given_as_a_mapping_or_a_group_given_a_value_says_so(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="comfort.positions_m takes a value, not a mapping"):
        load_params_file(_file(tmp_path, "    comfort:\n      positions_m:\n        a: 1\n"))
    with pytest.raises(ParameterError, match="car is a group of parameters"):
        load_params_file(_file(tmp_path, "    car: 5\n"))


def test_rclpy_own_parameters_are_accepted_and_returned(tmp_path: Path) -> None:
    assert ROS_NODE_PARAMETERS == ("use_sim_time", "start_type_description_service")
    assert is_ros_parameter("qos_overrides./speed.subscription.depth")
    assert not is_ros_parameter("use_sim_tim")
    path = _file(tmp_path, "    use_sim_time: true\n    start_type_description_service: false\n"
                 "    qos_overrides:\n      /speed:\n        subscription:\n"
                 "          depth: 5\n    car:\n      length_m: 14.0\n")
    assert load_params_file(path) == {
        "use_sim_time": True, "start_type_description_service": False,
        "qos_overrides./speed.subscription.depth": 5, "car.length_m": 14.0}
    assert settings_from_params_file(path).car.length_m == 14.0
    with pytest.raises(ParameterError, match="did you mean use_sim_time"):
        load_params_file(_file(tmp_path, "    use_sim_tme: true\n"))


def test_a_wildcard_section_leaves_other_nodes_names_and_checks_the_package_groups(
        tmp_path: Path) -> None:
    head = "/**:\n  ros__parameters:\n"
    shared = _file(tmp_path, "    use_sim_time: true\n    frame_id: base_link\n"
                   "    structure:\n      loss_factor: 0.05\n", head)
    assert load_params_file(shared) == {"use_sim_time": True, "frame_id": "base_link",
                                        "structure.loss_factor": 0.05}
    assert settings_from_params_file(shared) == Settings().replace(
        {"structure.loss_factor": 0.05})
    with pytest.raises(ParameterError, match="did you mean structure.loss_factor"):
        load_params_file(_file(tmp_path, "    structure: {loss_factr: 0.05}\n", head))
    # a section named for the node is checked whole
    with pytest.raises(ParameterError, match="unknown parameter 'frame_id'"):
        load_params_file(_file(tmp_path, "    frame_id: base_link\n"))


def test_an_empty_section_or_group_means_the_defaults(tmp_path: Path) -> None:
    empty = _file(tmp_path, "    # car:\n    #   length_m: 20.0\n")
    assert load_params_file(empty) == {}
    assert settings_from_params_file(empty) == Settings()
    group = _file(tmp_path, "    car:\n    #  length_m: 20.0\n    publish_period_s: 2.0\n")
    assert load_params_file(group) == {"publish_period_s": 2.0}
    assert settings_from_params_file(group) == Settings().replace({"publish_period_s": 2.0})


@pytest.mark.parametrize(("section", "found"), [
    ("[1, 2]", "found a list ([1, 2])"),
    ("abc", "found a string ('abc')"),
    ("3", "found an integer (3)"),
])
def test_a_section_that_is_not_a_mapping_is_refused_saying_what_it_is(
        tmp_path: Path, section: str, found: str) -> None:
    path = _file(tmp_path, "", head=f"beam_comfort:\n  ros__parameters: {section}\n")
    with pytest.raises(ParameterError) as info:
        load_params_file(path)
    text = str(info.value)
    assert str(path) in text and "'beam_comfort': ros__parameters must map" in text
    assert found in text, text


def test_an_unreadable_or_non_utf8_file_cannot_be_read(tmp_path: Path) -> None:
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(HEAD.encode() + b"    car:\n      length_m: 20\n\xff\n")
    with pytest.raises(ParameterError) as info:
        load_params_file(binary)
    text = str(info.value)
    assert "cannot read params file" in text and "not UTF-8" in text and "0xff" in text
    assert str(binary) in text
    for path in (tmp_path / "missing.yaml", tmp_path):
        with pytest.raises(ParameterError, match="cannot read params file"):
            load_params_file(path)


@pytest.fixture(scope="module")
def tiny_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("bag") / "tiny"
    assert main(["synth", str(bag), "--seconds", "12", "--rate-hz", "200"]) == 0
    return bag


@pytest.mark.parametrize(("content", "words"), [
    (HEAD.encode() + b"    car:\n      lenght_m: 20\n", "did you mean car.length_m"),
    (b"beam_comfort:\n  ros__parameters: [1, 2]\n", "found a list"),
    (HEAD.encode() + b"\xff\n", "cannot read params file"),
])
@pytest.mark.parametrize("command", ["replay", "campaign", "node"])
def test_replay_campaign_and_node_refuse_such_files_in_one_line(
        tiny_bag: Path, tmp_path: Path, capsys, command: str, content: bytes,
        words: str) -> None:
    path = tmp_path / "params.yaml"
    path.write_bytes(content)
    out = tmp_path / "out"
    argv = {"replay": ["replay", str(tiny_bag), "--out", str(out), "--no-plots"],
            "campaign": ["campaign", str(tiny_bag), "--out", str(out), "--workers", "1"],
            "node": ["node"]}[command]
    assert main([*argv, "--params", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and str(path) in err, err
    assert "Traceback" not in err
    assert not out.exists()


def test_replay_with_an_empty_section_runs_on_the_defaults(tiny_bag: Path, tmp_path: Path
                                                           ) -> None:
    import json

    path = _file(tmp_path, "    # every parameter commented out\n")
    out = tmp_path / "out"
    assert main(["replay", str(tiny_bag), "--out", str(out), "--params", str(path),
                 "--no-plots", "--no-report"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["parameters"] == Settings().to_flat()


def test_empty_mappings_do_not_vanish(tmp_path: Path) -> None:
    for body in ("    car_body: {positions_m: {}}\n", "    publish_period_s: {}\n"):
        with pytest.raises(ParameterError, match="takes a value, not a mapping"):
            load_params_file(_file(tmp_path, body))
    with pytest.raises(ParameterError, match="unknown parameter 'cars'"):
        load_params_file(_file(tmp_path, "    cars: {}\n"))
    assert load_params_file(_file(tmp_path, "    car: {}\n    structure: {}\n")) == {}


def test_node_with_a_file_rcl_cannot_parse_says_so_in_one_line(tmp_path: Path) -> None:
    """An empty section is the defaults offline, but rcl refuses to parse it: the node
    stops with exit 2 and says what ROS refused, not a traceback."""
    import subprocess

    from conftest import BEAM_COMFORT, DOMAIN_IDS, ros_env

    path = _file(tmp_path, "")
    proc = subprocess.run([BEAM_COMFORT, "node", "--params", str(path)],
                          env=ros_env(DOMAIN_IDS["test_params_file"]), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    ours = [ln for ln in proc.stderr.splitlines() if ln.startswith("beam_comfort:")]
    assert len(ours) == 1 and "ROS refused the arguments" in ours[0]
    assert str(path) in ours[0] and "params file" in ours[0], ours


def test_a_whole_float_for_an_integer_parameter_is_refused_as_by_set(tmp_path: Path) -> None:
    """rclpy refuses a double for an integer parameter, --set refuses 6.0: a file too."""
    from beam_comfort_ros.cli.replay import load_settings

    path = _file(tmp_path, "    structure:\n      flexible_modes: 6.0\n")
    with pytest.raises(ParameterError) as from_file:
        settings_from_params_file(path)
    with pytest.raises(ParameterError) as from_set:
        load_settings(None, ["structure.flexible_modes=6.0"])
    assert str(from_file.value) == "structure.flexible_modes=6.0: must be an integer"
    assert str(from_set.value) == "structure.flexible_modes='6.0': must be an integer"
    whole = _file(tmp_path, "    structure:\n      flexible_modes: 8\n")
    assert settings_from_params_file(whole).structure.flexible_modes == 8


def test_replay_refuses_a_whole_float_for_an_integer_in_one_line(tmp_path: Path,
                                                                 capsys) -> None:
    path = _file(tmp_path, "    structure.flexible_modes: 6.0\n")
    argv = ["replay", str(tmp_path / "no_bag"), "--out", str(tmp_path / "out")]
    for extra in (["--params", str(path)], ["--set", "structure.flexible_modes=6.0"]):
        assert main([*argv, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "structure.flexible_modes=" in err, err
        assert "6.0" in err and err.endswith("must be an integer"), err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("body", "name", "value", "assignment"), [
    ("    car:\n      length_m: 1_3\n", "car.length_m", "1_3", "car.length_m=1_3"),
    ("    car.length_m: 1_3.5\n", "car.length_m", "1_3.5", "car.length_m=1_3.5"),
    ("    structure.flexible_modes: 1_0\n", "structure.flexible_modes", "1_0",
     "structure.flexible_modes=1_0"),
    ("    comfort.positions_m: [0, 2_5]\n", "comfort.positions_m", [0, "2_5"],
     "comfort.positions_m=[0, 2_5]"),
])
def test_a_number_written_with_an_underscore_is_refused_as_by_set(
        tmp_path: Path, body: str, name: str, value: object, assignment: str) -> None:
    """PyYAML (YAML 1.1) reads 1_3 as 13 and rcl's parser as the string '1_3': the file's value
    is read as rcl reads it, and refused with the message --set gives."""
    import yaml

    from beam_comfort_ros.cli.replay import load_settings

    path = _file(tmp_path, body)
    plain = flatten_ros_parameters(yaml.safe_load(path.read_text())["beam_comfort"]
                                   ["ros__parameters"])[name]
    assert plain in (13, 13.5, 10, [0, 25])  # what yaml.safe_load makes of them, silently
    assert load_params_file(path) == {name: value}
    with pytest.raises(ParameterError) as from_file:
        settings_from_params_file(path)
    with pytest.raises(ParameterError) as from_set:
        load_settings(None, [assignment])
    assert str(from_file.value) == str(from_set.value)
    assert "written without '_'" in str(from_file.value) and name in str(from_file.value)
