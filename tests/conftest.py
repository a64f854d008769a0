"""Shared fixtures: the repository root and a runner for the installed ``cellgrip`` command."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def run_cli(tmp_path):
    """Run ``cellgrip ARGS`` in a subprocess inside ``tmp_path``; return the CompletedProcess."""

    def _run(*args, timeout=300):
        env = {**os.environ, "MPLBACKEND": "Agg"}
        script = Path(sys.executable).parent / "cellgrip"  # the installed console script
        cmd = [str(script)] if script.exists() else [sys.executable, "-m", "studies"]
        return subprocess.run([*cmd, *map(str, args)], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=timeout)

    return _run
