"""The bundled recording: small, readable, and replayed to the A_v it was made with."""

from __future__ import annotations

import json
import re
from pathlib import Path

from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "ore_mid_300kmh"


def made_with() -> dict[str, float]:
    """The synth options written in bags/README.md (the recipe of the bundled bag)."""
    text = (ROOT / "bags" / "README.md").read_text()
    command = text[text.index("beam-comfort synth bags/ore_mid_300kmh"):].split("```")[0]
    options = dict(re.findall(r"--([a-z-]+) ([0-9.e+-]+)", command))
    return {k: float(v) for k, v in options.items()}


def test_bundled_bag_is_small_and_holds_the_journal_boxes() -> None:
    size = sum(p.stat().st_size for p in BAG.iterdir())
    assert size <= 5 * 1024 * 1024
    reader = BagReader(BAG)
    recipe = made_with()
    n = int(recipe["seconds"] * recipe["rate-hz"])
    assert reader.topics["/journal_box/front/imu"].message_count == n
    assert reader.topics["/journal_box/rear/imu"].message_count == n
    assert reader.topics["/speed"].msgtype == "geometry_msgs/msg/TwistStamped"
    assert reader.problems == []


def test_replay_recovers_the_a_v_it_was_made_with(tmp_path: Path, capsys) -> None:
    out = tmp_path / "replay"
    assert main(["replay", str(BAG), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert re.search(r"[0-9,]+ messages/s", printed), printed
    assert re.search(r"[0-9.]+x real time", printed), printed
    summary = json.loads((out / "summary.json").read_text())
    low, high = summary["final"]["a_v_ci95"]
    truth = made_with()["a-v"]
    assert low < truth < high, (low, truth, high)
    assert abs(summary["final"]["speed_mps"] - made_with()["speed-mps"]) < 0.01
    for name in ("comfort_heatmap.png", "a_v.png"):
        assert (out / name).stat().st_size > 10_000
