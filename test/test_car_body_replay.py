"""Replay of a recording with car-body accelerometers: summary.json entries (SPEC 8.2), the
validation and identified topics, the plot, and car_body.use_identified."""

from __future__ import annotations

import json
import math

import pytest

from beam_comfort_ros.cli.main import main

CAR = ["structure.first_bending_frequency_hz=10.5", "structure.loss_factor=0.02",
       "suspension.bounce_frequency_hz=1.1", "suspension.damping_ratio=0.08"]
TRUTH = {s.split("=")[0]: float(s.split("=")[1]) for s in CAR}


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("cb") / "run"
    args = ["synth", str(out), "--seconds", "150", "--rate-hz", "500", "--seed", "4",
            "--body-positions", "1.5,6.5"]
    for s in CAR:
        args += ["--set", s]
    assert main(args) == 0
    return out


def _replay(bag, out, *sets) -> dict:
    args = ["replay", str(bag), "--out", str(out), "--set", "car_body.positions_m=1.5,6.5"]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    return json.loads((out / "summary.json").read_text())


def test_replay_summary_topics_and_plot(bag, tmp_path) -> None:
    from beam_comfort_ros.bag.reader import BagReader

    out = tmp_path / "default"
    summary = _replay(bag, out)
    final = summary["final"]
    for key in ("comfort_index_measured", "n_mv_vertical_measured", "n_mv_vertical_predicted",
                "comfort_index_predicted_car_body", "validation_ratio"):
        assert len(final[key]) == 2 and all(v > 0 for v in final[key]), key
    assert final["car_body_positions_m"] == [1.5, 6.5]
    # the default car is not this one: its prediction is far off (the ratio says so)
    assert all(r > 1.2 for r in final["validation_ratio"])
    assert any("beyond 1 +- 0.2" in n for n in summary["notes"])
    ident = summary["identified"]
    assert set(ident) == set(TRUTH)
    for name, truth in TRUTH.items():
        lo, hi = ident[name]["ci95"]
        assert lo <= truth <= hi and abs(ident[name]["value"] / truth - 1) < 0.3, name
    assert summary["inputs"]["/car_body/imu_1"]["messages"] == 75000
    assert (out / "validation.png").stat().st_size > 1000
    topics = BagReader(out / "comfort").topics
    assert topics["/comfort/validation"].message_count == len(summary["timeline"])
    assert topics["/car/identified"].message_count == len(summary["timeline"])
    assert "comfort_index_measured" in summary["timeline"][-1]


def test_use_identified_brings_the_prediction_to_the_measurement(bag, tmp_path) -> None:
    summary = _replay(bag, tmp_path / "ident", "car_body.use_identified=true")
    for r in summary["final"]["validation_ratio"]:
        assert r == pytest.approx(1.0, abs=0.06)
    for p, m in zip(summary["final"]["n_mv_vertical_predicted"],
                    summary["final"]["n_mv_vertical_measured"], strict=True):
        assert p == pytest.approx(m, rel=0.10)
    assert not any("beyond" in n for n in summary["notes"])


def test_no_car_body_parameters_no_car_body_entries(bag, tmp_path) -> None:
    assert main(["replay", str(bag), "--out", str(tmp_path / "none"), "--no-plots"]) == 0
    summary = json.loads((tmp_path / "none" / "summary.json").read_text())
    assert "identified" not in summary and "comfort_index_measured" not in summary["final"]
    assert "/car_body/imu_0" not in summary["inputs"]
    assert not math.isnan(summary["final"]["a_v_m_rad"])


def test_demo_car_body_part_prints_measured_beside_predicted(tmp_path, capsys) -> None:
    from beam_comfort_ros.cli.demo import run_car_body_demo

    assert run_car_body_demo(tmp_path, seconds=100.0) == 0
    text = capsys.readouterr().out
    assert "measured beside predicted c_I" in text and "identified car" in text
    rows = [line.split() for line in text.splitlines() if line.strip().startswith("6.50")]
    measured, configured, identified = (float(v) for v in rows[0][1:4])
    assert abs(identified / measured - 1) < 0.06 < abs(configured / measured - 1)
    assert "identified structure.first_bending_frequency_hz = 10.5" in text


