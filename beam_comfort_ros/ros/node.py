"""The ``beam_comfort`` ROS 2 node: journal-box accelerations in, comfort profile out.

Subscriptions (relative names, so namespaces and remaps apply):
``journal_box/front/imu`` and ``journal_box/rear/imu`` (``sensor_msgs/Imu``, sensor-data QoS),
``speed`` (``geometry_msgs/TwistStamped``, sensor-data QoS) and ``fix`` (``sensor_msgs/NavSatFix``,
sensor-data QoS; optional: the position on ``track/estimate``). Publications (reliable):
``comfort/profile`` and ``track/estimate`` (``sensor_msgs/JointState``, see
:mod:`beam_comfort_ros.ros.conversions`) and ``/diagnostics`` (``DiagnosticArray``, about 1 Hz).

The inputs are the streams of :mod:`beam_comfort_ros.core.streams`, one subscription each.
The subscription callbacks only append ``(stamp, value)`` (or the raw CDR bytes) to buffers,
and wake the worker thread when a journal-box sample reaches the stamp the pipeline names
(:meth:`~beam_comfort_ros.core.pipeline.ComfortPipeline.wake_stamp_ns`; the stamp is read
straight from the CDR bytes on the raw path). The worker drains the buffers
(:func:`~beam_comfort_ros.core.streams.drain`) at those wake-ups and at least every
``worker_period_s``, pushes the samples into the
:class:`~beam_comfort_ros.core.pipeline.ComfortPipeline`, publishes every output the pipeline
has ready (stamped with the data time it covers, never ``now()``) and, once a second of wall
time, the diagnostics (stamped with the node clock, which follows ``/clock`` when
``use_sim_time`` is true). The pipeline is touched by the worker thread only, so heavy model
work never delays the subscriptions, and parameter changes are handed over to it.

Before the subscriptions exist, the node runs a throwaway pipeline once over a few seconds of
synthetic samples (:func:`warm_up_pipeline`): the pipeline's first output builds the car-body
model and fills the pipeline's tables, which holds the interpreter for a while; done in the
worker while samples arrive, that would overflow the input queues.
"""

from __future__ import annotations

import operator
import signal
import struct
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState, NavSatFix

from ..core import streams as registry
from ..core import topics
from ..core.errors import BeamComfortError, ParameterError
from ..core.jsonsafe import finite_or_none
from ..core.params import Settings
from ..core.pipeline import SPEED_STALE_S, ComfortOutput, ComfortPipeline, PipelineStatus
from ..core.stamps import NS_PER_S, seconds
from ..core.streams import IMU_TYPE, NAVSATFIX_TYPE, TWIST_STAMPED_TYPE, Role, StreamSpec
from . import diagnostics as diag
from .conversions import seconds_from_stamp
from .executors import DEFAULT_EXECUTOR, make_executor, spin_until_shutdown
from .params import ParameterBinding, declare_all, node_arguments
from .qos import output_qos, sensor_qos

NODE_NAME = "beam_comfort"
TOPIC_PROFILE = topics.PROFILE
TOPIC_ESTIMATE = topics.ESTIMATE
TOPIC_DIAGNOSTICS = topics.DIAGNOSTICS

#: Wall-clock seconds without a message after which an input counts as silent.
INPUT_TIMEOUT_S = 2.0
#: Speed older than the pipeline's SPEED_STALE_S (data time, relative to the journal-box data)
#: is stale (WARN); older than this it is lost (ERROR).
SPEED_LOST_S = 10.0

#: ``header.stamp`` (sec int32, nanosec uint32) right after the 4-byte CDR encapsulation.
_CDR_STAMP = struct.Struct("<iI")
#: wake threshold while the pipeline names none (not both journal boxes seen): no early wake-ups
_WAKE_NEVER = 2**63 - 1
#: message classes of the stream registry's types
_MESSAGE_CLASSES: dict[str, Any] = {IMU_TYPE: Imu, TWIST_STAMPED_TYPE: TwistStamped,
                                    NAVSATFIX_TYPE: NavSatFix}


@dataclass(frozen=True)
class _Batch:
    """Samples of one channel taken from its buffer: data-time stamps and values."""

    stamps_s: np.ndarray
    values: np.ndarray
    #: messages that could not be decoded (left out)
    undecodable: int = 0


