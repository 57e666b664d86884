"""Benchmark of the live latency of the comfort profile, and of the per-output pipeline cost.

Latency (end to end, three processes on localhost DDS, benchmark-specific ``ROS_DOMAIN_ID``):
the publisher of :mod:`bench_input_rate` sends 2 x 1 kHz ``sensor_msgs/Imu`` stamped with the
wall clock (each sample sent at its stamp, never earlier) and 10-Hz speed; the node runs as its
own process (``beam-comfort node``, default parameters); this process subscribes to
``comfort/profile`` and records, for every profile, receive time (wall clock) minus its header
stamp. The header stamp is the end of the data window, i.e. the stamp of the window's last
journal-box sample (the samples fall on whole milliseconds, so one of them is exactly at each
1-s boundary). The median and the 95th percentile are reported.

The node settles a boundary once every expected stream, the speed topic included, has data at
or past it, so the latency depends on when the first speed sample after the boundary is stamped:
the runs put it ``--speed-phase-ms`` after each whole tenth of a second (0 ms: a speed sample at
each boundary; 50 ms: the mean wait of a speed source with an arbitrary phase; 90 ms: nearly the
worst case).

Per-output cost (in process, no DDS): the time :meth:`ComfortPipeline.pop_outputs` takes for
one output at the default settings with a full 60-s window (fit, comfort from the ORE fit and
from the measured PSD), next to the anchor of pushing the 2 x 1000 samples of that second.

Goal: median latency <= 50 ms at 2 x 1 kHz. Writes ``docs/bench_latency.json``.
Run: ``ROS_DOMAIN_ID=52 .venv/bin/python bench/bench_latency.py`` (about 3 minutes).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_input_rate as bir  # noqa: E402

from beam_comfort_ros.ros.executors import DEFAULT_EXECUTOR  # noqa: E402

DEFAULT_DOMAIN = 52


def run_relay() -> int:
    """The latency anchor: republish at once, as a JointState stamped with the boundary, every
    front journal-box sample that falls on a whole second (raw subscription, no other work)."""
    import struct

    import rclpy
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import Imu, JointState

    from beam_comfort_ros.ros.qos import output_qos, sensor_qos

    rclpy.init()
    node = rclpy.create_node("bench_latency_relay")
    pub = node.create_publisher(JointState, "comfort/profile", output_qos())
    unpack = struct.Struct("<iI").unpack_from

    def on_imu(data: bytes) -> None:
        sec, nanosec = unpack(data, 4)
        if nanosec == 0:
            msg = JointState()
            msg.header.stamp.sec = sec
            pub.publish(msg)

    node.create_subscription(Imu, bir.FRONT, on_imu, sensor_qos(), raw=True)
    # the other inputs as the node has them, callbacks doing nothing
    node.create_subscription(Imu, bir.REAR, lambda _data: None, sensor_qos(), raw=True)
    node.create_subscription(TwistStamped, bir.SPEED, lambda _msg: None, sensor_qos())
    return bir.spin_until_stopped(node, DEFAULT_EXECUTOR)


def measure_latency(env: dict[str, str], seconds: float, rate_hz: float, speed_phase_ms: float,
                    relay: bool = False) -> dict:
    """One run: node (or relay) process + publisher process; latency of every profile."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from beam_comfort_ros.ros.qos import output_qos

    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    received: list[tuple[int, int]] = []
    beam = str(Path(sys.executable).with_name("beam-comfort"))
    node_proc = pub = None
    try:
        me = rclpy.create_node("bench_latency_listener", context=ctx)

        def on_profile(msg: JointState) -> None:
            now = time.time_ns()
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            received.append((stamp, now))

        me.create_subscription(JointState, "comfort/profile", on_profile, output_qos())
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(me)
        stop = threading.Event()

        def spin() -> None:
            while not stop.is_set() and ctx.ok():
                try:
                    executor.spin_once(timeout_sec=0.05)
                except Exception:  # context shut down under us: stop listening
                    break

        spinner = threading.Thread(target=spin, daemon=True)
        spinner.start()
        cmd = ([sys.executable, str(Path(__file__).resolve()), "--role", "relay"] if relay
               else [beam, "node"])
        node_proc = bir._Proc(cmd, env)
        time.sleep(2.0)
        pub = bir._Proc([sys.executable, str(Path(bir.__file__).resolve()), "--role",
                         "publisher", "--rate-hz", f"{rate_hz:g}", "--seconds", f"{seconds:g}",
                         "--speed-phase-ms", f"{speed_phase_ms:g}"], env)
        pub.event("start", 60.0)
        done = pub.event("done", seconds * 3 + 30.0)
        time.sleep(1.5)
        stop.set()
        spinner.join(5.0)
        executor.shutdown()
        me.destroy_node()
    finally:
        if pub is not None:
            pub.stop()
        if node_proc is not None:
            node_proc.stop()
        rclpy.try_shutdown(context=ctx)
    lat_ms = np.array([(now - stamp) / 1e6 for stamp, now in received])
    whole = all(stamp % 1_000_000_000 == 0 for stamp, _ in received)
    return {
        "subscriber": "relay" if relay else "node",
        "rate_hz": rate_hz, "seconds": seconds, "speed_phase_ms": speed_phase_ms,
        "profiles": int(lat_ms.size), "stamps_on_whole_seconds": bool(whole),
        "median_ms": float(np.median(lat_ms)) if lat_ms.size else None,
        "p95_ms": float(np.percentile(lat_ms, 95)) if lat_ms.size else None,
        "min_ms": float(lat_ms.min()) if lat_ms.size else None,
        "max_ms": float(lat_ms.max()) if lat_ms.size else None,
        "publisher_late_median_ms": float(done["lateness_median_ms"]),
        "latencies_ms": [round(float(x), 3) for x in lat_ms],
    }


