"""Shape of the measured track spectrum: ORE (configured or free corners) and a piecewise power
law, fitted by the Whittle likelihood on log-spaced cells.

Cells
    Every kept (segment, bin) pair in the band gives ``S_z(Omega)`` (see
    :func:`~.estimator.spatial_psd_of_segment`). The pairs are binned on the cells of
    :data:`~.estimator.OMEGA_GRID_RAD_M` (24 per decade). A cell holds the number of pairs
    ``n_c``, their mean ratio ``R_c = mean(S_z / g)`` (``g`` the ORE shape with the configured
    corners, which takes the steep slope out of the cell average) and the geometric mean of
    their Omega, where the models are evaluated.

Fit
    For a Gaussian track each pair is ``m(Omega) chi^2_2 / 2`` for the true spectrum ``m``, so
    the negative log-likelihood (Whittle) of a model ``m(Omega; theta)`` is
    ``sum_c n_c (log r_c + R_c / r_c)``, ``r_c = m(Omega_c) / g(Omega_c)``. It is minimised by
    Fisher scoring (log link; convex for the linear-in-log forms). Unlike a least-squares fit
    of ``log S`` it has no log bias (``E log chi^2_2/2 = -0.577``), and for the ORE form with
    the configured corners its minimum is the mean of ratios, i.e. the A_v of
    :func:`~.estimator.fit_a_v`.

Forms
    ``"ore"``
        ``A_v g(Omega)`` with the configured corners (1 parameter).
    ``"ore_free"``
        ``A Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2))`` with ``A``, ``Omega_c``,
        ``Omega_r`` free (3 parameters).
    ``"power_law"``
        ``S = A_k Omega^-n_k`` between breakpoints, continuous: a linear spline of ``log S``
        against ``log Omega`` with knots equally spaced in ``log Omega`` over the measured
        range, ``knots_per_decade`` intervals per decade (:data:`KNOTS_PER_DECADE`, 6), fitted
        with a roughness penalty (a P-spline): the Whittle NLL plus
        ``lambda / 2 * sum (second difference of log S / h^2)^2 h`` (``h`` the knot spacing
        in ln Omega: the discrete ``lambda / 2 * integral (d^2 log S / d (ln Omega)^2)^2``),
        ``lambda`` = :data:`SMOOTHING` in units of the phi-scaled likelihood. A pure power law
        is not penalised; a change of slope costs in proportion to its square. The
        breakpoints of a published form (a few changes of slope of 1-2 in 1.5 decades) are
        followed without being placed, and the penalty keeps the fine knots from following
        the noise (the unpenalised spline with knots every 1/4 decade had two to four times
        the form error on published laws, with no smaller spread; ``docs/estimation.md``).

Correlated pairs
    The pairs are not independent (Hann bins, overlapping segments, the rear box repeating the
    front box's rail). With ``M`` pairs and ``nu`` effective degrees of freedom (as for A_v,
    :func:`~.estimator._rho_sum`), the information is that of ``nu / 2`` independent pairs:
    the Fisher information and the deviance are scaled by ``phi = nu / (2 M)``.

Which form fits best
    The smallest ``BIC = phi D + p log(nu / 2)`` (``D`` the gamma deviance
    ``2 sum n_c (R_c / r_c - 1 - log(R_c / r_c))``, ``p`` the parameter count; for the
    penalised power law its effective parameter count ``trace((I + P)^-1 I)``), a form other
    than ORE only when it beats ORE by more than :data:`BIC_MARGIN`: a richer form wins only
    when the data ask for it, so an ORE track keeps the one-parameter ORE fit (and its low
    noise). Each fit's ``residual`` is the rms over the cells of ``log10(R_c / r_c)``
    (as ``fit_residual``).

Covariance
    ``cov = (phi I + lambda P)^-1`` (``I`` the Fisher information, ``P`` the penalty): for the
    penalised fit the Bayesian covariance of a smoothing spline, which holds the smoothing
    bias as well as the noise (intervals built on it hold the truth at about the nominal rate
    across the function).

Outside the measured range
    :meth:`ShapeFits.outside_level` is the ORE level used where nothing was measured: the
    ORE fit's A_v when the best form is ORE; otherwise the level of the ORE shape (the
    configured corners) that meets the best fit at the low end of the measured range, so that
    the headline spectrum is continuous there (the ORE fit's level is off by as much as the
    ORE shape is off the measured spectrum, and the long-wave tail of the bounce and pitch
    resonances lies below the band's low edge).

ORE does not fit
    ``ore_misfit`` = count-weighted rms over the cells of ``log10(m_ore / m_best)``; the
    diagnostics WARN when the best form is not ``"ore"`` and ``ore_misfit`` exceeds
    :data:`ORE_MISFIT_WARN` (0.05, i.e. the ORE fit is about 12 % off the measured spectrum on
    average over the band, enough to move c_I by several percent).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError
from .estimator import OMEGA_GRID_RAD_M, _rho_sum, spatial_pairs, spatial_psd_of_segment
from .track_spectrum import ore_shape
from .welch import WelchSegment, band_mask

FORMS: tuple[str, ...] = ("ore", "ore_free", "power_law")
#: count-weighted rms of log10(ORE fit / best fit) above which the ORE shape does not fit
ORE_MISFIT_WARN = 0.05
#: a form other than ORE must lower the BIC by more than this to be chosen (very strong
#: evidence on the scale of Kass and Raftery: the scaled deviance of correlated pairs is only
#: approximately chi-square, and a false switch moves c_I by several percent)
BIC_MARGIN = 10.0
#: default intervals of the piecewise power law per decade of Omega
KNOTS_PER_DECADE = 6.0
#: default roughness penalty of the piecewise power law (lambda, see the module docstring)
SMOOTHING = 0.5

_EDGES_LOG = np.concatenate((
    [1.5 * math.log(OMEGA_GRID_RAD_M[0]) - 0.5 * math.log(OMEGA_GRID_RAD_M[1])],
    0.5 * (np.log(OMEGA_GRID_RAD_M[1:]) + np.log(OMEGA_GRID_RAD_M[:-1])),
    [1.5 * math.log(OMEGA_GRID_RAD_M[-1]) - 0.5 * math.log(OMEGA_GRID_RAD_M[-2])]))


@dataclass(frozen=True, eq=False)
class CellSpectrum:
    """The measured spatial spectrum binned on log-spaced cells.

    Attributes
    ----------
    omega_rad_m : ndarray
        Geometric mean Omega of each cell's pairs, rad/m.
    ratio : ndarray
        Mean ``S_z / g`` of each cell's pairs (``g`` the ORE shape with the reference corners),
        m rad.
    count : ndarray
        Pairs per cell.
    pairs : int
        All pairs (``count.sum()``).
    dof : float
        Effective degrees of freedom of all pairs together (``2 M^2 / sum rho``).
    omega_range_rad_m : (float, float)
        Smallest and largest Omega measured, rad/m.
    omega_c_rad_m, omega_r_rad_m : float
        Reference ORE corners of ``g``, rad/m.
    """

    omega_rad_m: NDArray[np.float64]
    ratio: NDArray[np.float64]
    count: NDArray[np.float64]
    pairs: int
    dof: float
    omega_range_rad_m: tuple[float, float]
    omega_c_rad_m: float
    omega_r_rad_m: float

    @property
    def phi(self) -> float:
        """Information fraction ``nu / (2 M)`` of the correlated pairs."""
        return min(1.0, self.dof / (2.0 * self.pairs))

    @cached_property
    def shape(self) -> NDArray[np.float64]:
        """Reference shape ``g`` at the cell centres, (rad/m)^-2."""
        return ore_shape(self.omega_rad_m, self.omega_c_rad_m, self.omega_r_rad_m)

    @cached_property
    def log_shape(self) -> NDArray[np.float64]:
        """``log g`` at the cell centres (each form's fit uses it)."""
        return np.log(self.shape)


def cells_from_pairs(omegas: Sequence[NDArray[np.float64]], szs: Sequence[NDArray[np.float64]],
                     dof: float, omega_c_rad_m: float, omega_r_rad_m: float,
                     ) -> CellSpectrum | None:
    """Bin ``(Omega, S_z)`` pairs (one array pair per segment) on the cells.

    Pairs with a non-finite or non-positive ``S_z`` or Omega are left out. Returns None when no
    pair is left.
    """
    if not (math.isfinite(dof) and dof > 0):
        raise ParameterError("dof", dof, "must be a finite number > 0")
    om = np.concatenate([np.asarray(o, dtype=float) for o in omegas]) if omegas else np.empty(0)
    sz = np.concatenate([np.asarray(s, dtype=float) for s in szs]) if szs else np.empty(0)
    good = np.isfinite(om) & np.isfinite(sz) & (om > 0) & (sz > 0)
    om, sz = om[good], sz[good]
    if om.size == 0:
        return None
    lom = np.log(om)
    cell = np.clip(np.searchsorted(_EDGES_LOG, lom) - 1, 0, OMEGA_GRID_RAD_M.size - 1)
    ncell = OMEGA_GRID_RAD_M.size
    n = np.bincount(cell, minlength=ncell).astype(float)
    r = np.bincount(cell, weights=sz / ore_shape(om, omega_c_rad_m, omega_r_rad_m),
                    minlength=ncell)
    lsum = np.bincount(cell, weights=lom, minlength=ncell)
    have = n > 0
    return CellSpectrum(
        omega_rad_m=np.exp(lsum[have] / n[have]), ratio=r[have] / n[have], count=n[have],
        pairs=int(om.size), dof=float(dof),
        omega_range_rad_m=(float(np.min(om)), float(np.max(om))),
        omega_c_rad_m=float(omega_c_rad_m), omega_r_rad_m=float(omega_r_rad_m))


def cells_from_segments(items: Iterable[tuple[str, WelchSegment, float]],
                        band_hz: tuple[float, float], car_length_m: float,
                        omega_c_rad_m: float, omega_r_rad_m: float) -> CellSpectrum | None:
    """:func:`cells_from_pairs` of ``(channel, segment, speed_mps)`` triples (the estimator's
    usable segments), with the effective dof of :func:`~.estimator.fit_a_v`."""
    pairs = spatial_pairs(items, band_hz)
    if pairs is None:
        return None
    m = sum(pairs.nbins)
    rho = _rho_sum(np.array(pairs.starts), pairs.chans, pairs.speeds, pairs.keys, pairs.nbins,
                   car_length_m)
    return cells_from_pairs(pairs.omegas, pairs.szs, 2.0 * m * m / rho, omega_c_rad_m,
                            omega_r_rad_m)


_Terms = tuple[NDArray[np.float64], float, float]


def _segment_cells(seg: WelchSegment, v: float, band_hz: tuple[float, float], wc: float,
                   wr: float) -> _Terms | None:
    """Per-cell pair count, ratio sum and log-Omega sum (rows) of one segment, and its Omega
    range (None: no pair)."""
    f = seg.freq_hz
    band = band_mask(f, seg.fs_hz, band_hz)
    if not np.any(band):
        return None
    om, sz = spatial_psd_of_segment(f[band], seg.psd[band], v)
    good = np.isfinite(om) & np.isfinite(sz) & (om > 0) & (sz > 0)
    om, sz = om[good], sz[good]
    if om.size == 0:
        return None
    lom = np.log(om)
    ncell = OMEGA_GRID_RAD_M.size
    cell = np.clip(np.searchsorted(_EDGES_LOG, lom) - 1, 0, ncell - 1)
    sums = np.stack((np.bincount(cell, minlength=ncell).astype(float),
                     np.bincount(cell, weights=sz / ore_shape(om, wc, wr), minlength=ncell),
                     np.bincount(cell, weights=lom, minlength=ncell)))
    return sums, float(np.min(om)), float(np.max(om))


def _batch_segment_cells(segs: Sequence[WelchSegment], v: float, band_hz: tuple[float, float],
                         wc: float, wr: float) -> list[_Terms | None]:
    """:func:`_segment_cells` of segments of one geometry at one speed (a fixed speed, the
    two segments of a front/rear pair at its delay speed), sharing what depends on the frequency
    grid only: the same values, each segment's ratio row binned as there."""
    f = segs[0].freq_hz
    band = band_mask(f, segs[0].fs_hz, band_hz)
    if not np.any(band):
        return [None] * len(segs)
    om, sz_all = spatial_psd_of_segment(f[band], np.array([s.psd[band] for s in segs]), v)
    if not (np.all(np.isfinite(om)) and np.all(om > 0)):
        return [_segment_cells(s, v, band_hz, wc, wr) for s in segs]
    lom = np.log(om)
    ncell = OMEGA_GRID_RAD_M.size
    cell = np.clip(np.searchsorted(_EDGES_LOG, lom) - 1, 0, ncell - 1)
    count = np.bincount(cell, minlength=ncell).astype(float)
    log_sum = np.bincount(cell, weights=lom, minlength=ncell)
    ratios = sz_all / ore_shape(om, wc, wr)
    clean = np.all(np.isfinite(sz_all) & (sz_all > 0), axis=1)
    lo, hi = float(np.min(om)), float(np.max(om))
    out: list[_Terms | None] = []
    for seg, ok, ratio in zip(segs, clean.tolist(), ratios, strict=True):
        if not ok:  # a bin to leave out: the segment's own pairs
            out.append(_segment_cells(seg, v, band_hz, wc, wr))
            continue
        out.append((np.stack((count, np.bincount(cell, weights=ratio, minlength=ncell),
                              log_sum)), lo, hi))
    return out


class CellCache:
    """Per-segment cell sums kept from one output to the next (recomputed when a segment's
    speed, the band or the corners change), and their totals, updated by the segments that
    joined and left the window: an output costs what changed. Same values as
    :func:`cells_from_pairs` of the same pairs, to rounding (the counts exactly)."""

    def __init__(self) -> None:
        self._terms: dict[WelchSegment, tuple[tuple[float, ...], _Terms | None]] = {}
        self._total: NDArray[np.float64] | None = None  # rows: count, ratio sum, log sum
        self._last: tuple[tuple[float, ...], CellSpectrum | None] | None = None

    def cells(self, items: Sequence[tuple[str, WelchSegment, float]],
              band_hz: tuple[float, float], omega_c_rad_m: float, omega_r_rad_m: float,
              dof: float) -> CellSpectrum | None:
        """The cells of ``(channel, segment, speed)`` items whose pairs have ``dof``
        effective degrees of freedom (the A_v fit's); forgets segments not in ``items``."""
        if not (math.isfinite(dof) and dof > 0):
            raise ParameterError("dof", dof, "must be a finite number > 0")
        tail = (float(band_hz[0]), float(band_hz[1]), float(omega_c_rad_m),
                float(omega_r_rad_m))
        old = self._terms
        # the segments to (re)compute, by speed and geometry, each group's shared work done
        # once
        groups: dict[tuple[float, int, float], list[WelchSegment]] = {}
        for _, seg, v in items:
            hit = old.get(seg)
            if hit is None or hit[0] != (float(v), *tail):
                groups.setdefault((float(v), seg.nperseg, seg.fs_hz), []).append(seg)
        made: dict[WelchSegment, _Terms | None] = {}
        for (v, _, _), segs in groups.items():
            band = (tail[0], tail[1])
            terms = (_batch_segment_cells(segs, v, band, tail[2], tail[3]) if len(segs) > 1
                     else [_segment_cells(segs[0], v, band, tail[2], tail[3])])
            made.update(zip(segs, terms, strict=True))
        fresh: dict[WelchSegment, tuple[tuple[float, ...], _Terms | None]] = {}
        added: list[_Terms] = []
        for _, seg, v in items:
            if seg not in made:
                fresh[seg] = old[seg]  # known, at this speed
                continue
            hit = ((float(v), *tail), made[seg])
            if seg in old and old[seg][1] is not None:
                fresh[seg] = hit
                self._total = None  # a kept segment changed: sum again
                continue
            if hit[1] is not None:
                added.append(hit[1])
            fresh[seg] = hit
        removed = [t for seg, (_, t) in old.items() if seg not in fresh and t is not None]
        self._terms = fresh
        same = (self._last is not None and self._total is not None and not added
                and not removed and len(fresh) == len(old) and self._last[0] == (*tail, dof))
        if same and self._last is not None:
            return self._last[1]  # the very same cells: callers may keep what they made
        present = [t for _, t in fresh.values() if t is not None]
        if self._total is None or len(removed) + len(added) >= len(present):
            total = np.zeros((3, OMEGA_GRID_RAD_M.size))
            for t in present:
                total += t[0]
        else:
            total = self._total.copy()
            for t in added:
                total += t[0]
            for t in removed:
                total -= t[0]
        self._total = total
        if not present:
            self._last = ((*tail, float(dof)), None)
            return None
        n, r, lsum = total
        have = n > 0.5
        lo = min(t[1] for t in present)
        hi = max(t[2] for t in present)
        out = CellSpectrum(
            omega_rad_m=np.exp(lsum[have] / n[have]), ratio=r[have] / n[have],
            count=np.round(n[have]), pairs=int(round(float(np.sum(n)))), dof=float(dof),
            omega_range_rad_m=(lo, hi), omega_c_rad_m=float(omega_c_rad_m),
            omega_r_rad_m=float(omega_r_rad_m))
        self._last = ((*tail, float(dof)), out)
        return out


# -- model forms ----------------------------------------------------------------------------
LogModel = Callable[[NDArray[np.float64], NDArray[np.float64]],
                    tuple[NDArray[np.float64], NDArray[np.float64]]]


def _ore_fixed_model(wc: float, wr: float) -> LogModel:
    def model(theta: NDArray[np.float64], om: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        om = np.asarray(om, dtype=float)
        om2 = om * om
        log_g = 2 * math.log(wc) - np.log(om2 + wr * wr) - np.log(om2 + wc * wc)
        return theta[0] + log_g, np.ones((om.size, 1))
    return model


def _ore_free_model(theta: NDArray[np.float64], om: NDArray[np.float64]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    la, lwc, lwr = theta
    wc2, wr2, om2 = math.exp(2 * lwc), math.exp(2 * lwr), om * om
    dr, dc = om2 + wr2, om2 + wc2
    log_m = la + 2 * lwc - np.log(dr) - np.log(dc)
    jac = np.empty((om.size, 3))
    jac[:, 0] = 1.0
    jac[:, 1] = 2 * om2 / dc
    jac[:, 2] = -2 * wr2 / dr
    return log_m, jac


def _hat_basis(x: NDArray[np.float64], knots: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear-spline (hat) basis at ``x`` on ``knots`` (linear continuation outside)."""
    k = knots.size
    out = np.zeros((x.size, k))
    i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, k - 2)
    t = (x - knots[i]) / (knots[i + 1] - knots[i])
    rows = np.arange(x.size)
    out[rows, i] = 1.0 - t
    out[rows, i + 1] = t
    return out


def _power_law_model(knots: NDArray[np.float64],
                     known: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
                     ) -> LogModel:
    last: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = [known] if known else []

    def model(theta: NDArray[np.float64], om: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # the fit evaluates the same cell array many times: keep its basis
        if last and last[0][0] is om:
            basis = last[0][1]
        else:
            basis = _hat_basis(np.log(om), knots)
            last[:] = [(om, basis)]
        return basis @ theta, basis
    return model


@dataclass(frozen=True, eq=False)
class ShapeFit:
    """One fitted form.

    Attributes
    ----------
    form : str
        ``"ore"``, ``"ore_free"`` or ``"power_law"``.
    theta : ndarray
        Parameters (log level and log corners, or log S at the knots).
    cov : ndarray
        Covariance of ``theta`` (inverse of the phi-scaled Fisher information).
    residual : float
        rms over the cells of ``log10(R_c / r_c)``.
    deviance : float
        Gamma deviance (unscaled).
    bic : float
        ``phi D + p log(nu / 2)``.
    parameters : float
        ``p``: the parameter count, or the effective one of a penalised fit
        (``trace((I + P)^-1 I)``).
    params : dict
        Readable parameters: ``a_v_m_rad`` (ore), ``a_m_rad``, ``omega_c_rad_m``,
        ``omega_r_rad_m`` (ore_free), ``breakpoints_rad_m`` and ``exponents`` (power_law,
        ``S ~ Omega^-n`` per piece).
    """

    form: str
    theta: NDArray[np.float64]
    cov: NDArray[np.float64]
    residual: float
    deviance: float
    bic: float
    params: dict[str, float | list[float]]
    parameters: float
    _model: LogModel

    def log_psd(self, omega_rad_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(log S(Omega), d log S / d theta)`` at ``omega_rad_m`` (> 0)."""
        om = np.atleast_1d(np.asarray(omega_rad_m, dtype=float))
        return self._model(self.theta, om)

    def psd(self, omega_rad_m: ArrayLike) -> NDArray[np.float64]:
        """The fitted S_z(Omega), m^2/(rad/m) (Omega > 0)."""
        return np.exp(self.log_psd(omega_rad_m)[0])


_EYES: dict[int, NDArray[np.float64]] = {}
#: a full Fisher step whose decrement is below this many stopping tolerances ends the fit
_SKIP_CONFIRM = 30.0


def _eye(p: int) -> NDArray[np.float64]:
    """The ``p x p`` identity (read-only, made once per size)."""
    eye = _EYES.get(p)
    if eye is None:
        eye = np.eye(p)
        eye.setflags(write=False)
        _EYES[p] = eye
    return eye


def _score_fit(cells: CellSpectrum, model: LogModel, theta0: NDArray[np.float64],
               bounds: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
               iterations: int = 50, penalty: NDArray[np.float64] | None = None,
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Fisher scoring of ``sum n (eta + R e^-eta) + theta^T P theta / 2``,
    ``eta = log m - log g`` (``P`` = ``penalty``, in units of the unscaled NLL; none when
    None); returns ``(theta, fisher information of the data (unscaled, without P), log m at
    theta)``.

    The model is evaluated once per trial point: an accepted trial point's ``log m``,
    Jacobian and ``R e^-eta`` are those of the next step."""
    om, n, ratio = cells.omega_rad_m, cells.count, cells.ratio
    log_g = cells.log_shape

    def at(theta: NDArray[np.float64]) -> tuple[float, NDArray[np.float64],
                                                NDArray[np.float64], NDArray[np.float64]]:
        log_m, jac = model(theta, om)
        eta = log_m - log_g
        u = ratio * np.exp(-eta)
        nll = float(n @ (eta + u))
        if penalty is not None:
            nll += 0.5 * float(theta @ penalty @ theta)
        return nll, log_m, jac, u

    theta = np.asarray(theta0, dtype=float).copy()
    cur, log_m, jac, u = at(theta)
    info = None
    for _ in range(iterations):
        grad = jac.T @ (n * (1.0 - u))
        info = (jac * n[:, None]).T @ jac
        total = info
        if penalty is not None:
            grad = grad + penalty @ theta
            total = info + penalty
        ridge = 1e-9 * total.trace() / theta.size + 1e-300
        step = np.linalg.solve(total + ridge * _eye(theta.size), grad)
        # Newton decrement: the NLL still to gain is about half of it (the NLL is a sum over
        # thousands of pairs; 1e-9 of it is far below the statistical resolution)
        decrement = float(grad @ step)
        tol = 1e-9 * (1.0 + abs(cur))
        if decrement < tol:
            break
        t = 1.0
        improved = False
        for _ in range(30):
            cand = theta - t * step
            if bounds is not None:
                cand = np.minimum(np.maximum(cand, bounds[0]), bounds[1])
            trial = at(cand)
            if trial[0] <= cur:
                improved = True
                break
            t *= 0.5
        if not improved:
            break
        change = float(np.max(np.abs(cand - theta)))
        theta = cand
        cur, log_m, jac, u = trial
        info = None
        # a full step from a decrement this small leaves one below ``tol`` (the scoring
        # steps shrink the decrement by a factor of 30 or more there): no step to confirm it
        if change < 1e-10 or (t == 1.0 and decrement < _SKIP_CONFIRM * tol):
            break
    if info is None:
        info = (jac * n[:, None]).T @ jac
    return theta, info, log_m


def _finish(cells: CellSpectrum, form: str, model: LogModel, theta: NDArray[np.float64],
            info: NDArray[np.float64], params: dict[str, float | list[float]],
            log_m: NDArray[np.float64] | None = None,
            penalty: NDArray[np.float64] | None = None) -> ShapeFit:
    """The fit at ``theta``; ``log_m``: the model's log m at the cells when known;
    ``penalty``: the roughness penalty it was fitted with (unscaled NLL units)."""
    if log_m is None:
        log_m = model(theta, cells.omega_rad_m)[0]
    log_r = log_m - cells.log_shape
    q = cells.ratio / np.exp(log_r)
    log_q = np.log(q)
    deviance = float(2.0 * (cells.count @ (q - 1.0 - log_q)))
    phi = cells.phi
    total = info if penalty is None else info + penalty
    if total.shape == (1, 1) and total[0, 0] > 0:
        cov = np.array([[1.0 / (phi * float(total[0, 0]))]])
    else:
        try:
            cov = np.linalg.inv(phi * total)
        except np.linalg.LinAlgError:
            cov = np.linalg.pinv(phi * total)
    # effective parameter count: trace((I + P)^-1 I) = trace(phi cov I)
    p = float(theta.size) if penalty is None else float(np.sum(cov * info.T) * phi)
    return ShapeFit(form=form, theta=theta, cov=np.asarray(cov, dtype=np.float64),
                    residual=float(math.sqrt(float(log_q @ log_q) / q.size)) / _LN10,
                    deviance=deviance,
                    bic=phi * deviance + p * math.log(max(cells.dof / 2.0, 2.0)),
                    params=params, parameters=p, _model=model)


def fit_ore(cells: CellSpectrum) -> ShapeFit:
    """ORE with the reference corners: A_v = count-weighted mean of the cell ratios (the mean
    of all pair ratios)."""
    a = float(np.sum(cells.count * cells.ratio) / np.sum(cells.count))
    model = _ore_fixed_model(cells.omega_c_rad_m, cells.omega_r_rad_m)
    theta = np.array([math.log(a)])
    info = np.array([[float(np.sum(cells.count))]])
    return _finish(cells, "ore", model, theta, info, {"a_v_m_rad": a})


def fit_ore_free(cells: CellSpectrum, start: ShapeFit | None = None) -> ShapeFit | None:
    """ORE with free level and corners; None with fewer than 4 cells. ``start``: a previous
    fit of this form to start from (the previous output's: one or two steps then)."""
    if cells.omega_rad_m.size < 4:
        return None
    wc0, wr0 = cells.omega_c_rad_m, cells.omega_r_rad_m
    a0 = float(np.sum(cells.count * cells.ratio) / np.sum(cells.count))
    theta0 = np.array([math.log(a0), math.log(wc0), math.log(wr0)])
    if start is not None and start.form == "ore_free":
        theta0 = start.theta.copy()
    bounds = (np.array([-80.0, math.log(1e-3), math.log(1e-5)]),
              np.array([20.0, math.log(1e2), math.log(1e1)]))
    theta, info, log_m = _score_fit(cells, _ore_free_model, theta0, bounds)
    if theta[2] > theta[1]:  # the form is symmetric in the corners up to the level
        la = theta[0] + 2 * (theta[2] - theta[1])
        theta = np.array([la, theta[2], theta[1]])
        _, info, log_m = _score_fit(cells, _ore_free_model, theta, bounds, iterations=0)
    params: dict[str, float | list[float]] = {
        "a_m_rad": float(math.exp(theta[0])), "omega_c_rad_m": float(math.exp(theta[1])),
        "omega_r_rad_m": float(math.exp(theta[2]))}
    return _finish(cells, "ore_free", _ore_free_model, theta, info, params, log_m)


def power_law_knots(omega_range_rad_m: tuple[float, float],
                    knots_per_decade: float = KNOTS_PER_DECADE) -> NDArray[np.float64]:
    """Knots (log Omega) of the piecewise power law over the measured range."""
    if not (math.isfinite(knots_per_decade) and knots_per_decade > 0):
        raise ParameterError("knots_per_decade", knots_per_decade, "must be > 0")
    lo, hi = (math.log(omega_range_rad_m[0]), math.log(omega_range_rad_m[1]))
    pieces = max(1, int(round((hi - lo) / math.log(10.0) * knots_per_decade)))
    return np.linspace(lo, hi, pieces + 1)


_LN10 = math.log(10.0)
_SECOND_DIFFERENCES: dict[int, NDArray[np.float64]] = {}


def _second_differences(k: int) -> NDArray[np.float64]:
    """``D^T D`` of the second differences of ``k`` knot values (read-only, once per k)."""
    dtd = _SECOND_DIFFERENCES.get(k)
    if dtd is None:
        d = np.zeros((k - 2, k))
        rows = np.arange(k - 2)
        d[rows, rows] = 1.0
        d[rows, rows + 1] = -2.0
        d[rows, rows + 2] = 1.0
        dtd = d.T @ d
        dtd.setflags(write=False)
        _SECOND_DIFFERENCES[k] = dtd
    return dtd


def roughness_penalty(knots: NDArray[np.float64], smoothing: float) -> NDArray[np.float64]:
    """``lambda D^T D / h^3`` (``D`` the second differences of the knot values, ``h`` the
    knot spacing in ln Omega): ``theta^T P theta / 2`` is the discrete
    ``lambda / 2 * integral (d^2 log S / d (ln Omega)^2)^2 d ln Omega`` (phi-scaled units)."""
    k = knots.size
    if k < 3 or smoothing == 0.0:
        return np.zeros((k, k))
    h = float(knots[1] - knots[0])
    return np.asarray(_second_differences(k) * (smoothing / h ** 3), dtype=np.float64)


def fit_power_law(cells: CellSpectrum, knots_per_decade: float = KNOTS_PER_DECADE,
                  start: ShapeFit | None = None, smoothing: float = SMOOTHING
                  ) -> ShapeFit | None:
    """Continuous piecewise power law (linear spline of log S in log Omega) with the
    roughness penalty ``smoothing`` (lambda >= 0; 0: none); None when there are fewer cells
    than twice its parameters (unpenalised) or than 4."""
    if not (math.isfinite(smoothing) and smoothing >= 0):
        raise ParameterError("smoothing", smoothing, "must be a finite number >= 0")
    knots = power_law_knots(cells.omega_range_rad_m, knots_per_decade)
    need = 2 * knots.size if smoothing == 0.0 else 4
    if knots[-1] <= knots[0] or cells.omega_rad_m.size < need:
        return None
    om = cells.omega_rad_m
    basis = _hat_basis(np.log(om), knots)
    model = _power_law_model(knots, (om, basis))
    # in units of the unscaled NLL (the likelihood is phi-scaled, the penalty is not)
    penalty = None if smoothing == 0.0 else roughness_penalty(knots, smoothing) / cells.phi
    if start is not None and start.form == "power_law":
        # the previous fit at the new knots (the measured range moves with the speed)
        theta0 = start.log_psd(np.exp(knots))[0]
    else:
        # start: (penalised) least squares of log S (+ Euler's gamma, the log bias), then
        # Fisher scoring
        y = np.log(cells.ratio * cells.shape)
        wb = basis * cells.count[:, None]
        lhs = wb.T @ basis
        if penalty is not None:
            lhs = lhs + penalty
        theta0 = np.asarray(np.linalg.lstsq(lhs, wb.T @ y, rcond=None)[0] + 0.5772156649,
                            dtype=np.float64)
    theta, info, log_m = _score_fit(cells, model, theta0, penalty=penalty)
    slopes = np.diff(theta) / np.diff(knots)
    params: dict[str, float | list[float]] = {
        "breakpoints_rad_m": [float(math.exp(k)) for k in knots],
        "exponents": [float(-s) for s in slopes]}
    return _finish(cells, "power_law", model, theta, info, params, log_m, penalty)


@dataclass(frozen=True, eq=False)
class ShapeFits:
    """All fitted forms of one window and the verdict.

    Attributes
    ----------
    fits : dict
        Form name -> :class:`ShapeFit` (a form is missing when the data cannot carry it).
    best : str
        The form with the smallest BIC.
    ore_misfit : float
        Count-weighted rms over the cells of ``log10(m_ore / m_best)`` (0 when best is ore).
    cells : CellSpectrum
        The data.
    """

    fits: dict[str, ShapeFit]
    best: str
    ore_misfit: float
    cells: CellSpectrum

    @property
    def best_fit(self) -> ShapeFit:
        return self.fits[self.best]

    def outside_level(self, a_v_m_rad: float, dof: float) -> tuple[float, float]:
        """``(A, nu)``: the ORE level (m rad) to use outside the measured range and the
        degrees of freedom of its estimate. When the best form is ORE, the ORE fit's
        ``(a_v_m_rad, dof)`` as given (the estimator's A_v and its dof); otherwise the level
        at which the ORE shape with the reference corners meets the best fit at the low end
        of the measured range, with ``nu = 2 / var(log S_best there)``."""
        if self.best == "ore":
            return float(a_v_m_rad), float(dof)
        lo = self.cells.omega_range_rad_m[0]
        log_s, jac = self.best_fit.log_psd(lo)
        g = ore_shape(np.array([lo]), self.cells.omega_c_rad_m, self.cells.omega_r_rad_m)
        var = float(jac[0] @ self.best_fit.cov @ jac[0])
        nu = 2.0 / var if var > 0 and math.isfinite(var) else float(dof)
        return float(math.exp(float(log_s[0])) / float(g[0])), nu

    @property
    def ore_fits(self) -> bool:
        """False when the ORE shape with the configured corners does not fit (WARN)."""
        return self.best == "ore" or not self.ore_misfit > ORE_MISFIT_WARN

    def summary(self) -> dict[str, object]:
        """JSON-ready: ``best``, ``ore_misfit``, ``ore_fits`` and per form ``residual``,
        ``bic`` and its readable parameters."""
        return {"best": self.best, "ore_misfit": self.ore_misfit, "ore_fits": self.ore_fits,
                "forms": {name: {"residual": f.residual, "bic": f.bic,
                                 **{k: v for k, v in f.params.items() if not k.startswith("_")}}
                          for name, f in self.fits.items()}}


def fit_shapes(cells: CellSpectrum, knots_per_decade: float = KNOTS_PER_DECADE,
               start: ShapeFits | None = None, smoothing: float = SMOOTHING) -> ShapeFits:
    """Fit every form to ``cells`` and pick the best (see the module docstring); ``start``:
    the fits of the previous output, to start the iterations from (same optimum, fewer
    steps)."""
    prev = start.fits if start is not None else {}
    fits: dict[str, ShapeFit] = {"ore": fit_ore(cells)}
    free = fit_ore_free(cells, prev.get("ore_free"))
    if free is not None:
        fits["ore_free"] = free
    pl = fit_power_law(cells, knots_per_decade, prev.get("power_law"), smoothing)
    if pl is not None:
        fits["power_law"] = pl
    best = min(fits, key=lambda k: (fits[k].bic + (0.0 if k == "ore" else BIC_MARGIN),
                                    FORMS.index(k)))
    if best == "ore":
        misfit = 0.0
    else:
        om = cells.omega_rad_m
        d = np.log10(fits["ore"].psd(om) / fits[best].psd(om))
        misfit = float(np.sqrt(np.sum(cells.count * d * d) / np.sum(cells.count)))
    return ShapeFits(fits=fits, best=best, ore_misfit=misfit, cells=cells)