def decode_imu_messages(blobs: Sequence[bytes]) -> _Batch:
    """Header stamps (s) and ``linear_acceleration.z`` (m/s²) of serialized Imu messages.

    The vectorised decoder of :mod:`beam_comfort_ros.bag.cdr` decodes the fixed-layout
    little-endian payloads; any other payload goes through ``rclpy.serialization``
    (:func:`~beam_comfort_ros.ros.conversions.channel_samples`). Both give the same numbers;
    a payload neither can read is left out and counted in ``undecodable``.
    """
    from ..bag import cdr
    from .conversions import channel_samples

    if not blobs:
        return _Batch(np.empty(0), np.empty(0))
    samples = channel_samples(cdr.decode_imu_batch(blobs), blobs.__getitem__, IMU_TYPE)
    return _Batch(seconds(samples.stamps_ns), samples.values, len(samples.failed))


def decode_fix_messages(blobs: Sequence[bytes]) -> _Batch:
    """Header stamps (s) and ``(latitude, longitude, valid)`` rows of serialized NavSatFix
    messages, by the decoder replay uses (:func:`~beam_comfort_ros.bag.navsat.fix_samples`),
    so that live and replayed positions agree; a payload it cannot read is left out and
    counted in ``undecodable``."""
    from ..bag.navsat import fix_samples

    fixes = fix_samples(blobs)
    return _Batch(seconds(fixes.stamps_ns), fixes.values, len(fixes.failed))


#: decoders of the streams subscribed with raw CDR, by message type (NavSatFix always is:
#: its decoder is replay's)
_RAW_DECODERS: dict[str, Callable[[Sequence[bytes]], _Batch]] = {
    IMU_TYPE: decode_imu_messages, NAVSATFIX_TYPE: decode_fix_messages}


def decode_imu_reference(blobs: Sequence[bytes]) -> _Batch:
    """As :func:`decode_imu_messages`, one message at a time with ``rclpy.serialization``."""
    stamps = np.empty(len(blobs))
    values = np.empty(len(blobs))
    for i, blob in enumerate(blobs):
        msg = deserialize_message(blob, Imu)
        stamps[i] = seconds_from_stamp(msg.header.stamp)
        values[i] = msg.linear_acceleration.z
    return _Batch(stamps, values)


class _Buffer:
    """A lock-protected list the callbacks append to and the worker swaps out."""

    __slots__ = ("_items", "_lock", "received")

    def __init__(self) -> None:
        self._items: list = []
        self._lock = threading.Lock()
        self.received = 0

    def append(self, item) -> None:
        with self._lock:
            self._items.append(item)

    def take(self) -> list:
        with self._lock:
            items, self._items = self._items, []
            self.received += len(items)
        return items

    def count(self) -> int:
        """Messages received so far, drained or not."""
        with self._lock:
            return self.received + len(self._items)


def warm_up_pipeline(settings: Settings) -> None:
    """Run a throwaway pipeline over a few seconds of synthetic samples (fixed speed).

    Its first output builds the model and exercises the output conversions, so that the
    node's first real output costs what every later one costs. Best effort: a failure here
    only means the first real output is slower.
    """
    from . import conversions

    try:
        trial = ComfortPipeline(settings.replace({"speed.source": "fixed"}))
        rate_hz = 200.0
        n = int((settings.estimation.segment_s + 2 * settings.publish_period_s + 1) * rate_hz)
        stamps_s = 1000.0 + np.arange(n) / rate_hz
        rng = np.random.default_rng(0)
        for channel in ("front", "rear"):
            trial.push_imu(channel, stamps_s, 9.81 + rng.normal(0.0, 0.5, n))
        for out in trial.pop_outputs():
            conversions.comfort_profile_msg(out)
            conversions.track_estimate_msg(out)
        if settings.car_body.positions_m:
            import scipy.signal  # noqa: F401 (the car-body W_b filter's, ~1 s the first time)
    except Exception:  # noqa: BLE001 (best effort; the real pipeline reports its own errors)
        return


