"""Identification of the car from car-body and journal-box accelerations.

Measured frequency responses
    Per segment (Hann window, mean removed) the front journal box ``X`` and each car-body
    channel ``Y`` are transformed; the sums ``S_xx = sum |X|^2``, ``S_xy = sum conj(X) Y``,
    ``S_yy = sum |Y|^2`` give the H1 estimate ``H1 = S_xy / S_xx`` and the coherence
    ``g2 = |S_xy|^2 / (S_xx S_yy)`` (:class:`CrossSpectra`). Acceleration over acceleration
    is displacement over displacement: the body responds to the front input and to the rear
    one, which is the front one ``l / v`` later, so ``H1`` estimates the paper's
    ``H2(x, f, v) = G0(x, f) + exp(-i 2 pi f l / v) Gl(x, f)`` -- one input, not two.
    Segments keep their own mean speed: the expected ``S_xy`` is
    ``sum_seg S_xx,seg (G0 + e_seg Gl)``, so a changing speed is fitted as what it is.
    Segments are long (:data:`SEGMENT_S`), and the model is smeared by the Hann window's
    spectral window ``|W(d)|^2`` (sampled at 1/4 bin over +-3 bins, weighted by the
    measured input spectrum), so that resonances narrower than a bin are not biased.

Fit
    ``theta = log(f3, eta, f_b, xi_b)`` (car mass and length known) by Levenberg-Marquardt
    on the complex residuals ``H1 - H1_model``, each weighted by the coherence-based
    standard error of H1, ``sigma^2 = (1 - g2) |H1|^2 / (2 n_d g2)`` per real and
    imaginary part (Bendat and Piersol). The covariance is the Gauss-Newton one,
    ``(J^T J)^-1``, widened by the sandwich for the correlation of neighbouring bins (the
    Hann window: 4/9 between adjacent bins, 1/36 two apart) and by the reduced chi-square
    when it exceeds 1; 95 % intervals are ``exp(theta +- 1.96 sigma)``.

What is identifiable from what
    * ``f_b``, ``xi_b``: from the bounce and pitch resonances (``f_b`` and about
      ``sqrt(3) f_b``) at any position; not when ``f_b`` lies below the fit band, nor at a
      speed that filters both (bounce needs ``f_b`` away from ``(n + 1/2) v / l``, pitch
      ``sqrt(3) f_b`` away from ``n v / l``). Pitch is invisible at mid-car, bounce is not.
    * ``f3``, ``eta``: from the first bending resonance, seen only where its mode shape
      ``W3(x)`` is not small (it vanishes at x = 0.224 l and 0.776 l and is largest at
      mid-car and the ends), excited only when ``f3`` is away from ``(n + 1/2) v / l``
      (the symmetric track input ``1 + exp(-i w l / v)`` vanishes there), and not for a
      rigid car.
    From positions at the nodes of ``W3`` ``f3`` can still come from the higher bending
    modes (their frequencies are fixed multiples of ``f3``: 2.76 f3, 5.40 f3, ...), so the
    fit is always made and the data decide: a parameter whose 95 % interval is wider than
    a factor ``1 +`` :data:`MAX_RELATIVE_HALF_WIDTH` around it is reported as NaN, with the
    likely cause among the above (judged at the identified car). A rigid car and missing
    channels hold the parameters concerned at their configured values (NaN, with the
    reason). The interval adds :data:`SYSTEMATIC_SD` to the random error.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

from .errors import DataError, ParameterError
from .model import TransferModel
from .modes import mode_shapes
from .params import PARAMETERS, Settings
from .welch import hann

#: the identified parameters, by contract name
IDENTIFIED: tuple[str, ...] = ("structure.first_bending_frequency_hz",
                               "structure.loss_factor", "suspension.bounce_frequency_hz",
                               "suspension.damping_ratio")
#: the fit's box: the log of each identified parameter's range (``PARAMETERS``; a loss factor
#: of 0 as 1e-6), so that no step of the fit leaves what the settings accept
_LO = np.array([max(float(PARAMETERS[n].minimum or 0.0), 1e-6) for n in IDENTIFIED])
_HI = np.array([float(PARAMETERS[n].maximum or math.inf) for n in IDENTIFIED])
_LOG_LO, _LOG_HI = np.log(_LO), np.log(_HI)


def _values(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """The parameters of the fit's log parameters ``theta``, within their ranges (``exp`` of
    a bound's log can pass the bound by a rounding)."""
    return np.clip(np.exp(theta), _LO, _HI)
