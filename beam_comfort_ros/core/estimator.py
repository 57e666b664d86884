"""Track irregularity level A_v from Welch segments of the journal-box accelerations.

Conversion
    For a segment with mean speed ``v`` and acceleration periodogram ``P_a(f)`` (one-sided,
    (m/s^2)^2/Hz), the spatial PSD of the rail is
    ``S_z(Omega) = P_a(f) v / (2 pi) / (2 pi f)^4`` at ``Omega = 2 pi f / v`` (m^2/(rad/m)).
    A segment added with its speed samples whose speed changes over it by more than
    :data:`~.distance.DISTANCE_SPEED_CHANGE` of its mean is first taken on equal distance
    steps (:func:`.distance.distance_segment`: the segment of the same rail run at its mean
    speed), so that the same conversion gives its spatial periodogram unsmeared.

Fit
    ``A_v = mean of S_z(Omega) / g(Omega)`` over all kept (segment, bin) pairs with ``f`` in
    ``estimation.band_hz`` (both journal boxes pooled; the DC and Nyquist bins never used),
    ``g`` the ORE shape. Each ratio has mean A_v; for a Gaussian track each is
    ``A_v chi^2_2 / 2`` (variance A_v^2).

95 % interval (effective degrees of freedom)
    ``A_hat`` is a mean of ``M`` correlated ``chi^2_2/2`` variables, so ``var(A_hat) = A_v^2 /
    M^2 * sum_ij rho_ij`` and, matching ``A_hat ~ A_v chi^2_nu / nu``, ``nu = 2 M^2 / sum_ij
    rho_ij``. For a locally white Gaussian process, the correlation of the periodogram values
    of two Hann segments offset by ``D`` samples, at bins ``k`` and ``k + Delta`` is ``c(D,
    Delta) = |sum_n w_n w_{n+D} e^{-2 pi i Delta n / N}|^2 / (sum_n w_n^2)^2``: 4/9 and 1/36
    for bins one and two apart in one segment, (1/6)^2 = 1/36 at the same bin of 50
    %-overlapping segments, and so on. The rear box sees the front box's rail ``l/v`` later, so
    a rear segment starting at ``t`` is treated as a front segment starting at ``t - l/v``
    (full coherence assumed: conservative when noise lowers it). Summing ``c(D_ab, Delta) (n_K
    - |Delta|)`` over all segment pairs ``(a, b)`` of the window (``n_K`` bins in the band)
    gives ``sum_ij rho_ij``. Segments of different lengths or rates are taken as uncorrelated.
    The interval is ``[A_hat nu / chi2_{nu, 0.975}, A_hat nu / chi2_{nu, 0.025}]``. A long
    window gains almost nothing from the rear box (it repeats the front box's rail); the
    interval says so.

Fit quality
    ``fit_residual`` = rms of ``log10(S_z / (A_v g))`` over the cells of the common Omega grid
    that the band covers (cell-averaged measured PSD, so it shows departures from the ORE shape
    rather than the chi^2 scatter of single bins).

Measured spatial PSD
    Each segment's in-band ``S_z`` is mapped onto the fixed log-spaced grid
    :data:`OMEGA_GRID_RAD_M` (24 points per decade) by :func:`grid_average` (shape-corrected
    cell averages of the bins, log-log interpolation where a cell holds no bin), then averaged
    over the segments that cover each cell.

Per-output cost
    Everything that depends on one segment alone (its in-band ratio sum and bin count, its
    cells on the common grid) is computed once, the first time the segment is fitted, and kept
    by :class:`TrackEstimator` while the segment is in the window (recomputed when its speed,
    the band or the corners change); an output only adds the kept terms up and forms the dof
    pair sum. The grid rows stay stacked in window order from one output to the next
    (:class:`~.window_rows.RowStack`: the same sums as stacking them anew). :func:`fit_a_v`
    is the reference that recomputes everything; the two agree to rounding
    (``test/test_estimator_cache.py``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from operator import attrgetter

import numpy as np
from numpy.typing import NDArray

from .band import usable_band
from .chi2 import chi2_quantile
from .distance import DISTANCE_SPEED_CHANGE, distance_segment, speed_range
from .errors import DataError, ParameterError
from .params import MAX_SPEED_MPS, MIN_SEGMENTS, EstimationParams, TrackParams
from .streams import names, streams_of_kind
from .track_spectrum import OMEGA_C_RAD_M, OMEGA_R_RAD_M, ore_shape
from .welch import WelchSegment, band_mask
from .window_rows import RowStack

#: log-spaced common grid of the measured spatial PSD, rad/m (24 points per decade)
OMEGA_GRID_RAD_M: NDArray[np.float64] = np.logspace(-3.0, 2.0, 5 * 24 + 1)
_EDGES = np.sqrt(OMEGA_GRID_RAD_M[1:] * OMEGA_GRID_RAD_M[:-1])
_EDGES = np.concatenate(([OMEGA_GRID_RAD_M[0] ** 2 / _EDGES[0]], _EDGES,
                         [OMEGA_GRID_RAD_M[-1] ** 2 / _EDGES[-1]]))

#: the journal-box streams (:mod:`.streams`)
CHANNELS: tuple[str, ...] = names(streams_of_kind("journal_box"))

_LAG_MAX = 16
_D_TABLE = np.linspace(-1.0, 1.0, 2001)


@lru_cache(maxsize=1)
def _hann_corr_table() -> NDArray[np.float64]:
    """``c(D/N, Delta)`` on :data:`_D_TABLE` x ``[-_LAG_MAX, _LAG_MAX]`` (continuous Hann)."""
    nref = 1024
    tt = np.arange(nref) / nref
    w = 0.5 - 0.5 * np.cos(2 * np.pi * tt)
    norm = float(np.sum(w * w))
    out = np.empty((_D_TABLE.size, 2 * _LAG_MAX + 1))
    lag = np.arange(-_LAG_MAX, _LAG_MAX + 1)
    mid = _D_TABLE.size // 2  # _D_TABLE[mid] = 0; the table is symmetric about it
    rows = 256  # offsets transformed together (a 4 MB block)
    for i in range(mid, _D_TABLE.size, rows):
        u = tt[None, :] + _D_TABLE[i:i + rows, None]
        w2 = np.where((u >= 0) & (u < 1), 0.5 - 0.5 * np.cos(2 * np.pi * u), 0.0)
        spec = np.fft.fft(w[None, :] * w2, axis=1)
        out[i:i + rows] = np.abs(spec[:, lag % nref]) ** 2 / norm ** 2
    # offset -D with lag -Delta is offset D with lag Delta (the two segments swapped)
    out[:mid] = out[:mid:-1, ::-1]
    return out


@lru_cache(maxsize=64)
def _band_corr(n_bins: int) -> NDArray[np.float64]:
    """``sum_Delta c(D, Delta) (n_bins - |Delta|)`` on :data:`_D_TABLE` (read-only)."""
    lag = np.arange(-_LAG_MAX, _LAG_MAX + 1)
    weights = np.clip(n_bins - np.abs(lag), 0, None).astype(float)
    per_d: NDArray[np.float64] = _hann_corr_table() @ weights
    per_d.setflags(write=False)
    return per_d


def hann_pair_correlation(offset_frac: NDArray[np.float64], n_bins: int) -> NDArray[np.float64]:
    """Summed periodogram correlation of two Hann segments over a band of ``n_bins`` bins.

    ``sum_{k, k' in band} rho(k, k')`` for segments offset by ``offset_frac`` segment lengths
    (0 for the same segment, where it is ``n_bins (1 + 2 (4/9) + 2 (1/36))`` less edge terms).
    """
    per_d = _band_corr(int(n_bins))
    d = np.asarray(offset_frac, dtype=float)
    out = np.interp(d, _D_TABLE, per_d, left=0.0, right=0.0)
    return np.where(np.abs(d) >= 1.0, 0.0, out)


@dataclass(frozen=True, eq=False)
class FitResult:
    """A_v fit of a set of segments (no stamp, no speed source).

    Attributes
    ----------
    a_v_m_rad : float
        Fitted ORE level A_v, m rad.
    a_v_ci95 : (float, float)
        95 % interval of A_v, m rad.
    dof : float
        Effective degrees of freedom of ``a_v_m_rad``.
    pairs : int
        (segment, bin) pairs averaged.
    fit_residual : float
        rms of log10(measured / fitted) over the band's grid cells.
    omega_rad_m, spatial_psd : ndarray
        Measured spatial PSD on the common grid (cells the band covers), rad/m and
        m^2/(rad/m).
    omega_c_rad_m, omega_r_rad_m : float
        ORE corner frequencies used (fitted when the shape fit is on), rad/m.
    """

    a_v_m_rad: float
    a_v_ci95: tuple[float, float]
    dof: float
    pairs: int
    fit_residual: float
    omega_rad_m: NDArray[np.float64]
    spatial_psd: NDArray[np.float64]
    omega_c_rad_m: float
    omega_r_rad_m: float


@dataclass(frozen=True, eq=False)
class TrackEstimate(FitResult):
    """The track estimate of one window: its :class:`FitResult` and what it was made from.

    Attributes (beside those of :class:`FitResult`)
    ----------
    stamp_s : float
        End of the data window (data time), s.
    speed_mps : float
        Speed the comfort is predicted at: the speed at the stamp the caller gives
        (``estimate(speed_mps=...)``; by default the mean speed of the most recent segment),
        m/s.
    segments : int
        Segments averaged (both channels).
    speed_source : str
        ``"topic"``, ``"fixed"`` or ``"delay"``.
    delay_speed_mps : float
        Speed from the front/rear delay (NaN when not available), m/s.
    delay_coherence : float
        Band-averaged front/rear coherence of that delay estimate (NaN when not available).
    band_note : str
        Empty when ``estimation.band_hz`` was fitted as configured; else how it was clipped
        to the journal boxes' sample rate (:func:`.band.usable_band`).
    speed_note : str
        Empty unless the speed used disagrees with the front/rear delay speed
        (:func:`.speed_estimation.speed_check_note`).
    """

    stamp_s: float
    speed_mps: float
    segments: int
    speed_source: str
    delay_speed_mps: float
    delay_coherence: float
    band_note: str = ""
    speed_note: str = ""

    @classmethod
    def of(cls, fit: FitResult, *, stamp_s: float, speed_mps: float, segments: int,
           speed_source: str, delay_speed_mps: float = math.nan,
           delay_coherence: float = math.nan, band_note: str = "") -> TrackEstimate:
        """The estimate of ``fit`` with its stamp, speed and provenance."""
        fields = {name: getattr(fit, name) for name in _fit_fields()}
        return cls(**fields, stamp_s=float(stamp_s), speed_mps=float(speed_mps),
                   segments=int(segments), speed_source=speed_source,
                   delay_speed_mps=float(delay_speed_mps),
                   delay_coherence=float(delay_coherence), band_note=band_note)

    def spatial_psd_function(self, omega_rad_m: NDArray[np.float64], *,
                             shape: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The ORE fit as a callable S_z(Omega), m^2/(rad/m).

        ``shape``: ``ore_shape(omega_rad_m, omega_c_rad_m, omega_r_rad_m)`` when the caller
        keeps it for its grid (the same values).
        """
        if shape is None:
            shape = ore_shape(np.asarray(omega_rad_m, dtype=float), self.omega_c_rad_m,
                              self.omega_r_rad_m)
        return self.a_v_m_rad * shape

    def measured_psd_function(self, omega_rad_m: NDArray[np.float64], *,
                              shape: NDArray[np.float64] | None = None,
                              log_omega: NDArray[np.float64] | None = None,
                              ) -> NDArray[np.float64]:
        """The measured S_z(Omega) (log-log interpolation on the grid), the ORE fit outside
        the measured range, m^2/(rad/m).

        ``shape`` (see :meth:`spatial_psd_function`) and ``log_omega`` (``log(omega_rad_m)``):
        what a caller evaluating many estimates on one grid keeps (the same values).
        """
        om = np.asarray(omega_rad_m, dtype=float)
        out = self.spatial_psd_function(om, shape=shape)  # a new array
        if self.omega_rad_m.size < 2:
            return out
        inside = (om >= self.omega_rad_m[0]) & (om <= self.omega_rad_m[-1]) & (om > 0)
        if inside.any():
            log_in = np.log(om[inside]) if log_omega is None else log_omega[inside]
            out[inside] = np.exp(np.interp(log_in, np.log(self.omega_rad_m),
                                           np.log(self.spatial_psd)))
        return out


