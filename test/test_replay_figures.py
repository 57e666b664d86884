"""cli/replay_figures.py: replay draws each figure once, on two processes where allowed (the
figure server), and its files and page are the same bytes as the figures drawn one by one;
the fixed layouts keep every text inside the figure and apart from the others."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from beam_comfort_ros.cli import along_line_files, car_body_report, replay_figures, report
from beam_comfort_ros.cli.along_line_files import AlongLineSeries
from beam_comfort_ros.cli.car_body_report import CarBodySeries
from beam_comfort_ros.cli.main import main
from beam_comfort_ros.cli.prefetch import can_fork
from beam_comfort_ros.cli.replay_figures import COSTS, FigureInputs, FigureJob

SETS = ["--set", "estimation.window_s=12", "--set", "estimation.segment_s=2"]
FILES = ("comfort_heatmap.png", "a_v.png", "along_line.png")
ALONG = AlongLineSeries(np.linspace(0.0, 1.5, 30), np.full((30, 9), 2.0) + np.linspace(0, 3, 9),
                        np.linspace(1.0, 1.3, 30))


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """One recording replayed with the default number of processes, with --jobs 1, and as
    a what-if against the first."""
    tmp = tmp_path_factory.mktemp("figures")
    assert main(["synth", str(tmp / "bag"), "--seconds", "30", "--rate-hz", "200",
                 "--seed", "5", "--speed-mps", "50"]) == 0
    assert main(["replay", str(tmp / "bag"), "--out", str(tmp / "two"), *SETS]) == 0
    assert main(["replay", str(tmp / "bag"), "--out", str(tmp / "one"), *SETS,
                 "--jobs", "1"]) == 0
    assert main(["replay", str(tmp / "bag"), "--out", str(tmp / "whatif"), *SETS,
                 "--set", "structure.loss_factor=0.05", "--baseline", str(tmp / "two")]) == 0
    return {"two": tmp / "two", "one": tmp / "one", "whatif": tmp / "whatif",
            "bag": tmp / "bag"}


BODY = ["--set", "car_body.positions_m=1.5,6.5"]


@pytest.fixture(scope="module")
def body_runs(tmp_path_factory) -> dict[str, Path]:
    """A recording with car-body accelerometers, replayed in one process."""
    tmp = tmp_path_factory.mktemp("body_figures")
    assert main(["synth", str(tmp / "bag"), "--seconds", "30", "--rate-hz", "200",
                 "--seed", "6", "--speed-mps", "50", "--body-positions", "1.5,6.5"]) == 0
    assert main(["replay", str(tmp / "bag"), "--out", str(tmp / "one"), *SETS, *BODY,
                 "--jobs", "1"]) == 0
    return {"bag": tmp / "bag", "one": tmp / "one"}


RAMP = "0,20\n30,80\n"  # time_s,speed_mps: 72 to 288 km/h over the 30 s


@pytest.fixture(scope="module")
def heat_runs(runs, tmp_path_factory) -> dict[str, Path]:
    """Replays (no figures) whose heat maps have contours that turn and crowd: the constant
    50 m/s run of ``runs``, one at a constant 90 m/s and one on a ramp (speed changing)."""
    tmp = tmp_path_factory.mktemp("heat")
    (tmp / "ramp.csv").write_text(RAMP)
    for name, speed in (("constant_fast", ["--speed-mps", "90"]),
                        ("ramp", ["--speed-profile", str(tmp / "ramp.csv")])):
        assert main(["synth", str(tmp / f"{name}.bag"), "--seconds", "30", "--rate-hz", "200",
                     "--seed", "5", *speed]) == 0
        assert main(["replay", str(tmp / f"{name}.bag"), "--out", str(tmp / name), *SETS,
                     "--no-plots", "--no-report", "--jobs", "1"]) == 0
    return {"constant": runs["two"], "constant_fast": tmp / "constant_fast",
            "ramp": tmp / "ramp"}


def _summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


def test_files_are_the_same_with_one_and_two_processes(runs) -> None:
    for name in (*FILES, "summary.json"):
        assert (runs["two"] / name).read_bytes() == (runs["one"] / name).read_bytes(), name
    page = {k: (runs[k] / "report.html").read_text() for k in ("one", "two")}
    assert page["two"].replace(str(runs["two"]), "RUN") == \
        page["one"].replace(str(runs["one"]), "RUN")


@pytest.mark.parametrize("run", ["two", "whatif"])
def test_page_equals_the_page_with_every_figure_drawn_afresh(runs, run: str) -> None:
    """The page embeds the files' PNGs where they are the same figure; drawn one by one
    (no PNG handed in), the page is the same, byte for byte."""
    out = runs[run]
    base_dir = runs["two"] if run == "whatif" else None
    base = _summary(base_dir) if base_dir is not None else None
    fresh = report.render_report(_summary(out), out, base, base_dir)
    assert (out / "report.html").read_text(encoding="utf-8") == fresh
    assert fresh.count("data:image/png;base64,") == 4


def test_the_page_shares_the_heat_map_and_a_v_only_without_a_baseline(runs) -> None:
    summary = _summary(runs["two"])
    keys = [j.key for j in replay_figures.plan(FigureInputs(summary, ALONG), files=True,
                                               page=True)]
    assert keys == [*FILES, "fig-profile", "fig-spectrum"]
    keys = [j.key for j in replay_figures.plan(FigureInputs(summary, ALONG, baseline=summary),
                                               files=True, page=True)]
    assert keys == [*FILES, "fig-profile", "fig-spectrum", "fig-a-v"]
    keys = [j.key for j in replay_figures.plan(FigureInputs(summary), files=False,
                                               page=True)]
    assert keys == ["fig-profile", "fig-heatmap", "fig-spectrum", "fig-a-v"]
    drawn = {"comfort_heatmap.png": b"h", "a_v.png": b"a", "fig-a-v": b"b"}
    assert replay_figures.page_figures(drawn, baseline=False) == {
        "fig-heatmap": b"h", "fig-a-v": b"b"}
    assert replay_figures.page_figures({"a_v.png": b"a"}, baseline=False) == {"fig-a-v": b"a"}
    assert replay_figures.page_figures({"a_v.png": b"a"}, baseline=True) == {}


def test_split_balances_the_cost_and_keeps_each_job_once() -> None:
    jobs = [FigureJob(k, lambda: None) for k in (*FILES, "fig-profile", "fig-spectrum")]
    first, second = replay_figures.split(jobs)
    assert sorted(j.key for j in first + second) == sorted(j.key for j in jobs)
    cost = [sum(COSTS[j.key] for j in share) for share in (first, second)]
    assert abs(cost[0] - cost[1]) <= max(COSTS.values())
    order = [j.key for j in jobs]
    for share in (first, second):
        assert [j.key for j in share] == [k for k in order if k in {j.key for j in share}]


def test_a_second_process_draws_a_share() -> None:
    jobs = [FigureJob(str(i), lambda: str(os.getpid()).encode()) for i in range(4)]
    jobs.append(FigureJob("nothing", lambda: None))
    one = replay_figures.draw(jobs, processes=1)
    assert set(one) == {"0", "1", "2", "3"} and set(one.values()) == {str(os.getpid()).encode()}
    two = replay_figures.draw(jobs, processes=2)
    assert list(two) == ["0", "1", "2", "3"]
    pids = set(two.values())
    if can_fork():
        assert len(pids) == 2 and str(os.getpid()).encode() in pids
    else:  # pragma: no cover - threads running in this test process
        assert pids == {str(os.getpid()).encode()}


def _in_a_new_interpreter(code: str) -> dict:
    """Run ``code`` in a fresh interpreter (this test process may hold the middleware's
    threads, where nothing is forked) and return the JSON it prints last."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=300, check=False)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("car_body", [False, True])