class ComfortNode(Node):
    """The ``beam_comfort`` node.

    Parameters
    ----------
    context : rclpy.context.Context, optional
        The context to create the node in (tests give each node its own).
    raw_imu : bool
        Subscribe to the journal boxes with raw CDR (decoded in batches by the worker);
        False uses message objects (the reference path). The GNSS ``fix`` is always taken
        raw and decoded as replay decodes it.
    start_worker : bool
        Start the worker thread. Tests may drive :meth:`process_pending` and
        :meth:`publish_diagnostics` themselves instead.
    worker_period_s : float
        Longest wall time between two drains of the buffers; the worker also runs as soon as a
        sample reaches the next publish boundary. Each drain has a fixed cost (about 1 ms), so
        draining more often than needed costs CPU.
    diagnostics_period_s : float
        How often the worker publishes ``/diagnostics`` (wall time).
    pipeline_factory : callable, optional
        ``factory(settings)`` making the pipeline; the package's ``ComfortPipeline`` by
        default (tests give one with a recording estimator).
    input_timeout_s : float
        Wall-clock silence after which an input is reported silent.
    warm_up : bool
        Run :func:`warm_up_pipeline` before subscribing (only with the default pipeline).
    clock : callable
        Monotonic wall clock in seconds (silence, receive times, the diagnostics period);
        ``time.monotonic`` by default, a simulated one in tests.
    global_args : sequence of str, optional
        The command line given to ``rclpy.init`` (``sys.argv`` by default), searched with the
        node's ``cli_args`` for params files written for other nodes (reported in the log).
    **node_kwargs
        Passed to :class:`rclpy.node.Node` (``namespace``, ``cli_args``,
        ``parameter_overrides``, ...).
    """

    def __init__(self, *, context=None, raw_imu: bool = True, start_worker: bool = True,
                 worker_period_s: float = 0.1, diagnostics_period_s: float = 1.0,
                 pipeline_factory: Callable[[Settings], ComfortPipeline] | None = None,
                 input_timeout_s: float = INPUT_TIMEOUT_S, warm_up: bool = True,
                 clock: Callable[[], float] = time.monotonic,
                 global_args: Sequence[str] | None = None, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, context=context, **node_kwargs)
        self._monotonic = clock
        settings = declare_all(self, args=node_arguments(global_args, node_kwargs))
        if pipeline_factory is None:
            pipeline_factory = ComfortPipeline
            if warm_up:
                warm_up_pipeline(settings)
        self._pipeline: ComfortPipeline = pipeline_factory(settings)
        self._settings = settings
        self._pending_settings: Settings | None = None
        self._pending_lock = threading.Lock()
        self._binding = ParameterBinding(self, settings, self._on_settings_changed)
        self._work_lock = threading.Lock()
        self.raw_imu = raw_imu
        self.input_timeout_s = input_timeout_s
        self.worker_period_s = worker_period_s
        self.diagnostics_period_s = diagnostics_period_s

        specs = registry.active_streams(settings)  # car_body.positions_m is read-only
        self._streams = {s.name: s for s in specs}
        self._buffers = {s.name: _Buffer() for s in specs}
        #: set by the callbacks when a journal-box sample reaches ``_wake_ns`` (the pipeline's
        #: wake stamp, integer ns of data time) and by every other sample once the pipeline
        #: names one: the worker runs then (and at least every ``worker_period_s``)
        self._wake = threading.Event()
        self._wake_ns = _WAKE_NEVER
        #: messages the node could not decode, by channel
        self._undecodable = {s.name: 0 for s in specs}
        self._last_rx: dict[str, float | None] = {s.name: None for s in specs}
        self._first_rx: dict[str, float | None] = {s.name: None for s in specs}
        self._rx_in_period = {s.name: 0 for s in specs}
        self._drops_at_last_diag: dict[str, dict[str, int]] = {}
        self._last_output: ComfortOutput | None = None
        #: Called with every output after it is published (embedding, tests).
        self.output_listeners: list[Callable[[ComfortOutput], None]] = []
        self.outputs_published = 0
        self.worker_errors = 0
        self.hardware_id = self.get_fully_qualified_name()

        qos_in = sensor_qos()
        self._topics: dict[str, str] = {}
        self._input_subs: dict[str, Any] = {}
        #: streams subscribed with raw CDR (their buffers hold bytes)
        self._raw: set[str] = set()
        for spec in specs:
            buf = self._buffers[spec.name]
            # the car-body channels wake the worker by stamp, like the boxes: woken by
            # every sample, the worker would run thousands of times a second
            settles = spec.role(settings) is Role.SETTLES or spec.kind == "car_body"
            cls = _MESSAGE_CLASSES[spec.msgtype]
            if (raw_imu and spec.msgtype == IMU_TYPE) or spec.msgtype == NAVSATFIX_TYPE:
                self._raw.add(spec.name)
                sub = self.create_subscription(cls, spec.topic,
                                               self._raw_callback(buf, settles), qos_in,
                                               raw=True)
            else:
                sub = self.create_subscription(cls, spec.topic,
                                               self._message_callback(buf, spec, settles),
                                               qos_in)
            self._topics[spec.name] = sub.topic_name
            self._input_subs[spec.name] = sub

        qos_out = output_qos()
        self._pub_profile = self.create_publisher(JointState, TOPIC_PROFILE, qos_out)
        self._pub_estimate = self.create_publisher(JointState, TOPIC_ESTIMATE, qos_out)
        self._pub_validation = self._pub_identified = None
        if settings.car_body.positions_m:
            from .car_body_msgs import IDENTIFIED_TOPIC, VALIDATION_TOPIC

            self._pub_validation = self.create_publisher(JointState, VALIDATION_TOPIC,
                                                         qos_out)
            self._pub_identified = self.create_publisher(JointState, IDENTIFIED_TOPIC,
                                                         qos_out)
        from diagnostic_msgs.msg import DiagnosticArray

        self._pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, qos_out)

        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        if start_worker:
            self._worker = threading.Thread(target=self._run_worker, name="beam_comfort_worker",
                                            daemon=True)
            self._worker.start()
        self.get_logger().info(
            f"listening on {self._topics['front']}, {self._topics['rear']}, "
            f"{self._topics['speed']}, {self._topics['fix']}; "
            f"speed.source={settings.speed.source}, "
            f"publish_period_s={settings.publish_period_s:g}")
        for note in settings.unused():
            self.get_logger().warning(note)

    # -- callbacks (cheap) -----------------------------------------------------------------
    def _message_callback(self, buf: _Buffer, spec: StreamSpec,
                          settles: bool) -> Callable[[Any], None]:
        """Append ``(stamp s, value)``; a sample of a stream that settles boundaries wakes the
        worker at the wake stamp, any other once the pipeline names one."""
        wake = self._wake
        value_of = operator.attrgetter(spec.value_field)

        def on_message(msg: Any) -> None:
            stamp = msg.header.stamp
            buf.append((seconds_from_stamp(stamp), value_of(msg)))
            if settles:
                if stamp.sec * NS_PER_S + stamp.nanosec >= self._wake_ns:
                    wake.set()
            elif self._wake_ns != _WAKE_NEVER:
                wake.set()

        return on_message

    def _raw_callback(self, buf: _Buffer, settles: bool) -> Callable[[bytes], None]:
        """Append the CDR bytes; read only the stamp (to wake the worker at a boundary; a
        stream that settles nothing wakes it once the pipeline names a wake stamp)."""
        wake = self._wake
        append = buf.append
        unpack = _CDR_STAMP.unpack_from

        def on_raw_imu(data: bytes) -> None:
            append(data)
            if not settles:
                if self._wake_ns != _WAKE_NEVER:
                    wake.set()
                return
            try:
                sec, nanosec = unpack(data, 4)
            except struct.error:  # too short: the decoder reports it
                return
            if sec * NS_PER_S + nanosec >= self._wake_ns:
                wake.set()

        return on_raw_imu

    def _on_settings_changed(self, old: Settings, new: Settings) -> None:
        with self._pending_lock:
            self._pending_settings = new
        changed = ", ".join(sorted(new.changed_groups(old))) or "none"
        self.get_logger().info(f"parameters changed (groups: {changed}); applied at the "
                               "next output")
        for note in new.unused():
            if note not in old.unused():  # said once, when it starts to hold
                self.get_logger().warning(note)

    # -- accessors -------------------------------------------------------------------------
    @property
    def settings(self) -> Settings:
        """The settings in force (accepted parameter changes included)."""
        return self._binding.settings

    @property
    def pipeline(self) -> ComfortPipeline:
        """The estimation pipeline (touch it from the worker or with the worker stopped)."""
        return self._pipeline

    @property
    def input_subscriptions(self) -> dict[str, Any]:
        """The input subscriptions by channel (those of :meth:`received_counts`)."""
        return dict(self._input_subs)

    @property
    def topics(self) -> dict[str, str]:
        """Resolved input topic names by channel."""
        return dict(self._topics)

    def received_counts(self) -> dict[str, int]:
        """Messages received per input channel (``"front"``, ``"rear"``, ``"speed"``, ``"fix"``
        and the configured car-body channels ``"car_body/imu_<i>"``) since start, whether
        the worker has processed them yet or not."""
        return {channel: buf.count() for channel, buf in self._buffers.items()}

    # -- worker ----------------------------------------------------------------------------
    def _run_worker(self) -> None:
        next_diag = self._monotonic() + self.diagnostics_period_s
        while True:
            self._wake.wait(self.worker_period_s)
            self._wake.clear()
            if self._stop.is_set():
                break
            try:
                self.process_pending()
                if self._monotonic() >= next_diag:
                    next_diag = self._monotonic() + self.diagnostics_period_s
                    self.publish_diagnostics()
            except Exception as exc:  # keep the node alive; say what happened
                self.worker_errors += 1
                if self.worker_errors <= 5 or self.worker_errors % 100 == 0:
                    self.get_logger().error(
                        f"processing failed ({self.worker_errors} times): "
                        f"{type(exc).__name__}: {exc}")

    def process_pending(self) -> int:
        """Apply pending settings, feed buffered samples, publish ready outputs.

        Returns the number of outputs published.
        """
        with self._work_lock:
            with self._pending_lock:
                pending, self._pending_settings = self._pending_settings, None
            if pending is not None:
                self._pipeline.apply_settings(pending)
                self._settings = pending
            now = self._monotonic()
            taken = registry.drain({name: buf.take for name, buf in self._buffers.items()})
            for name, items in taken.items():
                if not items:
                    continue
                self._last_rx[name] = now
                if self._first_rx[name] is None:
                    self._first_rx[name] = now
                self._rx_in_period[name] += len(items)
                if name in self._raw:
                    batch = _RAW_DECODERS[self._streams[name].msgtype](items)
                    self._undecodable[name] += batch.undecodable
                else:
                    arr = np.asarray(items, dtype=float)
                    batch = _Batch(arr[:, 0], arr[:, 1])
                self._push(name, batch)
            outputs = self._pipeline.pop_outputs()
            for out in outputs:
                self._publish_output(out)
            wake_ns = self._pipeline.wake_stamp_ns()
            self._wake_ns = _WAKE_NEVER if wake_ns is None else wake_ns
            return len(outputs)

    def _push(self, name: str, batch: _Batch) -> None:
        try:
            self._pipeline.push(name, batch.stamps_s, batch.values)
        except BeamComfortError as exc:
            self.get_logger().warning(f"samples not used: {exc}",
                                      throttle_duration_sec=5.0)

    def _publish_output(self, out: ComfortOutput) -> None:
        from . import conversions

        self._pub_profile.publish(conversions.comfort_profile_msg(out))
        self._pub_estimate.publish(conversions.track_estimate_msg(out))
        if out.car_body is not None and self._pub_validation is not None:
            from .car_body_msgs import identified_fields, validation_fields

            self._pub_validation.publish(validation_fields(out.car_body).to_msg())
            assert self._pub_identified is not None
            self._pub_identified.publish(
                identified_fields(out.stamp_s, out.car_body.identification).to_msg())
        self._last_output = out
        self.outputs_published += 1
        for listener in self.output_listeners:
            listener(out)

    # -- diagnostics -----------------------------------------------------------------------
    def diagnostic_reports(self) -> list[diag.StatusReport]:
        """The statuses (inputs, speed, fit, comfort; car body with car-body channels) as
        of now."""
        with self._work_lock:
            return self._reports_locked(self._monotonic())

    def publish_diagnostics(self) -> list[diag.StatusReport]:
        """Publish ``/diagnostics`` (stamped with the node clock) and return the statuses."""
        reports = self.diagnostic_reports()
        stamp = self.get_clock().now().to_msg()
        self._pub_diag.publish(diag.to_diagnostic_array(reports, stamp, self.hardware_id))
        return reports

    def _reports_locked(self, now: float) -> list[diag.StatusReport]:
        prefix = self.get_name()
        status = self._pipeline.status()
        drops = self._pipeline.drops
        for channel, n in self._undecodable.items():
            if n:  # messages, beside the pipeline's segment counts
                drops.setdefault(channel, {})["undecodable"] = n
        for channel, info in status.channels.items():
            for reason, n in info.samples_flagged.items():
                if n:  # bad samples as they arrive, before their segments complete
                    drops.setdefault(channel, {})[f"{reason} samples"] = int(n)
        channels = []
        for channel in self._buffers:
            total = dict(drops.get(channel, {}))
            before = self._drops_at_last_diag.get(channel, {})
            in_period = {r: n - before.get(r, 0) for r, n in total.items()
                         if n - before.get(r, 0) > 0}
            last = self._last_rx[channel]
            first = self._first_rx[channel]
            channels.append(diag.ChannelActivity(
                channel=channel, topic=self._topics[channel],
                received=self._buffers[channel].received,
                received_in_period=self._rx_in_period[channel],
                silent_s=None if last is None else now - last,
                rate_hz=_channel_rate(status, channel),
                drops_in_period=in_period, drops_total=total,
                streaming_for_s=None if first is None else now - first,
            ))
            self._rx_in_period[channel] = 0
        self._drops_at_last_diag = {c: dict(d) for c, d in drops.items()}
        settings = self._settings
        imu_active = any(c.silent_s is not None for c in channels
                         if self._streams[c.channel].kind == "journal_box")
        # the last output, unless the stamps jumped back since (a bag played again): then
        # none of the new time line yet
        latest = self._last_output if status.last_output_stamp_s is not None else None
        reports = [
            diag.inputs_status(prefix, channels, self.input_timeout_s),
            diag.speed_status(prefix, _speed_snapshot(status, settings, imu_active),
                              SPEED_STALE_S, SPEED_LOST_S),
            diag.fit_status(prefix, _fit_snapshot(status, settings, latest), imu_active),
            diag.comfort_status(prefix, _comfort_snapshot(latest)),
        ]
        if settings.car_body.positions_m:
            reports.append(diag.car_body_status(
                prefix, None if latest is None else latest.car_body,
                settings.car_body.validation_tolerance))
        return reports

    # -- shutdown --------------------------------------------------------------------------
    def stop_worker(self, timeout_s: float = 5.0) -> None:
        """Stop the worker thread (idempotent)."""
        self._stop.set()
        self._wake.set()
        if self._worker is not None and self._worker is not threading.current_thread():
            self._worker.join(timeout_s)
        self._worker = None

    def summary(self) -> str:
        """Messages received per input and outputs published, in words."""
        received = ", ".join(f"{c} {b.received}" for c, b in self._buffers.items())
        parts = [f"received {received} messages", f"published {self.outputs_published} outputs"]
        if self.worker_errors:
            parts.append(f"{self.worker_errors} processing errors")
        note = self._pipeline.settle_note()
        if note is not None:
            parts.append(note)
        return "; ".join(parts)

    def destroy_node(self) -> None:
        self.stop_worker()
        super().destroy_node()


