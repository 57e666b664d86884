"""``beam-comfort record`` loses nothing: two journal boxes at 1 kHz each, published for 60 s
by a separate process with reliable QoS, are all in the bag (counts equal to what the
publisher sent, every stamp once); and a recording killed with SIGKILL leaves a file from
which the reader recovers every message up to the last chunk (a gap-free prefix of what was
sent, short of at most one chunk and what was in flight).

The 60 s run is one test (the slow one of this file); the SIGKILL run takes a few seconds.
After SIGKILL, the Fast DDS shared-memory files that the killed recorder had open, that did
not exist before it started and that no live process still has open are removed; nothing
else in /dev/shm is touched.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import BEAM_COMFORT, ROOT, ros_env

from beam_comfort_ros.bag import cdr
from beam_comfort_ros.bag.reader import BagReader
from beam_comfort_ros.bag.writer import DEFAULT_CHUNK_SIZE

TOPICS = ("/journal_box/front/imu", "/journal_box/rear/imu")
T0_NS = 1_700_000_000_000_000_000
RATE_HZ = 1000.0
DOMAIN_LOSSLESS, DOMAIN_KILL = 43, 44

PUBLISHER = r"""
import json, sys, time
import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, DurabilityPolicy
from sensor_msgs.msg import Imu
from beam_comfort_ros.bag import cdr

seconds, rate, history, depth, out = (float(sys.argv[1]), float(sys.argv[2]), sys.argv[3],
                                      int(sys.argv[4]), sys.argv[5])
topics = sys.argv[6:]
T0_NS = 1_700_000_000_000_000_000
rclpy.init()
node = rclpy.create_node("lossless_publisher")
qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                 history=HistoryPolicy.KEEP_ALL if history == "all" else HistoryPolicy.KEEP_LAST,
                 depth=depth)
pubs = {t: node.create_publisher(Imu, t, qos) for t in topics}
deadline = time.monotonic() + 30
while not all(p.get_subscription_count() > 0 for p in pubs.values()):
    if time.monotonic() > deadline:
        print("no subscriber", file=sys.stderr)
        sys.exit(3)
    time.sleep(0.05)
time.sleep(0.5)
n = int(seconds * rate)
stamps = T0_NS + np.arange(n, dtype=np.int64) * int(1e9 / rate)
rng = np.random.default_rng(1)
blobs = {t: cdr.encode_imu_batch(stamps, t.split("/")[2], 9.81 + rng.normal(size=n))
         for t in topics}
sent = {t: 0 for t in topics}
marks = []
t0 = time.monotonic()
i = 0
while i < n:
    now = time.monotonic()
    due = min(n, int((now - t0) * rate) + 1)
    if due <= i:
        time.sleep(min((i - (now - t0) * rate) / rate, 0.005))
        continue
    for k in range(i, due):
        for t, p in pubs.items():
            p.publish(blobs[t][k])
            sent[t] += 1
    i = due
    marks.append((time.time(), i))
acked = all(p.wait_for_all_acked(Duration(seconds=30)) for p in pubs.values()) \
    if history == "all" else None
with open(out, "w") as fh:
    json.dump({"sent": sent, "marks": marks, "acked": acked,
               "elapsed_s": time.monotonic() - t0}, fh)
