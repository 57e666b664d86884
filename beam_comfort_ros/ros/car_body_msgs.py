"""The car-body outputs as ``sensor_msgs/JointState``: ``comfort/validation`` and
``car/identified``.

``comfort/validation``
    ``name[i]`` = ``"x=<x>m"`` (car-body channel i), ``position[i]`` = x (m),
    ``effort[i]`` = measured c_I, ``velocity[i]`` = predicted c_I (NaN where not
    available); header stamp = the output stamp; frame ``car_body``.
``car/identified``
    Stamped named values: ``name`` = the four identified parameters
    (``structure.first_bending_frequency_hz``, ``structure.loss_factor``,
    ``suspension.bounce_frequency_hz``, ``suspension.damping_ratio``), then
    ``<name>_low`` and ``<name>_high`` for each (the 95 % interval), in that order;
    ``position`` = the values (NaN for a parameter that is not identifiable); frame
    ``car_body``.

No rclpy at import: the fields are built as :class:`~.conversions.JointStateFields`, which
make either a message object or CDR bytes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..core import topics
from ..core.car_body import CarBodyOutput
from ..core.identification import IDENTIFIED, Identification
from .conversions import PROFILE_FRAME_ID, JointStateFields, position_name, split_seconds

VALIDATION_TOPIC = topics.VALIDATION
IDENTIFIED_TOPIC = topics.IDENTIFIED
#: names of ``car/identified``, in order
IDENTIFIED_NAMES: tuple[str, ...] = (*IDENTIFIED, *(f"{n}_low" for n in IDENTIFIED),
                                     *(f"{n}_high" for n in IDENTIFIED))


def validation_fields(out: CarBodyOutput, frame_id: str = PROFILE_FRAME_ID
                      ) -> JointStateFields:
    """The ``comfort/validation`` JointState of one car-body output."""
    sec, nanosec = split_seconds(out.stamp_s)
    x = np.asarray(out.positions_m, dtype=float)
    return JointStateFields(sec, nanosec, frame_id, tuple(position_name(v) for v in x),
                            tuple(x.tolist()),
                            tuple(np.asarray(out.comfort_index_predicted, float).tolist()),
                            tuple(np.asarray(out.comfort_index_measured, float).tolist()))


def identified_values(ident: Identification | None) -> dict[str, float]:
    """The named values of ``car/identified`` (all NaN before the first fit)."""
    out = {n: math.nan for n in IDENTIFIED_NAMES}
    if ident is not None:
        for v in ident.values:
            out[v.name], out[f"{v.name}_low"], out[f"{v.name}_high"] = v.value, v.low, v.high
    return out


def identified_fields(stamp_s: float, ident: Identification | None,
                      frame_id: str = PROFILE_FRAME_ID) -> JointStateFields:
    """The ``car/identified`` JointState."""
    sec, nanosec = split_seconds(stamp_s)
    values = identified_values(ident)
    return JointStateFields(sec, nanosec, frame_id, IDENTIFIED_NAMES,
                            tuple(values[n] for n in IDENTIFIED_NAMES))


def validation_from_msg(msg: Any) -> tuple[list[float], list[float], list[float]]:
    """``(positions, measured, predicted)`` of a ``comfort/validation`` message."""
    return list(msg.position), list(msg.effort), list(msg.velocity)


def identified_from_msg(msg: Any) -> dict[str, float]:
    """Named values of a ``car/identified`` message."""
    return {str(n): float(v) for n, v in zip(msg.name, msg.position, strict=False)}