# -- mapping the pipeline's status onto the diagnostics snapshots ---------------------------
_finite = finite_or_none


def _channel_rate(status: PipelineStatus, channel: str) -> float | None:
    info = status.channels.get(channel)
    return None if info is None else _finite(info.sample_rate_hz)


def _speed_snapshot(status: PipelineStatus, settings: Settings,
                    imu_active: bool) -> diag.SpeedSnapshot:
    speed = status.speed
    return diag.SpeedSnapshot(
        source=str(speed.source),
        speed_mps=_finite(speed.value_mps),
        age_s=_finite(speed.age_s),
        min_speed_mps=settings.estimation.min_speed_mps,
        imu_active=imu_active,
        check_note="" if status.estimate is None else status.estimate.speed_note,
    )


def _fit_snapshot(status: PipelineStatus, settings: Settings,
                  out: ComfortOutput | None = None) -> diag.FitSnapshot:
    est = status.estimate
    full = settings.estimation.segments_in_window
    reason = str(status.reason or "")
    if est is None:
        return diag.FitSnapshot(None, None, int(status.segments_in_window), full, None,
                                reason=reason)
    lo, hi = est.a_v_ci95
    return diag.with_shape_fields(diag.FitSnapshot(
        a_v_m_rad=float(est.a_v_m_rad), a_v_ci95=(float(lo), float(hi)),
        segments=int(est.segments), segments_full=full,
        fit_residual=_finite(est.fit_residual), dof=_finite(est.dof), reason=reason,
        band_note=est.band_note,
    ), out)


