"""Per-output cost of :class:`ComfortPipeline`: cached path against the reference path.

One synthetic 2 x 1 kHz recording (defaults: 600 s, 83.3 m/s, all estimation defaults: 4 s
Hann segments, 50 % overlap, 60 s window, band 1-30 Hz) is fed in 1 s chunks to two
pipelines in the same process, ``ComfortPipeline(settings)`` (per-segment fit terms and
per-pair cross-spectra kept between outputs) and ``ComfortPipeline(settings, cache=False)``
(every output refits every segment, the reference). It times the pushes (Welch) and the pops
(everything done per output: delay, fit, comfort), checks that both give the same outputs
(largest relative difference printed), and optionally times whole ``beam-comfort replay`` runs
of a bag for this tree and for a baseline copy of the package (``--baseline-src``, a
directory holding a ``beam_comfort_ros`` package), each in its own process.

Prints the table and writes it to ``docs/bench_pipeline.md``.

Usage: ``python bench/bench_pipeline.py [--seconds 600] [--bag DIR] [--baseline-src DIR]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _feed(rec, cache: bool | None, chunk_s: float = 1.0, source: str = "topic"):
    """Feed ``rec`` in chunks; ``cache=None`` builds the pipeline without the keyword (a
    baseline package that has none)."""
    from beam_comfort_ros.core.params import Settings
    from beam_comfort_ros.core.pipeline import ComfortPipeline

    settings = Settings().replace({"speed.source": source})
    p = ComfortPipeline(settings) if cache is None else ComfortPipeline(settings, cache=cache)
    t = rec.imu_stamps_s
    n = t.size
    step = max(1, int(round(chunk_s * rec.rate_hz)))
    push_s = pop_s = 0.0
    outs = []
    j = 0
    for i in range(0, n, step):
        sl = slice(i, i + step)
        last = t[min(i + step, n) - 1]
        k = int(np.searchsorted(rec.speed_stamps_s, last, side="right")) if i + step < n \
            else rec.speed_stamps_s.size
        t0 = time.perf_counter()
        p.push_imu("front", t[sl], rec.front_mps2[sl])
        p.push_imu("rear", t[sl], rec.rear_mps2[sl])
        p.push_speed(rec.speed_stamps_s[j:k], rec.speed_mps[j:k])
        t1 = time.perf_counter()
        outs += p.pop_outputs()
        t2 = time.perf_counter()
        push_s += t1 - t0
        pop_s += t2 - t1
        j = k
    return outs, push_s, pop_s


def _rel(a: float, b: float) -> float:
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b))


def _worst_difference(a, b) -> float:
    worst = 0.0
    for x, y in zip(a, b, strict=True):
        ex, ey = x.estimate, y.estimate
        pairs = [(ex.a_v_m_rad, ey.a_v_m_rad), (ex.dof, ey.dof),
                 (ex.fit_residual, ey.fit_residual), (ex.a_v_ci95[0], ey.a_v_ci95[0]),
                 (ex.a_v_ci95[1], ey.a_v_ci95[1]), (ex.delay_speed_mps, ey.delay_speed_mps)]
        pairs += list(zip(ex.spatial_psd.tolist(), ey.spatial_psd.tolist(), strict=True))
        pairs += list(zip(x.comfort_index.tolist(), y.comfort_index.tolist(), strict=True))
        worst = max(worst, *(_rel(u, v) for u, v in pairs))
    return worst


def _baseline_feed(src: str, seconds: float, rate_hz: float) -> dict[str, float]:
    """Per-output cost of a baseline package, in its own process (same recording)."""
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg")
    res = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--feed-only",
                          "--seconds", str(seconds), "--rate-hz", str(rate_hz)], check=True,
                         env=env, cwd="/", capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _replay(bag: str, src: Path, out: Path) -> float:
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "beam_comfort_ros.cli.main", "replay", bag,
                    "--out", str(out), "--no-plots"], check=True, env=env, cwd="/",
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--rate-hz", type=float, default=1000.0)
    ap.add_argument("--bag", help="also time whole replays of this bag")
    ap.add_argument("--baseline-src", help="directory with a baseline beam_comfort_ros")
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench_pipeline.md"))
    ap.add_argument("--feed-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()

    from beam_comfort_ros.core.synth import synthesize

    rec = synthesize(seconds=args.seconds, rate_hz=args.rate_hz, seed=1)
    _feed(synthesize(seconds=70.0, rate_hz=args.rate_hz, seed=2), None)  # imports, tables
    if args.feed_only:
        outs, push, pop = _feed(rec, None)
        print(json.dumps({"n": len(outs), "push_s": push, "pop_s": pop}))
        return 0
    ref, ref_push, ref_pop = _feed(rec, cache=False)
    new, new_push, new_pop = _feed(rec, cache=True)
    n = len(new)
    assert len(ref) == n > 0
    worst = _worst_difference(ref, new)
    lines = [
        "# Pipeline per-output cost",
        "",
        f"`bench/bench_pipeline.py`: synthetic {args.seconds:g} s at 2 x {args.rate_hz:g} Hz, "
        f"defaults (4 s Hann segments, 50 % overlap, 60 s window, band 1-30 Hz), fed in 1 s "
        f"chunks; {n} outputs. Same process, same data.",
        "",
        "| path | per output (pop), ms | pushes (Welch), s | total, s |",
        "|---|---|---|---|",
        f"| reference (`cache=False`) | {ref_pop / n * 1e3:.2f} | {ref_push:.2f} | "
        f"{ref_push + ref_pop:.2f} |",
        f"| cached (default) | {new_pop / n * 1e3:.2f} | {new_push:.2f} | "
        f"{new_push + new_pop:.2f} |",
    ]
    if args.baseline_src:
        b = _baseline_feed(args.baseline_src, args.seconds, args.rate_hz)
        assert int(b["n"]) == n
        lines.append(f"| baseline package (`{args.baseline_src}`, own process) | "
                     f"{b['pop_s'] / n * 1e3:.2f} | {b['push_s']:.2f} | "
                     f"{b['push_s'] + b['pop_s']:.2f} |")
    dref, _, dref_pop = _feed(rec, cache=False, source="delay")
    dnew, _, dnew_pop = _feed(rec, cache=True, source="delay")
    assert len(dref) == len(dnew) > 0
    worst = max(worst, _worst_difference(dref, dnew))
    lines += [
        "",
        f"With `speed.source: delay` (each segment at its own front/rear pair's delay speed, "
        f"found once per pair; the window's delay over all pairs as well, the cross-check): "
        f"reference {dref_pop / len(dref) * 1e3:.2f} ms, cached "
        f"{dnew_pop / len(dnew) * 1e3:.2f} ms per output.",
        "",
        f"Per-output speed-up {ref_pop / new_pop:.1f}x; largest relative difference between "
        f"the two paths over A_v, interval, dof, residual, delay speed, measured PSD and c_I "
        f"(both speed sources): "
        f"{worst:.1e}.",
    ]
    if args.bag:
        here = _replay(args.bag, ROOT, Path("/tmp") / f"bench_pipeline_{os.getpid()}_new")
        lines += ["", f"Whole `beam-comfort replay {args.bag} --no-plots` (own process, wall):",
                  "", "| tree | wall, s |", "|---|---|"]
        if args.baseline_src:
            base = _replay(args.bag, Path(args.baseline_src),
                           Path("/tmp") / f"bench_pipeline_{os.getpid()}_base")
            lines.append(f"| baseline (`{args.baseline_src}`) | {base:.2f} |")
        lines.append(f"| this tree | {here:.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
