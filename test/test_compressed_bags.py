"""Compressed rosbag2 bags (``ros2 bag record --compression-mode file|message
--compression-format zstd``), in MCAP and sqlite3 storage: they replay as their plain twin;
damaged, truncated and bomb-like files are bounded and reported."""

from __future__ import annotations

import gc
import json
import shutil
import sqlite3
from pathlib import Path

import pytest
import yaml
import zstandard
from sqlite3_bags import convert_to_sqlite3

from beam_comfort_ros.bag import compression as compression_module
from beam_comfort_ros.bag.compression import CompressedBag, decompress_file
from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.bag.storage import is_bag, open_bag, resolve_bag
from beam_comfort_ros.bag.writer import BagWriter
from beam_comfort_ros.cli.main import main
from beam_comfort_ros.cli.synth import write_bag
from beam_comfort_ros.core.errors import BagError
from beam_comfort_ros.core.synth import synthesize

SETS = ["--set", "estimation.window_s=12", "--set", "estimation.segment_s=2"]
INFO = "rosbag2_bagfile_information"


def _zstd(data: bytes) -> bytes:
    return zstandard.ZstdCompressor().compress(data)


def _set_compression(bag: Path, mode: str, fmt: str = "zstd",
                     files: list[str] | None = None) -> None:
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())
    doc[INFO]["compression_format"] = fmt
    doc[INFO]["compression_mode"] = mode
    if files is not None:
        doc[INFO]["relative_file_paths"] = files
    (bag / "metadata.yaml").write_text(yaml.safe_dump(doc))


def file_compressed(src: Path, out: Path) -> Path:
    """``src`` as rosbag2 writes it with ``--compression-mode file``: each storage file
    compressed whole into ``<name>.zstd``, the metadata saying so."""
    shutil.copytree(src, out)
    names = []
    for rel in yaml.safe_load((out / "metadata.yaml").read_text())[INFO]["relative_file_paths"]:
        plain = out / rel
        (out / f"{rel}.zstd").write_bytes(_zstd(plain.read_bytes()))
        plain.unlink()
        names.append(f"{rel}.zstd")
    _set_compression(out, "FILE", files=names)
    return out


def message_compressed_mcap(src: Path, out: Path) -> Path:
    """``src`` (MCAP) as rosbag2 writes it with ``--compression-mode message``."""
    reader = BagReader(src)
    with BagWriter(out, compression="none") as bag:
        for name, info in reader.topics.items():
            bag.add_topic(name, info.msgtype)
        for m in reader.messages():
            bag.write(m.topic, _zstd(m.data), m.log_time_ns)
    _set_compression(out, "MESSAGE")
    return out


def message_compressed_sqlite3(src: Path, out: Path) -> Path:
    """``src`` in sqlite3 storage with ``--compression-mode message``."""
    convert_to_sqlite3(src, out)
    db = next(out.glob("*.db3"))
    con = sqlite3.connect(db)
    rows = con.execute("SELECT id, data FROM messages").fetchall()
    con.executemany("UPDATE messages SET data = ? WHERE id = ?",
                    [(_zstd(data), i) for i, data in rows])
    con.commit()
    con.close()
    _set_compression(out, "MESSAGE")
    return out


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("compressed")
    rec = synthesize(seconds=30.0, rate_hz=200.0, seed=7, a_v_m_rad=6e-7)
    mcap = write_bag(rec, root / "mcap")
    db3 = convert_to_sqlite3(mcap, root / "sqlite3")
    return {
        "mcap": mcap,
        "sqlite3": db3,
        "mcap-file": file_compressed(mcap, root / "mcap-file"),
        "sqlite3-file": file_compressed(db3, root / "sqlite3-file"),
        "mcap-message": message_compressed_mcap(mcap, root / "mcap-message"),
        "sqlite3-message": message_compressed_sqlite3(mcap, root / "sqlite3-message"),
    }


def _summary(bag: Path, out: Path, *extra: str) -> dict:
    assert main(["replay", str(bag), "--out", str(out), "--no-plots", *SETS, *extra]) == 0
    return json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("kind", ["mcap-file", "sqlite3-file", "mcap-message",
                                  "sqlite3-message"])
