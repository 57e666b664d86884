"""Headline c_I on tracks of published shapes, many seeds: bias, spread, tails and the coverage
of its 95 % interval, for this version and (``--baseline-src``) another one, on the same
recordings.

Each case is a constant-speed recording synthesised by ``core/synth.py`` (200 Hz, noise
0.02 m/s^2, speed topic at 10 Hz, 70 s so that the last output has a full 60 s window; default
settings otherwise) for ``--seeds`` seeds. A worker process replays the recordings through
:class:`~beam_comfort_ros.core.pipeline.ComfortPipeline` with the package found on its
``PYTHONPATH`` and reports the last output: headline c_I (``comfort_index``) at the 9
positions, its 95 % interval (``comfort_index_ci95``) and the best shape form. Truth: the car
model's c_I with the true spectrum at the true speed.

Per case, over seeds x positions of the relative error ``e = c_I / truth - 1``: ``bias`` the
largest |mean of e| over the positions, ``sd`` the largest per-position spread, ``median``,
``p95`` and ``max`` of |e|, ``run p95`` the 95th percentile over runs of the largest |e| of a
run (what a single recording shows), ``in 95 %`` the share of (seed, position) whose interval
holds the truth, and how often each form was chosen.

Run: ``.venv/bin/python bench/bench_shapes.py [--seeds N] [--baseline-src DIR] [--case NAME
...]``; writes ``docs/bench_shapes.json`` and the table of ``docs/bench_accuracy.md`` between
its markers (with ``--case``: ``docs/bench_shapes_subset.json`` and the block
``bench_shapes_subset``).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_headline as bh  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SECONDS = 70.0
#: name -> (spectrum, speed km/h)
CASES = {
    "ORE mid, 250 km/h": ("ore-mid", 250.0),
    "ORE mid, 160 km/h": ("ore-mid", 160.0),
    "FRA class 5, 200 km/h": ("fra-5", 200.0),
    "FRA class 4, 160 km/h": ("fra-4", 160.0),
    "China HSR (TB/T 3352), 250 km/h": ("china-hsr", 250.0),
    "China HSR (TB/T 3352), 300 km/h": ("china-hsr", 300.0),
    "power law (3 pieces), 250 km/h": ("pl3", 250.0),
    "power law (4 pieces), 160 km/h": ("pl4", 160.0),
    "power law (4 pieces), 250 km/h": ("pl4", 250.0),
    "power law (4 pieces), 300 km/h": ("pl4", 300.0),
}


def make_recordings(folder: Path, seeds: int, cases: Sequence[str] = tuple(CASES)
                    ) -> list[dict]:
    """``seeds`` recordings of each of ``cases``; a case's seeds do not depend on which other
    cases are made (a subset run replays the same first recordings as the whole table)."""
    from beam_comfort_ros.core.synth import synthesize

    runs = []
    for ci, (case, (spec, kmh)) in enumerate(CASES.items()):
        if case not in cases:
            continue
        for seed in range(seeds):
            rec = synthesize(seconds=SECONDS, rate_hz=bh.RATE_HZ, noise_mps2=bh.NOISE,
                             seed=70_000 + 1000 * ci + seed, start_stamp_s=bh.START,
                             speed_mps=kmh / 3.6, spatial_psd=bh.spectrum(spec))
            runs.append(bh.save_recording(folder, case, ci, seed, rec))
    return runs


def worker(paths: list[str]) -> list[dict]:
    """Replay each recording through the pipeline importable here; the last output."""
    import beam_comfort_ros

    out = []
    for path in paths:
        last = bh.last_output(path)
        lo, hi = last.comfort_index_ci95
        out.append({
            "speed_mps": float(last.estimate.speed_mps),
            "comfort_index": np.asarray(last.comfort_index).tolist(),
            "ci95_low": np.asarray(lo).tolist(), "ci95_high": np.asarray(hi).tolist(),
            "best": last.along.shapes.best,
            "package": str(Path(beam_comfort_ros.__file__).parent),
        })
    return out


def _truths() -> dict[str, np.ndarray]:
    from beam_comfort_ros.core.model import CarBodyModel
    from beam_comfort_ros.core.params import Settings

    s = Settings()
    model = CarBodyModel(s.car, s.suspension, s.structure, s.comfort.positions_m, 30.0)
    return {case: np.asarray(model.comfort_index(kmh / 3.6, bh.spectrum(spec)).comfort_index)
            for case, (spec, kmh) in CASES.items()}


def figures(runs: list[dict], results: list[dict]) -> dict[str, dict]:
    truths = _truths()
    per: dict[str, dict] = {}
    for run, res in zip(runs, results, strict=True):
        tr = truths[run["case"]]
        if abs(res["speed_mps"] * 3.6 / CASES[run["case"]][1] - 1) > 1e-6:
            raise RuntimeError(f"{run['case']}: speed {res['speed_mps']} m/s")
        row = per.setdefault(run["case"], {"e": [], "in": [], "best": {}})
        row["e"].append(np.asarray(res["comfort_index"]) / tr - 1)
        row["in"].append((np.asarray(res["ci95_low"]) <= tr) & (tr <= np.asarray(
            res["ci95_high"])))
        row["best"][res["best"]] = row["best"].get(res["best"], 0) + 1
    table = {}
    for case, row in per.items():
        e = np.array(row["e"])
        a = np.abs(e)
        table[case] = {
            "bias": float(np.max(np.abs(e.mean(axis=0)))),
            "sd": float(np.max(e.std(axis=0, ddof=1))) if e.shape[0] > 1 else float("nan"),
            "median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(np.max(a)), "run_p95": float(np.percentile(a.max(axis=1), 95)),
            "coverage": float(np.mean(row["in"])), "best": row["best"],
            "runs": int(e.shape[0])}
    return table


def _pct(v: float) -> str:
    return f"{100 * v:.1f} %"


def _best(counts: dict[str, int]) -> str:
    return ", ".join(f"{k} {n}" for k, n in sorted(counts.items(), key=lambda kv: -kv[1]))


def main() -> int:
    parser = bh.bench_parser(__doc__, 24)
    parser.add_argument("--case", action="append", choices=tuple(CASES), default=None,
                        help="only this case (repeatable); the table goes to its own block, "
                             "bench_shapes_subset")
    args = parser.parse_args()
    if args.worker is not None:
        print(json.dumps(worker(args.worker)))
        return 0
    if args.seeds < 2:
        parser.error(f"--seeds must be >= 2, got {args.seeds}")
    t0 = time.monotonic()
    cases = tuple(args.case) if args.case else tuple(CASES)
    new, base = bh.replay_both(__file__, partial(make_recordings, cases=cases), figures,
                               args.seeds, args.baseline_src)
    elapsed = time.monotonic() - t0
    block = "bench_shapes" if cases == tuple(CASES) else "bench_shapes_subset"
    (ROOT / "docs" / f"{block}.json").write_text(json.dumps(
        {"seeds": args.seeds, "new": new, "baseline": base}, indent=1) + "\n")
    lines = ["| recording | version | bias | sd | median | p95 | max | run p95 | in 95 % "
             "| best form |", "|---|---|---|---|---|---|---|---|---|---|"]
    for case, row in new.items():
        for label, r in (("main", base[case] if base else None), ("new", row)):
            if r is None:
                continue
            lines.append(
                f"| {case} | {label} | {_pct(r['bias'])} | {_pct(r['sd'])} | "
                f"{_pct(r['median'])} | {_pct(r['p95'])} | {_pct(r['max'])} | "
                f"{_pct(r['run_p95'])} | {_pct(r['coverage'])} | {_best(r['best'])} |")
    text = "\n".join(lines)
    print(text)
    chosen = "".join(f' --case "{c}"' for c in args.case or ())
    bh.write_doc_block(ROOT / "docs" / "bench_accuracy.md", block,
                       f"`bench/bench_shapes.py --seeds {args.seeds}{chosen}"
                       f"{' --baseline-src main' if base else ''}`: headline c_I at the last "
                       f"output (full 60 s window) of {args.seeds} recordings per case, 9 "
                       f"positions each ({elapsed:.0f} s).\n\n{text}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
