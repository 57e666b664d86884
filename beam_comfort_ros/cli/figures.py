"""``beam-comfort figures --out DIR``: the paper's figures 2-15 as PNG, each with a JSON.

Every figure uses its row of the paper's Table 1 (l = 13 m, m = 13 370 kg, f_b = 1.3 Hz,
xi_b = 0.05, E_r = 70 GPa, eta = 0.01, f3 = 8 Hz, v = 300 km/h, A_v = 0.6 um rad unless the
figure sweeps it). Line plots show the four positions x = 0, 3.25, 4.875 and 6.5 m (front
support, l/4, 3l/8, mid-car); heat maps show 0-13 m in 0.25 m steps. ``figure-NN.json``
beside ``figure-NN.png`` holds the plotted numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.params import Settings

FOUR_POSITIONS_M = (0.0, 3.25, 4.875, 6.5)
#: The fixed parameters of the rigid-car sweeps.
_RIGID: dict[str, Any] = {"structure.rigid": True}
HEATMAP_POSITIONS_M = tuple(float(x) for x in np.round(np.arange(0.0, 13.0001, 0.25), 6))
KMH = 1.0 / 3.6
PAPER_SPEED_MPS = 300.0 * KMH


@dataclass
class FigureData:
    """The numbers of one figure, as written to its JSON."""

    number: int
    title: str
    kind: str  # "lines" or "heatmap"
    x_label: str
    y_label: str
    x: list[float]
    series: list[dict[str, Any]] = field(default_factory=list)
    y: list[float] = field(default_factory=list)  # heat map rows
    z: list[list[float]] = field(default_factory=list)  # heat map values [row][col]
    z_label: str = ""
    parameters: dict[str, Any] = field(default_factory=dict)
    log_x: bool = False
    log_y: bool = False
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        out = {"figure": self.number, "title": self.title, "kind": self.kind,
               "x_label": self.x_label, "y_label": self.y_label, "x": self.x,
               "parameters": self.parameters}
        if self.kind == "lines":
            out["series"] = self.series
        else:
            out.update({"y": self.y, "z": self.z, "z_label": self.z_label})
        if self.note:
            out["note"] = self.note
        return out


def paper_settings(**changes: Any) -> Settings:
    """The paper's Table 1 defaults (speed 300 km/h), with contract-name changes."""
    base = {"speed.fixed_mps": PAPER_SPEED_MPS}
    base.update({k.replace("__", "."): v for k, v in changes.items()})
    return Settings().replace(base)


def _table1(settings: Settings, swept: str, swept_range: str) -> dict[str, Any]:
    flat = settings.to_flat()
    keys = ("track.a_v_m_rad", "car.length_m", "car.mass_kg", "suspension.bounce_frequency_hz",
            "suspension.damping_ratio", "structure.rigid", "structure.storage_modulus_pa",
            "structure.loss_factor", "structure.first_bending_frequency_hz",
            "structure.damping_model", "structure.flexible_modes", "speed.fixed_mps",
            "comfort.f_max_hz")
    out = {k: flat[k] for k in keys}
    out["swept"] = swept
    out["swept_range"] = swept_range
    return out


def _profile(settings: Settings, positions: tuple[float, ...]) -> list[float]:
    from ..core.model import comfort_profile

    return list(comfort_profile(settings.replace({"comfort.positions_m": positions}))
                .comfort_index)


def _sweep_lines(number: int, title: str, name: str, values: np.ndarray, x_label: str,
                 x_scale: float = 1.0, positions: tuple[float, ...] = FOUR_POSITIONS_M,
                 **fixed: Any) -> FigureData:
    """c_I at ``positions`` versus parameter ``name`` = ``values * x_scale``."""
    rows = [_profile(paper_settings(**fixed, **{name: float(v) * x_scale}), positions)
            for v in values]
    arr = np.asarray(rows)
    series = [{"label": f"x = {x:g} m", "position_m": x, "values": arr[:, j].tolist()}
              for j, x in enumerate(positions)]
    base = paper_settings(**fixed)
    return FigureData(number, title, "lines", x_label, "comfort index c_I [m/s²]",
                      [float(v) for v in values], series,
                      parameters=_table1(base, name, f"{values[0]:g}-{values[-1]:g}"))