node.destroy_node()
rclpy.shutdown()
"""


def start_publisher(tmp_path: Path, env: dict, seconds: float, history: str, depth: int,
                    ) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "sent.json"
    proc = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(seconds), str(RATE_HZ),
                             history, str(depth), str(out), *TOPICS], env=env, cwd=str(ROOT),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, out


def recorded_stamps(bag: Path) -> tuple[dict[str, np.ndarray], BagReader]:
    reader = BagReader(bag)
    by_topic: dict[str, list[bytes]] = {t: [] for t in TOPICS}
    for m in reader.messages(TOPICS):
        by_topic[m.topic].append(m.data)
    out = {}
    for t, datas in by_topic.items():
        batch = cdr.decode_imu_batch(datas)
        assert not batch.errors
        out[t] = (batch.stamps_ns - T0_NS) // 1_000_000
    return out, reader


def test_record_2x1khz_for_60s_loses_nothing(tmp_path: Path, children) -> None:
    env = ros_env(DOMAIN_LOSSLESS)
    bag = tmp_path / "rec"
    rec = children([BEAM_COMFORT, "record", str(bag), *TOPICS, "--discovery-period", "0.2",
                    "--quiet"], env, "record")
    pub, sent_path = start_publisher(tmp_path, env, 60.0, "all", 1)
    try:
        _out, err = pub.communicate(timeout=150)
    finally:
        if pub.poll() is None:
            pub.send_signal(signal.SIGINT)
            pub.wait(20)
    assert pub.returncode == 0, err
    sent = json.loads(sent_path.read_text())
    assert sent["acked"] is True
    time.sleep(1.0)
    assert rec.stop() == 130, rec.stderr  # SIGINT: interrupted
    assert "Traceback" not in rec.stderr
    stamps, reader = recorded_stamps(bag)
    n = int(60 * RATE_HZ)
    for t in TOPICS:
        assert sent["sent"][t] == n
        assert reader.topics[t].message_count == n
        got = stamps[t]
        assert got.size == n, f"{t}: {got.size} of {n}"
        assert np.array_equal(np.sort(got), np.arange(n)), f"{t}: stamps missing or repeated"
    assert not reader.problems, reader.problems
    assert f"{2 * n} messages" in rec.stderr


# -- SIGKILL --------------------------------------------------------------------------------
def _shm_open_by(pid: int) -> set[str]:
    """/dev/shm paths that process ``pid`` has open (file descriptors and mappings)."""
    found: set[str] = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("/dev/shm/"):
                found.add(target)
        with open(f"/proc/{pid}/maps") as fh:
            for line in fh:
                parts = line.split(maxsplit=5)
                if len(parts) == 6 and parts[5].strip().startswith("/dev/shm/"):
                    found.add(parts[5].strip().removesuffix(" (deleted)"))
    except OSError:
        pass
    return found


def _shm_in_use_by_others(exclude: int) -> set[str]:
    used: set[str] = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit() and int(entry) != exclude:
            used |= _shm_open_by(int(entry))
    return used


def _listing() -> set[str]:
    return {f"/dev/shm/{n}" for n in os.listdir("/dev/shm")}


@pytest.mark.parametrize("kill_after_s", [4.0])
def test_sigkilled_recording_is_recovered_up_to_the_last_chunk(tmp_path: Path, children,
                                                              kill_after_s: float) -> None:
    env = ros_env(DOMAIN_KILL)
    bag = tmp_path / "killed"
    before = _listing()
    rec = children([BEAM_COMFORT, "record", str(bag), *TOPICS, "--discovery-period", "0.2",
                    "--quiet"], env, "record")
    pub, sent_path = start_publisher(tmp_path, env, kill_after_s + 3.0, "last", 5000)
    mcap = bag / "killed_0.mcap"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not (mcap.exists() and mcap.stat().st_size > 0):
        time.sleep(0.05)
    time.sleep(kill_after_s)
    pid = rec.proc.pid
    opened = _shm_open_by(pid)
    for child in _children_of(pid):
        opened |= _shm_open_by(child)
    kill_wall = time.time()
    for child in _children_of(pid):
        os.kill(child, signal.SIGKILL)
    rec.proc.send_signal(signal.SIGKILL)
    rec.proc.wait(10)
    try:
        _out, err = pub.communicate(timeout=60)
    finally:
        if pub.poll() is None:
            pub.send_signal(signal.SIGINT)
            pub.wait(20)
    # remove the shared-memory files the killed recorder created and nobody else uses: the
    # ones it had open, and the port files of this test's domain (its ports and their
    # semaphores), in both cases only if they did not exist before it started
    lo, hi = 7400 + 250 * DOMAIN_KILL, 7400 + 250 * (DOMAIN_KILL + 1)
    ours = {p for p in _listing() - before
            if (m := re.search(r"fastrtps_port(\d+)", p)) and lo <= int(m.group(1)) < hi}
    stale = {p for p in opened | ours if p not in before and os.path.exists(p)}
    stale -= _shm_in_use_by_others(pid)
    for p in stale:
        os.unlink(p)
    assert pub.returncode == 0, err
    sent = json.loads(sent_path.read_text())
    marks = np.array(sent["marks"])
    sent_before_kill = int(marks[np.searchsorted(marks[:, 0], kill_wall) - 1, 1])

    assert not (bag / "metadata.yaml").exists()  # it never closed
    stamps, reader = recorded_stamps(bag)
    assert any("truncated" in p or "no summary" in p for p in reader.problems), reader.problems
    record_bytes = 9 + 22 + len(cdr.encode_imu(T0_NS, "journal_box", 9.81))
    per_chunk = DEFAULT_CHUNK_SIZE // record_bytes + 1
    in_flight = int(0.5 * RATE_HZ * len(TOPICS))
    total = 0
    for t in TOPICS:
        got = stamps[t]
        total += got.size
        # a gap-free prefix of what was sent: nothing lost before the last chunk
        assert np.array_equal(got, np.arange(got.size)), f"{t}: not a prefix"
    assert total >= 2 * sent_before_kill - per_chunk - in_flight, \
        (total, sent_before_kill, per_chunk)
    assert total <= 2 * sent_before_kill + in_flight


def _children_of(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(x) for x in fh.read().split()]
    except OSError:
        return []
