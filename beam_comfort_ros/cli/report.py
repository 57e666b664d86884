"""The replay report: ``report.html`` beside ``summary.json``, and the results as text.

Everything here reads a replay's ``summary.json`` (a dict), so that the report, the plots of
replay and the table replay prints show the same numbers:

- :func:`elapsed_s` and :func:`distances_m` put every output on the recording's clock (seconds
  since its first journal-box sample) and on the line (metres run: ``distance_m`` of the
  timeline when summary.json has it, else the timeline speeds integrated, see
  :func:`distances_m`).
- :func:`results_text` is the table replay prints after its throughput line.
- :func:`write_plots` writes ``comfort_heatmap.png`` and ``a_v.png``.
- :func:`write_report` writes ``report.html``: one self-contained page (figures inline as
  base64 PNG, styles inline, no script, nothing fetched), which opens from disk in any browser.
  With a baseline run (``--baseline RUN_DIR``) the page sets the what-if run beside it.

Numbers on the page carry their exact value in ``data-value`` and the summary.json key they come
from in ``data-key`` (``final.comfort_index.3``), so that a test can check them.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np
    from numpy.typing import NDArray

#: EN 12299 class limits of the comfort scale the package uses for c_I
CLASS_LIMITS = (1.5, 2.5, 3.5, 4.5)
CLASS_CAPTION = ("EN 12299 class limits: < 1.5 very comfortable, 1.5-2.5 comfortable, "
                 "2.5-3.5 medium, 3.5-4.5 uncomfortable, >= 4.5 very uncomfortable")
#: what each class limit separates, for contour labels
LIMIT_LABELS = {1.5: "1.5 very comf. | comf.", 2.5: "2.5 comf. | medium",
                3.5: "3.5 medium | uncomf.", 4.5: "4.5 uncomf. | very uncomf."}
CLASS_COLOURS = ("#1a9850", "#91cf60", "#fee08b", "#fc8d59", "#d73027")


# -- reading a summary ---------------------------------------------------------------------------
def load_summary(run_dir: str | Path, what: str = "--baseline") -> dict[str, Any]:
    """``summary.json`` of a replay directory (ParameterError naming ``what`` if unusable)."""
    path = Path(run_dir) / "summary.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ParameterError(what, str(run_dir), f"no readable replay summary.json: {exc}") \
            from None
    if not isinstance(doc, dict) or "final" not in doc or "parameters" not in doc:
        raise ParameterError(what, str(run_dir), "summary.json is not a replay summary")
    return doc


def _num(value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        return math.nan
    return out


def start_s(summary: dict[str, Any]) -> float:
    """Data time the recording starts at, s: its first journal-box sample (``bag``
    ``first_stamp_s``), else the bag's start time, else the first output."""
    bag = summary.get("bag") or {}
    if bag.get("first_stamp_s") is not None:
        return float(bag["first_stamp_s"])
    if bag.get("start_time_ns") is not None:
        return float(bag["start_time_ns"]) / 1e9
    timeline = summary.get("timeline") or []
    return float(timeline[0]["stamp_s"]) if timeline else 0.0


def elapsed_s(summary: dict[str, Any]) -> list[float]:
    """Seconds since the start of the recording (:func:`start_s`), per timeline entry."""
    t0 = start_s(summary)
    return [float(e["stamp_s"]) - t0 for e in summary.get("timeline") or []]


def distances_m(summary: dict[str, Any]) -> list[float]:
    """Metres run since the start of the recording, per timeline entry.

    ``distance_m`` of the timeline entries when every entry has it; otherwise the timeline
    speeds integrated over :func:`elapsed_s` (trapezoids; from the start of the recording to
    the first output at the first output's speed; a missing speed holds the previous one).
    """
    timeline = summary.get("timeline") or []
    if timeline and all(e.get("distance_m") is not None for e in timeline):
        return [float(e["distance_m"]) for e in timeline]
    t = elapsed_s(summary)
    out: list[float] = []
    prev_v = math.nan
    for i, entry in enumerate(timeline):
        v = _num(entry.get("speed_mps"))
        if not math.isfinite(v):
            v = prev_v if math.isfinite(prev_v) else 0.0
        if i == 0:
            out.append(max(t[0], 0.0) * v)
        else:
            out.append(out[-1] + 0.5 * (v + prev_v) * (t[i] - t[i - 1]))
        prev_v = v
    return out


def changed_settings(parameters: dict[str, Any],
                     reference: dict[str, Any] | None = None) -> list[tuple[str, Any, Any]]:
    """``(name, value, reference value)`` of the parameters that differ from ``reference``
    (default: the package defaults). Positions left at their default follow the car length
    and are not listed as a change of their own then."""
    from ..core.params import PARAMETERS, Settings, default_positions_m

    ref = Settings().to_flat() if reference is None else reference
    out = []
    for name in PARAMETERS:
        if name not in parameters:
            continue
        value, base = parameters[name], ref.get(name)
        if _same(value, base):
            continue
        if name == "comfort.positions_m" and _same(
                value, list(default_positions_m(_num(parameters.get("car.length_m"))))):
            continue
        out.append((name, value, base))
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str):
        return a == b
    fa, fb = _num(a), _num(b)
    return fa == fb or (math.isnan(fa) and math.isnan(fb))


