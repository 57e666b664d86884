"""Shared ROS fixtures: a fresh rclpy Context per test on a test-file-specific domain, the
environment for child processes, and starting/stopping children with SIGINT.

Every test file that touches DDS has its own ``ROS_DOMAIN_ID`` (31-39, see
:data:`DOMAIN_IDS`), and discovery is confined to this machine, so parallel runs of other
test files or other projects do not see each other's traffic.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.executable).parent.parent
BEAM_COMFORT = str(Path(sys.executable).with_name("beam-comfort"))

#: Domain ids by test file (and e2e variant); each DDS-using test has its own.
DOMAIN_IDS = {
    "test_ros_params": 31,
    "test_node_inprocess": 32,
    "test_diagnostics": 33,
    "test_monitor": 34,
    "test_play_record": 35,
    "test_node_e2e": 36,
    "test_node_e2e_sim_time": 37,
    "test_node_shutdown": 38,
    "spare": 39,
    "test_param_cli": 40,
    "test_car_body_node": 41,
    # nodes are created, but their callbacks are called directly
    "test_fast_paths": 53,
    "test_node_fix": 54,
    "test_fork_after_ros": 55,
    "test_executors": 56,
    # rclpy.init only (refused arguments): no participant is made
    "test_params_file": 59,
    # nodes refused at start-up (a participant is made, nothing is published)
    "test_node_start_overrides": 87,
}

# Property-based tests draw the same examples on every run ("repeatable", the default: a red
# CI run can be replayed); HYPOTHESIS_PROFILE=explore draws new ones each run (`make fuzz`).
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False, database=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

os.environ.setdefault("AMENT_PREFIX_PATH", str(VENV))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")


def domain_for(request: pytest.FixtureRequest) -> int:
    name = Path(str(request.node.fspath)).stem
    return DOMAIN_IDS.get(name, DOMAIN_IDS["spare"])


@pytest.fixture
def domain_id(request: pytest.FixtureRequest) -> int:
    """The ROS domain of the current test file."""
    return domain_for(request)


@pytest.fixture
def ros_context(domain_id: int):
    """A fresh, initialised rclpy Context on the file's domain; shut down afterwards."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def ros_env(domain_id: int) -> dict[str, str]:
    """Environment of a child process on ``domain_id``, discovery confined to localhost."""
    env = dict(os.environ)
    env.update({
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "AMENT_PREFIX_PATH": env.get("AMENT_PREFIX_PATH", str(VENV)),
        "MPLBACKEND": "Agg",
        "PYTHONUNBUFFERED": "1",
    })
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


