"""`beam-comfort study` (placeholder while the subcommand is being built)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="(not available yet)")
    p.set_defaults(func=lambda args: print("beam-comfort study: not available yet") or 2)
