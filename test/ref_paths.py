"""Where the tests find the real rosbag2 reference bags.

The repository is checked out beside ``shared/`` (``../shared/ref-bags``); the environment
variable ``BEAM_COMFORT_REF_BAGS`` overrides that location.
"""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REF_BAGS = Path(os.environ.get("BEAM_COMFORT_REF_BAGS", ROOT.parent / "shared" / "ref-bags"))

if not (REF_BAGS / "talker").is_dir():
    raise RuntimeError(f"reference bags not found at {REF_BAGS} (expected ../shared/ref-bags "
                       "beside the repository, or BEAM_COMFORT_REF_BAGS)")
