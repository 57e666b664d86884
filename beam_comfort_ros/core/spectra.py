"""Track spectra other than ORE B176, for synthetic recordings and closed-form checks.

All are one-sided vertical irregularity PSDs ``S(Omega)`` in m^2/(rad/m) of the spatial
frequency Omega (rad/m), callables on arrays.

``PiecewisePowerLaw``
    ``S = S_k (Omega / Omega_k)^-n_k`` for ``Omega_k <= Omega < Omega_{k+1}``, continuous
    (the form of the piecewise power-law spectra that several national standards publish,
    with their own breakpoints and exponents); the first piece continues below ``Omega_0``,
    the last above the last breakpoint. Read from a CSV by :func:`load_power_law_csv`.
``FraSpectrum``
    US FRA vertical profile, ``S = k A_v Omega_c^2 / (Omega^2 (Omega^2 + Omega_c^2))`` with
    ``k = 0.25``, ``Omega_c = 0.8245`` rad/m and ``A_v`` per track class (4: 0.5376, 5: 0.2095,
    6: 0.0339 cm^2 rad/m): Omega^-2 at long wavelengths where ORE flattens.
``OreSpectrum``
    ORE B176 of :mod:`.track_spectrum` as an object.

``china-hsr``
    The vertical-profile spectrum of Chinese ballastless high-speed track (TB/T 3352-2014), a
    piecewise power law ``S(f) = A_k f^-n_k`` in the spatial frequency f (1/m), S in
    mm^2/(1/m), four pieces from f = 0.005 (breakpoints 0.0187, 0.0474, 0.1533 1/m;
    exponents 3.3891, 1.9271, 1.3643, 3.4516; ``A_1 = 1.0544e-5``), here in Omega = 2 pi f
    with ``S(Omega) = S(f) / (2 pi)`` in m^2/(rad/m); the last piece continues beyond the
    published range (wavelengths 2-200 m).

:func:`named_spectrum` knows :data:`NAMED_SPECTRA`: ``ore-low``, ``ore-mid``, ``ore-high``,
``fra-4``, ``fra-5``, ``fra-6``, ``china-hsr``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DataError, ParameterError
from .track_spectrum import (
    OMEGA_C_RAD_M,
    OMEGA_R_RAD_M,
    ORE_HIGH_A_V_M_RAD,
    ORE_LOW_A_V_M_RAD,
    ORE_MID_A_V_M_RAD,
    ore_psd,
)

_CM2 = 1e-4


def _omega(omega_rad_m: ArrayLike) -> NDArray[np.float64]:
    om = np.asarray(omega_rad_m, dtype=float)
    if not np.all(np.isfinite(om)) or np.any(om <= 0.0):
        raise ParameterError("omega_rad_m", om[~(np.isfinite(om) & (om > 0))].tolist(),
                             "spatial frequencies must be finite and > 0 rad/m")
    return om


@dataclass(frozen=True)
class OreSpectrum:
    """ORE B176: ``A_v Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2))``."""

    a_v_m_rad: float = ORE_MID_A_V_M_RAD
    omega_c_rad_m: float = OMEGA_C_RAD_M
    omega_r_rad_m: float = OMEGA_R_RAD_M
    name: str = "ore"

    def __call__(self, omega_rad_m: ArrayLike) -> NDArray[np.float64]:
        return ore_psd(omega_rad_m, self.a_v_m_rad, self.omega_c_rad_m, self.omega_r_rad_m)


@dataclass(frozen=True)
class FraSpectrum:
    """US FRA vertical profile: ``k A_v Omega_c^2 / (Omega^2 (Omega^2 + Omega_c^2))``.

    Attributes
    ----------
    a_v_m_rad : float
        ``A_v`` in m^2 rad/m (the FRA tables give cm^2 rad/m).
    omega_c_rad_m : float
        Corner, rad/m.
    k : float
        Scale factor (0.25 in the FRA formulation).
    """

    a_v_m_rad: float
    omega_c_rad_m: float = 0.8245
    k: float = 0.25
    name: str = "fra"

    def __call__(self, omega_rad_m: ArrayLike) -> NDArray[np.float64]:
        om2 = _omega(omega_rad_m) ** 2
        wc2 = self.omega_c_rad_m ** 2
        return self.k * self.a_v_m_rad * wc2 / (om2 * (om2 + wc2))


@dataclass(frozen=True)
class PiecewisePowerLaw:
    """Continuous piecewise power law (see the module docstring).

    Attributes
    ----------
    breakpoints_rad_m : tuple of float
        ``Omega_0 < Omega_1 < ...``, rad/m; piece k starts at ``Omega_k``.
    exponents : tuple of float
        ``n_k`` (``S ~ Omega^-n_k``), one per breakpoint.
    psd_at_first : float
        ``S(Omega_0)``, m^2/(rad/m).
    """

    breakpoints_rad_m: tuple[float, ...]
    exponents: tuple[float, ...]
    psd_at_first: float
    name: str = "power-law"

    def __post_init__(self) -> None:
        b = np.asarray(self.breakpoints_rad_m, dtype=float)
        n = np.asarray(self.exponents, dtype=float)
        if b.size == 0 or b.size != n.size:
            raise ParameterError("breakpoints_rad_m", list(self.breakpoints_rad_m),
                                 "need one exponent per breakpoint, at least one")
        if not (np.all(np.isfinite(b)) and np.all(b > 0) and np.all(np.diff(b) > 0)):
            raise ParameterError("breakpoints_rad_m", list(self.breakpoints_rad_m),
                                 "must be finite, > 0 rad/m and increasing")
        if not np.all(np.isfinite(n)):
            raise ParameterError("exponents", list(self.exponents), "must be finite")
        if not (math.isfinite(self.psd_at_first) and self.psd_at_first > 0):
            raise ParameterError("psd_at_first", self.psd_at_first, "must be > 0 m^2/(rad/m)")

    def _levels(self) -> NDArray[np.float64]:
        """``S(Omega_k)`` at every breakpoint."""
        b = np.asarray(self.breakpoints_rad_m)
        n = np.asarray(self.exponents)
        log_s = np.empty(b.size)
        log_s[0] = math.log(self.psd_at_first)
        for k in range(1, b.size):
            log_s[k] = log_s[k - 1] - n[k - 1] * math.log(b[k] / b[k - 1])
        return np.exp(log_s)

    def _piece(self, om: NDArray[np.float64]) -> NDArray[np.intp]:
        return np.clip(np.searchsorted(np.asarray(self.breakpoints_rad_m), om, side="right")
                       - 1, 0, len(self.breakpoints_rad_m) - 1)

    def __call__(self, omega_rad_m: ArrayLike) -> NDArray[np.float64]:
        om = _omega(omega_rad_m)
        k = self._piece(om)
        b = np.asarray(self.breakpoints_rad_m)
        return np.asarray(self._levels()[k] * (om / b[k]) ** (-np.asarray(self.exponents)[k]),
                          dtype=np.float64)

    def integral(self, omega_lo_rad_m: float, omega_hi_rad_m: float) -> float:
        """``integral of S dOmega`` from ``omega_lo`` to ``omega_hi`` (closed form), m^2."""
        lo, hi = float(omega_lo_rad_m), float(omega_hi_rad_m)
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ParameterError("omega_lo_rad_m", lo, f"need 0 < lo < hi={hi:g} rad/m")
        b = np.asarray(self.breakpoints_rad_m)
        n = np.asarray(self.exponents)
        levels = self._levels()
        cuts = np.concatenate(([lo], b[(b > lo) & (b < hi)], [hi]))
        total = 0.0
        for a, c in zip(cuts[:-1], cuts[1:], strict=True):
            k = int(self._piece(np.array([0.5 * (a + c)]))[0])
            s0, w0, nk = levels[k], b[k], n[k]
            if abs(nk - 1.0) < 1e-12:
                total += s0 * w0 * math.log(c / a)
            else:
                total += s0 * w0 ** nk * (c ** (1 - nk) - a ** (1 - nk)) / (1 - nk)
        return total


def _csv_number(path: Path, lineno: int, line: str, field: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise DataError(f"{path}:{lineno}: expected a number for {field}, got {text!r} "
                        f"in {line!r}") from None


def load_power_law_csv(path: str | Path) -> PiecewisePowerLaw:
    """Read a piecewise power law from a CSV.

    Rows ``omega_rad_m,exponent`` (breakpoint, exponent ``n`` with ``S ~ Omega^-n`` of the
    piece that starts there), in increasing Omega; the first row also gives
    ``psd_m2_rad_m``, S at the first breakpoint (m^2/(rad/m)). A header line (a first row
    that does not start with a number) and ``#`` comments are allowed::

        omega_rad_m,exponent,psd_m2_rad_m
        0.05,2.0,1.0e-4
        0.3,3.5
        1.2,2.5

    Raises
    ------
    DataError
        If the file cannot be read, a row lacks a field or holds a non-number (the message
        names the row), or the rows do not make a :class:`PiecewisePowerLaw`.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise DataError(f"{path}: cannot read power-law spectrum: {exc}") from None
    omegas: list[float] = []
    exps: list[float] = []
    level: float | None = None
    first = True
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [p.strip() for p in line.split(",")]
        if first:
            first = False
            try:
                float(parts[0])
            except ValueError:
                continue  # header
        om = _csv_number(path, lineno, line, "omega_rad_m", parts[0])
        if len(parts) < 2 or not parts[1]:
            raise DataError(f"{path}:{lineno}: expected 'omega_rad_m,exponent', got {line!r} "
                            "(no exponent)")
        n = _csv_number(path, lineno, line, "exponent", parts[1])
        if not omegas:
            if len(parts) < 3 or not parts[2]:
                raise DataError(f"{path}:{lineno}: the first row needs psd_m2_rad_m (S at the "
                                f"first breakpoint) after omega_rad_m,exponent, got {line!r}")
            level = _csv_number(path, lineno, line, "psd_m2_rad_m", parts[2])
        omegas.append(om)
        exps.append(n)
    if not omegas or level is None:
        raise DataError(f"{path}: no 'omega_rad_m,exponent,psd_m2_rad_m' rows")
    try:
        return PiecewisePowerLaw(tuple(omegas), tuple(exps), level, name=f"power-law {path}")
    except ParameterError as exc:
        raise DataError(f"{path}: {exc}") from None


