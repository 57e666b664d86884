"""Inputs that used to be accepted without a word: a fit band beyond what the sample rate
supports, an output directory in use, a recording too short for an estimate."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from beam_comfort_ros.cli.main import main
from beam_comfort_ros.core.band import USABLE_FRACTION, usable_band
from beam_comfort_ros.core.errors import ParameterError
from beam_comfort_ros.ros import diagnostics as d


# -- the band rule -----------------------------------------------------------------------------
def test_band_within_the_rate_is_kept() -> None:
    used = usable_band((1.0, 30.0), 500.0)
    assert used.band_hz == (1.0, 30.0) and used.note == ""
    # exactly at the usable top: kept
    assert usable_band((1.0, 30.0), 30.0 / USABLE_FRACTION).note == ""


def test_band_above_the_rate_is_clipped_with_a_note() -> None:
    used = usable_band((1.0, 30.0), 10.0)
    assert used.band_hz == (1.0, 4.0)  # 40 % of 10 Hz
    assert "[1, 30]" in used.note and "[1, 4]" in used.note and "Nyquist 5 Hz" in used.note


def test_band_wholly_above_the_rate_leaves_nothing() -> None:
    used = usable_band((5.0, 30.0), 10.0)
    assert used.band_hz is None and "nothing to fit" in used.note


@pytest.mark.parametrize("band, rate", [((3.0, 1.0), 10.0), ((1.0, 30.0), 0.0),
                                        ((1.0, float("nan")), 10.0)])
def test_band_bad_arguments(band, rate) -> None:
    with pytest.raises(ParameterError):
        usable_band(band, rate)


def test_fit_status_warns_on_a_clipped_band() -> None:
    snap = d.FitSnapshot(6e-7, (5e-7, 7e-7), 29, 29, 0.1, dof=50.0,
                         band_note=usable_band((1.0, 30.0), 10.0).note)
    report = d.fit_status("n", snap)
    assert report.level == d.WARN and "clipped to [1, 4] Hz" in report.message
    assert any(k == "fit band" for k, _ in report.values)


def _synth(path: Path, seconds: float, rate_hz: float) -> None:
    assert main(["synth", str(path), "--a-v", "6e-7", "--seconds", str(seconds),
                 "--rate-hz", str(rate_hz), "--seed", "1"]) == 0


def test_slow_imu_replay_clips_the_band_and_says_so(tmp_path: Path) -> None:
    """A 10 Hz recording against the default 30 Hz band: the note is in summary.json, and
    the clipped fit's interval holds the A_v the recording was made with (the unclipped fit,
    reaching into the anti-alias roll-off, read 4.8e-7 [4.2e-7, 5.5e-7] for this seed)."""
    _synth(tmp_path / "bag", 90.0, 10.0)
    assert main(["replay", str(tmp_path / "bag"), "--out", str(tmp_path / "o"),
                 "--no-plots"]) == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    notes = [n for n in summary["notes"] if "clipped" in n]
    assert len(notes) == 1 and "[1, 4] Hz" in notes[0]
    lo, hi = summary["final"]["a_v_ci95"]
    assert lo <= 6e-7 <= hi


def test_band_with_nothing_usable_gives_no_output_and_says_why(tmp_path: Path,
                                                               capsys) -> None:
    _synth(tmp_path / "bag", 40.0, 10.0)
    rc = main(["replay", str(tmp_path / "bag"), "--out", str(tmp_path / "o"), "--no-plots",
               "--set", "estimation.band_hz=[5,30]"])
    assert rc == 1
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert any("nothing to fit" in n for n in summary["notes"]), summary["notes"]
    assert "nothing to fit" in capsys.readouterr().err


# -- a recording too short -----------------------------------------------------------------------
def test_short_recording_names_the_segment_limit(tmp_path: Path, capsys) -> None:
    _synth(tmp_path / "bag", 5.0, 200.0)
    assert main(["replay", str(tmp_path / "bag"), "--out", str(tmp_path / "o"),
                 "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "3 Welch segments" in err and "more than 6 s of data" in err
    assert "up to 7 s as outputs fall on the publish_period_s=1 s grid" in err
    assert "too few segments in the window (2 < 3)" in err
    assert "never completed" not in err
    # the limit as stated: 6 s exactly is not enough, a sample more is
    for seconds, code in ((6.0, 1), (6.01, 0)):
        _synth(tmp_path / f"bag{seconds}", seconds, 200.0)
        assert main(["replay", str(tmp_path / f"bag{seconds}"), "--out",
                     str(tmp_path / f"o{seconds}"), "--no-plots"]) == code, seconds


# -- output directory in use -------------------------------------------------------------------
def test_out_dir_in_use_is_refused_without_overwrite(tmp_path: Path, capsys) -> None:
    _synth(tmp_path / "bag", 8.0, 200.0)
    out = tmp_path / "o"
    args = ["replay", str(tmp_path / "bag"), "--out", str(out), "--no-plots"]
    assert main(args) == 0
    first = (out / "summary.json").read_bytes()
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert str(out) in err and "--overwrite" in err and "\n" not in err
    assert (out / "summary.json").read_bytes() == first  # untouched
    # with --overwrite: the outputs of the earlier run are replaced, stale ones removed
    (out / "a_v.png").write_bytes(b"stale")
    (out / "mine.txt").write_text("kept")
    assert main([*args, "--overwrite"]) == 0
    assert not (out / "a_v.png").exists()  # --no-plots: the old plot is not left behind
    assert (out / "mine.txt").read_text() == "kept"
    assert json.loads((out / "summary.json").read_text())["timeline"]


def test_overwrite_keeps_the_earlier_outputs_when_the_replay_is_refused(
        tmp_path: Path, capsys) -> None:
    """--overwrite replaces an earlier replay's outputs only once the new one can run: a
    mistyped option, a missing baseline, a bag that cannot be read or lacks a journal box
    leave them as they were."""
    _synth(tmp_path / "bag", 8.0, 200.0)
    out = tmp_path / "o"
    args = ["replay", str(tmp_path / "bag"), "--out", str(out), "--no-plots"]
    assert main(args) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    refused = [
        [*args, "--overwrite", "--baseline", str(tmp_path / "no_such_run")],
        [*args, "--overwrite", "--jobs", "3"],
        [*args, "--overwrite", "--front-topic", "/speed"],
        [*args, "--overwrite", "--rear-topic", "/no/such/topic"],
        ["replay", str(tmp_path / "no_such_bag"), "--out", str(out), "--no-plots",
         "--overwrite"],
    ]
    for call in refused:
        assert main(call) in (1, 2), call
        capsys.readouterr()
        now = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
        assert now == before, call
        assert (out / "comfort").is_dir(), call


def test_out_dir_empty_or_new_is_fine_and_a_file_is_refused(tmp_path: Path, capsys) -> None:
    _synth(tmp_path / "bag", 8.0, 200.0)
    (tmp_path / "empty").mkdir()
    assert main(["replay", str(tmp_path / "bag"), "--out", str(tmp_path / "empty"),
                 "--no-plots"]) == 0
    (tmp_path / "file").write_text("x")
    assert main(["replay", str(tmp_path / "bag"), "--out", str(tmp_path / "file"),
                 "--no-plots", "--overwrite"]) == 2
    assert "is a file" in capsys.readouterr().err
