"""The replay report without a browser: elapsed time and distance, settings changes, the
printed results, the spectrum in summary.json, a self-contained page, the baseline and the
car-body section."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest

from beam_comfort_ros.cli import report
from beam_comfort_ros.cli.main import main
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.track_spectrum import ore_shape


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """A synthetic recording replayed twice: as it is, and as a what-if against it."""
    tmp = tmp_path_factory.mktemp("report")
    assert main(["synth", str(tmp / "bag"), "--seconds", "30", "--rate-hz", "200",
                 "--seed", "4", "--speed-mps", "50"]) == 0
    sets = ["--set", "estimation.window_s=12", "--set", "estimation.segment_s=2"]
    assert main(["replay", str(tmp / "bag"), "--out", str(tmp / "base"), *sets]) == 0
    assert main(["replay", str(tmp / "bag"), "--out", str(tmp / "whatif"), *sets,
                 "--set", "structure.loss_factor=0.05", "--baseline", str(tmp / "base")]) == 0
    return {"bag": tmp / "bag", "base": tmp / "base", "whatif": tmp / "whatif"}


def _summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


def test_elapsed_and_distance_at_constant_speed(runs) -> None:
    s = _summary(runs["base"])
    t = report.elapsed_s(s)
    # the synthetic recording starts at its first journal-box sample
    assert s["bag"]["first_stamp_s"] == pytest.approx(s["bag"]["start_time_ns"] / 1e9)
    assert t[0] == pytest.approx(s["timeline"][0]["stamp_s"] - s["bag"]["first_stamp_s"])
    assert all(b > a for a, b in zip(t, t[1:], strict=False))
    d = report.distances_m(s)
    v = [e["speed_mps"] for e in s["timeline"]]
    assert np.allclose(v, 50.0, rtol=1e-3)
    np.testing.assert_allclose(d, np.asarray(t) * 50.0, rtol=1e-3)  # d = v t


def test_distance_prefers_distance_m_when_every_entry_has_it(runs) -> None:
    s = copy.deepcopy(_summary(runs["base"]))
    for i, e in enumerate(s["timeline"]):
        e["distance_m"] = 1000.0 + i
    assert report.distances_m(s) == [1000.0 + i for i in range(len(s["timeline"]))]
    s["timeline"][0].pop("distance_m")
    assert report.distances_m(s)[0] != 1000.0  # not all: integrated


def test_distance_holds_a_missing_speed() -> None:
    s = {"bag": {"first_stamp_s": 0.0},
         "timeline": [{"stamp_s": 2.0, "speed_mps": 10.0}, {"stamp_s": 3.0, "speed_mps": None},
                      {"stamp_s": 4.0, "speed_mps": 20.0}]}
    assert report.distances_m(s) == [20.0, 30.0, 45.0]


def test_changed_settings() -> None:
    flat = Settings().replace({"structure.loss_factor": 0.05, "car.length_m": 20}).to_flat()
    changes = report.changed_settings(flat)
    # positions that followed the length are not a change of their own
    assert [c[0] for c in changes] == ["car.length_m", "structure.loss_factor"]
    assert report.changes_text(changes) == \
        "car.length_m=20 (default 13), structure.loss_factor=0.05 (default 0.01)"
    assert report.changed_settings(Settings().to_flat()) == []


def test_spectrum_in_summary_is_the_last_window_and_its_ore_fit(runs) -> None:
    s = _summary(runs["base"])
    spec = s["spectrum"]
    assert spec["stamp_s"] == s["final"]["stamp_s"]
    assert spec["a_v_m_rad"] == s["final"]["a_v_m_rad"]
    om = np.asarray(spec["omega_rad_m"])
    assert om.size > 10 and np.all(np.diff(om) > 0)
    np.testing.assert_allclose(spec["ore_fit_m2_per_rad_m"], spec["a_v_m_rad"] * ore_shape(
        om, spec["omega_c_rad_m"], spec["omega_r_rad_m"]), rtol=1e-12)
    meas = np.asarray(spec["measured_m2_per_rad_m"])
    assert meas.shape == om.shape and np.all(meas > 0)


def test_replay_prints_the_results(runs, capsys) -> None:
    out = runs["base"].parent / "printed"
    assert main(["replay", str(runs["bag"]), "--out", str(out), "--no-plots",
                 "--set", "estimation.window_s=12", "--set", "estimation.segment_s=2"]) == 0
    text = capsys.readouterr().out
    s = _summary(out)
    lines = text.splitlines()
    assert "messages/s" in lines[0] and lines[1].startswith("results at the last output")
    lo, hi = s["final"]["a_v_ci95"]
    assert f"A_v       {s['final']['a_v_m_rad']:.4g} m rad   95 % interval " \
           f"[{lo:.4g}, {hi:.4g}]" in text
    for x, ci, cm in zip(s["positions_m"], s["final"]["comfort_index"],
                         s["final"]["comfort_index_ore_fit"], strict=True):
        row = next(ln for ln in lines if ln.strip().startswith(f"{x:.3f} "))
        assert f"{ci:.3f}" in row and report.comfort_label(ci) in row
        assert f"{cm:.3f}" in row
    # with sigma_D1 in final (the headline-spectrum work adds it), it is printed too
    s["final"]["sigma_d1_mm"], s["final"]["sigma_d1_ci95"] = 0.912, [0.85, 0.99]
    assert "sigma_D1  0.912 mm       95 % interval [0.850, 0.990]" in report.results_text(s)


def test_page_is_self_contained(runs) -> None:
    page = (runs["whatif"] / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>")
    assert "<script" not in page and "<link" not in page
    assert not re.search(r"(src|href)=\"(?!data:)", page)  # nothing fetched
    assert "http://" not in page and "https://" not in page
    assert page.count('<img alt="') == 4  # profile, heat map, spectrum, A_v
    assert page.count("data:image/png;base64,") == 4


def test_whatif_page_names_its_change_and_its_baseline(runs) -> None:
    page = (runs["whatif"] / "report.html").read_text()
    assert "structure.loss_factor=0.05 (default 0.01)" in page
    assert "structure.loss_factor=0.05 (baseline 0.01)" in page
    assert str(runs["base"]) in page
    base = _summary(runs["base"])
    for ci in base["final"]["comfort_index"]:
        assert f"{ci:.3f}" in page
    assert "(another recording" not in page


def _comfort_rows(page: str) -> list[list[str]]:
    table = page[page.index('<table id="comfort">'):]
    table = table[:table.index("</table>")]
    return [[re.sub(r"<[^>]+>", "", c) for c in re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", r)]
            for r in re.findall(r"<tr>(.*?)</tr>", table)][1:]


def test_baseline_positions_are_matched_by_x(runs) -> None:
    """A what-if at other positions than its baseline showed n/a at every position, the
    shared ones too: the baseline's c_I is now shown where it has that x (to 1e-9 m), and
    n/a with a footnote where it does not."""
    base = _summary(runs["base"])
    what = copy.deepcopy(base)
    # 6.5 m a rounding away from the baseline's, 5 m not among them, 0 m first
    what["positions_m"] = [6.5 + 1e-12, 5.0, 0.0]
    what["final"]["comfort_index"] = [3.0, 2.0, 1.0]
    what["final"]["comfort_index_ore_fit"] = [3.0, 2.0, 1.0]
    page = report.render_report(what, runs["whatif"], base, runs["base"], figures=False)
    rows = _comfort_rows(page)
    bx = base["positions_m"]
    bci = base["final"]["comfort_index"]
    at65, at0 = bci[bx.index(6.5)], bci[bx.index(0.0)]
    assert rows[0][0] == "6.500" and rows[0][-3] == f"{at65:.3f}"
    assert rows[0][-2] == report.comfort_label(at65)
    assert rows[0][-1] == f"{3.0 - at65:+.3f}"
    assert rows[2][-3:] == [f"{at0:.3f}", report.comfort_label(at0), f"{1.0 - at0:+.3f}"]
    assert rows[1][-3:] == ["n/a*", "n/a", "n/a"]
    assert 'id="baseline-positions"' in page and "no position at x = 5 m" in page
    # the same positions: no footnote
    same = report.render_report(base, runs["base"], base, runs["base"], figures=False)
    assert 'id="baseline-positions"' not in same and "n/a" not in "".join(
        c for r in _comfort_rows(same) for c in r)


def test_a_baseline_without_output_is_said_in_a_sentence(runs) -> None:
    base = copy.deepcopy(_summary(runs["base"]))
    n = len(base["positions_m"])
    base["final"].update({"stamp_s": None, "a_v_m_rad": None, "comfort_index": [None] * n,
                          "comfort_index_ore_fit": [None] * n})
    base["timeline"] = []
    page = report.render_report(_summary(runs["whatif"]), runs["whatif"], base, runs["base"],
                                figures=False)
    assert 'id="baseline-none"' in page and "The baseline run has no output" in page
    assert 'id="baseline-positions"' not in page
    assert all(r[-3:] == ["n/a", "n/a", "n/a"] for r in _comfort_rows(page))


def test_baseline_must_be_a_replay(runs, tmp_path: Path, capsys) -> None:
    rc = main(["replay", str(runs["bag"]), "--out", str(tmp_path / "o"), "--baseline",
               str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--baseline" in err and "summary.json" in err and "\n" not in err
    assert not (tmp_path / "o").exists()  # refused before any work


def test_baseline_may_be_given_as_its_summary_json(runs, tmp_path: Path) -> None:
    """``--baseline RUN/summary.json`` is the run RUN: the same page as ``--baseline RUN``."""
    sets = ["--set", "estimation.window_s=12", "--set", "estimation.segment_s=2",
            "--set", "structure.loss_factor=0.05", "--no-plots"]
    for name, base in (("dir", runs["base"]), ("file", runs["base"] / "summary.json")):
        assert main(["replay", str(runs["bag"]), "--out", str(tmp_path / name), *sets,
                     "--baseline", str(base)]) == 0
    pages = [(tmp_path / n / "report.html").read_text().replace(str(tmp_path / n), "")
             for n in ("dir", "file")]
    assert "structure.loss_factor=0.05 (baseline 0.01)" in pages[1]
    assert pages[0] == pages[1]


def test_car_body_section_renders_with_measured_comfort(runs, tmp_path: Path) -> None:
    s = _summary(runs["base"])
    page = report.render_report(s, runs["base"])
    assert 'id="car-body-none"' in page
    s["parameters"]["car_body.positions_m"] = [1.0, 6.5]
    s["final"]["comfort_index_measured"] = [2.1, 1.7]
    s["final"]["n_mv_vertical_measured"] = [2.4, 1.9]
    s["final"]["n_mv_vertical_predicted"] = [2.5, 2.0]
    s["final"]["comfort_index_predicted_car_body"] = [2.31, 1.53]
    s["final"]["validation_ratio"] = [1.1, 0.9]
    page = report.render_report(s, runs["base"])
    assert 'id="car-body"' in page and 'id="fig-car-body"' in page
    table = page[page.index('<table id="car-body">'):]
    table = table[:table.index("</table>")]
    assert 'data-key="final.comfort_index_measured.1" data-value="1.7"' in table
    # the prediction shown is the one the validation compared, not the profile at x
    assert 'data-key="final.comfort_index_predicted_car_body.0" data-value="2.31"' in table
    assert 'data-key="final.validation_ratio.1" data-value="0.9"' in table
    assert ">1.530<" in table and ">0.900<" in table
    profile = np.interp(6.5, s["positions_m"], s["final"]["comfort_index"])
    assert f">{profile:.3f}<" not in table


def test_no_output_run_still_gets_a_page(tmp_path: Path) -> None:
    assert main(["synth", str(tmp_path / "bag"), "--seconds", "5", "--rate-hz", "200"]) == 0
    assert main(["replay", str(tmp_path / "bag"), "--out", str(tmp_path / "o")]) == 1
    page = (tmp_path / "o" / "report.html").read_text()
    assert "No output" in page and "3 Welch segments" in page


def test_figures_state_their_fixed_settings() -> None:
    from beam_comfort_ros.cli.figures import FIGURES, fixed_settings_line

    line = fixed_settings_line(FIGURES[13]().parameters)  # swept: the speed
    assert line.startswith("fixed: A_v = 0.6 µm rad, l = 13 m") and ", v = " not in line
    assert "η = 0.01" in line and "complex damping" in line
    rigid = fixed_settings_line(FIGURES[5]().parameters)  # rigid car, f_b swept
    assert "rigid body" in rigid and "f_b" not in rigid and "v = 300 km/h" in rigid


def test_replay_figure_subtitle_names_a_whatif_change(runs) -> None:
    s = _summary(runs["whatif"])
    sub = report._subtitle(s)
    assert "f3 = 8 Hz, η = 0.05 (complex)" in sub
    assert "changed from the defaults: " in sub
    assert "structure.loss_factor=0.05 (default 0.01)" in " ".join(sub.split())
    assert "loss_factor" not in report._subtitle(_summary(runs["base"]))


def test_with_gaps_breaks_the_series_where_the_outputs_pause() -> None:
    t = np.array([1.0, 2.0, 3.0, 4.0, 10.0, 11.0, 12.0, 14.0])
    rows = np.arange(16.0).reshape(8, 2)
    tg, (rg,), spans = report.with_gaps(t, rows)
    # 6 s between 4 and 10 (median spacing 1 s): NaN rows one spacing inside each end,
    # and the pause between the outputs' half spacings; 2 s (14 - 12) is a pause as well
    assert spans == [(4.5, 9.5), (12.5, 13.5)]
    np.testing.assert_array_equal(tg, [1, 2, 3, 4, 5, 9, 10, 11, 12, 13, 14])
    assert np.isnan(rg[[4, 5, 9]]).all() and np.isfinite(np.delete(rg, [4, 5, 9], 0)).all()
    np.testing.assert_array_equal(rg[~np.isnan(rg[:, 0])], rows)  # nothing else moved
    # even spacing, or fewer than three outputs: nothing to break
    for even in (np.arange(5.0), np.array([0.0, 7.0])):
        tg, (rg,), spans = report.with_gaps(even, even)
        assert spans == [] and np.array_equal(tg, even) and np.array_equal(rg, even)


def _timeline_summary(stamps: list[float], speed_mps: float) -> dict:
    """A summary with A_v outputs at ``stamps`` (s after the recording's start at 100 s) at a
    constant speed: distance = speed x time."""
    return {"bag": {"first_stamp_s": 100.0}, "parameters": Settings().to_flat(),
            "timeline": [{"stamp_s": 100.0 + t, "a_v_m_rad": 6e-7,
                          "a_v_ci95": [5e-7, 7e-7], "speed_mps": speed_mps,
                          "distance_m": speed_mps * t} for t in stamps]}


def test_a_v_figure_breaks_its_line_at_a_pause_and_shows_one_output() -> None:
    fig = report.figure_a_v(_timeline_summary([6, 7, 8, 9, 20, 21, 22], 50.0))
    ax = fig.axes[0]
    line = next(ln for ln in ax.get_lines() if ln.get_label() == "A_v estimate")
    x, y = line.get_xdata(), line.get_ydata()
    assert np.isnan(y).sum() == 2 and not np.any(np.isfinite(y) & (x > 9) & (x < 20))
    assert any(p.get_label().startswith("no output") for p in ax.patches)
    one = report.figure_a_v(_timeline_summary([6.0], 50.0)).axes[0]
    marks = [ln for ln in one.get_lines() if ln.get_marker() == "o"]
    assert marks and np.allclose(marks[0].get_ydata(), 0.6)  # the point, µm rad


def test_km_axis_ticks_stand_at_their_distance_beyond_the_outputs() -> None:
    """At 50 m/s from the start of the recording, the km tick k stands at k / 0.05 s, also
    before the first output (6 s) and after the last: not on the first or last output."""
    fig = report.figure_a_v(_timeline_summary([6, 7, 8, 9, 10, 11, 12], 50.0))
    ax = fig.axes[0]
    ax.set_xlim(0, 20)
    sec = ax.child_axes[0]
    fig.canvas.draw()
    to_px = ax.transData.transform
    placed = [(float(label.get_text().replace("−", "-")), label.get_window_extent())
              for label in sec.get_xticklabels() if label.get_text()]
    assert len(placed) >= 4
    for km, box in placed:
        want_px = to_px((km / 0.05, 0.0))[0]
        assert abs((box.x0 + box.x1) / 2 - want_px) < 1.5, (km, box, want_px)
    lefts = [box.x0 for _, box in placed]
    assert lefts == sorted(lefts) and all(
        a.x1 < b.x0 for (_, a), (_, b) in zip(placed[:-1], placed[1:], strict=True))


def test_validation_times_count_from_the_start_of_the_recording() -> None:
    from types import SimpleNamespace

    from beam_comfort_ros.cli.car_body_report import CarBodySeries

    def out(stamp: float, body: bool) -> SimpleNamespace:
        cb = SimpleNamespace(comfort_index_measured=[1.0], comfort_index_predicted=[1.1],
                             positions_m=[6.5]) if body else None
        return SimpleNamespace(stamp_s=stamp, car_body=cb)

    # the first car-body output comes 6 s into the recording, as the other figures count
    series = CarBodySeries.of([out(105.0, False), out(106.0, True), out(107.0, True)], 100.0)
    assert series is not None and series.t0_s == 100.0
    np.testing.assert_array_equal(series.t_s, [6.0, 7.0])
    assert CarBodySeries.of([out(105.0, False)], 100.0) is None


@pytest.mark.parametrize(("lo", "hi", "want"), [
    (0.5, 0.85, {"6×10⁻¹", "7×10⁻¹", "8×10⁻¹"}),  # under half a decade: all
    (0.15, 0.9, {"2×10⁻¹", "3×10⁻¹", "5×10⁻¹"}),  # under a decade: 2, 3 and 5
    (0.05, 5.0, {"10⁻¹", "10⁰"}),  # decades only
])
def test_spectrum_axis_narrower_than_a_decade_is_labelled(lo: float, hi: float,
                                                          want: set[str]) -> None:
    """Ω axis of a narrow band: its ticks carry plain-text labels (no mathtext), enough of
    them to read it."""
    om = np.geomspace(lo, hi, 12)
    s = _summary_with_spectrum(om)
    fig = report.figure_spectrum(s)
    fig.canvas.draw()
    ax = fig.axes[0]
    ticks = ax.xaxis.get_majorticklabels() + ax.xaxis.get_minorticklabels()
    # the ticks strictly inside the data (the view's margins differ between matplotlib
    # versions at its ends)
    labels = {t.get_text() for t in ticks if t.get_text() and lo < t.get_position()[0] < hi}
    assert labels == want
    every = [t.get_text() for a in (ax.xaxis, ax.yaxis)
             for t in a.get_majorticklabels() + a.get_minorticklabels()]
    assert not any("$" in t for t in every)


def _summary_with_spectrum(om: np.ndarray) -> dict:
    shape = ore_shape(om, 0.8246, 0.0206)
    return {"bag": {"first_stamp_s": 0.0}, "parameters": Settings().to_flat(),
            "spectrum": {"omega_rad_m": om.tolist(),
                         "measured_m2_per_rad_m": (6e-7 * shape * 1.1).tolist(),
                         "ore_fit_m2_per_rad_m": (6e-7 * shape).tolist(), "stamp_s": 60.0,
                         "a_v_m_rad": 6e-7, "omega_c_rad_m": 0.8246,
                         "omega_r_rad_m": 0.0206, "speed_mps": 83.3}}