def test_a_low_car_body_rate_compares_both_c_i_over_what_was_measured(tmp_path) -> None:
    """Car-body accelerometers at 50 Hz measure up to 20 Hz (0.4 x the rate): the measured
    c_I was summed to comfort.f_max_hz = 30 Hz and the prediction too, so the synthetic car,
    exactly the model, read 1.22 predicted/measured and raised the mismatch alarm. Both are
    now taken to 20 Hz, and the notes say so, and why N_MV is not measured."""
    bag = tmp_path / "bag"
    assert main(["synth", str(bag), "--seconds", "40", "--rate-hz", "50",
                 "--body-positions", "0,6.5,13", "--seed", "1"]) == 0
    s = _replay(bag, tmp_path / "out", "car_body.positions_m=[0.0,6.5,13.0]")
    ratio = s["final"]["validation_ratio"]
    assert all(abs(r - 1.0) < 0.1 for r in ratio), ratio
    notes = " | ".join(s["notes"])
    assert "predicted/measured c_I beyond" not in notes
    assert "car-body c_I measured and predicted up to 20 Hz" in notes
    assert notes.count("not measured: a digital weighting needs a sample rate above") == 3


def _without_topic(src, dst, topic: str) -> None:
    from beam_comfort_ros.bag.reader import BagReader
    from beam_comfort_ros.bag.writer import BagWriter

    reader = BagReader(src)
    with BagWriter(dst) as writer:
        for name, info in reader.topics.items():
            if name != topic:
                writer.add_topic(name, info.msgtype)
        for m in reader.messages():
            if m.topic != topic:
                writer.write(m.topic, m.data, m.log_time_ns)


def test_an_absent_car_body_topic_is_noted_and_loses_no_output(tmp_path) -> None:
    """``car_body.positions_m`` names a topic the recording lacks: the car-body stream never
    comes, so the last boundaries were waited for until the end of the file and never settled
    (two outputs fewer than without the setting, and no note). Replay now settles at the end
    of the recording what the journal boxes reached, and names the absent topic."""
    full = tmp_path / "full"
    assert main(["synth", str(full), "--seconds", "30", "--rate-hz", "200", "--seed", "2",
                 "--body-positions", "1.5,6.5"]) == 0
    bag = tmp_path / "bag"
    _without_topic(full, bag, "/car_body/imu_0")
    plain_dir, body_dir = tmp_path / "plain", tmp_path / "body"
    assert main(["replay", str(bag), "--out", str(plain_dir), "--no-plots", "--no-report",
                 "--jobs", "1"]) == 0
    assert main(["replay", str(bag), "--out", str(body_dir), "--no-plots", "--no-report",
                 "--jobs", "1", "--set", "car_body.positions_m=[1.5,6.5]"]) == 0
    plain = json.loads((plain_dir / "summary.json").read_text())
    body = json.loads((body_dir / "summary.json").read_text())
    assert plain["timeline"]
    assert [o["stamp_s"] for o in body["timeline"]] == [o["stamp_s"] for o in plain["timeline"]]
    for a, b in zip(plain["timeline"], body["timeline"], strict=True):
        assert a["a_v_m_rad"] == b["a_v_m_rad"] and a["comfort_index"] == b["comfort_index"]
    assert body["final"]["stamp_s"] == plain["final"]["stamp_s"]
    measured = body["final"]["comfort_index_measured"]
    assert measured[0] is None and measured[1] > 0
    notes = [n for n in body["notes"] if "/car_body/imu_0" in n]
    assert notes == ["no topic /car_body/imu_0 in the recording, configured by "
                     "car_body.positions_m=[1.5, 6.5]: no car-body c_I measured at 1.5 m"]
    # without the setting: the recorded car-body topic is named as not analysed, no more
    assert [n for n in plain["notes"] if "car_body" in n] == [
        "topic /car_body/imu_1 (a car-body accelerometer) is not analysed: "
        "car_body.positions_m is empty; give the positions along the car, in topic order "
        "(--set car_body.positions_m=[x0,x1,...], m from the front support)"]
