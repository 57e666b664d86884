"""The names the ROS arguments give the node at start-up (``--params-file``, ``-p``,
``--param``) are checked as the offline ``--params`` checks them: rclpy keeps an override of a
parameter nobody declares without a word, so a misspelt name would run the node on the
default. A refused name or value stops the node before it spins, exit 2, one line naming the
argument."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import BEAM_COMFORT, make_node, ros_env

from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.ros.params import check_overrides, ros_overrides

NODE = "/beam_comfort"
TYPO = "car.lenght_m"
HINT = "did you mean car.length_m or sections.length_m?"


def _file(tmp_path: Path, text: str, name: str = "params.yaml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _ros(*args: str) -> list[str]:
    return ["beam-comfort-node", "--ros-args", *args]


def test_overrides_are_found_in_the_ros_arguments() -> None:
    args = ["prog", "-p", "own:=1", "--ros-args", "-r", "-p:=x", "-p", "a:=1", "--param",
            "b:=2", "--params-file", "f.yaml", "--log-level", "debug", "--", "-p", "c:=3",
            "--ros-args", "-p", "d:=4", "--params-file"]
    assert ros_overrides(args) == [("-p", "a:=1"), ("--param", "b:=2"),
                                   ("--params-file", "f.yaml"), ("-p", "d:=4")]


@pytest.mark.parametrize("text", [
    f"beam_comfort:\n  ros__parameters:\n    car:\n      {TYPO.split('.')[1]}: 20\n",
    f"beam_comfort:\n  ros__parameters:\n    {TYPO}: 20\n",
    f"/**:\n  ros__parameters:\n    car: {{{TYPO.split('.')[1]}: 20}}\n",
])
def test_a_misspelt_name_in_a_params_file_is_refused(tmp_path: Path, text: str) -> None:
    path = _file(tmp_path, text)
    with pytest.raises(ParameterError) as info:
        check_overrides(NODE, _ros("--params-file", path))
    assert str(info.value) == f"--params-file={path!r}: unknown parameter '{TYPO}'; {HINT}"


@pytest.mark.parametrize("flag", ["-p", "--param"])
def test_a_misspelt_name_in_an_assignment_is_refused(flag: str) -> None:
    with pytest.raises(ParameterError) as info:
        check_overrides(NODE, _ros(flag, f"{TYPO}:=5"))
    assert str(info.value) == f"{flag}='{TYPO}:=5': unknown parameter '{TYPO}'; {HINT}"
    with pytest.raises(ParameterError, match="did you mean publish_period_s"):
        check_overrides(NODE, _ros(flag, "beam_comfort:publish_perod_s:=2"))


@pytest.mark.parametrize(("node", "key"), [
    ("/beam_comfort", "other_node"), ("/car1/beam_comfort", "/beam_comfort"),
    ("/x", "beam_comfort")])
def test_sections_for_other_nodes_are_not_checked(tmp_path: Path, node: str, key: str) -> None:
    path = _file(tmp_path, f"{key}:\n  ros__parameters:\n    car: {{lenght_m: 20}}\n")
    assert check_overrides(node, _ros("--params-file", path, "-p", f"{key}:{TYPO}:=5")) == {}


@pytest.mark.parametrize(("node", "key"), [
    ("/beam_comfort", "/**"), ("/car1/beam_comfort", "/car1/beam_comfort"),
    ("/car1/beam_comfort", "/car1/*"), ("/x", "x"), ("/x", "/**/x")])
def test_sections_for_the_node_by_its_remapped_name_are_checked(tmp_path: Path, node: str,
                                                                key: str) -> None:
    """The node's fully qualified name, after ``-r __ns:=`` and ``-r __node:=``, picks the
    sections, as rcl picks them."""
    path = _file(tmp_path, f"{key}:\n  ros__parameters:\n    car: {{lenght_m: 20}}\n"
                 "other:\n  ros__parameters:\n    rate: 1\n")
    with pytest.raises(ParameterError, match=HINT):
        check_overrides(node, _ros("--params-file", path))


def test_nested_namespaces_of_a_params_file_are_followed(tmp_path: Path) -> None:
    """rcl's nested form: ``/**: {other_node: {ros__parameters: ...}}`` is other_node's (not
    refused for having no ros__parameters of its own), ``car1: {beam_comfort: ...}`` is the
    node /car1/beam_comfort's (checked); a section of this node without ros__parameters at
    any depth is still refused."""
    other = _file(tmp_path, "/**:\n  other_node:\n    ros__parameters:\n      rate: 5\n")
    assert check_overrides(NODE, _ros("--params-file", other)) == {}
    nested = tmp_path / "nested.yaml"
    nested.write_text("car1:\n  beam_comfort:\n    ros__parameters:\n"
                      "      car: {lenght_m: 20}\n")
    with pytest.raises(ParameterError, match=HINT):
        check_overrides("/car1/beam_comfort", _ros("--params-file", str(nested)))
    assert check_overrides("/beam_comfort", _ros("--params-file", str(nested))) == {}
    flat = tmp_path / "flat.yaml"
    flat.write_text("beam_comfort:\n  car: {length_m: 20}\n")
    with pytest.raises(ParameterError, match="'beam_comfort' has no ros__parameters"):
        check_overrides(NODE, _ros("--params-file", str(flat)))


def test_accepted_overrides_name_their_arguments(tmp_path: Path) -> None:
    """rclpy's own parameters pass, a wildcard section or a plain ``-p`` (which applies to
    every node) may hold other nodes' parameters outside the package's groups; the package's
    parameters are returned with the arguments that give them."""
    path = _file(tmp_path, "/**:\n  ros__parameters:\n    use_sim_time: true\n"
                 "    frame_id: base_link\n    car: {length_m: 20}\n"
                 "beam_comfort:\n  ros__parameters:\n    qos_overrides./speed.depth: 5\n")
    args = _ros("--params-file", path, "-p", "car.length_m:=21", "-p", "rate:=1",
                "-p", "beam_comfort:structure.rigid:=true", "-p", "use_sim_time:=false")
    assert check_overrides(NODE, args) == {
        "car.length_m": [f"--params-file={path!r}", "-p='car.length_m:=21'"],
        "structure.rigid": ["-p='beam_comfort:structure.rigid:=true'"]}
    with pytest.raises(ParameterError, match="unknown parameter 'frame_id'"):
        check_overrides(NODE, _ros("-p", "beam_comfort:frame_id:=x"))


def test_an_unreadable_file_is_refused_naming_it(tmp_path: Path) -> None:
    path = str(tmp_path / "missing.yaml")
    with pytest.raises(ParameterError, match=f"--params-file='{path}': cannot read"):
        check_overrides(NODE, _ros("--params-file", path))


def test_the_node_refuses_before_it_starts(ros_context, tmp_path: Path) -> None:
    path = _file(tmp_path, "beam_comfort:\n  ros__parameters:\n    car: {lenght_m: 20}\n")
    with pytest.raises(ParameterError, match=HINT):
        make_node(ros_context, warm_up=False, cli_args=["--ros-args", "--params-file", path])
    with pytest.raises(ParameterError, match=HINT):
        make_node(ros_context, warm_up=False, namespace="car1",
                  cli_args=["--ros-args", "-p", f"{TYPO}:=5"])
    with pytest.raises(ParameterError) as info:
        make_node(ros_context, warm_up=False, cli_args=["--ros-args", "-p", "car.length_m:=-5"])
    assert str(info.value) == ("car.length_m=-5.0: must be >= 1 m "
                               "(given by -p='car.length_m:=-5')")
    node = make_node(ros_context, warm_up=False,
                     cli_args=["--ros-args", "-r", "__node:=other", "--params-file", path])
    try:
        assert node.settings.car.length_m == 13.0
    finally:
        node.destroy_node()


@pytest.mark.parametrize("command", [
    [BEAM_COMFORT, "node"], [sys.executable, "-m", "beam_comfort_ros.ros.node"]])
def test_node_command_with_a_typo_via_ros_args_exits_2(tmp_path: Path, domain_id: int,
                                                       command: list[str]) -> None:
    """``beam-comfort node`` and the ``comfort_node`` main (what ``ros2 run`` starts) stop
    with exit 2 and one line naming the file, the name and the closest names."""
    path = _file(tmp_path, "beam_comfort:\n  ros__parameters:\n    car:\n      lenght_m: 20\n")
    proc = subprocess.run([*command, "--ros-args", "--params-file", path],
                          env=ros_env(domain_id), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    ours = [ln for ln in proc.stderr.splitlines() if ln.startswith("beam_comfort:")]
    assert ours == [f"beam_comfort: invalid parameters: --params-file={path!r}: unknown "
                    f"parameter '{TYPO}'; {HINT}"], proc.stderr
    assert "listening on" not in proc.stderr
