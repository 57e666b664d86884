"""When an output boundary is final: the one rule the pipeline, the node and replay follow.

Output boundaries are ``t_k = k * publish_period_s`` (data time). Each input stream reports
how far its data reaches (``reached_s``: its last stamp; the speed: its last stamp plus the
look-back; ``-inf`` while silent) and its :class:`~.streams.Role`.

Settle rule
    ``t_k`` is final when every stream a boundary waits for (roles ``SETTLES`` and
    ``AWAITED``) has reached it, or when a ``SETTLES`` stream is more than :data:`GRACE_S`
    past it (a silent stream cannot hold the outputs back). The streams that had not
    reached a boundary settled by the grace time are named (``settled_without``). Outputs
    are then independent of how the samples are chunked and interleaved, as long as no
    journal box lags the other by more than the grace time and each stream arrives in stamp
    order.

End of input
    Offline, once a recording holds no more messages, no stream will come to settle the last
    boundaries, nor will a journal box run :data:`GRACE_S` past them. With ``end_of_input``,
    a boundary every ``SETTLES`` stream has reached is final too; the ``AWAITED`` streams
    that had not reached it are named (``settled_without``), as for the grace rule. The
    outputs are then those of a run without the streams that stopped early or never came,
    up to where both journal boxes reach. A live run has no end of input: a node keeps
    waiting for its streams.

Offline hold-back
    In a recording, a stream being ahead only means the others come later in the file: a
    reader that pops outputs while a stream that still has messages to come lags the lead by
    more than :data:`LAG_S` could have boundaries settled by the grace rule that a live run
    would not. :func:`may_settle_offline` says when popping is safe.

Wake-up
    A driver that wants to run as soon as an output may be ready wakes at
    :func:`wake_stamp_ns`: the first boundary past what every ``SETTLES`` stream has
    delivered.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass

from .stamps import NS_PER_S
from .streams import Role

__all__ = ["GRACE_S", "LAG_S", "Reach", "boundary_after", "due_boundaries",
           "may_settle_offline", "wake_stamp_ns"]

#: a SETTLES stream more than this past a boundary settles it, s
GRACE_S = 2.0
#: offline, streams with data to come further apart than this hold the outputs back, s
LAG_S = 1.0
#: boundary arithmetic tolerance, in periods (a stamp 1e-9 period short of t_k counts as t_k)
_EPS = 1e-9


@dataclass(frozen=True)
class Reach:
    """How far one stream's data settles boundaries."""

    name: str
    #: data time up to which it covers boundaries (``-inf`` while silent), s
    reached_s: float
    role: Role


def boundary_after(t_s: float, period_s: float) -> int:
    """Index ``k`` of the first boundary ``k * period_s`` after ``t_s`` (a stamp within
    1e-9 period of a boundary counts as on it)."""
    return int(math.floor(t_s / period_s + _EPS)) + 1


def boundary_at_or_after(t_s: float, period_s: float) -> int:
    """Index ``k`` of the first boundary ``k * period_s`` at or after ``t_s`` (a stamp within
    1e-9 period past a boundary counts as on it)."""
    return int(math.ceil(t_s / period_s - _EPS))


def due_boundaries(next_k: int, period_s: float, reaches: Sequence[Reach], *,
                   end_of_input: bool = False
                   ) -> Iterator[tuple[int, float, tuple[str, ...]]]:
    """The boundaries final from ``next_k`` on: ``(k, t_k, streams it is settled without)``.

    Nothing while no ``SETTLES`` stream has data. ``end_of_input``: no stream has data to
    come (a recording read to its end): a boundary every ``SETTLES`` stream has reached is
    final as well (see End of input above).
    """
    waits = [r for r in reaches if r.role is not Role.IGNORED]
    settling = [r.reached_s for r in waits if r.role is Role.SETTLES
                and math.isfinite(r.reached_s)]
    if not settling:
        return
    latest = max(settling)
    lowest = min(r.reached_s for r in waits)
    boxes = min(r.reached_s for r in waits if r.role is Role.SETTLES)
    k = next_k
    while True:
        t_k = k * period_s
        if not (lowest >= t_k or latest - GRACE_S > t_k or (end_of_input and boxes >= t_k)):
            return
        missing = () if lowest >= t_k else tuple(r.name for r in waits if r.reached_s < t_k)
        yield k, t_k, missing
        k += 1


def wake_stamp_ns(period_s: float, reaches: Sequence[Reach]) -> int | None:
    """Integer-ns stamp of the first boundary past what every ``SETTLES`` stream has
    delivered (None until each has data): a ``SETTLES`` sample stamped at or after it may
    make an output ready."""
    settling = [r.reached_s for r in reaches if r.role is Role.SETTLES]
    if not settling or not all(math.isfinite(t) for t in settling):
        return None
    k = boundary_after(min(settling), period_s)
    return int(round(k * period_s * NS_PER_S))


def may_settle_offline(heads: Mapping[str, float], reaches: Sequence[Reach],
                       more_to_come: Collection[str]) -> bool:
    """Offline: may outputs be popped now?

    ``heads`` are the latest stamps handed in per stream, ``more_to_come`` the streams of
    which the recording still holds messages. True unless a stream a boundary waits for
    still has messages to come and lags the lead (the latest head among those streams) by
    more than :data:`LAG_S`.
    """
    waits = [r.name for r in reaches if r.role is not Role.IGNORED]
    pending = [heads.get(n, -math.inf) for n in waits if n in more_to_come]
    lead = max((heads.get(n, -math.inf) for n in waits), default=-math.inf)
    return not pending or lead - min(pending) <= LAG_S


def settled_without_note(counts: Mapping[str, int]) -> str | None:
    """The boundaries settled without a stream, in words (None when there were none)."""
    if not counts:
        return None
    return (f"boundaries settled without a stream (silent, or more than {GRACE_S:g} s "
            "behind the journal boxes): "
            + ", ".join(f"{c} {n}" for c, n in sorted(counts.items())))
