"""``ruff check .`` passes on the whole checkout (rules in ruff.toml; every ``# noqa`` must silence a reported
code, RUF100). Skipped, saying so, only where ruff is not installed (it is pinned in .ci/requirements.txt)."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(importlib.util.find_spec('ruff') is None,
                    reason='ruff is not installed in this interpreter (pip install -r .ci/requirements.txt)')
def test_ruff_check_passes():
    res = subprocess.run([sys.executable, '-m', 'ruff', 'check', '--no-cache', '--output-format', 'concise', '.'],
                         cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, f'ruff check found problems (config: ruff.toml):\n{res.stdout}\n{res.stderr}'
    assert (REPO_ROOT / 'ruff.toml').is_file()  # the configuration ruff just used, not its defaults
