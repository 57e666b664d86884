"""Replay outputs equal, number for number, those kept in ``test/golden/``.

See :mod:`golden_cases` for the recordings and how the files were made. Floats are compared
exactly: ``json`` writes the shortest repr that reads back to the same double.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from golden_cases import CASES, GOLDEN, replay_case


def _diff(want, got, path: str = "") -> list[str]:
    """Where two JSON values differ (exact float equality), as paths."""
    if isinstance(want, dict) and isinstance(got, dict):
        out = [f"{path}/{k}: only in {'golden' if k in want else 'replay'}"
               for k in sorted(set(want) ^ set(got))]
        for k in sorted(set(want) & set(got)):
            out += _diff(want[k], got[k], f"{path}/{k}")
        return out
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [f"{path}: {len(want)} items in golden, {len(got)} replayed"]
        return [d for i, (a, b) in enumerate(zip(want, got, strict=True))
                for d in _diff(a, b, f"{path}[{i}]")]
    if type(want) is not type(got) or want != got:
        return [f"{path}: golden {want!r}, replayed {got!r}"]
    return []


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_replay_summary_is_bit_identical_to_golden(case, tmp_path: Path) -> None:
    golden = json.loads((GOLDEN / f"{case.name}.json").read_text())
    got = replay_case(case, tmp_path)
    assert got["input_digest"] == golden["input_digest"], (
        "the synthetic input changed (not the pipeline): regenerate test/golden/ from code "
        "whose outputs are known right")
    assert golden["summary"]["timeline"], "a golden case without outputs shows nothing"
    diffs = _diff(golden, got)
    assert not diffs, f"{len(diffs)} differences, first: " + "; ".join(diffs[:5])