def _value_text(value: Any) -> str:
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value_text(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def changes_text(changes: Sequence[tuple[str, Any, Any]], against: str = "default") -> str:
    """``"a=1 (default 2), b=..."``; ``"none"`` when empty."""
    if not changes:
        return "none"
    return ", ".join(f"{n}={_value_text(v)} ({against} {_value_text(b)})" for n, v, b in changes)


def comfort_label(c_i: Any) -> str:
    """EN 12299 class of ``c_i``, ``"n/a"`` for a missing value."""
    from ..core.weighting import comfort_class_or_na

    return comfort_class_or_na(c_i)


@dataclass(frozen=True)
class Columns:
    """The two c_I columns of summary.json ``final``: key and label of each."""

    main_key: str
    main_label: str
    other_key: str | None
    other_label: str


def columns(final: dict[str, Any]) -> Columns:
    """Which c_I lists ``final`` holds: today ``comfort_index`` is the ORE fit and
    ``comfort_index_measured_psd`` the measured spectrum; with ``comfort_index_ore_fit`` present,
    ``comfort_index`` is the headline value (the measured spectrum, the ORE fit where nothing
    was measured)."""
    if "comfort_index_ore_fit" in final:
        return Columns("comfort_index", "c_I (headline)", "comfort_index_ore_fit",
                       "c_I ORE fit")
    if "comfort_index_measured_psd" in final:
        return Columns("comfort_index", "c_I ORE fit", "comfort_index_measured_psd",
                       "c_I measured PSD")
    return Columns("comfort_index", "c_I", None, "")


def _fmt(value: Any, spec: str) -> str:
    v = _num(value)
    return format(v, spec) if math.isfinite(v) else "n/a"


def _final_place(summary: dict[str, Any]) -> tuple[float, float]:
    """Elapsed s and distance m of the final output (NaN without outputs)."""
    t, d = elapsed_s(summary), distances_m(summary)
    return (t[-1], d[-1]) if t else (math.nan, math.nan)


def results_text(summary: dict[str, Any]) -> str:
    """The results as replay prints them: A_v with its interval (sigma_D1 when present), then
    c_I per position with its EN 12299 class."""
    final = summary.get("final") or {}
    if final.get("a_v_m_rad") is None:
        return "results: none (no output)"
    t, d = _final_place(summary)
    v = _num(final.get("speed_mps"))
    lines = [f"results at the last output, {_fmt(t, '.1f')} s into the recording "
             f"({_fmt(d / 1e3, '.2f')} km), speed {_fmt(v, '.2f')} m/s "
             f"({_fmt(v * 3.6, '.1f')} km/h):"]
    lo, hi = (final.get("a_v_ci95") or [None, None])[:2]
    lines.append(f"  A_v       {_fmt(final['a_v_m_rad'], '.4g')} m rad   95 % interval "
                 f"[{_fmt(lo, '.4g')}, {_fmt(hi, '.4g')}]")
    if final.get("sigma_d1_mm") is not None:
        ci = final.get("sigma_d1_ci95") or [None, None]
        lines.append(f"  sigma_D1  {_fmt(final['sigma_d1_mm'], '.3f')} mm       95 % interval "
                     f"[{_fmt(ci[0], '.3f')}, {_fmt(ci[1], '.3f')}]")
    cols = columns(final)
    head = f"  {'x [m]':>7}  {cols.main_label:>16}  {'class':<18}"
    if cols.other_key:
        head += f"  {cols.other_label:>16}  {'class':<18}"
    lines.append(head.rstrip())
    main = final.get(cols.main_key) or []
    other = (final.get(cols.other_key) or []) if cols.other_key else []
    for i, x in enumerate(summary.get("positions_m") or []):
        a = main[i] if i < len(main) else None
        row = f"  {x:7.3f}  {_fmt(a, '.3f'):>16}  {comfort_label(a):<18}"
        if cols.other_key:
            b = other[i] if i < len(other) else None
            row += f"  {_fmt(b, '.3f'):>16}  {comfort_label(b):<18}"
        lines.append(row.rstrip())
    return "\n".join(lines)


# -- figures -------------------------------------------------------------------------------------
def settings_line(parameters: dict[str, Any]) -> str:
    """The fixed settings a replay figure rests on, in one line."""
    p = parameters
    rigid = bool(p.get("structure.rigid"))
    body = "rigid body" if rigid else (
        f"f3 = {_fmt(p.get('structure.first_bending_frequency_hz'), 'g')} Hz, "
        f"η = {_fmt(p.get('structure.loss_factor'), 'g')} ({p.get('structure.damping_model')})")
    band = p.get("estimation.band_hz") or [None, None]
    return (f"car l = {_fmt(p.get('car.length_m'), 'g')} m, m = "
            f"{_fmt(p.get('car.mass_kg'), 'g')} kg, f_b = "
            f"{_fmt(p.get('suspension.bounce_frequency_hz'), 'g')} Hz, ξ_b = "
            f"{_fmt(p.get('suspension.damping_ratio'), 'g')}, {body}; A_v fitted to "
            f"{_fmt(band[0], 'g')}-{_fmt(band[1], 'g')} Hz over "
            f"{_fmt(p.get('estimation.window_s'), 'g')} s; speed from {p.get('speed.source')}")


def _subtitle(summary: dict[str, Any], width: int = 120) -> str:
    """The fixed settings (and what a what-if changed), wrapped for a figure title."""
    import textwrap

    changes = changed_settings(summary.get("parameters") or {})
    lines = textwrap.wrap(settings_line(summary.get("parameters") or {}), width)
    if changes:
        lines += textwrap.wrap("changed from the defaults: " + changes_text(changes), width)
    return "\n".join(lines)


def _um(a_v: Any) -> str:
    """A_v in µm rad for a figure title."""
    return _fmt(_num(a_v) * 1e6, ".3g") + " µm rad"


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: height of a line of figure text per point of its size, inches (matplotlib's 1.2 spacing)
LINE_IN_PER_PT = 1.2 / 72
#: what a secondary x axis at the top takes above the axes (tick labels and its label), inches
KM_AXIS_IN = 0.5


def fixed_axes(figsize: tuple[float, float], *, left: float = 0.8, right: float = 0.25,
               top: float = 0.3, bottom: float = 0.55) -> dict[str, float]:
    """``gridspec_kw`` that put the axes ``left``, ``right``, ``top`` and ``bottom`` inches
    from the edges of a figure of ``figsize`` inches.

    The replay's figures have fixed margins, made for the texts each of them holds, instead of
    ``tight_layout``: that draws the figure once more to measure its texts, a third of the
    cost of a figure (``test_replay_figures`` checks that no text leaves a figure or runs into
    another).
    """
    w, h = figsize
    return {"left": left / w, "right": 1 - right / w, "top": 1 - top / h,
            "bottom": bottom / h}


def title_in(title: str, fontsize: float) -> float:
    """Height of an axes title ``title`` at ``fontsize`` points with its pad, inches."""
    return (title.count("\n") + 1) * fontsize * LINE_IN_PER_PT + 0.15


def decade_label(value: float, _pos: object = None) -> str:
    """``10⁻⁵``: a decade tick label in Unicode superscripts (matplotlib's default log
    labels are mathtext, whose parser costs a tenth of a second to build)."""
    if not value > 0:
        return ""
    exponent = math.log10(value)
    if abs(exponent - round(exponent)) > 1e-9:
        return ""
    return "10" + str(int(round(exponent))).translate(_SUPERSCRIPTS)


_SUPERSCRIPTS = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def mantissa_label(value: float, _pos: object = None, every: bool = False) -> str:
    """``2×10⁻¹``: a label for the minor ticks 2, 3 and 5 of a decade (``every``: all of
    them; the others stay blank), for a log axis spanning less than a decade
    (:func:`log_labels`)."""
    if not value > 0:
        return ""
    exponent = math.floor(math.log10(value) + 1e-9)
    mantissa = value / 10.0 ** exponent
    m = round(mantissa)
    if not (every or m in (2, 3, 5)) or abs(mantissa - m) > 1e-6 * m:
        return ""
    return f"{m}×10" + str(exponent).translate(_SUPERSCRIPTS)


def log_labels(axis: Any, lo: float, hi: float) -> None:
    """Decade labels (:func:`decade_label`) on a log ``axis`` viewing ``[lo, hi]``; where it
    spans less than a decade (one decade tick or none) its 2, 3 and 5 labelled too, and
    every minor tick where it spans less than half a decade (:func:`mantissa_label`); never
    matplotlib's mathtext labels."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    axis.set_major_formatter(FuncFormatter(decade_label))
    span = math.log10(hi / lo) if lo > 0 and hi > lo else math.inf
    if span < 1.0:
        every = span < 0.5
        axis.set_minor_formatter(FuncFormatter(
            lambda v, pos: mantissa_label(v, pos, every=every)))
    else:
        axis.set_minor_formatter(NullFormatter())


def _km_axis(ax: Any, t: Sequence[float] | NDArray[np.float64], d_m: Sequence[float],
             where: str = "top") -> None:
    """A secondary x axis in km over an axis of elapsed seconds.

    The outputs' (t, distance) pairs, from (0 s, 0 km) (distance is counted from the
    recording's first journal-box sample) and continued past the last output at its speed:
    a tick outside the outputs sits where that distance is, not on the first or last one."""
    import numpy as np

    tt, kk = np.asarray(t, dtype=float), np.asarray(d_m, dtype=float) / 1e3
    if tt.size == 0 or tt.size != kk.size:
        return
    if tt[0] > 0 and kk[0] >= 0:
        tt, kk = np.concatenate(([0.0], tt)), np.concatenate(([0.0], kk))
    if tt.size < 2 or not np.all(np.diff(tt) > 0) or not np.all(np.diff(kk) >= 0) \
            or kk[-1] <= kk[0] or not (np.all(np.isfinite(tt)) and np.all(np.isfinite(kk))):
        return
    # the speed at each end (km/s), for what lies beyond: at least a tiny one, so that the
    # inverse exists where the train stood
    first = max((kk[1] - kk[0]) / (tt[1] - tt[0]), 1e-9)
    last = max((kk[-1] - kk[-2]) / (tt[-1] - tt[-2]), 1e-9)

    def to_km(x: Any) -> Any:
        x = np.asarray(x, dtype=float)
        return np.where(x < tt[0], kk[0] + (x - tt[0]) * first,
                        np.where(x > tt[-1], kk[-1] + (x - tt[-1]) * last,
                                 np.interp(x, tt, kk)))

    def to_s(k: Any) -> Any:
        k = np.asarray(k, dtype=float)
        return np.where(k < kk[0], tt[0] + (k - kk[0]) / first,
                        np.where(k > kk[-1], tt[-1] + (k - kk[-1]) / last,
                                 np.interp(k, kk, tt)))

    sec = ax.secondary_xaxis(where, functions=(to_km, to_s))
    sec.set_xlabel("distance since the start of the recording [km]")


#: outputs further apart than this many times their median spacing have a pause between them
GAP_FACTOR = 1.5


def with_gaps(t: Sequence[float] | NDArray[np.float64], *rows: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], list[NDArray[np.float64]],
                         list[tuple[float, float]]]:
    """Where the outputs pause (a stop, a dropout: spacing above :data:`GAP_FACTOR` x the
    median), NaN rows put into ``t`` (increasing) and each of ``rows`` (first axis along
    ``t``), so that lines break there and a ``pcolormesh(shading="nearest")`` cell spans no
    more than half a spacing beyond its output; with the pauses as ``(start, end)`` spans,
    the outputs' half spacing left out at each side. Fewer than 3 outputs: no pause."""
    import numpy as np

    tt = np.asarray(t, dtype=float)
    if tt.size < 3:
        return tt, [np.asarray(r, dtype=float) for r in rows], []
    dt = np.diff(tt)
    h = float(np.median(dt))
    after = np.flatnonzero(dt > GAP_FACTOR * h) if h > 0 else np.empty(0, dtype=int)
    if after.size == 0:
        return tt, [np.asarray(r, dtype=float) for r in rows], []
    cut: list[int] = []
    put: list[float] = []
    spans = []
    for i in after.tolist():
        a, b = float(tt[i]), float(tt[i + 1])
        inner = [a + h, b - h] if b - a > 2 * h else [0.5 * (a + b)]
        cut += [i + 1] * len(inner)
        put += inner
        spans.append((a + 0.5 * h, b - 0.5 * h))
    out_rows = []
    for r in rows:
        arr = np.asarray(r, dtype=float)
        out_rows.append(np.insert(arr, cut, np.nan, axis=0))
    return np.insert(tt, cut, put), out_rows, spans


def _shade_gaps(ax: Any, spans: Sequence[tuple[float, float]], label: bool = True) -> None:
    for k, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color="0.85", lw=0, zorder=0,
                   label="no output (pause in the data)" if label and k == 0 else None)


def figure_heatmap(summary: dict[str, Any]) -> Any:
    """c_I (the ``comfort_index`` column) over position and time/distance, with the EN 12299
    class limits as named contours."""
    import numpy as np

    plt = _pyplot()
    timeline = summary.get("timeline") or []
    t = np.asarray(elapsed_s(summary), dtype=float)
    x = np.asarray(summary.get("positions_m") or [], dtype=float)
    ci = np.array([[_num(c) for c in e.get("comfort_index") or []] for e in timeline],
                  dtype=float)
    label = columns(summary.get("final") or {}).main_label
    title = f"Predicted comfort index along the car ({label})\n{_subtitle(summary)}"
    size = (8.5, 5.0)
    grid = len(t) > 1 and len(x) > 1 and ci.shape == (len(t), len(x))
    tg, (cig,), spans = with_gaps(t, ci) if grid else (t, [ci], [])
    fig, ax = plt.subplots(figsize=size, gridspec_kw=fixed_axes(
        size, left=0.75, right=0.8, top=0.08 + title_in(title, 8) + KM_AXIS_IN,
        bottom=0.75 + (7 * LINE_IN_PER_PT if spans else 0.0)))
    if grid:
        _shade_gaps(ax, spans, label=False)
        mesh = ax.pcolormesh(tg, x, cig.T, shading="nearest", cmap="viridis")
        finite = ci[np.isfinite(ci)]
        levels = [v for v in CLASS_LIMITS if finite.size and finite.min() < v < finite.max()]
        cs = ax.contour(tg, x, cig.T, levels=levels, colors="white", linewidths=0.8) \
            if levels else None
    else:
        mesh = ax.scatter(np.repeat(t, len(x)), np.tile(x, len(t)), c=ci.ravel(),
                          cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=f"comfort index {label} [m/s²]")
    if grid and cs is not None:  # labelled once the axes have their final size
        from .replay_figures import label_contours

        label_contours(cs, LIMIT_LABELS, fontsize=7)
    ax.set_xlabel("time since the start of the recording [s]")
    ax.set_ylabel("position along the car x [m]")
    _km_axis(ax, t, distances_m(summary))
    ax.set_title(title, fontsize=8)
    fig.text(0.01, 0.01, "white contours: " + CLASS_CAPTION
             + ("\ngrey: no output (a pause in the data)" if spans else ""), fontsize=7)
    return fig


def figure_a_v(summary: dict[str, Any], baseline: dict[str, Any] | None = None) -> Any:
    """A_v over time with its 95 % interval (km on the top axis)."""
    import numpy as np

    plt = _pyplot()
    timeline = summary.get("timeline") or []
    t = np.asarray(elapsed_s(summary), dtype=float)
    a_v = np.array([_num(e.get("a_v_m_rad")) for e in timeline]) * 1e6
    ci = [e.get("a_v_ci95") or [None, None] for e in timeline]
    lo = np.array([_num(c[0]) for c in ci]) * 1e6
    hi = np.array([_num(c[1]) for c in ci]) * 1e6
    p = summary.get("parameters") or {}
    band = p.get("estimation.band_hz") or [None, None]
    title = ("Track irregularity level A_v (ORE B176 fit)\n"
             f"fitted to {_fmt(band[0], 'g')}-{_fmt(band[1], 'g')} Hz over "
             f"{_fmt(p.get('estimation.window_s'), 'g')} s windows, Ω_c = "
             f"{_fmt(p.get('track.omega_c_rad_m'), 'g')} rad/m, Ω_r = "
             f"{_fmt(p.get('track.omega_r_rad_m'), 'g')} rad/m")
    size = (8.5, 4.2)
    fig, ax = plt.subplots(figsize=size, gridspec_kw=fixed_axes(
        size, left=0.8, right=0.25, top=0.08 + title_in(title, 8) + KM_AXIS_IN))
    tg, (a_vg, log, hig), spans = with_gaps(t, a_v, lo, hi)
    _shade_gaps(ax, spans)
    if t.size > 1:
        ax.fill_between(tg, log, hig, alpha=0.3, label="95 % interval")
        ax.plot(tg, a_vg, marker="o" if t.size < 3 else None, ms=4, label="A_v estimate")
    else:  # one output: a point and its interval
        ax.errorbar(t, a_v, yerr=[a_v - lo, hi - a_v], fmt="o", capsize=4,
                    label="A_v estimate, 95 % interval")
    if baseline is not None and baseline.get("timeline"):
        ax.plot(elapsed_s(baseline),
                [_num(e.get("a_v_m_rad")) * 1e6 for e in baseline["timeline"]],
                "--", color="0.4", label="A_v, baseline run")
    ax.set_xlabel("time since the start of the recording [s]")
    ax.set_ylabel("A_v [µm rad]")
    _km_axis(ax, t, distances_m(summary))
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


#: right margin for the class names :func:`_class_bands` writes beside the axes, inches
BAND_LABELS_IN = 1.6


def _class_bands(ax: Any, top: float) -> None:
    lows = (0.0, *CLASS_LIMITS)
    highs = (*CLASS_LIMITS, max(top, CLASS_LIMITS[-1] + 1.0))
    names = ("very comfortable", "comfortable", "medium", "uncomfortable", "very uncomfortable")
    for lo, hi, colour, name in zip(lows, highs, CLASS_COLOURS, names, strict=True):
        if lo >= top:
            break
        ax.axhspan(lo, min(hi, top), color=colour, alpha=0.15, lw=0)
        ax.text(1.01, (lo + min(hi, top)) / 2, f"EN 12299: {name}",
                transform=ax.get_yaxis_transform(), fontsize=7, va="center")


def figure_profile(summary: dict[str, Any], baseline: dict[str, Any] | None = None) -> Any:
    """c_I along the car at the last output, over the EN 12299 class bands (named); the
    baseline run's profile dashed beside it."""
    import numpy as np

    plt = _pyplot()
    final = summary.get("final") or {}
    cols = columns(final)
    x = np.asarray(summary.get("positions_m") or [], dtype=float)
    series = [(cols.main_label, final.get(cols.main_key) or [], "-o", "C0")]
    if cols.other_key:
        series.append((cols.other_label, final.get(cols.other_key) or [], "-s", "C1"))
    if baseline is not None:
        bfinal = baseline.get("final") or {}
        bx = np.asarray(baseline.get("positions_m") or [], dtype=float)
        series.append((f"{cols.main_label}, baseline run", bfinal.get(cols.main_key) or [],
                       "--o", "0.35"))
    else:
        bx = x
    t, d = _final_place(summary)
    title = (f"c_I along the car at the last output ({_fmt(t, '.0f')} s, "
             f"{_fmt(d / 1e3, '.2f')} km, {_fmt(_num(final.get('speed_mps')) * 3.6, '.0f')}"
             f" km/h, A_v = {_um(final.get('a_v_m_rad'))})\n{_subtitle(summary)}")
    size = (8.5, 4.4)
    fig, ax = plt.subplots(figsize=size, gridspec_kw=fixed_axes(
        size, left=0.7, right=BAND_LABELS_IN, top=0.05 + title_in(title, 8)))
    top = 0.0
    for i, (label, values, style, colour) in enumerate(series):
        xs = bx if baseline is not None and i == len(series) - 1 else x
        ys = np.array([_num(v) for v in values], dtype=float)
        if ys.size != xs.size:
            continue
        ax.plot(xs, ys, style, color=colour, label=label, ms=4)
        if np.any(np.isfinite(ys)):
            top = max(top, float(np.nanmax(ys)))
    top = max(top * 1.3, 1.0)
    _class_bands(ax, top)
    ax.set_ylim(0, top)
    ax.set_xlabel("position along the car x [m] (from the front support)")
    ax.set_ylabel("comfort index c_I [m/s²]")
    ax.set_title(title, fontsize=8)
    # in the headroom above the data (the ends of a car are its worst places, not its middle)
    ax.legend(fontsize=8, loc="upper center", ncol=len(series), frameon=False)
    ax.grid(True, alpha=0.3)
    return fig


def figure_spectrum(summary: dict[str, Any]) -> Any | None:
    """Measured spatial spectrum of the last window against its ORE fit (None without one)."""
    import numpy as np

    spec = summary.get("spectrum")
    if not spec or not spec.get("omega_rad_m"):
        return None
    plt = _pyplot()
    om = np.asarray([_num(v) for v in spec["omega_rad_m"]], dtype=float)
    meas = np.asarray([_num(v) for v in spec.get("measured_m2_per_rad_m") or []], dtype=float)
    fit = np.asarray([_num(v) for v in spec.get("ore_fit_m2_per_rad_m") or []], dtype=float)
    size = (8.5, 4.4)
    fig, ax = plt.subplots(figsize=size, gridspec_kw=fixed_axes(size, left=0.9, top=0.35))
    ax.loglog(om, meas, "o-", ms=3, label="measured S_z(Ω), both journal boxes")
    ax.loglog(om, fit, "-", lw=2, label="ORE B176 fit")
    log_labels(ax.xaxis, *ax.get_xlim())
    log_labels(ax.yaxis, *ax.get_ylim())
    ax.set_xlabel("spatial frequency Ω [rad/m]")
    ax.set_ylabel("S_z(Ω) [m²/(rad/m)]")
    ax.grid(True, which="both", alpha=0.3)
    t_last = _num(spec.get("stamp_s")) - start_s(summary)
    ax.set_title(f"Track spectrum of the last window ({_fmt(t_last, '.0f')} s): A_v = "
                 f"{_um(spec.get('a_v_m_rad'))}, Ω_c = "
                 f"{_fmt(spec.get('omega_c_rad_m'), 'g')} rad/m, Ω_r = "
                 f"{_fmt(spec.get('omega_r_rad_m'), 'g')} rad/m, speed "
                 f"{_fmt(_num(spec.get('speed_mps')) * 3.6, '.0f')} km/h", fontsize=8)
    ax.legend(fontsize=8)
    return fig


def _png(fig: Any, dpi: int = 100) -> bytes:
    """``fig`` as PNG bytes at ``dpi``; the figure is closed."""
    plt = _pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def write_plots(out: Path, summary: dict[str, Any]) -> None:
    """``comfort_heatmap.png`` and ``a_v.png`` of a replay (nothing without outputs)."""
    if not summary.get("timeline"):
        return
    (out / "comfort_heatmap.png").write_bytes(_png(figure_heatmap(summary)))
    (out / "a_v.png").write_bytes(_png(figure_a_v(summary)))


# -- the page ------------------------------------------------------------------------------------
CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:1.5em auto;
max-width:80em;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.15em;margin-top:1.6em;border-bottom:1px solid
#ccc}table{border-collapse:collapse;margin:.5em 0;font-size:.95em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:left}
td.num{text-align:right;font-variant-numeric:tabular-nums}th{background:#f3f3f3}
td.num,td.c0,td.c1,td.c2,td.c3,td.c4,#comfort th{white-space:nowrap}
.c0{background:#d9f0d3}.c1{background:#eef7e0}.c2{background:#fff6d5}.c3{background:#fde0cf}
.c4{background:#f8c9c4}figure{margin:1em 0}figure img{max-width:100%;height:auto;
border:1px solid #ddd}figcaption{font-size:.9em;color:#555}.note{color:#555;font-size:.9em}
ul.notes li{font-size:.9em}
"""
CLASS_INDEX = {"very comfortable": 0, "comfortable": 1, "medium": 2, "uncomfortable": 3,
               "very uncomfortable": 4}


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


_SYMBOLS = (("c_I", "c<sub>I</sub>"), ("A_v", "A<sub>v</sub>"), ("σ_D1", "σ<sub>D1</sub>"),
            ("N_MV", "N<sub>MV</sub>"), ("W_b", "W<sub>b</sub>"))


def _sym(text: Any) -> str:
    """Escaped text with the symbols' subscripts set as HTML."""
    out = _e(text)
    for plain, marked in _SYMBOLS:
        out = out.replace(plain, marked)
    return out


def _cell(value: Any, spec: str, key: str | None = None) -> str:
    """A number cell: the formatted value, its exact value and summary.json key as data."""
    attrs = ' class="num"'
    if key is not None:
        attrs += f' data-key="{_e(key)}"'
        v = _num(value)
        attrs += f' data-value="{_e(repr(v) if math.isfinite(v) else "null")}"'
    return f"<td{attrs}>{_e(_fmt(value, spec))}</td>"


def _class_cell(c_i: Any) -> str:
    label = comfort_label(c_i)
    cls = CLASS_INDEX.get(label)
    return f'<td class="c{cls}">{_e(label)}</td>' if cls is not None else f"<td>{_e(label)}</td>"


def _img(fig: Any, alt: str, caption: str, ident: str) -> str:
    """A figure of the page; ``fig`` is a matplotlib figure or its PNG bytes."""
    data = base64.b64encode(fig if isinstance(fig, bytes) else _png(fig)).decode("ascii")
    return (f'<figure id="{ident}"><img alt="{_e(alt)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _run_section(summary: dict[str, Any], run_dir: Path) -> str:
    bag = summary.get("bag") or {}
    timeline = summary.get("timeline") or []
    speeds = [_num(e.get("speed_mps")) for e in timeline]
    speeds = [v for v in speeds if math.isfinite(v)]
    d = distances_m(summary)
    km = d[-1] / 1e3 if d else math.nan
    source = ("timeline distance_m" if timeline and all(
        e.get("distance_m") is not None for e in timeline) else "timeline speeds integrated")
    rows = [
        ("recording", _e(bag.get("path", "?"))),
        ("output directory", _e(run_dir)),
        ("duration", f'<span data-key="bag.duration_s">{_e(_fmt(bag.get("duration_s"), ".1f"))}'
                     "</span> s"),
        ("messages read", _e(bag.get("messages", "?"))),
        ("distance run", f'<span data-key="distance_km">{_e(_fmt(km, ".3f"))}</span> km '
                         f'<span class="note">({_e(source)}, to the last output)</span>'),
        ("speed range (outputs)", (f"{_fmt(min(speeds), '.2f')}-{_fmt(max(speeds), '.2f')} m/s "
                                   f"({_fmt(min(speeds) * 3.6, '.1f')}-"
                                   f"{_fmt(max(speeds) * 3.6, '.1f')} km/h)")
         if speeds else "n/a"),
        ("outputs", _e(len(timeline))),
        ("settings that differ from the defaults",
         _e(changes_text(changed_settings(summary.get("parameters") or {})))),
    ]
    body = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<h2>The run</h2><table id="run">{body}</table>'


def _results_section(summary: dict[str, Any], baseline: dict[str, Any] | None) -> str:
    final = summary.get("final") or {}
    if final.get("a_v_m_rad") is None:
        return "<h2>Results</h2><p>No output: see the notes below.</p>"
    parts = ["<h2>Results</h2>"]
    t, d = _final_place(summary)
    parts.append(f"<p>At the last output, {_e(_fmt(t, '.1f'))} s into the recording "
                 f"({_e(_fmt(d / 1e3, '.2f'))} km), speed "
                 f'<span data-key="final.speed_mps">{_e(_fmt(final.get("speed_mps"), ".2f"))}'
                 f"</span> m/s.</p>")
    lo, hi = (final.get("a_v_ci95") or [None, None])[:2]
    track = ["<tr><th>quantity</th><th>value</th><th>95 % interval low</th>"
             "<th>95 % interval high</th><th>unit</th></tr>",
             "<tr><td>A<sub>v</sub> (ORE B176 level)</td>"
             + _cell(final.get("a_v_m_rad"), ".4g", "final.a_v_m_rad")
             + _cell(lo, ".4g", "final.a_v_ci95.0") + _cell(hi, ".4g", "final.a_v_ci95.1")
             + "<td>m rad</td></tr>"]
    if final.get("sigma_d1_mm") is not None:
        ci = final.get("sigma_d1_ci95") or [None, None]
        track.append("<tr><td>σ<sub>D1</sub> (EN 13848-5, 3-25 m)</td>"
                     + _cell(final.get("sigma_d1_mm"), ".3f", "final.sigma_d1_mm")
                     + _cell(ci[0], ".3f", "final.sigma_d1_ci95.0")
                     + _cell(ci[1], ".3f", "final.sigma_d1_ci95.1") + "<td>mm</td></tr>")
    else:
        track.append('<tr><td>σ<sub>D1</sub> (EN 13848-5)</td><td colspan="4" class="note">'
                     "not covered at this speed (see the notes)</td></tr>")
    parts.append(f'<table id="track">{"".join(track)}</table>')
    cols = columns(final)
    head = f"<tr><th>x [m]</th><th>{_sym(cols.main_label)}</th><th>EN 12299 class</th>"
    if cols.other_key:
        head += f"<th>{_sym(cols.other_label)}</th><th>EN 12299 class</th>"
    bfinal = (baseline.get("final") or {}) if baseline is not None else {}
    bmain: list[Any] = bfinal.get(cols.main_key) or []
    bpos: list[Any] = (baseline.get("positions_m") or []) if baseline is not None else []
    baseline_output = baseline is not None and bfinal.get("a_v_m_rad") is not None
    if baseline is not None:
        head += "<th>baseline c<sub>I</sub></th><th>EN 12299 class</th><th>change</th>"
    rows = [head + "</tr>"]
    main = final.get(cols.main_key) or []
    other = (final.get(cols.other_key) or []) if cols.other_key else []
    unmatched: list[float] = []
    for i, x in enumerate(summary.get("positions_m") or []):
        a = main[i] if i < len(main) else None
        row = _cell(x, ".3f", f"positions_m.{i}") + _cell(a, ".3f", f"final.{cols.main_key}.{i}")
        row += _class_cell(a)
        if cols.other_key:
            b = other[i] if i < len(other) else None
            row += _cell(b, ".3f", f"final.{cols.other_key}.{i}") + _class_cell(b)
        if baseline is not None:
            j = position_index(bpos, x)
            if j is None and baseline_output:
                unmatched.append(_num(x))
                row += ('<td class="num" data-baseline="no-position">n/a<sup>*</sup></td>'
                        '<td>n/a</td><td class="num">n/a</td>')
            else:
                c = bmain[j] if j is not None and j < len(bmain) else None
                row += _cell(c, ".3f", None) + _class_cell(c)
                row += _cell(_num(a) - _num(c), "+.3f", None)
        rows.append(f"<tr>{row}</tr>")
    parts.append(f'<table id="comfort">{"".join(rows)}</table>')
    if baseline is not None and not baseline_output:
        parts.append('<p class="note" id="baseline-none">The baseline run has no output (see '
                     "its notes): there is no baseline c<sub>I</sub> to compare with.</p>")
    elif unmatched:
        at = ", ".join(f"{x:g} m" for x in unmatched)
        theirs = ", ".join(f"{_num(x):g}" for x in bpos) or "none"
        parts.append(f'<p class="note" id="baseline-positions"><sup>*</sup> The baseline has '
                     f"no position at x = {_e(at)} (its positions: {_e(theirs)} m); positions "
                     "are matched by x to 1e-9 m.</p>")
    parts.append('<p class="note">c<sub>I</sub> = 6 × rms of the W<sub>b</sub>-weighted '
                 "vertical acceleration (m/s²), predicted by the car-body model; classes on the "
                 f"{_e(CLASS_CAPTION)}.</p>")
    return "".join(parts)


#: two positions along the car closer than this are the same position (report, baseline), m
POSITION_TOLERANCE_M = 1e-9


def position_index(positions: Sequence[Any], x: Any) -> int | None:
    """Index of the position of ``positions`` within :data:`POSITION_TOLERANCE_M` of ``x``
    (the closest; None when there is none)."""
    fx = _num(x)
    best: int | None = None
    for j, p in enumerate(positions):
        d = abs(_num(p) - fx)
        if d <= POSITION_TOLERANCE_M and (best is None or d < abs(_num(positions[best]) - fx)):
            best = j
    return best


@dataclass(frozen=True)
class _CarBody:
    """The car-body entries of a summary's ``final``, per accelerometer (NaN where a value is
    missing): its position, the measured c_I, the c_I predicted there and compared with it
    (the validation's prediction: from the measured track spectrum, with the identified car
    when there is one), their ratio (predicted / measured), N_MV measured and predicted; and
    the headline profile along the car (``positions_m``, ``comfort_index``)."""

    x_m: list[float]
    measured: list[float]
    predicted: list[float]
    ratio: list[float]
    n_mv_measured: list[float]
    n_mv_predicted: list[float]
    profile_x_m: list[float]
    profile: list[float]

    @classmethod
    def of(cls, summary: dict[str, Any]) -> _CarBody | None:
        final = summary.get("final") or {}
        measured = final.get("comfort_index_measured")
        if not measured:
            return None
        n = len(measured)

        def column(values: Any) -> list[float]:
            values = list(values or [])
            return [_num(values[i]) if i < len(values) else math.nan for i in range(n)]

        positions = (final.get("car_body_positions_m")
                     or (summary.get("parameters") or {}).get("car_body.positions_m"))
        return cls(x_m=column(positions), measured=column(measured),
                   predicted=column(final.get("comfort_index_predicted_car_body")),
                   ratio=column(final.get("validation_ratio")),
                   n_mv_measured=column(final.get("n_mv_vertical_measured")),
                   n_mv_predicted=column(final.get("n_mv_vertical_predicted")),
                   profile_x_m=[_num(v) for v in summary.get("positions_m") or []],
                   profile=[_num(v) for v in final.get("comfort_index") or []])


def figure_car_body(summary: dict[str, Any]) -> Any | None:
    """Measured c_I at the car-body accelerometers against the c_I predicted there (the
    validation's comparison), with the headline profile along the car for context (None when
    the run had no car-body accelerometers)."""
    body = _CarBody.of(summary)
    if body is None:
        return None
    title = "Measured against predicted car-body comfort\n" + _subtitle(summary)
    size = (8.5, 4.0)
    fig, ax = _pyplot().subplots(figsize=size, gridspec_kw=fixed_axes(
        size, left=0.7, right=BAND_LABELS_IN, top=0.05 + title_in(title, 8)))
    ax.plot(body.profile_x_m[:len(body.profile)], body.profile[:len(body.profile_x_m)], "-",
            color="0.55", lw=1.2, label="headline c_I along the car (profile)")
    ax.plot(body.x_m, body.predicted, "s", ms=8, mfc="none", mew=1.5, color="C1",
            label="predicted at the accelerometer (compared)")
    ax.plot(body.x_m, body.measured, "o", ms=6, color="C0", label="measured (car body)")
    values = [v for v in body.measured + body.predicted + body.profile if math.isfinite(v)]
    _class_bands(ax, max(1.0, 1.3 * max(values, default=1.0)))
    ax.set_xlabel("position along the car x [m]")
    ax.set_ylabel("comfort index c_I [m/s²]")
    ax.set_title(title, fontsize=8)
    # above the data: the y range holds 30 % of headroom for it
    ax.legend(fontsize=7, loc="upper center", ncol=3, frameon=False)
    return fig


def _car_body_section(summary: dict[str, Any], figures: bool = True,
                      png: bytes | None = None) -> str:
    """Measured against predicted car-body comfort, when the run had car-body accelerometers
    (``final.comfort_index_measured``)."""
    body = _CarBody.of(summary)
    head = "<h2>Measured against predicted car-body comfort</h2>"
    if body is None:
        return (head + '<p class="note" id="car-body-none">No car-body accelerometers in this '
                "run (summary.json has no comfort_index_measured).</p>")
    rows = ["<tr><th>x [m]</th><th>c_I measured</th><th>EN 12299 class</th>"
            "<th>c_I predicted there</th><th>EN 12299 class</th>"
            "<th>predicted / measured</th>"
            "<th>N_MV vertical measured</th><th>N_MV vertical predicted</th></tr>"]
    final = summary.get("final") or {}
    params = summary.get("parameters") or {}

    def key(where: dict[str, Any], prefix: str, name: str, i: int) -> str | None:
        """The summary.json path of item ``i`` of ``name``, None where the summary has none
        (a cell then carries no key)."""
        values = where.get(name)
        return f"{prefix}{name}.{i}" if isinstance(values, list) and i < len(values) else None

    for i in range(len(body.measured)):
        x, m, p, r = body.x_m[i], body.measured[i], body.predicted[i], body.ratio[i]
        x_key = (key(final, "final.", "car_body_positions_m", i)
                 or key(params, "parameters.", "car_body.positions_m", i))
        rows.append("<tr>" + _cell(x, ".3f", x_key)
                    + _cell(m, ".3f", key(final, "final.", "comfort_index_measured", i))
                    + _class_cell(m)
                    + _cell(p, ".3f",
                            key(final, "final.", "comfort_index_predicted_car_body", i))
                    + _class_cell(p)
                    + _cell(r, ".3f", key(final, "final.", "validation_ratio", i))
                    + _cell(body.n_mv_measured[i], ".3f",
                            key(final, "final.", "n_mv_vertical_measured", i))
                    + _cell(body.n_mv_predicted[i], ".3f",
                            key(final, "final.", "n_mv_vertical_predicted", i)) + "</tr>")
    table = head + f'<table id="car-body">{"".join(rows)}</table>'
    table += ('<p class="note">Predicted there: the c_I the validation compares with the '
              "measured one (summary.json comfort_index_predicted_car_body): the car model "
              "(the identified car with car_body.use_identified) on the measured track "
              "spectrum, at the accelerometer's position. The headline profile in the figure "
              "is the same car on the best-fitting spectrum form.</p>")
    if not figures:
        return table
    return (table + _img(png or figure_car_body(summary), "measured and predicted c_I",
                         "Measured c_I at the car-body accelerometers against the c_I "
                         "predicted there, with the headline profile.", "fig-car-body"))


#: the page's figures (their ``id``) that depend on the run alone and equal the PNG files
#: replay writes beside it (:func:`write_plots`), without a baseline
SAME_AS_FILES = {"fig-heatmap": "comfort_heatmap.png", "fig-a-v": "a_v.png"}


def render_report(summary: dict[str, Any], run_dir: Path,
                  baseline: dict[str, Any] | None = None, baseline_dir: Path | None = None,
                  figures: bool = True, pngs: Mapping[str, bytes] | None = None) -> str:
    """The page as a string (see the module docstring).

    ``pngs`` maps a figure's ``id`` (``fig-profile``, ``fig-heatmap``, ``fig-spectrum``,
    ``fig-a-v``, ``fig-car-body``) to its PNG, already drawn (by replay, for its files); the
    others are drawn here.
    """
    ready = dict(pngs or {})
    bag = summary.get("bag") or {}
    title = f"Ride comfort replay: {Path(str(bag.get('path', run_dir))).name}"
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{_e(title)}</title>",
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<style>{CSS}</style></head><body>", f"<h1>{_e(title)}</h1>",
             '<p class="note">Written by beam-comfort replay from summary.json in the same '
             "directory; every figure and number is on this page.</p>"]
    parts.append(_run_section(summary, run_dir))
    if baseline is not None:
        diffs = changed_settings(summary.get("parameters") or {},
                                 baseline.get("parameters") or {})
        same_bag = (baseline.get("bag") or {}).get("path") == bag.get("path")
        parts.append('<h2>Baseline</h2><table id="baseline">'
                     f"<tr><th>baseline run</th><td>{_e(baseline_dir)}</td></tr>"
                     f"<tr><th>its recording</th><td>{_e((baseline.get('bag') or {}).get('path'))}"
                     + ("" if same_bag else " <b>(another recording than this run)</b>")
                     + "</td></tr>"
                     f"<tr><th>this run changes</th><td>{_e(changes_text(diffs, 'baseline'))}"
                     "</td></tr></table>")
    parts.append(_results_section(summary, baseline))
    if figures and summary.get("timeline"):
        parts.append("<h2>Figures</h2>")
        parts.append(_img(ready.get("fig-profile") or figure_profile(summary, baseline),
                          "c_I along the car",
                          "c_I along the car at the last output over the EN 12299 classes"
                          + (" (dashed: the baseline run)." if baseline is not None else "."),
                          "fig-profile"))
        parts.append(_img(ready.get("fig-heatmap") or figure_heatmap(summary),
                          "c_I along the car over time and distance",
                          "c_I along the car over the run: time at the bottom, distance at the "
                          "top; white contours are the EN 12299 class limits.", "fig-heatmap"))
        spectrum = ready.get("fig-spectrum") or figure_spectrum(summary)
        if spectrum is not None:
            parts.append(_img(spectrum, "measured and fitted spatial spectrum",
                              "Measured spatial spectrum S_z(Ω) of the last window against "
                              "the ORE B176 fit it gives A_v from.", "fig-spectrum"))
        parts.append(_img(ready.get("fig-a-v") or figure_a_v(summary, baseline),
                          "A_v over time",
                          "A_v over the run with its 95 % interval.", "fig-a-v"))
    elif not figures:
        parts.append('<p class="note">Figures left out (--no-plots).</p>')
    parts.append(_car_body_section(summary, figures, ready.get("fig-car-body")))
    notes = summary.get("notes") or []
    parts.append("<h2>Notes</h2>" + ('<ul class="notes">' + "".join(
        f"<li>{_e(n)}</li>" for n in notes) + "</ul>" if notes else "<p>None.</p>"))
    inputs = summary.get("inputs") or {}
    rows = ["<tr><th>topic</th><th>messages</th><th>used</th><th>dropped</th></tr>"]
    for topic, entry in inputs.items():
        dropped = ", ".join(f"{n} {r}" for r, n in (entry.get("dropped") or {}).items()) or "-"
        rows.append(f"<tr><td>{_e(topic)}</td>{_cell(entry.get('messages'), '.0f', None)}"
                    f"{_cell(entry.get('used'), '.0f', None)}<td>{_e(dropped)}</td></tr>")
    parts.append(f'<h2>Inputs</h2><table id="inputs">{"".join(rows)}</table>')
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(run_dir: str | Path, summary: dict[str, Any] | None = None,
                 baseline_dir: str | Path | None = None, figures: bool = True,
                 pngs: Mapping[str, bytes] | None = None) -> Path:
    """Write ``run_dir/report.html`` (from ``summary``, else ``run_dir/summary.json``;
    ``pngs``: figures already drawn, see :func:`render_report`)."""
    run = Path(run_dir)
    doc = summary if summary is not None else load_summary(run, "RUN_DIR")
    base = load_summary(baseline_dir) if baseline_dir is not None else None
    page = render_report(doc, run, base, Path(baseline_dir) if baseline_dir else None,
                         figures=figures, pngs=pngs)
    path = run / "report.html"
    path.write_text(page, encoding="utf-8")
    return path
