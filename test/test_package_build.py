"""colcon build of the package into a temporary workspace, and config/comfort.yaml."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from beam_comfort_ros.core.params import (
    PARAMETERS,
    Settings,
    flatten_ros_parameters,
    settings_from_params_file,
)

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent  # the environment running the tests (make test/compat)
IGNORE = shutil.ignore_patterns(".venv*", ".git", "build", "install", "log", "out",
                                ".pytest_cache", "__pycache__", "*.egg-info", ".ruff_cache",
                                ".mypy_cache")


def test_colcon_build_installs_executables_and_share_files(tmp_path):
    shutil.copytree(ROOT, tmp_path / "src" / "beam_comfort_ros", ignore=IGNORE)
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}" + env.get("PATH", "")
    env.setdefault("AMENT_PREFIX_PATH", str(VENV_BIN.parent))
    env.pop("COLCON_PREFIX_PATH", None)
    proc = subprocess.run(
        [str(VENV_BIN / "colcon"), "--log-base", str(tmp_path / "log"), "build",
         "--base-paths", str(tmp_path / "src"), "--build-base", str(tmp_path / "build"),
         "--install-base", str(tmp_path / "install")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    pkg = tmp_path / "install" / "beam_comfort_ros"
    for exe in ("comfort_node", "beam-comfort"):
        path = pkg / "lib" / "beam_comfort_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    share = pkg / "share" / "beam_comfort_ros"
    assert (share / "package.xml").is_file()
    assert (share / "config" / "comfort.yaml").is_file()
    assert (pkg / "share" / "ament_index" / "resource_index" / "packages"
            / "beam_comfort_ros").is_file()
    installed = list(pkg.glob("lib/python3*/site-packages/beam_comfort_ros/core/model.py"))
    assert installed, "package modules not installed"
    assert settings_from_params_file(share / "config" / "comfort.yaml") == Settings()


def test_config_yaml_equals_defaults_and_lists_every_parameter():
    path = ROOT / "config" / "comfort.yaml"
    assert settings_from_params_file(path) == Settings()
    doc = yaml.safe_load(path.read_text())
    flat = flatten_ros_parameters(doc["beam_comfort"]["ros__parameters"])
    assert set(PARAMETERS) <= set(flat), sorted(set(PARAMETERS) - set(flat))
    for name, spec in PARAMETERS.items():
        value = flat[name]
        expected = spec.default
        if spec.kind == "float_array":
            assert tuple(float(v) for v in value) == expected, name
        else:
            assert value == expected, name
