"""``beam-comfort study``: sweep one numeric parameter of the car-body model.

``beam-comfort study PARAM START STOP STEP [--set NAME=VALUE]... [--positions X,...]
[--json FILE] [--plot FILE.png]`` prints a table of c_I per position for each value of PARAM
(START to STOP inclusive, by STEP), and optionally writes it as JSON
``{"parameter", "values", "positions_m", "comfort_index", "settings"}`` and as a PNG plot.

The model is cached by its own parameters, so sweeping the speed or the track (A_v, Omega_c,
Omega_r) reuses one model and costs one matrix-vector product per value.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from ..core.errors import ParameterError
from ..core.params import PARAMETERS, Settings, parse_assignment

NUMERIC_KINDS = ("float", "int")
MAX_VALUES = 100_000
#: parameter groups the predicted comfort profile depends on (with ``speed.fixed_mps``); the
#: others (``estimation.*``, ``publish_period_s``) shape the online estimation only
MODEL_GROUPS = ("car", "suspension", "structure", "track", "comfort")
#: why a parameter of :data:`MODEL_GROUPS` still leaves c_I unchanged
NO_EFFECT = {
    "structure.storage_modulus_pa": "the model takes the bending stiffness E_r I from "
    "structure.first_bending_frequency_hz and the mass, and the viscous term nu I from "
    "E_r I as well, so E_r cancels",
    "comfort.n_mv_window_s": "it is the window of the EN 12299 N_MV of the car-body "
    "accelerometers, not part of the c_I prediction",
}


@dataclass(frozen=True)
class StudyResult:
    """One sweep: c_I per position (inner) per value (outer)."""

    parameter: str
    values: tuple[float, ...]
    positions_m: tuple[float, ...]
    comfort_index: tuple[tuple[float, ...], ...]
    settings: Settings

    def to_json(self) -> dict:
        return {
            "parameter": self.parameter,
            "values": list(self.values),
            "positions_m": list(self.positions_m),
            "comfort_index": [list(row) for row in self.comfort_index],
            "settings": self.settings.to_flat(),
        }


def numeric_parameters() -> list[str]:
    """Names of the parameters ``study`` can sweep."""
    return [n for n, s in PARAMETERS.items() if s.kind in NUMERIC_KINDS]


def enters_prediction(parameter: str) -> bool:
    """Whether ``parameter`` changes :func:`~beam_comfort_ros.core.model.comfort_profile`."""
    if parameter in NO_EFFECT:
        return False
    return parameter.split(".", 1)[0] in MODEL_GROUPS or parameter == "speed.fixed_mps"


def no_effect_note(parameter: str) -> str | None:
    """What to tell a user sweeping a parameter that leaves c_I unchanged, else None."""
    if enters_prediction(parameter):
        return None
    why = NO_EFFECT.get(parameter, "it shapes the online estimation only (see its effect "
                        f"with `beam-comfort replay BAG --set {parameter}=VALUE`)")
    return f"{parameter} does not change the predicted c_I, which is the same for every " \
        f"value: {why}"


def sweep_values(parameter: str, start: float, stop: float, step: float) -> list[float]:
    """START, START + STEP, ... up to STOP inclusive (to 1e-9 of a step)."""
    spec = PARAMETERS.get(parameter)
    if spec is None:
        raise ParameterError("PARAM", parameter, "unknown parameter; numeric ones: "
                             + ", ".join(numeric_parameters()))
    if spec.kind not in NUMERIC_KINDS:
        raise ParameterError("PARAM", parameter, f"is a {spec.kind} parameter, not numeric, "
                             "and cannot be swept; numeric ones: "
                             + ", ".join(numeric_parameters()))
    for name, v in (("START", start), ("STOP", stop), ("STEP", step)):
        if not math.isfinite(v):
            raise ParameterError(name, v, "must be a finite number")
    if step == 0.0 or (stop - start) * step < 0.0:
        raise ParameterError("STEP", step, f"must be non-zero and lead from START={start:g} "
                             f"to STOP={stop:g}")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > MAX_VALUES:
        raise ParameterError("STEP", step, f"gives {count} values (at most {MAX_VALUES})")
    values = [start + i * step for i in range(count)]
    # tidy binary round-off such as 0.30000000000000004 without moving a value noticeably
    values = [float(f"{v:.12g}") for v in values]
    if spec.kind == "int":
        if any(not float(v).is_integer() for v in values):
            raise ParameterError(parameter, values, "is an integer parameter: START and STEP "
                                 "must be whole numbers")
        values = [int(v) for v in values]
    return values


def run_study(settings: Settings, parameter: str, values: list[float],
              progress_stream: TextIO | None = None) -> StudyResult:
    """c_I at ``settings.comfort.positions_m`` for each value of ``parameter``.

    Every value is validated through :meth:`Settings.replace` (a bad value raises
    :class:`ParameterError` naming it).
    """
    from ..core.model import comfort_profile
    from .progress import Progress

    rows = []
    with Progress(len(values), f"study {parameter}", stream=progress_stream) as bar:
        for i, value in enumerate(values):
            swept = settings.replace({parameter: value})
            rows.append(tuple(comfort_profile(swept).comfort_index))
            bar.update(i + 1)
    return StudyResult(parameter, tuple(values), tuple(settings.comfort.positions_m),
                       tuple(rows), settings)


def format_table(result: StudyResult) -> str:
    """Fixed-width text table: the value, then c_I at each position."""
    unit = PARAMETERS[result.parameter].unit
    head = f"{result.parameter}" + (f" [{unit}]" if unit else "")
    cols = [f"x={x:g}m" for x in result.positions_m]
    width = max(12, len(head))
    lines = ["c_I (6 x rms W_b-weighted acceleration, m/s^2) per position",
             head.ljust(width) + " " + " ".join(c.rjust(9) for c in cols)]
    for value, row in zip(result.values, result.comfort_index, strict=True):
        lines.append(f"{value:<{width}.6g} " + " ".join(f"{c:9.4f}" for c in row))
    return "\n".join(lines)


def plot_study(result: StudyResult, path: Path) -> None:
    """PNG of c_I versus the swept parameter, one curve per position."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unit = PARAMETERS[result.parameter].unit
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=110)
    for j, x in enumerate(result.positions_m):
        ax.plot(result.values, [row[j] for row in result.comfort_index], label=f"x = {x:g} m")
    ax.set_xlabel(result.parameter + (f" [{unit}]" if unit else " [-]"))
    ax.set_ylabel("comfort index c_I [m/s²]")
    ax.set_title(f"c_I versus {result.parameter}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=2 if len(result.positions_m) > 5 else 1)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _positions(text: str) -> list[float]:
    items = [t for t in (p.strip() for p in text.split(",")) if t]
    try:
        return [float(t) for t in items]
    except ValueError:
        raise ParameterError("--positions", text, "must be comma-separated numbers (m)") from None


def run(args: argparse.Namespace) -> int:
    changes: dict[str, str | list[float]] = {}
    for text in args.set or []:
        name, value = parse_assignment(text)
        changes[name] = value
    if args.positions is not None:
        changes["comfort.positions_m"] = _positions(args.positions)
    settings = Settings().replace(changes)
    values = sweep_values(args.parameter, args.start, args.stop, args.step)
    settings.replace({args.parameter: values[0]})  # fail fast on a bad first value
    note = no_effect_note(args.parameter)
    if note is not None:
        print(f"beam-comfort study: note: {note}", file=sys.stderr)
    result = run_study(settings, args.parameter, values)
    print(format_table(result))
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result.to_json(), indent=1) + "\n")
        print(f"wrote {path}", file=sys.stderr)
    if args.plot:
        path = Path(args.plot)
        path.parent.mkdir(parents=True, exist_ok=True)
        plot_study(result, path)
        print(f"wrote {path}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "study", help="sweep one numeric model parameter and tabulate c_I along the car",
        description="Sweep PARAM from START to STOP (inclusive) by STEP and print the comfort "
        "index c_I at each position. PARAM is any numeric parameter name of the node, e.g. "
        "structure.first_bending_frequency_hz, speed.fixed_mps, track.a_v_m_rad.")
    p.add_argument("parameter", metavar="PARAM", help="parameter to sweep (contract name)")
    p.add_argument("start", metavar="START", type=float)
    p.add_argument("stop", metavar="STOP", type=float)
    p.add_argument("step", metavar="STEP", type=float)
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="fix another parameter (repeatable)")
    p.add_argument("--positions", metavar="X,...",
                   help="positions along the car, m (default comfort.positions_m)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="write a PNG plot")
    p.set_defaults(func=run)
