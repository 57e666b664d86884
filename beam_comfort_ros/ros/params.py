"""ROS 2 parameters of the ``beam_comfort`` node, declared from :data:`core.params.PARAMETERS`.

Every parameter of the package is declared with a :class:`ParameterDescriptor` that carries its
description (with unit), its range (``FloatingPointRange`` / ``IntegerRange``), ``read_only``
where the table says so, and the choices or array lengths as ``additional_constraints``.

:class:`ParameterBinding` keeps the node's parameters and a validated :class:`Settings` in
step. The pre-set callback adds the parameters a change implies (comfort positions left at
their default follow ``car.length_m``). The on-set callback builds the candidate settings
from the current ones and the changed values (``Settings.replace``) and rejects the whole
change, with the :class:`~beam_comfort_ros.core.errors.ParameterError` text as the reason,
when it is invalid. The post-set callback hands the accepted settings to the node.
Parameters the package does not own
(``use_sim_time``, ``qos_overrides.*``, ...) are never rejected here.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.errors import ParameterError
from ..core.params import PARAMETERS, ParameterSpec, Settings

_TYPES: dict[str, int] = {
    "float": ParameterType.PARAMETER_DOUBLE,
    "int": ParameterType.PARAMETER_INTEGER,
    "bool": ParameterType.PARAMETER_BOOL,
    "str": ParameterType.PARAMETER_STRING,
    "float_array": ParameterType.PARAMETER_DOUBLE_ARRAY,
}

#: Extra constraints of the whole settings, stated on the parameters they involve.
_CROSS_CONSTRAINTS: dict[str, str] = {
    "comfort.positions_m": "every position must lie within [0, car.length_m]",
    "car.length_m": "must be at least the largest of comfort.positions_m",
    "estimation.window_s": "must be at least estimation.segment_s",
    "estimation.band_hz": "[low, high] with low < high",
    "track.omega_r_rad_m": "must be below track.omega_c_rad_m",
    "track.omega_c_rad_m": "must be above track.omega_r_rad_m",
    "structure.flexible_modes": "at least 1 unless structure.rigid is true",
}


def ros_type(spec: ParameterSpec) -> int:
    """The ``rcl_interfaces/ParameterType`` of a parameter of the table."""
    return _TYPES[spec.kind]


def descriptor_for(spec: ParameterSpec) -> ParameterDescriptor:
    """The ParameterDescriptor of one parameter: description, unit, range, constraints.

    Parameters
    ----------
    spec : ParameterSpec
        One entry of :data:`~beam_comfort_ros.core.params.PARAMETERS`.
    """
    unit = f" [{spec.unit}]" if spec.unit else ""
    constraints: list[str] = []
    d = ParameterDescriptor(
        name=spec.name,
        type=ros_type(spec),
        description=f"{spec.description}{unit}",
        read_only=spec.read_only,
    )
    lo, hi = spec.minimum, spec.maximum
    if spec.kind == "float" and lo is not None and hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                     step=0.0)]
        if spec.exclusive_minimum:
            constraints.append(f"must be > {lo:g}{unit}")
    elif spec.kind == "int" and lo is not None and hi is not None:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    if spec.kind == "float_array":
        n_lo, n_hi = spec.length
        count = f"{n_lo}" if n_lo == n_hi else f"{n_lo} to {n_hi}"
        constraints.append(f"{count} elements")
        if lo is not None and hi is not None:
            constraints.append(f"each element in [{lo:g}, {hi:g}]{unit}")
    if spec.choices:
        constraints.append("one of: " + ", ".join(spec.choices))
    if spec.name in _CROSS_CONSTRAINTS:
        constraints.append(_CROSS_CONSTRAINTS[spec.name])
    if spec.read_only:
        constraints.append("read-only: set it at start-up (params file or --ros-args -p)")
    d.additional_constraints = "; ".join(constraints)
    return d


def _ros_value(spec: ParameterSpec, value: Any) -> Any:
    """A table value as rclpy wants it for the declared type."""
    if spec.kind == "float":
        return float(value)
    if spec.kind == "float_array":
        return [float(v) for v in value]
    return value


def _widen_overrides(node: Node) -> None:
    """Let integer overrides of double parameters through (``length_m: 13`` in a YAML file).

    rclpy rejects a params-file value ``13`` for a double parameter as a type mismatch; a user
    means 13.0. Only the package's own parameters are touched.
    """
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        return
    for name, param in list(overrides.items()):
        spec = PARAMETERS.get(name)
        if spec is None:
            continue
        if spec.kind == "float" and param.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(param.value))
        elif spec.kind == "float_array" and param.type_ == Parameter.Type.INTEGER_ARRAY:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                        [float(v) for v in param.value])


def declare_all(node: Node, defaults: Settings | None = None) -> Settings:
    """Declare every parameter of the table on ``node`` and return the validated settings.

    The settings are ``defaults`` with the node's overrides (``--params-file``, ``-p``) of
    the package's parameters applied through :meth:`Settings.replace`, exactly as the offline
    tools read a params file (so, for example, comfort positions left at their default follow
    ``car.length_m``); every parameter is then declared with its value in those settings.
    Must be called before :class:`ParameterBinding` registers its callbacks.

    Raises
    ------
    ParameterError
        When the overrides do not make valid settings (a bad value or a cross-parameter
        check).
    """
    defaults = defaults if defaults is not None else Settings()
    _widen_overrides(node)
    overrides = getattr(node, "_parameter_overrides", None)
    if isinstance(overrides, dict):
        # an empty list in a params file arrives without a type (value None): the default
        given = {name: p.value for name, p in overrides.items()
                 if name in PARAMETERS and p.value is not None}
        settings = defaults.replace(given)
        node.declare_parameters(
            "",
            [(spec.name, _ros_value(spec, settings.get(spec.name)), descriptor_for(spec))
             for spec in PARAMETERS.values()],
            ignore_override=True,
        )
        return settings
    node.declare_parameters(
        "",
        [(spec.name, _ros_value(spec, defaults.get(spec.name)), descriptor_for(spec))
         for spec in PARAMETERS.values()],
    )
    return Settings.from_flat(current_values(node))


def current_values(node: Node) -> dict[str, Any]:
    """The node's values of the package's parameters, by contract name."""
    return {p.name: p.value for p in node.get_parameters(list(PARAMETERS))}


def settings_with(settings: Settings, parameters: Iterable[Parameter]) -> Settings:
    """``settings`` with the package's parameters among ``parameters`` changed.

    Raises
    ------
    ParameterError
        When the result is not valid.
    """
    changes = {p.name: p.value for p in parameters if p.name in PARAMETERS}
    if not changes:
        return settings
    return settings.replace(changes)


class ParameterBinding:
    """Validates parameter changes of a node against :class:`Settings` and applies them.

    Parameters
    ----------
    node : rclpy.node.Node
        The node whose parameters are already declared (see :func:`declare_all`).
    settings : Settings
        The settings matching the node's current parameter values.
    on_change : callable
        ``on_change(old, new)``, called from the post-set callback after an accepted change of
        at least one of the package's parameters.
    """

    def __init__(self, node: Node, settings: Settings,
                 on_change: Callable[[Settings, Settings], None]) -> None:
        self._node = node
        self._settings = settings
        self._on_change = on_change
        self._lock = threading.Lock()
        node.add_pre_set_parameters_callback(self._complete)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    @property
    def settings(self) -> Settings:
        """The settings currently in force."""
        with self._lock:
            return self._settings

    def _complete(self, parameters: list[Parameter]) -> list[Parameter]:
        """Add the parameters a change implies (positions that follow ``car.length_m``), so
        that the node's parameters keep matching its settings."""
        with self._lock:
            current = self._settings
        try:
            candidate = settings_with(current, parameters)
        except ParameterError:
            return parameters  # rejected with its reason by _validate
        named = {p.name for p in parameters}
        extra = [Parameter(name, value=_ros_value(spec, candidate.get(name)))
                 for name, spec in PARAMETERS.items()
                 if name not in named and candidate.get(name) != current.get(name)]
        return list(parameters) + extra

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        with self._lock:
            current = self._settings
        try:
            settings_with(current, parameters)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, parameters: list[Parameter]) -> None:
        with self._lock:
            old = self._settings
            try:
                new = settings_with(old, parameters)
            except ParameterError as exc:  # validated a moment ago; keep the old settings
                self._node.get_logger().error(f"parameter change not applied: {exc}")
                return
            self._settings = new
        if new != old:
            self._on_change(old, new)
