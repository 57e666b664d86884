"""Benchmark of the car-body comfort model (core/model.py).

Times, with timeit-style repeats (median of several repeats of a loop):

1. cold profile: build ``CarBodyModel`` (modes, eigenvalues, grid, the batched frequency
   solve, W_b) and compute one comfort profile at 9 positions, 6 bending modes, default grid;
2. warm profile: a second ORE spectrum at an already cached speed (one matrix-vector product
   plus the spectrum evaluation);
3. new speed on a built model (transfer function at a new speed, kernel, profile);
4. a 141-value f3 sweep (6-20 Hz step 0.1), one new model per value, via ``comfort_profile``;
5. a what-if of 10 car variants (10 models, one speed).

Goals: cold profile <= 2 ms, sweep <= 0.5 s. Writes ``docs/bench_model.md``.
Run: ``.venv/bin/python bench/bench_model.py``.
"""

from __future__ import annotations

import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from beam_comfort_ros.core import model as model_mod  # noqa: E402
from beam_comfort_ros.core.model import CarBodyModel, comfort_profile  # noqa: E402
from beam_comfort_ros.core.params import Settings  # noqa: E402
from beam_comfort_ros.core.track_spectrum import ore_psd  # noqa: E402

SPEED = 300.0 / 3.6


def median_time(fn, number: int, repeat: int = 7) -> float:
    """Median over ``repeat`` runs of the mean time of ``number`` calls, s."""
    fn()  # warm caches of imports, roots, etc.
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def main() -> int:
    s = Settings().replace({"speed.fixed_mps": SPEED})
    pos = s.comfort.positions_m

    def cold() -> None:
        m = CarBodyModel(s.car, s.suspension, s.structure, pos, 30.0)
        m.comfort_index_ore(SPEED, 6.0e-7)

    built = CarBodyModel(s.car, s.suspension, s.structure, pos, 30.0)
    built.comfort_index_ore(SPEED, 6.0e-7)
    shape_b = built.freq_hz.size

    def warm() -> None:
        built.comfort_index(SPEED, lambda om: ore_psd(om, 4.0e-7))

    speeds = iter(np.linspace(40.0, 100.0, 10_000_000))

    def new_speed() -> None:
        built.comfort_index_ore(float(next(speeds)), 6.0e-7)

    f3_values = np.round(np.arange(6.0, 20.0001, 0.1), 6)
    assert f3_values.size == 141

    def sweep() -> None:
        model_mod._cached_model.cache_clear()
        for f3 in f3_values:
            comfort_profile(s.replace({"structure.first_bending_frequency_hz": float(f3)}))

    variants = [s.replace({"structure.first_bending_frequency_hz": 7.0 + i,
                           "structure.loss_factor": 0.01 + 0.005 * i}) for i in range(10)]

    def what_if() -> None:
        for v in variants:
            m = CarBodyModel(v.car, v.suspension, v.structure, pos, 30.0)
            m.comfort_index_ore(SPEED, 6.0e-7)

    results = [
        ("cold profile (build model incl. batched frequency solve + 1 profile)",
         median_time(cold, 50), 2e-3),
        ("warm profile (cached speed, new spectrum)", median_time(warm, 2000), None),
        ("profile at a new speed on a built model", median_time(new_speed, 500), None),
        ("f3 sweep, 141 values 6-20 Hz (141 models)", median_time(sweep, 1, repeat=5), 0.5),
        ("what-if, 10 car variants at one speed", median_time(what_if, 3), None),
    ]
    lines = [
        "# Car-body model benchmark",
        "",
        "`bench/bench_model.py`: median of repeats of timed loops (`time.perf_counter`), "
        "default settings at 300 km/h: 9 positions, 6 bending modes, "
        f"default integration grid ({shape_b} frequencies, 0-30 Hz).",
        "",
        f"Machine: {platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}.",
        "",
        "| what is timed | median | goal |",
        "|---|---|---|",
    ]
    for name, t, goal in results:
        shown = f"{t * 1e3:.3f} ms" if t < 1.0 else f"{t:.3f} s"
        g = "" if goal is None else (f"<= {goal * 1e3:g} ms" if goal < 0.1 else f"<= {goal:g} s")
        ok = "" if goal is None else (" (met)" if t <= goal else " (MISSED)")
        lines.append(f"| {name} | {shown} | {g}{ok} |")
    ratio = results[0][1] / results[1][1]
    lines += ["", f"Cold / warm profile ratio in this run: {ratio:.0f}.", ""]
    text = "\n".join(lines)
    print(text)
    (ROOT / "docs" / "bench_model.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
