"""``beam-comfort param list|get|set NAME [VALUE]``: the running node's parameters.

For machines where the package came from pip and ``ros2 param`` is not installed: the same
rclpy parameter services (``/<node>/list_parameters``, ``get_parameters``,
``set_parameters``) of the node named by ``--node`` (default ``beam_comfort``, with its
namespace if it has one: ``/car1/beam_comfort``).

``list`` prints the names, one a line; ``get NAME`` the value (strings as they are, numbers,
booleans and arrays as YAML/JSON); ``set NAME VALUE`` parses VALUE as YAML (``13.5``,
``true``, ``[0, 6.5, 13]``, ``viscous``), turns whole numbers into floats where the node holds a
double, and asks the node: a refused value prints the node's reason. Exit codes: 0 done; 1 the
node did not answer within ``--timeout``, does not have NAME, or refused the value; 2 usage.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .main import EXIT_DATA, EXIT_OK, doc_summary


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("param", help="list, get or set the running node's parameters",
                       description=doc_summary(__doc__))
    p.add_argument("action", choices=("list", "get", "set"), help="what to do")
    p.add_argument("name", nargs="?", metavar="NAME", help="parameter name (get, set)")
    p.add_argument("value", nargs="?", metavar="VALUE", help="new value, YAML (set)")
    p.add_argument("--node", default="beam_comfort", metavar="NAME",
                   help="the node, with its namespace if any (default beam_comfort)")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="wait up to S s for the node's parameter services (default 5)")
    p.set_defaults(func=run)


def node_path(name: str) -> str:
    """``"beam_comfort"`` -> ``"/beam_comfort"`` (the prefix of its services)."""
    return "/" + name.strip("/")


def parse_value(text: str, current: Any = None, name: str | None = None) -> Any:
    """VALUE of ``set`` as the node should get it: YAML, with whole numbers made floats where
    the current value is a float (or a list of floats).

    A number written with ``_`` (``1_3``), which YAML 1.1 reads as 13, stays the string
    ``'1_3'`` (:func:`~beam_comfort_ros.core.params.load_yaml`), as rcl reads it. For one
    of the package's parameters (``name`` in the contract table) the value is then converted
    as ``--set`` and the node's start values are (``1e1`` is 10.0); a value ``--set`` would
    refuse is sent as typed, and the node refuses it (:func:`local_reason` says why).

    Raises
    ------
    ParameterError
        ``text`` is not a YAML value.
    """
    import yaml

    from ..core.errors import ParameterError
    from ..core.params import PARAMETERS, load_yaml

    try:
        value = load_yaml(text)
    except yaml.YAMLError:
        raise ParameterError("VALUE", text, "is not a YAML value") from None
    if value is None:
        raise ParameterError("VALUE", text, "is empty")
    spec = PARAMETERS.get(name) if name is not None else None
    if spec is not None:
        try:
            typed = spec.coerce(value)
        except ParameterError:
            pass  # sent as typed: the node refuses it (and set says why, local_reason)
        else:
            return list(typed) if isinstance(typed, tuple) else typed
    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(current, list) and current and isinstance(current[0], float) \
            and isinstance(value, list) and all(isinstance(v, int | float) and not
                                                isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return value


def local_reason(name: str, text: str) -> str | None:
    """Why ``--set NAME=TEXT`` would refuse the value (None when it would not, or when
    ``name`` is not one of the package's parameters): added to the node's refusal, which
    for a value of the wrong type is rclpy's and names no rule."""
    from ..core.errors import ParameterError
    from ..core.params import PARAMETERS

    spec = PARAMETERS.get(name)
    if spec is None:
        return None
    try:
        spec.coerce(text)
    except ParameterError as exc:
        return str(exc)
    return None


def format_value(value: Any) -> str:
    """A value as ``get`` prints it."""
    if isinstance(value, str):
        return value
    return json.dumps(value)


def run(args: argparse.Namespace) -> int:
    from ..core.errors import ParameterError

    if args.action in ("get", "set") and not args.name:
        raise ParameterError("NAME", None, f"'{args.action}' needs a parameter name")
    if args.action == "set" and args.value is None:
        raise ParameterError("VALUE", None, "'set' needs a value")
    if args.action == "list" and args.name:
        raise ParameterError("NAME", args.name, "'list' takes no name")
    if args.action == "get" and args.value is not None:
        raise ParameterError("VALUE", args.value, "'get' takes no value")
    if not args.timeout > 0:
        raise ParameterError("--timeout", args.timeout, "must be > 0")
    return ParamClient(args).run()


class ParamClient:
    """One request to the node's parameter services (see the module docstring)."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.node_name = node_path(args.node)

    def _fail(self, message: str) -> int:
        print(f"beam-comfort param: error: {message}", file=sys.stderr)
        return EXIT_DATA

    def run(self) -> int:
        from rclpy.parameter_client import AsyncParameterClient

        from ..ros.session import tool_session
        from .main import EXIT_INTERRUPTED

        try:
            with tool_session("beam_comfort_param") as (node, executor):
                # its service clients go with the session's node
                client = AsyncParameterClient(node, self.node_name)
                if not self._wait(client, executor):
                    return self._fail(
                        f"node {self.node_name} did not answer within {self.args.timeout:g} s "
                        f"(no {self.node_name}/list_parameters service: is it running, on "
                        "this ROS_DOMAIN_ID?)")
                return self._act(client, executor)
        except KeyboardInterrupt:
            return EXIT_INTERRUPTED

    def _wait(self, client: Any, executor: Any) -> bool:
        import time

        deadline = time.monotonic() + self.args.timeout
        while time.monotonic() < deadline:
            if client.services_are_ready():
                return True
            executor.spin_once(timeout_sec=0.05)
        return bool(client.services_are_ready())

    def _call(self, future: Any, executor: Any, what: str) -> Any:
        executor.spin_until_future_complete(future, timeout_sec=self.args.timeout)
        if not future.done() or future.result() is None:
            raise TimeoutError(f"{self.node_name} did not answer {what} within "
                               f"{self.args.timeout:g} s")
        return future.result()

    def _names(self, client: Any, executor: Any) -> list[str]:
        response = self._call(client.list_parameters(), executor, "list_parameters")
        return sorted(response.result.names)

    def _get(self, client: Any, executor: Any, name: str) -> Any:
        from rclpy.parameter import parameter_value_to_python

        response = self._call(client.get_parameters([name]), executor, "get_parameters")
        return parameter_value_to_python(response.values[0]) if response.values else None

    def _unknown(self, name: str, names: list[str]) -> int:
        import difflib

        close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
        return self._fail(f"node {self.node_name} has no parameter '{name}'{hint}")

    def _act(self, client: Any, executor: Any) -> int:
        from rclpy.parameter import Parameter

        try:
            names = self._names(client, executor)
            if self.args.action == "list":
                for name in names:
                    print(name)
                return EXIT_OK
            name = self.args.name
            if name not in names:
                return self._unknown(name, names)
            current = self._get(client, executor, name)
            if self.args.action == "get":
                print(format_value(current))
                return EXIT_OK
            value = parse_value(self.args.value, current, name)
            try:
                param = Parameter(name, value=value)
            except (TypeError, ValueError) as exc:
                return self._fail(f"{name}={self.args.value}: cannot be a parameter: {exc}")
            response = self._call(client.set_parameters([param]), executor, "set_parameters")
        except TimeoutError as exc:
            return self._fail(str(exc))
        result = response.results[0]
        if not result.successful:
            why = local_reason(name, self.args.value)
            return self._fail(f"node {self.node_name} refused {name}={self.args.value}: "
                              f"{result.reason or 'no reason given'}"
                              + ("" if why is None or why in (result.reason or "")
                                 else f" ({why})"))
        print(f"{name} = {format_value(value)}")
        return EXIT_OK