def per_output_cost(repeats: int = 30) -> dict:
    """Time of one output (pop_outputs at a 1-s boundary, full window) vs the pushes."""
    from beam_comfort_ros.core.params import Settings
    from beam_comfort_ros.core.pipeline import ComfortPipeline
    from beam_comfort_ros.core.synth import synthesize

    rate = 1000.0
    warm_s = 62.0
    rec = synthesize(seconds=warm_s + repeats + 2, rate_hz=rate, seed=4)
    t = rec.imu_stamps_s
    pipe = ComfortPipeline(Settings())
    per_s = int(rate)

    def push(lo: int, hi: int) -> None:
        pipe.push_imu("front", t[lo:hi], rec.front_mps2[lo:hi])
        pipe.push_imu("rear", t[lo:hi], rec.rear_mps2[lo:hi])
        a, b = np.searchsorted(rec.speed_stamps_s, (t[lo], t[hi - 1]), side="right")
        if b > a:
            pipe.push_speed(rec.speed_stamps_s[a:b], rec.speed_mps[a:b])

    n_warm = int(warm_s * rate)
    push(0, n_warm)
    pipe.pop_outputs()
    push_times, pop_times, outputs = [], [], 0
    for k in range(repeats):
        lo = n_warm + k * per_s
        t0 = time.perf_counter()
        push(lo, lo + per_s)
        t1 = time.perf_counter()
        outs = pipe.pop_outputs()
        t2 = time.perf_counter()
        if outs:
            outputs += len(outs)
            push_times.append(t1 - t0)
            pop_times.append((t2 - t1) / len(outs))
    segments = pipe.status().segments_in_window
    cost = {"outputs_timed": outputs, "segments_in_window": int(segments),
            "pop_per_output_ms": 1e3 * statistics.median(pop_times),
            "push_2x1000_samples_ms": 1e3 * statistics.median(push_times)}
    push(n_warm + repeats * per_s, t.size)
    last = pipe.pop_outputs()[-1]
    return cost, last


