"""`beam-comfort demo` (placeholder while the subcommand is being built)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="(not available yet)")
    p.set_defaults(func=lambda args: print("beam-comfort demo: not available yet") or 2)
