"""``beam-comfort record OUT [TOPIC...]``: record topics into a rosbag2 MCAP bag.

Like ``ros2 bag record``: the named topics, or every topic the graph shows when none is named
(``/rosout`` and ``/parameter_events`` only when named; hidden topics never), discovered
again every ``--discovery-period`` seconds so that late publishers are recorded too. Messages
are taken raw (CDR bytes, no decoding) by subscriptions that match the publishers' QoS
(reliable when they all are, a deep queue), handed to a writer thread and written with their
receive time as log time; the bag records the publishers' offered QoS and their type. SIGINT
or SIGTERM (or ``--duration`` / ``--max-messages``) stops the recording and closes the bag
(summary, ``metadata.yaml``). Exit code 130 after SIGINT (interrupted), 0 after SIGTERM,
``--duration`` or ``--max-messages``; the bag is closed the same way in every case.
"""

from __future__ import annotations

import argparse
import queue
import signal
import sys
import threading
import time

from ..ros.session import absolute_topic
from .main import EXIT_INTERRUPTED, EXIT_OK, doc_summary

EXCLUDED_BY_DEFAULT = ("/rosout", "/parameter_events")

#: Subscription queue depth: a second of 2 x 1 kHz journal boxes and more.
RECORD_DEPTH = 5000


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record topics into an MCAP bag (like ros2 bag record)",
                       description=doc_summary(__doc__))
    p.add_argument("out", metavar="OUT", help="bag directory to create")
    # default=[]: without it argparse lists TOPIC as required when OUT is missing
    p.add_argument("topics", nargs="*", default=[], metavar="TOPIC",
                   help="topics to record (default: every topic the graph shows, found again "
                   "every --discovery-period s; /rosout and /parameter_events only when named)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after S seconds of wall time")
    p.add_argument("--max-messages", type=int, metavar="N",
                   help="stop after N messages in total")
    p.add_argument("--discovery-period", type=float, default=1.0, metavar="S",
                   help="look for new topics every S seconds (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..core.errors import ParameterError

    if args.duration is not None and not args.duration > 0:
        raise ParameterError("--duration", args.duration, "must be > 0")
    if args.max_messages is not None and args.max_messages <= 0:
        raise ParameterError("--max-messages", args.max_messages, "must be > 0")
    if not args.discovery_period > 0:
        raise ParameterError("--discovery-period", args.discovery_period, "must be > 0")
    return Recorder(args).run()


class _WriterThread(threading.Thread):
    """Owns the BagWriter: every call to it happens here, fed through a queue."""

    _STOP = object()

    def __init__(self, path: str) -> None:
        super().__init__(name="beam_comfort_record_writer", daemon=True)
        from ..bag.writer import BagWriter

        self.writer = BagWriter(path)
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.written = 0
        self.error: BaseException | None = None

    def run(self) -> None:
        q = self.queue
        while True:
            item = q.get()
            if item is self._STOP:
                break
            if self.error is not None:
                continue
            try:
                if item[0] == "msg":
                    self.writer.write(item[1], item[2], item[3])
                    self.written += 1
                else:
                    _, name, msgtype, offered = item
                    self.writer.add_topic(name, msgtype, offered)
            except Exception as exc:  # reported by the recorder
                self.error = exc

    def finish(self) -> None:
        self.queue.put(self._STOP)
        self.join()
        self.writer.close()


class Recorder:
    """Records topics; see the module docstring."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.wanted = [absolute_topic(t) for t in args.topics] if args.topics else None
        self.subscriptions: dict[str, object] = {}
        self.received = 0
        self._lock = threading.Lock()

    def run(self) -> int:
        from ..ros.session import tool_session

        stop = threading.Event()
        signals: list[int] = []

        def on_signal(signum: int, frame: object) -> None:
            signals.append(signum)
            stop.set()

        writer = _WriterThread(self.args.out)
        writer.start()
        try:
            with tool_session("beam_comfort_recorder", on_signal=on_signal) as (node, executor):
                try:
                    self._record(node, executor, writer, stop)
                finally:
                    for sub in self.subscriptions.values():
                        if sub is not None:
                            node.destroy_subscription(sub)
        finally:
            writer.finish()
        if writer.error is not None:
            print(f"beam-comfort record: error: {writer.error}", file=sys.stderr)
            return 1
        topics = sum(1 for s in self.subscriptions.values() if s is not None)
        print(f"beam-comfort record: {writer.written} messages on {topics} topics -> "
              f"{self.args.out}", file=sys.stderr)
        return EXIT_INTERRUPTED if signal.SIGINT in signals else EXIT_OK

    def _record(self, node, executor, writer: _WriterThread, stop: threading.Event) -> None:
        from .progress import Progress

        t0 = time.monotonic()
        next_discovery = t0
        limit = self.args.max_messages
        with Progress(self.args.duration or 1.0, "record") as progress:
            while not stop.is_set():
                now = time.monotonic()
                if now >= next_discovery:
                    self._discover(node, writer)
                    next_discovery = now + self.args.discovery_period
                if self.args.duration is not None and now - t0 >= self.args.duration:
                    break
                if limit is not None and self.received >= limit:
                    break
                if writer.error is not None:
                    break
                executor.spin_once(timeout_sec=0.05)
                if not self.args.quiet and self.args.duration:
                    progress.update(now - t0, f"{self.received} messages")

    def _discover(self, node, writer: _WriterThread) -> None:
        from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

        from ..bag.reader import message_class
        from ..ros.qos import bag_qos, subscription_qos_for

        for name, types in node.get_topic_names_and_types():
            if name in self.subscriptions or not types:
                continue
            if self.wanted is not None:
                if name not in self.wanted:
                    continue
            elif name in EXCLUDED_BY_DEFAULT or topic_or_service_is_hidden(name):
                continue
            infos = [i for i in node.get_publishers_info_by_topic(name)
                     if i.node_name != node.get_name()]
            if not infos:
                continue
            msgtype = types[0]
            cls = message_class(msgtype)
            if cls is None:
                print(f"beam-comfort record: skipping {name}: type {msgtype} is not installed",
                      file=sys.stderr)
                self.subscriptions[name] = None
                continue
            offers = [i.qos_profile for i in infos if i.topic_type == msgtype]
            writer.queue.put(("topic", name, msgtype, [bag_qos(q) for q in offers]))

            def callback(data: bytes, topic: str = name, put=writer.queue.put) -> None:
                put(("msg", topic, data, time.time_ns()))
                self.received += 1

            self.subscriptions[name] = node.create_subscription(
                cls, name, callback, subscription_qos_for(offers, RECORD_DEPTH), raw=True)
