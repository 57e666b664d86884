"""``beam-comfort study``: sweep one numeric parameter of the car-body model.

``beam-comfort study PARAM START STOP STEP [--set NAME=VALUE]... [--positions X,...]
[--json FILE] [--plot FILE.png]`` prints a table of c_I per position for each value of PARAM
(START to STOP inclusive, by STEP), and optionally writes it as JSON
``{"parameter", "values", "positions_m", "comfort_index", "settings"}`` and as a plot (its
format from the extension of FILE, :data:`PLOT_FORMATS`; PNG for a name without one). Both
output files are checked before anything is computed.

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
from typing import Any, TextIO

from ..core.errors import BagError, ParameterError
from ..core.params import (
    PARAMETERS,
    Settings,
    UnknownParameterError,
    default_positions_m,
    parse_assignment,
)

NUMERIC_KINDS = ("float", "int")
#: formats of ``--plot`` when matplotlib does not say (``pgf`` needs LaTeX and is never one)
DEFAULT_PLOT_FORMATS = ("eps", "jpeg", "jpg", "pdf", "png", "ps", "svg", "svgz", "tif", "tiff",
                        "webp")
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
    """One sweep: c_I per position (inner) per value (outer).

    ``positions_m`` holds the positions of each value (inner) per value (outer): they differ
    from value to value when the sweep over ``car.length_m`` moves positions left at their
    default (9 points from 0 to l) with each length. A position beyond a shorter car has c_I
    NaN there.
    """

    parameter: str
    values: tuple[float, ...]
    positions_m: tuple[tuple[float, ...], ...]
    comfort_index: tuple[tuple[float, ...], ...]
    settings: Settings

    @property
    def positions_vary(self) -> bool:
        """Whether the positions differ between values (they follow the car length)."""
        return any(p != self.positions_m[0] for p in self.positions_m)

    @property
    def relative_positions(self) -> tuple[float, ...]:
        """x / l of the positions (the same for every value when they follow the length)."""
        length = float(self.values[0]) if self.parameter == "car.length_m" \
            else self.settings.car.length_m
        return tuple(round(x / length, 12) for x in self.positions_m[0])

    def to_json(self) -> dict:
        doc: dict[str, object] = {
            "parameter": self.parameter,
            "values": list(self.values),
            "positions_m": [list(p) for p in self.positions_m] if self.positions_vary
            else list(self.positions_m[0]),
            "comfort_index": [[c if math.isfinite(c) else None for c in row]
                              for row in self.comfort_index],
            "settings": self.settings.to_flat(),
        }
        if self.positions_vary:
            doc["positions_relative"] = list(self.relative_positions)
            doc["positions_follow_length"] = True
        return doc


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
        raise UnknownParameterError(parameter, numeric_parameters())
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
    :class:`ParameterError` naming it). Sweeping ``car.length_m``: positions left at their
    default follow each length; explicit positions beyond a length get c_I NaN at it.
    """
    from ..core.model import comfort_profile
    from .progress import Progress

    rows, positions = [], []
    explicit = tuple(settings.comfort.positions_m)
    follow = parameter == "car.length_m" and \
        explicit == default_positions_m(settings.car.length_m)
    with Progress(len(values), f"study {parameter}", stream=progress_stream) as bar:
        for i, value in enumerate(values):
            if parameter == "car.length_m" and not follow:
                inside = tuple(x for x in explicit if x <= float(value))
                row = dict.fromkeys(explicit, math.nan)
                if inside:
                    swept = settings.replace({parameter: value, "comfort.positions_m": inside})
                    row.update(zip(inside, comfort_profile(swept).comfort_index, strict=True))
                else:
                    settings.replace({parameter: value, "comfort.positions_m": (0.0,)})
                rows.append(tuple(float(row[x]) for x in explicit))
                positions.append(explicit)
            else:
                swept = settings.replace({parameter: value})
                rows.append(tuple(comfort_profile(swept).comfort_index))
                positions.append(tuple(swept.comfort.positions_m))
            bar.update(i + 1)
    return StudyResult(parameter, tuple(values), tuple(positions), tuple(rows), settings)


