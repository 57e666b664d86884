"""synth: track spectra other than ORE (--spectrum) and a NavSatFix topic (--fix)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import NavSatFix

from beam_comfort_ros.bag.navsat import decode_navsatfix, encode_navsatfix
from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.cli.main import main
from beam_comfort_ros.core.errors import DataError
from beam_comfort_ros.core.geo import EARTH_RADIUS_M, bearing_deg, destination, distance_m
from beam_comfort_ros.core.spectra import PiecewisePowerLaw
from beam_comfort_ros.core.synth import synth_fix, synthesize


@pytest.mark.parametrize("frame_id", ["", "gnss", "a_longer_frame_id"])
def test_navsatfix_codec_equals_rclpy(frame_id):
    data = encode_navsatfix(1_700_000_001_250_000_000, frame_id, 52.123456789, -3.25, 97.5,
                            status=1, service=5, position_covariance=tuple(range(9)),
                            position_covariance_type=2)
    msg = deserialize_message(data, NavSatFix)
    assert msg.header.stamp.sec == 1_700_000_001 and msg.header.stamp.nanosec == 250_000_000
    assert msg.header.frame_id == frame_id and msg.status.status == 1
    assert msg.status.service == 5 and msg.latitude == 52.123456789
    assert msg.longitude == -3.25 and msg.altitude == 97.5
    assert list(msg.position_covariance) == list(map(float, range(9)))
    assert msg.position_covariance_type == 2
    ref = bytes(serialize_message(msg))
    d = decode_navsatfix(ref)
    assert (d.latitude_deg, d.longitude_deg, d.altitude_m, d.status, d.service) == (
        52.123456789, -3.25, 97.5, 1, 5)
    assert d.frame_id == frame_id and d.stamp_ns == 1_700_000_001_250_000_000 and d.valid
    with pytest.raises(DataError, match="too short"):
        decode_navsatfix(ref[:-8])


def test_destination_runs_the_distance_along_the_bearing():
    lat, lon = destination(52.0, 10.0, 90.0, [0.0, 1000.0, 111_000.0])
    assert lat[0] == pytest.approx(52.0) and lon[0] == pytest.approx(10.0)
    # haversine distance back to the origin
    p1, p2 = math.radians(52.0), np.radians(lat)
    dl = np.radians(lon - 10.0)
    h = np.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    np.testing.assert_allclose(2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(h)),
                               [0.0, 1000.0, 111_000.0], atol=1e-6)
    lat_n, _ = destination(0.0, 0.0, 0.0, [EARTH_RADIUS_M * math.pi / 2])
    assert lat_n[0] == pytest.approx(90.0)
    assert distance_m(52.0, 10.0, lat[2], lon[2]) == pytest.approx(111_000.0, rel=1e-9)
    assert bearing_deg(52.0, 10.0, lat[1], lon[1]) == pytest.approx(90.0, abs=1e-6)


def test_fix_distance_integrates_the_speed():
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=1,
                     speed_profile=([0.0, 30.0], [80.0, 50.0]))
    fix = synth_fix(rec, rate_hz=1.0)
    assert fix.stamps_ns.size == 30
    t = (fix.stamps_ns - fix.stamps_ns[0]) / 1e9
    np.testing.assert_allclose(fix.distance_m, 80.0 * t - 0.5 * t ** 2, rtol=1e-6, atol=1e-6)


def test_synth_cli_power_law_and_fix(tmp_path):
    csv = tmp_path / "pl.csv"
    csv.write_text("omega_rad_m,exponent,psd_m2_rad_m\n0.05,2.0,2e-4\n0.25,3.3\n1.0,2.2\n")
    out = tmp_path / "bag"
    assert main(["synth", str(out), "--seconds", "12", "--rate-hz", "200", "--spectrum",
                 "power-law", str(csv), "--fix", "--fix-origin", "48.1,11.5"]) == 0
    reader = BagReader(out)
    topics = reader.topics
    assert topics["/fix"].msgtype == "sensor_msgs/msg/NavSatFix"
    fixes = [decode_navsatfix(m.data) for m in reader.messages(["/fix"])]
    assert len(fixes) == 12 and fixes[0].latitude_deg == pytest.approx(48.1)
    assert main(["synth", str(tmp_path / "b2"), "--seconds", "5", "--spectrum", "fra-5"]) == 0
    assert main(["synth", str(tmp_path / "b3"), "--seconds", "5", "--spectrum", "nope"]) != 0
    assert main(["synth", str(tmp_path / "b4"), "--seconds", "5", "--spectrum",
                 "power-law"]) != 0


def test_power_law_track_has_the_power_law_spectrum():
    pl = PiecewisePowerLaw((0.05, 0.25, 1.0), (2.0, 3.3, 2.2), 2e-4)
    rec = synthesize(seconds=600.0, rate_hz=100.0, speed_mps=50.0, seed=5, noise_mps2=0.0,
                     spatial_psd=pl)
    z = rec.front_z_m
    dx = 50.0 / 100.0
    n = 1024
    segs = np.lib.stride_tricks.sliding_window_view(z, n)[::n // 2]
    w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)
    p = np.mean(np.abs(np.fft.rfft((segs - segs.mean(1, keepdims=True)) * w, axis=1)) ** 2, 0)
    p = 2 * p * dx / np.sum(w * w) / (2 * np.pi)
    om = 2 * np.pi * np.fft.rfftfreq(n, dx)
    sel = (om > 0.1) & (om < 2.0)
    ratio = p[sel] / pl(om[sel])
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.05)
