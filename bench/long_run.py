"""Long run of the ``beam_comfort`` node: one hour of 2 x 1 kHz journal-box data, in-process.

An in-process node (its own rclpy Context; raw CDR subscription callbacks fed directly; the
worker's drain / publish / diagnostics cycle driven on a simulated clock, so an hour of data
takes about a minute) receives one hour of front and rear journal-box samples at 1 kHz each
and a 10 Hz speed, from one periodic ORE track realisation (``test/fault_cases.py``,
:class:`EndlessRecording`: the input repeats exactly, but for the noise, every track period).
Recorded: the process RSS every 10 s of data and every published A_v.

Figures (printed and written to ``docs/long_run.md`` with ``docs/long_run.png``):

* RSS growth after the first averaging window (largest RSS minus the RSS at t = window),
  goal <= 5 MB;
* A_v drift: the mean A_v over each track period after the first window (the input
  repeats, so these agree unless the processing drifts): their linear trend per hour, the
  change from the first to the last, and their spread;
* throughput (messages per second of wall time) and the real-time factor.

Run: ``.venv/bin/python bench/long_run.py [--minutes 60]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))
os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(sys.executable).parent.parent))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")

import fault_cases as fc  # noqa: E402
import numpy as np  # noqa: E402

DOMAIN_ID = int(os.environ.get("ROS_DOMAIN_ID", "48"))
GOAL_GROWTH_MB = 5.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--out", default=str(ROOT / "docs" / "long_run.md"))
    args = parser.parse_args()

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from beam_comfort_ros.core.params import Settings

    window_s = Settings().estimation.window_s
    seconds = args.minutes * 60.0

    def progress(t_s: float, run: fc.LongRun) -> None:
        if int(round(t_s)) % 300 == 0:
            print(f"  {t_s / 60:5.1f} min of data: RSS {run.rss[-1] / 1e6:7.2f} MB, "
                  f"{len(run.a_v)} outputs", flush=True)

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID, signal_handler_options=SignalHandlerOptions.NO)
    try:
        run = fc.run_long(ctx, seconds, rate_hz=1000.0, rss_every_s=10.0, progress=progress)
    finally:
        rclpy.try_shutdown(context=ctx)

    growth_mb = run.growth_after(window_s) / 1e6
    means = run.period_means(window_s)
    drift = run.a_v_drift(window_s)
    spread = (max(means) - min(means)) / float(np.mean(means))
    centres_h = (np.arange(len(means)) + 0.5) * run.period_s / 3600.0
    trend = float(np.polyfit(centres_h, means, 1)[0]) / float(np.mean(means))
    a_v = np.asarray(run.a_v)
    rate = run.messages / run.wall_s
    rtf = seconds / run.wall_s
    i_win = int(np.searchsorted(run.data_s, window_s))
    print(f"RSS at the first window {run.rss[i_win] / 1e6:.2f} MB, growth after it "
          f"{growth_mb:.2f} MB (goal <= {GOAL_GROWTH_MB:g} MB)")
    print(f"A_v drift over {len(means)} track periods of {run.period_s:.1f} s: "
          f"{100 * drift:+.3f} % first to last, linear trend {100 * trend:+.3f} %/h "
          f"(spread of period means {100 * spread:.3f} %)")
    print(f"{run.messages} messages in {run.wall_s:.1f} s: {rate:,.0f} messages/s, "
          f"{rtf:.1f}x real time; worker errors {run.worker_errors}; final levels "
          f"{run.last_levels}")

    png = Path(args.out).with_suffix(".png")
    write_figure(run, window_s, png)
    write_doc(Path(args.out), png, run, args.minutes, window_s, growth_mb, means, drift,
              trend, spread, rate, rtf, a_v)
    print(f"wrote {args.out} and {png}")
    return 0 if growth_mb <= GOAL_GROWTH_MB else 1


def write_figure(run: fc.LongRun, window_s: float, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_min = np.asarray(run.data_s) / 60.0
    rss_mb = np.asarray(run.rss) / 1e6
    fig, (ax1, ax3, ax2) = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True)
    ax1.plot(t_min, rss_mb, lw=1.2)
    ax1.axvline(window_s / 60.0, color="0.5", ls="--", lw=0.8, label="first window")
    i_win = int(np.searchsorted(run.data_s, window_s))
    ax1.axhline(rss_mb[i_win] + GOAL_GROWTH_MB, color="r", ls=":", lw=0.8,
                label=f"+{GOAL_GROWTH_MB:g} MB limit")
    ax1.set_ylabel("RSS [MB]")
    ax1.set_title("beam_comfort node, 2 x 1 kHz journal boxes, in-process")
    ax1.legend(loc="lower right")
    after = t_min >= window_s / 60.0
    ax3.plot(t_min[after], rss_mb[after] - rss_mb[i_win], lw=1.2)
    ax3.axhline(GOAL_GROWTH_MB, color="r", ls=":", lw=0.8, label="limit")
    ax3.set_ylim(-0.5, GOAL_GROWTH_MB + 0.5)
    ax3.set_ylabel("RSS growth since\nthe first window [MB]")
    ax3.legend(loc="upper left")
    ax2.plot(np.asarray(run.stamps_s) / 60.0, np.asarray(run.a_v) * 1e7, lw=0.6)
    ax2.axhline(fc.A_V_M_RAD * 1e7, color="k", lw=0.8, ls="--", label="track A_v")
    ax2.set_ylabel("A_v estimate [1e-7 m rad]")
    ax2.set_xlabel("data time [min]")
    ax2.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def write_doc(out: Path, png: Path, run: fc.LongRun, minutes: float, window_s: float,
              growth_mb: float, means: list[float], drift: float, trend: float,
              spread: float, rate: float, rtf: float, a_v: np.ndarray) -> None:
    lines = [
        "# Long run: memory and A_v over an hour",
        "",
        "Produced by `bench/long_run.py`. An in-process `beam_comfort` node (default "
        "parameters, raw CDR subscription callbacks fed directly, the worker's drain / "
        "publish / diagnostics cycle on a simulated clock) receives "
        f"{minutes:g} minutes of data: front and rear journal boxes at 1 kHz each and the "
        "speed at 10 Hz, from one periodic ORE track realisation "
        f"(A_v = {fc.A_V_M_RAD:g} m rad, {fc.SPEED_MPS:g} m/s; the input repeats, but for "
        f"the noise, every {run.period_s:.2f} s). RSS is sampled every 10 s of data.",
        "",
        f"![RSS and A_v over the run]({png.name})",
        "",
        "| figure | value |",
        "|---|---|",
        f"| messages fed | {run.messages:,} |",
        f"| wall time | {run.wall_s:.1f} s ({rate:,.0f} messages/s, {rtf:.1f}x real time) |",
        f"| outputs | {len(run.a_v)} |",
        f"| RSS at the first window ({window_s:g} s) | "
        f"{run.rss[int(np.searchsorted(run.data_s, window_s))] / 1e6:.2f} MB |",
        f"| **RSS growth after the first window** | **{growth_mb:.2f} MB** "
        f"(goal <= {GOAL_GROWTH_MB:g} MB) |",
        f"| **A_v drift**: linear trend of the {len(means)} period means | "
        f"**{100 * trend:+.3f} % per hour** |",
        f"| period mean, last / first - 1 | {100 * drift:+.3f} % |",
        f"| spread of the period means (max - min) / mean | {100 * spread:.3f} % |",
        f"| mean A_v / track A_v | {float(np.mean(a_v)) / fc.A_V_M_RAD:.4f} |",
        f"| worker errors | {run.worker_errors} |",
        f"| diagnostics levels at the end | {run.last_levels} (0 = OK) |",
        f"| machine | {platform.machine()}, Python {platform.python_version()} |",
        "",
        "RSS over time (every 5 minutes of data):",
        "",
        "| data time [min] | RSS [MB] | growth since the first window [MB] |",
        "|---|---|---|",
    ]
    i_win = int(np.searchsorted(run.data_s, window_s))
    ref = run.rss[i_win]
    for t, r in zip(run.data_s, run.rss, strict=True):
        if abs(t / 300.0 - round(t / 300.0)) < 1e-6 or t == run.data_s[-1]:
            lines.append(f"| {t / 60:.1f} | {r / 1e6:.2f} | "
                         f"{(r - ref) / 1e6 if t >= window_s else float('nan'):+.2f} |")
    lines += ["", "Mean A_v per track period (m rad). They swing slowly by a few 0.1 %: the "
              "track period is not a multiple of the segment hop, so the segment grid meets "
              "the repeating track at a slowly moving phase; a drift would be a trend.", "",
              " ".join(f"{m:.5g}" for m in means), ""]
    out.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
