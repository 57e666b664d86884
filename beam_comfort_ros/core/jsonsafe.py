"""Numbers for reports: NaN and infinities as "no value" (None), numpy as plain Python."""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["finite_or_none", "json_safe"]

JsonValue = None | bool | int | float | str | list["JsonValue"] | dict[str, "JsonValue"]


def finite_or_none(value: object) -> float | None:
    """``float(value)``, or None for None, NaN, +-inf and what is not a number."""
    if value is None or isinstance(value, str):
        return None
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def json_safe(value: object) -> JsonValue:
    """``value`` for ``json.dumps(..., allow_nan=False)``: NaN/inf -> None, numpy arrays and
    scalars -> lists and Python numbers, mappings and sequences recursively, anything else
    that is not a number -> its ``str``."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    tolist = getattr(value, "tolist", None)
    if tolist is not None:
        return json_safe(tolist())
    if isinstance(value, bool) or value is None or isinstance(value, str | int):
        return value
    number = finite_or_none(value)
    if number is None:
        try:
            float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return str(value)
    return number