def test_the_figure_server_draws_the_same_files_and_the_replay_never_imports_matplotlib(
        runs, body_runs, tmp_path: Path, car_body: bool) -> None:
    """With car-body accelerometers as well (validation.png and the page's car-body figure
    are the server's too)."""
    done = body_runs if car_body else runs
    sets = [*SETS, *BODY] if car_body else SETS
    out = tmp_path / "served"
    result = _in_a_new_interpreter(f"""
import json, os, sys
os.cpu_count = lambda: 2  # the server is used where the machine has a second core
from beam_comfort_ros.cli.main import main
code = main(["replay", {str(done["bag"])!r}, "--out", {str(out)!r}, *{sets!r}])
print(json.dumps({{"code": code, "matplotlib": "matplotlib" in sys.modules}}))
""")
    assert result == {"code": 0, "matplotlib": False}
    names = (*FILES, "validation.png") if car_body else FILES
    for name in names:
        assert (out / name).read_bytes() == (done["one"] / name).read_bytes(), name
    # the numbers were computed in another process than the reference's: equal to 1e-12
    # (numpy 1.26 can differ in the last bit between processes, e.g. N_MV predicted)
    assert _rounded((out / "summary.json").read_text()) == \
        _rounded((done["one"] / "summary.json").read_text())
    page = (out / "report.html").read_text()
    assert _rounded(page.replace(str(out), "RUN")) == \
        _rounded((done["one"] / "report.html").read_text().replace(str(done["one"]), "RUN"))
    assert ('id="fig-car-body"' in page) == car_body


