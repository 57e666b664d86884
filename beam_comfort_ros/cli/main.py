"""``beam-comfort``: the package's single command-line entry point.

Each subcommand lives in its own module of this package with ``register(subparsers)``, which
adds its parser and sets ``func`` (a callable taking the parsed arguments and returning the exit
code). Modules import heavy dependencies (rclpy, matplotlib) inside ``func`` only, so that
``beam-comfort --help`` and the ROS-free commands start fast.

Exit codes: 0 success; 1 the job ran but met bad data it could not use (a one-line error names
the file and the problem); 2 usage or parameter error; 130 interrupted (Ctrl-C); 143 ended
by SIGTERM (after the same clean-up as an interrupt).
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
import threading
from collections.abc import Sequence

from ..core.errors import BeamComfortError, ParameterError

SUBCOMMANDS = ("study", "figures", "synth", "replay", "play", "record", "monitor", "node",
               "demo", "campaign", "param")

EXIT_OK, EXIT_DATA, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
#: exit code after SIGTERM (128 + 15)
EXIT_TERMINATED = 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that a command cleans up as after Ctrl-C
    (temporary folders, child processes, a Dask cluster)."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated()

#: variables that set the thread count of numpy's BLAS (OpenBLAS reads them in this order)
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def one_blas_thread(environ: dict[str, str] | os._Environ[str] = os.environ) -> None:
    """Run numpy's BLAS on one thread unless the user chose a thread count.

    Some OpenBLAS builds (numpy 1.26's wheels) sum a matrix-vector product in another order
    with more threads, which moves the comfort index by an ulp; Dask workers run BLAS on one
    thread, so this keeps ``replay`` and ``campaign`` equal bit for bit on every stack (the
    products are small: one thread costs nothing). Effective only before numpy is imported,
    hence first in :func:`main`.
    """
    if not any(environ.get(name) for name in BLAS_THREAD_VARIABLES):
        environ["OPENBLAS_NUM_THREADS"] = "1"


_ROLE = re.compile(r":[a-z]+:`([^`]*)`")


def plain_text(doc: str) -> str:
    """reST of a docstring as a terminal shows it: ````x```` -> x, :role:`~a.b` -> b,
    :role:`text <target>` -> text, :role:`a.b` -> a.b."""
    def role(m: re.Match[str]) -> str:
        inner = m.group(1)
        if "<" in inner:
            return inner.split("<", 1)[0].strip()
        return inner[1:].rsplit(".", 1)[-1] if inner.startswith("~") else inner

    return _ROLE.sub(role, doc).replace("``", "")


def doc_summary(doc: str | None) -> str:
    """The first paragraph of a module docstring, as plain text for ``--help``."""
    return plain_text((doc or "").split("\n\n")[0]).strip()


def package_version() -> str:
    """The installed package's version (from its metadata)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("beam_comfort_ros")
    except PackageNotFoundError:  # pragma: no cover - running from a bare source tree
        return "unknown (not installed)"


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked for (the metadata
    lookup costs tens of milliseconds that no other command needs)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0,
                         help=help or "show program's version number and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        print(f"beam-comfort (beam_comfort_ros) {package_version()}")  # stdout, as argparse's
        parser.exit()


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The command's parser; ``only`` (a name in :data:`SUBCOMMANDS`) registers that
    subcommand alone, so that running it does not import the modules of the others."""
    parser = argparse.ArgumentParser(
        prog="beam-comfort",
        description="Ride-comfort estimation for railway cars: model studies, synthetic "
        "recordings, offline replay and the live ROS 2 node.",
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS if only is None else (only,):
        module = importlib.import_module(f"{__package__}.{name}")
        module.register(sub)
    return parser


def parse_command_line(argv: Sequence[str]) -> argparse.Namespace:
    """The parsed arguments of ``beam-comfort ARGV`` (not ``node``, whose arguments go to rclpy).

    The subcommand's own parser alone when ``argv`` names one (its usage and errors are the
    same); the whole parser for ``--help``, ``--version`` and anything else. ``record`` takes
    its options anywhere among its topics (``record OUT --quiet /a /b``): its parser parses
    intermixed, which argparse does not do through a parser with subcommands.
    """
    argv = list(argv)
    parser = build_parser(argv[0] if argv[:1] and argv[0] in SUBCOMMANDS else None)
    if argv[:1] == ["record"]:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        return sub.choices["record"].parse_intermixed_args(
            argv[1:], argparse.Namespace(command="record"))
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    one_blas_thread()
    if argv[:1] == ["node"]:
        # ROS arguments (--ros-args ...) go to rclpy untouched.
        try:
            from . import node

            return node.run_node(argv[1:])  # imports rclpy first: Ctrl-C may come
        except KeyboardInterrupt:
            return EXIT_INTERRUPTED
    try:
        args = parse_command_line(argv)  # imports the subcommands' modules: Ctrl-C may come
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    previous = (signal.signal(signal.SIGTERM, _on_sigterm)
                if threading.current_thread() is threading.main_thread() else None)
    try:
        return int(args.func(args) or 0)
    except Terminated:
        return EXIT_TERMINATED
    except ParameterError as exc:
        print(f"beam-comfort {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BeamComfortError as exc:
        print(f"beam-comfort {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_DATA
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
