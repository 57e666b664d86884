"""QoS profiles of the package's topics, and the bridge between recorded and live QoS.

Recordings keep the publishers' offered QoS as rosbag2's ``offered_qos_profiles`` list of
mappings (``history``, ``depth``, ``reliability``, ``durability``, ...), with the policies as
integers (older rosbag2) or as names (Jazzy). :func:`playback_qos` turns such a list into the
profile a player offers, as ``ros2 bag play`` does: the recorded reliability and durability,
keep-last history. :func:`bag_qos` does the inverse for a recorder, from the QoS the graph
reports for a publisher.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from ..bag.schemas import (
    DURABILITY,
    HISTORY,
    INFINITE_NSEC,
    INFINITE_SEC,
    LIVELINESS,
    RELIABILITY,
    QosProfile,
)
from ..core.stamps import NS_PER_S

#: History depth of the node's sensor subscriptions. Best effort and volatile as
#: ``qos_profile_sensor_data``; much deeper than its 5, so that the samples arriving while the
#: process is descheduled (2 s of a 1 kHz stream) are queued rather than overwritten.
SENSOR_DEPTH = 2000

#: History depth of the node's output publishers (reliable, volatile).
OUTPUT_DEPTH = 10


def sensor_qos(depth: int = SENSOR_DEPTH) -> QoSProfile:
    """``qos_profile_sensor_data`` (best effort, volatile, keep last) with ``depth``."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=qos_profile_sensor_data.reliability,
        durability=qos_profile_sensor_data.durability,
    )


def output_qos(depth: int = OUTPUT_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep last: the node's outputs and ``/diagnostics``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def playback_qos(offered: Iterable[QosProfile] | None,
                 fallback: QoSProfile | None = None, depth: int = 100) -> QoSProfile:
    """The QoS a player offers for a topic recorded with the ``offered`` profiles.

    Reliability and durability are those of the recorded publishers when they all agree and
    are known; otherwise those of ``fallback`` (reliable, volatile by default). History is
    keep-last with ``depth`` (the recorded history and depth are often ``unknown``/0, as the
    graph does not tell them).

    Parameters
    ----------
    offered : list of bag.schemas.QosProfile
        As parsed by :func:`beam_comfort_ros.bag.schemas.parse_qos_profiles`.
    """
    fallback = fallback if fallback is not None else output_qos()
    reliabilities = {p.reliability for p in offered or ()}
    durabilities = {p.durability for p in offered or ()}
    reliability = fallback.reliability
    if reliabilities == {"reliable"}:
        reliability = ReliabilityPolicy.RELIABLE
    elif reliabilities and reliabilities <= {"reliable", "best_effort"}:
        # Best effort (alone, or mixed offers): reaches every kind of subscriber.
        reliability = ReliabilityPolicy.BEST_EFFORT
    durability = fallback.durability
    if durabilities == {"transient_local"}:
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    elif durabilities and durabilities <= {"transient_local", "volatile"}:
        durability = DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=reliability, durability=durability)


def _sec_nsec(duration: Any) -> tuple[int, int]:
    ns = int(getattr(duration, "nanoseconds", 0))
    if ns <= 0 or ns >= INFINITE_SEC * NS_PER_S + INFINITE_NSEC:
        return (INFINITE_SEC, INFINITE_NSEC)
    return divmod(ns, NS_PER_S)


def bag_qos(profile: QoSProfile) -> QosProfile:
    """A publisher's offered rclpy QoS as one entry of a bag's ``offered_qos_profiles``."""

    def name(policy: Any, table: dict[int, str]) -> str:
        return table.get(int(policy), "unknown")

    return QosProfile(
        history=name(profile.history, HISTORY),
        depth=int(profile.depth),
        reliability=name(profile.reliability, RELIABILITY),
        durability=name(profile.durability, DURABILITY),
        deadline=_sec_nsec(profile.deadline),
        lifespan=_sec_nsec(profile.lifespan),
        liveliness=name(profile.liveliness, LIVELINESS),
        liveliness_lease_duration=_sec_nsec(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos_for(offers: Iterable[QoSProfile], depth: int = 1000) -> QoSProfile:
    """What a recorder subscribes with to receive every publisher in ``offers`` losslessly.

    Reliable when all publishers are reliable (a reliable subscription would not match a
    best-effort publisher), otherwise best effort; transient local when all publishers are
    (to get their latched samples), otherwise volatile; a deep keep-last queue.
    """
    offers = list(offers)
    reliable = bool(offers) and all(
        int(p.reliability) == int(ReliabilityPolicy.RELIABLE) for p in offers)
    transient = bool(offers) and all(
        int(p.durability) == int(DurabilityPolicy.TRANSIENT_LOCAL) for p in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC,
    )
