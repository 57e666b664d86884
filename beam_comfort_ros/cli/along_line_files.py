"""What replay writes about the line: the headline fields of ``summary.json``, and
``sections.csv``, ``sections.geojson`` (with a fix topic) and ``along_line.png``.

All values come from the pipeline's outputs (:class:`~beam_comfort_ros.core.pipeline.
ComfortOutput`); the rows of a section are :func:`~beam_comfort_ros.core.along_line.sections`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.errors import BagError

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np
    from numpy.typing import NDArray


@dataclass(frozen=True)
class AlongLineSeries:
    """What ``along_line.png`` shows, one row per output: distance run (km), c_I at each
    position along the car, sigma_D1 (mm), and the outputs' stamps (s; where the outputs
    pause, None: no pause shown). Small and picklable: another process draws it."""

    km: NDArray[np.float64]
    comfort_index: NDArray[np.float64]
    sigma_d1_mm: NDArray[np.float64]
    stamps_s: NDArray[np.float64] | None = None

    @classmethod
    def of(cls, outputs: Sequence[Any]) -> AlongLineSeries:
        """The series of the pipeline's ``outputs``."""
        import numpy as np

        return cls(np.array([o.distance_m for o in outputs], dtype=float) / 1e3,
                   np.array([np.asarray(o.comfort_index, dtype=float) for o in outputs]),
                   np.array([o.sigma_d1_mm for o in outputs], dtype=float),
                   np.array([o.stamp_s for o in outputs], dtype=float))


def final_fields(last: Any) -> dict[str, Any]:
    """The ``final`` entries of one output beyond A_v: headline, ORE fit, intervals, sigma,
    distance, position, shape fits."""
    import numpy as np

    lo, hi = last.comfort_index_ci95
    along = last.along
    out: dict[str, Any] = {
        "comfort_index_ore_fit": np.asarray(last.comfort_index_ore_fit).tolist(),
        "comfort_index_ci95": [np.asarray(lo).tolist(), np.asarray(hi).tolist()],
        "sigma_d1_mm": last.sigma_d1_mm, "sigma_d2_mm": last.sigma_d2_mm,
        "sigma_d1_ci95": [math.nan, math.nan], "sigma_d2_ci95": [math.nan, math.nan],
        "distance_m": last.distance_m, "lat_deg": last.lat_deg, "lon_deg": last.lon_deg,
        "shape_fits": None, "track_quality_notes": [],
    }
    if along is not None:
        out["sigma_d1_ci95"] = list(along.quality.sigma_d1_ci95)
        out["sigma_d2_ci95"] = list(along.quality.sigma_d2_ci95)
        out["track_quality_notes"] = list(along.quality.notes)
        if along.shapes is not None:
            out["shape_fits"] = along.shapes.summary()
    return out


def empty_final_fields(n_positions: int) -> dict[str, Any]:
    """:func:`final_fields` when there is no output (all null)."""
    return {"comfort_index_ore_fit": [None] * n_positions,
            "comfort_index_ci95": [[None] * n_positions, [None] * n_positions],
            "sigma_d1_mm": None, "sigma_d2_mm": None, "sigma_d1_ci95": [None, None],
            "sigma_d2_ci95": [None, None], "distance_m": None, "lat_deg": None,
            "lon_deg": None, "shape_fits": None, "track_quality_notes": []}


def timeline_fields(o: Any) -> dict[str, Any]:
    """The per-output additions of a ``timeline`` entry."""
    import numpy as np

    return {"comfort_index_ore_fit": np.asarray(o.comfort_index_ore_fit).tolist(),
            "distance_m": o.distance_m, "sigma_d1_mm": o.sigma_d1_mm,
            "sigma_d2_mm": o.sigma_d2_mm}


def notes(outputs: Sequence[Any]) -> list[str]:
    """Notes for summary.json: sigma bands not covered (once per reason kind), ORE misfit."""
    out: list[str] = []
    seen: set[str] = set()
    misfit = 0
    for o in outputs:
        along = o.along
        if along is None:
            continue
        for n in along.quality.notes:
            key = n.split(" not covered")[0]
            if key not in seen:
                seen.add(key)
                out.append(f"sigma {n} (first at {o.stamp_s:.1f} s)")
        if along.shapes is not None and not along.shapes.ore_fits:
            misfit += 1
    if misfit:
        out.append(f"the ORE shape did not fit the measured spectrum at {misfit} of "
                   f"{len(outputs)} outputs (the headline c_I follows the measured spectrum)")
    return out