class Child:
    """A child process with its output in files, stopped with SIGINT and waited for."""

    def __init__(self, args: list[str], env: dict[str, str], log_dir: Path, name: str) -> None:
        self.name = name
        self.stdout_path = log_dir / f"{name}.out"
        self.stderr_path = log_dir / f"{name}.err"
        self._out = open(self.stdout_path, "wb")  # noqa: SIM115 (closed in stop)
        self._err = open(self.stderr_path, "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(args, env=env, stdout=self._out, stderr=self._err,
                                     cwd=str(ROOT))

    def wait(self, timeout_s: float) -> int:
        return self.proc.wait(timeout=timeout_s)

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 15.0) -> int:
        """Send ``sig`` (if still running) and wait; SIGTERM as a second try."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.send_signal(signal.SIGTERM)
                self.proc.wait(timeout=timeout_s)
        self._out.close()
        self._err.close()
        return self.proc.returncode

    @property
    def stdout(self) -> str:
        if not self._out.closed:
            self._out.flush()
        return self.stdout_path.read_text(errors="replace")

    @property
    def stderr(self) -> str:
        if not self._err.closed:
            self._err.flush()
        return self.stderr_path.read_text(errors="replace")


@pytest.fixture
def children(tmp_path: Path):
    """Start children with ``start(args, env, name)``; all are stopped (SIGINT) at the end."""
    started: list[Child] = []

    def start(args: list[str], env: dict[str, str], name: str) -> Child:
        child = Child(args, env, tmp_path, name)
        started.append(child)
        return child

    try:
        yield start
    finally:
        for child in reversed(started):
            child.stop()


def spin_until(executor, predicate, timeout_s: float, step_s: float = 0.02) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step_s)
    return bool(predicate())


# -- synthetic input for in-process node tests ------------------------------------------------
class Feed:
    """A synthetic recording as the node would receive it: serialized Imu payloads and
    TwistStamped messages, with the data-time stamps (integer ns, as on the wire)."""

    def __init__(self, seconds: float = 24.0, rate_hz: float = 200.0, seed: int = 3,
                 **synth_kwargs) -> None:
        import numpy as np

        from beam_comfort_ros.bag import cdr
        from beam_comfort_ros.core.synth import synthesize

        rec = synthesize(seconds=seconds, rate_hz=rate_hz, seed=seed, **synth_kwargs)
        self.rec = rec
        self.imu_ns = np.round(rec.imu_stamps_s * 1e9).astype(np.int64)
        self.speed_ns = np.round(rec.speed_stamps_s * 1e9).astype(np.int64)
        self.front = np.asarray(rec.front_mps2, dtype=float).copy()
        self.rear = np.asarray(rec.rear_mps2, dtype=float).copy()
        self.speed = np.asarray(rec.speed_mps, dtype=float).copy()
        self.start_s = float(self.imu_ns[0]) / 1e9
        self._cdr = cdr

    def imu_blobs(self, channel: str, lo: int, hi: int) -> list[bytes]:
        values = self.front if channel == "front" else self.rear
        return self._cdr.encode_imu_batch(self.imu_ns[lo:hi], channel, values[lo:hi])

    def speed_msgs(self, lo: int, hi: int) -> list:
        from geometry_msgs.msg import TwistStamped

        out = []
        for t, v in zip(self.speed_ns[lo:hi], self.speed[lo:hi], strict=True):
            msg = TwistStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t), 1_000_000_000)
            msg.twist.linear.x = float(v)
            out.append(msg)
        return out

    def imu_index(self, t_rel_s: float) -> int:
        import numpy as np

        return int(np.searchsorted(self.imu_ns, self.imu_ns[0] + int(t_rel_s * 1e9)))

    def speed_index(self, t_rel_s: float) -> int:
        import numpy as np

        return int(np.searchsorted(self.speed_ns, self.imu_ns[0] + int(t_rel_s * 1e9)))

    def into_node(self, node, t_from_s: float, t_to_s: float,
                  channels: tuple[str, ...] = ("front", "rear", "speed")) -> None:
        """Call the node's subscription callbacks with the samples in [t_from, t_to) s."""
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import Imu

        subs = node.input_subscriptions
        lo, hi = self.imu_index(t_from_s), self.imu_index(t_to_s)
        for channel in ("front", "rear"):
            if channel not in channels:
                continue
            for blob in self.imu_blobs(channel, lo, hi):
                subs[channel].callback(blob if node.raw_imu else deserialize_message(blob, Imu))
        if "speed" in channels:
            for msg in self.speed_msgs(self.speed_index(t_from_s), self.speed_index(t_to_s)):
                subs["speed"].callback(msg)

    def into_pipeline(self, pipeline, t_from_s: float, t_to_s: float) -> None:
        """Push the same samples straight into a pipeline (stamps as the node sees them)."""
        lo, hi = self.imu_index(t_from_s), self.imu_index(t_to_s)
        stamps = self.imu_ns[lo:hi] / 1e9
        pipeline.push_imu("front", stamps, self.front[lo:hi])
        pipeline.push_imu("rear", stamps, self.rear[lo:hi])
        slo, shi = self.speed_index(t_from_s), self.speed_index(t_to_s)
        pipeline.push_speed(self.speed_ns[slo:shi] / 1e9, self.speed[slo:shi])


def make_node(ctx, **kwargs):
    """A ComfortNode in ``ctx`` without its worker thread (the test drives it)."""
    from beam_comfort_ros.ros.node import ComfortNode

    kwargs.setdefault("start_worker", False)
    return ComfortNode(context=ctx, **kwargs)


def outputs_equal(a, b, rtol: float = 1e-12) -> bool:
    """Same stamps, A_v, segments, distance and comfort indices (headline, ORE fit and
    measured PSD)."""
    import numpy as np

    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if x.stamp_s != y.stamp_s or x.estimate.segments != y.estimate.segments:
            return False
        if not np.isclose(x.estimate.a_v_m_rad, y.estimate.a_v_m_rad, rtol=rtol, atol=0):
            return False
        for f in ("comfort_index", "comfort_index_measured_psd", "comfort_index_ore_fit"):
            if not np.allclose(getattr(x, f), getattr(y, f), rtol=rtol, atol=0):
                return False
        if not np.isclose(x.distance_m, y.distance_m, rtol=rtol, atol=0, equal_nan=True):
            return False
    return True