def _rounded(text: str) -> str:
    """``text`` with every decimal number rounded to 12 significant digits (the figures'
    base64 PNG data hold no decimal point and stay as they are)."""
    return re.sub(r"-?\d+\.\d+(?:[eE][-+]?\d+)?", lambda m: f"{float(m.group()):.12g}", text)


def test_a_dead_figure_server_leaves_the_figures_to_the_replay(runs) -> None:
    """Killed before it is asked, the server's figures are drawn in the caller's process:
    the same keys and bytes as drawn there from the start."""
    summary = runs["two"] / "summary.json"
    result = _in_a_new_interpreter(f"""
import hashlib, json, os, signal, time
import numpy as np
from beam_comfort_ros.cli import replay_figures
from beam_comfort_ros.cli.along_line_files import AlongLineSeries
summary = json.load(open({str(summary)!r}))
along = AlongLineSeries(np.linspace(0, 1, 5), np.ones((5, 3)), np.ones(5))
inputs = replay_figures.FigureInputs(summary, along)
server = replay_figures.FigureServer.start()
os.kill(server.pid, signal.SIGKILL)
time.sleep(0.2)
drawn = server.draw(inputs, files=True, page=True)
here = replay_figures.draw(replay_figures.plan(inputs, files=True, page=True), 1)
digest = lambda d: {{k: hashlib.sha256(v).hexdigest() for k, v in d.items()}}
print(json.dumps({{"same": digest(drawn) == digest(here), "keys": sorted(drawn)}}))
""")
    assert result == {"same": True, "keys": sorted([*FILES, "fig-profile", "fig-spectrum"])}


def test_a_figure_server_never_asked_ends_with_its_replay() -> None:
    result = _in_a_new_interpreter("""
import json, os, time
from beam_comfort_ros.cli import replay_figures
server = replay_figures.FigureServer.start()
pid = server.pid
t0 = time.monotonic()
server.close()
try:
    os.kill(pid, 0)
    alive = True
except ProcessLookupError:
    alive = False
print(json.dumps({"alive": alive, "fast": time.monotonic() - t0 < 3.0}))
""")
    assert result == {"alive": False, "fast": True}


