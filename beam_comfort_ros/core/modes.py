"""Free-free Euler-Bernoulli beam: bending roots and numerically stable mode shapes.

Mode numbering follows the paper: ``W_1 = 1`` (bounce), ``W_2 = x - l/2`` (pitch) and, for
``i >= 3``, the free-free bending modes

    W_i(x) = cos b x + cosh b x - sigma_i (sin b x + sinh b x),   b = beta_i,
    sigma_i = (cos b l - cosh b l) / (sin b l - sinh b l),

with ``beta_i l`` the roots of ``cos(beta l) cosh(beta l) = 1``. With this normalisation
``integral_0^l W_i^2 dx = l`` and ``|W_i(0)| = |W_i(l)| = 2``.

The textbook form subtracts two numbers of size ``cosh(beta x)``; for ``beta l`` above about
20 nothing of the mode is left in double precision. Here the hyperbolic part is rewritten with
the decaying exponentials ``exp(-beta x)`` and ``exp(-beta (l - x))`` only, so every term is of
order one and 40 modes stay orthogonal to round-off.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError

#: Largest number of bending modes the package handles.
MAX_BENDING_MODES = 40


def _root_function(x: float) -> float:
    # cos(x) cosh(x) = 1  <=>  cos(x) - 1/cosh(x) = 0; bounded and well conditioned.
    return math.cos(x) - 1.0 / math.cosh(x)


def _bisect_root(lo: float, hi: float) -> float:
    """The root of :func:`_root_function` in ``[lo, hi]`` (a sign change), to the last bit:
    of the two neighbouring doubles around the sign change, the one nearer to zero."""
    f_lo, f_hi = _root_function(lo), _root_function(hi)
    while True:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            return lo if abs(f_lo) <= abs(f_hi) else hi
        f_mid = _root_function(mid)
        if f_mid == 0.0:
            return mid
        if (f_mid > 0.0) == (f_lo > 0.0):
            lo, f_lo = mid, f_mid
        else:
            hi, f_hi = mid, f_mid


@lru_cache(maxsize=1)
def _all_roots() -> tuple[float, ...]:
    # one root in each [(2j + 1) pi / 2 -+ pi / 4]: cos changes sign there, 1/cosh is tiny
    return tuple(_bisect_root((2 * j + 1) * math.pi / 2.0 - math.pi / 4,
                              (2 * j + 1) * math.pi / 2.0 + math.pi / 4)
                 for j in range(1, MAX_BENDING_MODES + 1))


def _check_count(n_bending: int) -> int:
    if isinstance(n_bending, bool) or not isinstance(n_bending, int | np.integer):
        raise ParameterError("structure.flexible_modes", n_bending, "must be an integer")
    if not 0 <= n_bending <= MAX_BENDING_MODES:
        raise ParameterError("structure.flexible_modes", n_bending,
                             f"must be between 0 and {MAX_BENDING_MODES}")
    return int(n_bending)


def bending_roots(n_bending: int) -> NDArray[np.float64]:
    """Dimensionless roots ``beta_i l`` of ``cos(beta l) cosh(beta l) = 1``.

    Parameters
    ----------
    n_bending : int
        Number of bending modes (0 to 40); the roots of modes ``i = 3 .. n_bending + 2``.

    Returns
    -------
    ndarray, shape (n_bending,)
        4.730040745, 7.853204624, 10.99560784, ... (tending to (2i - 3) pi / 2).
    """
    n = _check_count(n_bending)
    return np.array(_all_roots()[:n], dtype=float)


def _check_length(length_m: float) -> float:
    length = float(length_m)
    if not math.isfinite(length) or length <= 0.0:
        raise ParameterError("car.length_m", length_m, "must be a finite length > 0 m")
    return length


def _check_positions(positions_m: ArrayLike, length_m: float) -> NDArray[np.float64]:
    try:
        x = np.asarray(positions_m, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError("positions_m", positions_m, "must be numbers in metres") from None
    if x.ndim > 1:
        raise ParameterError("positions_m", positions_m, "must be a scalar or a 1-D array")
    x = np.atleast_1d(x)
    bad = ~np.isfinite(x) | (x < 0.0) | (x > length_m)
    if np.any(bad):
        raise ParameterError("positions_m", x[bad].tolist(),
                             f"positions must be finite and within [0, {length_m:g}] m")
    return x


def _bending_shape(root: float, xi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mode with ``beta l = root`` at dimensionless positions ``xi = x / l`` in [0, 1]."""
    r = root
    er = math.exp(-r)
    s, c = math.sin(r), math.cos(r)
    # sigma = (cos r - cosh r)/(sin r - sinh r), multiplied through by 2 exp(-r).
    denom = 2.0 * s * er - 1.0 + er * er
    sigma = (2.0 * c * er - 1.0 - er * er) / denom
    # cosh(bx) - sigma sinh(bx) = (1 - sigma) e^{bx}/2 + (1 + sigma) e^{-bx}/2 and
    # (1 - sigma) e^{bx}/2 = e^{-b(l-x)} (s - c + e^{-r}) / denom (no growing factor).
    grow = (s - c + er) / denom
    bx = r * xi
    return (np.cos(bx) - sigma * np.sin(bx) + 0.5 * (1.0 + sigma) * np.exp(-bx)
            + grow * np.exp(-r * (1.0 - xi)))


def mode_shapes(positions_m: ArrayLike, length_m: float, n_bending: int) -> NDArray[np.float64]:
    """Mode shapes ``W_i(x)`` of the two rigid and ``n_bending`` bending modes.

    Parameters
    ----------
    positions_m : array_like
        Positions x along the beam, m, within [0, length_m].
    length_m : float
        Beam length l, m.
    n_bending : int
        Number of bending modes (0 to 40).

    Returns
    -------
    ndarray, shape (n_bending + 2, n_positions)
        Row 0: ``W_1 = 1``; row 1: ``W_2 = x - l/2`` (m); rows 2...: bending modes
        (dimensionless).
    """
    length = _check_length(length_m)
    n = _check_count(n_bending)
    x = _check_positions(positions_m, length)
    xi = np.clip(x / length, 0.0, 1.0)
    out = np.empty((n + 2, x.size))
    out[0] = 1.0
    out[1] = x - length / 2.0
    for i, root in enumerate(bending_roots(n)):
        out[2 + i] = _bending_shape(float(root), xi)
    return out


def modal_masses_kg(mass_kg: float, length_m: float, n_bending: int) -> NDArray[np.float64]:
    """Diagonal of the modal mass matrix M: ``m, I_g = m l^2/12, m, m, ...``.

    Units: kg for modes 1 and 3..., kg m^2 for the pitch mode.
    """
    length = _check_length(length_m)
    mass = float(mass_kg)
    if not math.isfinite(mass) or mass <= 0.0:
        raise ParameterError("car.mass_kg", mass_kg, "must be a finite mass > 0 kg")
    n = _check_count(n_bending)
    masses = np.full(n + 2, mass)
    masses[1] = mass * length**2 / 12.0
    return masses
