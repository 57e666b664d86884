"""Replay outputs equal, number for number, those kept in ``test/golden/``.

See :mod:`golden_cases` for the recordings and how the files were made. Floats are compared
exactly: ``json`` writes the shortest repr that reads back to the same double.

The files were written on the stack of ``requirements.lock``. With another numpy
(``make compat``: numpy 1.26, whose FFT and BLAS round differently) the synthetic inputs and
the outputs move in the last bits (measured: at most 7e-15 relative); there every float must
agree to :data:`OTHER_STACK_RTOL` and everything else (counts, flags, notes, structure)
exactly.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from golden_cases import CASES, GOLDEN, ROOT, replay_case

#: relative tolerance of floats on a numpy other than the pinned one
OTHER_STACK_RTOL = 1e-12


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
def test_replay_summary_is_bit_identical_to_golden(case, tmp_path: Path) -> None:
    golden = json.loads((GOLDEN / f"{case.name}.json").read_text())
    got = replay_case(case, tmp_path)
    if PINNED_STACK:
        assert got["input_digest"] == golden["input_digest"], (
            "the synthetic input changed (not the pipeline): regenerate test/golden/ from code "
            "whose outputs are known right")
    else:  # the synthesis itself rounds differently there: its digest cannot match
        golden["input_digest"] = got["input_digest"]
    assert golden["summary"]["timeline"], "a golden case without outputs shows nothing"
    diffs = _diff(golden, got, rtol=0.0 if PINNED_STACK else OTHER_STACK_RTOL)
    assert not diffs, f"{len(diffs)} differences, first: " + "; ".join(diffs[:5])
