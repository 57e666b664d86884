"""Settings table and validation (core/params.py)."""

from __future__ import annotations

import math

import pytest

from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.params import (
    CROSS_RULES,
    PARAMETERS,
    Settings,
    load_params_file,
    parse_assignment,
    settings_from_params_file,
)

SPEC_DEFAULTS = {
    "car.length_m": 13.0,
    "car.mass_kg": 13370.0,
    "suspension.bounce_frequency_hz": 1.3,
    "suspension.damping_ratio": 0.05,
    "structure.rigid": False,
    "structure.first_bending_frequency_hz": 8.0,
    "structure.storage_modulus_pa": 70.0e9,
    "structure.loss_factor": 0.01,
    "structure.flexible_modes": 6,
    "structure.damping_model": "complex",
    "track.a_v_m_rad": 6.0e-7,
    "track.omega_c_rad_m": 0.8246,
    "track.omega_r_rad_m": 0.0206,
    "comfort.positions_m": [0.0, 1.625, 3.25, 4.875, 6.5, 8.125, 9.75, 11.375, 13.0],
    "comfort.f_max_hz": 30.0,
    "comfort.n_mv_window_s": 300.0,
    "estimation.segment_s": 4.0,
    "estimation.overlap": 0.5,
    "estimation.window_s": 60.0,
    "estimation.band_hz": [1.0, 30.0],
    "estimation.min_speed_mps": 5.0,
    "speed.source": "topic",
    "speed.fixed_mps": 83.333,
    "car_body.positions_m": [],
    "car_body.validation_tolerance": 0.2,
    "car_body.use_identified": False,
    "publish_period_s": 1.0,
    "sections.length_m": 200.0,  # SPEC section 8.1
}


def test_defaults_are_the_spec_table() -> None:
    assert Settings().to_flat() == SPEC_DEFAULTS
    assert list(PARAMETERS) == list(SPEC_DEFAULTS)


def test_every_parameter_has_description_and_range() -> None:
    for spec in PARAMETERS.values():
        assert len(spec.description) > 10, spec.name
        if spec.kind in ("float", "int", "float_array"):
            assert spec.minimum is not None and spec.maximum is not None, spec.name
            assert spec.minimum < spec.maximum
        if spec.kind == "str":
            assert spec.default in spec.choices


def test_suspension_from_bounce_frequency() -> None:
    s = Settings()
    k = s.suspension.stiffness_n_m(s.car.mass_kg)
    c = s.suspension.damping_n_s_m(s.car.mass_kg)
    # Two springs carry the whole mass: sqrt(2k/m) is the bounce angular frequency.
    assert math.isclose(math.sqrt(2 * k / s.car.mass_kg) / (2 * math.pi), 1.3, rel_tol=1e-12)
    assert math.isclose(c, 0.05 * math.sqrt(2 * k * s.car.mass_kg), rel_tol=1e-12)


@pytest.mark.parametrize(
    ("name", "value", "fragment"),
    [
        ("car.mass_kg", -1.0, ">= 100"),
        ("structure.loss_factor", float("nan"), "finite"),
        ("structure.loss_factor", "abc", "number"),
        ("structure.flexible_modes", 2.5, "integer"),
        ("structure.rigid", "yes", "true or false"),
        ("structure.damping_model", "hysteretic", "one of"),
        ("comfort.positions_m", [0.0, 14.0], "outside the car"),
        ("comfort.positions_m", [], "between 1 and"),
        ("comfort.positions_m", [-1.0], ">= 0"),
        ("estimation.band_hz", [30.0, 1.0], "below high"),
        ("estimation.band_hz", [1.0], "between 2 and 2"),
        ("estimation.window_s", 2.0, "estimation.segment_s"),
        ("track.omega_r_rad_m", 0.9, "track.omega_c_rad_m"),
        ("speed.fixed_mps", 0.0, "> 0"),
        ("publish_period_s", float("inf"), "finite"),
        ("no.such_parameter", 1.0, "unknown parameter"),
    ],
)
def test_bad_values_name_parameter_and_value(name: str, value: object, fragment: str) -> None:
    with pytest.raises(ParameterError) as info:
        Settings().replace({name: value})
    message = str(info.value)
    assert fragment in message
    assert message.startswith(name) or info.value.name in message


def test_zero_modes_needs_rigid_car() -> None:
    with pytest.raises(ParameterError, match="structure.flexible_modes"):
        Settings().replace({"structure.flexible_modes": 0})
    rigid = Settings().replace({"structure.flexible_modes": 0, "structure.rigid": True})
    assert rigid.structure.bending_modes == 0


def test_replace_coerces_strings_and_keeps_the_rest() -> None:
    s = Settings().replace({"structure.loss_factor": "0.02", "estimation.band_hz": "[2, 20]",
                            "structure.rigid": "true", "structure.flexible_modes": "8"})
    assert s.structure.loss_factor == 0.02
    assert s.estimation.band_hz == (2.0, 20.0)
    assert s.structure.rigid is True and s.structure.flexible_modes == 8
    assert s.car == Settings().car
    assert s.changed_groups(Settings()) == {"structure", "estimation"}


