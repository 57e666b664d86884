"""Benchmark of the live input rate the ``beam_comfort`` node carries, and its CPU cost.

Three processes on localhost DDS, on a benchmark-specific ``ROS_DOMAIN_ID``:

* a **publisher** (``--role publisher``) sending ``sensor_msgs/Imu`` on
  ``journal_box/front/imu`` and ``journal_box/rear/imu`` at ``R`` Hz each (a front and a rear
  sample per tick, pre-serialized with :mod:`beam_comfort_ros.bag.cdr`, stamped with their
  acquisition time on the wall clock; never sent before that time), plus ``speed``
  (TwistStamped) at 10 Hz; sensor-data QoS (best effort), as a DAQ driver would;
* a **subscriber host** (``--role subscriber``) holding either the ``beam_comfort`` node
  (``--kind node``, in-process, so its receive counters can be read) or a bare rclpy
  subscriber whose callbacks do nothing but count (``--kind bare``, the anchor: message
  objects, as a plain ``create_subscription`` gives them; same QoS as the node's inputs;
  ``--kind bare_raw``: the same with ``raw=True``, shown for the CPU comparison). The bare
  subscriber spins rclpy's ``SingleThreadedExecutor`` (what ``rclpy.spin`` uses); the node
  the executor its ``main()`` uses (:mod:`beam_comfort_ros.ros.executors`: rclpy's
  ``EventsExecutor``). ``--kind node_single`` is the node on the single-threaded executor (as
  it ran before), ``--kind bare_events`` the bare subscriber on the events executor: shown
  so that the executor's share and the node's own cost can be told apart. The host
  answers ``mark`` / ``count`` on stdin with one JSON line (messages received per channel,
  process CPU time and wall time);
* the **controller** (no ``--role``): a fresh subscriber host and a fresh publisher per trial;
  a trial passes when every sample sent on both journal-box topics arrived.

Search, per kind (``--kinds``, default bare, node, node_single, bare_events), the kinds' trials
interleaved (so that a change in the load of the shared
machine hits both alike): a rising sweep of 10-s trials, then a bisection between the last
passing and the first failing rate to ``--resolution-hz`` (a rate fails when two trials in a row
lose samples), then the best rate confirmed by one 20-s trial with no loss (stepping down by the
resolution while the confirmation fails). Then one 20-s trial of each
kind (bare, bare_raw, node) at 2 x 1 kHz for the CPU comparison. A trial at which the publisher
itself fell behind its schedule by more than 2 % does not count as a pass (the figure is then
bounded by the publisher).

Goals: node rate >= 90 % of the bare subscriber's; CPU at 2 x 1 kHz <= 1.2 x the bare
subscriber's. Writes ``docs/bench_input_rate.json`` and prints a table.

``--car-body N`` adds N car-body accelerometer streams (``car_body/imu_<i>``, synthetic
channels of a car with f3 = 10 Hz, f_b = 1.2 Hz) at the journal boxes' rate: the publisher
sends them, the bare subscriber subscribes to them too, the node is configured with their
positions; the node also reports the car-body identification's time per output
(``identify_seconds``, wall, and ``identify_cpu_seconds``, the worker
thread's CPU time). Goals: the same ratios on the 2 + N streams, identification <= 20 ms
per output. Writes ``docs/bench_input_rate_car_body.json``.

Run: ``ROS_DOMAIN_ID=51 .venv/bin/python bench/bench_input_rate.py`` (about 5 minutes;
``--quick`` for a 2-minute rough run).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from beam_comfort_ros.ros.executors import DEFAULT_EXECUTOR  # noqa: E402

FRONT = "journal_box/front/imu"
REAR = "journal_box/rear/imu"
SPEED = "speed"
DEFAULT_DOMAIN = 51
SPEED_RATE_HZ = 10.0
#: the executor each kind of subscriber host spins ("node": the node's main() default)
EXECUTOR_OF_KIND = {"bare": "single", "bare_raw": "single", "bare_events": "events",
                    "node": DEFAULT_EXECUTOR, "node_single": "single"}
NODE_KINDS = ("node", "node_single")
#: kinds searched by default: the anchor and the node first, then the two that tell the
#: executor's share from the node's own cost
SEARCH_KINDS = ("bare", "node", "node_single", "bare_events")
#: positions of the car-body accelerometers with --car-body N (the first N), m
BODY_POSITIONS_M = (1.5, 6.5, 11.5, 3.25, 9.75)
#: a trial whose publisher fell behind its schedule by more than this fraction is invalid
PUBLISHER_SLACK = 0.02


# -- environment -------------------------------------------------------------------------------
def ros_env(domain_id: int) -> dict[str, str]:
    """Child environment: localhost-only discovery on ``domain_id``."""
    env = dict(os.environ)
    env.update({
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "AMENT_PREFIX_PATH": env.get("AMENT_PREFIX_PATH", str(Path(sys.executable).parents[1])),
        "MPLBACKEND": "Agg",
        "PYTHONUNBUFFERED": "1",
    })
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def write_json(path: str | Path, obj: object) -> None:
    """Write ``obj`` as indented JSON to ``path`` (making its folder) and say so."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(obj, indent=2) + "\n")
    print(f"wrote {path}")


