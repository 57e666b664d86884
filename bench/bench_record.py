"""CPU of ``beam-comfort record`` recording the journal boxes at 2 x R Hz, and what it kept.

Per run: a fresh ``beam-comfort record OUT journal_box/front/imu journal_box/rear/imu speed
--duration D`` process, and after 3 s the input-rate benchmark's publisher
(``bench_input_rate.py --role publisher``: pre-serialized Imu on both topics at R Hz each,
10-Hz speed, best effort) for ``--seconds`` s. The figure is the recorder's CPU time (user +
system, from ``os.wait4``) over its whole run, and the messages it wrote against those sent.
``--baseline SRC`` runs the recorder from another source tree too (put first on
``PYTHONPATH``), the two versions taking turns. ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``,
``ROS_DOMAIN_ID`` from the environment (default 58).

Run: ``ROS_DOMAIN_ID=58 .venv/bin/python bench/bench_record.py [--baseline SRC]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
BEAM_COMFORT = str(Path(sys.executable).with_name("beam-comfort"))
DEFAULT_DOMAIN = 58
SETTLE_S = 3.0


def one_run(env: dict[str, str], rate_hz: float, seconds: float, src: str | None) -> dict:
    rec_env = dict(env)
    if src:
        rec_env["PYTHONPATH"] = src
    with tempfile.TemporaryDirectory(prefix="bench_record_") as tmp:
        err_path = Path(tmp) / "record.err"
        with open(err_path, "w+") as err:
            rec = subprocess.Popen(
                [BEAM_COMFORT, "record", str(Path(tmp) / "bag"), "journal_box/front/imu",
                 "journal_box/rear/imu", "speed", "--duration", f"{seconds + 2 * SETTLE_S + 3:g}",
                 "--quiet"], env=rec_env, stderr=err)
            time.sleep(SETTLE_S)
            pub = subprocess.run(
                [sys.executable, str(ROOT / "bench" / "bench_input_rate.py"), "--role",
                 "publisher", "--rate-hz", f"{rate_hz:g}", "--seconds", f"{seconds:g}"],
                env=env, capture_output=True, text=True, timeout=seconds * 3 + 60)
            _, status, usage = os.wait4(rec.pid, 0)
            err.seek(0)
            lines = err.read().strip().splitlines()
        per_topic = {}
        if (Path(tmp) / "bag").exists():
            from beam_comfort_ros.bag.storage import open_bag

            topics = open_bag(Path(tmp) / "bag").topics
            per_topic = {t: info.message_count for t, info in topics.items()}
    done = [json.loads(ln) for ln in pub.stdout.splitlines() if '"done"' in ln]
    if pub.returncode or not done:
        raise SystemExit(f"publisher failed: {pub.stderr[-500:]}")
    said = lines[-1] if lines else ""
    written = int(said.split(": ")[1].split()[0]) if "messages on" in said else -1
    return {"cpu_s": usage.ru_utime + usage.ru_stime, "exit": status,
            "sent": 2 * int(done[-1]["sent_per_topic"]), "written": written, "said": said,
            "per_topic": per_topic}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rate-hz", type=float, default=1000.0)
    p.add_argument("--seconds", type=float, default=15.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--baseline", default=None, help="source tree of another version")
    p.add_argument("--baseline-label", default="baseline")
    p.add_argument("--out", default=str(ROOT / "docs" / "bench_record.json"))
    args = p.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
               ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", str(DEFAULT_DOMAIN)),
               AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH",
                                                str(Path(sys.executable).parents[1])))
    env.pop("ROS_LOCALHOST_ONLY", None)
    versions = [("this tree", None)]
    if args.baseline:
        versions.append((args.baseline_label, args.baseline))
    runs: dict[str, list[dict]] = {label: [] for label, _ in versions}
    for i in range(args.repeat):
        for label, src in versions:
            r = one_run(env, args.rate_hz, args.seconds, src)
            runs[label].append(r)
            print(f"run {i + 1} {label}: CPU {r['cpu_s']:.2f} s, wrote {r['written']} "
                  f"messages {r['per_topic']} ({r['sent'] // 2} sent per journal box, and the "
                  "10-Hz speed)", flush=True)
    summary = {label: {"cpu_s_median": statistics.median(r["cpu_s"] for r in rs),
                       "runs": rs} for label, rs in runs.items()}
    print(f"\nrecorder CPU, {args.seconds:g} s of 2 x {args.rate_hz:g} Hz (median of "
          f"{args.repeat}):")
    for label, s in summary.items():
        print(f"  {label}: {s['cpu_s_median']:.2f} s")
    Path(args.out).write_text(json.dumps({"rate_hz": args.rate_hz, "seconds": args.seconds,
                                          "versions": summary}, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