def write_files(out: Path, outputs: Sequence[Any], length_m: float, plots: bool,
                png: bytes | None = None) -> list[str]:
    """``sections.csv`` (always), ``sections.geojson`` (when the sections have positions),
    ``along_line.png`` (with ``plots``; ``png``: that figure already drawn, by
    :func:`along_line_png`); returns the names written."""
    from ..core.along_line import sections, sections_csv, sections_geojson

    rows = sections(outputs, length_m)
    written = ["sections.csv"]
    try:
        (out / "sections.csv").write_text(sections_csv(rows))
        if any("lat_deg" in r for r in rows):
            (out / "sections.geojson").write_text(
                json.dumps(sections_geojson(rows), indent=1, allow_nan=False) + "\n")
            written.append("sections.geojson")
    except OSError as exc:
        raise BagError(f"{out}: cannot write the sections: {exc}") from None
    if plots and outputs:
        (out / "along_line.png").write_bytes(
            png if png is not None else along_line_png(AlongLineSeries.of(outputs)))
        written.append("along_line.png")
    return written


def plot_along_line(path: Path, outputs: Sequence[Any]) -> None:
    """c_I range along the car (min-max over the positions, and the worst position) and
    sigma_D1 against km, written to ``path`` (PNG)."""
    path.write_bytes(along_line_png(AlongLineSeries.of(outputs)))


def along_line_png(series: AlongLineSeries, subtitle: str = "") -> bytes:
    """The figure of :func:`plot_along_line` as PNG bytes (``subtitle``: the run's settings,
    :func:`~.report._subtitle`)."""
    from .report import _png

    return _png(along_line_figure(series, subtitle), dpi=110)


def along_line_figure(series: AlongLineSeries, subtitle: str = "") -> Any:
    """The matplotlib figure of ``along_line.png``: where the outputs pause the lines break
    (:func:`~.report.with_gaps`); a point is marked where there are fewer than three."""
    import numpy as np

    from .report import _pyplot, fixed_axes, title_in, with_gaps

    km, ci, s1 = series.km, series.comfort_index, series.sigma_d1_mm
    if series.stamps_s is not None and series.stamps_s.size == km.size:
        stamps, (km, ci, s1), _ = with_gaps(series.stamps_s, km, ci, s1)
        # a pause's rows are NaN; their distance is the interpolated one (the lines break)
        have = np.isfinite(stamps) & np.isfinite(km)
        if np.any(have):
            km = np.interp(stamps, stamps[have], km[have])
    marker = "o" if series.km.size < 3 else None
    title = "Along the line: headline comfort and EN 13848-5 longitudinal level"
    if subtitle:
        title += "\n" + subtitle
    size = (9.0, 6.0)
    fig, (ax1, ax2) = _pyplot().subplots(2, 1, figsize=size, sharex=True,
                                         gridspec_kw=fixed_axes(
                                             size, left=0.8,
                                             top=0.15 + title_in(title, 9)))
    with np.errstate(all="ignore"):
        worst = np.nanmax(np.where(np.isfinite(ci), ci, -np.inf), axis=1)
        best = np.nanmin(np.where(np.isfinite(ci), ci, np.inf), axis=1)
    worst[~np.isfinite(worst)] = np.nan
    best[~np.isfinite(best)] = np.nan
    ax1.fill_between(km, best, worst, alpha=0.35, label="c_I range along the car")
    ax1.plot(km, worst, lw=1.0, marker=marker, ms=4, label="worst position")
    ax1.set_ylabel("comfort index c_I [m/s²]")
    # in the space between the panels, off the data
    ax1.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=2,
               frameon=False)
    ax1.grid(True, alpha=0.3)
    ax2.set_ylabel("sigma D1 (3-25 m) [mm]")
    ax2.set_xlabel("distance along the line [km]")
    ax2.grid(True, alpha=0.3)
    if np.any(np.isfinite(s1)):
        ax2.plot(km, s1, lw=1.2, color="C2", marker=marker, ms=4)
    else:
        ax2.set_yticks([])
        ax2.text(0.5, 0.5, "sigma D1 not computed at any output: the band at this speed does "
                 "not reach the 3-25 m wavelengths\n(summary.json: final.track_quality_notes)",
                 transform=ax2.transAxes, ha="center", va="center", fontsize=8)
    fig.suptitle(title, fontsize=9)
    return fig
