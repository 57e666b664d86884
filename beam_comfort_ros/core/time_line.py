"""When a stamp far from the ones before it starts a new time line: the one rule that every
input stream follows (the journal boxes' and car body's :class:`~.welch.StreamingWelch`, the
speed in :class:`~.pipeline.ComfortPipeline`).

A stamp more than :data:`TIME_JUMP_S` away from the stream is not taken at its word; the stamp
after it decides:

* **behind** the latest accepted stamp: a *jump back* (a recording played again, a clock
  reset) when the next stamp is later than it and that far behind as well; else the stamp
  was *out of place* (one corrupt stamp, or a run of equal bad stamps such as zeros, which
  confirms nothing) and is dropped;
* **ahead** of the latest accepted stamp: a *jump ahead* (a pause, or a stretch stamped
  ahead) when the stream goes on after it; else out of place, and dropped like one behind;
* the last stamp of a batch cannot be decided: it is held until the next batch comes.

A jump back that lands at or after the stamp where the latest jump ahead started *returns*
from a stretch stamped ahead: the same time line, whose stretch ahead is dropped, not a new
one.

The functions are pure: the streams keep their own state (latest stamp, held samples, where
the latest jump ahead started) and ask here what a far stamp means.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import overload

import numpy as np
from numpy.typing import NDArray

__all__ = ["TIME_JUMP_S", "Verdict", "far_ahead", "far_behind", "judge_ahead", "judge_behind",
           "returns_from_ahead"]

#: a stamp this far (s) behind or ahead of the latest accepted one is judged by the stamp
#: after it
TIME_JUMP_S = 1.0


class Verdict(Enum):
    """What a far stamp turned out to be."""

    #: the last stamp of its batch: held until the next one decides
    HOLD = "hold"
    #: a jump confirmed by the next stamp (behind: a new time line, or the return from a
    #: stretch stamped ahead, :func:`returns_from_ahead`; ahead: a pause)
    JUMP = "jump"
    #: a stamp out of place, dropped
    OUT_OF_PLACE = "out_of_place"


@overload
def far_behind(stamps_s: float, latest_s: float) -> bool: ...
@overload
def far_behind(stamps_s: NDArray[np.float64], latest_s: float | NDArray[np.float64]
               ) -> NDArray[np.bool_]: ...


def far_behind(stamps_s: float | NDArray[np.float64], latest_s: float | NDArray[np.float64]
               ) -> bool | NDArray[np.bool_]:
    """Whether stamps lie more than :data:`TIME_JUMP_S` behind ``latest_s`` (s; False for a
    stamp that is not finite, a bad stamp of its own)."""
    if isinstance(stamps_s, float) and isinstance(latest_s, float):
        return math.isfinite(stamps_s) and stamps_s < latest_s - TIME_JUMP_S
    with np.errstate(invalid="ignore"):
        out = np.isfinite(stamps_s) & (stamps_s < latest_s - TIME_JUMP_S)
    return bool(out) if np.ndim(out) == 0 else out


@overload
def far_ahead(stamps_s: float, latest_s: float) -> bool: ...
@overload
def far_ahead(stamps_s: NDArray[np.float64], latest_s: float | NDArray[np.float64]
              ) -> NDArray[np.bool_]: ...


def far_ahead(stamps_s: float | NDArray[np.float64], latest_s: float | NDArray[np.float64]
              ) -> bool | NDArray[np.bool_]:
    """Whether stamps lie more than :data:`TIME_JUMP_S` ahead of ``latest_s`` (s; False for
    a stamp that is not finite, or where there is no finite stamp before it)."""
    if isinstance(stamps_s, float) and isinstance(latest_s, float):
        return (math.isfinite(stamps_s) and math.isfinite(latest_s)
                and stamps_s > latest_s + TIME_JUMP_S)
    with np.errstate(invalid="ignore"):
        out = (np.isfinite(stamps_s) & np.isfinite(latest_s)
               & (stamps_s > latest_s + TIME_JUMP_S))
    return bool(out) if np.ndim(out) == 0 else out


def judge_behind(stamp_s: float, next_s: float | None, latest_s: float) -> Verdict:
    """What a stamp :func:`far_behind` the latest accepted one (``latest_s``) is, given the
    stamp after it (``next_s``; None when it is the last of its batch)."""
    if next_s is None:
        return Verdict.HOLD
    if stamp_s < next_s and far_behind(next_s, latest_s):
        return Verdict.JUMP
    return Verdict.OUT_OF_PLACE


def judge_ahead(stamp_s: float, next_s: float | None) -> Verdict:
    """What a stamp :func:`far_ahead` of the latest accepted one is, given the stamp after it
    (``next_s``; None when it is the last of its batch)."""
    if next_s is None:
        return Verdict.HOLD
    return Verdict.JUMP if next_s > stamp_s else Verdict.OUT_OF_PLACE


def returns_from_ahead(stamp_s: float, ahead_from_s: float) -> bool:
    """Whether a confirmed jump back to ``stamp_s`` returns from a stretch stamped ahead whose
    jump started after ``ahead_from_s`` (non-finite: there was none since the last jump
    back)."""
    return math.isfinite(ahead_from_s) and stamp_s >= ahead_from_s
