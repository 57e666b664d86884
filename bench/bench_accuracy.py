"""A_v accuracy of the track estimator on synthetic ORE tracks.

For windows of 30, 60 and 120 s at 150 and 300 km/h (noise 0.02 m/s^2, 200 Hz, band 1-30 Hz,
segment 4 s, overlap 0.5, both journal boxes), 50 seeds each: the median and 95th percentile of
|A_v_hat / A_v - 1|, the mean predicted relative sd sqrt(2 / dof), the observed sd, and how
many of the 50 intervals hold the truth. Writes ``docs/bench_accuracy.md`` and
``docs/bench_accuracy.png`` (measured spatial PSD, ORE fit, true spectrum; 60 s, 300 km/h).

Run: ``.venv/bin/python bench/bench_accuracy.py [--seeds N]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from beam_comfort_ros.core.estimator import fit_a_v, spatial_psd_of_segment
from beam_comfort_ros.core.params import EstimationParams
from beam_comfort_ros.core.synth import synthesize
from beam_comfort_ros.core.track_spectrum import ore_psd
from beam_comfort_ros.core.welch import StreamingWelch

A_V = 6.0e-7
RATE_HZ = 200.0
NOISE = 0.02
CAR_LENGTH_M = 13.0
ROOT = Path(__file__).resolve().parents[1]


def run_case(seconds: float, speed_mps: float, seed: int, est: EstimationParams):
    rec = synthesize(a_v_m_rad=A_V, seconds=seconds, rate_hz=RATE_HZ, speed_mps=speed_mps,
                     noise_mps2=NOISE, seed=seed, car_length_m=CAR_LENGTH_M)
    items = []
    for ch, x in (("front", rec.front_mps2), ("rear", rec.rear_mps2)):
        w = StreamingWelch(est.segment_s, est.overlap)
        items += [(ch, s, speed_mps) for s in w.push(rec.imu_stamps_s, x)]
    band = (float(est.band_hz[0]), float(est.band_hz[1]))
    return fit_a_v(items, band, CAR_LENGTH_M, 0.8246, 0.0206), items


def plot(path: Path, est: EstimationParams) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fit, items = run_case(60.0, 83.333, 0, est)
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    band = (float(est.band_hz[0]), float(est.band_hz[1]))
    for k, (_, seg, v) in enumerate(items[:1]):
        f = seg.freq_hz
        sel = (f >= band[0]) & (f <= band[1])
        om, sz = spatial_psd_of_segment(f[sel], seg.psd[sel], v)
        ax.loglog(om, sz, ".", ms=2, color="0.7", label="one segment (4 s)" if k == 0 else None)
    om = np.logspace(-2, 1, 400)
    ax.loglog(om, ore_psd(om, A_V), "k-", lw=1.2, label=f"true ORE, A_v = {A_V:.2e} m rad")
    ax.loglog(fit.omega_rad_m, fit.spatial_psd, "o-", ms=3, color="C0",
              label="measured S_z (60 s, both boxes, grid average)")
    lo, hi = fit.a_v_ci95
    ax.loglog(om, ore_psd(om, fit.a_v_m_rad), "--", color="C3",
              label=f"ORE fit, A_v = {fit.a_v_m_rad:.3e} [{lo:.2e}, {hi:.2e}]")
    ax.set_xlabel("spatial frequency Omega (rad/m)")
    ax.set_ylabel("S_z (m^2 / (rad/m))")
    ax.set_title("Track spectrum from journal-box accelerations, 300 km/h, seed 0")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    args = parser.parse_args()
    est = EstimationParams()
    rows = []
    t0 = time.monotonic()
    for speed_kmh in (150.0, 300.0):
        v = speed_kmh / 3.6
        for window in (30.0, 60.0, 120.0):
            errs, preds, inside = [], [], 0
            for i in range(args.seeds):
                # independent tracks for every case
                seed = int(1000 * speed_kmh + 10 * window) * 1000 + i
                fit, _ = run_case(window, v, seed, est)
                e = fit.a_v_m_rad / A_V - 1.0
                errs.append(e)
                preds.append(np.sqrt(2.0 / fit.dof))
                inside += fit.a_v_ci95[0] <= A_V <= fit.a_v_ci95[1]
            a = np.abs(errs)
            rows.append((speed_kmh, window, float(np.median(a)), float(np.percentile(a, 95)),
                         float(np.mean(errs)), float(np.std(errs)), float(np.mean(preds)),
                         inside))
            print(f"{speed_kmh:5.0f} km/h  {window:5.0f} s  median {100 * rows[-1][2]:5.2f} %  "
                  f"p95 {100 * rows[-1][3]:5.2f} %  bias {100 * rows[-1][4]:+5.2f} %  "
                  f"sd {100 * rows[-1][5]:4.2f} % (predicted {100 * rows[-1][6]:4.2f} %)  "
                  f"in 95 % interval {inside}/{args.seeds}", flush=True)
    elapsed = time.monotonic() - t0
    png = ROOT / "docs" / "bench_accuracy.png"
    plot(png, est)
    goal = next(r for r in rows if r[0] == 300.0 and r[1] == 60.0)
    lines = [
        "# A_v accuracy benchmark",
        "",
        "`bench/bench_accuracy.py`: synthetic ORE-mid tracks (A_v = 6e-7 m rad), both journal "
        f"boxes at {RATE_HZ:g} Hz with {NOISE:g} m/s^2 white noise, constant speed, Welch 4 s "
        "Hann segments with 50 % overlap, band 1-30 Hz, one window per seed (the recording is "
        f"as long as the window), {args.seeds} independent seeds per case. Relative error "
        "|A_v_hat / A_v - 1|; `sd pred` is the mean of sqrt(2 / dof) from the estimator's "
        "effective degrees of freedom, `sd obs` the observed spread; `in CI` counts the 95 % "
        "intervals that hold the true A_v.",
        "",
        "| speed | window | median | p95 | bias | sd obs | sd pred | in CI |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for sp, w, med, p95, bias, sd, pred, inside in rows:
        lines.append(f"| {sp:.0f} km/h | {w:.0f} s | {100 * med:.2f} % | {100 * p95:.2f} % | "
                     f"{100 * bias:+.2f} % | {100 * sd:.2f} % | {100 * pred:.2f} % | "
                     f"{inside}/{args.seeds} |")
    ok = goal[2] <= 0.02 and goal[3] <= 0.05
    lines += [
        "",
        f"Goal at 60 s and 300 km/h: median <= 2 %, p95 <= 5 %. Measured: median "
        f"{100 * goal[2]:.2f} %, p95 {100 * goal[3]:.2f} % -> {'met' if ok else 'NOT met'} "
        f"in this {args.seeds}-seed sample. What the dof predicts for a normal error of sd "
        f"{100 * goal[6]:.2f} %: median {0.674 * 100 * goal[6]:.2f} %, p95 "
        f"{1.96 * 100 * goal[6]:.2f} %. The goal sits at the statistical limit of 60 s of "
        "rail: 29 Hz x 60 s = 1740 independent cells give at most 3480 dof (sd >= 2.4 %, "
        "median >= 1.6 %, p95 >= 4.7 %); the Hann/50 % Welch estimate reaches about 93 % of "
        "that, so a 50-seed sample lands on either side of the goal.",
        "",
        "The error is set by the length of rail averaged, not by the speed: the band 1-30 Hz "
        "holds 29 Hz x window independent frequency cells whatever the speed, so the spread "
        "falls as 1/sqrt(window) and is the same at 150 and 300 km/h. The rear box adds "
        "almost nothing over a window much longer than l/v (it runs over the same rail), "
        "which the effective dof accounts for.",
        "",
        "![measured spatial PSD, ORE fit and true spectrum](bench_accuracy.png)",
        "",
        f"Run time {elapsed:.0f} s on this machine.",
        "",
    ]
    out = ROOT / "docs" / "bench_accuracy.md"
    out.write_text("\n".join(lines))
    print(f"wrote {out} and {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
