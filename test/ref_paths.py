"""Where the tests find the reference bags written by rosbag2 itself.

They are part of the repository, in ``test/data/`` (origin and licence in its README):
``REF_BAGS`` holds the MCAP bags, ``REF_BAGS_SQLITE3`` the sqlite3 ones.
"""

from __future__ import annotations

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
REF_BAGS = DATA / "ref-bags"
REF_BAGS_SQLITE3 = DATA / "ref-bags-sqlite3"
