"""``beam-comfort play BAG``: publish a recording on DDS, like ``ros2 bag play``.

Every message goes out as its recorded CDR bytes (no decoding), on its recorded topic (or the
``--remap`` target) with the QoS its recorded publishers offered (reliability and durability;
reliable/volatile when the bag does not say). Messages keep their file order and are paced by
their log time divided by ``--rate``. With ``--clock``, ``/clock`` (``rosgraph_msgs/Clock``)
carries the bag time of the play head, about ``--clock-hz`` times a second and before every
message, so nodes with ``use_sim_time:=true`` follow the recording. Before the first message
the player waits up to ``--wait-for-subscribers`` seconds for every topic to have a
subscriber, so the start of the recording is not lost, and warns about the topics that still
have none (with no wait: one second into the playback), once a message was published.
``--start-offset`` counts from the first message of the recording and may be up to its
duration (at the duration, only the messages of its last instant are played). Exit code 0 at
the end of the bag, 130 when interrupted (SIGINT/SIGTERM), 1 for a bag it cannot read or a
``--topics`` name it does not hold, 2 for a bad option, such as a start offset past the end of
the recording (found before playing when the bag says how long it lasts, else after a pass
that published nothing).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import TYPE_CHECKING, Any

from ..ros.session import absolute_topic
from .main import doc_summary

#: with ``--wait-for-subscribers 0``, topics without a subscriber are named this long into
#: the playback, s
NO_WAIT_CHECK_S = 1.0

if TYPE_CHECKING:
    from rclpy.publisher import Publisher


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("play", help="publish a recording on DDS (like ros2 bag play)",
                       description=doc_summary(__doc__))
    p.add_argument("bag", metavar="BAG", help="rosbag2 directory, .mcap or .db3 file")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument("--loop", action="store_true", help="start again at the end")
    p.add_argument("--clock", action="store_true", help="publish /clock with the bag time")
    p.add_argument("--clock-hz", type=float, default=100.0,
                   help="/clock publication rate with --clock (default 100 Hz)")
    p.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                   help="publish topic FROM as TO; repeatable")
    p.add_argument("--topics", nargs="+", metavar="T", help="play only these topics")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                   help="skip the first S seconds of the bag (0 to its duration)")
    p.add_argument("--wait-for-subscribers", type=float, default=1.0, metavar="S",
                   help="wait up to S s for a subscriber on every topic before starting "
                   "(default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def parse_remaps(items: list[str]) -> dict[str, str]:
    """``["a:=b", ...]`` → ``{"/a": "/b"}``; raises ParameterError on a malformed item."""
    from ..core.errors import ParameterError

    out: dict[str, str] = {}
    for item in items:
        src, sep, dst = item.partition(":=")
        if not sep or not src.strip() or not dst.strip():
            raise ParameterError("--remap", item, "expected FROM:=TO")
        out[absolute_topic(src.strip())] = absolute_topic(dst.strip())
    return out


def unsubscribed_warning(alone: list[str], played: int, waited_s: float) -> str:
    """The warning about the topics ``alone`` that nobody subscribes to.

    Parameters
    ----------
    alone : list of str
        The published topics without a subscriber.
    played : int
        How many topics are published in all.
    waited_s : float
        How long the player waited for subscribers, s.

    Returns
    -------
    str
        ``beam-comfort play: warning: ...``, naming every topic of ``alone``.
    """
    names = ", ".join(sorted(alone))
    who = f"nobody subscribes to {names}" if len(alone) == played \
        else f"no subscriber on {names}"
    return (f"beam-comfort play: warning: {who} after {waited_s:g} s; playing anyway (the "
            "messages are lost)")


def _offered_profiles(info) -> list:
    from ..bag.schemas import QosProfile, parse_qos_profiles
    from ..core.errors import BagError

    raw = getattr(info, "offered_qos_profiles", None)
    if isinstance(raw, list) and all(isinstance(p, QosProfile) for p in raw):
        return raw
    try:
        return parse_qos_profiles(raw)
    except BagError:
        return []


def run(args: argparse.Namespace) -> int:
    from ..core.errors import ParameterError

    if not args.rate > 0:
        raise ParameterError("--rate", args.rate, "must be > 0")
    if args.clock and not args.clock_hz > 0:
        raise ParameterError("--clock-hz", args.clock_hz, "must be > 0")
    if not (math.isfinite(args.start_offset) and args.start_offset >= 0):
        raise ParameterError("--start-offset", args.start_offset,
                             "must be a number of seconds >= 0")
    remaps = parse_remaps(args.remap)
    player = Player(args, remaps)
    player.check_start_offset()
    return player.run()


def seconds_text(ns: int) -> str:
    """A duration of ``ns`` nanoseconds in seconds, to 10 significant digits and no trailing
    zeros (``89998000000`` -> ``89.998``)."""
    return f"{ns / 1e9:.10g}"


class Player:
    """Publishes one bag; see the module docstring."""

    def __init__(self, args: argparse.Namespace, remaps: dict[str, str]) -> None:
        from ..bag.storage import open_bag

        self.args = args
        self.remaps = remaps
        self.reader = open_bag(args.bag)
        wanted = {absolute_topic(t) for t in args.topics} if args.topics else None
        self.topics = {name: info for name, info in self.reader.topics.items()
                       if wanted is None or absolute_topic(name) in wanted}
        if wanted is not None:
            missing = wanted - {absolute_topic(t) for t in self.topics}
            if missing:
                from ..core.errors import BagError

                listed = ", ".join(sorted(self.reader.topics)) or "none"
                raise BagError(f"{args.bag}: no topic {', '.join(sorted(missing))} in the "
                               f"recording (topics: {listed})")
        self._reported = 0
        self._warned = False
        #: the wait for subscribers ended with topics alone: warn at the first message
        self._warn_when_publishing = False
        #: log time of the last message read in a pass (what the recording lasts when its
        #: summary does not say), ns
        self._last_log_ns: int | None = None
        self._publishers_by_topic: dict[str, Any] = {}
        self._report_problems()

    def _offset_ns(self) -> int:
        return int(round(self.args.start_offset * 1e9))

    def check_start_offset(self) -> None:
        """Refuse a ``--start-offset`` past the end of the recording, when its time span is
        known before playing (from the summary or ``metadata.yaml``).

        Raises
        ------
        ParameterError
            If the offset is larger than the recording's duration (the message names both).
        """
        from ..core.errors import ParameterError

        start, end = self.reader.start_time_ns, self.reader.end_time_ns
        if start is None or end is None:
            return  # found after a pass that published nothing
        duration_ns = int(end) - int(start)
        if self._offset_ns() > duration_ns:
            raise ParameterError("--start-offset", self.args.start_offset,
                                 f"past the end of {self.args.bag}, which lasts "
                                 f"{seconds_text(duration_ns)} s (give an offset from 0 "
                                 f"to {seconds_text(duration_ns)})")

    def _nothing_played(self) -> int:
        """What a pass that published no message means: a recording with no message of the
        played topics (exit 0, said so), or an offset past their last message.

        Raises
        ------
        ParameterError
            If messages were there, all before ``--start-offset``.
        """
        from ..core.errors import ParameterError
        from .main import EXIT_OK

        of = f" of {', '.join(sorted(self.topics))}" if self.args.topics else ""
        start = self._start_time_ns()
        if start is None or self._last_log_ns is None:
            print(f"beam-comfort play: nothing to play: {self.args.bag} holds no message{of}",
                  file=sys.stderr)
            return EXIT_OK
        last = f"the last one is {seconds_text(self._last_log_ns - start)} s into the recording"
        if self.reader.end_time_ns is not None:
            last += f", which lasts {seconds_text(int(self.reader.end_time_ns) - start)} s"
        raise ParameterError("--start-offset", self.args.start_offset,
                             f"no message{of} at or after it in {self.args.bag} ({last})")

    def _report_problems(self) -> None:
        """Print the reader's problems not printed yet (a damaged chunk is only found when
        the player reaches it)."""
        problems = list(getattr(self.reader, "problems", ()) or ())
        for problem in problems[self._reported:]:
            print(f"beam-comfort play: {self.args.bag}: {problem}", file=sys.stderr)
        self._reported = len(problems)

    def run(self) -> int:
        from ..ros.session import tool_session
        from .main import EXIT_INTERRUPTED, EXIT_OK

        try:
            with tool_session("beam_comfort_player") as (node, _executor):
                publishers = self._publishers(node)
                self._publishers_by_topic = {
                    self.remaps.get(absolute_topic(n), absolute_topic(n)): p
                    for n, p in publishers.items()}
                if not publishers:
                    print("beam-comfort play: nothing to play", file=sys.stderr)
                    return EXIT_OK
                clock_pub = None
                if self.args.clock:
                    from rosgraph_msgs.msg import Clock

                    from ..ros.qos import output_qos

                    clock_pub = node.create_publisher(Clock, "/clock", output_qos(depth=1))
                self._wait_for_subscribers(list(publishers.values()))
                first_pass = True
                while True:
                    published = self._play_once(publishers, clock_pub)
                    self._report_problems()
                    if first_pass and not published:
                        return self._nothing_played()  # nothing for --loop to repeat
                    first_pass = False
                    if not self.args.loop:
                        break
                time.sleep(0.5)  # let reliable samples in flight reach their readers
                return EXIT_OK
        except KeyboardInterrupt:
            return EXIT_INTERRUPTED

    def _publishers(self, node) -> dict[str, Publisher]:
        from ..bag.reader import message_class
        from ..bag.schemas import SENSOR_DATA_QOS
        from ..ros.qos import playback_qos

        publishers: dict[str, Publisher] = {}
        for name, info in self.topics.items():
            cls = message_class(info.msgtype)
            if cls is None:
                print(f"beam-comfort play: skipping {name}: message type {info.msgtype} is not "
                      "installed", file=sys.stderr)
                continue
            offered = _offered_profiles(info)
            if not offered and info.msgtype in ("sensor_msgs/msg/Imu",):
                offered = [SENSOR_DATA_QOS]
            qos = playback_qos(offered)
            target = self.remaps.get(absolute_topic(name), name)
            publishers[name] = node.create_publisher(cls, target, qos)
        return publishers

    def _wait_for_subscribers(self, publishers: list) -> None:
        deadline = time.monotonic() + max(self.args.wait_for_subscribers, 0.0)
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in publishers):
                time.sleep(1.0)  # discovery of the other side completes
                return
            time.sleep(0.02)
        if self.args.wait_for_subscribers > 0:
            # said with the first message: a pass that publishes nothing loses nothing
            self._warn_when_publishing = True

    def warn_unsubscribed(self) -> list[str]:
        """Warn (once) about the topics nobody subscribes to; returns them."""
        if self._warned:
            return []
        self._warned = True
        alone = [name for name, pub in self._publishers_by_topic.items()
                 if pub.get_subscription_count() == 0]
        if alone:
            print(unsubscribed_warning(alone, len(self._publishers_by_topic),
                                       self._waited_s()), file=sys.stderr)
        return alone

    def _waited_s(self) -> float:
        return max(self.args.wait_for_subscribers, NO_WAIT_CHECK_S)

    def _play_once(self, publishers: dict[str, Publisher], clock_pub) -> int:
        """Play the bag once from ``--start-offset``; returns how many messages were
        published."""
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock

        from ..core.stamps import NS_PER_S
        from .progress import Progress

        rate = self.args.rate
        start_ns = self._start_time_ns()
        if start_ns is None:
            return 0
        first_ns = start_ns + self._offset_ns()
        duration_s = max(self._end_time_ns() - first_ns, 0) / 1e9
        clock_period = 1.0 / self.args.clock_hz if clock_pub is not None else None
        clock_msg = Clock(clock=Time())
        last_clock_ns = -1

        def publish_clock(bag_ns: int) -> None:
            nonlocal last_clock_ns
            if bag_ns <= last_clock_ns:
                return
            last_clock_ns = bag_ns
            clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(bag_ns, NS_PER_S)
            clock_pub.publish(clock_msg)

        t0 = time.monotonic()
        next_clock = t0
        quiet = self.args.quiet
        published = 0
        last_ns = -1
        with Progress(duration_s / rate, "play", unit="s") as progress:
            for msg in self.reader.messages(list(publishers)):
                last_ns = max(last_ns, msg.log_time_ns)
                if msg.log_time_ns < first_ns:
                    continue
                target = t0 + (msg.log_time_ns - first_ns) / 1e9 / rate
                while True:
                    now = time.monotonic()
                    if clock_pub is not None and clock_period is not None \
                            and now >= next_clock:
                        head_ns = first_ns + int((now - t0) * rate * 1e9)
                        publish_clock(min(head_ns, msg.log_time_ns))
                        next_clock = now + clock_period
                    if now >= target:
                        break
                    wake = target if clock_period is None else min(target, next_clock)
                    time.sleep(max(wake - now, 0.0))
                if clock_pub is not None:
                    publish_clock(msg.log_time_ns)
                publishers[msg.topic].publish(bytes(msg.data))
                published += 1
                if not self._warned and (self._warn_when_publishing
                                         or time.monotonic() - t0 >= NO_WAIT_CHECK_S):
                    self.warn_unsubscribed()  # after the wait, or with no wait
                if len(self.reader.problems) != self._reported:
                    self._report_problems()
                if not quiet:
                    progress.update(time.monotonic() - t0)
        if last_ns >= 0:
            self._last_log_ns = int(last_ns)
        return published

    def _start_time_ns(self) -> int | None:
        if self.reader.start_time_ns is not None:
            return int(self.reader.start_time_ns)
        for msg in self.reader.messages(list(self.topics)):  # no summary: first message
            return int(msg.log_time_ns)
        return None

    def _end_time_ns(self) -> int:
        return int(self.reader.end_time_ns or 0)
