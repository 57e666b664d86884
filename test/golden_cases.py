"""Recordings whose ``beam-comfort replay`` summaries are kept in ``test/golden/``.

The summaries were written by the code as it was before the settle rule moved into
:mod:`beam_comfort_ros.core.readiness`; :mod:`test_golden` replays the same recordings and
compares every number (full-precision floats, to 1e-12 relative: another CPU rounds in the last
bits), so that restructuring the pipeline and its drivers is shown not to change one output.

Cases: the bundled bag, a synthetic recording with speed changes and an IMU dropout (written
interleaved, and one topic after another, which makes replay hold outputs back), the same
with the delay speed, and fault cases of :mod:`fault_cases` written as bags (messages in the
order and at the log time of their delivery). Each synthetic case also stores a digest of
its input samples: should the synthesis change, the test says so instead of reporting a
pipeline difference.

Issue 11 regenerated them once on purpose: the headline c_I (``comfort_index``), the speed at
the stamp (``speed_mps``) and the new fields (ORE-fit c_I, intervals, sigma, distance, shape
fits, sections notes) changed; before writing them, every field it does not change (stamps,
A_v, its interval, segments, inputs) was checked bit-identical to the files of the
restructuring. The report added two keys (``spectrum``, ``bag.first_stamp_s``): regenerated
after checking that they were the only difference in all cases. The power law became a
penalised spline (issue 11, shapes): regenerated after checking that only
``final.shape_fits`` changed (the power-law form's parameters, residual and BIC; ORE and
free-corner residuals, BIC and parameters by < 2e-15 relative, from reordered sums), the
headline and everything else bit-identical (every golden case is an ORE track).

The Welch drop count became one per hop of data lost instead of one per break (issue 13's
bad-input work): in the out-of-order, duplicate and 10 x burst cases only the
``segments_dropped`` counts and the notes that print them were changed, by hand, in those
three files; a full regeneration on this machine changed nothing else beyond 1e-12.

With the delay speed taken per front/rear pair (each segment at its own pair's delay speed,
not the window's), ``synth_delay_speed`` was regenerated: its A_v and speeds now follow those
of ``synth_speed_changes`` (the same recording with the speed topic: at 36 s A_v 5.97 against
5.95 with the topic, 4.88 before), every other case unchanged.

With the speed stream judging far stamps in stamp order through the journal boxes' rule
(``core/time_line.py``), the speed samples of the loop-backwards case that come after the
journal boxes' jump back and before the speed's own, on the old time line, are counted as
``time_jump`` drops (they were counted as used, then discarded, when they came in the push
that held the speed's jump, and as ``time_jump`` in any other push): in
``fault_loop_backwards`` only the speed's ``used`` and ``time_jump`` counts and the note that
prints them were changed, by hand.

The speed check (the speed used against the front/rear delay speed) adds a note to
``synth_fixed_speed``, whose fixed 70 m/s is not the recording's 60-85 m/s: only that note
was added, by hand.

Regenerate (only from code whose outputs are known right):
``.venv/bin/python test/golden_cases.py``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).resolve().parent / "golden"
BUNDLED = ROOT / "bags" / "ore_mid_300kmh"
FRONT, REAR, SPEED = "/journal_box/front/imu", "/journal_box/rear/imu", "/speed"
#: fault cases replayed from bags (every kind of input fault replay meets in a file)
FAULT_CASES = ("nan_samples", "out_of_order", "duplicate", "loop_backwards", "dropout_0_5s",
               "dropout_30s", "front_silent", "rate_change", "speed_stale", "speed_nan",
               "burst_10x", "frame_id_corrupt")


@dataclass(frozen=True)
class Inputs:
    """Serialized messages per topic with their log times (ns), in delivery order."""

    blobs: dict[str, list[bytes]]
    log_ns: dict[str, np.ndarray]

    def digest(self) -> str:
        h = hashlib.sha256()
        for topic in sorted(self.blobs):
            h.update(topic.encode())
            h.update(np.asarray(self.log_ns[topic], dtype=np.int64).tobytes())
            for b in self.blobs[topic]:
                h.update(b)
        return h.hexdigest()


@dataclass(frozen=True)
class GoldenCase:
    name: str
    settings: tuple[str, ...]
    #: None: the bundled bag
    build: Callable[[], Inputs] | None = None
    one_topic_after_another: bool = False


def _synth_inputs() -> Inputs:
    from beam_comfort_ros.bag import cdr
    from beam_comfort_ros.core.synth import synthesize

    rec = synthesize(seconds=70.0, rate_hz=200.0, seed=3, a_v_m_rad=6e-7,
                     speed_profile=([0.0, 20.0, 35.0, 50.0, 70.0], [60.0, 60.0, 85.0, 70.0,
                                                                    70.0]),
                     dropouts=((41.0, 1.5),))
    imu_ns = np.round(rec.imu_stamps_s * 1e9).astype(np.int64)
    sp_ns = np.round(rec.speed_stamps_s * 1e9).astype(np.int64)
    return Inputs(
        {FRONT: cdr.encode_imu_batch(imu_ns, "journal_box_front", rec.front_mps2),
         REAR: cdr.encode_imu_batch(imu_ns, "journal_box_rear", rec.rear_mps2),
         SPEED: cdr.encode_twist_stamped_batch(sp_ns, "base_link", rec.speed_mps)},
        {FRONT: imu_ns, REAR: imu_ns, SPEED: sp_ns})


def _fault_inputs(name: str) -> Callable[[], Inputs]:
    def build() -> Inputs:
        import fault_cases as fc

        from beam_comfort_ros.bag import cdr

        case = fc.CASES_BY_NAME[name]
        base = fc.base_recording()
        streams = case.streams()
        blobs: dict[str, list[bytes]] = {}
        log_ns: dict[str, np.ndarray] = {}
        for channel, topic in (("front", FRONT), ("rear", REAR), ("speed", SPEED)):
            st = streams[channel]
            order = np.argsort(st.deliver_s, kind="stable")
            if channel == "speed":
                all_blobs = cdr.encode_twist_stamped_batch(st.stamps_ns, "base_link",
                                                           st.values)
            else:
                all_blobs = (st.blobs if st.blobs is not None else
                             cdr.encode_imu_batch(st.stamps_ns, f"journal_box_{channel}",
                                                  st.values))
            blobs[topic] = [all_blobs[i] for i in order]
            log_ns[topic] = base.t0_ns + np.round(st.deliver_s[order] * 1e9).astype(np.int64)
        return Inputs(blobs, log_ns)

    return build


_SHORT = ("estimation.window_s=20", "publish_period_s=1.0")
CASES: tuple[GoldenCase, ...] = (
    GoldenCase("bundled", ()),
    GoldenCase("synth_speed_changes", _SHORT, _synth_inputs),
    GoldenCase("synth_speed_changes_topics_apart", _SHORT, _synth_inputs,
               one_topic_after_another=True),
    GoldenCase("synth_delay_speed", (*_SHORT, "speed.source=delay"), _synth_inputs),
    GoldenCase("synth_fixed_speed", (*_SHORT, "speed.source=fixed", "speed.fixed_mps=70"),
               _synth_inputs),
    *(GoldenCase(f"fault_{n}", ("estimation.window_s=30",), _fault_inputs(n))
      for n in FAULT_CASES),
)
CASES_BY_NAME = {c.name: c for c in CASES}


def write_bag(path: Path, inputs: Inputs, one_topic_after_another: bool = False) -> None:
    """Write ``inputs`` as a bag: one second of each topic at a time (by log time), or each
    topic whole, one after another."""
    from beam_comfort_ros.bag import cdr
    from beam_comfort_ros.bag.writer import BagWriter

    types = {FRONT: cdr.IMU_TYPE, REAR: cdr.IMU_TYPE, SPEED: cdr.TWIST_STAMPED_TYPE}
    with BagWriter(path) as bag:
        for topic in (FRONT, REAR, SPEED):
            bag.add_topic(topic, types[topic])
        if one_topic_after_another:
            for topic in (FRONT, REAR, SPEED):
                bag.write_many(topic, inputs.blobs[topic], inputs.log_ns[topic])
            return
        t0 = min(int(v[0]) for v in inputs.log_ns.values() if v.size)
        t1 = max(int(v[-1]) for v in inputs.log_ns.values() if v.size)
        starts = {t: 0 for t in inputs.blobs}
        edge = t0
        while edge <= t1:
            edge += 1_000_000_000
            for topic in (FRONT, REAR, SPEED):
                times = inputs.log_ns[topic]
                i = starts[topic]
                j = int(np.searchsorted(times, edge, side="left"))
                if j > i:
                    bag.write_many(topic, inputs.blobs[topic][i:j], times[i:j])
                starts[topic] = j


def replay_case(case: GoldenCase, tmp: Path) -> dict:
    """Replay ``case`` in ``tmp``; its summary.json with the paths made neutral, and the
    digest of its inputs (None for the bundled bag)."""
    from beam_comfort_ros.cli.main import main

    digest = None
    if case.build is None:
        bag = BUNDLED
    else:
        inputs = case.build()
        digest = inputs.digest()
        bag = tmp / "bag"
        write_bag(bag, inputs, case.one_topic_after_another)
    out = tmp / "out"
    args = ["replay", str(bag), "--out", str(out), "--no-plots", "--jobs", "1"]
    for s in case.settings:
        args += ["--set", s]
    rc = main(args)
    summary = json.loads((out / "summary.json").read_text())
    summary["bag"]["path"] = "<bag>"
    summary["bag"]["files"] = [Path(f).name for f in summary["bag"]["files"]]
    summary["notes"] = [n.replace(str(bag), "<bag>") for n in summary["notes"]]
    return {"rc": rc, "input_digest": digest, "summary": summary}


def main() -> int:
    import tempfile

    GOLDEN.mkdir(exist_ok=True)
    names = sys.argv[1:] or [c.name for c in CASES]
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            result = replay_case(CASES_BY_NAME[name], Path(tmp))
        (GOLDEN / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")
        print(f"{name}: {len(result['summary']['timeline'])} outputs")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