def test_parse_assignment() -> None:
    assert parse_assignment("car.mass_kg = 20000") == ("car.mass_kg", "20000")
    with pytest.raises(ParameterError, match="NAME=VALUE"):
        parse_assignment("car.mass_kg")
    with pytest.raises(ParameterError, match="unknown"):
        parse_assignment("car.weight=1")


def test_params_file_forms(tmp_path) -> None:
    nested = tmp_path / "nested.yaml"
    nested.write_text("/**:\n  ros__parameters:\n    use_sim_time: true\n"
                      "    structure:\n      loss_factor: 0.05\n")
    assert load_params_file(nested) == {"use_sim_time": True, "structure.loss_factor": 0.05}
    assert settings_from_params_file(nested).structure.loss_factor == 0.05
    dotted = tmp_path / "dotted.yaml"
    dotted.write_text("/train/beam_comfort:\n  ros__parameters:\n    car.length_m: 12.0\n"
                      "other_node:\n  ros__parameters:\n    car.length_m: 99.0\n")
    assert settings_from_params_file(dotted).car.length_m == 12.0
    broken = tmp_path / "broken.yaml"
    broken.write_text("beam_comfort: [1, 2\n")
    with pytest.raises(ParameterError, match="cannot read params file"):
        load_params_file(broken)
    with pytest.raises(ParameterError, match="positions"):
        bad = tmp_path / "bad.yaml"
        bad.write_text("beam_comfort:\n  ros__parameters:\n    comfort:\n"
                       "      positions_m: [0.0, 20.0]\n")
        settings_from_params_file(bad)


def test_params_file_for_other_nodes_is_refused_naming_them(tmp_path) -> None:
    other = tmp_path / "other.yaml"
    other.write_text("comfort_node:\n  ros__parameters:\n    car.length_m: 20.0\n"
                     "/train/logger:\n  ros__parameters:\n    level: 3\n")
    with pytest.raises(ParameterError) as info:
        settings_from_params_file(other)
    text = str(info.value)
    assert "\n" not in text and str(other) in text
    assert "'comfort_node', '/train/logger'" in text and "none for 'beam_comfort'" in text
    assert "'/**:'" in text
    empty = tmp_path / "empty.yaml"
    empty.write_text("{}\n")
    with pytest.raises(ParameterError, match=r"other nodes \(none\)"):
        load_params_file(empty)
    # wildcards of one name and namespaced node names apply (any namespace offline)
    for key in ("/*", "/train/*", "/**/beam_comfort", "beam_comfort"):
        f = tmp_path / "k.yaml"
        f.write_text(f"{key}:\n  ros__parameters:\n    car.length_m: 14.0\n")
        assert settings_from_params_file(f).car.length_m == 14.0, key


