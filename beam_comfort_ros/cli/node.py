"""`beam-comfort node` (placeholder while the subcommand is being built)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("node", help="(not available yet)")
    p.set_defaults(func=lambda args: print("beam-comfort node: not available yet") or 2)


def run_node(argv):
    print("not available yet")
    return 2
