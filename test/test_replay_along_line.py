"""replay on recordings of other track shapes and with a fix topic: the headline fields of
summary.json, sections.csv, sections.geojson, along_line.png."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from beam_comfort_ros.cli.main import main
from beam_comfort_ros.core.model import CarBodyModel
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.spectra import PiecewisePowerLaw
from beam_comfort_ros.core.track_quality import D1_M, band_sigma

PL_CSV = "omega_rad_m,exponent,psd_m2_rad_m\n0.05,2.0,2e-4\n0.25,3.3\n1.0,2.2\n"
PL = PiecewisePowerLaw((0.05, 0.25, 1.0), (2.0, 3.3, 2.2), 2e-4)


@pytest.fixture(scope="module")
def power_law_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pl")
    (tmp / "pl.csv").write_text(PL_CSV)
    bag, out = tmp / "bag", tmp / "out"
    assert main(["synth", str(bag), "--seconds", "90", "--rate-hz", "200", "--speed-mps",
                 "69.444", "--spectrum", "power-law", str(tmp / "pl.csv"), "--fix",
                 "--seed", "3"]) == 0
    assert main(["replay", str(bag), "--out", str(out), "--set",
                 "sections.length_m=500"]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_summary_holds_headline_ore_fit_interval_sigma_distance(power_law_run):
    out, summary = power_law_run
    final = summary["final"]
    s = Settings()
    model = CarBodyModel(s.car, s.suspension, s.structure, s.comfort.positions_m, 30.0)
    truth = np.array(model.comfort_index(69.444, PL).comfort_index)
    head = np.array(final["comfort_index"])
    ore = np.array(final["comfort_index_ore_fit"])
    lo, hi = (np.array(v) for v in final["comfort_index_ci95"])
    assert np.all(lo < head) and np.all(head < hi)
    # the ORE shape cannot follow this track; the headline can
    assert np.max(np.abs(head / truth - 1)) < 0.08
    assert np.max(np.abs(ore / truth - 1)) > 1.5 * np.max(np.abs(head / truth - 1))
    assert final["shape_fits"]["best"] == "power_law"
    assert final["shape_fits"]["ore_fits"] is False
    assert any("ORE shape did not fit" in n for n in summary["notes"])
    sigma = 1e3 * band_sigma(PL, *D1_M)
    assert final["sigma_d1_mm"] == pytest.approx(sigma, rel=0.1)
    assert final["sigma_d1_ci95"][0] < final["sigma_d1_mm"] < final["sigma_d1_ci95"][1]
    # 70 m at 69.4 m/s is 0.99 Hz, below the 1 Hz band edge: not covered
    assert final["sigma_d2_mm"] is None and final["track_quality_notes"]
    assert final["speed_mps"] == pytest.approx(69.444, rel=1e-9)
    assert final["distance_m"] == pytest.approx(69.444 * (final["stamp_s"] - 1.7e9),
                                                rel=1e-6)
    timeline = summary["timeline"]
    assert all("distance_m" in e for e in timeline)
    d = [e["distance_m"] for e in timeline]
    assert d == sorted(d)
    assert summary["inputs"]["/fix"] == {"messages": 90, "used": 90, "dropped": {}}
    assert (out / "along_line.png").stat().st_size > 10_000


def test_sections_csv_and_geojson(power_law_run):
    out, summary = power_law_run
    with (out / "sections.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    cols = list(rows[0])
    assert cols[:7] == ["start_m", "end_m", "speed_mps", "a_v_m_rad", "sigma_d1_mm",
                        "sigma_d2_mm", "comfort_index_max"]
    assert "comfort_index_x=6.5m" in cols and "lat_deg" in cols and "lon_deg" in cols
    assert cols[-1] == "outputs"
    starts = [float(r["start_m"]) for r in rows]
    assert starts == [500.0 * k for k in range(len(rows))]
    last_d = summary["final"]["distance_m"]
    assert float(rows[-1]["start_m"]) <= last_d
    assert float(rows[-1]["end_m"]) == pytest.approx(last_d, rel=1e-5)
    assert sum(int(r["outputs"]) for r in rows) == len(summary["timeline"])
    for r in rows:
        if r["outputs"] == "0":
            continue
        per_x = [float(r[c]) for c in cols if c.startswith("comfort_index_x=")]
        assert float(r["comfort_index_max"]) == pytest.approx(max(per_x), rel=1e-5)
        assert r["sigma_d2_mm"] == ""  # not covered at this speed
    geo = json.loads((out / "sections.geojson").read_text())
    with_outputs = [r for r in rows if r["outputs"] != "0"]
    assert geo["type"] == "FeatureCollection" and len(geo["features"]) == len(with_outputs)
    for f in geo["features"]:
        coords = f["geometry"]["coordinates"]
        assert f["geometry"]["type"] == "LineString" and len(coords) >= 2
        assert all(abs(lat - 52.0) < 0.1 and abs(lon - 10.0) < 0.2 for lon, lat in coords)
        assert f["properties"]["start_m"] in starts
    # consecutive sections join: a LineString ends where the next begins
    feats = geo["features"]
    for a, b in zip(feats, feats[1:], strict=False):
        assert a["geometry"]["coordinates"][-1] == b["geometry"]["coordinates"][0]
    # the made-up line runs 60 degrees from north: the longitude grows
    assert feats[-1]["geometry"]["coordinates"][-1][0] > feats[0]["geometry"]["coordinates"][0][0]


def test_replay_without_fix_writes_sections_without_positions(tmp_path):
    bag, out = tmp_path / "bag", tmp_path / "out"
    assert main(["synth", str(bag), "--seconds", "30", "--rate-hz", "200"]) == 0
    assert main(["replay", str(bag), "--out", str(out), "--no-plots"]) == 0
    with (out / "sections.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows and "lat_deg" not in rows[0]
    assert not (out / "sections.geojson").exists()
    final = json.loads((out / "summary.json").read_text())["final"]
    assert final["shape_fits"]["best"] == "ore"
    # on this ORE track the headline is the ORE fit (to rounding)
    assert final["comfort_index"] == pytest.approx(final["comfort_index_ore_fit"], rel=1e-12)
    assert final["lat_deg"] is None and final["lon_deg"] is None


def test_sections_without_an_output_stamped_in_them_have_rows(tmp_path):
    """At 83 m/s and one output every 3 s, most 200 m sections hold no output stamp: they
    were left out of sections.csv; each section along the run now has a row (``outputs`` 0
    where none fell in it), and a section longer than the run ends at the distance run."""
    bag = tmp_path / "bag"
    assert main(["synth", str(bag), "--seconds", "40", "--rate-hz", "200", "--speed-mps",
                 "83.333", "--fix", "--seed", "5"]) == 0
    out = tmp_path / "out"
    assert main(["replay", str(bag), "--out", str(out), "--no-plots", "--no-report",
                 "--set", "publish_period_s=3", "--set", "estimation.window_s=20"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    with (out / "sections.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    run_m = summary["final"]["distance_m"]
    assert [float(r["start_m"]) for r in rows] == [200.0 * k for k in range(len(rows))]
    assert float(rows[-1]["end_m"]) == pytest.approx(run_m, rel=1e-5)
    counts = [int(r["outputs"]) for r in rows]
    first_with = next(i for i, c in enumerate(counts) if c)
    assert sum(counts) == len(summary["timeline"]) and 0 in counts[first_with:]
    for r in rows:
        assert (r["a_v_m_rad"] == "") == (r["outputs"] == "0"), r
    # the sections run before the first output have rows without values
    assert counts[0] == 0 and float(rows[0]["start_m"]) == 0.0
    geo = json.loads((out / "sections.geojson").read_text())
    feats = geo["features"]
    # from the first output on, every section has a line, and the lines join
    assert [f["properties"]["start_m"] for f in feats] == [
        200.0 * k for k in range(first_with, len(rows))]
    for a, b in zip(feats, feats[1:], strict=False):
        assert a["geometry"]["coordinates"][-1] == b["geometry"]["coordinates"][0]
    one = tmp_path / "one"
    assert main(["replay", str(bag), "--out", str(one), "--no-plots", "--no-report",
                 "--set", "sections.length_m=1e6"]) == 0
    with (one / "sections.csv").open() as fh:
        (row,) = list(csv.DictReader(fh))
    run_m = json.loads((one / "summary.json").read_text())["final"]["distance_m"]
    assert float(row["start_m"]) == 0.0
    assert float(row["end_m"]) == pytest.approx(run_m, rel=1e-5) and run_m < 1e6