def test_replay_and_node_cli_refuse_a_params_file_for_other_nodes(tmp_path, capsys) -> None:
    from beam_comfort_ros.cli.main import main

    other = tmp_path / "other.yaml"
    other.write_text("comfort_node:\n  ros__parameters:\n    car.length_m: 20.0\n")
    for argv in (["replay", str(tmp_path / "no_bag"), "--params", str(other), "--out",
                  str(tmp_path / "out")], ["node", "--params", str(other)]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "'comfort_node'" in err, err
    assert not (tmp_path / "out").exists()


def test_default_positions_follow_car_length_explicit_ones_do_not() -> None:
    s = Settings().replace({"car.length_m": 20.0})
    assert s.comfort.positions_m[-1] == 20.0 and len(s.comfort.positions_m) == 9
    explicit = Settings().replace({"comfort.positions_m": [0.0, 6.5]})
    assert explicit.replace({"car.length_m": 20.0}).comfort.positions_m == (0.0, 6.5)
    with pytest.raises(ParameterError, match="outside the car"):
        explicit.replace({"car.length_m": 5.0})


def test_positions_given_twice_and_empty_list_items_are_refused() -> None:
    """A position twice would be one column of sections.csv for two of the outputs; an
    empty item of a list is a typo, not a value."""
    with pytest.raises(ParameterError, match="position 3 m is given twice"):
        Settings().replace({"comfort.positions_m": "[3, 3, 3]"})
    with pytest.raises(ParameterError, match="car_body.positions_m.*given twice"):
        Settings().replace({"car_body.positions_m": [1.0, 6.5, 1.0]})
    for text in ("[1,,2]", "[1, 2,]", "[,1]"):
        with pytest.raises(ParameterError, match="empty item"):
            Settings().replace({"comfort.positions_m": text})
    assert Settings().replace({"car_body.positions_m": "[]"}).car_body.positions_m == ()
    assert Settings().replace({"car_body.positions_m": " [ ] "}).car_body.positions_m == ()


@pytest.mark.parametrize(("assignment", "shown", "expected"), [
    ("car.length_m=1_3", "'1_3'", "a number"),
    ("car.mass_kg=1_0000.5", "'1_0000.5'", "a number"),
    ("structure.flexible_modes=1_0", "'1_0'", "an integer"),
    ("comfort.positions_m=[1,2_5]", "'2_5'", "a number"),
    ("estimation.band_hz=[1, 3_0]", "'3_0'", "a number"),
])
def test_set_refuses_a_number_written_with_an_underscore(assignment: str, shown: str,
                                                         expected: str) -> None:
    """Python's float() and int() read 1_3 as 13; typed on a command line it is a typo."""
    name, value = parse_assignment(assignment)
    with pytest.raises(ParameterError) as info:
        Settings().replace({name: value})
    assert str(info.value) == f"{name}={shown}: must be {expected} written without '_'"


@pytest.mark.parametrize("command", [["replay", "no_bag", "--out", "unused"],
                                     ["study", "car.mass_kg", "1e4", "2e4", "1e4"]])
def test_replay_and_study_refuse_a_set_value_with_an_underscore(command: list[str], tmp_path,
                                                                capsys) -> None:
    from beam_comfort_ros.cli.main import main

    command = [str(tmp_path / c) if c in ("no_bag", "unused") else c for c in command]
    assert main([*command, "--set", "car.length_m=1_3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("error: car.length_m='1_3': must be a number written without '_'"), err
    assert "\n" not in err


def test_settings_say_which_parameters_they_do_not_use() -> None:
    assert Settings().unused() == []
    assert Settings().replace({"speed.source": "fixed", "speed.fixed_mps": 50.0}).unused() == []
    (note,) = Settings().replace({"speed.fixed_mps": 50.0}).unused()
    assert note.startswith("speed.fixed_mps=50 is not used: speed.source is 'topic'")
    rigid = Settings().replace({"structure.rigid": True})
    assert rigid.unused() == []
    (note,) = rigid.replace({"structure.first_bending_frequency_hz": 12.0,
                             "structure.loss_factor": 0.02}).unused()
    assert note == ("structure.first_bending_frequency_hz, structure.loss_factor not used: "
                    "structure.rigid is true (no bending modes)")
    (note,) = Settings().replace({"car_body.validation_tolerance": 0.1}).unused()
    assert note == ("car_body.validation_tolerance not used: car_body.positions_m is empty "
                    "(no car-body accelerometer is analysed)")
    assert Settings().replace({"car_body.validation_tolerance": 0.1,
                               "car_body.positions_m": [6.5]}).unused() == []


#: per cross rule, settings that break it (and the parameter the refusal names)
_BREAKING = {
    "comfort.positions_m": ({"comfort.positions_m": [0.0, 30.0]}, "comfort.positions_m"),
    "car_body.positions_m": ({"car_body.positions_m": [2.0, 2.0]}, "car_body.positions_m"),
    "car.length_m": ({"car.length_m": 10.0, "comfort.positions_m": [0.0, 12.0]},
                     "comfort.positions_m"),
    "estimation.window_s": ({"estimation.window_s": 5.9}, "estimation.window_s"),
    "estimation.band_hz": ({"estimation.band_hz": [20.0, 5.0]}, "estimation.band_hz"),
    "track.omega_r_rad_m": ({"track.omega_r_rad_m": 0.9, "track.omega_c_rad_m": 0.8},
                            "track.omega_r_rad_m"),
    "track.omega_c_rad_m": ({"track.omega_r_rad_m": 0.5, "track.omega_c_rad_m": 0.4},
                            "track.omega_r_rad_m"),
    "structure.flexible_modes": ({"structure.flexible_modes": 0, "structure.rigid": False},
                                 "structure.flexible_modes"),
}


@pytest.mark.parametrize("rule", sorted(CROSS_RULES))
def test_every_cross_rule_in_words_is_enforced(rule: str) -> None:
    """What ``ros2 param describe`` says of the rules between parameters is what the
    settings refuse; a rule added without a case here fails."""
    assert set(_BREAKING) == set(CROSS_RULES)
    values, named = _BREAKING[rule]
    with pytest.raises(ParameterError) as err:
        Settings().replace(values)
    assert err.value.name == named


@pytest.mark.parametrize("segment_s, overlap", [(4.0, 0.5), (2.0, 0.0), (8.0, 0.75)])
def test_window_rule_in_words_is_the_checked_bound(segment_s: float, overlap: float) -> None:
    """The formula of the words, segment_s x (1 + (1 - overlap) x 1), is the shortest
    window accepted."""
    assert "estimation.segment_s x (1 + (1 - estimation.overlap) x 1)" in \
        CROSS_RULES["estimation.window_s"]
    bound = segment_s * (1 + (1 - overlap) * 1)
    base = {"estimation.segment_s": segment_s, "estimation.overlap": overlap}
    assert Settings().replace({**base, "estimation.window_s": bound}).estimation.window_s \
        == bound
    with pytest.raises(ParameterError, match="estimation.window_s"):
        Settings().replace({**base, "estimation.window_s": bound * 0.99})