def format_table(result: StudyResult) -> str:
    """Fixed-width text table: the value, then c_I at each position (n/a beyond the car).

    Positions that follow the car length are labelled by x / l, with a line saying so."""
    unit = PARAMETERS[result.parameter].unit
    head = f"{result.parameter}" + (f" [{unit}]" if unit else "")
    if result.positions_vary:
        cols = [f"x/l={r:g}" for r in result.relative_positions]
    else:
        cols = [f"x={x:g}m" for x in result.positions_m[0]]
    width = max(12, len(head))
    cw = max(9, *(len(c) for c in cols))
    lines = ["c_I (6 x rms W_b-weighted acceleration, m/s^2) per position"]
    if result.positions_vary:
        lines.append("positions follow car.length_m: x = (x/l) * l, e.g. x/l=0.5 is "
                     + ", ".join(f"{0.5 * v:g} m at l = {v:g} m" for v in
                                 (result.values[0], result.values[-1])))
    lines.append(head.ljust(width) + " " + " ".join(c.rjust(cw) for c in cols))
    for value, row in zip(result.values, result.comfort_index, strict=True):
        lines.append(f"{value:<{width}.6g} " + " ".join(
            (f"{c:{cw}.4f}" if math.isfinite(c) else "n/a".rjust(cw)) for c in row))
    return "\n".join(lines)


def plot_formats() -> tuple[str, ...]:
    """The file extensions ``--plot`` takes: what matplotlib's Agg canvas saves without
    another program (every format of the canvas but ``pgf``, which runs LaTeX)."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
    except ImportError:  # pragma: no cover - matplotlib is a dependency
        return DEFAULT_PLOT_FORMATS
    return tuple(sorted(f for f in FigureCanvasAgg.get_supported_filetypes() if f != "pgf"))


def isolated_points(values: list[float]) -> list[int]:
    """Indices of the finite values whose neighbours are not finite (or absent): a line
    through them draws nothing, so they get a marker."""
    finite = [math.isfinite(v) for v in values]
    return [i for i, ok in enumerate(finite)
            if ok and not (i > 0 and finite[i - 1])
            and not (i + 1 < len(finite) and finite[i + 1])]


def study_figure(result: StudyResult) -> Any:
    """The matplotlib figure of c_I versus the swept parameter, one curve per position; a
    value with no finite neighbour (a one-value sweep, a position inside only the longest
    car) is drawn as a marker."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unit = PARAMETERS[result.parameter].unit
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=110)
    labels = [f"x/l = {r:g}" for r in result.relative_positions] if result.positions_vary \
        else [f"x = {x:g} m" for x in result.positions_m[0]]
    for j, label in enumerate(labels):
        y = [row[j] for row in result.comfort_index]
        alone = isolated_points(y)
        if alone:
            ax.plot(result.values, y, label=label, marker="o", ms=4, markevery=alone)
        else:
            ax.plot(result.values, y, label=label)
    ax.set_xlabel(result.parameter + (f" [{unit}]" if unit else " [-]"))
    ax.set_ylabel("comfort index c_I [m/s²]")
    import textwrap

    from .figures import fixed_settings_line

    flat = dict(result.settings.to_flat(), swept=result.parameter)
    fixed = textwrap.fill(fixed_settings_line(flat), 110)
    ax.set_title(f"c_I versus {result.parameter}\n{fixed}", fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=2 if len(labels) > 5 else 1)
    fig.tight_layout()
    return fig


def plot_study(result: StudyResult, path: Path) -> None:
    """Write the plot of :func:`study_figure` to ``path``, in the format of its extension.

    Raises
    ------
    BagError
        If the file cannot be written.
    """
    import matplotlib.pyplot as plt

    fig = study_figure(result)
    try:
        fig.savefig(path, format=path.suffix[1:].lower())
    except OSError as exc:
        raise BagError(f"{path}: cannot write the plot: {exc}") from None
    finally:
        plt.close(fig)