def machine_info() -> dict[str, str]:
    """nproc, CPU model, Python, numpy, load average."""
    import numpy as np

    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"nproc": str(os.cpu_count()), "cpu": model, "python": platform.python_version(),
            "numpy": np.__version__, "machine": platform.machine(),
            "loadavg": " ".join(f"{x:.2f}" for x in os.getloadavg())}


# -- publisher role ----------------------------------------------------------------------------
@dataclass(frozen=True)
class PublisherReport:
    """What the publisher did: samples per journal-box topic, timing against the schedule."""

    rate_hz: float
    sent_per_topic: int
    duration_s: float
    achieved_rate_hz: float
    lateness_median_ms: float
    lateness_max_ms: float


def body_topic(i: int) -> str:
    return f"car_body/imu_{i}"


def run_publisher(rate_hz: float, seconds: float, seed: int, match_timeout_s: float,
                  speed_rate_hz: float = SPEED_RATE_HZ, speed_phase_ms: float = 37.0,
                  car_body: int = 0) -> int:
    """Publish ``seconds`` of 2 x ``rate_hz`` Imu plus speed; print JSON lines.

    Speed samples are stamped ``speed_phase_ms`` after each multiple of their period (so the
    phase with respect to the node's 1-s publish boundaries is known).
    """
    import numpy as np
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu

    from beam_comfort_ros.bag import cdr
    from beam_comfort_ros.core.synth import synthesize

    n = int(round(rate_hz * seconds))
    body_values = np.empty((0, n))
    if car_body:
        from beam_comfort_ros.core.car_body_synth import synthesize_with_car_body
        from beam_comfort_ros.core.params import Settings

        car = Settings().replace({"structure.first_bending_frequency_hz": 10.0,
                                  "suspension.bounce_frequency_hz": 1.2})
        rec, body = synthesize_with_car_body(car, BODY_POSITIONS_M[:car_body],
                                             seconds=seconds + 1.0, rate_hz=rate_hz,
                                             seed=seed)
        body_values = np.asarray(body.accel_mps2, dtype=float)[:, :n]
    else:
        rec = synthesize(seconds=seconds + 1.0, rate_hz=rate_hz, seed=seed)
    front_values = np.asarray(rec.front_mps2, dtype=float)[:n]
    rear_values = np.asarray(rec.rear_mps2, dtype=float)[:n]
    speed_mps = float(np.mean(rec.speed_mps))
    rclpy.init()
    node = rclpy.create_node("bench_imu_publisher")
    try:
        pubs = [node.create_publisher(Imu, FRONT, qos_profile_sensor_data),
                node.create_publisher(Imu, REAR, qos_profile_sensor_data)]
        body_pubs = [node.create_publisher(Imu, body_topic(i), qos_profile_sensor_data)
                     for i in range(car_body)]
        pubs = pubs + body_pubs
        pub_speed = node.create_publisher(TwistStamped, SPEED, qos_profile_sensor_data)
        deadline = time.monotonic() + match_timeout_s
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() > 0 for p in (*pubs, pub_speed)):
            time.sleep(0.05)
        if not all(p.get_subscription_count() > 0 for p in pubs):
            print(json.dumps({"error": "no subscriber matched"}), flush=True)
            return 1
        time.sleep(1.0)  # let the subscriber side finish matching too
        t0_ns = (time.time_ns() // 1_000_000 + 50) * 1_000_000  # a round ms, 50 ms ahead
        period_ns = 1e9 / rate_hz
        stamps_ns = t0_ns + np.round(np.arange(n) * period_ns).astype(np.int64)
        speed_n = int(seconds * speed_rate_hz)
        speed_period_ns = int(round(1e9 / speed_rate_hz))
        first_ns = -(-t0_ns // speed_period_ns) * speed_period_ns
        speed_ns = (first_ns + int(round(speed_phase_ms * 1e6))
                    + np.arange(speed_n, dtype=np.int64) * speed_period_ns)
        speed_blobs = cdr.encode_twist_stamped_batch(speed_ns, "base_link",
                                                     np.full(speed_n, speed_mps))
        chunk = max(1, int(rate_hz))
        late_ns = np.empty(n, dtype=np.int64)
        print(json.dumps({"event": "start", "t0_ns": int(t0_ns)}), flush=True)
        pub_f, pub_r = pubs[0].publish, pubs[1].publish
        clock = time.time_ns
        sleep = time.sleep
        k_speed = 0
        for lo in range(0, n, chunk):
            hi = min(n, lo + chunk)
            fb = cdr.encode_imu_batch(stamps_ns[lo:hi], "journal_box_front", front_values[lo:hi])
            rb = cdr.encode_imu_batch(stamps_ns[lo:hi], "journal_box_rear", rear_values[lo:hi])
            bb = [cdr.encode_imu_batch(stamps_ns[lo:hi], f"car_body_{i}", body_values[i, lo:hi])
                  for i in range(car_body)]
            body_pub = [p.publish for p in body_pubs]
            due = stamps_ns[lo:hi].tolist()
            for j in range(hi - lo):
                wait_ns = due[j] - clock()
                if wait_ns > 0:
                    sleep(wait_ns * 1e-9)
                pub_f(fb[j])
                pub_r(rb[j])
                for i in range(car_body):
                    body_pub[i](bb[i][j])
                now = clock()
                late_ns[lo + j] = now - due[j]
                while k_speed < speed_n and speed_ns[k_speed] <= now:
                    pub_speed.publish(speed_blobs[k_speed])
                    k_speed += 1
        t_end_ns = time.time_ns()
        duration_s = (t_end_ns - t0_ns) / 1e9
        report = PublisherReport(
            rate_hz=rate_hz, sent_per_topic=n, duration_s=duration_s,
            achieved_rate_hz=n / duration_s if duration_s > 0 else float("nan"),
            lateness_median_ms=float(np.median(late_ns)) / 1e6,
            lateness_max_ms=float(late_ns.max()) / 1e6)
        print(json.dumps({"event": "done", **asdict(report)}), flush=True)
        time.sleep(0.5)  # keep the writers alive while the last samples are delivered
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# -- subscriber role ---------------------------------------------------------------------------
class _Counter:
    """The bare subscriber's callback: count, nothing else."""

    __slots__ = ("n",)

    def __init__(self) -> None:
        self.n = 0

    def __call__(self, _msg) -> None:
        self.n += 1


def node_received(node) -> dict[str, int]:
    """Messages the node has received per channel (drained from the buffers or not)."""
    counts = getattr(node, "received_counts", None)
    if callable(counts):
        return {k: int(v) for k, v in counts().items()}
    # before the node exposed its counters: buffered + already taken
    return {c: int(b.received) + len(b._items) for c, b in node._buffers.items()}


def run_subscriber(kind: str, car_body: int = 0) -> int:
    """Host the node or the bare subscriber; answer ``mark``/``count``/``quit`` on stdin."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import Imu

    from beam_comfort_ros.ros.qos import sensor_qos

    rclpy.init()
    if kind in NODE_KINDS:
        from rclpy.parameter import Parameter

        from beam_comfort_ros.ros.node import ComfortNode

        overrides = []
        if car_body:
            overrides = [Parameter("car_body.positions_m", Parameter.Type.DOUBLE_ARRAY,
                                   list(BODY_POSITIONS_M[:car_body]))]
        node = ComfortNode(parameter_overrides=overrides)

        def counts() -> dict[str, int]:
            return node_received(node)
    else:
        node = rclpy.create_node("bench_bare_subscriber")
        counters = {"front": _Counter(), "rear": _Counter(), "speed": _Counter()}
        qos = sensor_qos()
        raw = kind == "bare_raw"
        node.create_subscription(Imu, FRONT, counters["front"], qos, raw=raw)
        node.create_subscription(Imu, REAR, counters["rear"], qos, raw=raw)
        node.create_subscription(TwistStamped, SPEED, counters["speed"], qos)
        for i in range(car_body):
            counters[body_topic(i)] = _Counter()
            node.create_subscription(Imu, body_topic(i), counters[body_topic(i)], qos, raw=raw)

        def counts() -> dict[str, int]:
            return {c: k.n for c, k in counters.items()}

    def answer() -> None:
        for line in sys.stdin:
            cmd = line.strip()
            if cmd == "quit":
                break
            if cmd in ("mark", "count"):
                print(json.dumps({"event": cmd, "received": counts(),
                                  "cpu_s": time.process_time(),
                                  "wall_s": time.monotonic(),
                                  "identification": identification_costs(node)}), flush=True)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=answer, daemon=True).start()
    print(json.dumps({"event": "ready", "pid": os.getpid()}), flush=True)
    return spin_until_stopped(node, EXECUTOR_OF_KIND[kind])


def identification_costs(node) -> dict[str, float] | None:
    """Time the node's car-body identification took per output (ms: mean, p95, max, outputs;
    wall time, and ``cpu_*`` the worker thread's CPU time where the node records it)."""
    pipeline = getattr(node, "_pipeline", None)
    analysis = getattr(pipeline, "car_body", None)
    costs = getattr(analysis, "identify_seconds", None)
    if not costs:
        return None
    ms = [1e3 * c for c in costs]
    out = {"outputs": len(ms), "mean_ms": sum(ms) / len(ms), "max_ms": max(ms),
           "p95_ms": sorted(ms)[int(0.95 * (len(ms) - 1))]}
    cpu = [1e3 * c for c in getattr(analysis, "identify_cpu_seconds", ())]
    if cpu:
        out.update({"cpu_mean_ms": sum(cpu) / len(cpu), "cpu_max_ms": max(cpu),
                    "cpu_p95_ms": sorted(cpu)[int(0.95 * (len(cpu) - 1))]})
    return out


def spin_until_stopped(node, executor_kind: str = "single") -> int:
    """Spin ``node`` in this thread on the package's executor ``executor_kind`` until SIGINT
    or an external shutdown, then destroy it and shut rclpy down (the benchmarks' helper
    processes end this way); returns 0."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from beam_comfort_ros.ros.executors import make_executor, spin_until_shutdown

    executor = make_executor(executor_kind)
    executor.add_node(node)
    try:
        spin_until_shutdown(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# -- controller --------------------------------------------------------------------------------
class _Proc:
    """A child speaking JSON lines on stdout, stopped with SIGINT and waited for."""

    def __init__(self, args: list[str], env: dict[str, str], stdin: bool = False) -> None:
        self._err = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 (closed in stop)
        self.proc = subprocess.Popen(args, env=env, cwd=str(ROOT), text=True,
                                     stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=self._err)
        self._lines: list[dict] = []

    def event(self, name: str, timeout_s: float) -> dict:
        """Wait for the JSON line with ``"event": name`` (RuntimeError on timeout/exit)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for i, item in enumerate(self._lines):
                if item.get("event") == name or "error" in item:
                    del self._lines[i]
                    if "error" in item:
                        raise RuntimeError(f"child error: {item['error']}")
                    return item
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"no '{name}' from {self.proc.args[2:]}")
            ready, _, _ = select.select([self.proc.stdout], [], [], min(left, 0.5))
            if ready:
                line = self.proc.stdout.readline()
                if not line:
                    self._err.seek(0)
                    err = self._err.read()[-2000:]
                    raise RuntimeError(f"{self.proc.args[2:]} exited: {err}")
                if line.startswith("{"):
                    self._lines.append(json.loads(line))

    def send(self, cmd: str) -> None:
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def stop(self, timeout_s: float = 15.0) -> None:
        if self.proc.poll() is None:
            try:
                if self.proc.stdin is not None:
                    self.send("quit")
                else:
                    self.proc.send_signal(signal.SIGINT)
            except OSError:
                pass
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.send_signal(signal.SIGINT)
                try:
                    self.proc.wait(timeout=timeout_s)
                except subprocess.TimeoutExpired:
                    self.proc.send_signal(signal.SIGTERM)
                    self.proc.wait(timeout=timeout_s)
        for f in (self.proc.stdin, self.proc.stdout, self._err):
            if f is not None:
                f.close()


@dataclass(frozen=True)
class Trial:
    """One trial of one subscriber kind at one rate."""

    kind: str
    rate_hz: float
    seconds: float
    sent_per_topic: int
    received_front: int
    received_rear: int
    cpu_s: float
    wall_s: float
    publisher_rate_hz: float
    publisher_late_median_ms: float
    publisher_late_max_ms: float
    received_body: tuple[int, ...] = ()
    identification: dict | None = None

    @property
    def lost(self) -> int:
        return ((2 + len(self.received_body)) * self.sent_per_topic - self.received_front
                - self.received_rear - sum(self.received_body))

    @property
    def publisher_kept_up(self) -> bool:
        return self.publisher_rate_hz >= (1.0 - PUBLISHER_SLACK) * self.rate_hz

    @property
    def passed(self) -> bool:
        return self.lost == 0 and self.publisher_kept_up

    @property
    def cpu_fraction(self) -> float:
        """CPU seconds of the subscribing process per wall second while samples arrived."""
        return self.cpu_s / self.wall_s if self.wall_s > 0 else float("nan")

    def line(self) -> str:
        verdict = "pass" if self.passed else ("publisher behind" if not self.publisher_kept_up
                                              else f"lost {self.lost}")
        streams = 2 + len(self.received_body)
        body = "".join(f"+{n}" for n in self.received_body)
        ident = ""
        if self.identification:
            ident = (f", identification {self.identification['mean_ms']:.1f} ms mean / "
                     f"{self.identification['max_ms']:.1f} ms max per output")
        return (f"  {self.kind:4s} {streams} x {self.rate_hz:6.0f} Hz for {self.seconds:4.0f} s: "
                f"received {self.received_front}+{self.received_rear}{body} of "
                f"{streams} x {self.sent_per_topic}, CPU {100 * self.cpu_fraction:5.1f} %{ident}, "
                f"publisher {self.publisher_rate_hz:6.0f} Hz (late median "
                f"{self.publisher_late_median_ms:.2f} ms) -> {verdict}")


def run_trial(kind: str, rate_hz: float, seconds: float, env: dict[str, str],
              seed: int = 1, car_body: int = 0) -> Trial:
    """A fresh subscriber host and publisher; count what arrived."""
    me = [sys.executable, str(Path(__file__).resolve())]
    body = ["--car-body", str(car_body)]
    # the subscriber host runs numpy's BLAS on one thread as `beam-comfort node` does
    # (cli.main.one_blas_thread); with more, small products in the identification start
    # threads that wait for each other on this shared machine
    from beam_comfort_ros.cli.main import one_blas_thread

    sub_env = dict(env)
    one_blas_thread(sub_env)
    sub = _Proc(me + ["--role", "subscriber", "--kind", kind] + body, sub_env, stdin=True)
    pub = None
    try:
        sub.event("ready", 60.0)
        pub = _Proc(me + ["--role", "publisher", "--rate-hz", f"{rate_hz:g}",
                          "--seconds", f"{seconds:g}", "--seed", str(seed)] + body, env)
        pub.event("start", 60.0)
        sub.send("mark")
        start = sub.event("mark", 10.0)
        done = pub.event("done", seconds * 3 + 30.0)
        sub.send("mark")
        end = sub.event("mark", 10.0)
        time.sleep(1.0)  # let the last samples in (and the node's worker drain them)
        sub.send("count")
        final = sub.event("count", 10.0)
    finally:
        if pub is not None:
            pub.stop()
        sub.stop()
    return Trial(
        kind=kind, rate_hz=rate_hz, seconds=seconds, sent_per_topic=int(done["sent_per_topic"]),
        received_front=int(final["received"]["front"]),
        received_rear=int(final["received"]["rear"]),
        cpu_s=end["cpu_s"] - start["cpu_s"], wall_s=end["wall_s"] - start["wall_s"],
        publisher_rate_hz=float(done["achieved_rate_hz"]),
        publisher_late_median_ms=float(done["lateness_median_ms"]),
        publisher_late_max_ms=float(done["lateness_max_ms"]),
        received_body=tuple(int(final["received"].get(body_topic(i), 0))
                            for i in range(car_body)),
        identification=final.get("identification"))


@dataclass(frozen=True)
class SearchResult:
    kind: str
    max_rate_hz: float | None
    bounded_by_publisher: bool
    trials: tuple[Trial, ...]


def _search_steps(kind: str, *, start_hz: float, step_hz: float, resolution_hz: float,
                  max_hz: float, sweep_s: float, confirm_s: float):
    """The search of one kind as a generator: yields ``(rate_hz, seconds, retry)`` requests,
    is sent each request's :class:`Trial`, and returns the :class:`SearchResult`."""
    trials: list[Trial] = []

    def trial(rate: float, seconds: float, retry: bool = True):
        t = yield (rate, seconds, retry)
        trials.append(t)
        return t

    good, bad = None, None
    publisher_bound = False
    rate = start_hz
    while rate <= max_hz:
        t = yield from trial(rate, sweep_s)
        if t.passed:
            good = rate
            rate += step_hz
        else:
            bad = rate
            publisher_bound = not t.publisher_kept_up
            break
    if good is None:
        # below the start rate: halve until something passes
        rate = start_hz / 2
        while rate >= resolution_hz and good is None:
            t = yield from trial(rate, sweep_s)
            if t.passed:
                good = rate
            else:
                bad = rate
                rate /= 2
        if good is None:
            return SearchResult(kind, None, publisher_bound, tuple(trials))
    while bad is not None and bad - good > resolution_hz:
        mid = round((good + bad) / 2 / resolution_hz) * resolution_hz
        if mid in (good, bad):
            break
        t = yield from trial(mid, sweep_s)
        if t.passed:
            good = mid
        else:
            bad = mid
            publisher_bound = publisher_bound or not t.publisher_kept_up
    confirmed = None
    candidate = good
    for _ in range(6):
        t = yield from trial(candidate, confirm_s, retry=False)
        if t.passed:
            confirmed = candidate
            break
        candidate -= resolution_hz
        if candidate <= 0:
            break
    return SearchResult(kind, confirmed, publisher_bound and bad is not None and
                        confirmed == good, tuple(trials))


def search_all(kinds: tuple[str, ...], env: dict[str, str], log, car_body: int = 0,
               **options) -> dict[str, SearchResult]:
    """Highest loss-free per-topic rate of each kind (sweep, bisection, confirmation), the
    kinds' trials interleaved so that a change of the machine's load hits them alike."""
    steps = {k: _search_steps(k, **options) for k in kinds}
    pending = {k: next(g) for k, g in steps.items()}
    results: dict[str, SearchResult] = {}
    while pending:
        for kind in list(pending):
            rate, seconds, retry = pending[kind]
            t = run_trial(kind, rate, seconds, env, car_body=car_body)
            log(t.line())
            if retry and not t.passed and t.publisher_kept_up:
                # the machine is shared: a rate fails only when it fails twice in a row
                t = run_trial(kind, rate, seconds, env, car_body=car_body)
                log(t.line() + " (second try)")
            try:
                pending[kind] = steps[kind].send(t)
            except StopIteration as stop:
                results[kind] = stop.value
                del pending[kind]
    return results


def trial_dict(t: Trial) -> dict:
    return {**asdict(t), "lost": t.lost, "passed": t.passed, "cpu_fraction": t.cpu_fraction}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--role", choices=("publisher", "subscriber"))
    p.add_argument("--kind", choices=tuple(EXECUTOR_OF_KIND), default="node")
    p.add_argument("--kinds", default=",".join(SEARCH_KINDS),
                   help="kinds whose highest rate is searched, comma-separated (bare and "
                   "node always; default %(default)s)")
    p.add_argument("--rate-hz", type=float, default=1000.0)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--speed-rate-hz", type=float, default=SPEED_RATE_HZ)
    p.add_argument("--speed-phase-ms", type=float, default=37.0)
    p.add_argument("--domain", type=int, default=None,
                   help=f"ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID or {DEFAULT_DOMAIN})")
    p.add_argument("--quick", action="store_true", help="5-s sweep, 10-s confirmation")
    p.add_argument("--start-hz", type=float, default=1000.0)
    p.add_argument("--step-hz", type=float, default=1000.0)
    p.add_argument("--resolution-hz", type=float, default=250.0)
    p.add_argument("--max-hz", type=float, default=10000.0)
    p.add_argument("--skip-search", action="store_true", help="only the 2 x 1 kHz CPU trials")
    p.add_argument("--car-body", type=int, default=0, metavar="N",
                   help="also N car-body accelerometer streams car_body/imu_<i> at the same "
                   f"rate (the node configured with positions {list(BODY_POSITIONS_M)[:3]}...)"
                   "; writes docs/bench_input_rate_car_body.json by default")
    p.add_argument("--cpu-seconds", type=float, default=None, metavar="T",
                   help="length of the CPU trials (default: the confirmation length; with "
                   "--car-body give 90 or more: the identification starts after 40 s of data)")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if not 0 <= args.car_body <= len(BODY_POSITIONS_M):
        p.error(f"--car-body must be in [0, {len(BODY_POSITIONS_M)}]")
    if args.out is None:
        args.out = str(ROOT / "docs" / ("bench_input_rate_car_body.json" if args.car_body
                                        else "bench_input_rate.json"))
    if args.role == "publisher":
        return run_publisher(args.rate_hz, args.seconds, args.seed, match_timeout_s=30.0,
                             speed_rate_hz=args.speed_rate_hz,
                             speed_phase_ms=args.speed_phase_ms, car_body=args.car_body)
    if args.role == "subscriber":
        return run_subscriber(args.kind, args.car_body)

    domain = args.domain if args.domain is not None else int(
        os.environ.get("ROS_DOMAIN_ID", DEFAULT_DOMAIN))
    env = ros_env(domain)
    sweep_s, confirm_s = (5.0, 10.0) if args.quick else (10.0, 20.0)
    info = machine_info()
    print(f"machine: {info}", flush=True)
    t_begin = time.monotonic()
    results = {}
    if not args.skip_search:
        kinds = tuple(dict.fromkeys(("bare", "node", *filter(None, args.kinds.split(",")))))
        unknown = [k for k in kinds if k not in EXECUTOR_OF_KIND]
        if unknown:
            p.error(f"--kinds: unknown {', '.join(unknown)}; known: "
                    f"{', '.join(EXECUTOR_OF_KIND)}")
        print(f"searching the highest loss-free rate ({', '.join(kinds)}, interleaved)",
              flush=True)
        results = search_all(kinds, env, lambda s: print(s, flush=True),
                             start_hz=args.start_hz, step_hz=args.step_hz,
                             resolution_hz=args.resolution_hz, max_hz=args.max_hz,
                             sweep_s=sweep_s, confirm_s=confirm_s, car_body=args.car_body)
    streams = 2 + args.car_body
    print(f"CPU at {streams} x 1 kHz", flush=True)
    cpu = {}
    cpu_s = confirm_s if args.cpu_seconds is None else args.cpu_seconds
    for kind in ("bare", "bare_raw", "node", "node_single"):
        cpu[kind] = run_trial(kind, 1000.0, cpu_s, env, car_body=args.car_body)
        print(cpu[kind].line(), flush=True)

    out: dict = {"machine": info, "domain_id": domain, "car_body_streams": args.car_body,
                 "sweep_s": sweep_s,
                 "confirm_s": confirm_s, "resolution_hz": args.resolution_hz,
                 "elapsed_s": time.monotonic() - t_begin,
                 "loadavg_end": " ".join(f"{x:.2f}" for x in os.getloadavg())}
    for kind, r in results.items():
        out[f"{kind}_max_rate_hz"] = r.max_rate_hz
        out[f"{kind}_bounded_by_publisher"] = r.bounded_by_publisher
        out[f"{kind}_trials"] = [trial_dict(t) for t in r.trials]
    for kind, t in cpu.items():
        out[f"{kind}_cpu_2x1khz"] = trial_dict(t)
    print("\nresults")
    if results and all(r.max_rate_hz for r in results.values()):
        ratio = results["node"].max_rate_hz / results["bare"].max_rate_hz
        out["rate_ratio"] = ratio
        print(f"  highest loss-free rate: node {streams} x {results['node'].max_rate_hz:.0f} Hz, "
              f"bare subscriber {streams} x {results['bare'].max_rate_hz:.0f} Hz: "
              f"{100 * ratio:.0f} % (goal >= 90 %: {'met' if ratio >= 0.9 else 'not met'})")
    for kind, r in results.items():
        bound = []
        if r.max_rate_hz is not None and not any(
                not t.passed and t.rate_hz > r.max_rate_hz for t in r.trials):
            bound.append(f"no rate up to --max-hz {args.max_hz:g} failed: a lower bound")
        if r.bounded_by_publisher:
            bound.append("bounded by the publisher")
        out[f"{kind}_lower_bound"] = bool(bound)
        rate = "none" if r.max_rate_hz is None else f"{streams} x {r.max_rate_hz:.0f} Hz"
        print(f"    {kind} ({EXECUTOR_OF_KIND[kind]} executor): {rate}"
              + (f" ({'; '.join(bound)})" if bound else ""))
    cpu_ratio = cpu["node"].cpu_fraction / cpu["bare"].cpu_fraction
    out["cpu_ratio_2x1khz"] = cpu_ratio
    ident = cpu["node"].identification
    if ident:
        out["identification_ms_per_output"] = ident
        print(f"  identification per output (node, {ident['outputs']} outputs): mean "
              f"{ident['mean_ms']:.1f} ms, p95 {ident['p95_ms']:.1f} ms, max "
              f"{ident['max_ms']:.1f} ms (goal <= 20 ms)")
        if "cpu_mean_ms" in ident:
            print(f"    CPU time of the worker thread: mean {ident['cpu_mean_ms']:.1f} ms, p95 "
                  f"{ident['cpu_p95_ms']:.1f} ms, max {ident['cpu_max_ms']:.1f} ms")
    print(f"  CPU at {streams} x 1 kHz: node {100 * cpu['node'].cpu_fraction:.1f} %, bare "
          f"{100 * cpu['bare'].cpu_fraction:.1f} % of a core: {cpu_ratio:.2f} x "
          f"(goal <= 1.2 x: {'met' if cpu_ratio <= 1.2 else 'not met'})")
    write_json(args.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
