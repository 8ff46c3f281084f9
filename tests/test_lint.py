"""The linter is part of the test suite: ruff over every Python file of the repository."""

import pathlib
import subprocess
import sys

import pytest

pytestmark = pytest.mark.unit          # quick, and part of scripts/test --fast
ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_ruff_clean():
    proc = subprocess.run([sys.executable, '-m', 'ruff', 'check', '--no-cache', str(ROOT)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