def what_if_cost(output, variants: int = 10, repeats: int = 20) -> dict:
    """Comfort update of one output (ORE fit + measured PSD) for ``variants`` car bodies
    (f3 from 6 to 15 Hz), models built once, next to the default car alone."""
    from beam_comfort_ros.core.model import CarBodyModel
    from beam_comfort_ros.core.params import Settings

    est = output.estimate
    speed = round(est.speed_mps, 2)
    base = Settings()
    cars = [base.replace({"structure.first_bending_frequency_hz": float(f)})
            for f in np.linspace(6.0, 15.0, variants)]

    def build(s):
        return CarBodyModel(s.car, s.suspension, s.structure, s.comfort.positions_m,
                            f_max_hz=s.comfort.f_max_hz)

    def update(models) -> None:
        for m in models:
            m.comfort_index(speed, est.spatial_psd_function)
            m.comfort_index(speed, est.measured_psd_function)

    t0 = time.perf_counter()
    models = [build(s) for s in cars]
    update(models)
    first = time.perf_counter() - t0
    single = [build(base)]
    update(single)
    times, times_single = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        update(models)
        t1 = time.perf_counter()
        update(single)
        t2 = time.perf_counter()
        times.append(t1 - t0)
        times_single.append(t2 - t1)
    return {"variants": variants, "first_output_incl_build_ms": 1e3 * first,
            "per_output_ms": 1e3 * statistics.median(times),
            "single_ms": 1e3 * statistics.median(times_single)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=40.0)
    p.add_argument("--rate-hz", type=float, default=1000.0)
    p.add_argument("--phases-ms", default="0,50,90",
                   help="speed phases to run, ms after each tenth of a second")
    p.add_argument("--domain", type=int, default=None)
    p.add_argument("--role", choices=("relay",), default=None)
    p.add_argument("--out", default=str(ROOT / "docs" / "bench_latency.json"))
    args = p.parse_args(argv)
    if args.role == "relay":
        return run_relay()
    domain = args.domain if args.domain is not None else int(
        os.environ.get("ROS_DOMAIN_ID", DEFAULT_DOMAIN))
    env = bir.ros_env(domain)
    info = bir.machine_info()
    print(f"machine: {info}", flush=True)
    cost, last = per_output_cost()
    print(f"per-output cost (full window, {cost['segments_in_window']} segments): "
          f"pop_outputs {cost['pop_per_output_ms']:.2f} ms per output; anchor: pushing "
          f"2 x 1000 samples {cost['push_2x1000_samples_ms']:.2f} ms", flush=True)
    whatif = what_if_cost(last)
    print(f"comfort update per output, {whatif['variants']} car variants: "
          f"{whatif['per_output_ms']:.3f} ms (first output incl. building the models "
          f"{whatif['first_output_incl_build_ms']:.1f} ms); default car alone "
          f"{whatif['single_ms']:.3f} ms", flush=True)
    relay = measure_latency(env, min(args.seconds, 20.0), args.rate_hz, 0.0, relay=True)
    print(f"anchor: relay latency at 2 x {args.rate_hz:g} Hz: median {relay['median_ms']:.1f} "
          f"ms, p95 {relay['p95_ms']:.1f} ms", flush=True)
    runs = []
    for phase in [float(x) for x in args.phases_ms.split(",") if x]:
        r = measure_latency(env, args.seconds, args.rate_hz, phase)
        runs.append(r)
        print(f"latency at 2 x {args.rate_hz:g} Hz, speed phase {phase:g} ms: "
              f"{r['profiles']} profiles, median {r['median_ms']:.1f} ms, p95 "
              f"{r['p95_ms']:.1f} ms (min {r['min_ms']:.1f}, max {r['max_ms']:.1f}); "
              f"publisher late median {r['publisher_late_median_ms']:.2f} ms", flush=True)
    out = {"machine": info, "domain_id": domain, "per_output_cost": cost,
           "what_if_cost": whatif, "relay_runs": [relay], "runs": runs,
           "loadavg_end": " ".join(f"{x:.2f}" for x in os.getloadavg())}
    bir.write_json(args.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
