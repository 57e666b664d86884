"""Replay outputs equal, number for number, those kept in ``test/golden/``.

See :mod:`golden_cases` for the recordings and how the files were made. Everything that is not
a float (counts, flags, notes, structure) must be equal, and every float must agree to
:data:`FLOAT_RTOL` relative (``json`` writes the shortest repr that reads back to the same
double, so equal doubles compare equal).

Why not bit for bit: the outputs move in the last bits with the machine, not only with the
code. The files were written on the stack of ``requirements.lock`` on one CPU; on another CPU
the same numpy picks other SIMD kernels and OpenBLAS other kernels at run time (measured, the
same wheels on an AMD EPYC against the Intel Xeon that wrote the files: at most 8e-15
relative), and another numpy (``make compat``: numpy 1.26, whose FFT and BLAS round
differently) moves the synthetic inputs too (at most 7e-15). A change of the code that
changes a result moves it by far more than that. On the pinned numpy the synthetic input
itself is checked bit for bit (its digest), so a change of the recordings is told apart from
one of the pipeline.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from golden_cases import CASES, GOLDEN, ROOT, replay_case

#: relative tolerance of floats (another CPU or another numpy rounds in the last bits)
FLOAT_RTOL = 1e-12


def _pinned_numpy() -> str:
    lock = (ROOT / "requirements.lock").read_text()
    found = re.search(r"^numpy==(\S+)$", lock, re.MULTILINE)
    assert found, "requirements.lock pins no numpy"
    return found.group(1)


PINNED_STACK = np.__version__ == _pinned_numpy()


def _diff(want, got, path: str = "", rtol: float = 0.0) -> list[str]:
    """Where two JSON values differ (floats: within ``rtol`` relative), as paths."""
    if isinstance(want, dict) and isinstance(got, dict):
        out = [f"{path}/{k}: only in {'golden' if k in want else 'replay'}"
               for k in sorted(set(want) ^ set(got))]
        for k in sorted(set(want) & set(got)):
            out += _diff(want[k], got[k], f"{path}/{k}", rtol)
        return out
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [f"{path}: {len(want)} items in golden, {len(got)} replayed"]
        return [d for i, (a, b) in enumerate(zip(want, got, strict=True))
                for d in _diff(a, b, f"{path}[{i}]", rtol)]
    if rtol and isinstance(want, float) and isinstance(got, float):
        if math.isclose(want, got, rel_tol=rtol, abs_tol=0.0) or want == got:
            return []
    if type(want) is not type(got) or want != got:
        return [f"{path}: golden {want!r}, replayed {got!r}"]
    return []


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_replay_summary_equals_golden(case, tmp_path: Path) -> None:
    golden = json.loads((GOLDEN / f"{case.name}.json").read_text())
    got = replay_case(case, tmp_path)
    if PINNED_STACK:
        assert got["input_digest"] == golden["input_digest"], (
            "the synthetic input changed (not the pipeline): regenerate test/golden/ from code "
            "whose outputs are known right")
    else:  # the synthesis itself rounds differently there: its digest cannot match
        golden["input_digest"] = got["input_digest"]
    assert golden["summary"]["timeline"], "a golden case without outputs shows nothing"
    diffs = _diff(golden, got, rtol=FLOAT_RTOL)
    assert not diffs, f"{len(diffs)} differences, first: " + "; ".join(diffs[:5])
