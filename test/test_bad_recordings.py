"""Bad recordings through ``beam-comfort replay`` and ``beam-comfort play``: a truncated MCAP
(cut mid-chunk), a corrupt chunk, no journal-box topics, a wrong message type on the expected
topics, an empty bag, a directory without ``metadata.yaml``. Each is either processed as far
as it is readable, with exactly what was skipped said, or stopped with one line naming the
file and the problem; never a traceback; exit codes as documented in ``cli/main.py``
(0 ok, 1 data error, 2 usage or parameter error, 130 interrupted)."""

from __future__ import annotations

import json
import shutil
import signal
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import BEAM_COMFORT, ros_env

from beam_comfort_ros.bag import cdr
from beam_comfort_ros.bag.writer import BagWriter
from beam_comfort_ros.cli import main as cli_main
from beam_comfort_ros.cli.synth import write_bag
from beam_comfort_ros.core.synth import synthesize

FRONT, REAR, SPEED = "/journal_box/front/imu", "/journal_box/rear/imu", "/speed"
DOMAIN = 45


@pytest.fixture
def domain_id() -> int:
    return DOMAIN


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory) -> Path:
    """30 s of synthetic journal boxes at 200 Hz (several chunks)."""
    path = tmp_path_factory.mktemp("bags") / "good"
    write_bag(synthesize(seconds=30.0, rate_hz=200.0, seed=5), path)
    return path


def mcap_of(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def chunk_table(mcap_path: Path) -> list[tuple[int, int, int]]:
    """``(start offset, length, messages)`` of every chunk, from the summary's chunk indexes
    and the message index records of the intact file."""
    from mcap.reader import SeekingReader

    with open(mcap_path, "rb") as fh:
        summary = SeekingReader(fh).get_summary()
        data = mcap_path.read_bytes()
    out = []
    for ci in summary.chunk_indexes:
        n = 0
        for offset in ci.message_index_offsets.values():
            op, _length = struct.unpack_from("<BQ", data, offset)
            assert op == 0x07
            (records_len,) = struct.unpack_from("<I", data, offset + 9 + 2)
            n += records_len // 16
        out.append((ci.chunk_start_offset, ci.chunk_length, n))
    return out


def replay(bag: Path, out: Path, capsys, *extra: str) -> tuple[int, str, dict | None]:
    """Run ``beam-comfort replay`` in-process; (exit code, stderr, summary.json or None)."""
    code = cli_main.main(["replay", str(bag), "--out", str(out), "--no-plots", *extra])
    err = capsys.readouterr().err
    summary = out / "summary.json"
    return code, err, json.loads(summary.read_text()) if summary.exists() else None


def one_error_line(err: str, command: str, path: Path) -> str:
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith(f"beam-comfort {command}: error:")]
    assert len(lines) == 1, err
    assert str(path) in lines[0], lines[0]
    return lines[0]


def read_counts(summary: dict) -> dict[str, int]:
    return {t: v["messages"] for t, v in summary["inputs"].items()}