#: segment length of the cross-spectra, s (resolution 1/16 Hz)
SEGMENT_S = 16.0
#: overlap of the segments
OVERLAP = 0.5
#: lowest frequency fitted, Hz
F_LOW_HZ = 0.5
#: a parameter whose 95 % interval [lo, hi] has hi / lo above (1 + this)^2 is reported NaN
MAX_RELATIVE_HALF_WIDTH = 0.5
#: |W3(x)| / max |W3| below this at every position: the first bending mode is not seen
MIN_MODE_VISIBILITY = 0.25
#: |1 +- exp(-i w l / v)| / 2 below this: the track input of that symmetry is filtered
MIN_EXCITATION = 0.15
#: segments needed before a fit
MIN_SEGMENTS = 4
_OFFSETS_PER_BIN = 4
_KERNEL_BINS = 3
_RHO_ADJACENT = 4.0 / 9.0
_RHO_SECOND = 1.0 / 36.0
#: variance factor of averaged Hann periodograms at 50 % overlap (1 + 2 rho(0.5)^2)
_OVERLAP_VARIANCE = 1.0 + 2.0 * (1.0 / 6.0) ** 2
_Z95 = 1.959963984540054
_JACOBIAN_STEP = 1e-4
#: standard deviation (log scale) added to the random one for what the coherence does not
#: see: the segment-mean speed of a changing speed, the smeared model, noise on the front
#: box, a recording made by other means than this model (f3, eta, f_b, xi_b). Fits of
#: synthetic recordings (test_identification) err by up to 0.2 % on the frequencies, 19 %
#: on eta and 1 % on xi_b (each inside its interval); the allowance is twice the
#: frequencies' worst error, a quarter of eta's and three times xi_b's.
SYSTEMATIC_SD = np.array([0.004, 0.05, 0.004, 0.03])


@dataclass(frozen=True)
class IdentifiedValue:
    """One identified parameter: value and 95 % interval (NaN with a reason when not
    identifiable)."""

    name: str
    value: float
    low: float
    high: float
    reason: str = ""


@dataclass(frozen=True)
class Identification:
    """Result of a fit.

    Attributes
    ----------
    values : tuple of IdentifiedValue
        In the order of :data:`IDENTIFIED`.
    segments : int
        Segments the cross-spectra hold.
    reduced_chi2 : float
        Weighted residual sum of squares per degree of freedom.
    iterations : int
        Levenberg-Marquardt iterations of this fit.
    converged : bool
        The last step changed no parameter by more than 1e-5 relative.
    theta : tuple of float
        The fitted log parameters (all four; held ones at their configured values), to
        warm-start the next fit.
    """

    values: tuple[IdentifiedValue, ...]
    segments: int
    reduced_chi2: float
    iterations: int
    converged: bool
    theta: tuple[float, ...] = field(default=())

    def as_dict(self) -> dict[str, IdentifiedValue]:
        return {v.name: v for v in self.values}

    def settings_values(self) -> dict[str, float]:
        """The identified values that are finite, by contract name (for
        ``car_body.use_identified``)."""
        return {v.name: v.value for v in self.values if math.isfinite(v.value)}