def _comfort_snapshot(out: ComfortOutput | None) -> diag.ComfortSnapshot:
    if out is None:
        return diag.ComfortSnapshot(None, (), (), ())
    return diag.ComfortSnapshot(float(out.stamp_s), tuple(out.positions_m),
                                tuple(out.comfort_index), tuple(out.comfort_index_ore_fit))


# -- process entry point ----------------------------------------------------------------------
class _Terminated(Exception):
    """Raised in the main thread by the SIGTERM handler."""


class _RosArgumentsError(Exception):
    """rclpy.init refused the command line (rcl's error, first line: a params file it cannot
    parse, a malformed remapping)."""


def _on_sigterm(signum, frame) -> None:
    raise _Terminated()


def main(args: Sequence[str] | None = None, *, executor: str = DEFAULT_EXECUTOR) -> int:
    """Run the node until SIGINT/SIGTERM or an external shutdown; return the exit code.

    ``args`` is the full command line (program name first), as ``sys.argv``; ROS arguments
    (``--ros-args -p NAME:=VALUE --params-file FILE -r FROM:=TO``) are handled by rclpy.
    ``executor`` names the rclpy executor (:mod:`beam_comfort_ros.ros.executors`).
    Exit code 130 after SIGINT (interrupted), 0 after SIGTERM or an external shutdown, 2 for
    invalid parameters; the shutdown is the same clean one in every case.
    """
    argv = list(sys.argv if args is None else args)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    # rclpy's own SIGINT handler (installed by rclpy.init) shuts the context down and then
    # calls the handler found before it: this one, which notes the signal for the exit code
    # and interrupts as Python's default handler does.
    interrupted: list[int] = []

    def on_sigint(signum: int, frame: object) -> None:
        interrupted.append(signum)
        raise KeyboardInterrupt

    previous_int = signal.signal(signal.SIGINT, on_sigint)
    node: ComfortNode | None = None
    spinner: Any = None
    code = 0
    # a signal during the start-up waits until the node is made: rclpy's handler (installed by
    # rclpy.init) would shut the context down under rcl calls that then fail with "the given
    # context is not valid" (a traceback, exit 1); held, it stops the node like any other
    held = {signal.SIGINT, signal.SIGTERM}
    try:
        signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            try:
                rclpy.init(args=argv)
            except Exception as exc:  # rcl's RCLError is not part of rclpy's public API
                raise _RosArgumentsError(str(exc).splitlines()[0] if str(exc) else
                                         type(exc).__name__) from None
            spinner = make_executor(executor)
            node = ComfortNode(global_args=argv)
            spinner.add_node(node)
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, held)
        spin_until_shutdown(spinner)
    except (KeyboardInterrupt, ExternalShutdownException, _Terminated):
        code = 0
    except ParameterError as exc:
        print(f"beam_comfort: invalid parameters: {exc}", file=sys.stderr)
        code = 2
    except _RosArgumentsError as exc:
        print(f"beam_comfort: ROS refused the arguments: {exc}", file=sys.stderr)
        code = 2
    except Exception as exc:
        from rclpy.exceptions import (
            InvalidParameterTypeException,
            InvalidParameterValueException,
        )

        if not isinstance(exc, InvalidParameterValueException | InvalidParameterTypeException):
            raise
        print(f"beam_comfort: invalid parameters: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            try:
                node.stop_worker()
                print(f"beam_comfort: {node.summary()}", file=sys.stderr)
                node.destroy_node()
            except (KeyboardInterrupt, _Terminated):
                node.destroy_node()
        if spinner is not None:
            spinner.shutdown()
        rclpy.try_shutdown()
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)
    return 130 if interrupted and code == 0 else code


if __name__ == "__main__":
    sys.exit(main())