def _text_boxes(fig) -> tuple[list[tuple[str, object]], list[tuple[str, object]]]:
    """(the boxes that must lie inside the figure, those that must not overlap), in display
    pixels. Not to overlap: titles, figure texts and each axis with its drawn tick labels and
    label; inside besides: the texts written on the axes and the legends' texts."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    shown = [t for t in fig.texts if t.get_visible() and t.get_text().strip()]  # + suptitle
    apart = [(t.get_text(), t.get_window_extent(renderer)) for t in shown]
    inside = []
    every_axes = [a for ax in fig.axes for a in (ax, *ax.child_axes)]  # km axes are children
    for i, ax in enumerate(every_axes):
        if ax.title.get_text():
            apart.append((ax.title.get_text(), ax.title.get_window_extent(renderer)))
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            box = axis.get_tightbbox(renderer)
            if box is not None and box.width > 0 and box.height > 0:
                apart.append((f"axes {i} {name} axis", box))
        legend = ax.get_legend()
        texts = [*ax.texts, *(legend.get_texts() if legend is not None else [])]
        inside += [(t.get_text(), t.get_window_extent(renderer)) for t in texts
                   if t.get_visible() and t.get_text().strip()]
    return apart + inside, apart


def _legends_on_the_data(fig) -> list[tuple[str, object, object]]:
    """The legends (the axes' and the figure's) that overlap an axes' data area: (a legend
    text, the legend's box, the axes' box), in display pixels."""
    renderer = fig.canvas.get_renderer()
    legends = [*(ax.get_legend() for ax in fig.axes), *fig.legends]
    out = []
    for legend in (lg for lg in legends if lg is not None and lg.get_visible()):
        box = legend.get_window_extent(renderer)
        first = next((t.get_text() for t in legend.get_texts() if t.get_text()), "")
        out += [(first, box.bounds, ax.bbox.bounds) for ax in fig.axes
                if box.overlaps(ax.bbox)]
    return out


#: the figures whose legend is kept off the data (below the axes, or between the panels)
LEGEND_OFF_THE_DATA = ("along_line", "validation")


def _car_body_series(summary: dict) -> CarBodySeries:
    timeline = summary["timeline"]
    return CarBodySeries(100.0, np.array(report.elapsed_s(summary)),
                         np.array([e["comfort_index_measured"] for e in timeline]),
                         np.array([e["comfort_index_predicted_car_body"] for e in timeline]),
                         tuple(summary["final"]["car_body_positions_m"]))


def _figures(summary: dict, baseline: dict | None) -> dict[str, object]:
    series = AlongLineSeries(np.array(report.distances_m(summary)) / 1e3,
                             np.array([e["comfort_index"] for e in summary["timeline"]]),
                             np.linspace(1.0, 1.3, len(summary["timeline"])))
    return {"heatmap": report.figure_heatmap(summary),
            "a_v": report.figure_a_v(summary, baseline),
            "profile": report.figure_profile(summary, baseline),
            "spectrum": report.figure_spectrum(summary),
            "along_line": along_line_files.along_line_figure(series)}


@pytest.mark.parametrize("run", ["two", "whatif", "car_body"])
def test_fixed_layouts_keep_every_text_inside_the_figure_and_apart(runs, body_runs,
                                                                   run: str) -> None:
    """The figures are laid out with fixed margins (no tight_layout): every text lies inside
    the figure, and the titles, figure texts and axes (tick labels and label, incl. the km
    axis at the top and the colour bar) do not overlap. The what-if run has the longer
    subtitle (its change named) and a baseline curve; the car-body run its two figures."""
    baseline = _summary(runs["two"]) if run == "whatif" else None
    summary = _summary(body_runs["one"] if run == "car_body" else runs[run])
    figures = _figures(summary, baseline)
    if run == "car_body":
        figures = {"car_body": report.figure_car_body(summary),
                   "validation": car_body_report.validation_figure(_car_body_series(summary))}
    for name, fig in figures.items():
        width, height = fig.bbox.width, fig.bbox.height
        every, apart = _text_boxes(fig)
        assert len(apart) >= 3, (name, apart)  # a title and two axes at least
        for text, box in every:
            assert box.x0 >= -0.5 and box.y0 >= -0.5 and box.x1 <= width + 0.5 \
                and box.y1 <= height + 0.5, (name, text, box.bounds, (width, height))
        for i, (text_a, a) in enumerate(apart):
            for text_b, b in apart[i + 1:]:
                same_axes = text_a.startswith("axes ") and text_b.startswith("axes ") and \
                    text_a.split()[1] == text_b.split()[1]
                if not same_axes:
                    assert not a.overlaps(b), (name, text_a, text_b, a.bounds, b.bounds)
        if name in LEGEND_OFF_THE_DATA:
            assert not _legends_on_the_data(fig), (name, _legends_on_the_data(fig))
        report._pyplot().close(fig)


@pytest.mark.parametrize("positions", [1, 2, 5, 16])
def test_the_validation_legend_stays_off_the_data_for_any_number_of_positions(
        positions: int) -> None:
    """validation.png's legend (two entries a position, up to 16 positions) lies below the
    axes, inside the figure, clear of the x axis; the axes keep their height."""
    t = np.linspace(0.0, 60.0, 30)
    xs = tuple(float(x) for x in np.linspace(0.0, 13.25, positions))
    c_i = np.linspace(1.0, 3.0, 30)[:, None] + np.arange(positions)[None, :]
    fig = car_body_report.validation_figure(CarBodySeries(0.0, t, c_i, 1.1 * c_i, xs),
                                            "car l = 13 m")
    width, height = fig.bbox.width, fig.bbox.height
    every, apart = _text_boxes(fig)
    legend = fig.axes[0].get_legend()
    assert len(legend.get_texts()) >= 2 * positions
    box = legend.get_window_extent(fig.canvas.get_renderer())
    apart.append(("legend", box))
    for text, b in [*every, ("legend", box)]:
        assert b.x0 >= -0.5 and b.y0 >= -0.5 and b.x1 <= width + 0.5 \
            and b.y1 <= height + 0.5, (positions, text, b.bounds, (width, height))
    for i, (text_a, a) in enumerate(apart):
        for text_b, b in apart[i + 1:]:
            assert not a.overlaps(b), (positions, text_a, text_b, a.bounds, b.bounds)
    assert not _legends_on_the_data(fig)
    assert fig.axes[0].bbox.height / fig.dpi >= 3.0  # inches: the data keep their room
    report._pyplot().close(fig)


#: the most a contour label may be turned from horizontal, degrees: up to 45 degrees a line
#: of text runs more across than up the page and is read as one without turning the head;
#: beyond, it reads as a vertical label (the ramp's labels stood at 76-90 degrees)
MAX_LABEL_TURN_DEG = 45.0


def _contour_labels(fig) -> list[tuple[str, float, object, object]]:
    """The heat map's contour labels: (text, degrees from horizontal, box, the axes' box)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    out = []
    for ax in fig.axes:
        for t in ax.texts:
            if t.get_visible() and t.get_text() in report.LIMIT_LABELS.values():
                turn = t.get_rotation() % 180.0
                out.append((t.get_text(), min(turn, 180.0 - turn),
                            t.get_window_extent(renderer), ax.bbox))
    return out


