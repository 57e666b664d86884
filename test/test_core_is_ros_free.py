"""The ROS-free core imports no rclpy, directly or indirectly."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "beam_comfort_ros" / "core"


def core_modules() -> list[str]:
    return sorted(f"beam_comfort_ros.core.{p.stem}" for p in CORE.glob("*.py")
                  if p.stem != "__init__")


def test_expected_model_modules_exist():
    names = core_modules()
    for mod in ("modes", "weighting", "track_spectrum", "model", "params", "errors"):
        assert f"beam_comfort_ros.core.{mod}" in names


def test_importing_core_leaves_rclpy_unloaded():
    code = ("import importlib, sys\n"
            f"mods = {core_modules()!r}\n"
            "for m in mods:\n"
            "    importlib.import_module(m)\n"
            "bad = sorted(k for k in sys.modules if k == 'rclpy' or k.startswith('rclpy.'))\n"
            "print('LOADED', len(mods), bad)\n"
            "sys.exit(1 if bad else 0)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"LOADED {len(core_modules())} []" in proc.stdout


def test_no_core_file_mentions_an_rclpy_import():
    pattern = re.compile(r"^\s*(import\s+rclpy|from\s+rclpy[\s.])|import_module\(\s*['\"]rclpy",
                         re.MULTILINE)
    offenders = [p.name for p in CORE.rglob("*.py") if pattern.search(p.read_text())]
    assert offenders == []
