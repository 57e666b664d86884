"""``beam-comfort monitor``: live terminal view of the ``beam_comfort`` node's outputs.

Subscribes to ``comfort/profile``, ``track/estimate`` (under ``--namespace``) and
``/diagnostics`` and shows c_I per position with its EN 12299 class (the headline c_I and the
ORE-fit c_I), A_v with its 95 % interval, speed, segments, and every diagnostic status of
the node (level and message). On a terminal the view is redrawn in place; otherwise a block is
appended for every new profile (at most one per ``--period`` seconds), after a single line,
about a second in, saying what the monitor waits for while no block can be shown yet.
``--once`` prints the first complete view (profile, estimate and diagnostics all received) and
exits: 0 when it came, 1 after ``--timeout`` without it. A topic not received yet is shown as
waiting, with "(no publisher)" when the graph has none (a node without ``/diagnostics``, say);
appended blocks then come without the diagnostics.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

from ..core import topics
from .main import doc_summary

CLEAR = "\x1b[H\x1b[2J"
#: Endings of the node's diagnostic status names ("<node name>: inputs", ...).
CONCERNS = (": inputs", ": speed", ": fit", ": comfort", ": car body")
#: the topics the monitor reads, in the root namespace
DEFAULT_TOPICS = {"profile": topics.bag_topic(topics.PROFILE),
                  "estimate": topics.bag_topic(topics.ESTIMATE),
                  "diagnostics": topics.DIAGNOSTICS}
#: how often the monitor looks at the graph for the publishers of its topics, s
GRAPH_PERIOD_S = 1.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("monitor", help="live terminal view of the node's outputs",
                       description=doc_summary(__doc__))
    p.add_argument("--once", action="store_true",
                   help="print the first complete view and exit")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="give up after S seconds (exit 1) if nothing complete arrived; with "
                   "--once the default is 30 s, without it the monitor runs until SIGINT")
    p.add_argument("--namespace", default="", metavar="NS",
                   help="namespace of the node (default: the root namespace)")
    p.add_argument("--refresh", type=float, default=0.5, metavar="S",
                   help="minimum time between redraws on a terminal (default 0.5 s)")
    p.add_argument("--period", type=float, default=0.0, metavar="S",
                   help="when not on a terminal: minimum wall time between appended blocks "
                   "(default 0: one block per profile)")
    p.set_defaults(func=run)


def _topic(namespace: str, name: str) -> str:
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


@dataclass
class MonitorState:
    """What the monitor has received so far (latest of each)."""

    profile: Any = None
    estimate: Any = None
    statuses: dict[str, Any] = field(default_factory=dict)
    diagnostics_stamp_s: float | None = None
    profiles_received: int = 0
    _first_distance: float | None = None
    #: latest comfort/validation (positions, measured, predicted) and car/identified values
    validation: Any = None
    identified: dict[str, float] | None = None
    #: publishers seen on each input topic (``"profile"``, ``"estimate"``, ``"diagnostics"``
    #: -> count); missing until the graph was looked at
    publishers: dict[str, int] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_TOPICS))

    #: stamp of the first estimate received, s (time in the view counts from it)
    first_stamp_s: float | None = None
    #: metres run since then: ``distance_m`` of the estimates when they carry it (minus the
    #: first one's), else their speeds integrated over their stamps
    distance_m: float = 0.0
    distance_source: str = ""
    _last: tuple[float, float] | None = None

    def add_estimate(self, estimate: Any) -> None:
        """Keep the latest estimate and advance the elapsed time and the distance run."""
        t = float(estimate.stamp_s)
        v = float(estimate.values.get("speed_mps", math.nan))
        d = estimate.values.get("distance_m")
        if self.first_stamp_s is None:
            self.first_stamp_s = t
            self._first_distance = d
        if d is not None and math.isfinite(d) and self._first_distance is not None:
            self.distance_m = float(d) - float(self._first_distance)
            self.distance_source = "distance_m of track/estimate"
        elif self._last is not None and t > self._last[0]:
            t0, v0 = self._last
            v1 = v if math.isfinite(v) else v0
            v0 = v0 if math.isfinite(v0) else v1
            if math.isfinite(v0):
                self.distance_m += 0.5 * (v0 + v1) * (t - t0)
            self.distance_source = "speed integrated"
        if self._last is None or t > self._last[0]:
            self._last = (t, v if math.isfinite(v) else (self._last or (0.0, math.nan))[1])
        self.estimate = estimate

    def elapsed_s(self, stamp_s: float) -> float:
        return stamp_s - (self.first_stamp_s if self.first_stamp_s is not None else stamp_s)

    @property
    def complete(self) -> bool:
        return self.profile is not None and self.estimate is not None and bool(self.statuses)


def waiting(state: MonitorState, key: str) -> str:
    """``waiting for TOPIC`` and why: no publisher, or a publisher but nothing yet."""
    topic = state.topics[key]
    n = state.publishers.get(key)
    if n is None:
        return f"waiting for {topic}"
    if n == 0:
        return f"waiting for {topic} ... (no publisher)"
    extra = " of this node" if key == "diagnostics" else ""
    return f"waiting for {topic} ... ({n} publisher{'s' if n > 1 else ''}, nothing{extra} yet)"


def waiting_line(state: MonitorState) -> str | None:
    """What has not been received yet, on one line (:func:`waiting` of each); None when
    everything came."""
    missing = [key for key, value in (("estimate", state.estimate), ("profile", state.profile),
                                      ("diagnostics", state.statuses)) if not value]
    if not missing:
        return None
    return "; ".join(waiting(state, key) for key in missing)


def _place(state: MonitorState, stamp_s: float) -> str:
    """``"<stamp> s: +<elapsed> s, <km> km since the first output received (how)"``."""
    how = f", {state.distance_source}" if state.distance_source else ""
    return (f"{stamp_s:.3f} s: +{_fmt(state.elapsed_s(stamp_s), '.1f')} s, "
            f"{_fmt(state.distance_m / 1e3, '.3f')} km since the first output received{how}")


def _fmt(value: float, spec: str = ".4g") -> str:
    return "n/a" if value is None or not math.isfinite(value) else format(value, spec)


def _label(c_i: float) -> str:
    from ..core.weighting import comfort_class_or_na

    return comfort_class_or_na(c_i)


def render(state: MonitorState) -> str:
    """The view as text (no terminal control codes)."""
    lines: list[str] = []
    p, e = state.profile, state.estimate
    if e is not None:
        lo, hi = e.a_v_ci95
        lines.append(f"track estimate @ {_place(state, e.stamp_s)}")
        lines.append(f"  A_v      {_fmt(e.a_v_m_rad)} m rad   95 % [{_fmt(lo)}, {_fmt(hi)}]")
        speed = e.speed_mps
        kmh = speed * 3.6 if math.isfinite(speed) else math.nan
        lines.append(f"  speed    {_fmt(speed, '.2f')} m/s ({_fmt(kmh, '.1f')} km/h)")
        segments = e.values.get("segments", math.nan)
        lines.append(f"  segments {_fmt(segments, '.0f')}   fit residual (rms log10) "
                     f"{_fmt(e.values.get('fit_residual', math.nan), '.3f')}")
    else:
        lines.append("track estimate: " + waiting(state, "estimate"))
    lines.append("")
    if p is not None:
        elapsed = _fmt(state.elapsed_s(p.stamp_s), ".1f")
        lines.append(f"comfort profile @ {p.stamp_s:.3f} s (+{elapsed} s)")
        lines.append(f"  {'x [m]':>8}  {'c_I':>11}  {'class':<20}  "
                     f"{'c_I ORE fit':>12}  {'class':<20}")
        for x, ci, cm in zip(p.positions_m, p.comfort_index, p.comfort_index_ore_fit,
                             strict=False):
            lines.append(f"  {x:8.3f}  {_fmt(ci, '.3f'):>11}  {_label(ci):<20}  "
                         f"{_fmt(cm, '.3f'):>12}  {_label(cm):<20}")
    else:
        lines.append("comfort profile: " + waiting(state, "profile"))
    lines.append("")
    if state.validation is not None:
        lines.extend(_render_car_body(state))
        lines.append("")
    if state.statuses:
        lines.append("diagnostics" + (f" @ {state.diagnostics_stamp_s:.3f} s"
                                      if state.diagnostics_stamp_s is not None else ""))
        for name in sorted(state.statuses):
            r = state.statuses[name]
            lines.append(f"  {r.level_name:<5}  {name}: {r.message}")
    else:
        lines.append("diagnostics: " + waiting(state, "diagnostics"))
    return "\n".join(lines)


def _render_car_body(state: MonitorState) -> list[str]:
    """Measured beside predicted c_I at the car-body accelerometers, and the identified car."""
    xs, measured, predicted = state.validation
    lines = ["car body (accelerometers)",
             f"  {'x [m]':>8}  {'c_I measured':>12}  {'c_I predicted':>13}  {'ratio':>6}"]
    for x, cm, cp in zip(xs, measured, predicted, strict=False):
        ratio = cp / cm if math.isfinite(cm) and cm > 0 and math.isfinite(cp) else math.nan
        lines.append(f"  {x:8.3f}  {_fmt(cm, '.3f'):>12}  {_fmt(cp, '.3f'):>13}  "
                     f"{_fmt(ratio, '.3f'):>6}")
    ident = state.identified or {}
    for name in [n for n in ident if not n.endswith(("_low", "_high"))]:
        lo, hi = ident.get(f"{name}_low", math.nan), ident.get(f"{name}_high", math.nan)
        lines.append(f"  identified {name} {_fmt(ident[name])}  95 % [{_fmt(lo)}, {_fmt(hi)}]")
    return lines


class Monitor:
    """Subscriptions and display; see the module docstring."""

    def __init__(self, args: argparse.Namespace, out: TextIO | None = None) -> None:
        self.args = args
        self.out = out if out is not None else sys.stdout
        self.tty = bool(getattr(self.out, "isatty", lambda: False)())
        self.state = MonitorState()
        self._dirty = False
        self._new_profile = False

    def _showable(self) -> bool:
        """A block is worth appending: everything came, or the profile came and nobody
        publishes /diagnostics (the block says so instead of never appearing)."""
        st = self.state
        return st.complete or (st.profile is not None and st.publishers.get("diagnostics") == 0)

    def run(self) -> int:
        from ..ros.session import tool_session

        try:
            with tool_session("beam_comfort_monitor") as (node, executor):
                return self._watch(node, executor)
        except KeyboardInterrupt:
            return 0

    def _watch(self, node, executor) -> int:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        from ..ros import conversions
        from ..ros.diagnostics import from_diagnostic_status
        from ..ros.qos import output_qos

        ns = self.args.namespace
        prefix = _topic(ns, "")  # hardware_id of the node starts with its namespace

        def on_profile(msg) -> None:
            self.state.profile = conversions.profile_from_msg(msg)
            self.state.profiles_received += 1
            self._dirty = self._new_profile = True

        def on_estimate(msg) -> None:
            self.state.add_estimate(conversions.estimate_from_msg(msg))
            self._dirty = True

        def on_diagnostics(msg) -> None:
            for status in msg.status:
                if not status.name.endswith(CONCERNS):
                    continue
                if ns and not status.hardware_id.startswith(prefix):
                    continue
                self.state.statuses[status.name] = from_diagnostic_status(status)
            self.state.diagnostics_stamp_s = conversions.seconds_from_stamp(msg.header.stamp)
            self._dirty = True

        from ..ros import car_body_msgs

        def on_validation(msg) -> None:
            self.state.validation = car_body_msgs.validation_from_msg(msg)
            self._dirty = True

        def on_identified(msg) -> None:
            self.state.identified = car_body_msgs.identified_from_msg(msg)
            self._dirty = True

        qos = output_qos()
        names = {"profile": _topic(ns, topics.PROFILE),
                 "estimate": _topic(ns, topics.ESTIMATE), "diagnostics": topics.DIAGNOSTICS}
        self.state.topics = names
        node.create_subscription(JointState, _topic(ns, car_body_msgs.VALIDATION_TOPIC),
                                 on_validation, qos)
        node.create_subscription(JointState, _topic(ns, car_body_msgs.IDENTIFIED_TOPIC),
                                 on_identified, qos)
        node.create_subscription(JointState, names["profile"], on_profile, qos)
        node.create_subscription(JointState, names["estimate"], on_estimate, qos)
        node.create_subscription(DiagnosticArray, names["diagnostics"], on_diagnostics, qos)
        next_graph = time.monotonic() + GRAPH_PERIOD_S  # discovery needs a moment first
        timeout = self.args.timeout
        if timeout is None and self.args.once:
            timeout = 30.0
        start = time.monotonic()
        last_draw = 0.0
        last_block = -math.inf
        said_waiting = False
        code = 0
        while True:
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if now >= next_graph:
                counts = {k: node.count_publishers(t) for k, t in names.items()}
                if counts != self.state.publishers:
                    self.state.publishers = counts
                    self._dirty = True
                next_graph = now + GRAPH_PERIOD_S
            if self.args.once and self.state.complete:
                self.out.write(render(self.state) + "\n")
                self.out.flush()
                break
            if timeout is not None and not self.state.complete and now - start > timeout:
                missing = [n for n, v in ((topics.PROFILE, self.state.profile),
                                          (topics.ESTIMATE, self.state.estimate),
                                          (topics.DIAGNOSTICS, self.state.statuses)) if not v]
                silent = [t for k, t in names.items() if self.state.publishers.get(k) == 0]
                print(f"beam-comfort monitor: nothing complete after {timeout:g} s "
                      f"(missing: {', '.join(missing)}"
                      + (f"; no publisher on {', '.join(silent)}" if silent else "") + ")",
                      file=sys.stderr)
                code = 1
                break
            if self.args.once:
                continue
            if self.tty and self._dirty and now - last_draw >= self.args.refresh:
                self.out.write(CLEAR + render(self.state) + "\n")
                self.out.flush()
                last_draw = now
                self._dirty = False
            elif (not self.tty and self._new_profile and self._showable()
                  and now - last_block >= self.args.period):
                self.out.write(render(self.state) + "\n\n")
                self.out.flush()
                self._new_profile = False
                last_block = now
            elif (not self.tty and not said_waiting and self.state.publishers
                  and last_block == -math.inf and not self._showable()):
                line = waiting_line(self.state)
                if line is not None:
                    self.out.write(line + "\n\n")
                    self.out.flush()
                said_waiting = True
        return code


def run(args: argparse.Namespace) -> int:
    from ..core.errors import ParameterError

    if args.timeout is not None and not args.timeout > 0:
        raise ParameterError("--timeout", args.timeout, "must be > 0")
    return Monitor(args).run()
