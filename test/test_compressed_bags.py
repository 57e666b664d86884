"""Compressed rosbag2 bags (``ros2 bag record --compression-mode file|message
--compression-format zstd``), in MCAP and sqlite3 storage: they replay as their plain twin;
damaged, truncated and bomb-like files are bounded and reported."""

from __future__ import annotations

import gc
import json
import os
import shutil
import sqlite3
import time
from pathlib import Path

import pytest
import yaml
import zstandard
from sqlite3_bags import convert_to_sqlite3

from beam_comfort_ros.bag import compression as compression_module
from beam_comfort_ros.bag.compression import CompressedBag, Decompressed, decompress_file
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
    spare = compression_module._SPARE_BYTES
    free = spare + 1000
    room = f"more than the 1000 bytes that may be used in {tmp_path} ({free} free, {spare} " \
        "kept free)"
    # rosbag2's frame says its size: refused from the header
    done = decompress_file(src, tmp_path / "a.mcap", free_bytes=free)
    assert done == Decompressed(None, f"{src}: its zstd frame declares {len(plain)} bytes, "
                                      f"{room}; not read")
    assert not (tmp_path / "a.mcap").exists()
    # a frame that does not say it: stopped at the limit
    stream = zstandard.ZstdCompressor().compressobj()
    unsized = tmp_path / "unsized.mcap.zstd"
    unsized.write_bytes(stream.compress(plain) + stream.flush())
    done = decompress_file(unsized, tmp_path / "b.mcap", free_bytes=free)
    assert done == Decompressed(tmp_path / "b.mcap", f"{unsized}: decompresses to {room}; "
                                "only its first 1000 bytes are read")
    assert (tmp_path / "b.mcap").read_bytes() == plain[:1000]
    # less free than is kept free: nothing, and no negative limit
    done = decompress_file(unsized, tmp_path / "c.mcap", free_bytes=spare // 2)
    assert done.path is None and "only its first 0 bytes are read" in str(done.problem)
    assert decompress_file(unsized, tmp_path / "whole.mcap") == \
        Decompressed(tmp_path / "whole.mcap")
    assert (tmp_path / "whole.mcap").read_bytes() == plain
    # a file that is not compressed is read where it is, not copied
    plain_file = next(bags["mcap"].glob("*.mcap"))
    assert decompress_file(plain_file, tmp_path / "d.mcap") == Decompressed(plain_file)
    assert not (tmp_path / "d.mcap").exists()


def test_everything_before_a_damaged_frame_is_kept(bags, tmp_path: Path) -> None:
    """Bytes after the last frame, a bit flipped inside a frame, a wrong content size: what
    zstd decoded before the damage is written, to the byte."""
    plain = next(bags["sqlite3"].glob("*.db3")).read_bytes()
    frame = zstandard.ZstdCompressor().compress(plain)
    # garbage after a whole frame: all of it
    src = tmp_path / "tail.db3.zstd"
    src.write_bytes(frame + b"garbage!")
    done = decompress_file(src, tmp_path / "tail.db3")
    assert (tmp_path / "tail.db3").read_bytes() == plain
    assert done.problem is not None and "a damaged zstd frame after " \
        f"{len(plain)} decompressed bytes" in done.problem
    # a block in the middle made invalid (reserved type): everything zstd gives before it
    blocks = []
    pos = 6 + (4 if frame[4] >> 6 == 2 else 8 if frame[4] >> 6 == 3 else 2)
    while True:
        header = int.from_bytes(frame[pos:pos + 3], "little")
        blocks.append(pos)
        pos += 3 + (1 if (header >> 1) & 3 == 1 else header >> 3)
        if header & 1:
            break
    assert len(blocks) > 10
    broken = bytearray(frame)
    broken[blocks[len(blocks) // 2]] |= 0b110  # block type 3: reserved
    src = tmp_path / "broken.db3.zstd"
    src.write_bytes(bytes(broken))
    obj = zstandard.ZstdDecompressor().decompressobj()
    expected = b""
    for i in range(0, len(broken), 256):
        try:
            expected += obj.decompress(bytes(broken[i:i + 256]))
        except zstandard.ZstdError:
            break
    done = decompress_file(src, tmp_path / "broken.db3")
    got = (tmp_path / "broken.db3").read_bytes()
    assert got == expected and plain.startswith(got) and len(got) >= len(plain) // 3
    assert done.problem is not None and f"after {len(got)} decompressed bytes" in done.problem
    # a sqlite3 bag with garbage after its frame replays as its plain twin
    bag = tmp_path / "bag"
    shutil.copytree(bags["sqlite3-file"], bag)
    packed = next(bag.glob("*.zstd"))
    packed.write_bytes(packed.read_bytes() + b"garbage!")
    reader = open_bag(bag)
    assert reader.message_count == 12300
    assert len(list(reader.messages())) == 12300


def test_same_names_from_two_folders_and_a_recording_killed_while_compressing(
        bags, tmp_path: Path) -> None:
    """Two listed files of the same name do not overwrite each other's copy; a folder (no
    metadata.yaml) holding both ``x_1.mcap`` and a cut ``x_1.mcap.zstd`` (rosbag2 killed
    while compressing it) reads the whole ``x_1.mcap`` once."""
    plain = [(m.topic, m.log_time_ns, m.data) for m in open_bag(bags["mcap"]).messages()]
    half = len(plain) // 2
    reader = BagReader(bags["mcap"])
    parts = [tmp_path / "a" / "rec_0.mcap", tmp_path / "b" / "rec_0.mcap"]
    for part, (lo, hi) in zip(parts, ((0, half), (half, len(plain))), strict=True):
        part.parent.mkdir()
        with BagWriter(part, bare_mcap=True) as w:
            for name, info in reader.topics.items():
                w.add_topic(name, info.msgtype)
            for topic, stamp, data in plain[lo:hi]:
                w.write(topic, data, stamp)
        part.with_name(part.name + ".zstd").write_bytes(_zstd(part.read_bytes()))
    bag = tmp_path / "bag"
    shutil.copytree(bags["mcap-file"], bag)
    _set_compression(bag, "FILE", files=["../a/rec_0.mcap.zstd", "../b/rec_0.mcap.zstd"])
    assert [(m.topic, m.log_time_ns, m.data) for m in open_bag(bag).messages()] == plain
    killed = tmp_path / "killed"
    killed.mkdir()
    shutil.copy(parts[0].with_name("rec_0.mcap.zstd"), killed / "rec_0.mcap.zstd")
    shutil.copy(parts[1], killed / "rec_1.mcap")
    cut = parts[1].with_name("rec_0.mcap.zstd").read_bytes()
    (killed / "rec_1.mcap.zstd").write_bytes(cut[:len(cut) // 2])
    reader = open_bag(killed)
    assert [(m.topic, m.log_time_ns, m.data) for m in reader.messages()] == plain
    assert reader.problems == [f"{killed}: no metadata.yaml; reading rec_0.mcap.zstd, "
                               "rec_1.mcap (rec_1.mcap.zstd left out: the same file, "
                               "compressed)"]


def test_inner_errors_and_live_notes_name_the_bag_file(bags, tmp_path: Path) -> None:
    """A decompressed file that its storage cannot open: the error names the bag's file and
    says what the decompression met; a problem added while reading names it too."""
    src = tmp_path / "bad.db3.zstd"
    src.write_bytes(_zstd(b"SQLite format 3\x00" + bytes(200)))
    with pytest.raises(BagError) as err:
        open_bag(src)
    assert str(err.value).startswith(f"{src} (decompressed): ")
    assert "beam-comfort-unzstd" not in str(err.value)
    reader = open_bag(bags["mcap-file"])
    reader.problems.append(f"{reader.inner.files[0]}: something met while reading")
    assert reader.problems[-1] == \
        f"{bags['mcap-file'] / 'mcap_0.mcap.zstd'} (decompressed): something met while reading"


def test_stale_temporary_folders_of_dead_processes_are_removed(tmp_path: Path) -> None:
    """Those of this host's dead processes only (a temporary folder may be shared)."""
    import socket
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    host = socket.gethostname()
    stale = tmp_path / f"beam-comfort-unzstd-{int(dead.stdout)}@{host}-abc"
    alive = tmp_path / f"beam-comfort-unzstd-{os.getpid()}@{host}-def"
    other = tmp_path / f"beam-comfort-unzstd-notapid@{host}-x"
    elsewhere = tmp_path / f"beam-comfort-unzstd-{int(dead.stdout)}@not-{host}-ghi"
    for folder in (stale, alive, other, elsewhere):
        folder.mkdir()
        (folder / "x.mcap").write_bytes(b"x")
    assert compression_module.remove_stale_folders(tmp_path) == [stale]
    assert not stale.exists() and alive.exists() and other.exists() and elsewhere.exists()


def test_skippable_first_empty_and_padded_files(bags, tmp_path: Path) -> None:
    plain = next(bags["mcap"].glob("*.mcap")).read_bytes()
    skip = (0x184D2A50).to_bytes(4, "little") + (3 << 20).to_bytes(4, "little") + \
        bytes(3 << 20)
    src = tmp_path / "skip.mcap.zstd"
    src.write_bytes(skip + _zstd(plain))
    done = decompress_file(src, tmp_path / "skip.mcap")
    assert done == Decompressed(tmp_path / "skip.mcap")
    assert (tmp_path / "skip.mcap").read_bytes() == plain
    with open(src, "rb") as fh:
        assert compression_module.walk_frames(fh, src.stat().st_size).skippable_bytes == \
            len(skip)
    # the padding does not count towards the 1000 x limit
    bomb = tmp_path / "padded.mcap.zstd"
    stream = zstandard.ZstdCompressor().compressobj()
    zeros = b"".join(stream.compress(bytes(1 << 24)) for _ in range(32)) + stream.flush()
    bomb.write_bytes(_zstd(plain) + skip + zeros)
    done = decompress_file(bomb, tmp_path / "padded.mcap")
    frames = bomb.stat().st_size - len(skip)
    assert done.problem is not None and f"more than 1000 times its {frames} compressed bytes" \
        in done.problem
    assert (tmp_path / "padded.mcap").stat().st_size == max(1000 * frames, 256 << 20)
    empty = tmp_path / "empty.mcap.zstd"
    empty.write_bytes(_zstd(b""))
    with pytest.raises(BagError, match="no file could be decompressed: .*empty.mcap.zstd: "
                                       "decompresses to nothing"):
        open_bag(empty)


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
            walk = walk_frames(fh, len(frame))
        assert (walk.first_declared, walk.damage) == (zstandard.frame_content_size(frame), None)
    parts = [cctx.compress(b"first frame " * 50),
             (0x184D2A53).to_bytes(4, "little") + (5).to_bytes(4, "little") + b"skip!",
             zstandard.ZstdCompressor(write_checksum=True).compress(b"x" * 100_000)]
    data = b"".join(parts)
    ends = {sum(len(p) for p in parts[:i]) for i in range(1, 4)}
    path = tmp_path / "cut.zstd"
    for cut in range(1, len(data) + 1):
        path.write_bytes(data[:cut])
        with open(path, "rb") as fh:
            walked = walk_frames(fh, cut)
        first, problem = walked.first_declared, walked.damage
        assert (problem is None) == (cut in ends), (cut, problem)
        if cut >= 7:  # magic, descriptor, a 2-byte size: the header is whole
            assert first == 600
    garbage = tmp_path / "garbage.zstd"
    garbage.write_bytes(parts[0] + b"not zstd at all")
    with open(garbage, "rb") as fh:
        assert walk_frames(fh, garbage.stat().st_size).damage == (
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


def test_sigterm_during_decompression_removes_the_temporary_folder(bags, tmp_path: Path
                                                                   ) -> None:
    """``kill PID`` of a replay while it decompresses: exit 143, its folder is gone."""
    import signal
    import subprocess
    import sys

    slow = tmp_path / "slow.mcap.zstd"
    stream = zstandard.ZstdCompressor().compressobj()
    zeros = b"".join(stream.compress(bytes(1 << 24)) for _ in range(15)) + stream.flush()
    slow.write_bytes(next(bags["mcap-file"].glob("*.zstd")).read_bytes() + zeros)
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    proc = subprocess.Popen([sys.executable, "-m", "beam_comfort_ros.cli.main", "replay",
                             str(slow), "--out", str(tmp_path / "o"), "--no-plots"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        pattern = f"beam-comfort-unzstd-{proc.pid}@*"
        for _ in range(3000):
            if list(tmp_path.glob(pattern)) or proc.poll() is not None:
                break
            time.sleep(0.002)
        assert list(tmp_path.glob(pattern)), "the replay ended before it decompressed"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert "Traceback" not in err.decode()
    assert not list(tmp_path.glob("beam-comfort-unzstd-*"))