def output_file(option: str, text: str) -> Path:
    """The file of ``option`` (``--json``, ``--plot``), checked before anything is computed:
    not a directory, and not below a file.

    Raises
    ------
    ParameterError
        Naming the option and the path.
    """
    from .figures import file_in_the_way

    path = Path(text)
    if text.endswith("/") or path.is_dir():
        raise ParameterError(option, text, "is a directory; give a file name")
    blocker = file_in_the_way(path.parent)
    if blocker is not None:
        raise ParameterError(option, text, f"{blocker} is not a directory")
    return path


def plot_file(text: str) -> Path:
    """The file of ``--plot``: :func:`output_file`, with the extension of a format of
    :func:`plot_formats` (``.png`` added to a name without one).

    Raises
    ------
    ParameterError
        Naming the file and the formats there are.
    """
    path = Path(text)
    if path.suffix and not path.name.endswith("."):
        formats = plot_formats()
        if path.suffix[1:].lower() not in formats:
            raise ParameterError("--plot", text, f"format {path.suffix[1:]!r} is not supported; "
                                 f"extensions: {', '.join(formats)}")
        return output_file("--plot", text)
    output_file("--plot", text)
    return output_file("--plot", str(path.with_name(path.name.rstrip(".") + ".png")))


def _positions(text: str) -> list[float]:
    items = [t for t in (p.strip() for p in text.split(",")) if t]
    try:
        return [float(t) for t in items]
    except ValueError:
        raise ParameterError("--positions", text, "must be comma-separated numbers (m)") from None


def run(args: argparse.Namespace) -> int:
    changes: dict[str, object] = {}
    for text in args.set or []:
        name, value = parse_assignment(text)
        changes[name] = value
    values = sweep_values(args.parameter, args.start, args.stop, args.step)
    json_path = output_file("--json", args.json) if args.json else None
    plot_path = plot_file(args.plot) if args.plot else None
    if args.positions is not None:
        changes["comfort.positions_m"] = _positions(args.positions)
        if args.parameter == "car.length_m":
            # positions up to the longest car of the sweep (n/a where a car is shorter)
            changes["car.length_m"] = max(float(v) for v in values)
    settings = Settings().replace(changes)
    first: dict[str, object] = {args.parameter: values[0]}
    if args.parameter == "car.length_m" and args.positions is not None:
        first["comfort.positions_m"] = (0.0,)  # positions beyond a shorter car are n/a
    settings.replace(first)  # fail fast on a bad first value
    if "car.length_m" in changes and args.positions is not None and \
            min(values) < max(settings.comfort.positions_m):
        print("beam-comfort study: note: positions beyond a car shorter than them have no "
              "c_I (n/a in the table, null in the JSON)", file=sys.stderr)
    note = no_effect_note(args.parameter)
    if note is not None:
        print(f"beam-comfort study: note: {note}", file=sys.stderr)
    result = run_study(settings, args.parameter, values)
    print(format_table(result))
    if json_path is not None:
        try:
            json_path.parent.mkdir(parents=True, exist_ok=True)
            json_path.write_text(json.dumps(result.to_json(), indent=1) + "\n")
        except OSError as exc:
            raise BagError(f"{json_path}: cannot write the JSON: {exc}") from None
        print(f"wrote {json_path}", file=sys.stderr)
    if plot_path is not None:
        try:
            plot_path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"{plot_path}: cannot write the plot: {exc}") from None
        plot_study(result, plot_path)
        print(f"wrote {plot_path}", file=sys.stderr)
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
    p.add_argument("--plot", metavar="FILE.png",
                   help="write a plot, in the format of the extension (png, pdf, svg, ...; "
                   "FILE.png for a name without one)")
    p.set_defaults(func=run)
