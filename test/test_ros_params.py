"""The node's parameters: descriptors from the PARAMETERS table, params-file loading, rejected
bad values (with a reason, old configuration kept, outputs unchanged), live changes applied
at the next output without losing the track estimate, unowned parameters accepted."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import ROOT, Feed, make_node, outputs_equal
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter

from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.params import PARAMETERS, Settings, settings_from_params_file
from beam_comfort_ros.core.pipeline import ComfortPipeline

CONFIG = ROOT / "config" / "comfort.yaml"


@pytest.fixture(scope="module")
def feed() -> Feed:
    return Feed(seconds=24.0, rate_hz=200.0, seed=11)


def test_descriptors_follow_the_table(ros_context) -> None:
    node = make_node(ros_context)
    try:
        types = {"float": ParameterType.PARAMETER_DOUBLE,
                 "int": ParameterType.PARAMETER_INTEGER,
                 "bool": ParameterType.PARAMETER_BOOL,
                 "str": ParameterType.PARAMETER_STRING,
                 "float_array": ParameterType.PARAMETER_DOUBLE_ARRAY}
        for name, spec in PARAMETERS.items():
            d = node.describe_parameter(name)
            if spec.kind == "float_array" and spec.default == ():
                # rclpy infers the type of an empty list as a byte array (it has no way to
                # declare an empty double array); car_body.positions_m is read-only, and a
                # value given at start-up (-p, params file) declares it as double[]
                assert d.type == ParameterType.PARAMETER_BYTE_ARRAY, name
            else:
                assert d.type == types[spec.kind], name
            assert d.description.startswith(spec.description), name
            if spec.unit:
                assert f"[{spec.unit}]" in d.description, name
            assert d.read_only == spec.read_only, name
            if spec.kind == "float":
                (r,) = d.floating_point_range
                assert (r.from_value, r.to_value) == (spec.minimum, spec.maximum), name
            if spec.kind == "int":
                (r,) = d.integer_range
                assert (r.from_value, r.to_value) == (spec.minimum, spec.maximum), name
            for choice in spec.choices:
                assert choice in d.additional_constraints, name
            if spec.kind == "float_array":
                assert "elements" in d.additional_constraints, name
            assert node.get_parameter(name).value == pytest.approx(spec.default), name
        assert node.settings == Settings()
    finally:
        node.destroy_node()


def test_params_file_and_overrides(ros_context, tmp_path: Path) -> None:
    node = make_node(ros_context, cli_args=["--ros-args", "--params-file", str(CONFIG)])
    try:
        assert node.settings == settings_from_params_file(CONFIG)
    finally:
        node.destroy_node()
    # Integers for doubles (a user writes 14, means 14.0), arrays, strings, a read-only value.
    custom = tmp_path / "custom.yaml"
    custom.write_text(
        "/**:\n  ros__parameters:\n    car:\n      length_m: 14\n"
        "    comfort:\n      positions_m: [0, 7, 14]\n"
        "    structure:\n      damping_model: viscous\n"
        "    estimation:\n      segment_s: 2.0\n"
    )
    node = make_node(ros_context, cli_args=["--ros-args", "--params-file", str(custom)])
    try:
        s = node.settings
        assert s.car.length_m == 14.0
        assert s.comfort.positions_m == (0.0, 7.0, 14.0)
        assert s.structure.damping_model == "viscous"
        assert s.estimation.segment_s == 2.0
        assert node.pipeline.settings == s
    finally:
        node.destroy_node()


def test_invalid_start_values_are_refused(ros_context) -> None:
    with pytest.raises(ParameterError, match="car.mass_kg"):
        make_node(ros_context, cli_args=["--ros-args", "-p", "car.mass_kg:=-5.0"])
    with pytest.raises(ParameterError, match="structure.damping_model"):
        make_node(ros_context, cli_args=["--ros-args", "-p", "structure.damping_model:=x"])
    with pytest.raises(ParameterError, match="comfort.positions_m"):
        make_node(ros_context, cli_args=["--ros-args", "-p", "car.length_m:=10.0", "-p",
                                         "comfort.positions_m:=[0.0, 13.0]"])


BAD_VALUES = [
    ("car.mass_kg", -1.0, "out of range"),                        # double with range
    ("structure.loss_factor", 2.5, "out of range"),
    ("track.a_v_m_rad", 0.0, "must be > 0"),                      # exclusive minimum
    ("structure.flexible_modes", 41, "out of range"),             # integer with range
    ("structure.flexible_modes", 6.0, "type"),                    # wrong type
    ("structure.rigid", "yes", "type"),                           # bool
    ("structure.damping_model", "hysteretic", "must be one of"),  # string with choices
    ("speed.source", "gps", "must be one of"),
    ("estimation.band_hz", [1.0, 30.0, 40.0], "between 2 and 2 elements"),  # array length
    ("estimation.band_hz", [30.0, 1.0], "low edge must be below"),
    ("comfort.positions_m", [0.0, -1.0], ">= 0"),                 # element range
    ("comfort.positions_m", [0.0, 13.5], "outside the car"),      # cross: beyond car length
    ("estimation.window_s", 3.0, "must be at least 6 s"),  # window < segment + hop
    ("track.omega_r_rad_m", 0.9, "below track.omega_c_rad_m"),    # omega_r >= omega_c
    ("structure.flexible_modes", 0, "at least one bending mode"),  # zero modes, flexible car
    ("estimation.segment_s", 2.0, "read-only"),                   # read only
    ("estimation.overlap", 0.25, "read-only"),
]


def test_bad_values_rejected_node_unchanged(ros_context, feed: Feed) -> None:
    node = make_node(ros_context)
    got: list = []
    node.output_listeners.append(got.append)
    try:
        feed.into_node(node, 0.0, 12.0)
        node.process_pending()
        before = node.settings
        for name, value, reason in BAD_VALUES:
            (result,) = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful, (name, value)
            assert reason in result.reason, (name, value, result.reason)
            assert node.settings == before
            assert node.get_parameter(name).value == pytest.approx(before.get(name))
        feed.into_node(node, 12.0, 24.0)
        node.process_pending()
        assert node.pipeline.settings == before
    finally:
        node.destroy_node()
    direct = ComfortPipeline(Settings())
    feed.into_pipeline(direct, 0.0, 12.0)
    want = direct.pop_outputs()
    feed.into_pipeline(direct, 12.0, 24.0)
    want += direct.pop_outputs()
    assert len(want) >= 5
    assert outputs_equal(got, want)


def test_live_loss_factor_change_keeps_track_estimate(ros_context, feed: Feed) -> None:
    node = make_node(ros_context)
    got: list = []
    node.output_listeners.append(got.append)
    try:
        feed.into_node(node, 0.0, 14.0)
        node.process_pending()
        n_before = len(got)
        (result,) = node.set_parameters([Parameter("structure.loss_factor", value=0.2)])
        assert result.successful, result.reason
        assert node.settings.structure.loss_factor == 0.2
        feed.into_node(node, 14.0, 24.0)
        node.process_pending()
        assert node.pipeline.settings.structure.loss_factor == 0.2
    finally:
        node.destroy_node()
    # Reference: the same data, the same change at the same point, straight into a pipeline.
    changed = ComfortPipeline(Settings())
    feed.into_pipeline(changed, 0.0, 14.0)
    want = changed.pop_outputs()
    changed.apply_settings(Settings().replace({"structure.loss_factor": 0.2}))
    feed.into_pipeline(changed, 14.0, 24.0)
    want += changed.pop_outputs()
    assert outputs_equal(got, want)
    # Unchanged car: the track estimate (A_v, segments) continues as if nothing happened,
    # while the comfort after the change is that of the new loss factor.
    same = ComfortPipeline(Settings())
    feed.into_pipeline(same, 0.0, 24.0)
    plain = same.pop_outputs()
    assert n_before >= 3 and len(got) > n_before + 3
    assert [o.estimate.a_v_m_rad for o in got] == [o.estimate.a_v_m_rad for o in plain]
    assert [o.estimate.segments for o in got] == [o.estimate.segments for o in plain]
    after = got[n_before:]
    assert all((o.comfort_index != p.comfort_index).any()
               for o, p in zip(after, plain[n_before:], strict=True))
    assert all((o.comfort_index == p.comfort_index).all()
               for o, p in zip(got[:n_before], plain[:n_before], strict=True))


def test_car_length_and_positions_stay_consistent(ros_context) -> None:
    from beam_comfort_ros.core.params import default_positions_m

    node = make_node(ros_context)
    try:
        # Default positions follow the car length, and the node's parameter says so.
        (result,) = node.set_parameters([Parameter("car.length_m", value=12.0)])
        assert result.successful, result.reason
        assert node.settings.comfort.positions_m == default_positions_m(12.0)
        assert tuple(node.get_parameter("comfort.positions_m").value) \
            == default_positions_m(12.0)
        # Explicit positions stay; a car too short for them is refused.
        (result,) = node.set_parameters([Parameter("comfort.positions_m",
                                                   value=[0.0, 6.0, 11.0])])
        assert result.successful, result.reason
        (result,) = node.set_parameters([Parameter("car.length_m", value=10.0)])
        assert not result.successful and "outside the car" in result.reason
        assert node.settings.car.length_m == 12.0
        assert node.get_parameter("car.length_m").value == 12.0
    finally:
        node.destroy_node()
    # A params file that sets the length only: the positions follow, as offline.
    node = make_node(ros_context, cli_args=["--ros-args", "-p", "car.length_m:=10"])
    try:
        assert node.settings == Settings().replace({"car.length_m": 10.0})
        assert tuple(node.get_parameter("comfort.positions_m").value) \
            == default_positions_m(10.0)
    finally:
        node.destroy_node()


def test_unowned_parameters_are_accepted(ros_context) -> None:
    node = make_node(ros_context)
    try:
        (result,) = node.set_parameters([Parameter("use_sim_time", value=True)])
        assert result.successful, result.reason
        assert node.get_parameter("use_sim_time").value is True
        assert node.settings == Settings()
        # Several of the package's parameters at once, atomically, one of them invalid.
        result = node.set_parameters_atomically([
            Parameter("car.length_m", value=20.0),
            Parameter("comfort.positions_m", value=[0.0, 10.0, 25.0]),
        ])
        assert not result.successful and "outside the car" in result.reason
        result = node.set_parameters_atomically([
            Parameter("car.length_m", value=20.0),
            Parameter("comfort.positions_m", value=[0.0, 10.0, 20.0]),
        ])
        assert result.successful, result.reason
        assert node.settings.car.length_m == 20.0
        assert node.settings.comfort.positions_m == (0.0, 10.0, 20.0)
    finally:
        node.destroy_node()


@pytest.mark.parametrize("doc", ["docs/node.md", "README.md"])
def test_docs_list_every_parameter(doc: str) -> None:
    text = (ROOT / doc).read_text()
    rows = {line.split("|")[1].strip().strip("`"): line for line in text.splitlines()
            if line.startswith("| `")}
    for name, spec in PARAMETERS.items():
        assert name in rows, name
        if spec.kind == "float":
            assert f"| {spec.default:g} |" in rows[name], name
        if spec.read_only:
            assert "| yes |" in rows[name], name


def test_start_values_through_every_public_route(ros_context) -> None:
    """-p, the node's parameter_overrides and rclpy's automatic declaration all reach the
    settings; integers given for doubles are widened (no private rclpy attribute is read)."""
    from beam_comfort_ros.ros import params as ros_params

    assert "_parameter_overrides" not in Path(ros_params.__file__).read_text()
    node = make_node(ros_context, parameter_overrides=[
        Parameter("car.length_m", value=15), Parameter("comfort.positions_m", value=[0, 15]),
        Parameter("use_sim_time", value=False)])
    try:
        assert node.settings.car.length_m == 15.0
        assert node.settings.comfort.positions_m == (0.0, 15.0)
        assert node.get_parameter("car.length_m").type_ == Parameter.Type.DOUBLE
        assert node.describe_parameter("car.length_m").type == ParameterType.PARAMETER_DOUBLE
    finally:
        node.destroy_node()
    node = make_node(ros_context, automatically_declare_parameters_from_overrides=True,
                     cli_args=["--ros-args", "-p", "car.length_m:=16", "-p", "other:=1"])
    try:
        assert node.settings == Settings().replace({"car.length_m": 16.0})
        assert node.describe_parameter("car.length_m").read_only is False
        assert node.describe_parameter("estimation.segment_s").read_only is True
        assert node.get_parameter("other").value == 1
    finally:
        node.destroy_node()


def test_params_files_found_in_ros_arguments() -> None:
    from beam_comfort_ros.ros.params import node_arguments, params_files

    args = ["prog", "--params-file", "own.yaml", "--ros-args", "-p", "a:=1", "--params-file",
            "a.yaml", "--", "--params-file", "not-ros.yaml", "--ros-args", "--params-file",
            "b.yaml"]
    assert params_files(args) == ["a.yaml", "b.yaml"]
    assert params_files([*args, "--params-file"]) == ["a.yaml", "b.yaml"]  # no value
    kwargs = {"cli_args": ["--ros-args", "--params-file", "c.yaml"]}
    assert params_files(node_arguments(args, kwargs)) == ["a.yaml", "b.yaml", "c.yaml"]
    assert params_files(node_arguments(args, {**kwargs, "use_global_arguments": False})) \
        == ["c.yaml"]


# (top-level key of the params file, node namespace): the key applies to the node or not
NODE_KEYS = [("/**", ""), ("beam_comfort", ""), ("/beam_comfort", ""), ("/**/beam_comfort", ""),
             ("/ns/beam_comfort", "/ns"), ("/ns/*", "/ns"), ("/**", "/ns"),
             ("/**/beam_comfort", "/ns"), ("other_node", ""), ("/ns/beam_comfort", ""),
             ("/beam_comfort", "/ns"), ("/ns/*", ""), ("/*", "/ns"), ("/beam_comfort_2", "")]


@pytest.mark.parametrize(("key", "namespace"), NODE_KEYS)
def test_params_file_for_other_nodes_is_reported(ros_context, tmp_path: Path, capfd,
                                                 key: str, namespace: str) -> None:
    """rclpy takes a file's values or not; the node warns exactly when it does not, naming the
    file and the node names it holds."""
    path = tmp_path / "params.yaml"
    path.write_text(f"{key}:\n  ros__parameters:\n    car:\n      length_m: 20.0\n"
                    "helper:\n  ros__parameters:\n    rate: 1\n")
    kwargs = {"namespace": namespace} if namespace else {}
    capfd.readouterr()
    node = make_node(ros_context, cli_args=["--ros-args", "--params-file", str(path)], **kwargs)
    try:
        applied = node.settings.car.length_m == 20.0
        fqn = node.get_fully_qualified_name()
    finally:
        node.destroy_node()
    err = capfd.readouterr().err
    warned = f"params file {path} holds parameters for {key}, helper, none for this node " \
             f"({fqn})" in err
    assert applied != warned, (applied, err)
    assert applied == ((key, namespace) in NODE_KEYS[:8])
