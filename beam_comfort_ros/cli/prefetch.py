"""Run a producer loop in a forked child process while this process consumes its items.

``beam-comfort replay`` spends its time in two halves of about equal size: reading,
decompressing and decoding the chunks, and the comfort pipeline. :class:`ForkedProducer` puts
the first half on a second core. The items reach the consumer in the order the producer made
them, so the outputs are the same as with one process (tested); only the wall time changes.

The child is forked (it inherits the open reader and the imported modules, so it starts in
milliseconds), ignores SIGINT (an interrupt is the parent's to handle; the parent terminates
the child on its way out) and sends its items in small bundles through a pipe. A full pipe
stops the producer, so it runs at most a few bundles ahead and memory stays bounded. What
the producer raises reaches the consumer as :class:`ProducerError` with the original message.
Where forking is not available or not safe (not Linux, no ``fork`` start method, other
Python threads running in this process, or the threads of the ROS middleware), :func:`can_fork`
says so and callers run the loop in-process.

The middleware's threads: once rclpy has created a node in a process (a test session, a
program that embeds the node and replays), the DDS threads stay after ``rclpy.shutdown``; they
are not Python threads, so :mod:`threading` does not see them, but a fork copies their locks
mid-use (Python 3.12 warns: ``DeprecationWarning: This process is multi-threaded, use of fork()
may lead to deadlocks in the child``). The OpenBLAS thread pools of NumPy and SciPy are the
other threads such a process has; they are no reason to refuse, because OpenBLAS shuts them
down before a fork (its ``pthread_atfork`` handler) and Python does not warn about them.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ..core.errors import BeamComfortError

#: items per message through the pipe (fewer, larger pickles)
BUNDLE_ITEMS = 4
#: pipe capacity asked for, bytes (Linux allows up to /proc/sys/fs/pipe-max-size, 1 MiB)
PIPE_BYTES = 1 << 20


#: the package's exceptions, whose messages are meant for users as they are
_OWN_ERRORS = frozenset({"BeamComfortError", "ParameterError", "DataError", "BagError"})


class ProducerError(BeamComfortError, RuntimeError):
    """The producer loop failed in the child process; the message is the child's."""

    def __init__(self, kind: str, message: str, detail: str = "") -> None:
        super().__init__(message)
        #: class name of the exception raised in the child
        self.kind = kind
        #: the child's traceback, for debugging
        self.detail = detail


#: rclpy's extension module: once loaded, the ROS middleware may run threads in this process
_RCLPY_EXTENSION = "rclpy._rclpy_pybind11"


def os_thread_count() -> int:
    """Threads of this process as the kernel counts them (Python's and every library's);
    1 where ``/proc`` cannot tell."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 1


def can_fork() -> bool:
    """True where a producer can be forked safely: Linux (elsewhere system libraries may not
    survive a fork without exec), ``fork`` available, no other Python thread in this process,
    and no threads of the ROS middleware (rclpy loaded and threads beyond this one: see the
    module docstring)."""
    import multiprocessing  # here, not at the top: a one-process replay never needs it

    if not (sys.platform.startswith("linux")
            and "fork" in multiprocessing.get_all_start_methods()
            and threading.active_count() == 1):
        return False
    return _RCLPY_EXTENSION not in sys.modules or os_thread_count() == 1


def _widen(conn: Any) -> None:
    """Let the pipe hold :data:`PIPE_BYTES` (Linux; elsewhere the default stays), so that
    the producer can run a few bundles ahead through the consumer's slower moments."""
    try:
        import fcntl

        fcntl.fcntl(conn.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)
    except (ImportError, OSError, ValueError):
        pass


def send_error(conn: Any, exc: BaseException) -> None:
    """Send ``("error", (kind, message, traceback))`` for ``exc`` through ``conn``, the
    message a forked child ends with when it fails (nothing if the pipe is gone)."""
    try:
        conn.send(("error", (type(exc).__name__, str(exc), traceback.format_exc())))
    except (OSError, ValueError):
        pass


def _child(produce: Callable[[], Iterable[Any]], finish: Callable[[], Any],
           conn: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's handler is the parent's
    try:
        bundle: list[Any] = []
        for item in produce():
            bundle.append(item)
            if len(bundle) >= BUNDLE_ITEMS:
                conn.send(("items", bundle))
                bundle = []
        if bundle:
            conn.send(("items", bundle))
        conn.send(("done", finish()))
    except BaseException as exc:  # noqa: BLE001 - everything is reported to the parent
        send_error(conn, exc)
    finally:
        conn.close()


class ForkedProducer:
    """Items of ``produce()``, made in a forked child process, in their order.

    Parameters
    ----------
    produce : callable
        Returns the iterable of items to make (called in the child). Items must pickle.
    finish : callable
        Called in the child after the last item; its (picklable) return value becomes
        :attr:`result`.
    """

    def __init__(self, produce: Callable[[], Iterable[Any]],
                 finish: Callable[[], Any] = lambda: None) -> None:
        self._produce = produce
        self._finish = finish
        #: what ``finish()`` returned, once the iteration has ended
        self.result: Any = None

    def start(self) -> ProducerStream:
        """Fork the child now; the returned stream yields its items (close it, or run it to
        the end, to end the child)."""
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        receiver, sender = ctx.Pipe(duplex=False)
        _widen(receiver)
        process = ctx.Process(target=_child, args=(self._produce, self._finish, sender),
                              name="beam-comfort-producer", daemon=True)
        # The objects made so far are left out of garbage collection while the child runs:
        # a collection writes into every object it visits, which would copy the pages the
        # two processes share (copy-on-write) in both of them.
        gc.freeze()
        try:
            process.start()
        except BaseException:
            gc.unfreeze()
            raise
        sender.close()
        return ProducerStream(self, process, receiver)

    def __iter__(self) -> Iterator[Any]:
        return self.start()


class ProducerStream:
    """The items of a started :class:`ForkedProducer`; :meth:`close` ends the child."""

    def __init__(self, owner: ForkedProducer, process: Any, receiver: Any) -> None:
        self._owner = owner
        self._process = process
        self._receiver = receiver
        self._pending: list[Any] = []
        self._closed = False

    def __iter__(self) -> ProducerStream:
        return self

    def __next__(self) -> Any:
        try:
            while not self._pending:
                if self._closed:
                    raise StopIteration
                self._receive()
            return self._pending.pop()
        except BaseException:
            self.close()
            raise

    def _receive(self) -> None:
        try:
            kind, payload = self._receiver.recv()
        except EOFError:
            self._process.join(5.0)
            raise ProducerError("EOFError", "the decoding process ended unexpectedly (exit "
                                f"code {self._process.exitcode})") from None
        if kind == "items":
            self._pending = payload[::-1]  # popped from the end
        elif kind == "done":
            self._owner.result = payload
            self.close()
        else:
            name, message, detail = payload
            if name not in _OWN_ERRORS:  # not raised on purpose: say what it was
                message = f"{name} in the decoding process: {message}"
            raise ProducerError(name, message, detail)

    def close(self) -> None:
        """End the child (terminated if still running) and release the pipe."""
        if self._closed:
            return
        self._closed = True
        self._pending = []
        self._receiver.close()
        if self._process.is_alive():
            self._process.terminate()
        self._process.join(5.0)
        gc.unfreeze()
