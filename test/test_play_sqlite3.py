"""``beam-comfort play`` of a real rosbag2 bag in sqlite3 storage over localhost DDS, recorded
by ``beam-comfort record``: every message of the played topic arrives, payloads unchanged, in
order."""

from __future__ import annotations

import time
from pathlib import Path

from conftest import BEAM_COMFORT, ros_env
from ref_paths import REF_BAGS_SQLITE3

from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.bag.storage import open_bag

TALKER = REF_BAGS_SQLITE3 / "talker"


def test_play_a_sqlite3_bag(tmp_path: Path, children, domain_id: int) -> None:
    env = ros_env(domain_id)
    out = tmp_path / "rec"
    rec = children([BEAM_COMFORT, "record", str(out), "/topic", "--discovery-period", "0.2",
                    "--quiet"], env, "record")
    time.sleep(1.0)
    play = children([BEAM_COMFORT, "play", str(TALKER), "--topics", "/topic", "--rate", "4",
                     "--wait-for-subscribers", "10", "--quiet"], env, "play")
    assert play.wait(60) == 0, play.stderr
    time.sleep(0.5)
    assert rec.stop() == 130, rec.stderr  # SIGINT, as the README says
    assert "Traceback" not in rec.stderr + play.stderr
    want = [m.data for m in open_bag(TALKER).messages(["/topic"])]
    got = [m.data for m in BagReader(out).messages(["/topic"])]
    assert len(want) == 10 and got == want