def test_compressed_bag_replays_as_its_plain_twin(bags, tmp_path: Path, kind: str) -> None:
    plain = _summary(bags["mcap"], tmp_path / "plain")
    jobs = "2" if kind.endswith("file") else "1"
    packed = _summary(bags[kind], tmp_path / kind, "--jobs", jobs)
    assert plain["timeline"] and len(plain["timeline"]) >= 10
    for key in ("positions_m", "final", "timeline", "inputs", "notes"):
        assert packed[key] == plain[key], key
    # the summary names the bag's own (compressed) files, not the temporary ones
    assert [Path(f).parent for f in packed["bag"]["files"]] == [bags[kind]]
    if kind.endswith("file"):
        assert all(f.endswith(".zstd") for f in packed["bag"]["files"])


@pytest.mark.parametrize("kind", ["mcap-file", "sqlite3-file", "mcap-message",
                                  "sqlite3-message"])
def test_messages_and_batches_are_the_plain_payloads(bags, kind: str) -> None:
    plain = open_bag(bags["mcap"])
    packed = open_bag(bags[kind])
    assert isinstance(packed, CompressedBag)
    assert packed.message_count == plain.message_count == 12300
    assert packed.start_time_ns == plain.start_time_ns
    assert packed.duration_ns == plain.duration_ns
    want = [(m.topic, m.log_time_ns, m.data) for m in plain.messages()]
    assert [(m.topic, m.log_time_ns, m.data) for m in packed.messages()] == want
    got = sorted((b.topic, int(t), d) for b in packed.message_batches()
                 for t, d in zip(b.log_times_ns, b.datas, strict=True))
    assert got == sorted(want)
    assert packed.problems == []


def test_single_zstd_files_and_folder_scans(bags, tmp_path: Path) -> None:
    """A lone ``x.mcap.zstd`` or ``x.db3.zstd`` is a bag (storage from the name, checked on
    the decompressed bytes); a folder without metadata.yaml reads its .zstd files too."""
    plain = [(m.topic, m.log_time_ns, m.data) for m in open_bag(bags["mcap"]).messages()]
    for kind in ("mcap-file", "sqlite3-file"):
        src = next(bags[kind].glob("*.zstd"))
        lone = tmp_path / kind / src.name
        lone.parent.mkdir()
        shutil.copy(src, lone)
        assert is_bag(lone)
        assert resolve_bag(lone).compression is not None
        assert [(m.topic, m.log_time_ns, m.data) for m in open_bag(lone).messages()] == plain
        folder = tmp_path / f"{kind}-folder"
        folder.mkdir()
        shutil.copy(src, folder / src.name)
        reader = open_bag(folder)
        assert [(m.topic, m.log_time_ns, m.data) for m in reader.messages()] == plain
        assert reader.problems == [f"{folder}: no metadata.yaml; reading {src.name}"]
    # named .zstd but holding a plain MCAP (the last file of a stopped recording): read as is
    odd = tmp_path / "plain.mcap.zstd"
    shutil.copy(next(bags["mcap"].glob("*.mcap")), odd)
    assert [(m.topic, m.log_time_ns, m.data) for m in open_bag(odd).messages()] == plain


def test_the_temporary_files_go_with_the_reader(bags) -> None:
    reader = open_bag(bags["sqlite3-file"])
    assert isinstance(reader, CompressedBag)
    inner_files = reader.inner.files
    folder = inner_files[0].parent
    assert folder.is_dir() and folder.name.startswith("beam-comfort-unzstd-")
    assert next(reader.messages()).topic
    del reader
    gc.collect()
    assert not folder.exists()


def test_unknown_compression_is_a_one_line_error(bags, tmp_path: Path) -> None:
    for i, (mode, fmt, words) in enumerate((
            ("FILE", "lz4", "compression_format 'lz4' is not supported, only zstd"),
            ("everything", "zstd", "compression_mode 'everything' is not one rosbag2 "
                                   "writes"))):
        bag = tmp_path / f"bag{i}"
        shutil.copytree(bags["mcap"], bag)
        _set_compression(bag, mode, fmt)
        with pytest.raises(BagError, match=str(bag / "metadata.yaml")) as err:
            open_bag(bag)
        assert words in str(err.value) and "\n" not in str(err.value)
    # "file", as ros2 bag record takes it on the command line, is read like FILE
    bag = tmp_path / "lower"
    shutil.copytree(bags["mcap-file"], bag)
    _set_compression(bag, "file")
    assert open_bag(bag).message_count == 12300