def _sweep_heatmap(number: int, title: str, name: str, values: np.ndarray, y_label: str,
                   y_scale: float = 1.0, **fixed: Any) -> FigureData:
    rows = [_profile(paper_settings(**fixed, **{name: float(v) * y_scale}),
                     HEATMAP_POSITIONS_M) for v in values]
    base = paper_settings(**fixed)
    return FigureData(number, title, "heatmap", "position x [m]", y_label,
                      list(HEATMAP_POSITIONS_M), y=[float(v) for v in values], z=rows,
                      z_label="c_I [m/s²]",
                      parameters=_table1(base, name, f"{values[0]:g}-{values[-1]:g}"))


def fig2() -> FigureData:
    from ..core.track_spectrum import ORE_PRESETS, ore_psd

    omega = np.logspace(-2, 1, 300)
    series = [{"label": f"{p.name} (A_v = {p.a_v_m_rad * 1e6:g} µm rad)",
               "a_v_m_rad": p.a_v_m_rad, "values": ore_psd(omega, p.a_v_m_rad).tolist()}
              for p in ORE_PRESETS]
    return FigureData(2, "ORE B176 vertical track irregularity PSD", "lines",
                      "spatial frequency Ω [rad/m]", "S_z(Ω) [m²/(rad/m)]", omega.tolist(),
                      series, parameters={"track.omega_c_rad_m": 0.8246,
                                          "track.omega_r_rad_m": 0.0206},
                      log_x=True, log_y=True,
                      note="The paper also plots one measured spectrum (Talgo 'Avril', "
                           "300 km/h); that data is not public and is not reproduced.")


def fig3() -> FigureData:
    eta = np.round(np.arange(0.01, 0.10001, 0.0025), 6)
    positions = (0.0, 6.5)
    series = []
    for model, tag in (("viscous", "v.d."), ("complex", "c.m.")):
        rows = np.asarray([_profile(paper_settings(**{"structure.loss_factor": float(e),
                                                      "structure.damping_model": model}),
                                    positions) for e in eta])
        for j, x in enumerate(positions):
            series.append({"label": f"x = {x:g} m, {tag}", "position_m": x,
                           "damping_model": model, "values": rows[:, j].tolist()})
    return FigureData(3, "c_I versus loss factor: viscous (v.d.) and complex modulus (c.m.)",
                      "lines", "material loss factor η [-]", "comfort index c_I [m/s²]",
                      eta.tolist(), series,
                      parameters=_table1(paper_settings(), "structure.loss_factor",
                                         "0.01-0.1"))


def fig4() -> FigureData:
    from ..core.model import CarBodyModel

    s = paper_settings(**{"structure.rigid": True})
    model = CarBodyModel(s.car, s.suspension, s.structure, FOUR_POSITIONS_M, 30.0,
                         support_stiffness_n_m=1e14, support_damping_n_s_m=0.0)
    f = np.linspace(0.0, 30.0, 1501)
    h = np.abs(model.transfer_function(f, PAPER_SPEED_MPS))
    series = [{"label": f"x = {x:g} m", "position_m": x, "values": h[j].tolist()}
              for j, x in enumerate(FOUR_POSITIONS_M)]
    filtered = [(n + 0.5) * PAPER_SPEED_MPS / 13.0 for n in range(5)]
    return FigureData(4, "|H2| of a rigid 13 m beam on stiff supports, 300 km/h", "lines",
                      "frequency f [Hz]", "|H2| [-]", f.tolist(), series,
                      parameters={"car.length_m": 13.0, "speed.fixed_mps": PAPER_SPEED_MPS,
                                  "structure.rigid": True, "support_stiffness_n_m": 1e14,
                                  "filtered_frequencies_hz": filtered})


def fig5() -> FigureData:
    return _sweep_lines(5, "Rigid car: c_I versus bounce frequency",
                        "suspension.bounce_frequency_hz",
                        np.round(np.arange(0.5, 2.0001, 0.025), 6),
                        "bounce frequency f_b [Hz]", **_RIGID)


def fig6() -> FigureData:
    return _sweep_lines(6, "Rigid car: c_I versus bounce damping ratio",
                        "suspension.damping_ratio", np.round(np.arange(0.01, 0.10001, 0.0025), 6),
                        "bounce damping ratio ξ_b [-]", **_RIGID)


def fig7() -> FigureData:
    return _sweep_heatmap(7, "c_I along the car versus first bending frequency",
                          "structure.first_bending_frequency_hz",
                          np.round(np.arange(6.0, 20.0001, 0.1), 6),
                          "first bending frequency f3 [Hz]")


