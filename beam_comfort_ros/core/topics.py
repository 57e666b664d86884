"""The output topics, named once: relative names (the node's namespace applies to them, as
the SPEC's topic table gives them) and, through :func:`bag_topic`, the absolute names under
which ``ros2 bag record`` and ``beam-comfort replay`` store them in a bag. The input topics
are the stream registry's (:mod:`.streams`)."""

from __future__ import annotations

__all__ = ["DIAGNOSTICS", "ESTIMATE", "IDENTIFIED", "PROFILE", "VALIDATION", "bag_topic"]

#: c_I along the car (sensor_msgs/JointState)
PROFILE = "comfort/profile"
#: the track estimate as named values (sensor_msgs/JointState)
ESTIMATE = "track/estimate"
#: measured against predicted car-body comfort (with car-body accelerometers)
VALIDATION = "comfort/validation"
#: the identified car parameters (with car-body accelerometers)
IDENTIFIED = "car/identified"
#: diagnostic_msgs/DiagnosticArray, absolute as ROS tools expect it
DIAGNOSTICS = "/diagnostics"


def bag_topic(topic: str) -> str:
    """``topic`` as recorded in the root namespace (absolute): ``comfort/profile`` ->
    ``/comfort/profile``."""
    return "/" + topic.lstrip("/")
