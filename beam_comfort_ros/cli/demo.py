"""``beam-comfort demo [--out DIR]``: the paper's car at 300 km/h on an ORE-mid track.

Prints the predicted comfort profile (position, c_I, EN 12299 class) and writes the paper's
figures to ``DIR/figures``. :func:`format_profile_table` and :func:`print_profile` are the
reusable parts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

from ..core.params import Settings

DEMO_SPEED_MPS = 300.0 / 3.6


def format_profile_table(positions_m: list[float] | tuple[float, ...],
                         comfort_index: list[float] | tuple[float, ...],
                         title: str = "", extra: dict[str, list[float]] | None = None) -> str:
    """Text table of a comfort profile: position, c_I, EN 12299 class.

    Parameters
    ----------
    positions_m, comfort_index : sequence of float
        Positions (m) and c_I at each.
    title : str
        Optional first line.
    extra : dict, optional
        More c_I columns (for example ``{"c_I measured PSD": [...]}``), shown after c_I.
    """
    from ..core.weighting import comfort_class

    extra = extra or {}
    head = f"{'x [m]':>8} {'c_I':>8} " + "".join(f"{k:>18} " for k in extra) + "EN 12299 class"
    lines = [title] if title else []
    lines += [head, "-" * len(head)]
    for i, (x, c) in enumerate(zip(positions_m, comfort_index, strict=True)):
        cols = "".join(f"{v[i]:18.3f} " for v in extra.values())
        lines.append(f"{x:8.3f} {c:8.3f} {cols}{comfort_class(c)}")
    lines.append("c_I = 6 x rms of the W_b-weighted vertical acceleration (m/s^2); the paper's "
                 "index, not EN 12299 N_MV.")
    return "\n".join(lines)


def print_profile(positions_m: list[float] | tuple[float, ...],
                  comfort_index: list[float] | tuple[float, ...], title: str = "",
                  stream: TextIO | None = None, **kwargs: object) -> None:
    """Print :func:`format_profile_table` to ``stream`` (standard output by default)."""
    print(format_profile_table(positions_m, comfort_index, title, **kwargs),  # type: ignore
          file=stream if stream is not None else sys.stdout)


def demo_settings() -> Settings:
    """The paper's Table 1 car (f3 = 8 Hz, eta = 0.01) at 300 km/h on ORE mid."""
    return Settings().replace({"speed.fixed_mps": DEMO_SPEED_MPS, "track.a_v_m_rad": 6.0e-7})


def run_model_demo(out_dir: Path | None, stream: TextIO | None = None) -> int:
    """Print the demo profile and write the figures to ``out_dir / "figures"``."""
    from ..core.model import comfort_profile

    settings = demo_settings()
    profile = comfort_profile(settings)
    print_profile(profile.positions_m, profile.comfort_index,
                  title="Predicted comfort, paper's car (l = 13 m, m = 13 370 kg, f_b = 1.3 Hz, "
                  "f3 = 8 Hz, eta = 0.01), 300 km/h, ORE mid (A_v = 0.6 um rad)",
                  stream=stream)
    if out_dir is not None:
        from .figures import write_figures

        fig_dir = Path(out_dir) / "figures"
        written = write_figures(fig_dir)
        print(f"wrote {len(written)} figures to {fig_dir}", file=stream or sys.stdout)
    return 0


def run(args: argparse.Namespace) -> int:
    return run_model_demo(Path(args.out) if args.out else None)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="predicted comfort of the paper's car and its figures",
                       description="Print the predicted comfort profile of the paper's car "
                       "at 300 km/h on an ORE-mid track and write the paper's figures.")
    p.add_argument("--out", metavar="DIR", default="out/demo",
                   help="output directory (figures go to DIR/figures; default out/demo)")
    p.set_defaults(func=run)