def fig8() -> FigureData:
    return _sweep_lines(8, "c_I versus first bending frequency",
                        "structure.first_bending_frequency_hz",
                        np.round(np.arange(6.0, 20.0001, 0.1), 6),
                        "first bending frequency f3 [Hz]")


def fig9() -> FigureData:
    data = _sweep_lines(9, "c_I versus f3 (outstretched) with rigid-body asymptotes",
                        "structure.first_bending_frequency_hz",
                        np.round(np.arange(6.0, 40.0001, 0.1), 6),
                        "first bending frequency f3 [Hz]")
    rigid = _profile(paper_settings(**{"structure.rigid": True}), FOUR_POSITIONS_M)
    for s, r in zip(data.series, rigid, strict=True):
        s["rigid_asymptote"] = r
    return data


def fig10() -> FigureData:
    return _sweep_heatmap(10, "c_I along the car versus loss factor", "structure.loss_factor",
                          np.round(np.arange(0.01, 0.10001, 0.0025), 6),
                          "material loss factor η [-]")


def fig11() -> FigureData:
    return _sweep_lines(11, "c_I versus loss factor", "structure.loss_factor",
                        np.round(np.arange(0.01, 0.10001, 0.0025), 6),
                        "material loss factor η [-]")


def fig12() -> FigureData:
    return _sweep_lines(12, "c_I versus loss factor (outstretched)", "structure.loss_factor",
                        np.round(np.arange(0.01, 0.90001, 0.01), 6),
                        "material loss factor η [-]")


def fig13() -> FigureData:
    return _sweep_heatmap(13, "c_I along the car versus speed", "speed.fixed_mps",
                          np.arange(90.0, 360.0001, 2.0), "speed v [km/h]", y_scale=KMH)


def fig14() -> FigureData:
    return _sweep_lines(14, "c_I versus speed", "speed.fixed_mps",
                        np.arange(90.0, 360.0001, 2.0), "speed v [km/h]", x_scale=KMH)


def fig15() -> FigureData:
    return _sweep_lines(15, "c_I versus speed (outstretched)", "speed.fixed_mps",
                        np.arange(90.0, 500.0001, 2.0), "speed v [km/h]", x_scale=KMH)


FIGURES: dict[int, Callable[[], FigureData]] = {
    2: fig2, 3: fig3, 4: fig4, 5: fig5, 6: fig6, 7: fig7, 8: fig8, 9: fig9, 10: fig10,
    11: fig11, 12: fig12, 13: fig13, 14: fig14, 15: fig15,
}


#: how the fixed settings of a figure are written: contract name -> (symbol, unit, scale)
FIXED_SYMBOLS = {
    "track.a_v_m_rad": ("A_v", "µm rad", 1e6), "speed.fixed_mps": ("v", "km/h", 3.6),
    "car.length_m": ("l", "m", 1.0), "car.mass_kg": ("m", "kg", 1.0),
    "suspension.bounce_frequency_hz": ("f_b", "Hz", 1.0),
    "suspension.damping_ratio": ("ξ_b", "", 1.0),
    "structure.first_bending_frequency_hz": ("f3", "Hz", 1.0),
    "structure.loss_factor": ("η", "", 1.0), "structure.storage_modulus_pa": ("E_r", "GPa", 1e-9),
}


def fixed_settings_line(parameters: dict[str, Any]) -> str:
    """The settings a figure holds fixed (all of Table 1 but the swept one), in one line."""
    swept = parameters.get("swept")
    parts = []
    for name, (symbol, unit, scale) in FIXED_SYMBOLS.items():
        if name == swept or name not in parameters:
            continue
        value = parameters[name]
        parts.append(f"{symbol} = {float(value) * scale:.4g}" + (f" {unit}" if unit else ""))
    if "structure.rigid" in parameters and swept != "structure.rigid":
        if parameters["structure.rigid"]:
            parts.append("rigid body")
        elif "structure.damping_model" in parameters:
            parts.append(f"{parameters['structure.damping_model']} damping")
    return "fixed: " + ", ".join(parts) if parts else ""


