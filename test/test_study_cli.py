"""``beam-comfort study`` through the command-line entry point."""

from __future__ import annotations

import json

import numpy as np
import pytest

from beam_comfort_ros.cli.main import main
from beam_comfort_ros.cli.study import enters_prediction, numeric_parameters
from beam_comfort_ros.core.model import comfort_profile
from beam_comfort_ros.core.params import PARAMETERS, Settings


def test_f3_sweep_json_matches_model(tmp_path, capsys):
    out = tmp_path / "sweep.json"
    png = tmp_path / "sweep.png"
    rc = main(["study", "structure.first_bending_frequency_hz", "8", "9", "0.5",
               "--positions", "0,6.5", "--set", "structure.loss_factor=0.02",
               "--json", str(out), "--plot", str(png)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert set(doc) == {"parameter", "values", "positions_m", "comfort_index", "settings"}
    assert doc["parameter"] == "structure.first_bending_frequency_hz"
    assert doc["values"] == [8.0, 8.5, 9.0]
    assert doc["positions_m"] == [0.0, 6.5]
    assert np.shape(doc["comfort_index"]) == (3, 2)
    assert set(doc["settings"]) == set(PARAMETERS)
    assert doc["settings"]["structure.loss_factor"] == 0.02
    base = Settings().replace({"structure.loss_factor": 0.02, "comfort.positions_m": [0, 6.5]})
    for value, row in zip(doc["values"], doc["comfort_index"], strict=True):
        direct = comfort_profile(base.replace({"structure.first_bending_frequency_hz": value}))
        np.testing.assert_allclose(row, direct.comfort_index, rtol=1e-12)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = capsys.readouterr().out
    assert "x=6.5m" in table and len(table.strip().splitlines()) == 2 + 3


def test_speed_and_track_sweeps(tmp_path):
    out = tmp_path / "v.json"
    assert main(["study", "speed.fixed_mps", "50", "80", "10", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["values"] == [50.0, 60.0, 70.0, 80.0]
    assert len(doc["positions_m"]) == 9
    for v, row in zip(doc["values"], doc["comfort_index"], strict=True):
        np.testing.assert_allclose(row, comfort_profile(Settings(), speed_mps=v).comfort_index,
                                   rtol=1e-12)
    out2 = tmp_path / "a.json"
    assert main(["study", "track.a_v_m_rad", "1e-7", "4e-7", "3e-7", "--json", str(out2)]) == 0
    rows = np.array(json.loads(out2.read_text())["comfort_index"])
    np.testing.assert_allclose(rows[1], 2 * rows[0], rtol=1e-9)  # c_I ~ sqrt(A_v)


def test_integer_parameter_sweep(tmp_path):
    out = tmp_path / "n.json"
    assert main(["study", "structure.flexible_modes", "2", "6", "2", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["values"] == [2, 4, 6]


@pytest.mark.parametrize("damping_model", ["complex", "viscous"])
def test_which_parameters_enter_the_prediction(damping_model: str) -> None:
    """``enters_prediction`` says for every numeric parameter whether c_I moves with it."""
    base = Settings().replace({"structure.damping_model": damping_model})
    for name in numeric_parameters():
        value = base.to_flat()[name]
        if name == "estimation.window_s":
            changed = value * 2
        elif PARAMETERS[name].kind == "int":
            changed = value + 1
        else:
            changed = value * (0.8 if name.endswith("overlap") else 1.1)
        moved = comfort_profile(base.replace({name: changed})).comfort_index
        differs = not np.array_equal(moved, comfort_profile(base).comfort_index)
        assert differs == enters_prediction(name), name


def test_sweep_of_an_estimation_parameter_says_so(tmp_path, capsys):
    out = tmp_path / "w.json"
    assert main(["study", "estimation.window_s", "30", "90", "30", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert "note: estimation.window_s does not change the predicted c_I" in err
    assert "online estimation" in err
    rows = np.array(json.loads(out.read_text())["comfort_index"])
    assert np.all(rows == rows[0])
    assert main(["study", "structure.storage_modulus_pa", "5e10", "9e10", "2e10"]) == 0
    assert "E_r cancels" in capsys.readouterr().err
    assert main(["study", "car.mass_kg", "30000", "40000", "10000"]) == 0
    assert "note:" not in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["study", "no.such_parameter", "0", "1", "1"],
    ["study", "structure.damping_model", "0", "1", "1"],
    ["study", "structure.rigid", "0", "1", "1"],
    ["study", "car.mass_kg", "-10", "10", "10"],
    ["study", "car.mass_kg", "1000", "2000", "0"],
    ["study", "car.mass_kg", "1000", "2000", "500", "--set", "structure.loss_factor=abc"],
    ["study", "car.mass_kg", "1000", "2000", "500", "--positions", "0,20"],
])
def test_bad_requests_exit_2_with_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("beam-comfort study: error:")
    assert len(err.splitlines()) == 1


def test_figures_subset_png_and_json(tmp_path):
    out = tmp_path / "figs"
    assert main(["figures", "--out", str(out), "--only", "2,4,5"]) == 0
    for n in (2, 4, 5):
        assert (out / f"figure-{n:02d}.png").read_bytes()[:4] == b"\x89PNG"
    fig4 = json.loads((out / "figure-04.json").read_text())
    f = np.array(fig4["x"])
    by_x = {s["position_m"]: np.array(s["values"]) for s in fig4["series"]}
    assert sorted(by_x) == [0.0, 3.25, 4.875, 6.5]
    np.testing.assert_allclose(by_x[0.0], 1.0, atol=1e-5)
    closed = np.abs(0.5 + 0.5 * np.exp(-2j * np.pi * f * 13.0 / (300 / 3.6)))
    np.testing.assert_allclose(by_x[6.5], closed, atol=1e-5)
    fig5 = json.loads((out / "figure-05.json").read_text())
    assert fig5["parameters"]["structure.rigid"] is True
    assert fig5["x"][0] == 0.5 and fig5["x"][-1] == 2.0
    assert max(s["values"][0] for s in fig5["series"]) < 0.5
    assert main(["figures", "--out", str(out), "--only", "1"]) == 2


def test_demo_table_function(capsys):
    from beam_comfort_ros.cli.demo import format_profile_table, run_model_demo

    assert run_model_demo(None) == 0
    text = capsys.readouterr().out
    direct = comfort_profile(Settings().replace({"speed.fixed_mps": 300 / 3.6}))
    assert f"{direct.comfort_index[0]:8.3f} very uncomfortable" in text
    assert "medium" in text and "N_MV" in text
    table = format_profile_table([0.0, 6.5], [1.2, 3.0], extra={"measured": [1.1, 2.9]})
    lines = table.splitlines()
    assert "very comfortable" in lines[2] and "medium" in lines[3]
    assert "1.100" in lines[2]


def _plotted_lines(monkeypatch, tmp_path, argv: list[str]) -> list:
    """The lines of the figure ``beam-comfort study ARGV --plot`` saves."""
    from matplotlib.figure import Figure

    saved: list[Figure] = []
    real = Figure.savefig

    def record(self: Figure, *args, **kwargs) -> None:
        saved.append(self)
        real(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    png = tmp_path / "plot.png"
    assert main([*argv, "--plot", str(png)]) == 0
    assert len(saved) == 1 and png.stat().st_size > 0
    return saved[0].axes[0].get_lines()


@pytest.mark.parametrize("argv", [
    ["study", "structure.first_bending_frequency_hz", "8", "8", "1"],
    ["study", "car.length_m", "5", "15", "5", "--positions", "0,6,12"],
    ["study", "speed.fixed_mps", "40", "80", "10", "--positions", "0,6.5"],
])
def test_every_finite_value_of_the_plot_is_visible(monkeypatch, tmp_path, argv):
    """A finite c_I is drawn: on a segment to a finite neighbour, or as a marker (a one-value
    sweep; x = 12 m is inside only the 15 m car); a curve with none has no marker."""
    lines = _plotted_lines(monkeypatch, tmp_path, argv)
    positions = argv[argv.index("--positions") + 1].split(",") if "--positions" in argv \
        else [None] * 9
    assert len(lines) == len(positions)
    for line in lines:
        y = np.asarray(line.get_ydata(), dtype=float)
        finite = np.isfinite(y)
        assert finite.any(), line.get_label()
        marked = set(line.get_markevery() or []) if line.get_marker() not in ("", "None") \
            else set()
        for i in np.flatnonzero(finite):
            joined = (i > 0 and finite[i - 1]) or (i + 1 < len(y) and finite[i + 1])
            assert joined or i in marked, (line.get_label(), i, y)
        if finite.all() and len(y) > 1:
            assert not marked, line.get_label()


@pytest.mark.parametrize("option, name, why", [
    ("--plot", "out.txt", "format 'txt' is not supported; extensions: "),
    ("--plot", "out.pgf", "format 'pgf' is not supported"),
    ("--plot", "existing", "is a directory"),
    ("--json", "existing", "is a directory"),
    ("--json", "afile/x.json", "afile is not a directory"),
    ("--plot", "afile/x.png", "afile is not a directory"),
])
def test_bad_output_files_are_refused_before_computing(monkeypatch, tmp_path, capsys, option,
                                                       name, why):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "existing").mkdir()
    (tmp_path / "afile").write_text("")

    def no_sweep(*args, **kwargs):
        raise AssertionError("computed before the output was checked")

    monkeypatch.setattr("beam_comfort_ros.cli.study.run_study", no_sweep)
    assert main(["study", "speed.fixed_mps", "50", "60", "10", option, name]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith(f"beam-comfort study: error: {option}={name!r}: "), err
    assert why in err and len(err.splitlines()) == 1, err
    assert captured.out == ""


def test_plot_without_extension_is_a_png_and_says_so(monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["study", "speed.fixed_mps", "50", "60", "10", "--plot", "sweep"]) == 0
    assert capsys.readouterr().err.strip().splitlines()[-1] == "wrote sweep.png"
    assert (tmp_path / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (tmp_path / "sweep").exists()
    assert main(["study", "speed.fixed_mps", "50", "60", "10", "--plot", "sweep.SVG"]) == 0
    assert capsys.readouterr().err.strip().splitlines()[-1] == "wrote sweep.SVG"
    assert b"<svg" in (tmp_path / "sweep.SVG").read_bytes()[:400]


@pytest.mark.parametrize("argv, why", [
    (["--out", "afile"], "--out='afile': is not a directory"),
    (["--out", "afile/figs"], "--out='afile/figs': afile is not a directory"),
    (["--out", "figs", "--only", "2,2"], "--only='2,2': figure 2 is given twice"),
])
def test_figures_refuse_a_file_as_out_and_a_figure_twice(monkeypatch, tmp_path, capsys, argv,
                                                         why):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("")

    def no_figure(*args, **kwargs):
        raise AssertionError("computed before the arguments were checked")

    monkeypatch.setattr("beam_comfort_ros.cli.figures.write_figures", no_figure)
    assert main(["figures", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"beam-comfort figures: error: {why}", err
    assert (tmp_path / "afile").read_text() == ""
