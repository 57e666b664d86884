"""Fault table of the ``beam_comfort`` node: run every fault case and write what it did.

The cases, the way they are played into an in-process node (its own rclpy Context, its
subscription callbacks fed on a simulated wall clock) and the checks are those of
``test/test_faults_node.py`` (``test/fault_cases.py``); this script records, per case, what
the node observably did: the diagnostics it published during the fault, what it counted as
dropped, whether outputs went on during the fault, how soon an output came once good data was
back, the levels at the end, and the verdict of the same checks the tests assert.

Writes ``docs/faults.md``. Run: ``.venv/bin/python bench/fault_table.py``.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))
os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(sys.executable).parent.parent))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import fault_cases as fc  # noqa: E402

DOMAIN_ID = int(os.environ.get("ROS_DOMAIN_ID", "47"))

HEADER = """# Faults: what the node does

Produced by `bench/fault_table.py` from the fault cases of `test/fault_cases.py`, the same
cases and checks `test/test_faults_node.py` asserts (and `test/test_faults_pipeline.py` on the
bare pipeline). Each case plays a clean synthetic recording ({rate:g} Hz journal boxes, speed
at {speed_hz:g} Hz, {v:.3f} m/s, ORE A_v = {a_v:g} m rad) into an in-process `beam_comfort`
node with one fault injected at t = {tf:g} s; data time and (simulated) wall time advance
together, the buffers are drained every {tick:g} s and the diagnostics evaluated once a
second, as the node's worker does. Settings: defaults except `estimation.window_s = {w:g}`.

Checks per case (the verdict column): no exception from a callback or the processing; the
expected diagnostics status within {dl:g} s of the moment the fault is observable (the onset;
for silence, the onset plus the node's input timeout of {to:g} s; for a stale speed, the onset
plus the stale age of 2 s); no output rests on a Welch segment overlapping the bad data (a
recording estimator lists the segments of every estimate); once good data is back an output
within one window ({w:g} s) and, at the end, inputs, speed and fit back at their levels
before the fault; the final A_v within 0.7-1.4 x the track's. Here the diagnostics timer
ticks in phase with the data; the tests also run the NaN, inf and clipped cases with the
timer 0.9 s out of phase (the worst case for bad values, which are reported sample by sample
as they arrive and again per dropped segment once the segment is complete).

Columns: *diagnostics during the fault* is the most severe status per concern seen from the
onset to 2 s after good data returned; *dropped* are the pipeline's counters at the end
(journal boxes in Welch segments, speed in samples); *outputs in fault* counts outputs
stamped between the onset and the return of good data; *first output* is the delay from the
return of good data to the first output stamped after it.
"""


def main() -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rows = []
    t_start = time.perf_counter()
    for case in fc.CASES:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=DOMAIN_ID,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            obs = fc.run_node_case(case, ctx)
        finally:
            rclpy.try_shutdown(context=ctx)
        verdict = fc.check(obs)
        row = fc.summary_row(obs, verdict)
        rows.append(row)
        print(f"{case.name:18s} {row.verdict[:100]}")
    elapsed = time.perf_counter() - t_start
    text = [HEADER.format(rate=fc.RATE_HZ, speed_hz=fc.SPEED_HZ, v=fc.SPEED_MPS,
                          a_v=fc.A_V_M_RAD, tf=fc.T_FAULT_S, tick=fc.TICK_S, w=fc.WINDOW_S,
                          dl=fc.DIAG_DEADLINE_S, to=fc.INPUT_TIMEOUT_S)]
    text.append("## Summary\n")
    text.append("| case | fault | expected status | seen (after onset) | outputs in fault | "
                "first output | final A_v / true | verdict |")
    text.append("|---|---|---|---|---|---|---|---|")
    for r in rows:
        short = "pass" if r.verdict == "pass" else "**FAIL**"
        text.append(f"| `{r.name}` | {r.title} | {r.expected} | {r.seen or '-'} | "
                    f"{r.outputs_during} | {r.recovery} | {r.a_v} | {short} |")
    text.append("\n## Observed behaviour\n")
    text.append("| case | diagnostics during the fault (worst per concern) | dropped | "
                "levels at the end |")
    text.append("|---|---|---|---|")
    for r in rows:
        text.append(f"| `{r.name}` | {_cell(r.worst)} | {_cell(r.drops)} | {r.final} |")
    failed = [r for r in rows if r.verdict != "pass"]
    if failed:
        text.append("\n## Failed checks\n")
        for r in failed:
            text.append(f"- `{r.name}`: {_cell(r.verdict)}")
    text.append(f"\n{len(rows) - len(failed)} of {len(rows)} cases pass; the run took "
                f"{elapsed:.0f} s.\n")
    out = ROOT / "docs" / "faults.md"
    out.write_text("\n".join(text))
    print(f"wrote {out} ({len(rows) - len(failed)}/{len(rows)} pass, {elapsed:.0f} s)")
    return 0


def _cell(text: str) -> str:
    text = text.replace("|", "/").replace("\n", " ")
    return text if len(text) < 600 else text[:600] + " ..."


if __name__ == "__main__":
    sys.exit(main())