def plot_figure(data: FigureData, path: Path) -> None:
    """Render one figure to PNG: its fixed settings under the title; heat maps with the
    EN 12299 class limits as contours labelled with the classes they separate."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .report import CLASS_CAPTION, LIMIT_LABELS

    fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=110)
    if data.kind == "lines":
        for i, s in enumerate(data.series):
            style = "--" if s.get("damping_model") == "viscous" else "-"
            (line,) = ax.plot(data.x, s["values"], style, label=s["label"], color=f"C{i % 10}")
            if "rigid_asymptote" in s:
                ax.axhline(s["rigid_asymptote"], color=line.get_color(), ls=":", lw=1.0,
                           label=f"rigid, x = {s['position_m']:g} m")
        ax.legend(fontsize=8, ncol=2 if len(data.series) > 4 else 1)
        if data.log_x:
            ax.set_xscale("log")
        if data.log_y:
            ax.set_yscale("log")
        ax.grid(True, which="both" if data.log_x else "major", alpha=0.3)
    else:
        z = np.asarray(data.z)
        mesh = ax.pcolormesh(data.x, data.y, z, shading="nearest", cmap="viridis")
        levels = [v for v in LIMIT_LABELS if np.nanmin(z) < v < np.nanmax(z)]
        if levels:
            cs = ax.contour(data.x, data.y, z, levels=levels, colors="white", linewidths=0.7)
            ax.clabel(cs, fmt=LIMIT_LABELS, fontsize=6)
        fig.colorbar(mesh, ax=ax, label=data.z_label)
        fig.text(0.01, 0.01, "white contours: " + CLASS_CAPTION, fontsize=6)
    ax.set_xlabel(data.x_label)
    ax.set_ylabel(data.y_label)
    fixed = textwrap.fill(fixed_settings_line(data.parameters), 110)
    ax.set_title(f"Figure {data.number}. {data.title}" + (f"\n{fixed}" if fixed else ""),
                 fontsize=8 if fixed else 10)
    fig.tight_layout(rect=(0, 0.03, 1, 1) if data.kind != "lines" else (0, 0, 1, 1))
    fig.savefig(path)
    plt.close(fig)


def write_figures(out_dir: Path, numbers: list[int] | None = None) -> list[Path]:
    """Compute and write ``figure-NN.png`` and ``figure-NN.json`` into ``out_dir``."""
    from .progress import Progress

    out_dir.mkdir(parents=True, exist_ok=True)
    chosen = sorted(FIGURES) if numbers is None else numbers
    written: list[Path] = []
    with Progress(len(chosen), "figures") as bar:
        for i, n in enumerate(chosen):
            data = FIGURES[n]()
            png = out_dir / f"figure-{n:02d}.png"
            plot_figure(data, png)
            (out_dir / f"figure-{n:02d}.json").write_text(json.dumps(data.to_json()) + "\n")
            written.append(png)
            bar.update(i + 1, f"figure {n}")
    return written


def _numbers(text: str) -> list[int]:
    from ..core.errors import ParameterError

    try:
        numbers = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ParameterError("--only", text, "must be comma-separated figure numbers") from None
    bad = [n for n in numbers if n not in FIGURES]
    if bad or not numbers:
        raise ParameterError("--only", text, f"figures available: {sorted(FIGURES)}")
    for i, n in enumerate(numbers):
        if n in numbers[:i]:
            raise ParameterError("--only", text, f"figure {n} is given twice")
    return numbers


def output_dir(text: str) -> Path:
    """The folder of ``--out``, checked before any figure is computed: a folder, or a path
    whose first existing part is one (the rest is made).

    Raises
    ------
    ParameterError
        Naming the path and the file in its way.
    """
    from ..core.errors import ParameterError

    path = Path(text)
    blocker = file_in_the_way(path)
    if blocker is not None:
        where = "is" if blocker == path else f"{blocker} is"
        raise ParameterError("--out", text, f"{where} not a directory")
    return path


def file_in_the_way(folder: Path) -> Path | None:
    """The first existing part of ``folder`` (itself, then its parents) when it is not a
    directory: what stops ``folder`` from being made; None when nothing does."""
    for part in (folder, *folder.parents):
        if part.exists():
            return None if part.is_dir() else part
    return None


def run(args: argparse.Namespace) -> int:
    from ..core.errors import BagError

    numbers = _numbers(args.only) if args.only else None
    out = output_dir(args.out)
    try:
        written = write_figures(out, numbers)
    except OSError as exc:
        raise BagError(f"{out}: cannot write the figures: {exc}") from None
    print(f"wrote {len(written)} figures (PNG + JSON) to {args.out}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("figures", help="write the paper's figures 2-15 (PNG + JSON)",
                       description="Reproduce figures 2-15 of the paper with the model, each "
                       "with its Table 1 parameters; a JSON of the plotted data beside each.")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--only", metavar="N,...", help="only these figure numbers")
    p.set_defaults(func=run)
