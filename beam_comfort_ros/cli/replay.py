"""``beam-comfort replay BAG --out DIR``: the comfort pipeline over a recording, offline.

No DDS: the bag is read chunk by chunk (:meth:`BagReader.message_batches`), the journal-box
and speed messages are decoded in bulk by :mod:`beam_comfort_ros.bag.cdr` and fed to the same
:class:`~beam_comfort_ros.core.pipeline.ComfortPipeline` the live node drives, so the outputs
equal the node's for the same recording. Written to ``DIR``:

``summary.json``
    ``positions_m``, ``final`` (last output), ``timeline`` (every output), ``inputs`` (per
    topic: ``messages`` read, ``used`` = handed to the pipeline (for the speed and the fix:
    and not dropped by it), ``dropped`` = messages by reason: ``wrong_type``,
    ``undecodable``, and for the speed and the fix the pipeline's sample reasons; for the
    journal boxes and car-body accelerometers ``segments_dropped`` = Welch segments the
    pipeline dropped, by reason), ``parameters`` (flat settings); also ``bag`` (what was read)
    and ``notes`` (everything that was skipped, cut or dropped, in words).
``comfort/``
    A rosbag2 bag of ``/comfort/profile`` and ``/track/estimate`` (JointState), log time =
    the output's data stamp.
``comfort_heatmap.png``, ``a_v.png``
    c_I along the car over time and distance; A_v over time with its 95 % interval.
``sections.csv``, ``sections.geojson``, ``along_line.png``
    One row per ``sections.length_m`` of distance; a LineString per section when the
    recording has a ``/fix`` topic (sensor_msgs/NavSatFix); c_I and sigma_D1 against km
    (:mod:`.along_line_files`).
``validation.png``
    With car-body accelerometers: measured and predicted c_I over time at every car-body
    position (:mod:`.car_body_report`).
``report.html``
    One self-contained page of the run, its results and figures (:mod:`.report`); with
    ``--baseline RUN_DIR`` the run beside an earlier one.

summary.json also holds ``spectrum`` (the last window's measured spatial spectrum and its ORE
fit) and ``bag.first_stamp_s`` (where the journal-box data begin: times in the plots and the report
count from it).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core import streams as registry
from ..core import topics
from ..core.errors import BagError, ParameterError
from ..core.jsonsafe import json_safe_dict
from . import car_body_report, replay_figures

if TYPE_CHECKING:  # pragma: no cover
    from ..core.params import Settings
    from ..core.pipeline import ComfortOutput, ComfortPipeline

DEFAULT_FRONT_TOPIC = registry.stream("front").bag_topic
DEFAULT_REAR_TOPIC = registry.stream("rear").bag_topic
DEFAULT_SPEED_TOPIC = registry.stream("speed").bag_topic
PROFILE_TOPIC = topics.bag_topic(topics.PROFILE)
ESTIMATE_TOPIC = topics.bag_topic(topics.ESTIMATE)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay", help="run the comfort estimate over a recording, offline and fast",
        description="Replay a rosbag2/MCAP recording through the comfort pipeline without "
        "DDS, as fast as the machine allows. Writes DIR/summary.json, DIR/comfort/ (a bag of "
        "the output topics) and plots.")
    p.add_argument("bag", metavar="BAG", help="bag directory, .mcap or .db3 file")
    p.add_argument("--params", metavar="FILE", help="ROS 2 params file (config/comfort.yaml)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   dest="assignments", help="override one parameter (repeatable)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output directory (new or empty, unless --overwrite)")
    p.add_argument("--overwrite", action="store_true",
                   help="write into a directory that holds files already (the outputs of "
                   "an earlier replay are replaced)")
    p.add_argument("--front-topic", default=DEFAULT_FRONT_TOPIC, metavar="T",
                   help=f"front journal-box Imu topic (default {DEFAULT_FRONT_TOPIC})")
    p.add_argument("--rear-topic", default=DEFAULT_REAR_TOPIC, metavar="T",
                   help=f"rear journal-box Imu topic (default {DEFAULT_REAR_TOPIC})")
    p.add_argument("--speed-topic", default=DEFAULT_SPEED_TOPIC, metavar="T",
                   help=f"TwistStamped speed topic (default {DEFAULT_SPEED_TOPIC})")
    p.add_argument("--no-plots", action="store_true",
                   help="skip the PNG plots (and the figures of report.html)")
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    p.add_argument("--baseline", metavar="RUN_DIR",
                   help="an earlier replay (its directory) to set beside this one in "
                   "report.html, e.g. the run without the --set of a what-if")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="1: one process; 2: read and decode in a second process (default: 2 "
                   "on a multi-core machine for a bag of 120000 messages or more; same "
                   "outputs)")
    p.set_defaults(func=run)


def load_settings(params: str | None, assignments: list[str]) -> Settings:
    """Settings from an optional params file and ``NAME=VALUE`` overrides (a name given twice
    takes the later value, as a wrapper script's overrides expect; ParameterError)."""
    from ..core.params import Settings, parse_assignment, settings_from_params_file

    settings = settings_from_params_file(params) if params else Settings()
    if assignments:
        settings = settings.replace(dict(parse_assignment(a) for a in assignments))
    return settings


#: what replay writes into its output directory (with ``--overwrite``, removed once the
#: options, the recording and its topics have been checked)
OUTPUT_NAMES = ("summary.json", "comfort", "comfort_heatmap.png", "a_v.png", "report.html",
                "sections.csv", "sections.geojson", "along_line.png", "validation.png")


def _one_box_note(missing: Sequence[str], inputs: Mapping[str, Any], front_topic: str,
                  rear_topic: str) -> str | None:
    """The note of a recording with one journal box only (a dead sensor, a box not
    recorded), else None: replayed from the other box when the missing one is on its default
    topic; a topic chosen with ``--front-topic``/``--rear-topic`` that is not there stays an
    error (a typo)."""
    defaults = {"front": DEFAULT_FRONT_TOPIC, "rear": DEFAULT_REAR_TOPIC}
    chosen = {"front": front_topic, "rear": rear_topic}
    if len(missing) != 1:
        return None
    box = inputs[missing[0]].channel
    if box not in chosen or chosen[box] != defaults[box]:
        return None
    other = "rear" if box == "front" else "front"
    return (f"no topic {missing[0]} in the recording: the estimate is the {other} journal "
            f"box's alone (it runs over the same rail, so A_v and c_I hold; no check of the "
            f"speed against the front/rear delay, and speed.source=delay has no speed); if "
            f"the {box} box was recorded under another name, give it with --{box}-topic")


def check_out_dir(out: str | Path, overwrite: bool) -> None:
    """Refuse an output directory that holds files unless ``overwrite`` (nothing is removed
    here: :func:`replay` with ``clear`` removes an earlier replay's outputs once the
    recording and the options have been checked, so that a mistyped option costs nothing).

    Raises
    ------
    ParameterError
        ``--out`` names a file, or a directory in use without ``overwrite``.
    """
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ParameterError("--out", str(path), "is a file, not a directory")
    if not path.is_dir():
        return
    entries = sorted(e.name for e in path.iterdir())
    if entries and not overwrite:
        raise ParameterError("--out", str(path), f"directory is in use (holds "
                             f"{listed_names(entries)}); choose a new one or pass --overwrite")


def listed_names(names: list[str]) -> str:
    """The first four of ``names``, comma-separated (``...`` after them when more): what an
    output directory in the way holds, in a message."""
    return ", ".join(names[:4]) + (", ..." if len(names) > 4 else "")


def clear_outputs(out: Path) -> None:
    """Remove the outputs of an earlier replay (:data:`OUTPUT_NAMES`) from ``out``, so that
    none is left stale beside the new ones; other files stay."""
    import shutil

    for name in OUTPUT_NAMES:
        target = out / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        elif target.exists() or target.is_symlink():
            target.unlink()


def make_pipeline(settings: Settings) -> ComfortPipeline:
    """The pipeline replay drives by default (see ``pipeline_factory`` of :func:`replay`)."""
    from ..core.pipeline import ComfortPipeline

    return ComfortPipeline(settings)


@dataclass
class _Input:
    topic: str
    expected_type: str
    channel: str
    messages: int = 0
    decoded: int = 0
    dropped: dict[str, int] = field(default_factory=dict)

    def drop(self, reason: str, n: int) -> None:
        if n:
            self.dropped[reason] = self.dropped.get(reason, 0) + int(n)


@dataclass(frozen=True)
class ReplayResult:
    """Figures of one replay."""

    summary: dict[str, Any]
    messages: int
    wall_s: float
    data_s: float
    outputs: int
    #: 2 when a second process read and decoded the recording, else 1
    processes: int = 1
    #: wall time spent on the plots and report.html after the replay itself (not in wall_s)
    figures_s: float = 0.0
    #: ``summary`` as written to summary.json (:func:`~..core.jsonsafe.json_safe_dict`)
    written: dict[str, Any] | None = None

    @property
    def messages_per_s(self) -> float:
        return self.messages / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def real_time_factor(self) -> float:
        return self.data_s / self.wall_s if self.wall_s > 0 else math.inf


@dataclass(frozen=True)
class DecodedBatch:
    """The samples of one topic in one chunk (or group of chunks), as replay hands them to
    the pipeline.

    ``messages`` counts the batch's messages; ``samples`` holds those that were decoded
    (stamps, values, and why each message neither decoder could read was left out), empty
    when ``msgtype`` is not the topic's expected type.
    """

    block: int
    topic: str
    msgtype: str
    messages: int
    samples: registry.StreamSamples


#: replay hands the pipeline the samples of consecutive chunks together, about this many
#: messages at a time (the pipeline's results do not depend on how samples are grouped; its
#: cost per call does)
GROUP_MESSAGES = 16384


def decoded_batches(reader: Any, expected_types: Mapping[str, str],
                    group_messages: int | None = None) -> Iterator[DecodedBatch]:
    """Read and decode the batches of the topics in ``expected_types`` (topic -> type).

    Consecutive chunks are grouped until they hold ``group_messages`` messages of these
    topics; per group, one :class:`DecodedBatch` per topic and type, in the order of their
    first message, numbered (``block``) by the group's first chunk. ``group_messages``
    defaults to :data:`GROUP_MESSAGES`.
    """
    if group_messages is None:
        group_messages = GROUP_MESSAGES
    group: dict[tuple[str, str], list[DecodedBatch]] = {}
    count, last_block = 0, -1
    for batch in _chunk_batches(reader, expected_types):
        if count >= group_messages and batch.block != last_block:
            yield from _merged(group)
            group, count = {}, 0
        group.setdefault((batch.topic, batch.msgtype), []).append(batch)
        count += batch.messages
        last_block = batch.block
    yield from _merged(group)


def _merged(group: dict[tuple[str, str], list[DecodedBatch]]) -> Iterator[DecodedBatch]:
    import numpy as np

    first = min((parts[0].block for parts in group.values()), default=0)
    for parts in group.values():
        samples = parts[0].samples if len(parts) == 1 else registry.StreamSamples(
            np.concatenate([p.samples.stamps_ns for p in parts]),
            np.concatenate([p.samples.values for p in parts]),
            tuple(f for p in parts for f in p.samples.failed))
        yield DecodedBatch(first, parts[0].topic, parts[0].msgtype,
                           sum(p.messages for p in parts), samples)


def _chunk_batches(reader: Any, expected_types: Mapping[str, str]) -> Iterator[DecodedBatch]:
    """One :class:`DecodedBatch` per topic and chunk."""
    import numpy as np

    from ..bag import cdr
    from ..bag.navsat import fix_samples
    from ..ros import conversions

    empty = registry.StreamSamples(np.zeros(0, dtype=np.int64), np.zeros(0))
    for batch in reader.message_batches(list(expected_types)):
        expected = expected_types[batch.topic]
        if batch.msgtype != expected:
            yield DecodedBatch(batch.block, batch.topic, batch.msgtype, len(batch), empty)
            continue
        if expected == registry.NAVSATFIX_TYPE:
            yield DecodedBatch(batch.block, batch.topic, batch.msgtype, len(batch),
                               fix_samples(batch.datas))
            continue
        decode = (cdr.decode_linear_x_buffer if expected == registry.TWIST_STAMPED_TYPE
                  else cdr.decode_accel_z_buffer)
        decoded = decode(batch.buffer, batch.data_offsets, batch.data_lengths)
        # What the fixed layout does not cover (another encapsulation, extra bytes) goes
        # through rclpy, as the live node does; what rclpy cannot read either is dropped and
        # counted.
        samples = conversions.channel_samples(decoded, lambda i, b=batch: b.datas[i],
                                              expected)
        yield DecodedBatch(batch.block, batch.topic, batch.msgtype, len(batch), samples)


#: below this many messages replay runs in one process by default: forking the reading
#: process costs more than it saves on a short bag (measured: docs/performance.md, "Fast
#: start"; about one minute of 2 x 1 kHz journal boxes)
FORK_MIN_MESSAGES = 120_000


def default_jobs(messages: int | None = None) -> int:
    """Processes replay uses by default: 2 (reading and decoding apart) on a multi-core
    machine for a bag of at least :data:`FORK_MIN_MESSAGES` messages (or of unknown size),
    else 1."""
    import os

    if messages is not None and messages < FORK_MIN_MESSAGES:
        return 1
    return 2 if (os.cpu_count() or 1) > 1 else 1


def check_topics(front_topic: str, rear_topic: str, speed_topic: str) -> None:
    """Refuse input topics that are not three different ones.

    Raises
    ------
    ParameterError
        Naming the three topics.
    """
    if len({front_topic, rear_topic, speed_topic}) != 3:
        raise ParameterError("--front-topic/--rear-topic/--speed-topic",
                             [front_topic, rear_topic, speed_topic],
                             "the three input topics must differ")


def replay(bag: str | Path, out_dir: str | Path, settings: Settings, *,
           front_topic: str = DEFAULT_FRONT_TOPIC, rear_topic: str = DEFAULT_REAR_TOPIC,
           speed_topic: str = DEFAULT_SPEED_TOPIC, plots: bool = True,
           on_progress: Callable[[int, int, int], None] | None = None,
           jobs: int | None = None,
           pipeline_factory: Callable[[Settings], ComfortPipeline] = make_pipeline,
           report_html: bool = True, baseline: str | Path | None = None,
           clear: bool = False, group_messages: int | None = None) -> ReplayResult:
    """Replay ``bag`` through the pipeline and write the outputs to ``out_dir``.

    ``clear``: remove an earlier replay's outputs from ``out_dir`` (:func:`clear_outputs`)
    once the options, the recording and its topics have been checked, before writing.

    ``on_progress(done_messages, total_messages, outputs)`` is called after every group of
    chunks (``group_messages``, default :data:`GROUP_MESSAGES`: see :func:`decoded_batches`).
    ``jobs=2`` reads and decodes the recording in a second (forked) process while this one
    runs the pipeline; ``jobs=1`` does everything here. The
    outputs are the same; the default is :func:`default_jobs` (one process for a bag of fewer
    than :data:`FORK_MIN_MESSAGES` messages), and one process is used where
    forking is not safe (:func:`~beam_comfort_ros.cli.prefetch.can_fork`).
    ``pipeline_factory(settings)`` makes the pipeline (tests give one that records).

    Raises
    ------
    BagError
        If the bag cannot be read, lacks the journal-box topics, or ``out_dir`` cannot be
        written.
    """
    from ..bag.storage import open_bag
    from .prefetch import ForkedProducer, can_fork

    auto_jobs = jobs is None
    jobs = default_jobs() if jobs is None else jobs
    # the figures are drawn on two cores whatever the bag's length, unless --jobs 1
    figure_processes = default_jobs() if auto_jobs else jobs
    if isinstance(jobs, bool) or jobs not in (1, 2):
        raise ParameterError("--jobs", jobs, "must be 1 (one process) or 2 (reading and "
                             "decoding in a second process)")
    check_topics(front_topic, rear_topic, speed_topic)
    t_start = time.perf_counter()
    reader = open_bag(bag)
    if auto_jobs:
        jobs = default_jobs(reader.message_count)
    chosen = {"front": front_topic, "rear": rear_topic, "speed": speed_topic}
    inputs = {}
    for spec in registry.active_streams(settings):
        topic = chosen.get(spec.name, spec.bag_topic)
        if topic in inputs or (topic not in reader.topics and not spec.listed_when_absent):
            continue
        inputs[topic] = _Input(topic, spec.msgtype, spec.name)
    notes = list(reader.problems)
    missing = [t for t, inp in inputs.items()
               if registry.stream(inp.channel).required and t not in reader.topics]
    one_box = _one_box_note(missing, inputs, front_topic, rear_topic)
    if one_box is not None:
        notes.append(one_box)
        missing = []
    if missing:
        if not reader.topics and reader.problems:
            # a recording damaged before its first message: say so, not "wrong topic"
            raise BagError(f"{bag}: no message could be read: {'; '.join(reader.problems)}")
        listed = ", ".join(sorted(reader.topics)) or "none"
        damaged = f" (the recording: {'; '.join(reader.problems)})" if reader.problems else ""
        raise BagError(f"{bag}: no topic {' or '.join(missing)} in the recording "
                       f"(topics: {listed}){damaged}; choose them with "
                       "--front-topic/--rear-topic")
    if speed_topic not in reader.topics:
        notes.append(f"no topic {speed_topic} in the recording; speed.source="
                     f"{settings.speed.source}")
    for body_note in (absent_car_body_note(settings, inputs, reader.topics),
                      unconfigured_car_body_note(settings, reader.topics)):
        if body_note is not None:
            notes.append(body_note)
    for topic, inp in inputs.items():
        info = reader.topics.get(topic)
        if info is not None and info.msgtype != inp.expected_type:
            notes.append(f"topic {topic} has type {info.msgtype}, expected "
                         f"{inp.expected_type}: its {info.message_count} messages are dropped")

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if clear:
            clear_outputs(out)
    except OSError as exc:
        raise BagError(f"{out}: cannot create output directory: {exc}") from None

    expected_types = {t: inp.expected_type for t, inp in inputs.items()}
    # matplotlib is imported by the figure server while the replay runs (replay_figures)
    server = replay_figures.FigureServer.start() if plots and figure_processes > 1 else None
    producer = None
    source: Iterator[DecodedBatch] | None = None
    try:
        if jobs > 1 and can_fork():
            # reading and decoding in a second process (started first, so that it works
            # while this one sets up), the pipeline here
            producer = ForkedProducer(lambda: decoded_batches(reader, expected_types,
                                                              group_messages),
                                      lambda: list(reader.problems))
            source = producer.start()
        else:
            source = decoded_batches(reader, expected_types, group_messages)
        return _run_replay(reader, source, producer, inputs, notes, out, settings, bag,
                           t_start, plots, on_progress, pipeline_factory, report_html,
                           baseline, figure_processes, server)
    finally:
        close = getattr(source, "close", None)
        if close is not None:
            close()
        if server is not None:
            server.close()


def _run_replay(reader: Any, source: Iterator[DecodedBatch], producer: Any,
                inputs: dict[str, _Input], notes: list[str], out: Path, settings: Settings,
                bag: str | Path, t_start: float, plots: bool,
                on_progress: Callable[[int, int, int], None] | None,
                pipeline_factory: Callable[[Settings], ComfortPipeline],
                write_html: bool = True, baseline: str | Path | None = None,
                figure_processes: int = 1,
                server: replay_figures.FigureServer | None = None) -> ReplayResult:
    import numpy as np

    from ..bag.writer import BagWriter
    from ..core.stamps import ns_of, seconds
    from ..ros import conversions
    from . import along_line_files, report

    pipeline = pipeline_factory(settings)
    outputs: list[ComfortOutput] = []
    writer = BagWriter(out / "comfort", overwrite=True)
    writer.add_topic(PROFILE_TOPIC, "sensor_msgs/msg/JointState")
    writer.add_topic(ESTIMATE_TOPIC, "sensor_msgs/msg/JointState")
    if settings.car_body.positions_m:
        from ..ros import car_body_msgs

        writer.add_topic(car_body_report.VALIDATION_BAG_TOPIC, "sensor_msgs/msg/JointState")
        writer.add_topic(car_body_report.IDENTIFIED_BAG_TOPIC, "sensor_msgs/msg/JointState")

    def emit(more_to_come: Collection[str] = (), end_of_input: bool = False) -> None:
        for output in pipeline.pop_outputs(more_to_come, end_of_input=end_of_input):
            outputs.append(output)
            sec, nanosec = conversions.split_seconds(output.stamp_s)
            log_ns = max(0, ns_of(sec, nanosec))
            writer.write(PROFILE_TOPIC, conversions.comfort_profile_fields(output).to_cdr(),
                         log_ns)
            writer.write(ESTIMATE_TOPIC, conversions.track_estimate_fields(output).to_cdr(),
                         log_ns)
            body = output.car_body
            if body is not None:
                writer.write(car_body_report.VALIDATION_BAG_TOPIC,
                             car_body_msgs.validation_fields(body).to_cdr(), log_ns)
                writer.write(car_body_report.IDENTIFIED_BAG_TOPIC,
                             car_body_msgs.identified_fields(output.stamp_s,
                                                             body.identification).to_cdr(),
                             log_ns)

    total = sum(reader.topics[t].message_count for t in inputs if t in reader.topics)
    done = 0
    noted: set[str] = set()
    # Outputs are popped after a whole chunk has been pushed, telling the pipeline which
    # streams the recording still holds messages of (it holds the outputs back while one of
    # them lags: see core/readiness.py).
    expected = {t: reader.topics[t].message_count for t in inputs
                if t in reader.topics and reader.topics[t].msgtype == inputs[t].expected_type}
    firsts: dict[str, float] = {}
    block = None

    def maybe_emit() -> None:
        emit({inputs[t].channel for t, n in expected.items() if inputs[t].messages < n})

    try:
        for batch in source:
            if batch.block != block:
                if block is not None:
                    maybe_emit()
                    if on_progress is not None:
                        on_progress(done, total, len(outputs))
                block = batch.block
            inp = inputs[batch.topic]
            n = batch.messages
            inp.messages += n
            done += n
            if batch.msgtype != inp.expected_type:
                inp.drop("wrong_type", n)
                continue
            stamps_ns, values, failed = (batch.samples.stamps_ns, batch.samples.values,
                                         batch.samples.failed)
            if failed:
                inp.drop("undecodable", len(failed))
                if batch.topic not in noted:
                    noted.add(batch.topic)
                    notes.append(f"topic {batch.topic}: undecodable messages, e.g. "
                                 f"{failed[0]}")
            if stamps_ns.size == 0:
                continue
            inp.decoded += int(stamps_ns.size)
            stamps_s = seconds(stamps_ns)
            if registry.stream(inp.channel).kind == "journal_box":
                # the recording's start on the data clock: its first journal-box sample
                firsts[batch.topic] = min(firsts.get(batch.topic, math.inf),
                                          float(stamps_s.min()))
            pipeline.push(inp.channel, stamps_s, values)
        emit(end_of_input=True)
    finally:
        writer.close()
    # what the reader met while reading (a chunk it could not decompress, ...)
    # (with two processes, the reader that met them was the child's)
    problems = producer.result if producer is not None and producer.result is not None \
        else reader.problems
    notes.extend(p for p in problems if p not in notes)

    # The pipeline counts speed and fix drops in samples (= messages) and journal-box drops in
    # Welch segments; the latter are reported apart, under "segments_dropped".
    drops = pipeline.drops
    inputs_json = {}
    for topic, inp in inputs.items():
        pipeline_drops = {r: n for r, n in drops.get(inp.channel, {}).items() if n}
        entry: dict[str, Any] = {"messages": inp.messages}
        per_sample = registry.stream(inp.channel).drop_unit is registry.DropUnit.SAMPLES
        if per_sample:  # counted in messages: part of "dropped"
            for reason, n in pipeline_drops.items():
                inp.drop(reason, n)
            entry["used"] = max(0, inp.decoded - sum(pipeline_drops.values()))
        else:
            entry["used"] = inp.decoded
        entry["dropped"] = dict(sorted(inp.dropped.items()))
        if not per_sample:
            entry["segments_dropped"] = dict(sorted(pipeline_drops.items()))
            if pipeline_drops:
                notes.append(f"topic {topic}: Welch segments dropped: " + ", ".join(
                    f"{n} {reason}" for reason, n in sorted(pipeline_drops.items())))
        inputs_json[topic] = entry
        if inp.dropped:
            notes.append(f"topic {topic}: messages dropped: " + ", ".join(
                f"{n} {reason}" for reason, n in sorted(inp.dropped.items())))
    for note in dict.fromkeys(o.estimate.band_note for o in outputs if o.estimate.band_note):
        notes.append(note)
    checked = [o.estimate.speed_note for o in outputs if o.estimate.speed_note]
    if checked:  # the speed used against the front/rear delay speed
        notes.append(f"{checked[-1]} (at {len(checked)} of {len(outputs)} outputs; the "
                     "figure is the last one's)")
    settle_note = pipeline.settle_note()
    if settle_note is not None:  # as the node says it on shutdown
        notes.append(settle_note)
    notes.extend(settings.unused())
    if not outputs:
        notes.append(no_output_note(settings, pipeline.status().reason))

    positions = list(settings.comfort.positions_m)
    final: dict[str, Any]
    if outputs:
        last = outputs[-1]
        positions = [float(x) for x in np.asarray(last.positions_m)]
        final = {
            "stamp_s": last.stamp_s,
            "a_v_m_rad": last.estimate.a_v_m_rad,
            "a_v_ci95": list(last.estimate.a_v_ci95),
            "speed_mps": last.estimate.speed_mps,
            "comfort_index": np.asarray(last.comfort_index).tolist(),
            "comfort_index_measured_psd": np.asarray(last.comfort_index_measured_psd).tolist(),
            "segments": last.estimate.segments,
            "speed_source": last.estimate.speed_source,
            **along_line_files.final_fields(last),
        }
    else:
        final = {"stamp_s": None, "a_v_m_rad": None, "a_v_ci95": [None, None],
                 "speed_mps": None, "comfort_index": [None] * len(positions),
                 "comfort_index_measured_psd": [None] * len(positions),
                 **along_line_files.empty_final_fields(len(positions))}
    timeline = [{"stamp_s": o.stamp_s, "a_v_m_rad": o.estimate.a_v_m_rad,
                 "a_v_ci95": list(o.estimate.a_v_ci95), "speed_mps": o.estimate.speed_mps,
                 "comfort_index": np.asarray(o.comfort_index).tolist(),
                 **along_line_files.timeline_fields(o),
                 **car_body_report.timeline_entries(o.car_body)} for o in outputs]
    notes.extend(along_line_files.notes(outputs))
    identified = None
    analysis = pipeline.car_body
    if settings.car_body.positions_m:
        last_body = outputs[-1].car_body if outputs else None
        final.update(car_body_report.final_entries(last_body, settings.car_body.positions_m))
        notes.extend(car_body_report.notes(last_body,
                                           settings.car_body.validation_tolerance))
        # the fit in progress is finished: the car identified from the whole recording
        identified = car_body_report.identified_entry(
            analysis.finish() if analysis is not None else None)
    data_s = reader.duration_ns * 1e-9
    summary = {
        "positions_m": positions,
        "final": final,
        "timeline": timeline,
        "inputs": inputs_json,
        "parameters": settings.to_flat(),
        **({"identified": identified} if identified is not None else {}),
        "bag": {"path": str(bag), "files": [str(f) for f in reader.files],
                "messages": reader.message_count, "duration_s": data_s,
                "start_time_ns": reader.start_time_ns,
                "first_stamp_s": first_data_stamp(pipeline, firsts)},
        "notes": notes,
    }
    if outputs:
        summary["spectrum"] = spectrum_json(outputs[-1])
    written = json_safe_dict(summary)
    try:
        (out / "summary.json").write_text(json.dumps(written, indent=2,
                                                     allow_nan=False) + "\n")
    except OSError as exc:
        raise BagError(f"{out / 'summary.json'}: cannot write: {exc}") from None
    wall = time.perf_counter() - t_start
    # every figure drawn once, on two cores where allowed (replay_figures)
    base = report.load_summary(baseline) if write_html and baseline is not None else None
    drawn: dict[str, bytes] = {}
    if plots:
        figure_inputs = replay_figures.FigureInputs(
            written, along_line_files.AlongLineSeries.of(outputs) if outputs else None,
            car_body_report.CarBodySeries.of(outputs, report.start_s(written)), base)
        if server is not None:
            drawn = server.draw(figure_inputs, files=True, page=write_html)
        else:
            drawn = replay_figures.draw(replay_figures.plan(figure_inputs, files=True,
                                                            page=write_html),
                                        figure_processes)
    if plots and outputs:
        replay_figures.write_files(out, drawn)
    along_line_files.write_files(out, outputs, settings.sections.length_m, plots,
                                 png=drawn.get("along_line.png"))
    if write_html:
        report.write_report(out, written, baseline_dir=baseline, figures=plots,
                            pngs=replay_figures.page_figures(drawn, base is not None))
    return ReplayResult(summary=summary, messages=done, wall_s=wall, data_s=data_s,
                        outputs=len(outputs), processes=2 if producer is not None else 1,
                        figures_s=time.perf_counter() - t_start - wall, written=written)


def spectrum_json(output: Any) -> dict[str, Any]:
    """summary.json ``spectrum``: the measured spatial spectrum of an output's window on the
    estimator's grid and the ORE fit there (m²/(rad/m)), with what the fit used."""
    import numpy as np

    est = output.estimate
    omega = np.asarray(est.omega_rad_m, dtype=float)
    return {"stamp_s": output.stamp_s, "omega_rad_m": omega.tolist(),
            "measured_m2_per_rad_m": np.asarray(est.spatial_psd, dtype=float).tolist(),
            "ore_fit_m2_per_rad_m": np.asarray(est.spatial_psd_function(omega),
                                               dtype=float).tolist(),
            "a_v_m_rad": est.a_v_m_rad, "omega_c_rad_m": est.omega_c_rad_m,
            "omega_r_rad_m": est.omega_r_rad_m, "speed_mps": est.speed_mps}


def first_data_stamp(pipeline: Any, firsts: Mapping[str, float]) -> float | None:
    """``bag.first_stamp_s``: where the journal-box data begin (the first Welch segment's
    first sample, which stamps out of place before the data do not move), else the first
    journal-box stamp read; None without one."""
    start = pipeline.first_segment_start_s
    if start is not None:
        return float(start)
    return min(firsts.values()) if firsts else None


def absent_car_body_note(settings: Settings, inputs: Mapping[str, _Input],
                         recorded: Collection[str]) -> str | None:
    """The configured car-body topics the recording does not hold, in words (None when it
    holds every one): ``car_body.positions_m`` expects topic ``i`` at position ``i``; no c_I
    is measured at the positions of the absent ones."""
    absent = [(t, registry.car_body_index(inp.channel)) for t, inp in inputs.items()
              if registry.stream(inp.channel).kind == "car_body" and t not in recorded]
    if not absent:
        return None
    positions = list(settings.car_body.positions_m)
    at = ", ".join(f"{positions[i]:g} m" for _, i in absent)
    return (f"no topic {', '.join(t for t, _ in absent)} in the recording, configured by "
            f"car_body.positions_m={positions}: no car-body c_I measured at {at}")


def unconfigured_car_body_note(settings: Settings, recorded: Collection[str]) -> str | None:
    """The car-body accelerometer topics the recording holds beyond ``car_body.positions_m``
    (not analysed: their positions along the car are not known), in words; None without."""
    n = len(settings.car_body.positions_m)
    extra = [t for t in (registry.stream(registry.car_body_name(i)).bag_topic
                         for i in range(n, registry.MAX_CAR_BODY_CHANNELS)) if t in recorded]
    if not extra:
        return None
    what = (f"topic {extra[0]} (a car-body accelerometer) is" if len(extra) == 1 else
            f"topics {', '.join(extra)} (car-body accelerometers) are")
    if n == 0:
        return (f"{what} not analysed: car_body.positions_m is empty; give the positions "
                "along the car, in topic order (--set car_body.positions_m=[x0,x1,...], m "
                "from the front support)")
    return (f"{what} not analysed: car_body.positions_m={list(settings.car_body.positions_m)}"
            f" gives {n} position(s)")


def no_output_note(settings: Any, reason: str | None) -> str:
    """Why a replay gave no output: the pipeline's last reason and what an estimate needs
    (:data:`~beam_comfort_ros.core.params.MIN_SEGMENTS` Welch segments of the two journal
    boxes together, each with a usable speed)."""
    from ..core.params import MIN_SEGMENTS

    est = settings.estimation
    need_s = est.min_data_s
    period = settings.publish_period_s
    text = (f"no output: an estimate needs {MIN_SEGMENTS} Welch segments of the two journal "
            f"boxes together with a usable speed (estimation.segment_s={est.segment_s:g} s, "
            f"one every {est.hop_s:g} s: more than {need_s:g} s of data from both boxes, up "
            f"to {need_s + period:g} s as outputs fall on the publish_period_s={period:g} s "
            "grid)")
    return text + (f"; last reason: {reason}" if reason else "")


def run(args: argparse.Namespace) -> int:
    from .progress import Progress
    from .report import load_summary, results_text

    settings = load_settings(args.params, args.assignments)
    check_out_dir(args.out, args.overwrite)
    if args.baseline is not None:
        if Path(args.baseline).name == "summary.json" and Path(args.baseline).is_file():
            args.baseline = str(Path(args.baseline).parent)  # the run it is the summary of
        load_summary(args.baseline)  # a clear error before the work
        if Path(args.baseline).resolve() == Path(args.out).resolve():
            raise ParameterError("--baseline", args.baseline, "is the output directory itself")
    bars: list[Progress] = []

    def on_progress(done: int, total: int, outputs: int) -> None:
        if not bars:
            bars.append(Progress(total, "replay", unit="messages"))
        bars[0].update(done, f"{outputs} outputs")

    try:
        result = replay(args.bag, args.out, settings, front_topic=args.front_topic,
                        rear_topic=args.rear_topic, speed_topic=args.speed_topic,
                        plots=not args.no_plots, on_progress=on_progress, jobs=args.jobs,
                        report_html=not args.no_report, baseline=args.baseline,
                        clear=args.overwrite)
    finally:
        for bar in bars:
            bar.__exit__(None, None, None)
    for note in result.summary["notes"]:
        print(f"note: {note}", file=sys.stderr)
    print(f"replayed {result.messages} messages ({result.data_s:.1f} s of data) in "
          f"{result.wall_s:.2f} s ({result.processes} process"
          f"{'es' if result.processes > 1 else ''}): {result.messages_per_s:,.0f} messages/s, "
          f"{result.real_time_factor:,.1f}x real time; {result.outputs} outputs -> "
          f"{args.out} (plots and report {result.figures_s:.1f} s)")
    print(results_text(result.written if result.written is not None
                       else json_safe_dict(result.summary)))
    if result.outputs == 0:
        print(f"beam-comfort replay: error: {args.bag}: no output could be computed "
              "(see the notes above)", file=sys.stderr)
        return 1
    return 0