_FRA_CLASSES = {4: 0.5376, 5: 0.2095, 6: 0.0339}  # A_v, cm^2 rad/m
#: TB/T 3352-2014 vertical profile: (f_k 1/m where piece k starts, n_k); A_1 in mm^2/(1/m)
CHINA_HSR_PIECES: tuple[tuple[float, float], ...] = (
    (0.005, 3.3891), (0.0187, 1.9271), (0.0474, 1.3643), (0.1533, 3.4516))
CHINA_HSR_A1 = 1.0544e-5
NAMED_SPECTRA: tuple[str, ...] = ("ore-low", "ore-mid", "ore-high", "fra-4", "fra-5", "fra-6",
                                  "china-hsr")


def china_hsr_spectrum() -> PiecewisePowerLaw:
    """TB/T 3352-2014 vertical profile of ballastless high-speed track (module docstring)."""
    f0, n0 = CHINA_HSR_PIECES[0]
    s_f0 = CHINA_HSR_A1 * f0 ** -n0 * 1e-6  # m^2/(1/m) at f0
    two_pi = 2.0 * math.pi
    return PiecewisePowerLaw(tuple(two_pi * f for f, _ in CHINA_HSR_PIECES),
                             tuple(n for _, n in CHINA_HSR_PIECES), s_f0 / two_pi,
                             name="china-hsr")


def named_spectrum(name: str) -> OreSpectrum | FraSpectrum | PiecewisePowerLaw:
    """A published spectrum by name (:data:`NAMED_SPECTRA`)."""
    ore = {"ore-low": ORE_LOW_A_V_M_RAD, "ore-mid": ORE_MID_A_V_M_RAD,
           "ore-high": ORE_HIGH_A_V_M_RAD}
    if name in ore:
        return OreSpectrum(ore[name], name=name)
    if name.startswith("fra-") and name[4:].isdigit() and int(name[4:]) in _FRA_CLASSES:
        return FraSpectrum(_FRA_CLASSES[int(name[4:])] * _CM2, name=name)
    if name == "china-hsr":
        return china_hsr_spectrum()
    raise ParameterError("spectrum", name, f"unknown; known: {', '.join(NAMED_SPECTRA)}, "
                         "ore, or power-law FILE")
