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

Start values (``--params-file``, ``-p``, ``parameter_overrides``) are read with rclpy's public
API only (:func:`start_values`); a params file written for other nodes is reported in the
node's log (:func:`foreign_params_files`) instead of being ignored without a word. rclpy keeps
the overrides of parameters nobody declares without a word, so the names the ROS arguments
give the node (``--params-file``, ``-p``) are checked against the package's parameters
(:func:`check_overrides`), with the rule of the offline ``--params``.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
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
from ..core.params import (
    CROSS_RULES,
    PARAMETERS,
    ParameterSpec,
    Settings,
    check_node_assignment,
    check_node_params_file,
    node_pattern,
)

_TYPES: dict[str, int] = {
    "float": ParameterType.PARAMETER_DOUBLE,
    "int": ParameterType.PARAMETER_INTEGER,
    "bool": ParameterType.PARAMETER_BOOL,
    "str": ParameterType.PARAMETER_STRING,
    "float_array": ParameterType.PARAMETER_DOUBLE_ARRAY,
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
    if spec.name in CROSS_RULES:
        constraints.append(CROSS_RULES[spec.name])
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


def _widened(spec: ParameterSpec, value: Any) -> Any:
    """An integer start value of a double parameter as a double (``length_m: 13`` in a YAML
    file or ``-p car.length_m:=13``: a user means 13.0); anything else as it is."""
    if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if (spec.kind == "float_array" and isinstance(value, list | tuple) and value
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        return [float(v) for v in value]
    return value


def start_values(node: Node) -> dict[str, Any]:
    """The start values given to ``node`` for the package's parameters, by contract name.

    These are rclpy's parameter overrides (``--params-file``, ``-p``, the ``parameter_overrides``
    argument of the node), read through the public API: each parameter is declared with
    ``dynamic_typing`` and no value, so that rclpy gives it its override whatever the type (or
    leaves it unset when there is none), read, and undeclared again. Integers given for double
    parameters are widened (see :func:`_widened`). Parameters already declared on the node
    (``automatically_declare_parameters_from_overrides``) are read and undeclared too.
    rclpy publishes no event for an undeclared parameter, so ``/parameter_events`` shows each
    parameter of the package as new twice at start-up, the second time with its final value.
    """
    given: dict[str, Any] = {}
    for name in PARAMETERS:
        if node.has_parameter(name):
            param = node.get_parameter(name)
        else:
            param = node.declare_parameter(name, None, ParameterDescriptor(dynamic_typing=True))
        node.undeclare_parameter(name)
        if param.type_ != Parameter.Type.NOT_SET:
            given[name] = param.value
    return {name: _widened(PARAMETERS[name], value) for name, value in given.items()}


def declare_all(node: Node, defaults: Settings | None = None,
                args: Sequence[str] | None = None) -> Settings:
    """Declare every parameter of the table on ``node`` and return the validated settings.

    The settings are ``defaults`` with the node's start values (:func:`start_values`) of the
    package's parameters applied through :meth:`Settings.replace`, exactly as the offline
    tools read a params file (so, for example, comfort positions left at their default follow
    ``car.length_m``); every parameter is then declared with its value in those settings.
    Must be called before :class:`ParameterBinding` registers its callbacks.

    ``args`` are the command-line arguments rclpy was given for the node (the global ones and
    the node's ``cli_args``); each ``--params-file`` among them that holds parameters for other
    nodes only is reported as a warning in the node's log (:func:`foreign_params_files`), and
    the names they give the node are checked first (:func:`check_overrides`).

    Raises
    ------
    ParameterError
        When the arguments give the node a name that is not a parameter of the package, or the
        start values do not make valid settings (a bad value or a cross-parameter check; the
        message names the arguments that gave the value).
    """
    defaults = defaults if defaults is not None else Settings()
    given: dict[str, list[str]] = {}
    if args:
        fqn = node.get_fully_qualified_name()
        for warning in foreign_params_files(fqn, params_files(args)):
            node.get_logger().warning(warning)
        given = check_overrides(fqn, args)
    try:
        settings = defaults.replace(start_values(node))
    except ParameterError as exc:
        if exc.name not in given:
            raise
        raise ParameterError(exc.name, exc.value,
                             f"{exc.reason} (given by {', '.join(given[exc.name])})") from None
    node.declare_parameters(
        "",
        [(spec.name, _ros_value(spec, settings.get(spec.name)), descriptor_for(spec))
         for spec in PARAMETERS.values()],
        ignore_override=True,
    )
    return settings


def node_arguments(global_args: Sequence[str] | None,
                   node_kwargs: Mapping[str, Any]) -> list[str]:
    """The command-line arguments rclpy applies to a node made with ``node_kwargs``.

    The global ones, ``global_args`` (``sys.argv`` when None, as ``rclpy.init`` takes them),
    unless ``use_global_arguments=False``; then the node's own ``cli_args``.
    """
    out: list[str] = []
    if node_kwargs.get("use_global_arguments", True):
        out += list(sys.argv if global_args is None else global_args)
    return out + list(node_kwargs.get("cli_args") or [])


#: ROS arguments that take a value (the next argument), by their short and long spellings
_ROS_VALUE_FLAGS = frozenset({"-p", "--param", "--params-file", "-r", "--remap", "-e",
                              "--enclave", "--log-level", "--log-config-file",
                              "--log-file-name"})
#: the ROS arguments that give a node start values
_OVERRIDE_FLAGS = ("-p", "--param", "--params-file")


def ros_overrides(args: Sequence[str]) -> list[tuple[str, str]]:
    """``(flag, value)`` of each ``--params-file FILE``, ``-p NAME:=VALUE`` and ``--param
    NAME:=VALUE`` among the ROS arguments of a command line, in order.

    ROS arguments are those between ``--ros-args`` and the next ``--`` (or the end); the value
    of a flag that takes one (``-r FROM:=TO``, ...) is skipped.
    """
    out: list[tuple[str, str]] = []
    in_ros = False
    items = list(args)
    i = 0
    while i < len(items):
        item = items[i]
        if item == "--ros-args":
            in_ros = True
        elif item == "--":
            in_ros = False
        elif in_ros and item in _ROS_VALUE_FLAGS and i + 1 < len(items):
            if item in _OVERRIDE_FLAGS:
                out.append((item, items[i + 1]))
            i += 1
        i += 1
    return out


def params_files(args: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths among the ROS arguments of a command line."""
    return [value for flag, value in ros_overrides(args) if flag == "--params-file"]


def check_overrides(node_fqn: str, args: Sequence[str]) -> dict[str, list[str]]:
    """Check the names of the start values ``args`` give the node ``node_fqn``.

    Every ``--params-file`` section that applies to the node (its fully qualified name,
    wildcards) and every ``-p``/``--param`` for it is checked with the rule of the offline
    ``--params`` (:func:`~beam_comfort_ros.core.params.check_node_params_file`,
    :func:`~beam_comfort_ros.core.params.check_node_assignment`): rclpy keeps an override of a
    parameter nobody declares without a word, so a misspelt name would leave its parameter at
    the default.

    Returns
    -------
    dict
        For each parameter of the package the arguments give, the arguments that give it
        (``-p='car.length_m:=-5'``, ``--params-file='car.yaml'``), to name them when its
        value is refused.

    Raises
    ------
    ParameterError
        A name that is not a parameter of the package (with the closest names), or a params
        file that cannot be read, naming the argument.
    """
    given: dict[str, list[str]] = {}
    for flag, value in ros_overrides(args):
        if flag == "--params-file":
            names = list(check_node_params_file(value, node_fqn, flag))
        else:
            name = check_node_assignment(value, node_fqn, flag)
            names = [] if name is None else [name]
        for name in names:
            if name in PARAMETERS:
                given.setdefault(name, []).append(f"{flag}={value!r}")
    return given


def foreign_params_files(node_name: str, files: Iterable[str | Path]) -> list[str]:
    """Warnings for the params files among ``files`` that hold no parameters for the node.

    ``node_name`` is the node's fully qualified name (``/beam_comfort``, ``/ns/beam_comfort``).
    A file whose top-level keys (node names, wildcards) none match it is named in a warning
    with the node names it holds: rclpy takes nothing from such a file, without a word.
    Unreadable files are left to rclpy, which refuses them when the node starts.
    """
    import yaml

    warnings: list[str] = []
    for path in files:
        try:
            doc = yaml.safe_load(Path(path).read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError):
            continue
        if not isinstance(doc, dict) or not doc:
            continue
        keys = [str(key) for key in doc]
        if any(node_pattern(key).fullmatch(node_name) for key in keys):
            continue
        warnings.append(f"params file {path} holds parameters for {', '.join(keys)}, none for "
                        f"this node ({node_name}): its values are not used (write them under "
                        f"'{node_name}:' or '/**:')")
    return warnings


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