@lru_cache(maxsize=1)
def _fit_fields() -> tuple[str, ...]:
    """The field names of :class:`FitResult`."""
    return tuple(f.name for f in dataclasses.fields(FitResult))


@dataclass(frozen=True)
class NoEstimate:
    """Why a window has no estimate (the reason in words, for diagnostics and logs)."""

    reason: str


@dataclass(frozen=True, eq=False)
class KeptSegment:
    """A Welch segment kept by the estimator, with the speed it was measured at (for a
    segment in distance, ``in_distance``, its spectrum on equal distance steps and its
    distance-over-time mean speed)."""

    channel: str
    segment: WelchSegment
    speed_mps: float  # NaN when unknown
    in_distance: bool = False

    @property
    def start_s(self) -> float:
        return self.segment.start_s

    @property
    def end_s(self) -> float:
        return self.segment.end_s


def spatial_psd_of_segment(freq_hz: NDArray[np.float64], psd: NDArray[np.float64],
                           speed_mps: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(Omega, S_z)`` of one acceleration periodogram at speed ``speed_mps`` (f > 0 only)."""
    f = np.asarray(freq_hz, dtype=float)
    w = 2 * np.pi * f
    with np.errstate(divide="ignore", invalid="ignore"):
        s_z = np.asarray(psd, dtype=float) * speed_mps / (2 * np.pi) / w ** 4
    return w / speed_mps, s_z


@dataclass(frozen=True)
class SpatialPairs:
    """The in-band (segment, bin) pairs of usable segments in the spatial domain: per segment
    its Omega (rad/m) and S_z (m^2/(rad/m)) rows and what the dof of the fit needs."""

    omegas: list[NDArray[np.float64]]
    szs: list[NDArray[np.float64]]
    starts: list[float]
    keys: list[tuple[int, float]]
    nbins: list[int]
    chans: list[str]
    speeds: list[float]


def spatial_pairs(segments: Iterable[tuple[str, WelchSegment, float]],
                  band_hz: tuple[float, float]) -> SpatialPairs | None:
    """The :class:`SpatialPairs` of ``(channel, segment, speed_mps)`` triples inside
    ``band_hz`` (:func:`~.welch.band_mask`); None when no pair lies in the band."""
    pairs = SpatialPairs([], [], [], [], [], [], [])
    for channel, seg, v in segments:
        f = seg.freq_hz
        band = band_mask(f, seg.fs_hz, band_hz)
        nb = int(np.count_nonzero(band))
        if nb == 0:
            continue
        om, sz = spatial_psd_of_segment(f[band], seg.psd[band], v)
        pairs.omegas.append(om)
        pairs.szs.append(sz)
        pairs.starts.append(seg.start_s)
        pairs.keys.append((seg.nperseg, seg.fs_hz))
        pairs.nbins.append(nb)
        pairs.chans.append(channel)
        pairs.speeds.append(v)
    return pairs if pairs.omegas else None


def fit_a_v(segments: Iterable[tuple[str, WelchSegment, float]], band_hz: tuple[float, float],
            car_length_m: float, omega_c_rad_m: float, omega_r_rad_m: float,
            fit_shape: bool = False) -> FitResult | None:
    """Fit A_v (and the interval) to ``(channel, segment, speed_mps)`` triples.

    Returns None when no (segment, bin) pair lies in the band.
    """
    pairs = spatial_pairs(segments, band_hz)
    if pairs is None:
        return None
    omegas, szs = pairs.omegas, pairs.szs
    wc, wr = omega_c_rad_m, omega_r_rad_m
    if fit_shape:
        wc, wr = _fit_shape(omegas, szs, wc, wr)
    ratios = [sz / ore_shape(om, wc, wr) for om, sz in zip(omegas, szs, strict=True)]
    allr = np.concatenate(ratios)
    grid, grid_psd = grid_average(omegas, szs, wc, wr)
    return _fit_result(float(np.mean(allr)), allr.size, pairs.starts, pairs.chans,
                       pairs.speeds, pairs.keys, pairs.nbins, car_length_m, grid, grid_psd,
                       wc, wr)


def _fit_result(a_v: float, m: int, starts: list[float], chans: list[str], speeds: list[float],
                keys: list[tuple[int, float]], nbins: list[int], car_length_m: float,
                grid: NDArray[np.float64], grid_psd: NDArray[np.float64], wc: float,
                wr: float, grid_shape: NDArray[np.float64] | None = None) -> FitResult:
    """The end of every A_v fit: the effective dof and interval of ``a_v`` (the mean of ``m``
    ratios), and the residual of the grid PSD against the fitted ORE shape (``grid_shape``:
    ``ore_shape(grid, wc, wr)`` when the caller has it)."""
    rho_sum = _rho_sum(np.array(starts), chans, speeds, keys, nbins, car_length_m)
    dof = 2.0 * m * m / rho_sum
    ci = chi2_interval(a_v, dof)
    if grid_shape is None:
        grid_shape = ore_shape(grid, wc, wr)
    with np.errstate(divide="ignore", invalid="ignore"):
        resid = np.log10(grid_psd / (a_v * grid_shape))
    resid = resid[np.isfinite(resid)]
    fit_residual = float(np.sqrt((resid ** 2).mean())) if resid.size else math.nan
    return FitResult(a_v_m_rad=a_v, a_v_ci95=ci, dof=dof, pairs=m, fit_residual=fit_residual,
                     omega_rad_m=grid, spatial_psd=grid_psd, omega_c_rad_m=wc,
                     omega_r_rad_m=wr)


@lru_cache(maxsize=64)
def _self_correlation(n_bins: int) -> float:
    """:func:`hann_pair_correlation` of a segment with itself."""
    return float(hann_pair_correlation(np.zeros(1), n_bins)[0])


def _rho_sum(start_s: NDArray[np.float64], chans: list[str], speeds: list[float],
             keys: list[tuple[int, float]], nbins: list[int], car_length_m: float) -> float:
    """``sum_ij rho_ij`` of the (segment, bin) ratios (see the module docstring)."""
    # the rear box sees the same rail l / v later
    u = np.asarray(start_s, dtype=float) - np.array(
        [car_length_m / v if c == "rear" else 0.0 for c, v in zip(chans, speeds, strict=True)])
    rho_sum = 0.0
    geometries = [keys[0]] if keys.count(keys[0]) == len(keys) else sorted(set(keys))
    for key in geometries:
        sel = [i for i, k in enumerate(keys) if k == key] if len(geometries) > 1 else None
        first = 0 if sel is None else sel[0]
        nperseg, fs = key
        seg_len = nperseg / fs
        # bins in band are the same for one geometry; use their count
        nb = nbins[first]
        uu = np.sort(u if sel is None else u[sel])
        # only pairs less than one segment length apart are correlated (C(-D) = C(D), so
        # each off-diagonal pair counts twice); the pairs lie in a band of the sorted starts
        rho_sum += uu.size * _self_correlation(nb)
        n = uu.size
        idx = np.arange(n)
        reach = int((uu.searchsorted(uu + seg_len) - idx).max())
        if reach > 1:
            i = idx[:, None]
            j = i + idx[1:reach][None, :]
            inside = j < n
            d = (uu[np.minimum(j, n - 1)] - uu[i]) / seg_len
            d = d[inside & (d < 1.0)]
            # hann_pair_correlation(d, nb): 0 <= d < 1 here (sorted starts), so the table alone
            rho_sum += 2.0 * float(np.interp(d, _D_TABLE, _band_corr(nb), left=0.0,
                                             right=0.0).sum())
    return rho_sum


def chi2_interval(a_v: float, dof: float, level: float = 0.95) -> tuple[float, float]:
    """Interval of a mean of ``chi^2_dof / dof``-distributed estimates."""
    alpha = 1.0 - level
    lo = a_v * dof / chi2_quantile(1 - alpha / 2, dof)
    hi = a_v * dof / chi2_quantile(alpha / 2, dof)
    return (lo, hi)


def grid_average(omegas: list[NDArray[np.float64]], szs: list[NDArray[np.float64]],
                 omega_c_rad_m: float = OMEGA_C_RAD_M, omega_r_rad_m: float = OMEGA_R_RAD_M,
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Average segment spectra onto :data:`OMEGA_GRID_RAD_M` (covered cells only).

    Within a cell, the bins give ``sum S / sum g`` (``g`` the ORE shape), which times
    ``g(cell centre)`` is the cell's value: exact for an ORE-shaped spectrum however the bins
    fall in the cell, and a local average otherwise. Cells inside a segment's range without
    a bin get the log-log interpolation of ``S / g``. Cells are averaged over the segments
    that cover them.
    """
    ncell = OMEGA_GRID_RAD_M.size
    total = np.zeros(ncell)
    count = np.zeros(ncell)
    for om, sz in zip(omegas, szs, strict=True):
        terms = _grid_terms(om, sz, omega_c_rad_m, omega_r_rad_m)
        if terms is None:
            continue
        total += terms[0]
        count += terms[1]
    have = count > 0
    return OMEGA_GRID_RAD_M[have].copy(), total[have] / count[have]


@lru_cache(maxsize=16)
def _grid_shape(omega_c_rad_m: float, omega_r_rad_m: float) -> NDArray[np.float64]:
    """ORE shape on :data:`OMEGA_GRID_RAD_M` (read-only)."""
    g = ore_shape(OMEGA_GRID_RAD_M, omega_c_rad_m, omega_r_rad_m)
    g.setflags(write=False)
    return g


_LOG_GRID = np.log(OMEGA_GRID_RAD_M)


def _grid_terms(om: NDArray[np.float64], sz: NDArray[np.float64], omega_c_rad_m: float,
                omega_r_rad_m: float) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """One segment's contribution to :func:`grid_average`: ``(value, count)`` per cell.

    ``value`` is the segment's cell value (0 where it has none), ``count`` 1 where it has one;
    None when fewer than two bins are usable.
    """
    ncell = OMEGA_GRID_RAD_M.size
    ok = np.isfinite(sz) & (sz > 0) & (om > 0)
    om, sz = om[ok], sz[ok]
    if om.size < 2:
        return None
    g = ore_shape(om, omega_c_rad_m, omega_r_rad_m)
    cell = np.searchsorted(_EDGES, om) - 1
    inside = (cell >= 0) & (cell < ncell)
    s = np.bincount(cell[inside], weights=sz[inside], minlength=ncell)
    gs = np.bincount(cell[inside], weights=g[inside], minlength=ncell)
    ratio = np.full(ncell, np.nan)
    have = gs > 0
    ratio[have] = s[have] / gs[have]
    cover = (OMEGA_GRID_RAD_M >= om[0]) & (OMEGA_GRID_RAD_M <= om[-1]) & ~have
    if np.any(cover):
        ratio[cover] = np.exp(np.interp(_LOG_GRID[cover], np.log(om), np.log(sz / g)))
    good = np.isfinite(ratio)
    value = np.where(good, ratio * _grid_shape(omega_c_rad_m, omega_r_rad_m), 0.0)
    return value, good.astype(float)


@dataclass(frozen=True, eq=False)
class _SegmentTerms:
    """What one segment contributes to a fit at one speed, band and pair of corners."""

    key: tuple[float, float, float, float, float]  # speed, band low/high, corners
    n_bins: int
    ratio_sum: float
    grid_value: NDArray[np.float64] | None
    grid_count: NDArray[np.float64] | None


def _segment_terms(seg: WelchSegment, speed_mps: float, band_hz: tuple[float, float],
                   omega_c_rad_m: float, omega_r_rad_m: float) -> _SegmentTerms:
    lo, hi = band_hz
    key = (speed_mps, lo, hi, omega_c_rad_m, omega_r_rad_m)
    f = seg.freq_hz
    band = band_mask(f, seg.fs_hz, band_hz)
    nb = int(np.count_nonzero(band))
    if nb == 0:
        return _SegmentTerms(key, 0, 0.0, None, None)
    om, sz = spatial_psd_of_segment(f[band], seg.psd[band], speed_mps)
    ratio_sum = float(np.sum(sz / ore_shape(om, omega_c_rad_m, omega_r_rad_m)))
    grid = _grid_terms(om, sz, omega_c_rad_m, omega_r_rad_m)
    if grid is None:
        return _SegmentTerms(key, nb, ratio_sum, None, None)
    return _SegmentTerms(key, nb, ratio_sum, grid[0], grid[1])


def _batch_terms(segs: list[WelchSegment], speed_mps: float, band_hz: tuple[float, float],
                 omega_c_rad_m: float, omega_r_rad_m: float) -> list[_SegmentTerms]:
    """:func:`_segment_terms` of segments of one geometry at one speed, sharing the work that
    depends on the frequency grid only (same values)."""
    lo, hi = band_hz
    key = (speed_mps, lo, hi, omega_c_rad_m, omega_r_rad_m)
    f = segs[0].freq_hz
    band = band_mask(f, segs[0].fs_hz, band_hz)
    nb = int(np.count_nonzero(band))
    if nb == 0:
        return [_SegmentTerms(key, 0, 0.0, None, None) for _ in segs]
    om, sz_all = spatial_psd_of_segment(f[band], np.array([s.psd[band] for s in segs]),
                                        speed_mps)
    g = ore_shape(om, omega_c_rad_m, omega_r_rad_m)
    ratio_sums = np.sum(sz_all / g, axis=1)
    ncell = OMEGA_GRID_RAD_M.size
    cell = np.searchsorted(_EDGES, om) - 1
    inside = (cell >= 0) & (cell < ncell)
    gs = np.bincount(cell[inside], weights=g[inside], minlength=ncell)
    have = gs > 0
    cover = (OMEGA_GRID_RAD_M >= om[0]) & (OMEGA_GRID_RAD_M <= om[-1]) & ~have
    any_cover = bool(np.any(cover))
    log_om = np.log(om)
    g_grid = _grid_shape(omega_c_rad_m, omega_r_rad_m)
    # the segments whose every in-band value can be gridded (the others: one by one)
    if om.size >= 2 and bool(np.all(om > 0)):
        clean = np.all(np.isfinite(sz_all) & (sz_all > 0), axis=1).tolist()
    else:
        clean = [False] * len(segs)
    cell_in = cell[inside]
    sz_in = sz_all[:, inside]
    out = []
    for i, (seg, sz, ratio_sum) in enumerate(zip(segs, sz_all, ratio_sums.tolist(),
                                                 strict=True)):
        if not clean[i]:
            out.append(_segment_terms(seg, speed_mps, band_hz, omega_c_rad_m, omega_r_rad_m))
            continue
        s = np.bincount(cell_in, weights=sz_in[i], minlength=ncell)
        ratio = np.full(ncell, np.nan)
        ratio[have] = s[have] / gs[have]
        if any_cover:
            ratio[cover] = np.exp(np.interp(_LOG_GRID[cover], log_om, np.log(sz / g)))
        good = np.isfinite(ratio)
        out.append(_SegmentTerms(key, nb, float(ratio_sum),
                                 np.where(good, ratio * g_grid, 0.0), good.astype(float)))
    return out


class _FitCache:
    """Per-segment fit terms, computed once when a segment is first fitted.

    Keyed by the segment object (identity); an entry is recomputed when the segment's speed,
    the band or the corners change, and dropped by :meth:`retain`. ``values`` and ``counts``
    keep the window's grid rows stacked (:class:`~.window_rows.RowStack`).
    """

    def __init__(self) -> None:
        self._terms: dict[WelchSegment, _SegmentTerms] = {}
        self.values = RowStack()
        self.counts = RowStack()

    def collect(self, items: list[tuple[str, WelchSegment, float]], band_hz: tuple[float, float],
                omega_c_rad_m: float, omega_r_rad_m: float) -> list[_SegmentTerms]:
        """The terms of every item, computing those missing or out of date (segments sharing
        a speed and a geometry together: the case of one speed for the whole window, e.g.
        ``speed.source = fixed``)."""
        tail = (band_hz[0], band_hz[1], omega_c_rad_m, omega_r_rad_m)
        known = self._terms
        out = [known.get(seg) for _, seg, _ in items]
        groups: dict[tuple[float, int, float], list[WelchSegment]] = {}
        for (_, seg, v), t in zip(items, out, strict=True):
            if t is None or t.key[0] != v or t.key[1:] != tail:  # (t.key != (v, *tail))
                groups.setdefault((v, seg.nperseg, seg.fs_hz), []).append(seg)
        if not groups:
            return out  # type: ignore[return-value]  # all of them known
        for (v, _, _), segs in groups.items():
            if len(segs) < 2:
                known[segs[0]] = _segment_terms(segs[0], v, band_hz, omega_c_rad_m,
                                                omega_r_rad_m)
                continue
            for seg, terms in zip(segs, _batch_terms(segs, v, band_hz, omega_c_rad_m,
                                                     omega_r_rad_m), strict=True):
                known[seg] = terms
        return [known[seg] for _, seg, _ in items]

    def retain(self, segments: Iterable[WelchSegment]) -> None:
        """Forget every entry but those of ``segments``."""
        keep = set(segments)
        self._terms = {s: t for s, t in self._terms.items() if s in keep}

    def clear(self) -> None:
        self._terms = {}
        self.values.clear()
        self.counts.clear()

    def __len__(self) -> int:
        return len(self._terms)


def _fit_a_v_cached(items: list[tuple[str, WelchSegment, float]], band_hz: tuple[float, float],
                    car_length_m: float, omega_c_rad_m: float, omega_r_rad_m: float,
                    cache: _FitCache) -> FitResult | None:
    """:func:`fit_a_v` (fixed corners) from per-segment terms held in ``cache``.

    Per call only the cached per-segment sums are added and the dof pair sum is formed; the
    result equals :func:`fit_a_v` to rounding (sums taken in another order).
    """
    wc, wr = omega_c_rad_m, omega_r_rad_m
    used = [(item, t) for item, t in zip(items, cache.collect(items, band_hz, wc, wr),
                                         strict=True) if t.n_bins]
    if not used:
        return None
    ratio_total = 0.0
    for _, t in used:  # in this order (a plain loop: sum() of floats differs across versions)
        ratio_total += t.ratio_sum
    nbins = [t.n_bins for _, t in used]
    m = sum(nbins)
    starts = [seg.start_s for (_, seg, _), _ in used]
    keys = [(seg.nperseg, seg.fs_hz) for (_, seg, _), _ in used]
    chans = [channel for (channel, _, _), _ in used]
    speeds = [v for (_, _, v), _ in used]
    gridded = [t for _, t in used if t.grid_value is not None and t.grid_count is not None]
    if gridded:
        # np.sum(np.array([t.grid_value ...]), axis=0): the rows kept stacked (same sums)
        total = cache.values.rows(gridded, attrgetter("grid_value")).sum(axis=0)
        count = cache.counts.rows(gridded, attrgetter("grid_count")).sum(axis=0)
        have = count > 0
        grid, grid_psd = OMEGA_GRID_RAD_M[have].copy(), total[have] / count[have]
        # (the shape is elementwise: on the whole grid then selected, the same values)
        grid_shape = _grid_shape(wc, wr)[have]
    else:
        grid, grid_psd = np.empty(0), np.empty(0)
        grid_shape = np.empty(0)
    return _fit_result(ratio_total / m, m, starts, chans, speeds, keys, nbins, car_length_m,
                       grid, grid_psd, wc, wr, grid_shape)


def _fit_shape(omegas: list[NDArray[np.float64]], szs: list[NDArray[np.float64]],
               wc0: float, wr0: float) -> tuple[float, float]:
    """Least-squares fit of Omega_c, Omega_r (and a level) to the grid-averaged PSD, log10."""
    from scipy.optimize import least_squares  # type: ignore[import-untyped, unused-ignore]

    grid, psd = grid_average(omegas, szs, wc0, wr0)
    if grid.size < 4:
        return wc0, wr0
    y = np.log10(psd)

    om2 = grid * grid

    def resid(p: NDArray[np.float64]) -> NDArray[np.float64]:
        la, lwc, lwr = p
        wc2, wr2 = 10.0 ** (2 * lwc), 10.0 ** (2 * lwr)
        r: NDArray[np.float64] = y - (la + np.log10(wc2 / ((om2 + wr2) * (om2 + wc2))))
        return r

    a0 = float(np.mean(psd / ore_shape(grid, wc0, wr0)))
    res = least_squares(resid, x0=[math.log10(a0), math.log10(wc0), math.log10(wr0)],
                        bounds=([-20, -3, -4], [0, 2, 1]))
    wc, wr = 10 ** res.x[1], 10 ** res.x[2]
    if wr > wc:  # same shape up to the level, which the mean of ratios refits
        wc, wr = wr, wc
    if not wr < wc:
        return wc0, wr0
    return float(wc), float(wr)


class TrackEstimator:
    """Keeps the segments of the last window and fits A_v to them.

    Parameters
    ----------
    estimation : EstimationParams
        Window, band, minimum speed.
    track : TrackParams
        ORE corners Omega_c, Omega_r (the level is estimated).
    car_length_m : float
        Distance between the journal boxes, m (front/rear correlation in the dof).
    fit_shape : bool
        Also fit Omega_c and Omega_r (off by default).
    cache : bool
        Keep each segment's fit terms (in-band ratio sum, bin count, grid cells) from one
        output to the next, so an output only adds them up (default). False refits every
        segment from its periodogram at every output (:func:`fit_a_v`, the reference); the
        results agree to rounding. The shape fit always takes the reference path.
    distance_speed_change : float
        A segment added with its speed samples whose speed range over the segment exceeds
        this fraction of its mean speed is taken on equal distance steps
        (:func:`.distance.distance_segment`); default
        :data:`~.distance.DISTANCE_SPEED_CHANGE`; ``math.inf``: never (every segment in
        time).
    """

    def __init__(self, estimation: EstimationParams, track: TrackParams, car_length_m: float,
                 fit_shape: bool = False, cache: bool = True,
                 distance_speed_change: float = DISTANCE_SPEED_CHANGE) -> None:
        if not (isinstance(distance_speed_change, (int, float))
                and not isinstance(distance_speed_change, bool)
                and distance_speed_change >= 0):  # False for NaN
            raise ParameterError("distance_speed_change", distance_speed_change,
                                 "must be a number >= 0 (inf: never resample)")
        self.estimation = estimation
        self.track = track
        self.car_length_m = float(car_length_m)
        self.fit_shape = bool(fit_shape)
        self.cache = bool(cache)
        self.distance_speed_change = float(distance_speed_change)
        #: segments taken on equal distance steps, and those whose speed change called for
        #: it but could not be (speed not > 0 over the segment: kept in time)
        self.distance_counts: dict[str, int] = {"distance": 0, "kept_in_time": 0}
        self._fit_cache = _FitCache()
        self._kept: list[KeptSegment] = []
        self.drops: dict[str, dict[str, int]] = {c: {} for c in CHANNELS}
        # the last window and usable list, with what they were made from: the kept list (by
        # identity: it is only ever appended to or replaced) and its length, the stamp, the
        # settings read (an output asks for both more than once)
        self._window_memo: tuple[list[KeptSegment], int, float, float,
                                 list[KeptSegment]] | None = None
        self._usable_memo: tuple[list[KeptSegment], tuple[object, ...],
                                 list[tuple[str, WelchSegment, float]]] | None = None

    def configure(self, estimation: EstimationParams, track: TrackParams,
                  car_length_m: float) -> None:
        """New window/band/minimum speed/corners; the kept segments stay."""
        self.estimation = estimation
        self.track = track
        self.car_length_m = float(car_length_m)

    def clear(self) -> None:
        self._kept = []
        self._fit_cache.clear()

    @property
    def kept(self) -> tuple[KeptSegment, ...]:
        return tuple(self._kept)

    def add(self, channel: str, segment: WelchSegment, speed_mps: float,
            speed_samples: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            ) -> None:
        """Keep one finished segment; a known speed below the minimum is counted
        (``"low_speed"``) and the segment is not used while the minimum stays above it; one
        above :data:`~.params.MAX_SPEED_MPS` is counted (``"high_speed"``) and never used.

        ``speed_samples`` = ``(stamps_s, speeds_mps)``: the speed samples ``speed_mps`` was
        averaged from. When given, and the speed changes over the segment by more than
        :attr:`distance_speed_change` of its mean, the segment is kept on equal distance
        steps (:func:`.distance.distance_segment`) at its distance-over-time mean speed;
        otherwise it is kept as it came (the time periodogram at ``speed_mps``)."""
        if channel not in CHANNELS:
            raise ParameterError("channel", channel, f"must be one of {list(CHANNELS)}")
        reason = None
        if math.isfinite(speed_mps) and speed_mps < self.estimation.min_speed_mps:
            reason = "low_speed"
        elif speed_mps > MAX_SPEED_MPS:  # inf included
            reason = "high_speed"
        if reason is not None:
            counts = self.drops[channel]
            counts[reason] = counts.get(reason, 0) + 1
        in_distance = False
        if (speed_samples is not None and 0 < speed_mps <= MAX_SPEED_MPS
                and segment.samples is not None):
            ts, vs = speed_samples
            if ts.size and speed_range(segment.start_s, segment.end_s, ts,
                                       vs) > self.distance_speed_change:
                try:
                    segment, speed_mps = distance_segment(segment, ts, vs)
                    in_distance = True
                    self.distance_counts["distance"] += 1
                except DataError:
                    self.distance_counts["kept_in_time"] += 1
        self._kept.append(KeptSegment(channel, segment, float(speed_mps), in_distance))

    def _window_start(self, stamp_s: float) -> float:
        """Where the window ending at ``stamp_s`` begins (a segment starting 1e-9 s before
        it is in), s."""
        return stamp_s - self.estimation.window_s - 1e-9

    def evict(self, stamp_s: float) -> None:
        """Forget segments that start before ``stamp_s - window_s``."""
        t0 = self._window_start(stamp_s)
        kept = [k for k in self._kept if k.segment.start_s >= t0]
        if len(kept) != len(self._kept) or len(self._fit_cache) > len(kept):
            self._fit_cache.retain(k.segment for k in kept)
        self._kept = kept

    def window(self, stamp_s: float) -> list[KeptSegment]:
        """Segments inside the window ending at ``stamp_s``."""
        kept, window_s = self._kept, self.estimation.window_s
        memo = self._window_memo
        if (memo is not None and memo[0] is kept and memo[1] == len(kept)
                and memo[2] == stamp_s and memo[3] == window_s):
            return list(memo[4])
        t0 = self._window_start(stamp_s)
        win = [k for k in kept if k.segment.start_s >= t0 and k.segment.end_s <= stamp_s]
        self._window_memo = (kept, len(kept), stamp_s, window_s, win)
        return list(win)

    def usable(self, stamp_s: float,
               speed_override_mps: float | Mapping[WelchSegment, float] | None = None,
               ) -> list[tuple[str, WelchSegment, float]]:
        """``(channel, segment, speed)`` of the window's segments whose speed can be used:
        at least ``estimation.min_speed_mps`` (and > 0), at most :data:`~.params.MAX_SPEED_MPS`.
        ``speed_override_mps``: one speed for every segment, or a speed per segment (a
        segment missing from it has none).
        """
        kept, vmin = self._kept, self.estimation.min_speed_mps
        key: tuple[object, ...] = (len(kept), stamp_s, self.estimation.window_s, vmin,
                                   speed_override_mps)
        memo = self._usable_memo
        if memo is not None and memo[0] is kept and memo[1] == key:
            return list(memo[2])
        out = []
        for k in self.window(stamp_s):
            if speed_override_mps is None:
                v = k.speed_mps
            elif isinstance(speed_override_mps, Mapping):
                v = speed_override_mps.get(k.segment, math.nan)
            else:
                v = speed_override_mps
            if v >= vmin and 0 < v <= MAX_SPEED_MPS:  # False for NaN
                out.append((k.channel, k.segment, v))
        self._usable_memo = (kept, key, out)
        return list(out)

    def estimate(self, stamp_s: float, *,
                 speed_override_mps: float | Mapping[WelchSegment, float] | None = None,
                 speed_source: str = "topic", delay_speed_mps: float = math.nan,
                 delay_coherence: float = math.nan,
                 speed_mps: float | None = None) -> TrackEstimate | NoEstimate:
        """The estimate for the window ending at ``stamp_s``, or why there is none.

        ``speed_mps``: the speed the estimate reports (the comfort is predicted at); default
        the mean speed of the most recent segment.
        """
        items = self.usable(stamp_s, speed_override_mps)
        if len(items) < MIN_SEGMENTS:
            inwin = len(self.window(stamp_s))
            if inwin >= MIN_SEGMENTS:
                return NoEstimate(
                    f"only {len(items)} of {inwin} segments in the window have a usable "
                    f"speed (>= estimation.min_speed_mps={self.estimation.min_speed_mps:g}"
                    f" m/s, <= {MAX_SPEED_MPS:g} m/s)")
            return NoEstimate(f"too few segments in the window ({inwin} < {MIN_SEGMENTS})")
        usable = usable_band((float(self.estimation.band_hz[0]),
                              float(self.estimation.band_hz[1])),
                             min(seg.fs_hz for _, seg, _ in items))
        if usable.band_hz is None:
            return NoEstimate(usable.note)
        band = usable.band_hz
        wc, wr = float(self.track.omega_c_rad_m), float(self.track.omega_r_rad_m)
        if self.cache and not self.fit_shape:
            fit = _fit_a_v_cached(items, band, self.car_length_m, wc, wr, self._fit_cache)
        else:
            fit = fit_a_v(items, band, self.car_length_m, wc, wr, self.fit_shape)
        if fit is None:
            return NoEstimate(f"no spectral bin inside estimation.band_hz={list(band)}")
        if not (math.isfinite(fit.a_v_m_rad) and all(math.isfinite(c) for c in fit.a_v_ci95)):
            speeds = [v for _, _, v in items]
            return NoEstimate(f"the A_v fit is not finite (segment speeds {min(speeds):g} to "
                              f"{max(speeds):g} m/s put the band outside representable "
                              "spatial frequencies)")
        if speed_mps is None:
            last = max(items, key=lambda it: it[1].end_s)[1].end_s
            speed_mps = float(np.mean([v for _, s, v in items if s.end_s == last]))
        return TrackEstimate.of(fit, stamp_s=stamp_s, speed_mps=speed_mps,
                                segments=len(items), speed_source=speed_source,
                                delay_speed_mps=delay_speed_mps,
                                delay_coherence=delay_coherence, band_note=usable.note)
