"""Fast start of ``beam-comfort replay``: the command imports nothing a replay does not use,
and a short bag is replayed in one process (forking costs more than it saves there)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from beam_comfort_ros.cli.replay import FORK_MIN_MESSAGES, default_jobs, load_settings, replay
from beam_comfort_ros.cli.synth import write_bag
from beam_comfort_ros.core.synth import synthesize

#: modules a replay (no plots) must not import: ROS, SciPy, plotting, and the campaign engine
NOT_FOR_REPLAY = ("rclpy", "scipy", "matplotlib", "dask", "distributed", "pyarrow", "sqlite3")
#: nor these, which a one-process replay does not need either (numpy.ma: numpy 2's np.unique
#: and np.median import it on their first call, numpy 1.26 at ``import numpy`` already, which
#: the check leaves out; multiprocessing: only the forked reader uses it)
NOT_FOR_SHORT_REPLAY = ("numpy.ma", "multiprocessing")


def test_fork_threshold() -> None:
    multi = (os.cpu_count() or 1) > 1
    assert default_jobs(FORK_MIN_MESSAGES - 1) == 1
    assert default_jobs(FORK_MIN_MESSAGES) == (2 if multi else 1)
    assert default_jobs() == (2 if multi else 1)


def test_short_bag_replays_in_one_process_by_default(tmp_path: Path) -> None:
    rec = synthesize(seconds=20.0, rate_hz=200.0, seed=2, a_v_m_rad=6e-7)
    bag = write_bag(rec, tmp_path / "short")
    settings = load_settings(None, ["estimation.window_s=12", "estimation.segment_s=2"])
    result = replay(bag, tmp_path / "o", settings, plots=False)
    assert result.messages < FORK_MIN_MESSAGES and result.processes == 1
    assert result.outputs > 0


def test_the_command_imports_nothing_a_replay_does_not_use(tmp_path: Path) -> None:
    """The whole command (argument parsing of every subcommand, then the replay), as a user
    starts it."""
    rec = synthesize(seconds=20.0, rate_hz=200.0, seed=2, a_v_m_rad=6e-7)
    bag = write_bag(rec, tmp_path / "short")
    code = ("import sys\n"
            "import numpy\n"
            "by_numpy = set(sys.modules)\n"
            "from beam_comfort_ros.cli.main import main\n"
            f"code = main(['replay', {str(bag)!r}, '--out', {str(tmp_path / 'o')!r}, "
            "'--no-plots', '--set', 'estimation.window_s=12', '--set', "
            "'estimation.segment_s=2'])\n"
            "assert code == 0, code\n"
            f"print(sorted({{m.split('.')[0] for m in sys.modules}} & {set(NOT_FOR_REPLAY)!r}"
            f" | (set(sys.modules) - by_numpy) & {set(NOT_FOR_SHORT_REPLAY)!r}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1].replace("'", '"')) == []