class CrossSpectra:
    """Running sums of the front-box / car-body cross-spectra, one segment at a time.

    Parameters
    ----------
    positions_m : sequence of float
        Car-body channel positions, m.
    fs_hz : float
        Sample rate of the segments, Hz.
    nperseg : int
        Samples per segment.
    length_m : float
        Car length l (delay of the rear input), m.
    f_max_hz : float
        Upper end of the fitted band, Hz (at most 40 % of the sample rate is used).
    """

    def __init__(self, positions_m: Sequence[float], fs_hz: float, nperseg: int,
                 length_m: float, f_max_hz: float) -> None:
        self.positions_m = tuple(float(x) for x in positions_m)
        if not self.positions_m:
            raise ParameterError("car_body.positions_m", [], "needs at least one position")
        self.fs_hz = float(fs_hz)
        self.nperseg = int(nperseg)
        if self.nperseg < 16 or not self.fs_hz > 0:
            raise ParameterError("nperseg", nperseg, "needs at least 16 samples and fs > 0")
        self.freq_hz = np.fft.rfftfreq(self.nperseg, 1.0 / self.fs_hz)
        self._win = hann(self.nperseg)
        nf, npos = self.freq_hz.size, len(self.positions_m)
        self.length_m = float(length_m)
        f = self.freq_hz
        df = float(f[1] - f[0])
        self.bins = np.flatnonzero((f >= F_LOW_HZ) & (f <= min(f_max_hz, 0.4 * self.fs_hz)))
        if self.bins.size < 8:
            raise ParameterError("nperseg", nperseg, f"leaves {self.bins.size} bins in the "
                                 "fitted band")
        self._offsets, self._weights = _spectral_window()
        self.offset_hz = f[self.bins][:, None] + self._offsets[None, :] * df
        # the offsets of all bins lie on one grid of step df / _OFFSETS_PER_BIN: fine_hz,
        # offset_hz[k, j] = fine_hz[gather[k, j]] (the model is evaluated there once)
        n_off = self.offset_hz.shape[1]
        self.fine_hz = np.maximum(self.offset_hz[0, 0] + (df / _OFFSETS_PER_BIN) * np.arange(
            (self.bins.size - 1) * _OFFSETS_PER_BIN + n_off), 1e-6)
        self.gather = (np.arange(self.bins.size) * _OFFSETS_PER_BIN)[:, None] + np.arange(n_off)
        self._delay_rad_m = 2.0 * np.pi * self.fine_hz * self.length_m
        # sum over segments of S_xx,seg at the offset frequencies, plain and times the
        # segment's delay factor exp(-i w l / v)
        self.kern_a = np.zeros(self.offset_hz.shape)
        self.kern_b: NDArray[np.complex128] = np.zeros(self.offset_hz.shape,
                                                       dtype=np.complex128)
        self.speeds_mps: list[float] = []
        self.sxy: NDArray[np.complex128] = np.zeros((npos, nf), dtype=np.complex128)
        self.syy = np.zeros((npos, nf))
        self.sxx = np.zeros(nf)

    @property
    def segments(self) -> int:
        return len(self.speeds_mps)

    def add_segment(self, front: ArrayLike, body: ArrayLike, speed_mps: float) -> None:
        """Add one segment: front journal box (n,), car-body channels (n_positions, n), m/s^2,
        and the segment's mean speed, m/s."""
        x = np.asarray(front, dtype=float)
        y = np.atleast_2d(np.asarray(body, dtype=float))
        if x.shape != (self.nperseg,) or y.shape != (len(self.positions_m), self.nperseg):
            raise DataError(f"segment shapes {x.shape} and {y.shape} do not match "
                            f"({self.nperseg},) and ({len(self.positions_m)}, {self.nperseg})")
        if not (math.isfinite(speed_mps) and speed_mps > 0):
            raise DataError(f"segment speed {speed_mps!r} m/s is not a positive number")
        fx = np.fft.rfft((x - x.mean()) * self._win)
        fy = np.fft.rfft((y - y.mean(axis=1, keepdims=True)) * self._win, axis=1)
        pxx = fx.real ** 2 + fx.imag ** 2
        self.sxx += pxx
        self.sxy += np.conj(fx)[None, :] * fy
        self.syy += fy.real ** 2 + fy.imag ** 2
        # S_xx at the offset frequencies: interpolated on the fine grid (a quarter of the
        # points of offset_hz), then gathered
        s_fine = np.interp(self.fine_hz, self.freq_hz, pxx)
        delayed = s_fine * np.exp(-1j * (self._delay_rad_m / speed_mps))
        self.kern_a += s_fine[self.gather]
        self.kern_b += delayed[self.gather]
        self.speeds_mps.append(float(speed_mps))

    def h1(self) -> NDArray[np.complex128]:
        """H1 = S_xy / S_xx, (n_positions, n_freq)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            out: NDArray[np.complex128] = self.sxy / self.sxx[None, :]
        return out

    def coherence(self) -> NDArray[np.float64]:
        """|S_xy|^2 / (S_xx S_yy), (n_positions, n_freq)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.abs(self.sxy) ** 2 / (self.sxx[None, :] * self.syy)


