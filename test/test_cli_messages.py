"""What the command line says: --version, unknown parameter names with suggestions, a
malformed params file in one line, help without reST markup, record's usage, play's missing
topics and start offsets out of the recording, and study's labels over the car length."""

from __future__ import annotations

import json
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

from beam_comfort_ros.cli.main import SUBCOMMANDS, build_parser, main, plain_text
from beam_comfort_ros.core.model import comfort_profile
from beam_comfort_ros.core.params import Settings, UnknownParameterError

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "ore_mid_300kmh"


def test_version(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == \
        f"beam-comfort (beam_comfort_ros) {version('beam_comfort_ros')}"


@pytest.mark.parametrize("command", [["replay", str(BAG), "--out", "unused"],
                                     ["study", "car.mass_kg", "1e4", "2e4", "1e4"]])
def test_unknown_parameter_suggests_the_closest(command, capsys) -> None:
    assert main([*command, "--set", "car.lenght_m=13"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("unknown parameter 'car.lenght_m'; "
                        "did you mean car.length_m or sections.length_m?")
    assert "\n" not in err and "=None" not in err


def test_unknown_parameter_far_from_all_names_lists_three(capsys) -> None:
    assert main(["replay", str(BAG), "--out", "unused", "--set", "foo.bar=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown parameter 'foo.bar'; closest names: " in err
    named = err.split("closest names: ")[1].split(" (")[0].split(", ")
    assert len(named) == 3
    assert "car.mass_kg, suspension" not in err  # not the whole list


def test_unknown_study_parameter_suggests_numeric_ones(capsys) -> None:
    assert main(["study", "structure.loss_factr", "0.01", "0.02", "0.01"]) == 2
    assert "did you mean structure.loss_factor?" in capsys.readouterr().err
    exc = UnknownParameterError("speed.sourc", ["speed.fixed_mps"])
    assert exc.suggestions == ("speed.fixed_mps",)


def test_malformed_params_file_is_one_line_with_line_and_column(tmp_path: Path,
                                                                capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("beam_comfort:\n  ros__parameters:\n    car.length_m: [1, 2\n"
                   "    car.mass_kg: 3\n")
    assert main(["replay", str(BAG), "--out", str(tmp_path / "o"), "--params", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert str(bad) in err and "line 4, column 16" in err and "line 3, column 19" in err
    assert "<unicode string>" not in err


def test_plain_text_of_rest() -> None:
    assert plain_text("``beam-comfort play BAG``: like ``ros2 bag play``") == \
        "beam-comfort play BAG: like ros2 bag play"
    assert plain_text(":class:`~beam_comfort_ros.core.pipeline.ComfortPipeline`") == \
        "ComfortPipeline"
    assert plain_text(":func:`the reader <beam_comfort_ros.bag.reader>`") == "the reader"
    assert plain_text(":data:`GRACE_S`") == "GRACE_S"


def test_help_has_no_rest_markup() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in SUBCOMMANDS:
        text = sub.choices[name].format_help()
        assert "``" not in text and ":class:" not in text and ":func:" not in text, name


def test_record_usage_names_only_out(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["record"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "the following arguments are required: OUT" in err and "TOPIC" not in \
        err.splitlines()[-1]
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert "default: every topic the graph shows" in " ".join(
        sub.choices["record"].format_help().split())


@pytest.mark.parametrize("argv", [
    ["out", "--quiet", "/a", "/b"],
    ["out", "/a", "/b", "--quiet"],
    ["--quiet", "out", "/a", "--duration", "2", "/b"],
    ["out", "/a", "--discovery-period=0.5", "--quiet", "/b"],
])
def test_record_takes_its_options_anywhere_among_the_topics(argv: list[str],
                                                            monkeypatch) -> None:
    from beam_comfort_ros.cli import record

    seen = []
    monkeypatch.setattr(record, "run", lambda args: seen.append(args) or 0)  # no DDS
    assert main(["record", *argv]) == 0
    (args,) = seen
    assert (args.command, args.out, args.topics, args.quiet) == ("record", "out", ["/a", "/b"],
                                                                 True)


def test_play_missing_topics_exit_1_listing_the_bag(capsys) -> None:
    assert main(["play", str(BAG), "--topics", "/nope", "/speed", "/also_nope",
                 "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "no topic /also_nope, /nope in the recording" in err
    assert "(topics: /journal_box/front/imu, /journal_box/rear/imu, /speed)" in err


def _no_dds(*_args, **_kwargs):
    raise AssertionError("play opened a DDS session")


@pytest.mark.parametrize("bag", [BAG, BAG / "metadata.yaml"])
@pytest.mark.parametrize("offset", ["1000", "89.998001"])
def test_play_start_offset_past_the_end_is_exit_2_naming_the_duration(
        bag: Path, offset: str, capsys, monkeypatch) -> None:
    """The bundled bag lasts 89.998 s: an offset past it is refused before anything is
    published (no DDS session, no warning about subscribers), naming the offset and the
    duration; the bag's metadata.yaml given as the bag is the bag."""
    monkeypatch.setattr("beam_comfort_ros.ros.session.tool_session", _no_dds)
    assert main(["play", str(bag), "--start-offset", offset, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"beam-comfort play: error: --start-offset={float(offset)!r}: past the end "
                   f"of {bag}, which lasts 89.998 s (give an offset from 0 to 89.998)")


@pytest.mark.parametrize("offset", ["-1", "-0.001", "nan", "inf"])
def test_play_negative_or_non_finite_offset_is_exit_2(offset: str, capsys,
                                                      monkeypatch) -> None:
    monkeypatch.setattr("beam_comfort_ros.ros.session.tool_session", _no_dds)
    assert main(["play", str(BAG), "--start-offset", offset, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"beam-comfort play: error: --start-offset={float(offset)!r}: must be a "
                   "number of seconds >= 0")


@pytest.mark.parametrize("offset", [0.0, 45.0, 89.998])
def test_play_start_offset_up_to_the_duration_is_accepted(offset: float) -> None:
    """0 to the duration itself (which plays the messages of the last instant: checked over
    DDS in test_play_record)."""
    import argparse

    from beam_comfort_ros.cli.play import Player

    Player(argparse.Namespace(bag=str(BAG), topics=None, start_offset=offset),
           {}).check_start_offset()


def test_seconds_text() -> None:
    from beam_comfort_ros.cli.play import seconds_text

    assert seconds_text(89_998_000_000) == "89.998"
    assert seconds_text(2_000_000_000) == "2"
    assert seconds_text(3_600_123_456_789) == "3600.123457"


def test_study_over_car_length_labels_relative_positions(tmp_path: Path, capsys) -> None:
    out = tmp_path / "l.json"
    assert main(["study", "car.length_m", "10", "26", "8", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "x/l=0.5" in table and "x=13m" not in table
    assert "positions follow car.length_m" in table
    doc = json.loads(out.read_text())
    assert doc["values"] == [10.0, 18.0, 26.0] and doc["positions_follow_length"] is True
    assert doc["positions_relative"] == [i / 8 for i in range(9)]
    for length, positions, row in zip(doc["values"], doc["positions_m"],
                                      doc["comfort_index"], strict=True):
        assert positions == pytest.approx([length * i / 8 for i in range(9)])
        direct = comfort_profile(Settings().replace({"car.length_m": length}))
        assert list(direct.positions_m) == pytest.approx(positions)
        np.testing.assert_allclose(row, direct.comfort_index, rtol=1e-12)


def test_study_over_car_length_takes_positions_up_to_the_longest(tmp_path: Path,
                                                                 capsys) -> None:
    out = tmp_path / "l.json"
    assert main(["study", "car.length_m", "10", "26", "8", "--positions", "0,6.5,20",
                 "--json", str(out)]) == 0
    captured = capsys.readouterr()
    assert "n/a" in captured.out and "no c_I" in captured.err
    doc = json.loads(out.read_text())
    assert doc["positions_m"] == [0.0, 6.5, 20.0] and "positions_follow_length" not in doc
    assert doc["comfort_index"][0][2] is None and doc["comfort_index"][1][2] is None
    for length, row in zip(doc["values"], doc["comfort_index"], strict=True):
        inside = [x for x in (0.0, 6.5, 20.0) if x <= length]
        direct = comfort_profile(Settings().replace({"car.length_m": length,
                                                     "comfort.positions_m": inside}))
        np.testing.assert_allclose(row[:len(inside)], direct.comfort_index, rtol=1e-12)
    # beyond the longest car: refused
    assert main(["study", "car.length_m", "10", "26", "8", "--positions", "0,27"]) == 2
    assert "27" in capsys.readouterr().err


def test_an_assignment_without_equals_names_the_option(tmp_path, capsys) -> None:
    from beam_comfort_ros.cli.main import main

    bag = tmp_path / "nowhere"
    assert main(["replay", str(bag), "--out", str(tmp_path / "o"), "--set",
                 "car.length_m"]) == 2
    assert "--set='car.length_m': expected NAME=VALUE" in capsys.readouterr().err
    assert main(["campaign", str(tmp_path), "--out", str(tmp_path / "o"), "--grid",
                 "car.length_m"]) == 2
    assert "--grid='car.length_m': expected NAME=VALUE" in capsys.readouterr().err
