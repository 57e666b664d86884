"""The node's executors: choice, errors, and a spin that ends with its context."""

from __future__ import annotations

import threading
import time

import pytest

from beam_comfort_ros.ros.executors import (
    DEFAULT_EXECUTOR,
    EXECUTORS,
    make_executor,
    spin_until_shutdown,
)


def test_unknown_executor_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="'multi'"):
        make_executor("multi")


def test_default_is_one_of_the_choices() -> None:
    assert DEFAULT_EXECUTOR in EXECUTORS


@pytest.mark.parametrize("kind", EXECUTORS)
def test_spin_runs_callbacks_and_ends_when_the_context_is_shut_down(kind: str,
                                                                    domain_id: int) -> None:
    """rclpy 7.1's EventsExecutor.spin() keeps running after a shutdown; the loop of
    :func:`spin_until_shutdown` returns within one poll period, with every message on the way
    delivered to its callback."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Int32

    from beam_comfort_ros.ros.qos import output_qos

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("executor_probe", context=ctx, start_parameter_services=False)
    executor = make_executor(kind, context=ctx)
    executor.add_node(node)
    got: list[int] = []
    node.create_subscription(Int32, "probe", lambda m: got.append(m.data), output_qos(50))
    pub = node.create_publisher(Int32, "probe", output_qos(50))
    done = threading.Event()

    def run() -> None:
        spin_until_shutdown(executor, ctx, poll_s=0.1)
        done.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        for i in range(20):
            pub.publish(Int32(data=i))
        while len(got) < 20 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert got == list(range(20))
        assert not done.is_set()
        t0 = time.monotonic()
        ctx.shutdown()
        assert done.wait(5.0), f"{kind}: spin still running 5 s after the shutdown"
        assert time.monotonic() - t0 < 2.0
    finally:
        rclpy.try_shutdown(context=ctx)
        thread.join(5)
        executor.shutdown()
        node.destroy_node()