def _heat_map_with_legible_labels(summary: dict, monkeypatch) -> object:
    """The heat map with its contours labelled by :func:`replay_figures.label_contours`
    once the figure is laid out (after the colour bar), as report.figure_heatmap is to draw
    it: its ``ax.clabel`` call is caught and replaced (once figure_heatmap calls
    label_contours itself, nothing is caught and the figure is returned as drawn)."""
    from matplotlib.axes import Axes

    asked = []
    with monkeypatch.context() as m:
        m.setattr(Axes, "clabel", lambda ax, cs, **kw: asked.append((cs, kw)))
        fig = report.figure_heatmap(summary)
    assert len(asked) <= 1
    for cs, kw in asked:
        assert kw["fmt"] is report.LIMIT_LABELS
        replay_figures.label_contours(cs, kw["fmt"], kw["fontsize"])
    return fig


def _assert_legible(labels: list, what: str) -> None:
    assert labels, what
    for text, turn, box, axes_box in labels:
        assert turn <= MAX_LABEL_TURN_DEG + 1e-6, (what, text, turn)
        assert axes_box.x0 <= box.x0 and box.x1 <= axes_box.x1 and axes_box.y0 <= box.y0 \
            and box.y1 <= axes_box.y1, (what, text, box.bounds, axes_box.bounds)
    for i, (text_a, _, a, _) in enumerate(labels):
        for text_b, _, b, _ in labels[i + 1:]:
            assert not a.overlaps(b), (what, text_a, text_b, a.bounds, b.bounds)


#: the class limits a heat map leaves unnamed: drawn only as slivers (c_I under 1.5, or 2.5,
#: at one position over the last seconds, the lines 6-10 px apart) or in a corner, where a
#: label would cover the very line it names
UNNAMED = {"constant": {1.5, 4.5}, "constant_fast": {2.5}, "ramp": set()}


@pytest.mark.parametrize("run", ["constant", "constant_fast", "ramp"])
def test_label_contours_keeps_the_heat_map_labels_apart_and_near_horizontal(
        heat_runs, monkeypatch, run: str) -> None:
    """On a ramp (speed changing: the class limits run steeply across the car) and at
    constant speeds (the limits run close together along the car ends, or turn at the end
    of a short run) no two labels' boxes overlap, none is turned more than
    :data:`MAX_LABEL_TURN_DEG` (a steep contour's label is written across it,
    horizontally) and every label lies inside the axes; every class limit drawn is named
    but for :data:`UNNAMED`. matplotlib's own placement (``clabel``) fails on each of these
    runs (:func:`test_the_heat_map_labels_are_legible`)."""
    summary = _summary(heat_runs[run])
    fig = _heat_map_with_legible_labels(summary, monkeypatch)
    labels = _contour_labels(fig)
    _assert_legible(labels, run)
    ci = np.array([e["comfort_index"] for e in summary["timeline"]], dtype=float)
    drawn = {v for v in report.CLASS_LIMITS if np.nanmin(ci) < v < np.nanmax(ci)}
    assert {text for text, *_ in labels} == {report.LIMIT_LABELS[v]
                                             for v in drawn - UNNAMED[run]}, run
    assert replay_figures.MAX_LABEL_TURN_DEG == MAX_LABEL_TURN_DEG
    report._pyplot().close(fig)


@pytest.mark.parametrize("run", ["constant", "constant_fast", "ramp"])
def test_the_heat_map_labels_are_legible(heat_runs, run: str) -> None:
    """The heat map as replay draws it: its labels as
    :func:`test_label_contours_keeps_the_heat_map_labels_apart_and_near_horizontal` wants."""
    fig = report.figure_heatmap(_summary(heat_runs[run]))
    try:
        _assert_legible(_contour_labels(fig), run)
    finally:
        report._pyplot().close(fig)
