"""``beam-comfort replay``: summary.json, the output bag, plots, drops and user errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from beam_comfort_ros.bag import cdr
from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.bag.writer import BagWriter
from beam_comfort_ros.cli.main import main
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.pipeline import ComfortPipeline
from beam_comfort_ros.core.synth import synthesize
from beam_comfort_ros.ros import conversions

FRONT, REAR, SPEED = "/journal_box/front/imu", "/journal_box/rear/imu", "/speed"
SETS = ["estimation.window_s=12", "estimation.segment_s=2"]
SETTINGS = {"estimation.window_s": 12.0, "estimation.segment_s": 2.0}


def _synthetic(seconds: float = 30.0, rate_hz: float = 200.0):
    return synthesize(seconds=seconds, rate_hz=rate_hz, seed=5, a_v_m_rad=6e-7)


def _write_bag(path: Path, rec, *, bad_speed: dict[int, bytes] | None = None,
               speed_type: str = cdr.TWIST_STAMPED_TYPE, one_topic_after_another: bool = False
               ) -> None:
    imu_ns = np.round(rec.imu_stamps_s * 1e9).astype(np.int64)
    sp_ns = np.round(rec.speed_stamps_s * 1e9).astype(np.int64)
    front = cdr.encode_imu_batch(imu_ns, "journal_box_front", rec.front_mps2)
    rear = cdr.encode_imu_batch(imu_ns, "journal_box_rear", rec.rear_mps2)
    speed = cdr.encode_twist_stamped_batch(sp_ns, "base_link", rec.speed_mps)
    for i, data in (bad_speed or {}).items():
        speed[i] = data
    with BagWriter(path) as bag:
        bag.add_topic(FRONT, cdr.IMU_TYPE)
        bag.add_topic(REAR, cdr.IMU_TYPE)
        bag.add_topic(SPEED, speed_type)
        bag.add_topic("/other", "std_msgs/msg/String")
        step = imu_ns.size if one_topic_after_another else int(rec.rate_hz)
        j = 0
        for i in range(0, imu_ns.size, step):  # one second of each stream at a time
            bag.write_many(FRONT, front[i:i + step], imu_ns[i:i + step])
            bag.write_many(REAR, rear[i:i + step], imu_ns[i:i + step])
            k = int(np.searchsorted(sp_ns, imu_ns[min(i + step, imu_ns.size - 1)]))
            bag.write_many(SPEED, speed[j:k], sp_ns[j:k])
            j = k
        bag.write_many(SPEED, speed[j:], sp_ns[j:])
        bag.write("/other", b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", int(imu_ns[0]))


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """A synthetic bag with a few bad speed messages, replayed once for the module."""
    tmp = tmp_path_factory.mktemp("replay")
    rec = _synthetic()
    good = cdr.encode_twist_stamped(int(rec.speed_stamps_s[7] * 1e9), "base_link",
                                    float(rec.speed_mps[7]))
    bad = {3: good[:-5],  # cut: nobody can read it
           5: b"\x00\x07" + good[2:30],  # XCDR2 header, short
           7: good + b"\x00" * 8}  # trailing bytes: the fast path refuses, rclpy reads it
    _write_bag(tmp / "bag", rec, bad_speed=bad)
    rc = main(["replay", str(tmp / "bag"), "--out", str(tmp / "out"), *sum(
        (["--set", s] for s in SETS), [])])
    return tmp, rec, rc


def test_summary_has_every_spec_key(replayed) -> None:
    tmp, rec, rc = replayed
    assert rc == 0
    summary = json.loads((tmp / "out" / "summary.json").read_text())
    assert {"positions_m", "final", "timeline", "inputs", "parameters"} <= set(summary)
    assert summary["positions_m"] == list(Settings().comfort.positions_m)
    final = summary["final"]
    assert {"a_v_m_rad", "a_v_ci95", "speed_mps", "comfort_index",
            "comfort_index_measured_psd"} <= set(final)
    assert len(final["a_v_ci95"]) == 2 and final["a_v_ci95"][0] < final["a_v_m_rad"] < \
        final["a_v_ci95"][1]
    assert len(final["comfort_index"]) == len(final["comfort_index_measured_psd"]) == 9
    assert summary["timeline"]
    for entry in summary["timeline"]:
        assert {"stamp_s", "a_v_m_rad", "speed_mps", "comfort_index"} <= set(entry)
        assert len(entry["comfort_index"]) == 9
    assert summary["timeline"][-1]["a_v_m_rad"] == final["a_v_m_rad"]
    assert summary["parameters"] == Settings.from_flat(SETTINGS).to_flat() | {
        k: v for k, v in summary["parameters"].items() if k == "comfort.positions_m"}
    assert summary["parameters"]["estimation.window_s"] == 12.0
    n_imu, n_speed = rec.imu_stamps_s.size, rec.speed_stamps_s.size
    inputs = summary["inputs"]
    assert set(inputs) == {FRONT, REAR, SPEED}
    for topic in (FRONT, REAR):
        assert inputs[topic]["messages"] == inputs[topic]["used"] == n_imu
        assert inputs[topic]["dropped"] == {}
    assert inputs[SPEED]["messages"] == n_speed
    assert inputs[SPEED]["dropped"] == {"undecodable": 2}
    assert inputs[SPEED]["used"] == n_speed - 2
    assert any(SPEED in note and "undecodable" in note for note in summary["notes"])


def test_replay_equals_the_pipeline_driven_directly(replayed) -> None:
    tmp, rec, _ = replayed
    summary = json.loads((tmp / "out" / "summary.json").read_text())
    pipeline = ComfortPipeline(Settings.from_flat(SETTINGS))
    imu_s = np.round(rec.imu_stamps_s * 1e9).astype(np.int64) * 1e-9
    sp_s = np.round(rec.speed_stamps_s * 1e9).astype(np.int64) * 1e-9
    keep = np.ones(sp_s.size, dtype=bool)
    keep[[3, 5]] = False  # the two unreadable speed messages
    pipeline.push_imu("front", imu_s, rec.front_mps2)
    pipeline.push_imu("rear", imu_s, rec.rear_mps2)
    pipeline.push_speed(sp_s[keep], rec.speed_mps[keep])
    outputs = pipeline.pop_outputs()
    assert [o.stamp_s for o in outputs] == [e["stamp_s"] for e in summary["timeline"]]
    np.testing.assert_allclose([o.estimate.a_v_m_rad for o in outputs],
                               [e["a_v_m_rad"] for e in summary["timeline"]], rtol=1e-12)
    np.testing.assert_allclose(outputs[-1].comfort_index, summary["final"]["comfort_index"],
                               rtol=1e-12)


def test_topics_one_after_another_give_the_same_outputs(replayed, tmp_path: Path) -> None:
    """A bag holding all front, then all rear, then all speed messages replays like one in
    time order: outputs wait for the streams that come later in the file."""
    tmp, rec, _ = replayed
    _write_bag(tmp_path / "seq", rec)
    _write_bag(tmp_path / "seq2", rec, one_topic_after_another=True)
    sets = sum((["--set", s] for s in SETS), [])
    assert main(["replay", str(tmp_path / "seq"), "--out", str(tmp_path / "a"), "--no-plots",
                 *sets]) == 0
    assert main(["replay", str(tmp_path / "seq2"), "--out", str(tmp_path / "b"), "--no-plots",
                 *sets]) == 0
    a = json.loads((tmp_path / "a" / "summary.json").read_text())["timeline"]
    b = json.loads((tmp_path / "b" / "summary.json").read_text())["timeline"]
    assert len(a) > 5 and a == b


def test_output_bag_reads_back(replayed) -> None:
    tmp, _, _ = replayed
    summary = json.loads((tmp / "out" / "summary.json").read_text())
    reader = BagReader(tmp / "out" / "comfort")
    assert reader.problems == []
    n = len(summary["timeline"])
    assert {k: (v.msgtype, v.message_count) for k, v in reader.topics.items()} == {
        "/comfort/profile": ("sensor_msgs/msg/JointState", n),
        "/track/estimate": ("sensor_msgs/msg/JointState", n)}
    profiles = [(m.log_time_ns, conversions.profile_from_msg(
        deserialize_message(m.data, JointState))) for m in reader.messages(["/comfort/profile"])]
    for (log_ns, p), entry in zip(profiles, summary["timeline"], strict=True):
        assert log_ns == p.stamp_ns  # log time = data stamp
        assert p.stamp_s == pytest.approx(entry["stamp_s"], abs=1e-9)
        assert p.comfort_index.tolist() == entry["comfort_index"]
    estimates = [conversions.estimate_from_msg(deserialize_message(m.data, JointState))
                 for m in reader.messages(["/track/estimate"])]
    assert [e.a_v_m_rad for e in estimates] == [e["a_v_m_rad"] for e in summary["timeline"]]
    for png in ("comfort_heatmap.png", "a_v.png"):
        assert (tmp / "out" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_wrong_type_is_counted_as_dropped(tmp_path: Path, capsys) -> None:
    rec = _synthetic(seconds=16.0)
    _write_bag(tmp_path / "bag", rec, speed_type="std_msgs/msg/String")
    rc = main(["replay", str(tmp_path / "bag"), "--out", str(tmp_path / "out"), "--no-plots",
               "--set", "speed.source=fixed", *sum((["--set", s] for s in SETS), [])])
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    n_speed = rec.speed_stamps_s.size
    assert summary["inputs"][SPEED] == {"messages": n_speed, "used": 0,
                                        "dropped": {"wrong_type": n_speed}}
    assert any("std_msgs/msg/String" in note for note in summary["notes"])
    assert rc == 0 and summary["timeline"]  # speed.source=fixed: outputs without the topic
    assert "messages/s" in capsys.readouterr().out


def test_user_errors(tmp_path: Path, capsys) -> None:
    rc = main(["replay", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and str(tmp_path / "nope") in err and "\n" not in err
    assert err.startswith("beam-comfort replay: error:")
    # a bag without the journal-box topics
    with BagWriter(tmp_path / "other") as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
    rc = main(["replay", str(tmp_path / "other"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and FRONT in err and "/chatter" in err and "\n" not in err
    # parameter errors exit with 2
    rc = main(["replay", str(tmp_path / "other"), "--out", str(tmp_path / "o"),
               "--set", "car.mass_kg=-1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "car.mass_kg" in err and "\n" not in err
    rc = main(["replay", str(tmp_path / "other"), "--out", str(tmp_path / "o"),
               "--params", str(tmp_path / "missing.yaml")])
    assert rc == 2 and "missing.yaml" in capsys.readouterr().err
    rc = main(["replay", str(tmp_path / "other"), "--out", str(tmp_path / "o"),
               "--front-topic", SPEED])
    assert rc == 2 and "must differ" in capsys.readouterr().err


def test_truncated_bag_is_replayed_up_to_the_cut(replayed, tmp_path: Path) -> None:
    tmp, rec, _ = replayed
    _write_bag(tmp_path / "cut", rec)
    mcap = tmp_path / "cut" / "cut_0.mcap"
    blob = mcap.read_bytes()
    mcap.write_bytes(blob[:len(blob) * 2 // 3])
    (tmp_path / "cut" / "metadata.yaml").unlink()
    rc = main(["replay", str(tmp_path / "cut"), "--out", str(tmp_path / "out"), "--no-plots",
               *sum((["--set", s] for s in SETS), [])])
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert rc == 0
    assert any("truncated at byte" in n for n in summary["notes"])
    assert any("no metadata.yaml" in n for n in summary["notes"])
    n_front = summary["inputs"][FRONT]["messages"]
    assert 0 < n_front < rec.imu_stamps_s.size
    full = json.loads((tmp / "out" / "summary.json").read_text())["timeline"]
    cut = summary["timeline"]
    assert 0 < len(cut) < len(full)
    assert [e["stamp_s"] for e in cut] == [e["stamp_s"] for e in full[:len(cut)]]


def _run_replay_process(bag: Path, out: Path, jobs: int) -> str:
    """``beam-comfort replay`` in a process of its own (nothing else runs there, so the
    second process can be forked)."""
    import subprocess

    from conftest import BEAM_COMFORT

    proc = subprocess.run([BEAM_COMFORT, "replay", str(bag), "--out", str(out), "--no-plots",
                           "--jobs", str(jobs), *sum((["--set", s] for s in SETS), [])],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _output_messages(out: Path) -> list[tuple[str, int, bytes]]:
    reader = BagReader(out / "comfort")
    return [(m.topic, m.log_time_ns, bytes(m.data)) for m in reader.messages()]


def test_one_and_two_processes_write_the_same_outputs(replayed, tmp_path: Path) -> None:
    """Reading and decoding in a second process changes the wall time only: summary.json
    (notes and drop counts included) and the output bag are the same, also for a recording
    cut in the middle of a chunk."""
    tmp, rec, _ = replayed
    _write_bag(tmp_path / "bag", rec)
    cut = tmp_path / "cut"
    cut.mkdir()
    (mcap,) = (tmp_path / "bag").glob("*.mcap")
    data = mcap.read_bytes()
    (cut / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])
    for bag in (tmp_path / "bag", cut / "cut.mcap"):
        one = _run_replay_process(bag, tmp_path / f"{bag.name}_1", 1)
        two = _run_replay_process(bag, tmp_path / f"{bag.name}_2", 2)
        assert "(1 process)" in one and "(2 processes)" in two
        a = json.loads((tmp_path / f"{bag.name}_1" / "summary.json").read_text())
        b = json.loads((tmp_path / f"{bag.name}_2" / "summary.json").read_text())
        assert len(a["timeline"]) > 5 and a == b
        assert _output_messages(tmp_path / f"{bag.name}_1") == \
            _output_messages(tmp_path / f"{bag.name}_2")
    assert any("truncated" in n for n in b["notes"]), b["notes"]


def test_grouping_chunks_does_not_change_the_outputs(replayed, tmp_path: Path) -> None:
    """Replay hands the pipeline several chunks at once; one chunk at a time gives the same
    summary, to the bit."""
    from beam_comfort_ros.cli import replay as replay_module

    tmp, rec, _ = replayed
    _write_bag(tmp_path / "bag", rec)
    settings = Settings().replace(SETTINGS)
    grouped = replay_module.replay(tmp_path / "bag", tmp_path / "grouped", settings,
                                   plots=False, jobs=1)
    single = replay_module.replay(tmp_path / "bag", tmp_path / "single", settings,
                                  plots=False, jobs=1, group_messages=1)
    assert grouped.outputs > 5 and grouped.summary == single.summary


@pytest.mark.parametrize("jobs", ["0", "3"])
def test_bad_jobs_value_is_refused(tmp_path: Path, capsys, jobs: str) -> None:
    assert main(["replay", str(tmp_path), "--out", str(tmp_path / "o"), "--jobs", jobs]) == 2
    assert f"--jobs={jobs}: must be 1" in capsys.readouterr().err


def test_replay_imports_neither_scipy_nor_rclpy(tmp_path: Path) -> None:
    """Importing SciPy cost more than replaying a minute of data: the replay path (reader,
    decoders, pipeline, model, interval, output bag) needs neither it nor rclpy."""
    import subprocess
    import sys

    from conftest import ROOT

    code = ("import sys\n"
            "from beam_comfort_ros.cli.replay import replay, load_settings\n"
            f"r = replay({str(ROOT / 'bags' / 'ore_mid_300kmh')!r}, {str(tmp_path / 'o')!r}, "
            "load_settings(None, []), plots=False, jobs=1)\n"
            "assert r.outputs > 10, r.outputs\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'rclpy'}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize(("sets", "expected"), [
    # a fixed speed 40 % below the train's: the measured track read at the wrong speed
    # (83.33 / 50 = 1.67; the median of the newest five pairs reads 1.66-1.67)
    (["speed.source=fixed", "speed.fixed_mps=50"],
     "speed check: the front/rear delay speed is 1.6"),
    # the "another speed" attempt that changes nothing
    (["speed.fixed_mps=50"], "speed.fixed_mps=50 is not used: speed.source is 'topic'"),
])
def test_replay_notes_a_speed_that_cannot_be_right(tmp_path, sets, expected) -> None:
    bag = Path(__file__).resolve().parents[1] / "bags" / "ore_mid_300kmh"
    rc = main(["replay", str(bag), "--out", str(tmp_path / "o"), "--no-plots",
               *sum((["--set", s] for s in sets), [])])
    assert rc == 0
    notes = json.loads((tmp_path / "o" / "summary.json").read_text())["notes"]
    assert any(n.startswith(expected) for n in notes), notes


def test_replay_of_a_right_speed_has_no_speed_note(tmp_path) -> None:
    bag = Path(__file__).resolve().parents[1] / "bags" / "ore_mid_300kmh"
    assert main(["replay", str(bag), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    notes = json.loads((tmp_path / "o" / "summary.json").read_text())["notes"]
    assert not [n for n in notes if "speed" in n], notes


def test_replay_names_car_body_topics_it_does_not_analyse(tmp_path) -> None:
    """A recording with car-body accelerometers replayed without car_body.positions_m: their
    topics are named, and so are the car-body settings that then change nothing."""
    bag = tmp_path / "body"
    assert main(["synth", str(bag), "--seconds", "20", "--rate-hz", "200",
                 "--body-positions", "1.5,6.5"]) == 0
    assert main(["replay", str(bag), "--out", str(tmp_path / "o"), "--no-plots",
                 "--set", "car_body.use_identified=true"]) == 0
    notes = json.loads((tmp_path / "o" / "summary.json").read_text())["notes"]
    assert ("topics /car_body/imu_0, /car_body/imu_1 (car-body accelerometers) are not "
            "analysed: car_body.positions_m is empty") in " ".join(notes)
    assert any(n.startswith("car_body.use_identified not used") for n in notes), notes
    assert main(["replay", str(bag), "--out", str(tmp_path / "o1"), "--no-plots",
                 "--set", "car_body.positions_m=[1.5]"]) == 0
    notes = json.loads((tmp_path / "o1" / "summary.json").read_text())["notes"]
    assert any(n.startswith("topic /car_body/imu_1 (a car-body accelerometer) is not "
                            "analysed: car_body.positions_m=[1.5] gives 1 position")
               for n in notes), notes


def test_replay_names_the_boundaries_settled_without_a_stream(tmp_path) -> None:
    """The speed stops half-way: the boundaries after it settle without it (the node says so
    on shutdown, and so does replay, in its notes)."""
    rec = _synthetic()
    _write_bag(tmp_path / "full", rec)
    full = BagReader(tmp_path / "full")
    stop_ns = full.start_time_ns + 15_000_000_000
    with BagWriter(tmp_path / "bag") as bag:
        for name, info in full.topics.items():
            bag.add_topic(name, info.msgtype)
        for m in full.messages():
            if m.topic != SPEED or m.log_time_ns <= stop_ns:
                bag.write(m.topic, m.data, m.log_time_ns)
    for name in ("full", "bag"):
        assert main(["replay", str(tmp_path / name), "--out", str(tmp_path / f"o_{name}"),
                     "--no-plots", *sum((["--set", s] for s in SETS), [])]) == 0
    notes = json.loads((tmp_path / "o_bag" / "summary.json").read_text())["notes"]
    settled = [n for n in notes if n.startswith("boundaries settled without a stream")]
    assert len(settled) == 1 and settled[0].endswith(": speed 14"), notes
    full_notes = json.loads((tmp_path / "o_full" / "summary.json").read_text())["notes"]
    assert not any(n.startswith("boundaries settled") for n in full_notes)


@pytest.mark.parametrize("box", ["front", "rear"])
def test_a_recording_with_one_journal_box_is_replayed_from_it(tmp_path: Path, capsys,
                                                               box: str) -> None:
    """A dead or unrecorded box (its default topic absent): replayed from the other box with
    a note; A_v within its interval of the two-box figure. A topic chosen with
    --front-topic/--rear-topic that is absent stays an error (a typo)."""
    from beam_comfort_ros.cli.synth import write_bag

    rec = synthesize(seconds=40.0, rate_hz=200.0, seed=13)
    topic = FRONT if box == "front" else "/journal_box/rear/imu"
    bag = write_bag(rec, tmp_path / "bag", renames={topic: "/elsewhere/imu"})
    assert main(["replay", str(bag), "--out", str(tmp_path / "one"), "--no-plots",
                 "--set", "estimation.window_s=20"]) == 0
    err = capsys.readouterr().err
    other = "rear" if box == "front" else "front"
    assert f"no topic {topic} in the recording: the estimate is the {other} journal box's " \
        "alone" in err, err
    assert main(["replay", str(bag), "--out", str(tmp_path / "both"), "--no-plots",
                 "--set", "estimation.window_s=20", f"--{box}-topic", "/elsewhere/imu"]) == 0
    capsys.readouterr()
    one = json.loads((tmp_path / "one" / "summary.json").read_text())["final"]
    both = json.loads((tmp_path / "both" / "summary.json").read_text())["final"]
    lo, hi = both["a_v_ci95"]
    assert lo < one["a_v_m_rad"] < hi and one["a_v_m_rad"] != both["a_v_m_rad"]
    assert main(["replay", str(bag), "--out", str(tmp_path / "typo"), "--no-plots",
                 f"--{other}-topic", "/no/such/imu"]) == 1
    err = capsys.readouterr().err
    assert "no topic " in err and "/no/such/imu" in err, err