def segment_samples(fs_hz: float, segment_s: float = SEGMENT_S) -> int:
    """Samples per cross-spectrum segment: the even length nearest ``segment_s * fs_hz``
    whose prime factors are all at most 11, so that its FFT is fast.

    A sample rate estimated from stamps is not exact (stamps of ~1.7e9 s in float64 are
    quantised to 0.24 us, which puts a 1 kHz rate off by up to 1e-4), and 16 s at such a
    rate gives lengths like 16 001 (a prime) or 15 997 (17 x 941), whose FFT is several
    times slower than that of 16 000. The segment is then a few samples shorter or longer
    than ``segment_s``: by 1.3 % at most from 1 000 samples up, 2.5 % below (none at the
    usual rates: 16 s at 100, 200, 250, 500, 1 000 or 2 000 Hz are such lengths)."""
    if not (math.isfinite(fs_hz) and fs_hz > 0 and math.isfinite(segment_s)
            and segment_s > 0):
        raise ParameterError("fs_hz", fs_hz, f"and segment_s {segment_s!r} must be positive")
    n = max(16, int(round(segment_s * fs_hz)))
    for d in range(n):
        for m in (n - d, n + d):
            if m >= 16 and m % 2 == 0 and _smooth(m):
                return m
    return n  # pragma: no cover - 2^k lies within a factor 2


def _smooth(n: int) -> bool:
    for p in (2, 3, 5, 7, 11):
        while n % p == 0:
            n //= p
    return n == 1


def segments_from_arrays(front: ArrayLike, body: ArrayLike, speed_mps: ArrayLike,
                         fs_hz: float, positions_m: Sequence[float], length_m: float,
                         f_max_hz: float, segment_s: float = SEGMENT_S,
                         overlap: float = OVERLAP) -> CrossSpectra:
    """:class:`CrossSpectra` of gap-free arrays sampled together (speed per sample)."""
    x = np.asarray(front, dtype=float)
    y = np.atleast_2d(np.asarray(body, dtype=float))
    v = np.asarray(speed_mps, dtype=float)
    nper = segment_samples(fs_hz, segment_s)
    hop = max(1, int(round(nper * (1.0 - overlap))))
    cs = CrossSpectra(positions_m, fs_hz, nper, length_m, f_max_hz)
    for start in range(0, x.size - nper + 1, hop):
        sl = slice(start, start + nper)
        cs.add_segment(x[sl], y[:, sl], float(np.mean(v[sl])))
    return cs


def _spectral_window() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Offsets (bins) and normalised weights of the Hann window's |W|^2."""
    j = np.arange(-_KERNEL_BINS * _OFFSETS_PER_BIN, _KERNEL_BINS * _OFFSETS_PER_BIN + 1)
    d = j / _OFFSETS_PER_BIN
    w = (0.5 * np.sinc(d) + 0.25 * np.sinc(d - 1.0) + 0.25 * np.sinc(d + 1.0)) ** 2
    return d, w / w.sum()


@dataclass(frozen=True, eq=False)
class _Problem:
    """Everything of a fit that does not depend on the parameters."""

    settings: Settings
    model: TransferModel              # the configured car, retuned per evaluation
    positions_m: tuple[float, ...]
    bins: NDArray[np.intp]            # fitted bins
    fine_hz: NDArray[np.float64]      # common fine grid
    gather: NDArray[np.intp]          # (n_bins, n_offsets) indices into fine_hz
    kern_a: NDArray[np.float64]       # (n_bins, n_offsets) K_j S_xx(f_kj) / S_xx(f_k)
    kern_b: NDArray[np.complex128]    # same times the segments' delay mixture
    h1: NDArray[np.complex128]        # (n_pos, n_bins)
    sigma: NDArray[np.float64]        # (n_pos, n_bins) per real / imaginary part


def _build_problem(cs: CrossSpectra, settings: Settings) -> _Problem:
    if not math.isclose(settings.car.length_m, cs.length_m, rel_tol=1e-12):
        raise ParameterError("car.length_m", settings.car.length_m,
                             f"differs from the cross-spectra's {cs.length_m:g} m")
    bins = cs.bins
    norm = cs.sxx[bins][:, None]
    kern_a = cs._weights[None, :] * cs.kern_a / norm
    kern_b = cs._weights[None, :] * cs.kern_b / norm
    with np.errstate(invalid="ignore", divide="ignore"):
        sxy = cs.sxy[:, bins]
        h1 = sxy / cs.sxx[bins][None, :]
        g2 = np.clip(np.abs(sxy) ** 2 / (cs.sxx[bins][None, :] * cs.syy[:, bins]), 1e-6,
                     0.9999)
    n_d = cs.segments / _OVERLAP_VARIANCE
    sigma = np.sqrt((1.0 - g2) / (2.0 * n_d * g2)) * np.abs(h1)
    sigma = np.maximum(sigma, 1e-12)
    model = TransferModel(settings.car, settings.suspension, settings.structure,
                          cs.positions_m, settings.comfort.f_max_hz)
    return _Problem(settings, model, cs.positions_m, bins, cs.fine_hz, cs.gather, kern_a,
                    kern_b, h1, sigma)