# -- truncated -------------------------------------------------------------------------------
def test_replay_truncated_mid_chunk_reads_every_chunk_before_the_cut(good_bag, tmp_path,
                                                                      capsys) -> None:
    chunks = chunk_table(mcap_of(good_bag))
    assert len(chunks) >= 4
    cut_chunk = 3
    start, length, _ = chunks[cut_chunk]
    bag = tmp_path / "cut"
    shutil.copytree(good_bag, bag)
    path = mcap_of(bag)
    with open(path, "r+b") as fh:
        fh.truncate(start + length // 2)
    code, err, summary = replay(bag, tmp_path / "out", capsys)
    assert code == 0, err
    assert "Traceback" not in err
    expected = sum(n for _, _, n in chunks[:cut_chunk])
    assert sum(read_counts(summary).values()) == expected
    notes = " ".join(summary["notes"])
    assert f"truncated at byte {start + length // 2}" in notes
    assert f"read {expected} messages" in notes
    assert "truncated" in err and str(path) in err
    assert summary["timeline"], "the readable part gives outputs"


def test_replay_truncated_in_its_first_chunk_says_so(good_bag, tmp_path, capsys) -> None:
    """Cut before any message could be read: the error is the damage (where, what was
    read), not a wrong choice of topics."""
    chunks = chunk_table(mcap_of(good_bag))
    start, length, _ = chunks[0]
    bag = tmp_path / "cut"
    shutil.copytree(good_bag, bag)
    with open(mcap_of(bag), "r+b") as fh:
        fh.truncate(start + length // 2)
    assert cli_main.main(["replay", str(bag), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "--front-topic" not in err
    assert f"truncated at byte {start + length // 2}" in err and "read 0 messages" in err


def test_play_truncated_says_so_and_exits_0(good_bag, tmp_path) -> None:
    chunks = chunk_table(mcap_of(good_bag))
    bag = tmp_path / "cut"
    shutil.copytree(good_bag, bag)
    with open(mcap_of(bag), "r+b") as fh:
        fh.truncate(chunks[1][0] + chunks[1][1] // 2)
    proc = subprocess.run([BEAM_COMFORT, "play", str(bag), "--rate", "50", "--quiet",
                           "--wait-for-subscribers", "0"], env=ros_env(DOMAIN),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "truncated" in proc.stderr and str(bag) in proc.stderr


# -- corrupt chunk ---------------------------------------------------------------------------
def test_replay_skips_a_corrupt_chunk_and_counts_its_messages(good_bag, tmp_path,
                                                               capsys) -> None:
    chunks = chunk_table(mcap_of(good_bag))
    bad = 2
    start, length, lost = chunks[bad]
    bag = tmp_path / "corrupt"
    shutil.copytree(good_bag, bag)
    path = mcap_of(bag)
    data = bytearray(path.read_bytes())
    mid = start + length // 2
    data[mid:mid + 256] = bytes(range(256))  # inside the compressed records
    path.write_bytes(bytes(data))
    code, err, summary = replay(bag, tmp_path / "out", capsys)
    assert code == 0, err
    assert "Traceback" not in err
    total = sum(n for _, _, n in chunks)
    assert sum(read_counts(summary).values()) == total - lost
    notes = " ".join(summary["notes"])
    assert f"chunk at byte {start}" in notes and f"{lost} messages lost" in notes
    # the hole in the data is a gap: segments across it are dropped, and said so
    assert summary["inputs"][FRONT]["segments_dropped"].get("gap", 0) >= 1


def test_play_skips_a_corrupt_chunk_and_says_so(good_bag, tmp_path) -> None:
    chunks = chunk_table(mcap_of(good_bag))
    start, length, lost = chunks[0]
    bag = tmp_path / "corrupt"
    shutil.copytree(good_bag, bag)
    path = mcap_of(bag)
    data = bytearray(path.read_bytes())
    mid = start + length // 2
    data[mid:mid + 256] = bytes(256)
    path.write_bytes(bytes(data))
    proc = subprocess.run([BEAM_COMFORT, "play", str(bag), "--rate", "50", "--quiet",
                           "--wait-for-subscribers", "0"], env=ros_env(DOMAIN),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"chunk at byte {start}" in proc.stderr, proc.stderr
    assert f"{lost} messages lost" in proc.stderr


# -- topics and types ------------------------------------------------------------------------
def test_replay_without_journal_box_topics_stops_with_one_line(tmp_path, capsys) -> None:
    bag = tmp_path / "speed_only"
    with BagWriter(bag) as w:
        w.add_topic(SPEED, cdr.TWIST_STAMPED_TYPE)
        for i in range(50):
            t = 1_700_000_000_000_000_000 + i * 100_000_000
            w.write(SPEED, cdr.encode_twist_stamped(t, "base_link", 80.0), t)
    code, err, _ = replay(bag, tmp_path / "out", capsys)
    assert code == 1
    line = one_error_line(err, "replay", bag)
    assert FRONT in line and REAR in line and SPEED in line  # what is missing, what is there


def test_replay_wrong_type_on_the_journal_box_topics(tmp_path, capsys) -> None:
    bag = tmp_path / "wrong_type"
    n = 2000
    with BagWriter(bag) as w:
        for topic in (FRONT, REAR):
            w.add_topic(topic, cdr.TWIST_STAMPED_TYPE)
        for i in range(n):
            t = 1_700_000_000_000_000_000 + i * 5_000_000
            for topic in (FRONT, REAR):
                w.write(topic, cdr.encode_twist_stamped(t, "x", 1.0), t)
    code, err, summary = replay(bag, tmp_path / "out", capsys)
    assert code == 1
    one_error_line(err, "replay", bag)
    notes = " ".join(summary["notes"])
    for topic in (FRONT, REAR):
        assert f"topic {topic} has type {cdr.TWIST_STAMPED_TYPE}, expected {cdr.IMU_TYPE}" \
            in notes
        assert summary["inputs"][topic]["dropped"] == {"wrong_type": n}
        assert summary["inputs"][topic]["used"] == 0


def test_replay_payloads_that_are_not_the_declared_type_are_counted(tmp_path,
                                                                    capsys) -> None:
    """Imu schema, but 10 % of the front payloads are TwistStamped bytes."""
    rec = synthesize(seconds=20.0, rate_hz=200.0, seed=2)
    stamps = np.round(rec.imu_stamps_s * 1e9).astype(np.int64)
    front = cdr.encode_imu_batch(stamps, "f", rec.front_mps2)
    rear = cdr.encode_imu_batch(stamps, "r", rec.rear_mps2)
    bad = set(range(0, stamps.size, 10))
    bag = tmp_path / "mixed"
    with BagWriter(bag) as w:
        w.add_topic(FRONT, cdr.IMU_TYPE)
        w.add_topic(REAR, cdr.IMU_TYPE)
        w.add_topic(SPEED, cdr.TWIST_STAMPED_TYPE)
        for i, t in enumerate(stamps.tolist()):
            w.write(FRONT, cdr.encode_twist_stamped(t, "f", 1.0) if i in bad else front[i], t)
            w.write(REAR, rear[i], t)
        for t, v in zip(np.round(rec.speed_stamps_s * 1e9).astype(np.int64).tolist(),
                        rec.speed_mps, strict=True):
            w.write(SPEED, cdr.encode_twist_stamped(t, "b", float(v)), t)
    code, err, summary = replay(bag, tmp_path / "out", capsys)
    assert "Traceback" not in err
    front_in = summary["inputs"][FRONT]
    assert front_in["messages"] == stamps.size
    assert front_in["dropped"] == {"undecodable": len(bad)}
    assert front_in["used"] == stamps.size - len(bad)
    assert any("undecodable" in n for n in summary["notes"])
    assert code in (0, 1)


# -- empty and incomplete bags -----------------------------------------------------------------
def test_replay_empty_bag_stops_with_one_line(tmp_path, capsys) -> None:
    bag = tmp_path / "empty"
    with BagWriter(bag) as w:
        w.add_topic(FRONT, cdr.IMU_TYPE)
        w.add_topic(REAR, cdr.IMU_TYPE)
    code, err, summary = replay(bag, tmp_path / "out", capsys)
    assert code == 1
    one_error_line(err, "replay", bag)
    assert summary is None or summary["timeline"] == []


def test_replay_bag_without_any_topic(tmp_path, capsys) -> None:
    bag = tmp_path / "nothing"
    with BagWriter(bag):
        pass
    code, err, _ = replay(bag, tmp_path / "out", capsys)
    assert code == 1
    one_error_line(err, "replay", bag)


def test_play_empty_bag_exits_cleanly(tmp_path) -> None:
    bag = tmp_path / "empty"
    with BagWriter(bag) as w:
        w.add_topic(FRONT, cdr.IMU_TYPE)
    proc = subprocess.run([BEAM_COMFORT, "play", str(bag), "--quiet",
                           "--wait-for-subscribers", "0"], env=ros_env(DOMAIN),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr


def test_replay_directory_without_metadata_reads_the_mcap_and_says_so(good_bag, tmp_path,
                                                                      capsys) -> None:
    bag = tmp_path / "no_meta"
    shutil.copytree(good_bag, bag)
    (bag / "metadata.yaml").unlink()
    code, err, summary = replay(bag, tmp_path / "out", capsys)
    assert code == 0, err
    total = sum(n for _, _, n in chunk_table(mcap_of(good_bag)))
    assert sum(read_counts(summary).values()) == total
    assert any("no metadata.yaml" in n for n in summary["notes"])
    assert "no metadata.yaml" in err


def _unreadable_is_one_line_error(tool: str, path: Path, tmp_path: Path) -> str:
    """``beam-comfort TOOL PATH`` exits 1 with one error line naming PATH; that line."""
    args = [BEAM_COMFORT, tool, str(path)] + (["--out", str(tmp_path / "o")]
                                              if tool == "replay" else ["--quiet"])
    proc = subprocess.run(args, env=ros_env(DOMAIN), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 1, proc.stderr
    return one_error_line(proc.stderr, tool, path)


@pytest.mark.parametrize("tool", ["replay", "play"])
def test_directory_without_metadata_or_mcap_is_a_one_line_error(tool: str, tmp_path) -> None:
    bag = tmp_path / "not_a_bag"
    bag.mkdir()
    (bag / "notes.txt").write_text("x")
    line = _unreadable_is_one_line_error(tool, bag, tmp_path)
    assert "metadata.yaml" in line


@pytest.mark.parametrize("tool", ["replay", "play"])
@pytest.mark.parametrize("content", [b"", b"not an mcap file at all"])
def test_not_an_mcap_file_is_a_one_line_error(tool: str, content: bytes, tmp_path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    _unreadable_is_one_line_error(tool, path, tmp_path)


@pytest.mark.parametrize("tool", ["replay", "play"])
def test_missing_path_is_a_one_line_error(tool: str, tmp_path) -> None:
    path = tmp_path / "nowhere"
    _unreadable_is_one_line_error(tool, path, tmp_path)


# -- exit codes ------------------------------------------------------------------------------
def test_parameter_error_exits_2(good_bag, tmp_path, capsys) -> None:
    code = cli_main.main(["replay", str(good_bag), "--out", str(tmp_path / "o"),
                          "--set", "car.mass_kg=-5"])
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err and "car.mass_kg" in err


def test_play_bad_rate_exits_2(good_bag) -> None:
    proc = subprocess.run([BEAM_COMFORT, "play", str(good_bag), "--rate", "0", "--quiet"],
                          env=ros_env(DOMAIN), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "--rate" in proc.stderr


def _stderr_until(proc: subprocess.Popen, marker: str, timeout_s: float) -> str:
    """What ``proc`` wrote to its stderr pipe until ``marker`` (or the timeout, or its end)."""
    import os
    import select

    buf = b""
    fd = proc.stderr.fileno()
    end = time.monotonic() + timeout_s
    while marker.encode() not in buf and time.monotonic() < end:
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            buf += chunk
    return buf.decode(errors="replace")


def test_play_interrupted_exits_130(good_bag, tmp_path) -> None:
    proc = subprocess.Popen([BEAM_COMFORT, "play", str(good_bag), "--quiet",
                             "--wait-for-subscribers", "0"], env=ros_env(DOMAIN),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # interrupted while it plays: it says so one second into the playback (nobody
        # listens here), however long a loaded machine takes to start it
        early = _stderr_until(proc, "playing anyway", 60.0)
        assert "playing anyway" in early and proc.poll() is None, early
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
        err = early + err
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(10)
    assert proc.returncode == 130, err
    assert "Traceback" not in err


def test_replay_of_a_box_whose_first_stamps_are_zeros(tmp_path, capsys) -> None:
    """A driver publishing before its clock was set: the front box's first 3 stamps are 0,
    then ROS-epoch stamps. The replay hung (every boundary from 1 s on was settled one by
    one); once that was fixed, the distance ran from 0 s at the first speed (1.4e11 m) and the
    figures counted time from 0. Now: the outputs, distance and start of the clean
    recording."""
    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=1)
    imu = np.round(rec.imu_stamps_s * 1e9).astype(np.int64)
    sp = np.round(rec.speed_stamps_s * 1e9).astype(np.int64)
    summaries = []
    for name, front in (("clean", imu), ("zeros", np.concatenate(([0, 0, 0], imu[3:])))):
        with BagWriter(tmp_path / name) as w:
            w.add_topic(FRONT, cdr.IMU_TYPE)
            w.add_topic(REAR, cdr.IMU_TYPE)
            w.add_topic(SPEED, cdr.TWIST_STAMPED_TYPE)
            w.write_many(FRONT, cdr.encode_imu_batch(front, "f", rec.front_mps2), imu)
            w.write_many(REAR, cdr.encode_imu_batch(imu, "r", rec.rear_mps2), imu)
            w.write_many(SPEED, cdr.encode_twist_stamped_batch(sp, "b", rec.speed_mps), sp)
        code, _, summary = replay(tmp_path / name, tmp_path / f"out_{name}", capsys)
        assert code == 0 and summary is not None
        summaries.append(summary)
    clean, zeros = summaries
    assert zeros["bag"]["first_stamp_s"] == clean["bag"]["first_stamp_s"] == imu[0] / 1e9
    assert [t["stamp_s"] for t in zeros["timeline"]] == [t["stamp_s"] for t in clean["timeline"]]
    assert zeros["final"]["distance_m"] == pytest.approx(clean["final"]["distance_m"],
                                                         rel=1e-3)
    assert zeros["inputs"][FRONT]["segments_dropped"] == {"duplicate": 1}
