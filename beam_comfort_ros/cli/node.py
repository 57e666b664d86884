"""``beam-comfort node [--params FILE] [--set NAME=VALUE]... [--ros-args ...]``: the live node.

Everything after ``--ros-args`` goes to rclpy untouched (``-p NAME:=VALUE``,
``--params-file FILE``, ``-r FROM:=TO``, ``-r __ns:=/train1``). ``--params FILE`` and
``--set NAME=VALUE`` are shorthands for ``--ros-args --params-file FILE`` and
``--ros-args -p NAME:=VALUE``. ``--executor events|single`` picks the rclpy executor
(:mod:`beam_comfort_ros.ros.executors`). Runs until SIGINT or SIGTERM; exit code 130 after SIGINT
(interrupted), 0 after SIGTERM, 2 for invalid parameters; the shutdown is clean in each case.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..ros.executors import DEFAULT_EXECUTOR, EXECUTORS

DESCRIPTION = (
    "Run the beam_comfort ROS 2 node: subscribes journal_box/front/imu, journal_box/rear/imu "
    "(sensor_msgs/Imu) and speed (geometry_msgs/TwistStamped); publishes comfort/profile and "
    "track/estimate (sensor_msgs/JointState) and /diagnostics. Arguments after --ros-args go "
    "to ROS (for example: --ros-args --params-file config/comfort.yaml -p "
    "use_sim_time:=true -r __ns:=/car1)."
)


def _parser(prog: str = "beam-comfort node") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    _add_arguments(p)
    return p


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE",
                   help="ROS 2 params file (same as --ros-args --params-file FILE)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="set one parameter (same as --ros-args -p NAME:=VALUE); repeatable")
    p.add_argument("--executor", choices=EXECUTORS, default=DEFAULT_EXECUTOR,
                   help="rclpy executor: 'events' (rclpy.experimental.EventsExecutor, the "
                   "default: carries the highest input rate) or 'single' "
                   "(SingleThreadedExecutor); default %(default)s")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("node", help="run the live ROS 2 node", description=DESCRIPTION)
    _add_arguments(p)
    p.add_argument("ros_args", nargs=argparse.REMAINDER,
                   help="--ros-args ... (passed to ROS)")
    p.set_defaults(func=lambda args: run_node(_rebuild(args)))


def _rebuild(args: argparse.Namespace) -> list[str]:
    out: list[str] = []
    if args.params:
        out += ["--params", args.params]
    for item in args.set:
        out += ["--set", item]
    out += ["--executor", args.executor]
    return out + list(args.ros_args or [])


def _split(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Own arguments and ROS arguments (from the first ``--ros-args`` on)."""
    argv = list(argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return argv, []


def run_node(argv: Sequence[str]) -> int:
    """Parse the own options, turn them into ROS arguments and run the node."""
    from ..core.errors import ParameterError
    from ..core.params import load_params_file, parse_assignment

    own, ros = _split(argv)
    args = _parser().parse_args(own)
    extra: list[str] = []
    try:
        if args.params:
            load_params_file(args.params)  # a clear error before ROS reads it
            extra += ["--params-file", args.params]
        for item in args.set:
            name, value = parse_assignment(item)
            extra += ["-p", f"{name}:={value}"]
    except ParameterError as exc:
        print(f"beam-comfort node: error: {exc}", file=sys.stderr)
        return 2
    if extra:
        ros = ["--ros-args", *extra, *ros[1:]]
    from ..ros.node import main

    return main(["beam-comfort-node", *ros], executor=args.executor)
