"""Synthetic recordings: track statistics, kinematics, and the bag written by the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from beam_comfort_ros.cli.main import main
from beam_comfort_ros.core.errors import DataError, ParameterError
from beam_comfort_ros.core.synth import (
    G_MPS2,
    load_speed_profile,
    synthesize,
    track_realisation,
)
from beam_comfort_ros.core.track_spectrum import ORE_LOW_A_V_M_RAD, band_sigma_m


def test_track_band_sigma_matches_the_spec_check_value():
    """One-sided integral over wavelengths 3-25 m: sigma = 0.98 mm for ORE low."""
    rng = np.random.default_rng(11)
    tr = track_realisation(200_000.0, ORE_LOW_A_V_M_RAD, 5.0, rng)
    n = tr.z_m.size
    spec = np.fft.rfft(tr.z_m)
    om = 2 * np.pi * np.arange(spec.size) / (n * tr.dx_m)
    band = (om >= 2 * np.pi / 25) & (om <= 2 * np.pi / 3)
    var = 2 * np.sum(np.abs(spec[band]) ** 2) / n ** 2
    assert np.sqrt(var) == pytest.approx(0.98e-3, rel=0.03)
    assert np.sqrt(var) == pytest.approx(band_sigma_m(ORE_LOW_A_V_M_RAD, 3.0, 25.0), rel=0.03)


def test_rear_is_front_delayed_by_l_over_v():
    # l / v = 13 / 65 = 0.2 s = 40 samples at 200 Hz
    rec = synthesize(seconds=20.0, rate_hz=200.0, speed_mps=65.0, noise_mps2=0.0, seed=2)
    np.testing.assert_allclose(rec.rear_mps2[40:], rec.front_mps2[:-40], rtol=0, atol=1e-9)
    assert np.max(np.abs(rec.front_mps2 - G_MPS2)) > 0.1  # not trivially equal


def test_specific_force_at_rest_level_and_noise():
    rec = synthesize(a_v_m_rad=1e-30, seconds=20.0, rate_hz=200.0, speed_mps=50.0,
                     noise_mps2=0.05, seed=3)
    assert np.mean(rec.front_mps2) == pytest.approx(G_MPS2, abs=0.005)
    assert np.std(rec.front_mps2) == pytest.approx(0.05, rel=0.05)


def test_acceleration_is_second_time_derivative_with_varying_speed():
    """A sinusoidal feature under a strong ramp (20 -> 70 m/s in 10 s): the recorded
    acceleration equals d^2 z(s(t))/dt^2 from finite differences, z'' v^2 + z' a included."""
    rate = 2000.0
    rec = synthesize(a_v_m_rad=1e-30, seconds=10.0, rate_hz=rate,
                     speed_profile=([0.0, 10.0], [20.0, 70.0]), noise_mps2=0.0, seed=4,
                     feature_wavelength_m=20.0, feature_amplitude_m=1e-3)
    z = rec.front_z_m
    fd = (z[2:] - 2 * z[1:-1] + z[:-2]) * rate ** 2
    acc = rec.front_mps2[1:-1] - G_MPS2
    rms = np.sqrt(np.mean(acc ** 2))
    assert np.sqrt(np.mean((fd - acc) ** 2)) < 2e-3 * rms
    # the z' a term is needed: its rms (A k a / sqrt 2) is several times the tolerance above
    k = 2 * np.pi / 20.0
    assert 1e-3 * k * 5.0 / np.sqrt(2) > 3 * 2e-3 * rms


def test_dropout_and_profile(tmp_path):
    csv = tmp_path / "profile.csv"
    csv.write_text("time_s,speed_mps\n0,30\n10,60\n")
    t, v = load_speed_profile(csv)
    np.testing.assert_array_equal(t, [0, 10])
    rec = synthesize(seconds=10.0, rate_hz=100.0, speed_profile=(t, v), dropouts=[(2.0, 1.0)])
    assert rec.imu_stamps_s.size == 900
    assert np.max(np.diff(rec.imu_stamps_s)) == pytest.approx(1.01, abs=1e-6)
    np.testing.assert_allclose(rec.speed_mps, 30 + 3 * np.arange(100) / 10.0)
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,speed_mps\n0,30\n0,40\n")
    with pytest.raises(DataError):
        load_speed_profile(bad)
    with pytest.raises(ParameterError):
        synthesize(seconds=-1.0)


def _read(path):
    from beam_comfort_ros.bag.cdr import decode_imu_batch, decode_twist_stamped_batch
    from beam_comfort_ros.bag.reader import BagReader

    reader = BagReader(path)
    msgs = {}
    for m in reader.messages():
        msgs.setdefault(m.topic, []).append(m)
    out = {}
    for topic, items in msgs.items():
        datas = [m.data for m in items]
        log = np.array([m.log_time_ns for m in items])
        if topic.endswith("/imu"):
            out[topic] = (decode_imu_batch(datas), log)
        else:
            out[topic] = (decode_twist_stamped_batch(datas), log)
    return reader, out


