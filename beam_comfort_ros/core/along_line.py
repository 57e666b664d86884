"""What the pipeline adds to a track estimate at an output: the speed at the stamp, the
headline comfort and its interval, EN 13848-5 sigma, the shape fits, the distance along the
line and the position from GNSS fixes; and the sections of a run.

:class:`AlongLine` is owned by :class:`~.pipeline.ComfortPipeline` (one per time line); both
the node and the replay only read its results from the outputs.

Speed at the stamp
    ``speed.source`` topic: the straight line through the speed samples the boundary may use
    (stamped at or before ``t_k - SPEED_LOOKBACK_S``) of the last :data:`SPEED_TREND_S`,
    evaluated at ``t_k`` (the latest sample when it is alone): under 1 m/s^2 the latest
    sample alone is already 0.25-0.35 s (0.3 m/s) behind. fixed: ``speed.fixed_mps``. delay:
    the window's delay speed. The comfort is predicted at this speed; the track estimate
    still comes from the window's segments, each converted with its own speed.

Distance
    :class:`~.distance.DistanceTracker` from the first journal-box sample of the time line,
    fed the speed used (the usable speed samples; the fixed or delay speed from one output to
    the next), restarted when the stamps jump back.

Position
    ``lat_deg, lon_deg`` at ``t_k``: linear interpolation of the valid fixes (status >= 0)
    bracketing it no more than :data:`FIX_STALE_S` apart; past the last fix, dead reckoning
    from it at the speed at the stamp along the last two fixes' bearing (a boundary settles
    before the next fix, up to a fix period later in data time, has arrived); NaN otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .distance import DistanceTracker
from .errors import DataError, ParameterError
from .geo import bearing_deg, destination, distance_m
from .headline import (
    ComfortInterval,
    FunctionalGrids,
    HeadlineSpectrum,
    comfort_with_interval,
)
from .shape_fit import CellCache, ShapeFits, fit_shapes
from .track_quality import TrackQuality, track_quality
from .track_spectrum import ore_shape
from .welch import WelchSegment

#: speed samples of this span before the latest usable one set the trend at the stamp, s
SPEED_TREND_S = 2.0
#: fixes further apart than this do not give a position, s
FIX_STALE_S = 5.0


def speed_at_stamp(stamps_s: ArrayLike, speed_mps: ArrayLike, t_k: float,
                   trend_s: float = SPEED_TREND_S) -> float:
    """Speed at ``t_k`` from samples stamped before it (see the module docstring), m/s."""
    t = np.asarray(stamps_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    if t.size == 0 or t.size != v.size:
        raise DataError(f"speed at the stamp: {t.size} stamps, {v.size} values")
    sel = t >= t[-1] - trend_s
    tt, vv = t[sel] - t_k, v[sel]
    if tt.size < 2 or float(tt.max() - tt.min()) <= 0:  # (np.ptp)
        return float(v[-1])
    # least-squares line, its value at t_k (tt = 0)
    tm, vm = float(tt.mean()), float(vv.mean())
    dt = tt - tm
    slope = float((dt * (vv - vm)).sum() / (dt ** 2).sum())
    return max(0.0, vm - slope * tm)


@dataclass(frozen=True, eq=False)
class AlongLineResult:
    """The additions to one output.

    Attributes
    ----------
    speed_mps : float
        Speed at the stamp the comfort is predicted at (rounded to 0.01 m/s), m/s.
    comfort : ComfortInterval
        Headline c_I per position and its 95 % interval.
    comfort_index_ore_fit : ndarray
        c_I from the ORE fit at the same speed.
    comfort_index_measured_psd : ndarray
        c_I from the grid-averaged measured spatial PSD (the ORE fit outside the measured
        range) at the same speed.
    quality : TrackQuality
        sigma_D1, sigma_D2 (mm) with intervals and notes.
    shapes : ShapeFits or None
        The shape fits (None when the window had no in-band pair).
    distance_m : float
        Distance since the first journal-box sample of the time line, m.
    lat_deg, lon_deg : float
        Position at the stamp from the fixes (NaN without).
    """

    speed_mps: float
    comfort: ComfortInterval
    comfort_index_ore_fit: NDArray[np.float64]
    comfort_index_measured_psd: NDArray[np.float64]
    quality: TrackQuality
    shapes: ShapeFits | None
    distance_m: float
    lat_deg: float
    lon_deg: float


class _SpeedGrid:
    """The model's spatial frequencies at one speed and what the ORE and measured spectra need
    there that stays from one output to the next (same values as computing them afresh)."""

    __slots__ = ("model", "speed_mps", "omega", "log_omega", "shape")

    def __init__(self, model: Any, speed_mps: float) -> None:
        self.model = model
        self.speed_mps = speed_mps
        self.omega: NDArray[np.float64] = model.spatial_frequencies_rad_m(speed_mps)
        with np.errstate(divide="ignore"):
            self.log_omega = np.log(self.omega)
        self.shape: tuple[float, float, NDArray[np.float64]] | None = None

    def ore_shape(self, wc: float, wr: float) -> NDArray[np.float64]:
        if self.shape is None or self.shape[:2] != (wc, wr):
            self.shape = (wc, wr, ore_shape(self.omega, wc, wr))
        return self.shape[2]


class AlongLine:
    """Per-time-line state: cell cache, distance, fixes (see the module docstring)."""

    def __init__(self) -> None:
        self._shapes: ShapeFits | None = None
        self._cells = CellCache()
        self._grids = FunctionalGrids()
        self._speed_grid: _SpeedGrid | None = None
        self._speed_seen_s = -math.inf
        self._distance = DistanceTracker()
        self._fix_t = np.empty(0)
        self._fix_lat = np.empty(0)
        self._fix_lon = np.empty(0)

    def restart(self) -> None:
        """A new time line: distance from its first journal-box sample, fixes forgotten."""
        self._shapes = None
        self._cells = CellCache()
        self._distance = DistanceTracker()
        self._speed_seen_s = -math.inf
        self._fix_t = np.empty(0)
        self._fix_lat = np.empty(0)
        self._fix_lon = np.empty(0)

    def note_first_segment(self, start_s: float) -> None:
        """The start of a journal-box segment: the first one of the time line starts the
        distance (its first sample; stamps out of place before the data, such as a driver's
        zeros before its clock was set, do not)."""
        if not self._distance.started:
            self._distance.start(float(start_s))

    def push_fix(self, stamps_s: ArrayLike, latitude_deg: ArrayLike, longitude_deg: ArrayLike,
                 valid: ArrayLike | None = None) -> int:
        """Add fixes (degrees); returns how many were dropped (invalid, non-finite, out of
        range or not later than the last one)."""
        t = np.asarray(stamps_s, dtype=float).ravel()
        la = np.asarray(latitude_deg, dtype=float).ravel()
        lo = np.asarray(longitude_deg, dtype=float).ravel()
        if not t.size == la.size == lo.size:
            raise DataError(f"fix: {t.size} stamps, {la.size} latitudes, {lo.size} longitudes")
        ok = np.isfinite(t) & np.isfinite(la) & np.isfinite(lo) & (np.abs(la) <= 90) & (
            np.abs(lo) <= 180)
        if valid is not None:
            ok &= np.asarray(valid, dtype=bool).ravel()
        last = self._fix_t[-1] if self._fix_t.size else -math.inf
        keep = []
        for i in np.flatnonzero(ok).tolist():
            if t[i] > last:
                keep.append(i)
                last = t[i]
        self._fix_t = np.concatenate((self._fix_t, t[keep]))
        self._fix_lat = np.concatenate((self._fix_lat, la[keep]))
        self._fix_lon = np.concatenate((self._fix_lon, lo[keep]))
        return int(t.size - len(keep))

    def add_speed(self, stamps_s: ArrayLike, speed_mps: ArrayLike) -> None:
        """Speed samples used (time-ordered; those already added are ignored)."""
        if not self._distance.started:
            return
        t = np.asarray(stamps_s, dtype=float)
        v = np.asarray(speed_mps, dtype=float)
        seen = self._speed_seen_s
        if t.ndim == 1 and t.shape == v.shape and t.size and math.isfinite(float(t[-1])):
            # the distance ignores samples not later than those it was given (the pipeline
            # hands it every usable sample at every output): only the new ones go on
            i = int(t.searchsorted(seen, side="right"))
            if i == t.size:
                return
            t, v = t[i:], v[i:]
            self._speed_seen_s = max(seen, float(t[-1]))
        self._distance.add_speed(t, v)

    def position(self, t_k: float, speed_mps: float = math.nan) -> tuple[float, float]:
        """``(lat, lon)`` at ``t_k``: between the fixes bracketing it; past the last fix (a
        fix stamped after ``t_k`` may still be on its way) dead reckoning from it, along the
        bearing of the last two fixes at ``speed_mps``; NaN without fixes within
        :data:`FIX_STALE_S`."""
        t = self._fix_t
        if t.size == 0:
            return math.nan, math.nan
        i = int(np.searchsorted(t, t_k, side="right"))
        if i == 0 or i == t.size:
            j = 0 if i == 0 else t.size - 1
            if abs(t[j] - t_k) > FIX_STALE_S:
                return math.nan, math.nan
            lat, lon = float(self._fix_lat[j]), float(self._fix_lon[j])
            if i == t.size and t.size >= 2 and math.isfinite(speed_mps) and t_k > t[j]:
                a, b = (float(self._fix_lat[j - 1]), float(self._fix_lon[j - 1])), (lat, lon)
                if distance_m(*a, *b) > 0.1:
                    la, lo = destination(lat, lon, bearing_deg(*a, *b),
                                         speed_mps * (t_k - float(t[j])))
                    return float(la), float(lo)
            return lat, lon
        if t[i] - t[i - 1] > FIX_STALE_S:
            return math.nan, math.nan
        return (float(np.interp(t_k, t[i - 1:i + 1], self._fix_lat[i - 1:i + 1])),
                float(np.interp(t_k, t[i - 1:i + 1], self._fix_lon[i - 1:i + 1])))

    def trim_fixes(self, before_s: float) -> None:
        """Forget fixes older than ``before_s`` but the last one before it."""
        i = int(np.searchsorted(self._fix_t, before_s)) - 1
        if i > 0:
            self._fix_t = self._fix_t[i:]
            self._fix_lat = self._fix_lat[i:]
            self._fix_lon = self._fix_lon[i:]

    def evaluate(self, model: Any, items: Sequence[tuple[str, WelchSegment, float]],
                 estimate: Any, band_hz: tuple[float, float], speed_mps: float,
                 t_k: float) -> AlongLineResult:
        """Headline comfort, ORE-fit comfort, sigma and the shape fits at ``speed_mps``
        (already rounded) for the window's usable ``items`` and their ``estimate`` (a
        :class:`~.estimator.TrackEstimate`)."""
        if not (math.isfinite(speed_mps) and speed_mps > 0):
            raise ParameterError("speed_mps", speed_mps, "must be > 0 m/s")
        wc, wr = float(estimate.omega_c_rad_m), float(estimate.omega_r_rad_m)
        cells = self._cells.cells(items, band_hz, wc, wr, float(estimate.dof))
        grid = self._speed_grid
        if grid is None or grid.model is not model or grid.speed_mps != speed_mps:
            grid = self._speed_grid = _SpeedGrid(model, speed_mps)
        # model.comfort_index(v, spectrum) of the ORE fit and of the measured PSD, with the
        # ORE shape and log Omega of this speed's grid kept
        g = grid.ore_shape(wc, wr)
        ore = 6.0 * np.sqrt(model.mean_square_of_samples(
            speed_mps, estimate.spatial_psd_function(grid.omega, shape=g)))
        measured = 6.0 * np.sqrt(model.mean_square_of_samples(
            speed_mps, estimate.measured_psd_function(grid.omega, shape=g,
                                                      log_omega=grid.log_omega)))
        if cells is None:
            shapes = None
        elif self._shapes is not None and self._shapes.cells is cells:
            shapes = self._shapes  # the window holds the same pairs as at the last output
        else:
            shapes = fit_shapes(cells, start=self._shapes)
        self._shapes = shapes if shapes is not None else self._shapes
        if shapes is not None:
            # outside the measured range: the ORE fit on an ORE track, else the ORE shape
            # continuing the best fit
            a_out, nu_out = shapes.outside_level(float(estimate.a_v_m_rad),
                                                 float(estimate.dof))
            head = HeadlineSpectrum(shapes, a_out, nu_out, wc, wr, grids=self._grids)
            comfort = comfort_with_interval(model, speed_mps, head)
            quality = track_quality(head, speed_mps, band_hz)
        else:
            nan = np.full(ore.shape, math.nan)
            comfort = ComfortInterval(ore, nan, nan)
            quality = TrackQuality(math.nan, math.nan, (math.nan, math.nan),
                                   (math.nan, math.nan), ("no measured spectrum",))
        lat, lon = self.position(t_k, speed_mps)
        return AlongLineResult(speed_mps=float(speed_mps), comfort=comfort,
                               comfort_index_ore_fit=ore, comfort_index_measured_psd=measured,
                               quality=quality, shapes=shapes,
                               distance_m=self._distance.at(t_k), lat_deg=lat, lon_deg=lon)


# -- sections -------------------------------------------------------------------------------
SECTION_COLUMNS = ("start_m", "end_m", "speed_mps", "a_v_m_rad", "sigma_d1_mm", "sigma_d2_mm",
                   "comfort_index_max")
#: the last column of a section row: how many outputs are stamped in the section (0: none,
#: its values are NaN)
OUTPUTS_COLUMN = "outputs"


def _nanmean(values: Sequence[float]) -> float:
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.mean(a)) if a.size else math.nan


def _lines(outputs: Sequence[Any]) -> list[list[Any]]:
    """The outputs with a finite distance, per time line (a new one where distance restarts)."""
    lines: list[list[Any]] = []
    last_d = math.inf
    for o in outputs:
        d = float(o.distance_m)
        if not math.isfinite(d):
            continue
        if d < last_d:
            lines.append([])
        last_d = d
        lines[-1].append(o)
    return lines


class _LinePositions:
    """The positions of one time line's outputs, by distance: ``(lon, lat)`` at a distance,
    linear in distance between the outputs with a position on either side of it."""

    def __init__(self, line: Sequence[Any]) -> None:
        d = np.array([float(o.distance_m) for o in line])
        lat = np.array([float(o.lat_deg) for o in line])
        lon = np.array([float(o.lon_deg) for o in line])
        have = np.isfinite(lat) & np.isfinite(lon)
        self._d, self._lat, self._lon = d[have], lat[have], lon[have]

    def at(self, d: float) -> tuple[float, float] | None:
        """``(lon, lat)`` at distance ``d`` (None where one side has no position)."""
        i = int(np.searchsorted(self._d, d, side="right")) - 1  # last at or before d
        j = int(np.searchsorted(self._d, d, side="left"))  # first at or after d
        if i < 0 or j >= self._d.size:
            return None
        da, db = float(self._d[i]), float(self._d[j])
        f = 0.0 if db <= da else (d - da) / (db - da)
        return (float(self._lon[i] + f * (self._lon[j] - self._lon[i])),
                float(self._lat[i] + f * (self._lat[j] - self._lat[i])))


def sections(outputs: Sequence[Any], length_m: float) -> list[dict[str, Any]]:
    """One row per ``length_m`` of distance along the run, from 0 m to the distance of the
    last output.

    A row has :data:`SECTION_COLUMNS`, then ``comfort_index_x=<x>m`` per position, ``lat_deg,
    lon_deg`` when the outputs in it have positions, and :data:`OUTPUTS_COLUMN`, the number of
    outputs stamped in the section. Values are the means over those outputs (each output's
    estimate covers its estimation window before the stamp); ``comfort_index_max`` is the
    largest of the per-position means. A section with no output stamped in it has a row too:
    ``outputs`` 0, every value NaN. The last section of a time line ends at its last output's
    distance (``end_m`` clipped to the distance run), not at the next multiple of
    ``length_m``. Outputs of another time line (distance restarting) start new rows from 0 m.

    A row whose outputs have positions holds them (``_line``, for :func:`sections_geojson`);
    a row without outputs holds the positions at its start and end, interpolated in distance
    between the outputs with positions before and after it, when there are such outputs.

    Raises
    ------
    ParameterError
        For ``length_m`` not finite and > 0.
    """
    if not (math.isfinite(length_m) and length_m > 0):
        raise ParameterError("sections.length_m", length_m, "must be > 0 m")
    rows: list[dict[str, Any]] = []
    for line in _lines(outputs):
        positions = [float(x) for x in np.asarray(line[0].positions_m)]
        run_m = float(line[-1].distance_m)
        groups: dict[int, list[Any]] = {}
        for o in line:
            groups.setdefault(int(math.floor(float(o.distance_m) / length_m)), []).append(o)
        where = _LinePositions(line)
        for k in range(max(groups) + 1):
            start, end = k * length_m, min((k + 1) * length_m, max(run_m, k * length_m))
            rows.append(_section_row(groups.get(k, []), positions, start, end, where))
    return rows


def _section_row(group: Sequence[Any], positions: Sequence[float], start: float, end: float,
                 where: _LinePositions) -> dict[str, Any]:
    nan = math.nan
    if group:
        ci = np.array([np.asarray(o.comfort_index, dtype=float) for o in group])
        ci_mean = [_nanmean(col) for col in ci.T]
    else:
        ci_mean = [nan] * len(positions)
    row: dict[str, Any] = {
        "start_m": start, "end_m": end,
        "speed_mps": _nanmean([o.estimate.speed_mps for o in group]),
        "a_v_m_rad": _nanmean([o.estimate.a_v_m_rad for o in group]),
        "sigma_d1_mm": _nanmean([o.sigma_d1_mm for o in group]),
        "sigma_d2_mm": _nanmean([o.sigma_d2_mm for o in group]),
        "comfort_index_max": max(ci_mean) if group and ci_mean else nan,
    }
    for x, c in zip(positions, ci_mean, strict=True):
        row[f"comfort_index_x={x:g}m"] = c
    lats = [float(o.lat_deg) for o in group]
    lons = [float(o.lon_deg) for o in group]
    if any(math.isfinite(v) for v in lats):
        row["lat_deg"] = _nanmean(lats)
        row["lon_deg"] = _nanmean(lons)
        row["_line"] = [(lo, la) for la, lo in zip(lats, lons, strict=True)
                        if math.isfinite(la) and math.isfinite(lo)]
    elif not group:
        ends = [where.at(start), where.at(end)]
        if ends[0] is not None and ends[1] is not None:
            row["_line"] = ends
    row[OUTPUTS_COLUMN] = len(group)
    return row


def sections_csv(rows: Sequence[dict[str, Any]]) -> str:
    """CSV text of :func:`sections` rows (NaN as empty)."""
    if not rows:
        return ",".join(SECTION_COLUMNS) + "\n"
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if not c.startswith("_") and c not in cols
                 and c != OUTPUTS_COLUMN]
    if any(OUTPUTS_COLUMN in r for r in rows):
        cols.append(OUTPUTS_COLUMN)
    lines = [",".join(cols)]
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c, math.nan)
            cells.append("" if isinstance(v, float) and not math.isfinite(v) else f"{v:.6g}"
                         if isinstance(v, float) else str(v))
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def sections_geojson(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """GeoJSON FeatureCollection: a LineString per section with a position, properties = the
    row (NaN as null).

    The line of a section with outputs runs through their positions; that of a section
    without outputs (``outputs`` 0) from the position at its start to that at its end,
    interpolated in distance between the outputs with positions around it (no feature when
    one side has none). Each line is extended to the next section's first point so that the
    line is continuous; a single point is repeated.
    """
    feats = []
    with_pos = [r for r in rows if r.get("_line")]
    for i, r in enumerate(with_pos):
        coords = [list(c) for c in r["_line"]]
        if i + 1 < len(with_pos) and with_pos[i + 1]["start_m"] == r["end_m"]:
            coords.append(list(with_pos[i + 1]["_line"][0]))
        if len(coords) == 1:
            coords.append(coords[0])
        props = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                 for k, v in r.items() if not k.startswith("_")}
        feats.append({"type": "Feature", "geometry": {"type": "LineString",
                                                      "coordinates": coords},
                      "properties": props})
    return {"type": "FeatureCollection", "features": feats}