def test_damaged_messages_are_dropped_and_counted(bags, tmp_path: Path, capsys) -> None:
    bag = tmp_path / "damaged"
    shutil.copytree(bags["sqlite3-message"], bag)
    con = sqlite3.connect(next(bag.glob("*.db3")))
    front = con.execute("SELECT id FROM topics WHERE name = '/journal_box/front/imu'"
                        ).fetchone()[0]
    ids = [r[0] for r in con.execute(
        "SELECT id FROM messages WHERE topic_id = ? ORDER BY timestamp LIMIT 5", (front,))]
    con.execute(f"UPDATE messages SET data = x'28b52ffd0000' WHERE id IN "
                f"({','.join(map(str, ids[:3]))})")
    # a frame that declares 2 GiB: refused from its header, nothing decompressed
    huge = b"\x28\xb5\x2f\xfd\xc0\x58" + (2 << 30).to_bytes(8, "little") + b"\x01\x00\x00"
    con.executemany("UPDATE messages SET data = ? WHERE id = ?",
                    [(huge, i) for i in ids[3:]])
    con.commit()
    con.close()
    reader = open_bag(bag)
    got = list(reader.messages(["/journal_box/front/imu"]))
    assert len(got) == 6000 - 5
    assert len(reader.problems) == 1
    assert reader.problems[0].startswith(
        "topic /journal_box/front/imu: 5 compressed messages could not be decompressed and "
        "are dropped, e.g. ")
    out = tmp_path / "o"
    summary = _summary(bag, out)
    assert summary["inputs"]["/journal_box/front/imu"]["used"] == 6000 - 5
    assert any("5 compressed messages could not be decompressed" in n
               for n in summary["notes"])


