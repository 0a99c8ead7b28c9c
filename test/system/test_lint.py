"""Lint, format and types as tests (as ros2/demos run flake8 and mypy): ruff.toml and the
[mypy] section of setup.cfg say what is checked."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ["assembler_ros", "test", "launch", "bench/experiments", "setup.py"]
TIMEOUT = 600  # s: mypy from a cold cache on a busy 2-core machine


def run(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", *argv], cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT
    )


@pytest.mark.parametrize(
    "argv",
    [("ruff", "check", *SOURCES), ("ruff", "format", "--check", *SOURCES)],
    ids=["ruff-check", "ruff-format"],
)
def test_ruff_is_clean(argv):
    out = run(*argv)
    assert out.returncode == 0, out.stdout + out.stderr


def test_mypy_is_clean():
    out = run("mypy")
    assert out.returncode == 0, out.stdout + out.stderr