def _model_h1(problem: _Problem, theta: NDArray[np.float64]) -> NDArray[np.complex128]:
    f3, eta, fb, xi = _values(theta)
    s = problem.settings.replace({IDENTIFIED[0]: f3, IDENTIFIED[1]: eta,
                                  IDENTIFIED[2]: fb, IDENTIFIED[3]: xi})
    m = problem.model.retuned(s.suspension, s.structure)
    g0, gl = m.support_transfer_functions(problem.fine_hz)
    n_off = problem.kern_a.shape[1]
    # windows of the fine grid around each bin (views, no copies): (n_pos, n_bins, n_off)
    g0k = sliding_window_view(g0, n_off, axis=1)[:, ::_OFFSETS_PER_BIN]
    glk = sliding_window_view(gl, n_off, axis=1)[:, ::_OFFSETS_PER_BIN]
    out: NDArray[np.complex128] = (np.einsum("pkj,kj->pk", g0k, problem.kern_a)
                                   + np.einsum("pkj,kj->pk", glk, problem.kern_b))
    return out


def _residuals(problem: _Problem, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    r = (problem.h1 - _model_h1(problem, theta)) / problem.sigma
    return np.stack([r.real, r.imag], axis=-1).ravel()  # (pos, bin, re/im)


def _bin_correlation_sandwich(j: NDArray[np.float64], n_pos: int, n_bins: int
                              ) -> NDArray[np.float64]:
    """``J^T C J`` for residuals correlated between neighbouring bins (same position and
    part): ``C`` has 1 on the diagonal, 4/9 one bin apart, 1/36 two apart."""
    jr = j.reshape(n_pos, n_bins, 2, -1)
    out: NDArray[np.float64] = np.einsum("pbrk,pbrl->kl", jr, jr)
    for lag, rho in ((1, _RHO_ADJACENT), (2, _RHO_SECOND)):
        cross = np.einsum("pbrk,pbrl->kl", jr[:, lag:], jr[:, :-lag])
        out += rho * (cross + cross.T)
    return out


def identifiability(settings: Settings, positions_m: Sequence[float], speed_mps: float,
                    fs_hz: float | None = None) -> dict[str, str]:
    """Why parameters cannot be identified from these positions at this speed.

    Judged for the car of ``settings`` (:func:`identify_steps` asks before the fit with the
    configured car for what does not depend on it -- positions, a rigid car -- and after
    the fit with the identified car for the frequencies).

    Returns
    -------
    dict
        ``{name: reason}`` for each parameter of :data:`IDENTIFIED` that is not
        identifiable; empty when all are.
    """
    out: dict[str, str] = {}
    length = settings.car.length_m
    f_high = settings.comfort.f_max_hz if fs_hz is None else min(settings.comfort.f_max_hz,
                                                                  0.4 * fs_hz)
    if not positions_m:
        return {n: "no car-body channels (car_body.positions_m is empty)" for n in IDENTIFIED}
    if not (math.isfinite(speed_mps) and speed_mps > 0):
        return {n: "no speed" for n in IDENTIFIED}

    def excitation(f: float, sign: float) -> float:
        return abs(1.0 + sign * complex(math.cos(2 * math.pi * f * length / speed_mps),
                                        -math.sin(2 * math.pi * f * length / speed_mps))) / 2

    bend = ""
    f3 = settings.structure.first_bending_frequency_hz
    if settings.structure.rigid:
        bend = "structure.rigid is true: the model has no bending mode"
    else:
        grid = np.linspace(0.0, length, 201)
        w3 = np.abs(mode_shapes(grid, length, 1)[2])
        here = np.abs(mode_shapes(list(positions_m), length, 1)[2])
        if np.max(here) < MIN_MODE_VISIBILITY * np.max(w3):
            bend = ("the positions are near the nodes of the first bending mode "
                    f"(x = {0.2242 * length:.2f} m and {0.7758 * length:.2f} m)")
        elif f3 > f_high:
            bend = f"f3 = {f3:g} Hz lies above the fitted band (<= {f_high:g} Hz)"
        elif excitation(f3, 1.0) < MIN_EXCITATION:
            bend = (f"the track input at f3 = {f3:.3g} Hz is filtered at {speed_mps:.1f} m/s "
                    f"(f3 near (n + 1/2) v / l = "
                    f"{(round(f3 * length / speed_mps - 0.5) + 0.5) * speed_mps / length:.3g}"
                    " Hz)")
    if bend:
        out[IDENTIFIED[0]] = out[IDENTIFIED[1]] = bend
    fb = settings.suspension.bounce_frequency_hz
    susp = ""
    if fb < F_LOW_HZ:
        susp = f"f_b = {fb:g} Hz lies below the fitted band (>= {F_LOW_HZ:g} Hz)"
    elif (excitation(fb, 1.0) < MIN_EXCITATION
          and excitation(math.sqrt(3.0) * fb, -1.0) < MIN_EXCITATION):
        susp = (f"bounce and pitch are both filtered at {speed_mps:.1f} m/s "
                "(f_b near (n + 1/2) v / l and sqrt(3) f_b near n v / l)")
    if susp:
        out[IDENTIFIED[2]] = out[IDENTIFIED[3]] = susp
    return out


def _configured(settings: Settings) -> NDArray[np.float64]:
    """The configured values of :data:`IDENTIFIED` as the fit's log parameters (a loss factor
    below 1e-3 as 1e-3)."""
    return np.log([settings.structure.first_bending_frequency_hz,
                   max(settings.structure.loss_factor, 1e-3),
                   settings.suspension.bounce_frequency_hz,
                   settings.suspension.damping_ratio])


def _start_grid(settings: Settings, free: NDArray[np.bool_]) -> list[NDArray[np.float64]]:
    base = _configured(settings)
    starts = []
    f3_factors = (0.7, 0.8, 0.9, 1.0, 1.12, 1.25, 1.4, 1.6) if free[0] else (1.0,)
    fb_factors = (0.7, 0.85, 1.0, 1.2, 1.4) if free[2] else (1.0,)
    for a in f3_factors:
        for b in fb_factors:
            t = base.copy()
            t[0] += math.log(a)
            t[2] += math.log(b)
            starts.append(np.clip(t, _LOG_LO, _LOG_HI))
    return starts


def identify(cs: CrossSpectra, settings: Settings, *, start: Sequence[float] | None = None,
             max_iterations: int = 30) -> Identification:
    """Fit the car to the measured cross-spectra (see the module docstring).

    Parameters
    ----------
    cs : CrossSpectra
        The measured sums.
    settings : Settings
        The configured car: starting values, held values, mass, length, modes and damping
        model.
    start : sequence of 4 float, optional
        Log parameters to start from (a previous fit's ``theta``); otherwise a coarse search
        over f3 and f_b around the configured car picks the start.
    max_iterations : int
        Levenberg-Marquardt iterations at most.
    """
    steps = identify_steps(cs, settings, start=start, max_iterations=max_iterations)
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            result: Identification = stop.value
            return result


def identify_steps(cs: CrossSpectra, settings: Settings, *,
                   start: Sequence[float] | None = None, max_iterations: int = 30
                   ) -> Generator[None, None, Identification]:
    """:func:`identify` as a generator that yields after setting the problem up and after
    each model evaluation (each about 1 ms), so that a caller can spread a fit over several
    outputs; its return value
    (``StopIteration.value``) is the :class:`Identification`. The cross-spectra are read
    when the generator starts (its first step); segments added later are not part of this
    fit."""
    n_seg = cs.segments
    speed = float(np.mean(cs.speeds_mps)) if cs.speeds_mps else math.nan
    # held before the fit: only what no data can change (no channels, a rigid car)
    hints = identifiability(settings, cs.positions_m, speed, cs.fs_hz)
    reasons = {n: r for n, r in hints.items() if r.startswith(("no ", "structure.rigid"))}
    if n_seg < MIN_SEGMENTS:
        why = f"only {n_seg} of {MIN_SEGMENTS} cross-spectrum segments so far"
        reasons = {n: why for n in IDENTIFIED}
    free = np.array([n not in reasons for n in IDENTIFIED])
    base = _configured(settings)
    if not free.any():
        return _result(reasons, base, None, n_seg, math.nan, 0, False)
    problem = _build_problem(cs, settings)
    yield  # the set-up is a step of its own (about as long as a model evaluation)

    def evaluate(t: NDArray[np.float64]) -> Generator[None, None, NDArray[np.float64]]:
        out = _residuals(problem, t)
        yield
        return out

    def jacobian(t: NDArray[np.float64], r0: NDArray[np.float64]
                 ) -> Generator[None, None, NDArray[np.float64]]:
        jac = np.zeros((r0.size, 4))
        for k in np.flatnonzero(free):
            tk = t.copy()
            # forward, or backward at the top of the box
            h = _JACOBIAN_STEP if t[k] + _JACOBIAN_STEP <= _LOG_HI[k] else -_JACOBIAN_STEP
            tk[k] += h
            jac[:, k] = ((yield from evaluate(tk)) - r0) / h
        return jac

    if start is not None:
        theta = np.asarray(start, dtype=float).copy()
        theta[~free] = base[~free]
        theta = np.clip(theta, _LOG_LO, _LOG_HI)
        r = yield from evaluate(theta)
    else:
        best = None
        for t in _start_grid(settings, free):
            rt = yield from evaluate(t)
            c = float(rt @ rt)
            if best is None or c < best[0]:
                best = (c, t, rt)
        assert best is not None
        _, theta, r = best
    lam = 1e-3
    cost = float(r @ r)
    converged = False
    iterations = 0
    for iteration in range(1, max_iterations + 1):
        iterations = iteration
        jf = (yield from jacobian(theta, r))[:, free]
        jtj = jf.T @ jf
        grad = jf.T @ r
        while True:
            step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), -grad)
            trial = theta.copy()
            trial[free] += np.clip(step, -0.3, 0.3)
            trial = np.clip(trial, _LOG_LO, _LOG_HI)  # within the parameters' ranges
            r_trial = yield from evaluate(trial)
            c_trial = float(r_trial @ r_trial)
            if c_trial < cost or lam > 1e8:
                break
            lam *= 10.0
        if c_trial >= cost:
            converged = True
            break
        change = float(np.max(np.abs(trial - theta)))
        theta, r, cost = trial, r_trial, c_trial
        lam = max(lam / 10.0, 1e-7)
        if change < 1e-5:
            converged = True
            break
    jf = (yield from jacobian(theta, r))[:, free]
    dof = max(1, r.size - int(free.sum()))
    red = cost / dof
    try:
        inv = np.linalg.inv(jf.T @ jf)
    except np.linalg.LinAlgError:
        inv = np.full((int(free.sum()),) * 2, np.inf)
    meat = _bin_correlation_sandwich(jf, len(cs.positions_m), problem.bins.size)
    with np.errstate(invalid="ignore", over="ignore"):  # a singular fit: "not determined"
        cov = inv @ meat @ inv * max(1.0, red)
    sd = np.full(4, math.nan)
    sd[free] = np.sqrt(np.clip(np.diag(cov), 0.0, np.inf))
    sd[free] = np.hypot(sd[free], SYSTEMATIC_SD[free])
    fitted = settings.replace(dict(zip(IDENTIFIED, _values(theta).tolist(), strict=True)))
    hints = identifiability(fitted, cs.positions_m, speed, cs.fs_hz)
    return _result(reasons, theta, sd, n_seg, red, iterations, converged, hints)


def _result(reasons: dict[str, str], theta: NDArray[np.float64], sd: NDArray[np.float64] | None,
            segments: int, red: float, iterations: int, converged: bool,
            hints: dict[str, str] | None = None) -> Identification:
    values = []
    limit = math.log((1.0 + MAX_RELATIVE_HALF_WIDTH) ** 2)
    for k, name in enumerate(IDENTIFIED):
        if name in reasons:
            values.append(IdentifiedValue(name, math.nan, math.nan, math.nan, reasons[name]))
            continue
        assert sd is not None
        s = float(sd[k])
        if not math.isfinite(s) or 2 * _Z95 * s > limit:
            why = ("not determined by the data (95 % interval wider than "
                   f"x/{1 + MAX_RELATIVE_HALF_WIDTH:g})")
            if hints and name in hints:
                why += ": " + hints[name]
            values.append(IdentifiedValue(name, math.nan, math.nan, math.nan, why))
            continue
        values.append(IdentifiedValue(name, float(_values(theta)[k]),
                                      float(math.exp(theta[k] - _Z95 * s)),
                                      float(math.exp(theta[k] + _Z95 * s))))
    return Identification(tuple(values), segments, red, iterations, converged,
                          tuple(float(t) for t in theta))
