"""Bags from anywhere are bounded: a chunk that declares or decompresses past
``MAX_CHUNK_BYTES`` is refused with a note naming its byte offset, reading goes on with the
next chunk, and memory and time stay those of a clean bag of the same messages.

Each replay runs in its own process, so that its peak resident memory
(``resource.getrusage``) is its own. The 1 GiB of zeros is compressed streaming (about 32 KB
of zstd); the test never holds the uncompressed bytes.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from mcap_bombs import insert_chunk, zstd_zeros

from beam_comfort_ros.bag.reader import MAX_CHUNK_BYTES, BagReader
from beam_comfort_ros.cli.synth import write_bag
from beam_comfort_ros.core.synth import synthesize

GIB = 1 << 30
SETS = ["estimation.window_s=12", "estimation.segment_s=2"]
#: generous bounds (a clean replay of this bag takes about 65 MB and 1 s here; before the
#: cap, the 1 GiB bomb took 1.09 GB and 30 s)
MAX_RSS_MB = 300.0

_JOB = r"""
import json, resource, sys, time
t0 = time.perf_counter()
from beam_comfort_ros.cli.replay import load_settings, replay
result = replay(sys.argv[1], sys.argv[2], load_settings(None, sys.argv[3:]), plots=False,
                jobs=1)
print(json.dumps({"wall_s": time.perf_counter() - t0,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _replay(bag: Path, out: Path) -> tuple[dict, dict]:
    proc = subprocess.run([sys.executable, "-c", _JOB, str(bag), str(out), *SETS],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> tuple[Path, dict, dict]:
    root = tmp_path_factory.mktemp("clean")
    rec = synthesize(seconds=20.0, rate_hz=1000.0, seed=3, a_v_m_rad=6e-7)
    bag = write_bag(rec, root / "clean.mcap", bare_mcap=True)
    figures, summary = _replay(bag, root / "out")
    assert summary["timeline"]
    return bag, figures, summary


@pytest.fixture(scope="module")
def gib_of_zeros() -> bytes:
    return zstd_zeros(GIB)


CASES = {
    # name: (declared size, data, summary kept, words of the note)
    "zstd bomb, 1 GiB declared": (GIB, "bomb", True,
                                  f"declares {GIB} bytes uncompressed, more than the"),
    "zstd bomb, no summary": (GIB, "bomb", False,
                              f"declares {GIB} bytes uncompressed, more than the"),
    "10 GiB declared": (10 * GIB, "bomb", True,
                        f"declares {10 * GIB} bytes uncompressed, more than the"),
    "zstd bomb, 100 KiB declared": (100 * 1024, "bomb", True,
                                    "decompresses to more than its declared 102400 bytes"),
    "1 MiB of zeros": (1 << 20, "zeros", True, "an invalid opcode 0x00 at byte 0 of its "
                       "1048576 decompressed bytes; 0 messages read before it"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_hostile_chunk_is_refused_and_the_rest_replays(clean, gib_of_zeros, tmp_path: Path,
                                                       case: str) -> None:
    bag, clean_figures, clean_summary = clean
    declared, kind, summary, words = CASES[case]
    data = gib_of_zeros if kind == "bomb" else zstd_zeros(1 << 20)
    hostile = tmp_path / "hostile.mcap"
    offset = insert_chunk(bag, hostile, compressed=data, uncompressed_size=declared,
                          after=1, summary=summary)
    assert hostile.stat().st_size < bag.stat().st_size + 100_000
    figures, got = _replay(hostile, tmp_path / "out")
    notes = [n for n in got["notes"] if f"chunk at byte {offset}" in n]
    assert len(notes) == 1 and words in notes[0], got["notes"]
    # every clean message was read and the outputs are those of the clean bag
    assert got["inputs"] == clean_summary["inputs"]
    assert got["timeline"] == clean_summary["timeline"]
    assert got["final"] == clean_summary["final"]
    assert figures["rss_mb"] < MAX_RSS_MB, (figures, clean_figures)
    assert figures["wall_s"] < max(10 * clean_figures["wall_s"], 10.0), (figures,
                                                                          clean_figures)


def test_cap_is_well_above_what_rosbag2_writes(clean) -> None:
    bag = clean[0]
    assert MAX_CHUNK_BYTES >= 256 * 1024 * 1024
    reader = BagReader(bag)
    assert reader.problems == [] and reader.message_count == 2 * 20000 + 200


def test_file_compressed_bomb_is_bounded(clean, gib_of_zeros, tmp_path: Path) -> None:
    """A recording compressed whole (rosbag2's FILE mode, ``x.mcap.zstd``) followed by a
    frame of 1 GiB of zeros: decompression stops at 1000 x the file's size (or 256 MiB), the
    note says so, and the recording replays as the clean one, in bounded memory and time."""
    import zstandard

    bag, clean_figures, clean_summary = clean
    hostile = tmp_path / "hostile.mcap.zstd"
    hostile.write_bytes(zstandard.ZstdCompressor().compress(bag.read_bytes()) + gib_of_zeros)
    figures, got = _replay(hostile, tmp_path / "out")
    size = hostile.stat().st_size
    assert any(f"{hostile}: decompresses to more than 1000 times its {size} compressed "
               "bytes" in n for n in got["notes"]), got["notes"]
    assert got["inputs"] == clean_summary["inputs"]
    assert got["timeline"] == clean_summary["timeline"]
    assert figures["rss_mb"] < MAX_RSS_MB, (figures, clean_figures)
    assert figures["wall_s"] < max(10 * clean_figures["wall_s"], 10.0), (figures,
                                                                          clean_figures)
