"""Diagnostics of the ``beam_comfort`` node: one status per concern, with levels that mean
something.

The evaluation is plain Python on small frozen snapshots (:class:`ChannelActivity`,
:class:`SpeedSnapshot`, :class:`FitSnapshot`, :class:`ComfortSnapshot`), so it is tested
without DDS; :func:`to_diagnostic_array` turns the resulting :class:`StatusReport` list into a
``diagnostic_msgs/DiagnosticArray``.

Concerns and levels
-------------------
``<node>: inputs``
    STALE when no journal-box message has ever arrived; ERROR when both boxes are silent
    (nothing for ``timeout_s`` of wall time) after having sent data, or when one box is silent
    (the estimate goes on from the other box alone: half the averaging, and no front/rear
    delay to check the speed);
    WARN when samples or segments were dropped in the last period (counts by reason).
``<node>: speed``
    OK for a fresh speed; WARN when the speed topic is older than ``stale_s`` of data time,
    ERROR when older than ``lost_s`` or never received although the boxes send data; WARN when
    the train is slower than ``estimation.min_speed_mps`` or faster than
    :data:`~beam_comfort_ros.core.params.MAX_SPEED_MPS` (segments are not used), and when the
    speed used disagrees with the front/rear delay speed
    (:func:`~beam_comfort_ros.core.speed_estimation.speed_check_note`).
``<node>: fit``
    STALE before any data; WARN while data comes in without an estimate yet, with too few
    segments in the window, a poor fit
    (log10-domain residual above :data:`FIT_RESIDUAL_WARN`), a fit band clipped to the
    journal boxes' sample rate (:func:`~beam_comfort_ros.core.band.usable_band`), or when the
    ORE shape does not fit the measured spectrum (the best shape fit is not ORE and the ORE fit
    departs from it by more than :data:`~beam_comfort_ros.core.shape_fit.ORE_MISFIT_WARN` rms
    log10); OK otherwise, with A_v and its 95 % interval, the shape fits, sigma_D1/D2 and a note
    where they are not covered at the current speed.
``<node>: car body`` (with car-body accelerometers)
    STALE before the first output; WARN where predicted over measured c_I departs from 1 by
    more than ``car_body.validation_tolerance``; values: measured and predicted c_I and N_MV
    per position, the identified car with its intervals or why not identifiable.
``<node>: comfort``
    STALE before the first output; OK with the headline c_I and its EN 12299 class per
    position; WARN when the headline and the ORE-fit c_I disagree by more than
    :data:`PSD_DISAGREEMENT_WARN` (relative) somewhere: the track departs from the ORE shape
    there.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from ..core.params import MAX_SPEED_MPS
from ..core.shape_fit import ORE_MISFIT_WARN
from ..core.weighting import comfort_class_or_na

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}

#: Fit residual (rms of log10 of measured / fitted spatial PSD over the common Omega grid)
#: above which the ORE fit is called poor: 0.3 is a factor of 2 rms.
FIT_RESIDUAL_WARN = 0.3
#: Relative difference of c_I (ORE fit vs measured PSD) above which the comfort status warns.
PSD_DISAGREEMENT_WARN = 0.3


@dataclass(frozen=True)
class StatusReport:
    """One diagnostic status: ``level`` is :data:`OK`, :data:`WARN`, :data:`ERROR` or
    :data:`STALE`; ``values`` are (key, human-readable value) pairs."""

    name: str
    level: int
    message: str
    values: tuple[tuple[str, str], ...] = ()

    @property
    def level_name(self) -> str:
        return LEVEL_NAMES.get(self.level, str(self.level))


@dataclass(frozen=True)
class ChannelActivity:
    """What one input topic did.

    Parameters
    ----------
    channel : str
        The input's stream name (``"front"``, ``"rear"``, ``"speed"``, ``"fix"``,
        ``"car_body/imu_<i>"``).
    topic : str
        The resolved topic name.
    received : int
        Messages received since start.
    received_in_period : int
        Messages received since the previous diagnostics.
    silent_s : float or None
        Wall-clock seconds since the last message; None when none arrived yet.
    rate_hz : float or None
        Sample rate from the header stamps, when known.
    drops_in_period : mapping
        Samples or segments dropped since the previous diagnostics, by reason.
    drops_total : mapping
        The same since start.
    streaming_for_s : float or None
        Wall-clock seconds since the first message (None: none yet, or not known).
    """

    channel: str
    topic: str
    received: int
    received_in_period: int
    silent_s: float | None
    rate_hz: float | None = None
    drops_in_period: Mapping[str, int] = field(default_factory=dict)
    drops_total: Mapping[str, int] = field(default_factory=dict)
    streaming_for_s: float | None = None


@dataclass(frozen=True)
class SpeedSnapshot:
    """The speed the estimator uses.

    ``age_s`` is data time: the newest journal-box stamp minus the newest speed stamp (None
    when there is no speed sample yet or the source needs none).
    """

    source: str
    speed_mps: float | None
    age_s: float | None
    min_speed_mps: float
    imu_active: bool
    #: the latest estimate's speed check against the front/rear delay (empty: agreed, or
    #: not checked)
    check_note: str = ""


@dataclass(frozen=True)
class FitSnapshot:
    """The latest track estimate, or ``a_v_m_rad`` None when there is none yet."""

    a_v_m_rad: float | None
    a_v_ci95: tuple[float, float] | None
    segments: int
    segments_full: int
    fit_residual: float | None
    dof: float | None = None
    reason: str = ""
    #: best shape fit ("ore", "ore_free", "power_law"), None when not fitted
    shape_best: str | None = None
    #: rms log10(ORE fit / best fit) over the measured cells
    ore_misfit: float | None = None
    #: per form: residual (rms log10)
    shape_residuals: Mapping[str, float] = field(default_factory=dict)
    sigma_d1_mm: float | None = None
    sigma_d2_mm: float | None = None
    #: why a sigma band is not covered
    notes: tuple[str, ...] = ()
    #: how ``estimation.band_hz`` was clipped to the sample rate (empty: used as configured)
    band_note: str = ""


@dataclass(frozen=True)
class ComfortSnapshot:
    """The latest comfort profile (empty when there is no output yet)."""

    stamp_s: float | None
    positions_m: Sequence[float]
    comfort_index: Sequence[float]
    comfort_index_ore_fit: Sequence[float]


def with_shape_fields(snapshot: FitSnapshot, output: object) -> FitSnapshot:
    """``snapshot`` with the shape/sigma fields of a pipeline output (unchanged for None or an
    output without them)."""
    along = getattr(output, "along", None)
    if along is None:
        return snapshot
    snapshot = replace(snapshot, sigma_d1_mm=along.quality.sigma_d1_mm,
                       sigma_d2_mm=along.quality.sigma_d2_mm,
                       notes=tuple(along.quality.notes))
    if along.shapes is not None:
        snapshot = replace(snapshot, shape_best=along.shapes.best,
                           ore_misfit=along.shapes.ore_misfit,
                           shape_residuals={k: f.residual
                                            for k, f in along.shapes.fits.items()})
    return snapshot


def _fmt_counts(counts: Mapping[str, int]) -> str:
    return ", ".join(f"{reason}: {n}" for reason, n in sorted(counts.items()) if n)


def inputs_status(prefix: str, channels: Sequence[ChannelActivity],
                  timeout_s: float) -> StatusReport:
    """Status of the two journal-box inputs (and the drop counts of every channel)."""
    name = f"{prefix}: inputs"
    boxes = [c for c in channels if c.channel in ("front", "rear")]
    values: list[tuple[str, str]] = []
    for c in channels:
        rate = f"{c.rate_hz:.1f} Hz" if c.rate_hz else "n/a"
        last = "never received" if c.silent_s is None else f"{c.silent_s:.1f} s ago"
        values.append((f"{c.channel} topic", c.topic))
        values.append((f"{c.channel} messages", str(c.received)))
        values.append((f"{c.channel} rate", rate))
        values.append((f"{c.channel} last message", last))
        values.append((f"{c.channel} drops (total)", _fmt_counts(c.drops_total) or "none"))
    never = [c.channel for c in boxes if c.silent_s is None]
    silent = [c.channel for c in boxes if c.silent_s is not None and c.silent_s > timeout_s]
    if len(never) == len(boxes):
        return StatusReport(name, STALE, "no journal-box data received yet", tuple(values))
    # A box not heard yet counts as silent once the other has streamed for timeout_s (the
    # first messages of the two boxes do not arrive at the same instant).
    started = [c.streaming_for_s for c in boxes if c.silent_s is not None]
    if all(s is not None and s <= timeout_s for s in started):
        never = []
    quiet = never + silent
    if len(quiet) == len(boxes):
        return StatusReport(name, ERROR, f"journal boxes silent for more than {timeout_s:g} s",
                            tuple(values))
    if quiet:
        return StatusReport(name, ERROR, f"{' and '.join(quiet)} journal box silent "
                            f"(> {timeout_s:g} s): estimating from the other box only",
                            tuple(values))
    boxes_long = any(c.streaming_for_s is not None and c.streaming_for_s > timeout_s
                     for c in boxes)
    body_quiet = [c.channel for c in channels if c.channel.startswith("car_body/")
                  and ((c.silent_s is None and boxes_long)
                       or (c.silent_s is not None and c.silent_s > timeout_s))]
    if body_quiet:
        return StatusReport(name, WARN, f"car-body channel {', '.join(body_quiet)} silent "
                            f"(> {timeout_s:g} s or never heard): no measured comfort there",
                            tuple(values))
    dropped = {f"{c.channel} {r}": n for c in channels for r, n in c.drops_in_period.items()
               if n}
    if dropped:
        return StatusReport(name, WARN, "dropped in the last period: " + _fmt_counts(dropped),
                            tuple(values))
    return StatusReport(name, OK, "both journal boxes streaming", tuple(values))


def speed_status(prefix: str, speed: SpeedSnapshot, stale_s: float,
                 lost_s: float) -> StatusReport:
    """Status of the speed the estimator uses."""
    name = f"{prefix}: speed"
    value = "n/a" if speed.speed_mps is None else f"{speed.speed_mps:.2f} m/s " \
        f"({speed.speed_mps * 3.6:.1f} km/h)"
    age = "n/a" if speed.age_s is None else f"{speed.age_s:.2f} s"
    values = (("source", speed.source), ("speed", value), ("age (data time)", age),
              ("estimation.min_speed_mps", f"{speed.min_speed_mps:g} m/s"))
    if speed.speed_mps is None:
        if not speed.imu_active:
            return StatusReport(name, STALE, "no data yet", values)
        what = "speed topic never received" if speed.source == "topic" else "no speed yet"
        level = ERROR if speed.source == "topic" else WARN
        return StatusReport(name, level, what, values)
    if speed.source == "topic" and speed.age_s is not None:
        if speed.age_s > lost_s:
            return StatusReport(name, ERROR, f"speed lost: last sample {speed.age_s:.1f} s "
                                "older than the journal-box data", values)
        if speed.age_s > stale_s:
            return StatusReport(name, WARN, f"speed stale: last sample {speed.age_s:.1f} s "
                                "older than the journal-box data", values)
    if speed.speed_mps < speed.min_speed_mps:
        return StatusReport(name, WARN, f"below estimation.min_speed_mps "
                            f"({speed.speed_mps:.2f} < {speed.min_speed_mps:g} m/s): segments "
                            "not used", values)
    if speed.speed_mps > MAX_SPEED_MPS:
        return StatusReport(name, WARN, f"implausible: {speed.speed_mps:.4g} m/s is above "
                            f"{MAX_SPEED_MPS:g} m/s ({MAX_SPEED_MPS * 3.6:g} km/h): segments "
                            "not used", values)
    if speed.check_note:
        return StatusReport(name, WARN, speed.check_note, values)
    return StatusReport(name, OK, f"{speed.speed_mps:.2f} m/s from {speed.source}", values)


def fit_status(prefix: str, fit: FitSnapshot, inputs_active: bool = True) -> StatusReport:
    """Status of the A_v fit: segments, interval and residual.

    Without an estimate: STALE while no data comes in, WARN (with the pipeline's reason)
    while data comes in but does not make an estimate yet.
    """
    name = f"{prefix}: fit"
    values: list[tuple[str, str]] = [("segments", f"{fit.segments} of {fit.segments_full}")]
    if fit.a_v_m_rad is None:
        msg = "no estimate yet" + (f": {fit.reason}" if fit.reason else "")
        return StatusReport(name, WARN if inputs_active else STALE, msg, tuple(values))
    values.append(("A_v", f"{fit.a_v_m_rad:.4g} m rad"))
    if fit.a_v_ci95 is not None:
        values.append(("A_v 95 % interval", f"[{fit.a_v_ci95[0]:.4g}, {fit.a_v_ci95[1]:.4g}] "
                                            "m rad"))
    if fit.dof is not None:
        values.append(("degrees of freedom", f"{fit.dof:g}"))
    if fit.fit_residual is not None:
        values.append(("fit residual (rms log10)", f"{fit.fit_residual:.3f}"))
    if fit.shape_best is not None:
        values.append(("best shape fit", fit.shape_best))
        for form, res in fit.shape_residuals.items():
            values.append((f"{form} fit residual (rms log10)", f"{res:.3f}"))
        if fit.ore_misfit is not None:
            values.append(("ORE misfit (rms log10 ORE / best)", f"{fit.ore_misfit:.3f}"))
    for key, sigma in (("sigma D1 3-25 m", fit.sigma_d1_mm), ("sigma D2 25-70 m",
                                                             fit.sigma_d2_mm)):
        if sigma is not None:
            values.append((key, f"{sigma:.3f} mm" if math.isfinite(sigma) else "not covered"))
    for note in fit.notes:
        values.append(("note", note))
    if fit.band_note:
        values.append(("fit band", fit.band_note))
    needed = max(2, math.ceil(0.5 * fit.segments_full))
    if fit.segments < needed:
        return StatusReport(name, WARN, f"too few segments: {fit.segments} of "
                            f"{fit.segments_full} in the window (need {needed})",
                            tuple(values))
    if fit.fit_residual is not None and (not math.isfinite(fit.fit_residual)
                                         or fit.fit_residual > FIT_RESIDUAL_WARN):
        return StatusReport(name, WARN, f"poor ORE fit: residual {fit.fit_residual:.3f} > "
                            f"{FIT_RESIDUAL_WARN:g}", tuple(values))
    if fit.band_note:
        return StatusReport(name, WARN, f"A_v = {fit.a_v_m_rad:.4g} m rad; {fit.band_note}",
                            tuple(values))
    if (fit.shape_best not in (None, "ore") and fit.ore_misfit is not None
            and fit.ore_misfit > ORE_MISFIT_WARN):
        return StatusReport(name, WARN, f"ORE shape does not fit the measured spectrum: best "
                            f"fit {fit.shape_best}, ORE off by {fit.ore_misfit:.3f} rms log10 "
                            f"(> {ORE_MISFIT_WARN:g}); the headline c_I follows the measured "
                            "spectrum", tuple(values))
    return StatusReport(name, OK, f"A_v = {fit.a_v_m_rad:.4g} m rad from {fit.segments} "
                        "segments", tuple(values))


def comfort_status(prefix: str, comfort: ComfortSnapshot) -> StatusReport:
    """Status of the comfort profile, with c_I and the EN 12299 class at every position."""
    name = f"{prefix}: comfort"
    if comfort.stamp_s is None or not len(comfort.comfort_index):
        return StatusReport(name, STALE, "no comfort output yet")
    values: list[tuple[str, str]] = []
    worst = (-1.0, 0.0)
    disagree: list[str] = []
    for x, ci, cm in zip(comfort.positions_m, comfort.comfort_index,
                         comfort.comfort_index_ore_fit, strict=False):
        values.append((f"c_I at x={x:g} m", f"{ci:.3f} ({comfort_class_or_na(ci)}); ORE fit "
                                             f"{cm:.3f} ({comfort_class_or_na(cm)})"))
        if math.isfinite(ci) and ci > worst[0]:
            worst = (ci, x)
        if math.isfinite(ci) and math.isfinite(cm) and max(ci, cm) > 0:
            if abs(ci - cm) / max(ci, cm) > PSD_DISAGREEMENT_WARN:
                disagree.append(f"{x:g} m")
    summary = f"worst c_I {worst[0]:.2f} ({comfort_class_or_na(worst[0])}) at x={worst[1]:g} m"
    if disagree:
        return StatusReport(name, WARN, f"{summary}; headline and ORE-fit c_I differ by more "
                            f"than {PSD_DISAGREEMENT_WARN:.0%} at {', '.join(disagree)}",
                            tuple(values))
    return StatusReport(name, OK, summary, tuple(values))


def car_body_status(prefix: str, out: Any, tolerance: float) -> StatusReport:
    """Status of the car-body validation (a :class:`~..core.car_body.CarBodyOutput` or None).

    OK when predicted over measured c_I is within ``1 +- tolerance`` at every car-body
    position (``car_body.validation_tolerance``); WARN beyond it; STALE before the first
    output. Values: measured and predicted c_I and N_MV per position, and each identified
    parameter with its 95 % interval or why it is not identifiable.
    """
    name = f"{prefix}: car body"
    if out is None:
        return StatusReport(name, STALE, "no car-body output yet")
    values: list[tuple[str, str]] = []
    far: list[str] = []
    ratios = out.ratio
    for i, x in enumerate(out.positions_m):
        r = float(ratios[i])
        values.append((f"c_I at x={x:g} m", f"measured {out.comfort_index_measured[i]:.3f}, "
                       f"predicted {out.comfort_index_predicted[i]:.3f} (ratio {r:.3f})"))
        values.append((f"N_MV vertical at x={x:g} m",
                       f"measured {out.n_mv_measured[i]:.3f} ({int(out.n_mv_blocks[i])} "
                       f"blocks), predicted {out.n_mv_predicted[i]:.3f}"))
        if math.isfinite(r) and abs(r - 1.0) > tolerance:
            far.append(f"{x:g} m ({r:.2f})")
    ident = out.identification
    if ident is not None:
        for v in ident.values:
            shown = (f"{v.value:.4g} [{v.low:.4g}, {v.high:.4g}]" if math.isfinite(v.value)
                     else f"not identifiable: {v.reason}")
            values.append((f"identified {v.name}", shown))
    finite = [float(r) for r in ratios if math.isfinite(float(r))]
    if not finite:
        return StatusReport(name, WARN, "no predicted/measured c_I ratio yet at the car-body "
                            "positions", tuple(values))
    if far:
        return StatusReport(name, WARN, f"predicted/measured c_I beyond 1 +- {tolerance:g} at "
                            + ", ".join(far), tuple(values))
    return StatusReport(name, OK, f"predicted/measured c_I {min(finite):.2f} to "
                        f"{max(finite):.2f}", tuple(values))



def to_diagnostic_array(reports: Sequence[StatusReport], stamp, hardware_id: str):
    """A ``diagnostic_msgs/DiagnosticArray`` of ``reports`` stamped ``stamp``
    (a ``builtin_interfaces/Time``)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    array = DiagnosticArray()
    array.header.stamp = stamp
    for r in reports:
        status = DiagnosticStatus(level=bytes([r.level]), name=r.name, message=r.message,
                                  hardware_id=hardware_id)
        status.values = [KeyValue(key=k, value=v) for k, v in r.values]
        array.status.append(status)
    return array


def from_diagnostic_status(status) -> StatusReport:
    """The inverse of one element of :func:`to_diagnostic_array` (for monitors and tests)."""
    level = status.level
    level = level[0] if isinstance(level, bytes | bytearray) else int(level)
    return StatusReport(status.name, level, status.message,
                        tuple((kv.key, kv.value) for kv in status.values))
