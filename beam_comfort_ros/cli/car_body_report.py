"""What replay writes about the car-body accelerometers: summary entries, topics, plot.

``summary.json``
    ``final``: ``comfort_index_measured``, ``comfort_index_predicted_car_body``,
    ``n_mv_vertical_measured``, ``n_mv_vertical_predicted`` (lists in the order of
    ``car_body.positions_m``), ``car_body_positions_m``, ``validation_ratio``; top level
    ``identified``: ``{NAME: {"value": v, "ci95": [lo, hi], "reason": why}}`` for the four
    identified parameters (null value and interval for one that is not identifiable, with the
    reason); each ``timeline`` entry also ``comfort_index_measured`` and
    ``comfort_index_predicted_car_body``.
``comfort/`` bag
    ``/comfort/validation`` and ``/car/identified`` (see :mod:`..ros.car_body_msgs`).
``validation.png``
    Measured and predicted c_I over time at every car-body position.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..core import topics
from ..core.identification import IDENTIFIED, Identification

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np
    from numpy.typing import NDArray

VALIDATION_BAG_TOPIC = topics.bag_topic(topics.VALIDATION)
IDENTIFIED_BAG_TOPIC = topics.bag_topic(topics.IDENTIFIED)


def _list(values: Any) -> list[float | None]:
    out: list[float | None] = []
    for v in values:
        f = float(v)
        out.append(f if math.isfinite(f) else None)
    return out


def final_entries(car_body: Any, positions_m: Any) -> dict[str, Any]:
    """The car-body entries of ``final`` from the last output's ``car_body`` (None: no
    output, or no car-body channel)."""
    n = len(positions_m)
    if car_body is None:
        none: list[float | None] = [None] * n
        return {"car_body_positions_m": [float(x) for x in positions_m],
                "comfort_index_measured": none, "comfort_index_predicted_car_body": none,
                "n_mv_vertical_measured": none, "n_mv_vertical_predicted": none,
                "validation_ratio": none}
    return {"car_body_positions_m": [float(x) for x in car_body.positions_m],
            "comfort_index_measured": _list(car_body.comfort_index_measured),
            "comfort_index_predicted_car_body": _list(car_body.comfort_index_predicted),
            "n_mv_vertical_measured": _list(car_body.n_mv_measured),
            "n_mv_vertical_predicted": _list(car_body.n_mv_predicted),
            "validation_ratio": _list(car_body.ratio)}


def timeline_entries(car_body: Any) -> dict[str, Any]:
    """The car-body entries of one ``timeline`` item."""
    if car_body is None:
        return {}
    return {"comfort_index_measured": _list(car_body.comfort_index_measured),
            "comfort_index_predicted_car_body": _list(car_body.comfort_index_predicted)}


def identified_entry(ident: Identification | None) -> dict[str, Any]:
    """Top-level ``identified`` of ``summary.json``."""
    out: dict[str, Any] = {}
    for name in IDENTIFIED:
        out[name] = {"value": None, "ci95": [None, None],
                     "reason": "no car-body channels or no fit yet"}
    if ident is not None:
        for v in ident.values:
            finite = math.isfinite(v.value)
            out[v.name] = {"value": v.value if finite else None,
                           "ci95": [v.low, v.high] if finite else [None, None],
                           "reason": v.reason}
    return out


def notes(car_body: Any, tolerance: float) -> list[str]:
    """Notes of the summary: positions where the prediction is off by more than the
    tolerance, parameters that are not identifiable."""
    out: list[str] = []
    if car_body is None:
        return out
    far = [f"{x:g} m ({r:.2f})" for x, r in zip(car_body.positions_m, car_body.ratio,
                                                 strict=True)
           if math.isfinite(float(r)) and abs(float(r) - 1.0) > tolerance]
    if far:
        out.append(f"predicted/measured c_I beyond 1 +- {tolerance:g} at " + ", ".join(far))
    out.extend(getattr(car_body, "notes", ()))
    ident = car_body.identification
    if ident is not None:
        for v in ident.values:
            if not math.isfinite(v.value):
                out.append(f"{v.name} not identified: {v.reason}")
    return out


@dataclass(frozen=True)
class CarBodySeries:
    """What ``validation.png`` shows, one row per output with car-body comfort: the data time
    the recording starts at (s; its first journal-box sample, as every replay figure counts
    time), the outputs' times since then (s), measured and predicted c_I per car-body
    position. Small and picklable: another process draws it."""

    t0_s: float
    t_s: NDArray[np.float64]
    measured: NDArray[np.float64]
    predicted: NDArray[np.float64]
    positions_m: tuple[float, ...]

    @classmethod
    def of(cls, outputs: Sequence[Any], start_s: float) -> CarBodySeries | None:
        """The series of the pipeline's ``outputs`` (None without car-body outputs), times
        counted from ``start_s`` (:func:`~.report.start_s` of the run's summary)."""
        import numpy as np

        rows = [o for o in outputs if getattr(o, "car_body", None) is not None]
        if not rows:
            return None
        t0 = float(start_s) if math.isfinite(start_s) else float(rows[0].stamp_s)
        return cls(t0, np.array([o.stamp_s - t0 for o in rows], dtype=float),
                   np.array([o.car_body.comfort_index_measured for o in rows], dtype=float),
                   np.array([o.car_body.comfort_index_predicted for o in rows], dtype=float),
                   tuple(float(x) for x in rows[-1].car_body.positions_m))


def validation_png(series: CarBodySeries, subtitle: str = "") -> bytes:
    """``validation.png`` as PNG bytes (:func:`validation_figure`)."""
    from .report import _png

    return _png(validation_figure(series, subtitle), dpi=110)


#: the most columns of (measured, predicted) pairs the legend of ``validation.png`` has
VALIDATION_LEGEND_COLUMNS = 4


def validation_figure(series: CarBodySeries, subtitle: str = "") -> Any:
    """Measured (solid) and predicted (dashed) c_I per car-body position over time (time
    since the start of the recording; ``subtitle``: the run's settings); where the outputs
    pause the lines break, and a point is marked where there are fewer than three.

    The legend lies below the axes, off the data: a column per position (measured above
    predicted), up to :data:`VALIDATION_LEGEND_COLUMNS` columns, more positions stacked in
    them; the figure is made taller by the legend's height (measured, not drawn), so that
    the axes keep theirs."""
    from matplotlib.lines import Line2D

    from .report import _pyplot, fixed_axes, title_in, with_gaps

    title = "Car body: measured and predicted c_I"
    if subtitle:
        title += "\n" + subtitle
    t, (measured, predicted), _ = with_gaps(series.t_s, series.measured, series.predicted)
    marker = "o" if series.t_s.size < 3 else None
    fig, ax = _pyplot().subplots(figsize=(8.0, 4.5))
    entries: list[tuple[Any, str]] = []
    for i, x in enumerate(series.positions_m):
        line, = ax.plot(t, measured[:, i], marker=marker, ms=5)
        dashed, = ax.plot(t, predicted[:, i], "--", marker=marker, ms=5, mfc="none",
                          color=line.get_color())
        entries += [(line, f"x={x:g} m measured"), (dashed, f"x={x:g} m predicted")]
    ax.set_xlabel("time since the start of the recording [s]")
    ax.set_ylabel("comfort index c_I [m/s²]")
    ax.set_title(title, fontsize=8)
    # k positions a column, measured above predicted (a legend fills its columns one after
    # the other: each holds 2k entries, the last padded with blank ones); as many columns as
    # fit the figure's width (measured), at most VALIDATION_LEGEND_COLUMNS
    renderer = fig.canvas.get_renderer()
    n = max(1, len(series.positions_m))
    for most in range(min(n, VALIDATION_LEGEND_COLUMNS), 0, -1):
        per_column = -(-n // most)
        columns = -(-n // per_column)
        padded = entries + [(Line2D([], [], linestyle="none"), "")] * (
            2 * per_column * columns - len(entries))
        legend = ax.legend(*zip(*padded, strict=True), fontsize="small", ncol=columns,
                           frameon=False, loc="lower center", bbox_to_anchor=(0.5, 0.0),
                           bbox_transform=fig.transFigure)
        if legend.get_window_extent(renderer).width <= fig.bbox.width - 0.2 * fig.dpi:
            break
    legend_in = legend.get_window_extent(renderer).height / fig.dpi
    # the legend's offset from the figure's bottom edge (its borderaxespad) and a gap
    legend_in += (legend.borderaxespad * legend.prop.get_size_in_points() + 4.0) / 72.0
    size = (8.0, 4.5 + legend_in)
    fig.set_size_inches(size)
    fig.subplots_adjust(**fixed_axes(size, top=0.1 + title_in(title, 8),
                                     bottom=0.55 + legend_in))
    return fig