def test_cli_writes_a_readable_bag(tmp_path):
    out = tmp_path / "run"
    rc = main(["synth", str(out), "--seconds", "5", "--rate-hz", "200", "--seed", "9",
               "--noise", "0.01", "--speed-mps", "70"])
    assert rc == 0
    assert (out / "metadata.yaml").exists() and (out / "run_0.mcap").exists()
    reader, msgs = _read(out)
    assert set(reader.topics) == {"/journal_box/front/imu", "/journal_box/rear/imu",
                                  "/speed"}
    rec = synthesize(seconds=5.0, rate_hz=200.0, seed=9, noise_mps2=0.01, speed_mps=70.0)
    front, log = msgs["/journal_box/front/imu"]
    assert len(log) == 1000
    np.testing.assert_array_equal(front.accel_mps2[:, 2], rec.front_mps2)
    np.testing.assert_array_equal(front.stamps_ns, log)  # header stamp = log time
    assert set(front.frame_ids) == {"journal_box_front"}
    rear, _ = msgs["/journal_box/rear/imu"]
    np.testing.assert_array_equal(rear.accel_mps2[:, 2], rec.rear_mps2)
    speed, slog = msgs["/speed"]
    assert len(slog) == 50
    np.testing.assert_allclose(speed.linear_mps[:, 0], 70.0)
    # messages in time order over all topics
    all_times = [m.log_time_ns for m in reader.messages()]
    assert all_times == sorted(all_times)


def test_cli_bare_mcap_and_dropout(tmp_path):
    out = tmp_path / "run.mcap"
    assert main(["synth", str(out), "--seconds", "4", "--rate-hz", "100", "--bare-mcap",
                 "--dropout", "1:0.5"]) == 0
    assert out.is_file()
    _, msgs = _read(out)
    assert len(msgs["/journal_box/front/imu"][1]) == 350