def test_truncated_compressed_file_reads_what_it_holds(bags, tmp_path: Path) -> None:
    """A FILE-compressed recording cut short (a copy interrupted): the part before the cut
    is replayed, and a note says where the stream ended."""
    bag = tmp_path / "cut"
    shutil.copytree(bags["mcap-file"], bag)
    src = next(bag.glob("*.zstd"))
    data = src.read_bytes()
    src.write_bytes(data[:len(data) * 2 // 3])
    summary = _summary(bag, tmp_path / "o")
    plain = _summary(bags["mcap"], tmp_path / "plain")
    used = summary["inputs"]["/journal_box/front/imu"]["used"]
    assert 0 < used < plain["inputs"]["/journal_box/front/imu"]["used"]
    assert summary["timeline"] and summary["timeline"][0] == plain["timeline"][0]
    assert f"{src}: the file ends at byte {len(data) * 2 // 3} inside zstd frame 1 (cut " \
        "short); the " in summary["notes"][0], summary["notes"]
    # the reader's own note on the MCAP names the bag's file, not the temporary copy
    assert summary["notes"][1].startswith(f"{src} (decompressed): truncated at byte ")
    assert "beam-comfort-unzstd" not in json.dumps(summary)


def test_file_bombs_are_bounded(bags, tmp_path: Path) -> None:
    """A compressed file with a second frame of 1 GiB of zeros stops at 1000 x its size
    (or 256 MiB), and one whose frame declares 10 GiB is not decompressed at all;
    the clean messages before are read."""
    src = next(bags["mcap-file"].glob("*.zstd"))
    clean = src.read_bytes()
    zeros = zstandard.ZstdCompressor().compressobj()
    block = bytes(1 << 24)
    bomb_frame = b"".join(zeros.compress(block) for _ in range(64)) + zeros.flush()
    assert len(bomb_frame) < 1 << 20
    bomb = tmp_path / "bomb.mcap.zstd"
    bomb.write_bytes(clean + bomb_frame)
    reader = open_bag(bomb)
    assert sum(1 for _ in reader.messages()) == 12300
    size = bomb.stat().st_size
    assert any(f"decompresses to more than 1000 times its {size} compressed bytes; only its "
               f"first {max(1000 * size, 256 << 20)} bytes are read" in p
               for p in reader.problems), reader.problems
    declared = tmp_path / "declared.mcap.zstd"
    declared.write_bytes(b"\x28\xb5\x2f\xfd\xc0\x58" + (10 << 30).to_bytes(8, "little")
                         + b"\x01\x00\x00")
    with pytest.raises(BagError, match="its zstd frame declares 10737418240 bytes") as err:
        open_bag(declared)
    assert "no file could be decompressed" in str(err.value)


def test_decompression_stops_at_the_free_space(bags, tmp_path: Path) -> None:
    src = next(bags["mcap-file"].glob("*.zstd"))
    plain = next(bags["mcap"].glob("*.mcap")).read_bytes()
    free = compression_module._SPARE_BYTES + 1000
    # rosbag2's frame says its size: refused from the header
    problem = decompress_file(src, tmp_path / "a.mcap", free_bytes=free)
    assert problem == (f"{src}: its zstd frame declares {len(plain)} bytes, more than the "
                       f"{free} bytes free in {tmp_path}; not read")
    assert not (tmp_path / "a.mcap").exists()
    # a frame that does not say it: stopped at the limit
    stream = zstandard.ZstdCompressor().compressobj()
    unsized = tmp_path / "unsized.mcap.zstd"
    unsized.write_bytes(stream.compress(plain) + stream.flush())
    problem = decompress_file(unsized, tmp_path / "b.mcap", free_bytes=free)
    assert problem == (f"{unsized}: decompresses to more than the {free} bytes free in "
                       f"{tmp_path}; only its first 1000 bytes are read")
    assert (tmp_path / "b.mcap").read_bytes() == plain[:1000]
    assert decompress_file(unsized, tmp_path / "whole.mcap") is None
    assert (tmp_path / "whole.mcap").read_bytes() == plain


def test_frame_walk_finds_every_cut_and_the_declared_size(tmp_path: Path) -> None:
    """RFC 8878 headers: the content size a frame declares (1-, 2-, 4-byte fields, single
    segment or not) equals what zstandard reads; a file cut at any byte but a frame's end is
    reported, one cut at a frame's end is whole frames."""
    from beam_comfort_ros.bag.compression import walk_frames

    cctx = zstandard.ZstdCompressor()
    for n in (0, 10, 255, 256, 300, 65791, 70000, 1 << 20):
        frame = cctx.compress(bytes(range(256)) * (n // 256) + bytes(n % 256))
        path = tmp_path / "one.zstd"
        path.write_bytes(frame)
        with open(path, "rb") as fh:
            assert walk_frames(fh, len(frame)) == (zstandard.frame_content_size(frame), None)
    parts = [cctx.compress(b"first frame " * 50),
             (0x184D2A53).to_bytes(4, "little") + (5).to_bytes(4, "little") + b"skip!",
             zstandard.ZstdCompressor(write_checksum=True).compress(b"x" * 100_000)]
    data = b"".join(parts)
    ends = {sum(len(p) for p in parts[:i]) for i in range(1, 4)}
    path = tmp_path / "cut.zstd"
    for cut in range(1, len(data) + 1):
        path.write_bytes(data[:cut])
        with open(path, "rb") as fh:
            first, problem = walk_frames(fh, cut)
        assert (problem is None) == (cut in ends), (cut, problem)
        if cut >= 7:  # magic, descriptor, a 2-byte size: the header is whole
            assert first == 600
    garbage = tmp_path / "garbage.zstd"
    garbage.write_bytes(parts[0] + b"not zstd at all")
    with open(garbage, "rb") as fh:
        assert walk_frames(fh, garbage.stat().st_size)[1] == (
            f"byte {len(parts[0])} is not the start of a zstd frame (after 1 whole frames)")


def test_campaign_finds_lone_zstd_files(bags, tmp_path: Path) -> None:
    from beam_comfort_ros.cli.campaign import bag_labels, find_bags

    shutil.copytree(bags["sqlite3-message"], tmp_path / "train" / "old_run")
    shutil.copy(next(bags["mcap-file"].glob("*.zstd")), tmp_path / "train" / "run_0.mcap.zstd")
    (tmp_path / "train" / "notes.txt.zstd").write_bytes(_zstd(b"not a bag"))
    found = find_bags([str(tmp_path)])
    assert sorted(p.relative_to(tmp_path).as_posix() for p in found) == [
        "train/old_run", "train/run_0.mcap.zstd"]
    assert sorted(bag_labels(found).values()) == ["old_run", "run_0"]
