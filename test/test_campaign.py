"""``beam-comfort campaign``: bags x grid variants on Dask, local cluster and a real
``dask scheduler`` with ``dask worker`` processes (one of them killed mid-campaign).

Everything listens on 127.0.0.1 (checked: every listening socket of the processes, psutil):
the local cluster is made with ``host="127.0.0.1"`` and its HTTP server on a free port of
127.0.0.1; the test cluster's processes get ``--host 127.0.0.1 --no-dashboard
--dashboard-address 127.0.0.1:0`` (Dask has no configuration key for the listening host, the
flags are what sets it).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest
from sqlite3_bags import convert_to_sqlite3

from beam_comfort_ros.cli.campaign import (
    MAX_FOLDER_NAME,
    bag_files,
    bag_labels,
    check_scheduler_address,
    find_bags,
    folder_name,
    read_table,
    rows_by_run,
    split_values,
    variants,
)
from beam_comfort_ros.cli.main import main
from beam_comfort_ros.cli.synth import write_bag
from beam_comfort_ros.core.errors import BagError, ParameterError
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.synth import synthesize

SETS = ["estimation.window_s=12", "estimation.segment_s=2"]
GRID = "car.length_m=20,24"
DASK = str(Path(sys.executable).with_name("dask"))
FIGURES = ("a_v_m_rad", "speed_mps", "comfort_index_max", "sigma_d1_mm", "distance_m")
#: the HTTP server of a scheduler or worker (health, metrics) starts even with --no-dashboard,
#: on :8787 (all interfaces) by default: give it a free port of 127.0.0.1
LOCAL_ANY = "127.0.0.1:0"


def _set_args() -> list[str]:
    return [a for s in SETS for a in ("--set", s)]


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> Path:
    """Three recordings (two MCAP, one sqlite3) in nested folders, and a broken file."""
    root = tmp_path_factory.mktemp("bags")
    (root / "train_a").mkdir()
    (root / "train_b").mkdir()
    for i, where in ((1, "train_a"), (2, "train_b")):
        rec = synthesize(seconds=20.0, rate_hz=200.0, seed=i, a_v_m_rad=5e-7 * i)
        write_bag(rec, root / where / f"run{i}")
    convert_to_sqlite3(root / "train_a" / "run1", root / "train_b" / "old_run")
    (root / "train_b" / "broken.mcap").write_bytes(b"this is not an MCAP file")
    return root


def _single(bag: str, variant: str, tmp: Path) -> dict:
    """The figures of one ``beam-comfort replay`` command of the same bag with the same
    settings (a process of its own, as a user runs it)."""
    extra = [] if variant == "base" else variant.split(",")
    out = tmp / f"single_{abs(hash((bag, variant)))}"
    cmd = [sys.executable, "-m", "beam_comfort_ros.cli.main", "replay", bag, "--out", str(out),
           "--no-plots", "--jobs", "1"]
    for assignment in [*SETS, *extra]:
        cmd += ["--set", assignment]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    final = summary["final"]
    return {"a_v_m_rad": final["a_v_m_rad"], "speed_mps": final["speed_mps"],
            "comfort_index_max": max(final["comfort_index"]),
            "sigma_d1_mm": final["sigma_d1_mm"], "distance_m": final["distance_m"],
            "outputs": len(summary["timeline"]), "notes": " | ".join(summary["notes"])}


def _check_equal_to_single_replays(rows: list[dict], tmp: Path) -> None:
    for row in rows:
        if row["status"] != "ok":
            continue
        want = _single(row["bag"], row["variant"], tmp)
        for name in FIGURES:
            assert float(row[name]) == want[name], (row, name)  # bit for bit (repr in csv)
        assert int(row["outputs"]) == want["outputs"]
        assert (row["notes"] or "") == want["notes"]  # what the replay noted, in the table


def test_grid_values_and_bag_discovery(bags: Path, tmp_path: Path) -> None:
    assert split_values("20,24") == ["20", "24"]
    assert split_values("[0,6.5],[0, 13]") == ["[0,6.5]", "[0, 13]"]
    names, vs = variants([GRID, "speed.fixed_mps=50,70"], Settings())
    assert names == ["car.length_m", "speed.fixed_mps"]
    assert [v.name for v in vs] == [
        "car.length_m=20,speed.fixed_mps=50", "car.length_m=20,speed.fixed_mps=70",
        "car.length_m=24,speed.fixed_mps=50", "car.length_m=24,speed.fixed_mps=70"]
    assert dict(vs[-1].values) == {"car.length_m": 24.0, "speed.fixed_mps": 70.0}
    for bad, words in (("car.length_m=20,,24", "no empty value"),
                       ("car.length_m=20,20", "given twice"),
                       ("car.mass_kg=10000,1e4", "10000 and 1e4 are the same value"),
                       ("structure.rigid=true,True", "true and True are the same value"),
                       ("comfort.positions_m=[0,6.5],[0.0, 6.50]", "are the same value"),
                       ("car.lenght_m=20", "car.lenght_m"),
                       ("car.length_m=-3", "car.length_m")):
        with pytest.raises(ParameterError, match=words):
            variants([bad], Settings())
    found = find_bags([str(bags)])
    assert [p.relative_to(bags).as_posix() for p in found] == [
        "train_a/run1", "train_b/broken.mcap", "train_b/old_run", "train_b/run2"]
    labels = bag_labels(found)
    assert sorted(labels.values()) == ["broken", "old_run", "run1", "run2"]
    twins = bag_labels([bags / "a" / "x", bags / "b" / "x.mcap"])
    assert sorted(twins.values()) == ["a__x", "b__x"]
    # the output folder is not searched (its runs hold comfort/ bags)
    out = bags / "train_a" / "campaign_out"
    (out / "runs" / "r").mkdir(parents=True)
    (out / "runs" / "r" / "metadata.yaml").write_text("x")
    try:
        assert find_bags([str(bags)], exclude=out) == found
    finally:
        import shutil

        shutil.rmtree(out)


def test_usage_errors(bags: Path, tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "o")
    assert main(["campaign", str(bags), "--out", out, "--grid", "car.length_m=1,x"]) == 2
    assert "car.length_m" in capsys.readouterr().err
    assert main(["campaign", str(tmp_path / "nothing"), "--out", out]) == 1
    assert "no such file or directory" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["campaign", str(empty), "--out", out]) == 1
    assert "no bag found" in capsys.readouterr().err
    assert main(["campaign", str(bags), "--out", out, "--workers", "0"]) == 2
    assert main(["campaign", str(bags), "--out", out, "--scheduler", "tcp://127.0.0.1:9",
                 "--workers", "2"]) == 2
    assert main(["campaign", str(bags), "--out", out, "--scheduler", "127.0.0.1:9"]) == 2


def test_unreachable_scheduler_is_a_one_line_error(bags: Path, tmp_path: Path, capsys,
                                                   monkeypatch) -> None:
    import beam_comfort_ros.cli.campaign as module

    monkeypatch.setattr(module, "CONNECT_TIMEOUT_S", 1.0)
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    assert main(["campaign", str(bags / "train_a"), "--out", str(tmp_path / "o"),
                 "--scheduler", address]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"beam-comfort campaign: error: cannot connect to the Dask "
                          f"scheduler {address}")


def test_local_cluster_campaign_resume_and_force(bags: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "campaign"
    args = ["campaign", str(bags), "--out", str(out), "--grid", GRID, *_set_args(),
            "--workers", "2", "--no-plots"]
    assert main(args) == 1  # the broken bag's runs failed, the others are done
    err = capsys.readouterr().err
    assert "4 bags x 2 variants = 8 runs; 0 already done, 8 to run" in err
    assert "on local cluster, 2 workers" in err
    rows = read_table(out / "campaign.csv")
    assert list(rows[0]) == ["bag", "variant", "status", "error", "car.length_m", "a_v_m_rad",
                             "speed_mps", "comfort_index_max", "sigma_d1_mm", "distance_m",
                             "outputs", "notes"]
    assert len(rows) == 8 and len(rows_by_run(rows)) == 8
    failed = [r for r in rows if r["status"] == "failed"]
    assert [Path(r["bag"]).name for r in failed] == ["broken.mcap"] * 2
    assert all("not an MCAP file" in r["error"] for r in failed)
    assert all(r["a_v_m_rad"] == "" for r in failed)
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 6 and all(r["error"] == "" and int(r["outputs"]) > 0 for r in ok)
    assert {r["car.length_m"] for r in rows} == {"20.0", "24.0"}
    assert all(r["sigma_d1_mm"] == "" and r["distance_m"] == "" for r in failed)
    assert all(float(r["distance_m"]) > 0 and float(r["sigma_d1_mm"]) > 0 for r in ok)
    _check_equal_to_single_replays(rows, tmp_path)
    # the sqlite3 twin gives the MCAP bag's figures
    by = {(Path(r["bag"]).name, r["variant"]): r for r in rows}
    for v in ("car.length_m=20", "car.length_m=24"):
        for name in FIGURES:
            assert by[("old_run", v)][name] == by[("run1", v)][name]
    table = pq.read_table(out / "campaign.parquet").to_pylist()
    assert [t["bag"] for t in table] == [r["bag"] for r in rows]
    for t, r in zip(table, rows, strict=True):
        for name in FIGURES:
            assert (t[name] is None and r[name] == "") or t[name] == float(r[name])
    assert (out / "campaign.png").stat().st_size > 1000
    run_dir = out / "runs" / "run2" / "car.length_m=24"
    assert json.loads((run_dir / "summary.json").read_text())["timeline"]
    assert (run_dir / "comfort" / "metadata.yaml").is_file()

    # a second call skips what is done (the failed runs are tried again)
    stamp = (run_dir / "summary.json").stat().st_mtime_ns
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "8 runs; 6 already done, 2 to run" in err
    assert (run_dir / "summary.json").stat().st_mtime_ns == stamp
    assert read_table(out / "campaign.csv") == rows
    # --force redoes every run, with the same figures, each in an emptied folder
    (run_dir / "sections.geojson").write_text("{}")  # left by an earlier bag with a fix topic
    (run_dir / "comfort_heatmap.png").write_bytes(b"old plot")
    (run_dir.parent / "notes.txt").write_text("not a run's file")
    assert main([*args, "--force"]) == 1
    assert "8 runs; 0 already done, 8 to run" in capsys.readouterr().err
    assert (run_dir / "summary.json").stat().st_mtime_ns != stamp
    assert not (run_dir / "sections.geojson").exists()
    assert not (run_dir / "comfort_heatmap.png").exists()
    assert (run_dir.parent / "notes.txt").read_text() == "not a run's file"
    again = read_table(out / "campaign.csv")
    assert [{k: v for k, v in r.items()} for r in again] == rows
    # another --set is another campaign: nothing is taken from the runs done before
    assert main(["campaign", str(bags / "train_a"), "--out", str(out), "--grid", GRID,
                 "--set", "estimation.window_s=10", "--set", "estimation.segment_s=2",
                 "--workers", "1", "--no-plots"]) == 0
    assert "2 runs; 0 already done, 2 to run" in capsys.readouterr().err


def test_bag_labels_are_unique_for_every_bag_path(tmp_path: Path) -> None:
    d = tmp_path / "d"
    cases = (
        ([d / "v1" / "run7", d / "v1" / "run7.mcap"], ["run7", "run7.mcap"]),
        ([d / "x.mcap", d / "x.db3"], ["x.mcap", "x.db3"]),
        ([d / "a" / "x", d / "b" / "x", d / "a__x"], None),
        ([d / "a" / "x.mcap", d / "b" / "x.db3", d / "a__x.mcap", d / "a" / "x"], None),
    )
    for bags, want in cases:
        labels = bag_labels(bags)
        assert list(labels) == bags
        assert len(set(labels.values())) == len(bags), labels
        if want is not None:
            assert [labels[b] for b in bags] == want
        # the same for the same bags, whatever their order
        assert bag_labels(bags[::-1]) == labels
    labels = bag_labels([d / "a" / "x", d / "b" / "x", d / "a__x"])
    assert labels[d / "b" / "x"] == "b__x"  # what is unique stays as it was
    assert labels[d / "a" / "x"].startswith("a__x~")
    assert labels[d / "a__x"].startswith("a__x~")
    # a path too long for a folder name
    deep = d / ("p" * 120) / ("q" * 120) / "x"
    labels = bag_labels([deep, d / "x"])
    assert labels[d / "x"] == "x"
    assert len(labels[deep].encode()) <= MAX_FOLDER_NAME and labels[deep].startswith("ppp")


def test_variant_folders_are_short_and_safe() -> None:
    positions = "[" + ",".join(f"{13 * i / 49:.2f}" for i in range(50)) + "]"
    assert len(positions) > 255
    names, vs = variants([f"comfort.positions_m={positions},[0,6.5,13]",
                          "car.length_m=13,14"], Settings())
    long, short = vs[0], vs[2]
    assert long.name == f"comfort.positions_m={positions},car.length_m=13"
    assert long.assignments == (f"comfort.positions_m={positions}", "car.length_m=13")
    assert len(long.folder.encode()) <= MAX_FOLDER_NAME
    assert long.folder.startswith("comfort.positions_m=[0.00,0.27,0.53")
    assert len({v.folder for v in vs}) == 4
    assert folder_name(long.name) == long.folder  # the same at every call
    # short names stay as they were
    assert short.folder == short.name == "comfort.positions_m=[0,6.5,13],car.length_m=13"
    assert [v.folder for v in variants([GRID], Settings())[1]] == [
        "car.length_m=20", "car.length_m=24"]
    assert folder_name("base") == "base"
    assert folder_name("comfort.positions_m=[0, 13]") == "comfort.positions_m=[0, 13]"
    for bad in ("a:b", "a/b", "x\\y", "..", ".", "", "tab\there", ".hidden"):
        name = folder_name(bad)
        assert name != bad and "~" in name and "/" not in name and ":" not in name, name
        assert name not in (".", "..") and not name.startswith(".")


def test_scheduler_address_is_checked_on_entry(bags: Path, tmp_path: Path, capsys) -> None:
    for good in ("tcp://127.0.0.1:8786", "tcp://scheduler.local:1", "tcp://[::1]:65535",
                 "tls://10.0.0.5:8786"):
        assert check_scheduler_address(good) == good
    out = tmp_path / "o"
    for bad, words in (("tcp://", "no HOST:PORT"), ("foo://bar", "unknown scheme 'foo'"),
                       ("tcp://127.0.0.1:99999", "port '99999' is not a number from 1 to "
                        "65535"), ("tcp://127.0.0.1:0", "port '0'"),
                       ("tcp://:8786", "no host"), ("tcp://127.0.0.1", "no port"),
                       ("tcp://127.0.0.1:", "no port"), ("tcp://host:87a", "port '87a'"),
                       ("tcp://::1:8786", "not a host name"), ("127.0.0.1:8786", "no scheme"),
                       ("tcp://127.0.0.1:8786/x", "port '8786/x'")):
        t0 = time.monotonic()
        assert main(["campaign", str(bags / "train_a"), "--out", str(out),
                     "--scheduler", bad]) == 2, bad
        assert time.monotonic() - t0 < 5.0  # rejected, not tried
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(
            f"beam-comfort campaign: error: --scheduler={bad!r}: "), err
        assert words in err[0] and err[0].endswith("expected tcp://HOST:PORT"), err
    assert not out.exists()  # nothing ran


def test_bags_of_one_name_and_a_long_variant(tmp_path: Path, capsys) -> None:
    """Bags whose labels collided (a bag folder and a bare .mcap of one name, x.mcap and x.db3,
    a/x, b/x and a__x): each its own row and folder; a grid value of 50 positions: a short
    folder, the full assignment in run.json and the csv."""
    root = tmp_path / "bags"
    names = ["v1/run7", "v1/run7.mcap", "v1/x.mcap", "v1/x.db3", "d/a/x", "d/b/x", "d/a__x"]
    a_v = {name: 3e-7 * 1.5 ** i for i, name in enumerate(names)}
    for name in names:
        rec = synthesize(seconds=20.0, rate_hz=200.0, seed=3, a_v_m_rad=a_v[name])
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        if name.endswith(".db3"):
            convert_to_sqlite3(write_bag(rec, tmp_path / "src.mcap", bare_mcap=True),
                               tmp_path / "conv", metadata_yaml=False)
            (tmp_path / "conv" / "conv_0.db3").rename(root / name)
        else:
            write_bag(rec, root / name, bare_mcap=name.endswith(".mcap"))
    bags = [str(root / name) for name in names]
    positions = "[" + ",".join(f"{13 * i / 49:.2f}" for i in range(50)) + "]"
    short = "[0,6.5,13]"
    out = tmp_path / "campaign"
    code = main(["campaign", *bags, "--out", str(out), "--grid",
                 f"comfort.positions_m={positions},{short}", *_set_args(), "--workers", "2",
                 "--no-plots"])
    err = capsys.readouterr().err
    assert code == 0, err
    rows = read_table(out / "campaign.csv")
    variant_names = [f"comfort.positions_m={positions}", f"comfort.positions_m={short}"]
    assert [(r["bag"], r["variant"]) for r in rows] == [
        (bag, v) for bag in bags for v in variant_names]
    assert len(rows_by_run(rows)) == 14 and all(r["status"] == "ok" for r in rows)
    assert json.loads(rows[0]["comfort.positions_m"]) == json.loads(positions)
    # each bag's own result (1.5 x the track level from one bag to the next)
    for r in rows:
        want = a_v[Path(r["bag"]).relative_to(root).as_posix()]
        assert abs(float(r["a_v_m_rad"]) / want - 1) < 0.15, (r["bag"], r["a_v_m_rad"])
    # each run in its own folder, with its own run.json
    docs = {}
    for path in sorted((out / "runs").glob("*/*/run.json")):
        doc = json.loads(path.read_text())
        docs[doc["row"]["bag"], doc["row"]["variant"]] = (path.parent, doc)
    assert len(docs) == 14
    labels = {folder.parent.name for folder, _ in docs.values()}
    assert len(labels) == 7 and {"v1__run7", "v1__run7.mcap", "v1__x.mcap", "v1__x.db3",
                                 "d__b__x"} < labels
    for r in rows:
        folder, doc = docs[r["bag"], r["variant"]]
        assert doc["row"]["a_v_m_rad"] == float(r["a_v_m_rad"])
        assert doc["variant"] == [r["variant"]]
        summary = json.loads((folder / "summary.json").read_text())
        if r["variant"].endswith(short):
            assert folder.name == f"comfort.positions_m={short}"  # short names as they were
            assert len(summary["final"]["comfort_index"]) == 3
        else:
            assert folder.name.startswith("comfort.positions_m=[0.00,0.27,")
            assert len(folder.name.encode()) <= MAX_FOLDER_NAME
            assert len(doc["inputs"]["settings"]["comfort.positions_m"]) == 50
            assert len(summary["final"]["comfort_index"]) == 50


def test_bag_files_are_keyed_on_size_and_mtime(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    bag.mkdir()
    meta = ("rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
            "  relative_file_paths: [b_0.mcap]\n")
    (bag / "metadata.yaml").write_text(meta)
    (bag / "b_0.mcap").write_bytes(b"12345")
    st = (bag / "b_0.mcap").stat()
    want = [["b_0.mcap", 5, st.st_mtime_ns],
            ["metadata.yaml", len(meta), (bag / "metadata.yaml").stat().st_mtime_ns]]
    assert bag_files(bag) == want
    # what else is in the folder is not the bag's (notes, an output folder put there)
    (bag / "notes.txt").write_text("x")
    (bag / "out" / "runs").mkdir(parents=True)
    (bag / "out" / "runs" / "run.json").write_text("{}")
    assert bag_files(bag) == want
    before = bag_files(bag)
    (bag / "b_0.mcap").write_bytes(b"54321")  # the same size
    os.utime(bag / "b_0.mcap", ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    assert bag_files(bag) != before
    bare = tmp_path / "x.mcap"
    bare.write_bytes(b"abc")
    assert bag_files(bare) == [["x.mcap", 3, bare.stat().st_mtime_ns]]
    with pytest.raises(BagError, match="cannot examine"):
        bag_files(tmp_path / "gone.mcap")


def _params_file(path: Path, window_s: float) -> str:
    path.write_text("beam_comfort:\n  ros__parameters:\n    estimation:\n"
                    f"      window_s: {window_s}\n      segment_s: 2.0\n")
    return str(path)


def test_resume_redoes_runs_whose_inputs_changed(tmp_path: Path, capsys) -> None:
    """A bag re-recorded in place, a params file edited in place: their runs are redone, each
    from an empty folder; what did not change is skipped and left as it is."""
    bags = tmp_path / "bags"
    bags.mkdir()
    write_bag(synthesize(seconds=20.0, rate_hz=200.0, seed=5, a_v_m_rad=4.032e-7),
              bags / "r1")
    write_bag(synthesize(seconds=20.0, rate_hz=200.0, seed=6, a_v_m_rad=6e-7),
              bags / "r2.mcap", bare_mcap=True)
    params = _params_file(tmp_path / "p.yaml", 12.0)
    out = tmp_path / "campaign"
    args = ["campaign", str(bags), "--out", str(out), "--params", params, "--workers", "2",
            "--no-plots"]
    assert main(args) == 0
    assert "2 runs; 0 already done, 2 to run\n" in capsys.readouterr().err
    first = {Path(r["bag"]).name: r for r in read_table(out / "campaign.csv")}
    r1, r2 = out / "runs" / "r1" / "base", out / "runs" / "r2" / "base"
    stamp2 = (r2 / "summary.json").stat().st_mtime_ns
    (r1 / "sections.geojson").write_text("{}")  # what an earlier run of r1 left
    (r2 / "kept.txt").write_text("r2's run is not redone")
    (r1.parent / "notes.txt").write_text("beside the run folders")

    # r1 recorded again (another track): its run alone is redone
    write_bag(synthesize(seconds=20.0, rate_hz=200.0, seed=5, a_v_m_rad=1.08e-6),
              bags / "r1", overwrite=True)
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "2 runs; 1 already done, 1 to run (1 of them because their inputs changed)" in err
    assert "campaign: 2 ok, 0 failed, 1 skipped (done before), 1 redone (inputs changed) of " \
        "2 runs" in err
    second = {Path(r["bag"]).name: r for r in read_table(out / "campaign.csv")}
    assert second["r2.mcap"] == first["r2.mcap"]
    assert float(second["r1"]["a_v_m_rad"]) > 2 * float(first["r1"]["a_v_m_rad"])
    assert not (r1 / "sections.geojson").exists() and (r1 / "summary.json").is_file()
    assert (r2 / "kept.txt").is_file() and (r2 / "summary.json").stat().st_mtime_ns == stamp2
    assert (r1.parent / "notes.txt").is_file()
    doc = json.loads((r1 / "run.json").read_text())
    assert doc["inputs"]["settings"]["estimation.window_s"] == 12.0
    assert [f[0] for f in doc["inputs"]["bag_files"]] == ["metadata.yaml", "r1_0.mcap"]

    # nothing changed: nothing to run
    assert main(args) == 0
    assert "2 runs; 2 already done, 0 to run\n" in capsys.readouterr().err

    # the params file edited in place (the same path): every run is redone
    _params_file(tmp_path / "p.yaml", 10.0)
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "2 runs; 0 already done, 2 to run (2 of them because their inputs changed)" in err
    assert not (r2 / "kept.txt").exists()
    third = {Path(r["bag"]).name: r for r in read_table(out / "campaign.csv")}
    assert third["r2.mcap"]["a_v_m_rad"] != first["r2.mcap"]["a_v_m_rad"]
    assert json.loads((r2 / "run.json").read_text())["inputs"]["settings"][
        "estimation.window_s"] == 10.0
    # the same settings from --set instead of the file: the runs are done
    assert main(["campaign", str(bags), "--out", str(out), "--set", "estimation.window_s=10",
                 "--set", "estimation.segment_s=2", "--no-plots"]) == 0
    assert "2 runs; 2 already done, 0 to run\n" in capsys.readouterr().err
    assert read_table(out / "campaign.csv") == list(third.values())


def test_topic_options_reach_every_run_and_key_its_resume(tmp_path: Path, capsys) -> None:
    """A bag recorded on other topics: campaign takes them as replay does, records them in
    run.json, and redoes the runs when they change."""
    bag = write_bag(synthesize(seconds=20.0, rate_hz=200.0, seed=7, a_v_m_rad=6e-7),
                    tmp_path / "other_topics",
                    renames={"/journal_box/front/imu": "/imu/front",
                             "/journal_box/rear/imu": "/imu/rear"})
    out = tmp_path / "campaign"
    args = ["campaign", str(bag), "--out", str(out), *_set_args(), "--workers", "1",
            "--no-plots", "--front-topic", "/imu/front", "--rear-topic", "/imu/rear"]
    assert main(args) == 0, capsys.readouterr().err
    assert "1 runs; 0 already done, 1 to run\n" in capsys.readouterr().err
    doc = json.loads((out / "runs" / "other_topics" / "base" / "run.json").read_text())
    assert doc["row"]["status"] == "ok" and doc["row"]["outputs"] > 0
    assert doc["inputs"]["topics"] == {"front_topic": "/imu/front", "rear_topic": "/imu/rear",
                                       "speed_topic": "/speed"}
    assert main(args) == 0
    assert "1 runs; 1 already done, 0 to run\n" in capsys.readouterr().err
    # other topics: the run is redone (and fails, naming options campaign has)
    assert main([*args, "--rear-topic", "/imu/rear_typo"]) == 1
    err = capsys.readouterr().err
    assert "1 to run (1 of them because their inputs changed)" in err
    assert "no topic /imu/rear_typo" in err and "--front-topic/--rear-topic" in err
    assert main([*args, "--speed-topic", "/imu/front"]) == 2
    assert "the three input topics must differ" in capsys.readouterr().err


def test_runs_recorded_without_topics_are_those_of_the_default_topics(tmp_path: Path) -> None:
    from beam_comfort_ros.cli.campaign import RunSpec, previous_run, topic_inputs

    spec = RunSpec("/b", "b", "base", (), str(tmp_path), False)
    inputs = {"bag_files": [["b.mcap", 1, 2]], "settings": {"car.length_m": 24.0}}
    (tmp_path / "run.json").write_text(json.dumps(
        {"row": {"bag": "/b", "status": "ok"}, "inputs": inputs}))
    assert previous_run(spec, {**inputs, "topics": topic_inputs()})[0] == "done"
    other = RunSpec("/b", "b", "base", (), str(tmp_path), False, front_topic="/imu/front")
    assert previous_run(other, {**inputs, "topics": other.topics})[0] == "changed"


# -- a real Dask cluster --------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(pid: int) -> list[str]:
    out = []
    for proc in [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]:
        for c in proc.net_connections(kind="inet"):
            if c.status == psutil.CONN_LISTEN:
                out.append(c.laddr.ip)
    return out


class DaskCluster:
    """``dask scheduler`` and N ``dask worker`` processes on 127.0.0.1."""

    def __init__(self, n_workers: int, tmp: Path) -> None:
        self.address = f"tcp://127.0.0.1:{_free_port()}"
        env = dict(os.environ)
        self.logs = tmp
        self.procs: list[subprocess.Popen] = []
        self.scheduler = self._start("scheduler", [DASK, "scheduler", "--host", "127.0.0.1",
                                                    "--port", self.address.rsplit(":", 1)[1],
                                                    "--no-dashboard", "--no-jupyter",
                                                    "--dashboard-address", LOCAL_ANY], env)
        self.workers = [self._start(f"worker{i}", [
            DASK, "worker", self.address, "--host", "127.0.0.1", "--no-dashboard",
            "--dashboard-address", LOCAL_ANY, "--nthreads", "1", "--nworkers", "1",
            "--no-nanny", "--name", f"w{i}"], env)
            for i in range(n_workers)]
        from distributed import Client

        deadline = time.monotonic() + 60
        with Client(self.address, timeout=60) as client:
            while len(client.scheduler_info(n_workers=-1)["workers"]) < n_workers:
                assert time.monotonic() < deadline, self.log_text()
                time.sleep(0.2)
            self.worker_addresses = {info["name"]: addr for addr, info in
                                     client.scheduler_info(n_workers=-1)["workers"].items()}

    def _start(self, name: str, cmd: list[str], env: dict) -> subprocess.Popen:
        log = open(self.logs / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
        self.procs.append(proc)
        return proc

    def log_text(self) -> str:
        return "\n".join(p.read_text() for p in sorted(self.logs.glob("*.log")))

    def stop(self) -> None:
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture
def dask_cluster(tmp_path: Path):
    logs = tmp_path / "logs"
    logs.mkdir()
    cluster = DaskCluster(2, logs)
    try:
        yield cluster
    finally:
        cluster.stop()


def test_local_cluster_listens_on_loopback_only() -> None:
    from beam_comfort_ros.cli.campaign import Cluster

    cluster = Cluster(None, 1)
    try:
        addresses = _listening(os.getpid())
        assert len(addresses) >= 3 and set(addresses) == {"127.0.0.1"}, addresses
        assert "local cluster, 1 workers" in cluster.description
    finally:
        cluster.close()


def test_campaign_through_a_scheduler(bags: Path, dask_cluster: DaskCluster, tmp_path: Path,
                                      capsys) -> None:
    for proc in dask_cluster.procs:
        addresses = _listening(proc.pid)
        assert addresses and set(addresses) == {"127.0.0.1"}, addresses
    out = tmp_path / "campaign"
    code = main(["campaign", str(bags / "train_a"), str(bags / "train_b" / "run2"),
                 str(bags / "train_b" / "old_run"), "--out", str(out), "--grid", GRID,
                 *_set_args(), "--scheduler", dask_cluster.address, "--no-plots"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert f"on scheduler {dask_cluster.address}, 2 workers" in err
    rows = read_table(out / "campaign.csv")
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows)
    assert len(rows_by_run(rows)) == 6
    _check_equal_to_single_replays(rows, tmp_path)
    # both workers took runs
    used = {line.split(" on ")[1].split(" ")[0] for line in err.splitlines()
            if line.startswith("run ")}
    assert used == set(dask_cluster.worker_addresses.values())


def _follow(proc: subprocess.Popen, act: Callable[[str], bool], timeout_s: float) -> str:
    """The whole stderr of the campaign ``proc``, calling ``act`` with each line until it
    returns True (it has done what it waits for), then waiting for the end (killed if the
    test fails first)."""
    lines: list[str] = []
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if act(line):
                break
        _, rest = proc.communicate(timeout=timeout_s)
        lines.extend(rest.splitlines(keepends=True))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return "".join(lines)


def test_worker_killed_mid_campaign_loses_and_doubles_nothing(tmp_path: Path,
                                                              dask_cluster: DaskCluster
                                                              ) -> None:
    root = tmp_path / "many"
    root.mkdir()
    for i in range(6):
        rec = synthesize(seconds=40.0, rate_hz=500.0, seed=10 + i, a_v_m_rad=6e-7)
        write_bag(rec, root / f"r{i}.mcap", bare_mcap=True)
    out = tmp_path / "campaign"
    proc = subprocess.Popen(
        [str(Path(sys.executable).with_name("beam-comfort")), "campaign", str(root), "--out",
         str(out), "--grid", GRID, *_set_args(), "--scheduler", dask_cluster.address,
         "--no-plots"], stderr=subprocess.PIPE, text=True)
    victim_name = "w1"
    victim = dask_cluster.workers[1]
    victim_address = dask_cluster.worker_addresses[victim_name]

    def kill_victim(line: str) -> bool:
        # once the victim has finished a run, it is working on its next one: kill it
        if line.startswith("run ") and f" on {victim_address} " in line:
            victim.send_signal(signal.SIGKILL)
            victim.wait(20)
            return True
        return False

    text = _follow(proc, kill_victim, 300)
    lines = text.splitlines(keepends=True)
    assert victim.returncode == -signal.SIGKILL, text
    assert proc.returncode == 0, text
    runs = [ln for ln in lines if ln.startswith("run ")]
    assert len(runs) == 12, text
    rows = read_table(out / "campaign.csv")
    assert len(rows) == 12 and len(rows_by_run(rows)) == 12
    assert all(r["status"] == "ok" for r in rows), rows
    killed_at = next(i for i, ln in enumerate(runs) if f" on {victim_address} " in ln)
    assert killed_at < 11  # runs were left when the worker died
    assert all(f" on {victim_address} " not in ln for ln in runs[killed_at + 1:])
    _check_equal_to_single_replays(rows, tmp_path)


def test_local_cluster_starts_beside_a_module_named_like_the_stdlib(tmp_path: Path) -> None:
    """A campaign run from a folder holding ``html.py`` (the name of a standard module that
    Dask imports): the workers start, the run's figures are a single replay's, and the
    folder's module is never imported."""
    bag = tmp_path / "a.mcap"
    write_bag(synthesize(seconds=20.0, rate_hz=200.0, seed=3), bag)
    here = tmp_path / "here"
    here.mkdir()
    (here / "html.py").write_text("raise SystemExit('the html.py of the current folder')\n")
    out = tmp_path / "camp"
    cli = str(Path(sys.executable).with_name("beam-comfort"))
    proc = subprocess.run([cli, "campaign", str(bag), "--out", str(out), *_set_args(),
                           "--workers", "2", "--no-plots"], cwd=here, capture_output=True,
                          text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "html.py" not in proc.stderr, proc.stderr
    rows = read_table(out / "campaign.csv")
    assert [r["status"] for r in rows] == ["ok"]
    _check_equal_to_single_replays(rows, tmp_path)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_ends_the_campaign_cleanly_and_the_same_command_resumes(
        tmp_path: Path, sig: signal.Signals) -> None:
    """Ctrl-C in a terminal (SIGINT to the whole foreground process group, the local cluster's
    workers included) or SIGTERM to the campaign: exit 130/143 with one line saying how many
    runs finished and how to resume, no worker's traceback, no process of the group left; the
    same command then runs only the rest, and the table has every run once."""
    root = tmp_path / "bags"
    root.mkdir()
    for i in range(4):
        write_bag(synthesize(seconds=20.0, rate_hz=200.0, seed=30 + i), root / f"r{i}.mcap",
                  bare_mcap=True)
    out = tmp_path / "campaign"
    cmd = [str(Path(sys.executable).with_name("beam-comfort")), "campaign", str(root),
           "--out", str(out), "--grid", GRID, *_set_args(), "--workers", "2", "--no-plots"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, start_new_session=True)

    def stop(line: str) -> bool:
        if not line.startswith("run 1/8 "):
            return False
        if sig == signal.SIGINT:
            os.killpg(proc.pid, signal.SIGINT)  # what the terminal's Ctrl-C does
        else:
            proc.send_signal(signal.SIGTERM)
        return True

    text = _follow(proc, stop, 120)
    assert proc.returncode == (130 if sig == signal.SIGINT else 143), text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    how = "interrupted" if sig == signal.SIGINT else "ended by SIGTERM"
    assert f"campaign: {how} after " in text and "the same command again runs the rest" \
        in text, text
    deadline = time.monotonic() + 20
    while (left := [p for p in psutil.process_iter(["pid"]) if _in_group(p, proc.pid)]):
        assert time.monotonic() < deadline, [p.cmdline() for p in left]
        time.sleep(0.2)
    assert not (out / "campaign.csv").exists()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 0, again.stderr
    done = int(again.stderr.split(" already done")[0].rsplit(" ", 1)[1])
    assert 1 <= done < 8, again.stderr
    assert len([ln for ln in again.stderr.splitlines() if ln.startswith("run ")]) == 8 - done
    rows = read_table(out / "campaign.csv")
    assert len(rows) == 8 and len(rows_by_run(rows)) == 8
    assert all(r["status"] == "ok" for r in rows), rows


def _in_group(proc: psutil.Process, pgid: int) -> bool:
    """Whether ``proc`` is a live process of the process group ``pgid``."""
    try:
        return os.getpgid(proc.pid) == pgid and proc.status() != psutil.STATUS_ZOMBIE
    except (ProcessLookupError, psutil.Error):
        return False


def test_the_workers_sigint_rule_acts_in_the_fork_server_only() -> None:
    """The module the fork server imports first makes a ``python -c`` process ignore SIGINT
    (its workers inherit it); imported by any other process it leaves Ctrl-C alone."""
    from beam_comfort_ros.cli.campaign import WORKER_PRELOAD
    from beam_comfort_ros.cli.campaign_worker_init import ignore_sigint_in_fork_server

    assert WORKER_PRELOAD[0] == "beam_comfort_ros.cli.campaign_worker_init"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert not ignore_sigint_in_fork_server(["/usr/bin/pytest", "-c"])
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    code = ("import signal, sys; import beam_comfort_ros.cli.campaign_worker_init; "
            "sys.exit(signal.getsignal(signal.SIGINT) is signal.SIG_IGN)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 1


def test_bag_search_takes_each_recording_once_and_no_results(bags: Path, tmp_path: Path) -> None:
    """Symbolic links are followed and resolved (a bag reached twice is one bag), the output
    folders of earlier replays and campaigns are not searched (their comfort/ bags are results),
    a file given inside a bag folder also given is that bag's, and a file that is not a bag
    is refused before anything runs."""
    root = tmp_path / "in"
    root.mkdir()
    rec = synthesize(seconds=20.0, rate_hz=200.0, seed=4)
    write_bag(rec, root / "a")
    write_bag(rec, root / "c.mcap", bare_mcap=True)
    (root / "d.mcap").symlink_to(root / "c.mcap")  # the same file twice
    elsewhere = tmp_path / "elsewhere"
    write_bag(rec, elsewhere / "b")
    (tmp_path / "store").mkdir()
    write_bag(rec, tmp_path / "store" / "0a1b2c.mcap", bare_mcap=True)
    (root / "e.mcap").symlink_to(tmp_path / "store" / "0a1b2c.mcap")  # keeps its own name
    (root / "linked").symlink_to(elsewhere)  # a linked folder is searched
    (root / "loop").symlink_to(root)  # and a loop is walked once
    result = root / "old_results" / "runs" / "a" / "base"
    (result / "comfort").mkdir(parents=True)
    write_bag(rec, result / "comfort" / "x")
    (result / "summary.json").write_text("{}")
    skipped: list[Path] = []
    found = find_bags([str(root)], outputs_skipped=skipped)
    assert found == [(root / "a").resolve(), (root / "c.mcap").resolve(),
                     root.resolve() / "e.mcap",
                     (elsewhere / "b").resolve()], found
    assert bag_labels(found)[found[2]] == "e"
    assert skipped == [result.resolve()]
    a_file = next((root / "a").glob("*.mcap"))
    assert find_bags([str(root / "a"), str(a_file)]) == [(root / "a").resolve()]
    assert find_bags([str(a_file)]) == [a_file.resolve()]  # alone, it is a bag
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(BagError, match="notes.txt: not a bag"):
        find_bags([str(text), str(root / "a")])
    renamed = tmp_path / "recording.bin"  # an MCAP under another name: read as replay reads it
    renamed.write_bytes((root / "c.mcap").read_bytes())
    assert find_bags([str(renamed)]) == [renamed.resolve()]
    with pytest.raises(BagError, match="is the --out directory"):
        find_bags([str(root)], exclude=root)


def test_an_earlier_output_folder_among_the_inputs_is_left_out_and_said(
        tmp_path: Path, capsys) -> None:
    root = tmp_path / "in"
    write_bag(synthesize(seconds=20.0, rate_hz=200.0, seed=6), root / "a")
    first = root / "results"
    assert main(["campaign", str(root), "--out", str(first), *_set_args(),
                 "--workers", "1", "--no-plots"]) == 0
    capsys.readouterr()
    assert main(["campaign", str(root), "--out", str(tmp_path / "second"), *_set_args(),
                 "--workers", "1", "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert "campaign: 1 bags x 1 variants = 1 runs" in err
    assert "1 folders of earlier results left out" in err and "results" in err
    # an output folder inside the bag folder itself: the bag is its files, the resume holds
    bag = root / "a"
    out = bag / "out"
    for _ in range(2):
        assert main(["campaign", str(bag), "--out", str(out), *_set_args(), "--workers", "1",
                     "--no-plots"]) == 0
    assert "1 already done, 0 to run" in capsys.readouterr().err


def test_a_bag_path_that_is_not_utf8_fails_alone(tmp_path: Path, capsys) -> None:
    root = tmp_path / "in"
    root.mkdir()
    rec = synthesize(seconds=20.0, rate_hz=200.0, seed=7)
    write_bag(rec, root / "good")
    bad = os.fsdecode(os.fsencode(str(root)) + b"/bad\xffname.mcap")
    write_bag(rec, Path(bad), bare_mcap=True)
    out = tmp_path / "campaign"
    (out).mkdir()
    (out / "campaign.csv").write_text("an earlier table\n")
    code = main(["campaign", str(root), "--out", str(out), *_set_args(), "--workers", "1",
                 "--no-plots"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "Traceback" not in err
    rows = read_table(out / "campaign.csv")
    assert [r["status"] for r in rows] == ["failed", "ok"], rows
    assert rows[0]["bag"].endswith("bad\\xffname.mcap") and "not valid UTF-8" in rows[0]["error"]
    assert len(pq.read_table(out / "campaign.parquet")) == 2


def test_set_and_grid_of_one_name_and_unpaired_brackets_are_refused(bags: Path,
                                                                   tmp_path: Path,
                                                                   capsys) -> None:
    out = str(tmp_path / "o")
    assert main(["campaign", str(bags / "train_a"), "--out", out, "--grid", GRID,
                 "--set", "car.length_m=30"]) == 2
    assert "car.length_m is also given with --set" in capsys.readouterr().err
    for bad in ("estimation.band_hz=[1,20", "estimation.band_hz=[1,20]],[2,3]"):
        with pytest.raises(ParameterError, match="unbalanced brackets"):
            variants([bad], Settings())
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    assert main(["campaign", str(bags / "train_a"), "--out", str(a_file)]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err


def test_a_run_made_without_plots_is_redone_when_plots_are_wanted(tmp_path: Path,
                                                                   capsys) -> None:
    bag = tmp_path / "a.mcap"
    write_bag(synthesize(seconds=20.0, rate_hz=200.0, seed=8), bag, bare_mcap=True)
    out = tmp_path / "campaign"
    args = ["campaign", str(bag), "--out", str(out), *_set_args(), "--workers", "1"]
    assert main([*args, "--no-plots"]) == 0
    run_dir = next((out / "runs").glob("*/*"))
    assert not list(run_dir.glob("*.png"))
    capsys.readouterr()
    assert main(args) == 0
    assert "0 already done, 1 to run (1 of them because their inputs changed)" in \
        capsys.readouterr().err
    assert list(run_dir.glob("*.png"))
    assert main([*args, "--no-plots"]) == 0  # a run with plots serves one without
    assert "1 already done, 0 to run" in capsys.readouterr().err


def test_progress_bar_is_drawn_from_the_start_and_ended_once() -> None:
    import io

    from beam_comfort_ros.cli.campaign import RunProgress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Tty()
    bar = RunProgress(3, stream)
    bar.start()
    assert "] 0/3 runs, 0 failed" in stream.getvalue() and "ETA -" in stream.getvalue()
    bar.update({"status": "failed"})
    assert stream.getvalue().rsplit("\r", 1)[1].startswith("campaign [##########")
    assert "1/3 runs, 1 failed" in stream.getvalue()
    bar.close()
    bar.close()
    assert stream.getvalue().endswith("\x1b[K\n")
    lines = io.StringIO()
    plain = RunProgress(2, lines)
    plain.start()
    plain.update({"status": "ok", "bag": "b", "variant": "base"}, "tcp://127.0.0.1:1")
    assert lines.getvalue().startswith("run 1/2 ok b base on tcp://127.0.0.1:1 (")


def test_table_cells_of_bool_and_int_grid_parameters(tmp_path: Path) -> None:
    """A bool grid value reads as in the variant's name (true/false), an int one stays an
    integer in the parquet file."""
    from beam_comfort_ros.cli.campaign import write_tables

    rows = [{"bag": "b", "variant": f"structure.rigid={r},structure.flexible_modes={m}",
             "status": "ok", "error": "", "structure.rigid": r, "structure.flexible_modes": m,
             "a_v_m_rad": 6e-7, "speed_mps": 80.0, "comfort_index_max": 3.0,
             "sigma_d1_mm": None, "distance_m": 10.0, "outputs": 5, "notes": ""}
            for r in (True, False) for m in (4, 6)]
    write_tables(tmp_path, rows, ["structure.rigid", "structure.flexible_modes"])
    table = read_table(tmp_path / "campaign.csv")
    assert [t["structure.rigid"] for t in table] == ["true", "true", "false", "false"]
    assert [t["structure.flexible_modes"] for t in table] == ["4", "6", "4", "6"]
    parquet = pq.read_table(tmp_path / "campaign.parquet")
    assert str(parquet.schema.field("structure.flexible_modes").type) == "int64"
    assert str(parquet.schema.field("structure.rigid").type) == "bool"
    assert parquet.column("structure.flexible_modes").to_pylist() == [4, 6, 4, 6]
    assert not list(tmp_path.glob(".campaign.*"))  # the temporary files are gone