def test_cli_speed_profile_and_existing_output(tmp_path, capsys):
    csv = tmp_path / "ramp.csv"
    csv.write_text("time_s,speed_mps\n0,40\n4,80\n")
    out = tmp_path / "ramp"
    assert main(["synth", str(out), "--seconds", "4", "--rate-hz", "100",
                 "--speed-profile", str(csv)]) == 0
    _, msgs = _read(out)
    speed, _ = msgs["/speed"]
    np.testing.assert_allclose(speed.linear_mps[:, 0], 40 + 10 * np.arange(40) / 10.0)
    # writing over an existing bag is refused with a one-line usage error, not a traceback
    capsys.readouterr()
    assert main(["synth", str(out), "--seconds", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error" in err and "--overwrite" in err, err


@pytest.mark.parametrize(("options", "words"), [
    (["--seed", "-1"], "--seed=-1: must be an integer >= 0"),
    (["--start-stamp", "nan"], "--start-stamp=nan: must be a number of seconds"),
    (["--start-stamp", "inf"], "--start-stamp=inf: must be"),
    (["--start-stamp", "1e20"], "--start-stamp=1e+20: must be"),
    (["--start-stamp", "-1"], "within [0, 2147483557]"),
    (["--seconds", "1", "--start-stamp", "2147483647"], "within [0, 2147483646]"),
    (["--seconds", "nan"], "--seconds=nan: must be a finite number > 0 s"),
    (["--rate-hz", "inf"], "--rate-hz=inf: must be a finite number > 0 Hz"),
    (["--rate-hz", "1e9"], "--rate-hz=1000000000.0: 90 s at 1e+09 Hz is 9e+10 samples per "
     "channel, more than the 5e+06 synth writes"),
    (["--seconds", "1e9"], "--seconds=1000000000.0: 1e+09 s at 500 Hz is 5e+11 samples"),
    (["--fix", "--fix-rate-hz", "1e9"], "--fix-rate-hz=1000000000.0: 90 s at 1e+09 Hz is "
     "9e+10 fixes"),
    (["--body-positions", "20"], "--body-positions='20': every position must lie within the "
     "car [0, 13] m"),
    (["--body-positions", "1,nan"], "--body-positions='1,nan'"),
    (["--body-positions", "15", "--set", "car.length_m=14"], "[0, 14] m"),
    (["--body-positions", "5", "--car-length-m", "14", "--set", "car.length_m=abc"],
     "car.length_m='abc': must be a number"),
    # the default length given on purpose disagrees too
    (["--body-positions", "5", "--car-length-m", "13", "--set", "car.length_m=20"],
     "car.length_m='20': disagrees with --car-length-m 13"),
])
def test_cli_option_errors_name_the_option_and_exit_2(tmp_path, capsys, options, words):
    out = tmp_path / "run"
    assert main(["synth", str(out), *options]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert "comfort.positions_m" not in err
    assert not out.exists()


def test_cli_start_stamp_at_the_edges_of_the_range(tmp_path):
    from beam_comfort_ros.cli.synth import MAX_SAMPLES
    from beam_comfort_ros.core.stamps import SEC_MAX

    assert SEC_MAX == 2**31 - 1 and MAX_SAMPLES == 5_000_000
    for stamp in ("0", str(SEC_MAX - 1)):
        out = tmp_path / f"run_{stamp}"
        assert main(["synth", str(out), "--seconds", "1", "--rate-hz", "50",
                     "--start-stamp", stamp]) == 0
        _, msgs = _read(out)
        front, _ = msgs["/journal_box/front/imu"]
        assert front.stamps_ns[0] == int(stamp) * 10**9


@pytest.mark.parametrize(("options", "words"), [
    # the /fix options without --fix, each given with its default value too
    (["--fix-rate-hz", "1"], "--fix-rate-hz=1.0: sets the /fix topic, which only --fix writes"),
    (["--fix-rate-hz", "5"], "--fix-rate-hz=5.0: sets the /fix topic"),
    (["--fix-origin", "52,10"], "--fix-origin='52,10': sets the /fix topic"),
    (["--fix-origin", "48.1,11.5"], "--fix-origin='48.1,11.5': sets the /fix topic"),
    (["--fix-bearing-deg", "60"], "--fix-bearing-deg=60.0: sets the /fix topic"),
    # --a-v with a spectrum that has its own level, also at the ORE-mid default
    (["--a-v", "6e-7", "--spectrum", "ore-high"],
     "--a-v=6e-07: sets the level of --spectrum ore only; --spectrum ore-high has its own"),
    (["--a-v", "1e-6", "--spectrum", "ore-mid"], "--spectrum ore-mid has its own"),
    (["--a-v", "1e-6", "--spectrum", "fra-5"], "--spectrum fra-5 has its own"),
    (["--a-v", "1e-6", "--spectrum", "china-hsr"], "--spectrum china-hsr has its own"),
    # a dropout that removes no sample: after the end, at the end, before the start
    (["--dropout", "100:5", "--seconds", "90"],
     "--dropout='100:5': lies outside the 90 s recording"),
    (["--seconds", "4", "--dropout", "1:0.5", "--dropout", "4:1"],
     "--dropout='4:1': lies outside the 4 s recording"),
    (["--dropout=-10:5"], "--dropout='-10:5': lies outside"),
    # half of the periodic irregularity
    (["--feature-wavelength-m", "20"], "--feature-wavelength-m=20.0: the periodic "
     "irregularity needs both"),
    (["--feature-amplitude-m", "0.001"], "--feature-amplitude-m=0.001: the periodic"),
])
def test_cli_refuses_options_it_would_ignore(tmp_path, capsys, options, words):
    out = tmp_path / "run"
    assert main(["synth", str(out), *options]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("beam-comfort synth: error: "), err
    assert words in err, err
    assert not out.exists()


def test_cli_refuses_a_v_with_a_power_law_spectrum(tmp_path, capsys):
    csv = tmp_path / "pl.csv"
    csv.write_text("omega_rad_m,exponent,psd_m2_rad_m\n0.05,2.0,2e-4\n0.25,3.3\n")
    out = tmp_path / "run"
    assert main(["synth", str(out), "--seconds", "2", "--rate-hz", "100", "--a-v", "6e-7",
                 "--spectrum", "power-law", str(csv)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"--a-v=6e-07: sets the level of --spectrum ore only; --spectrum power-law {csv} " \
        "has its own" in err, err
    assert not out.exists()


def test_cli_takes_the_options_where_they_are_used(tmp_path, capsys):
    """The options refused elsewhere work where the recording uses them, at their default
    values too."""
    from beam_comfort_ros.bag.navsat import decode_navsatfix
    from beam_comfort_ros.bag.reader import BagReader

    base = ["--seconds", "4", "--rate-hz", "100"]
    out = tmp_path / "fix"
    assert main(["synth", str(out), *base, "--fix", "--fix-rate-hz", "1", "--fix-origin",
                 "52,10", "--fix-bearing-deg", "60"]) == 0
    fixes = [decode_navsatfix(m.data) for m in BagReader(out).messages(["/fix"])]
    assert len(fixes) == 4 and fixes[0].latitude_deg == pytest.approx(52.0)
    assert main(["synth", str(tmp_path / "fix2"), *base, "--fix", "--fix-rate-hz", "2"]) == 0
    assert BagReader(tmp_path / "fix2").topics["/fix"].message_count == 8
    # --a-v with the default spectrum, given or not
    assert main(["synth", str(tmp_path / "ore"), *base, "--a-v", "1e-6"]) == 0
    assert main(["synth", str(tmp_path / "ore2"), *base, "--a-v", "1e-6", "--spectrum",
                 "ore"]) == 0
    assert "A_v = 1e-06 m rad" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "named"), *base, "--spectrum", "ore-high"]) == 0
    # a dropout partly beyond the end removes the samples up to the end
    assert main(["synth", str(tmp_path / "drop"), *base, "--dropout", "3.5:5"]) == 0
    _, msgs = _read(tmp_path / "drop")
    assert len(msgs["/journal_box/front/imu"][1]) == 350
    assert "warning" not in capsys.readouterr().err


def test_cli_help_still_shows_the_defaults(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for words in ("fix rate, Hz (default 1); needs --fix", "(default 52,10); needs --fix",
                  "(default 60); needs --fix", "(default 6e-7, ORE mid)"):
        assert words in text, words


def test_cli_existing_out_is_a_usage_error_that_says_how_to_proceed(tmp_path, capsys):
    base = ["--seconds", "2", "--rate-hz", "100"]
    # an empty directory is taken, as a new one
    out = tmp_path / "empty"
    out.mkdir()
    assert main(["synth", str(out), *base]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["empty_0.mcap", "metadata.yaml"]
    capsys.readouterr()
    # a bag in it: --overwrite replaces it
    assert main(["synth", str(out), *base]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert f"OUT='{out}': holds a bag (empty_0.mcap, metadata.yaml); choose another path " \
        "or pass --overwrite to replace it" in err, err
    assert main(["synth", str(out), *base, "--seed", "3", "--overwrite"]) == 0
    assert "seed 3" in capsys.readouterr().err
    # other files: not a bag, --overwrite does not help
    (out / "notes.txt").write_text("x")
    for extra in ([], ["--overwrite"]):
        assert main(["synth", str(out), *base, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert f"OUT='{out}': directory is in use and holds files that are not a bag's " \
            "(notes.txt)" in err and "remove them" in err, err
    assert (out / "notes.txt").exists() and (out / "metadata.yaml").exists()
    # a file where the bag directory should be
    assert main(["synth", str(out / "notes.txt"), *base]) == 2
    assert "is a file, not a bag directory" in capsys.readouterr().err
    # --bare-mcap: an existing file only with --overwrite, never a directory
    mcap = tmp_path / "run.mcap"
    assert main(["synth", str(mcap), *base, "--bare-mcap"]) == 0
    capsys.readouterr()
    assert main(["synth", str(mcap), *base, "--bare-mcap"]) == 2
    assert f"OUT='{mcap}': already exists; choose another path or pass --overwrite" \
        in capsys.readouterr().err
    assert main(["synth", str(mcap), *base, "--bare-mcap", "--overwrite"]) == 0
    assert main(["synth", str(out), *base, "--bare-mcap", "--overwrite"]) == 2
    assert "is a directory; --bare-mcap writes one .mcap file" in capsys.readouterr().err


def test_cli_warns_of_speeds_the_estimator_drops(tmp_path, capsys):
    from beam_comfort_ros.core.params import MAX_SPEED_MPS

    assert MAX_SPEED_MPS == 200.0
    base = ["--seconds", "2", "--rate-hz", "200"]
    assert main(["synth", str(tmp_path / "fast"), *base, "--speed-mps", "250"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[1].startswith("beam-comfort synth: wrote "), err
    assert err[0].startswith("beam-comfort synth: warning: --speed-mps 250 m/s is above "
                             "200 m/s (720 km/h), the highest speed the estimator takes"), err
    assert (tmp_path / "fast" / "metadata.yaml").exists()  # written all the same
    csv = tmp_path / "ramp.csv"
    csv.write_text("time_s,speed_mps\n0,150\n2,250\n")
    assert main(["synth", str(tmp_path / "ramp"), *base, "--speed-profile", str(csv)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2, err
    assert err[0].startswith(f"beam-comfort synth: warning: --speed-profile {csv}: /speed "
                             f"reaches 245 m/s at 1.9 s, above 200 m/s"), err
    assert "(high_speed; 9 of 20 speed samples)" in err[0], err
    # at the limit, below it, and by default: no warning
    csv.write_text("time_s,speed_mps\n0,150\n2,200\n")
    for i, speed in enumerate((["--speed-mps", "200"], ["--speed-profile", str(csv)], [])):
        assert main(["synth", str(tmp_path / f"ok{i}"), *base, *speed]) == 0
        assert "warning" not in capsys.readouterr().err
