"""Data-time stamps: integer nanoseconds (as in ``builtin_interfaces/Time`` and rosbag2) to
float seconds, the one conversion the package uses.

Every input stamp reaches the pipeline as ``ns / 1e9`` of its integer nanoseconds
(``sec * 1_000_000_000 + nanosec``): one rounding of the integer to a double, one division.
The live node (per message or per CDR batch) and the offline replay (per chunk) therefore
hand the pipeline the same doubles, bit for bit. (``sec + nanosec * 1e-9`` does not: it
rounds twice and differs in the last bit for some stamps.)
"""

from __future__ import annotations

from typing import overload

import numpy as np
from numpy.typing import NDArray

__all__ = ["NS_PER_S", "SEC_MAX", "SEC_MIN", "ns_of", "seconds", "seconds_of"]

NS_PER_S = 1_000_000_000
#: the range of ``builtin_interfaces/Time.sec`` (an int32), s
SEC_MIN, SEC_MAX = -(2**31), 2**31 - 1


@overload
def seconds(stamps_ns: int) -> float: ...
@overload
def seconds(stamps_ns: NDArray[np.integer] | NDArray[np.floating]) -> NDArray[np.float64]: ...


def seconds(stamps_ns: int | NDArray[np.integer] | NDArray[np.floating]
            ) -> float | NDArray[np.float64]:
    """Float seconds of integer nanoseconds (a Python int or an int64 array), s."""
    if isinstance(stamps_ns, int | np.integer):
        return int(stamps_ns) / 1e9
    return np.asarray(stamps_ns).astype(np.float64) / 1e9


def ns_of(sec: int, nanosec: int) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` given as ``(sec, nanosec)``."""
    return int(sec) * NS_PER_S + int(nanosec)


def seconds_of(sec: int, nanosec: int) -> float:
    """Float seconds of a ``builtin_interfaces/Time`` given as ``(sec, nanosec)``, s."""
    return seconds(ns_of(sec, nanosec))
