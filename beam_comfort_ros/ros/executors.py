"""The executor that spins the live node, chosen and run in one place.

rclpy's :class:`~rclpy.executors.SingleThreadedExecutor` rebuilds its wait set and runs every
callback through Python generators and tasks: at a few thousand journal-box samples a second
that alone takes a whole core, so the executor thread, not the node's work, sets the highest
input rate the node carries. rclpy's ``EventsExecutor`` (``rclpy.experimental``, in Jazzy's
rclpy 7.1) dispatches from C++ and only enters Python for the callback itself; with it the
node carries more than a bare subscriber on the single-threaded executor, at a fraction of
its CPU (``docs/performance.md``, "Live input rate").

``"events"`` is the default; ``"single"`` (the single-threaded executor) stays one option
away (``beam-comfort node --executor single``) for an rclpy without the events executor or
should it misbehave. Both are spun by :func:`spin_until_shutdown`, never by their own
``spin()``: rclpy 7.1's ``EventsExecutor.spin()`` does not return once the context is shut
down (it keeps a core busy instead), so the loop checks the context between short
``spin_once`` calls.
"""

from __future__ import annotations

from typing import Any

#: the executors :func:`make_executor` builds
EXECUTORS = ("events", "single")
#: the executor the node runs on unless told otherwise
DEFAULT_EXECUTOR = "events"
#: longest wait of one ``spin_once`` (s): how late a shutdown is noticed at worst
SPIN_POLL_S = 0.5


def make_executor(kind: str = DEFAULT_EXECUTOR, *, context: Any = None) -> Any:
    """A new executor of ``kind`` (one of :data:`EXECUTORS`) on ``context`` (rclpy's default
    context when None).

    Raises
    ------
    ValueError
        For an unknown ``kind``, or ``"events"`` with an rclpy that has no events executor.
    """
    if kind not in EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}; got {kind!r}")
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError as exc:
            raise ValueError("executor 'events' needs rclpy.experimental.EventsExecutor "
                             f"(rclpy >= 7.1), which this rclpy lacks ({exc}); use "
                             "'single'") from exc
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)


def spin_until_shutdown(executor: Any, context: Any = None,
                        poll_s: float = SPIN_POLL_S) -> None:
    """Run ``executor``'s callbacks until ``context`` (rclpy's default context when None) is
    shut down, and return then (a shutdown during a ``spin_once`` included, which rclpy
    reports as ``ExternalShutdownException``); exceptions of the callbacks and of signal
    handlers propagate."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    if context is None:
        context = rclpy.get_default_context()
    while context.ok():
        try:
            executor.spin_once(timeout_sec=poll_s)
        except ExternalShutdownException:
            if context.ok():
                raise
            return
