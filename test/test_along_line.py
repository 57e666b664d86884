"""Speed at the stamp, fixes, sections along the line (core.along_line)."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from beam_comfort_ros.core.along_line import (
    AlongLine,
    sections,
    sections_csv,
    sections_geojson,
    speed_at_stamp,
)
from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.core.geo import destination


def test_speed_at_stamp_follows_a_ramp_and_holds_a_single_sample():
    ts = np.arange(0.0, 9.8, 0.1)
    vs = 83.0 - 0.93 * ts
    # the boundary at 10 s may use samples up to 9.75 s: the latest is 9.7 s old by 0.3 s
    assert speed_at_stamp(ts, vs, 10.0) == pytest.approx(83.0 - 9.3, rel=1e-12)
    assert vs[-1] - (83.0 - 9.3) == pytest.approx(0.93 * 0.3)
    assert speed_at_stamp([5.0], [40.0], 10.0) == 40.0
    assert speed_at_stamp([1.0, 2.0], [1.0, 0.0], 10.0) == 0.0  # never negative


def test_positions_interpolate_between_fixes_and_not_across_gaps():
    a = AlongLine()
    dropped = a.push_fix([0.0, 1.0, 2.0, 2.0, 12.0, 13.0], [50.0, 50.1, 50.2, 9.0, 51.0, 99.0],
                         [8.0, 8.1, 8.2, 9.0, 9.0, 9.0])
    assert dropped == 2  # a repeated stamp and a latitude out of range
    assert a.position(1.5) == pytest.approx((50.15, 8.15))
    assert all(math.isnan(v) for v in a.position(7.0))  # 10 s between fixes
    assert a.position(12.0) == pytest.approx((51.0, 9.0))
    assert all(math.isnan(v) for v in a.position(30.0))
    # past the last fix: dead reckoning along the last two fixes' bearing
    b = AlongLine()
    lat, lon = destination(50.0, 8.0, 30.0, [0.0, 80.0])
    b.push_fix([0.0, 1.0], lat, lon)
    la, lo = b.position(1.5, speed_mps=80.0)
    want = destination(50.0, 8.0, 30.0, [120.0])
    assert (la, lo) == pytest.approx((want[0][0], want[1][0]), abs=1e-7)  # 1 cm
    assert b.position(1.5) == pytest.approx((lat[1], lon[1]))  # no speed: the last fix


def _out(d, ci, lat=math.nan, lon=math.nan, v=80.0):
    return SimpleNamespace(distance_m=d, positions_m=[0.0, 6.5], comfort_index=ci,
                           estimate=SimpleNamespace(speed_mps=v, a_v_m_rad=6e-7),
                           sigma_d1_mm=1.0, sigma_d2_mm=math.nan, lat_deg=lat, lon_deg=lon)


def test_sections_group_outputs_by_distance():
    outs = [_out(50.0, [1.0, 2.0], 50.0, 8.0), _out(150.0, [3.0, 2.0], 50.001, 8.001),
            _out(250.0, [1.0, 1.0], 50.002, 8.002), _out(30.0, [5.0, 5.0])]
    rows = sections(outs, 200.0)
    # the last section of each time line ends at its last output's distance
    assert [(r["start_m"], r["end_m"]) for r in rows] == [(0, 200), (200, 250), (0, 30)]
    assert [r["outputs"] for r in rows] == [2, 1, 1]
    assert rows[0]["comfort_index_x=0m"] == 2.0 and rows[0]["comfort_index_max"] == 2.0
    assert rows[0]["lat_deg"] == pytest.approx(50.0005)
    assert "lat_deg" not in rows[2]  # the restarted line has no fixes
    text = sections_csv(rows)
    head = text.splitlines()[0].split(",")
    assert head[:7] == ["start_m", "end_m", "speed_mps", "a_v_m_rad", "sigma_d1_mm",
                        "sigma_d2_mm", "comfort_index_max"]
    assert "comfort_index_x=6.5m" in head and "lat_deg" in head and head[-1] == "outputs"
    assert text.splitlines()[1].split(",")[5] == ""  # NaN sigma_d2 is empty
    geo = json.loads(json.dumps(sections_geojson(rows), allow_nan=False))
    assert geo["type"] == "FeatureCollection" and len(geo["features"]) == 2
    first = geo["features"][0]
    assert first["geometry"]["type"] == "LineString"
    # lon, lat order; continued to the next section's first point
    assert first["geometry"]["coordinates"] == [[8.0, 50.0], [8.001, 50.001], [8.002, 50.002]]
    assert first["properties"]["sigma_d2_mm"] is None
    with pytest.raises(ParameterError):
        sections(outs, 0.0)


def test_sections_without_outputs_have_rows_and_the_last_ends_at_the_distance_run():
    """Outputs 600 m apart: the two 200 m sections between them have rows (``outputs`` 0,
    empty values), and a section longer than the run ends where the run does."""
    outs = [_out(650.0, [1.0, 2.0], 50.0, 8.0), _out(1250.0, [3.0, 2.0], 50.006, 8.006),
            _out(1850.0, [1.0, 1.0], 50.012, 8.012)]
    rows = sections(outs, 200.0)
    assert [r["start_m"] for r in rows] == [200.0 * k for k in range(10)]
    assert rows[-1]["end_m"] == 1850.0
    assert [r["outputs"] for r in rows] == [0, 0, 0, 1, 0, 0, 1, 0, 0, 1]
    empty = rows[4]
    assert all(math.isnan(empty[c]) for c in ("speed_mps", "a_v_m_rad", "sigma_d1_mm",
                                              "comfort_index_max", "comfort_index_x=0m"))
    lines = sections_csv(rows).splitlines()
    head = lines[0].split(",")
    assert len(lines) == 11 and head[-1] == "outputs"
    cells = dict(zip(head, lines[5].split(","), strict=True))
    assert cells["start_m"] == "800" and cells["outputs"] == "0"
    assert {cells[c] for c in head if c not in ("start_m", "end_m", "outputs")} == {""}
    # positions interpolated in distance between the outputs around a section without any
    assert rows[4]["_line"] == [pytest.approx((8.0015, 50.0015)),
                                pytest.approx((8.0035, 50.0035))]
    assert "_line" not in rows[0]  # before the first position: none
    geo = sections_geojson(rows)
    feats = geo["features"]
    assert [f["properties"]["start_m"] for f in feats] == [600.0 + 200.0 * k
                                                          for k in range(7)]
    assert feats[1]["properties"]["outputs"] == 0
    assert feats[1]["properties"]["speed_mps"] is None
    for a, b in zip(feats, feats[1:], strict=False):
        assert a["geometry"]["coordinates"][-1] == b["geometry"]["coordinates"][0]
    # one section longer than the run: 0 to the distance run, not to 1e6 m
    (one,) = sections(outs, 1e6)
    assert (one["start_m"], one["end_m"], one["outputs"]) == (0.0, 1850.0, 3)
