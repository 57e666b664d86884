"""Comfort measured on the car body, and EN 12299's vertical N_MV measured and predicted.

Measured c_I
    The paper's index from a measured acceleration: ``c_I = 6 sqrt(sum |W_b(f)|^2 P(f) df)``
    over the bins ``0 < f <= f_max`` of the one-sided Welch density ``P`` of the car-body
    channel (:func:`measured_comfort_index`).

Measured N_MV (vertical part)
    ``6 a_ZP95``: the car-body acceleration goes through a digital W_b filter
    (:class:`WbFilter`, the analog W_b of :mod:`.weighting` by the bilinear transform, each
    second-order section prewarped at its own corner frequency); the rms of the weighted
    signal over consecutive 5 s blocks ending at the output stamp, over the last
    ``comfort.n_mv_window_s`` (or what is available), gives ``a_ZP95`` as the 95th percentile
    (``numpy.percentile``'s default, linear interpolation) of the block values
    (:class:`BlockRms`). EN 12299 does not cut the weighted signal at ``f_max``; nor does this.

Predicted N_MV
    For a Gaussian process of one-sided PSD ``G(f)`` the mean square of a block of length T,
    ``M = (1/T) int_0^T a^2 dt``, has mean ``E = int G df`` and variance
    ``V = (2 / T^2) int int R(t - s)^2 dt ds``. Writing the spectrum as lines ``s_i = G_i df_i``
    at ``f_i``: ``V = sum_ij s_i s_j [sinc^2((w_i - w_j) T / 2) + sinc^2((w_i + w_j) T / 2)]``
    (``sinc x = sin x / x``; for long blocks ``V -> (1/T) int G^2 df``), evaluated by FFT on a
    grid of ``1 / (32 T)``. ``M`` is a
    positive quadratic form of Gaussians; it is approximated (Satterthwaite, Welch) by
    ``E chi2_nu / nu`` with ``nu = 2 E^2 / V`` degrees of freedom, so the p-quantile of the
    block rms is ``sqrt(E chi2_nu(p) / nu)`` (:func:`block_rms_quantile`). With ``K``
    blocks the 95th percentile of the sample (linear interpolation between order
    statistics ``r = 0.95 (K - 1) + 1``, ``E[F(X_(r))] = r / (K + 1)``) is predicted at
    ``p = (0.95 (K - 1) + 1) / (K + 1)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .chi2 import chi2_quantile
from .errors import DataError, ParameterError
from .weighting import WB, WeightingCoefficients, wb

#: EN 12299 block length of the N_MV rms values, s
BLOCK_S = 5.0
#: EN 12299 percentile of the block rms values
PERCENTILE = 95.0
#: a block counts when it holds at least this fraction of its expected samples
MIN_BLOCK_FILL = 0.95


def measured_comfort_index(freq_hz: ArrayLike, psd: ArrayLike, f_max_hz: float) -> float:
    """c_I = 6 x rms of the W_b-weighted acceleration up to ``f_max_hz``, from a Welch PSD.

    Parameters
    ----------
    freq_hz : array_like, 1-D
        Uniform one-sided frequency grid starting at 0, Hz.
    psd : array_like, 1-D
        One-sided density of the acceleration on ``freq_hz``, (m/s^2)^2/Hz.
    f_max_hz : float
        Upper limit, Hz (bins ``0 < f <= f_max_hz`` are summed).

    Returns
    -------
    float
        c_I, m/s^2.
    """
    f = np.asarray(freq_hz, dtype=float)
    p = np.asarray(psd, dtype=float)
    if f.ndim != 1 or f.shape != p.shape or f.size < 2:
        raise DataError(f"freq_hz and psd must be 1-D of one length >= 2, got {f.shape} and "
                        f"{p.shape}")
    if not (math.isfinite(f_max_hz) and f_max_hz > 0):
        raise ParameterError("comfort.f_max_hz", f_max_hz, "must be > 0 Hz")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise DataError("psd holds negative or non-finite values")
    df = float(f[1] - f[0])
    sel = (f > 0) & (f <= f_max_hz * (1.0 + 1e-12))
    return 6.0 * math.sqrt(float(np.sum(np.abs(wb(f[sel])) ** 2 * p[sel])) * df)


# -- digital W_b ----------------------------------------------------------------------------
def _bilinear_section(b: Sequence[float], a: Sequence[float], prewarp_rad_s: float,
                      fs_hz: float) -> NDArray[np.float64]:
    """One analog section ``(b2 s^2 + b1 s + b0) / (a2 s^2 + a1 s + a0)`` as a digital
    biquad ``[b0, b1, b2, 1, a1, a2]`` (z^-1 powers), exact at ``prewarp_rad_s``."""
    c = prewarp_rad_s / math.tan(prewarp_rad_s / (2.0 * fs_hz))
    def z(p: Sequence[float]) -> NDArray[np.float64]:
        p2, p1, p0 = p
        return np.array([p2 * c * c + p1 * c + p0, 2.0 * (p0 - p2 * c * c),
                         p2 * c * c - p1 * c + p0])
    num, den = z(b), z(a)
    return np.concatenate([num / den[0], den / den[0]])


def weighting_sos(fs_hz: float, coeffs: WeightingCoefficients = WB) -> NDArray[np.float64]:
    """Second-order sections (``scipy.signal.sosfilt`` layout) of a digital weighting.

    Each analog section of :func:`.weighting.weighting_response` is mapped by the bilinear
    transform prewarped at its own corner (f1, f2, f4, and sqrt(f5 f6) for the step), so
    that the corners stay where they are; the gain K goes into the first section. At a
    sample rate of at most twice the band limit f2 (100 Hz for W_b) the band-limiting
    low-pass cannot be realised and is left out (the sampling limits the band instead; at
    30 Hz it weighs 0.995).

    Raises
    ------
    ParameterError
        If the sample rate is not above four times the highest other corner frequency.
    """
    fs_hz = float(fs_hz)
    top = max(coeffs.f1_hz, coeffs.f4_hz, coeffs.f6_hz or 0.0)
    if not (math.isfinite(fs_hz) and fs_hz > 4.0 * top):
        raise ParameterError("fs_hz", fs_hz, f"a digital weighting needs a sample rate above "
                             f"{4.0 * top:g} Hz")
    w1, w2, w3, w4 = (2.0 * math.pi * v for v in (coeffs.f1_hz, coeffs.f2_hz, coeffs.f3_hz,
                                                   coeffs.f4_hz))
    sections = [
        _bilinear_section((1.0, 0.0, 0.0), (1.0, w1 / coeffs.q1, w1 * w1), w1, fs_hz),
        _bilinear_section((0.0, 1.0 / w3, 1.0), (1.0 / (w4 * w4), 1.0 / (coeffs.q4 * w4), 1.0),
                          w4, fs_hz),
    ]
    if fs_hz > 2.0 * coeffs.f2_hz:
        sections.insert(1, _bilinear_section((0.0, 0.0, w2 * w2), (1.0, w2 / coeffs.q2, w2 * w2),
                                             w2, fs_hz))
    if coeffs.f5_hz is not None and coeffs.f6_hz is not None:
        w5, w6 = 2.0 * math.pi * coeffs.f5_hz, 2.0 * math.pi * coeffs.f6_hz
        assert coeffs.q5 is not None and coeffs.q6 is not None
        sections.append(_bilinear_section((1.0, w5 / coeffs.q5, w5 * w5),
                                          (1.0, w6 / coeffs.q6, w6 * w6),
                                          math.sqrt(w5 * w6), fs_hz))
    sos = np.array(sections)
    sos[0, :3] *= coeffs.gain
    return sos


def sos_response(sos: NDArray[np.float64], freq_hz: ArrayLike, fs_hz: float
                 ) -> NDArray[np.complex128]:
    """Complex response of second-order sections at ``freq_hz`` (Hz)."""
    z1 = np.exp(-2j * np.pi * np.asarray(freq_hz, dtype=float) / fs_hz)
    h = np.ones_like(z1)
    for b0, b1, b2, _, a1, a2 in sos:
        h = h * (b0 + b1 * z1 + b2 * z1 * z1) / (1.0 + a1 * z1 + a2 * z1 * z1)
    return h


class WbFilter:
    """Streaming digital W_b filter of one channel (state kept between calls).

    The first sample sets the state to the filter's steady state for a constant input of
    that value (so gravity in the specific force starts no transient); :meth:`reset`
    restarts it (after a gap).

    Parameters
    ----------
    fs_hz : float
        Sample rate, Hz (> 64 Hz; at most 200 Hz leaves out W_b's 100 Hz band limit).
    """

    def __init__(self, fs_hz: float) -> None:
        self.fs_hz = float(fs_hz)
        self.sos = weighting_sos(self.fs_hz)
        self._zi: NDArray[np.float64] | None = None
        self._signal: Any = None

    def reset(self) -> None:
        """Forget the state: the next sample starts the filter afresh."""
        self._zi = None

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        """Weighted samples of ``x`` (1-D, m/s^2), continuing from the previous call."""
        x = np.asarray(x, dtype=float)
        if x.size == 0:
            return np.empty(0)
        if self._signal is None:
            import scipy.signal  # only with car-body channels

            self._signal = scipy.signal
        if self._zi is None:
            self._zi = self._signal.sosfilt_zi(self.sos) * x[0]
        y, self._zi = self._signal.sosfilt(self.sos, x, zi=self._zi)
        return np.asarray(y)


# -- 5 s block rms --------------------------------------------------------------------------
@dataclass(frozen=True)
class NmvMeasurement:
    """EN 12299 vertical N_MV from measured blocks.

    Attributes
    ----------
    n_mv : float
        ``6 a_ZP95``, m/s^2 (NaN without a complete block).
    a_zp95_mps2 : float
        95th percentile of the block rms values, m/s^2.
    blocks : int
        Number of complete 5 s blocks used.
    """

    n_mv: float
    a_zp95_mps2: float
    blocks: int


class BlockRms:
    """Squared weighted samples of one channel, kept for the N_MV window.

    Parameters
    ----------
    window_s : float
        ``comfort.n_mv_window_s``: blocks of the last ``window_s`` seconds count.
    block_s : float
        Block length, s (EN 12299: 5 s).
    """

    def __init__(self, window_s: float, block_s: float = BLOCK_S) -> None:
        if not (math.isfinite(window_s) and window_s >= block_s > 0):
            raise ParameterError("comfort.n_mv_window_s", window_s,
                                 f"must be at least the {block_s:g} s block")
        self.window_s = float(window_s)
        self.block_s = float(block_s)
        self._t = np.empty(0)
        self._y2 = np.empty(0)  # squared weighted samples
        self._chunks: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        self.dt_s: float | None = None

    def push(self, stamps_s: ArrayLike, weighted: ArrayLike) -> None:
        """Append weighted samples (stamps increasing, s; values m/s^2)."""
        t = np.asarray(stamps_s, dtype=float)
        y = np.asarray(weighted, dtype=float)
        if t.shape != y.shape or t.ndim != 1:
            raise DataError(f"stamps and samples must be 1-D of one length, got {t.shape} "
                            f"and {y.shape}")
        if t.size == 0:
            return
        if self.dt_s is None and (self._t.size + t.size) >= 2:
            both = np.concatenate([self._t, t])
            self.dt_s = float(np.median(np.diff(both[:65])))
            self._t, self._y2 = both, np.concatenate([self._y2, y * y])
            return
        # chunks are joined when the blocks are asked for (once per output), not per push
        self._chunks.append((t, y * y))

    def _join(self) -> None:
        if self._chunks:
            self._t = np.concatenate([self._t, *(c[0] for c in self._chunks)])
            self._y2 = np.concatenate([self._y2, *(c[1] for c in self._chunks)])
            self._chunks = []
        if self._t.size:
            keep_from = self._t[-1] - self.window_s - 2.0 * self.block_s
            cut = int(np.searchsorted(self._t, keep_from))
            if cut > 4096:
                self._t = self._t[cut:]
                self._y2 = self._y2[cut:]

    def block_rms(self, end_s: float) -> NDArray[np.float64]:
        """Rms of each complete block ``(end - k T, end - (k - 1) T]`` in the window, newest
        first; blocks missing more than 5 % of their samples (gaps, start) are left out.

        The sums are taken over the stored squares at each call (not from a running sum),
        so they do not depend on how the samples were chunked."""
        self._join()
        if self.dt_s is None or self._t.size < 2:
            return np.empty(0)
        n_blocks = int(math.floor(self.window_s / self.block_s + 1e-9))
        edges = end_s - self.block_s * np.arange(n_blocks + 1)
        idx = np.searchsorted(self._t, edges, side="right")  # samples with t <= edge
        counts = idx[:-1] - idx[1:]
        expected = self.block_s / self.dt_s
        first_ok = edges[1:] >= self._t[0] - 0.5 * self.dt_s
        ok = (counts >= MIN_BLOCK_FILL * expected) & first_ok
        sums = np.array([float(np.sum(self._y2[b:a])) for a, b in zip(idx[:-1][ok],
                                                                      idx[1:][ok],
                                                                      strict=True)])
        return np.sqrt(sums / counts[ok]) if sums.size else np.empty(0)

    def n_mv(self, end_s: float) -> NmvMeasurement:
        """EN 12299 vertical ``6 a_ZP95`` from the blocks ending at ``end_s``."""
        rms = self.block_rms(end_s)
        if rms.size == 0:
            return NmvMeasurement(math.nan, math.nan, 0)
        a95 = float(np.percentile(rms, PERCENTILE))
        return NmvMeasurement(6.0 * a95, a95, int(rms.size))


# -- predicted ------------------------------------------------------------------------------
@dataclass(frozen=True)
class BlockMeanSquare:
    """Distribution of the mean square of a block of a Gaussian process (Satterthwaite).

    Attributes
    ----------
    mean : float
        ``E[M] = int G df``, (m/s^2)^2.
    variance : float
        ``Var[M]`` for the block length, (m/s^2)^4.
    dof : float
        ``nu = 2 E^2 / V``.
    """

    mean: float
    variance: float
    dof: float

    def rms_quantile(self, p: float) -> float:
        """p-quantile of the block rms, m/s^2."""
        if self.mean <= 0.0:
            return 0.0
        return math.sqrt(self.mean * chi2_quantile(p, self.dof) / self.dof)


def block_mean_square(freq_hz: ArrayLike, weights_hz: ArrayLike, psd: ArrayLike,
                      block_s: float = BLOCK_S) -> BlockMeanSquare:
    """Moments of the block mean square of a process with one-sided PSD ``psd``.

    Parameters
    ----------
    freq_hz : array_like, 1-D
        Frequencies, Hz (need not be uniform).
    weights_hz : array_like, 1-D
        Quadrature weights of the grid, Hz (``int G df ~ sum weights * G``).
    psd : array_like, 1-D
        One-sided PSD of the (weighted) acceleration, (m/s^2)^2/Hz.
    block_s : float
        Block length T, s.
    """
    f = np.asarray(freq_hz, dtype=float)
    w = np.asarray(weights_hz, dtype=float)
    g = np.asarray(psd, dtype=float)
    if not (f.ndim == 1 and f.shape == w.shape == g.shape and f.size > 0):
        raise DataError(f"freq_hz, weights_hz and psd must be 1-D of one length, got "
                        f"{f.shape}, {w.shape}, {g.shape}")
    if not (np.all(np.isfinite(g)) and np.all(g >= 0)):
        raise DataError("psd holds negative or non-finite values")
    if not (math.isfinite(block_s) and block_s > 0):
        raise ParameterError("block_s", block_s, "must be > 0 s")
    lines = w * g
    mean = float(np.sum(lines))
    if mean <= 0.0:
        return BlockMeanSquare(0.0, 0.0, math.inf)
    variance = _quadratic_form(f, lines, float(block_s))
    return BlockMeanSquare(mean, variance, 2.0 * mean * mean / variance)


#: grid step of the variance's quadrature, in units of 1 / block_s
_STEP_PER_LOBE = 1.0 / 32.0


def _quadratic_form(f: NDArray[np.float64], lines: NDArray[np.float64], block_s: float
                    ) -> float:
    """``sum_ij s_i s_j [k(f_i - f_j) + k(f_i + f_j)]``, ``k(d) = sinc^2(d T)``.

    The lines are split linearly onto a uniform grid ``n h`` (``h = 1 / (32 T)``); there
    ``f_i - f_j`` and ``f_i + f_j`` are multiples of ``h`` and both sums are correlations
    of the gridded lines, done by FFT: ``O(N log N)`` instead of a dense N x N kernel.
    """
    h = _STEP_PER_LOBE / block_s
    pos = f / h
    lo = np.floor(pos).astype(np.int64)
    frac = pos - lo
    n = int(lo.max()) + 2
    grid = (np.bincount(lo, weights=lines * (1.0 - frac), minlength=n)
            + np.bincount(lo + 1, weights=lines * frac, minlength=n))
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    spec = np.fft.rfft(grid, nfft)
    corr = np.fft.irfft(spec * np.conj(spec), nfft)  # lag m at index m (and nfft - m)
    conv = np.fft.irfft(spec * spec, nfft)            # sum index n at index n
    kern = np.sinc(np.arange(2 * n - 1) * h * block_s) ** 2
    diff = float(corr[0] * kern[0]) + 2.0 * float(np.dot(corr[1:n], kern[1:n]))
    total = float(np.dot(conv[:2 * n - 1], kern))
    return max(diff + total, 0.0)


def sample_percentile_level(n_blocks: int, percentile: float = PERCENTILE) -> float:
    """Probability level whose quantile the sample percentile of ``n_blocks`` values
    estimates: ``(q (K - 1) + 1) / (K + 1)`` for ``q = percentile / 100``; the percentile
    itself for ``n_blocks`` = 0 (an unlimited number of blocks)."""
    q = percentile / 100.0
    if n_blocks <= 0:
        return q
    return (q * (n_blocks - 1) + 1.0) / (n_blocks + 1)


def predicted_n_mv(freq_hz: ArrayLike, weights_hz: ArrayLike, weighted_psd: ArrayLike,
                   n_blocks: int = 0, block_s: float = BLOCK_S) -> float:
    """Predicted EN 12299 vertical ``6 a_ZP95`` from a weighted acceleration PSD.

    ``n_blocks`` > 0 predicts the percentile of that many blocks (what a measurement over
    ``n_blocks`` blocks estimates); 0 gives the distribution's own 95th percentile.
    """
    dist = block_mean_square(freq_hz, weights_hz, weighted_psd, block_s)
    return 6.0 * dist.rms_quantile(sample_percentile_level(n_blocks))
