"""`beam-comfort replay` (placeholder while the subcommand is being built)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="(not available yet)")
    p.set_defaults(func=lambda args: print("beam-comfort replay: not available yet") or 2)
