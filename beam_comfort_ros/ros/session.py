"""A short-lived rclpy session for the command-line tools (play, record, monitor).

Each tool gets its own :class:`rclpy.Context` with rclpy's signal handlers off, one node without
parameter services, and the executor the node runs on (:mod:`.executors`: rclpy's events
executor, so that a recorder or a monitor of the 2 x 1 kHz journal boxes costs a fraction of
a core beside the node on the train's computer); everything is torn down in order on the way
out, and the previous signal handlers are put back.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from .executors import DEFAULT_EXECUTOR, make_executor


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@contextmanager
def tool_session(node_name: str,
                 on_signal: Callable[[int, Any], None] | None = None) -> Iterator[tuple[Any, Any]]:
    """Yield ``(node, executor)`` for a command-line tool.

    Parameters
    ----------
    node_name : str
        Name of the tool's node (e.g. ``"beam_comfort_player"``).
    on_signal : callable, optional
        Handler for SIGINT and SIGTERM. By default SIGTERM raises ``KeyboardInterrupt`` like
        SIGINT does, so both stop the tool the same way.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    handled = (signal.SIGINT, signal.SIGTERM) if on_signal else (signal.SIGTERM,)
    previous = {s: signal.signal(s, on_signal or _raise_interrupt) for s in handled}
    context = rclpy.Context()
    node = executor = None
    try:
        # no command line for rcl: the tool's own options (play's --remap FROM:=TO) are not
        # ROS arguments, and rcl would apply them as global remappings
        rclpy.init(args=[node_name], context=context,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(node_name, context=context, start_parameter_services=False)
        executor = make_executor(DEFAULT_EXECUTOR, context=context)
        executor.add_node(node)
        yield node, executor
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        for s, handler in previous.items():
            signal.signal(s, handler)


def absolute_topic(topic: str) -> str:
    """``"speed"`` → ``"/speed"``: topic names as a recording and the ROS graph list them."""
    return topic if topic.startswith("/") else "/" + topic
