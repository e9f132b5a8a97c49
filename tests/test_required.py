"""A real part that is missing (Chromium, Playwright, IWER, a tmpfs) skips a test on a
developer machine but fails it in CI, naming what is missing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_a_missing_part_fails_in_ci_and_skips_elsewhere(tmp_path: Path) -> None:
    case = tmp_path / "test_needs_a_widget.py"
    case.write_text("from tests.required import missing\n\n"
                    "def test_widget():\n    missing('no widget on this machine')\n")
    base = {k: v for k, v in os.environ.items()
            if k not in ("CI", "ROBOGRASP_REQUIRE_BROWSER")}
    runs = {}
    for name, extra in (("dev", {}), ("ci", {"CI": "true"}),
                        ("ci-script", {"ROBOGRASP_REQUIRE_BROWSER": "1"})):
        runs[name] = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
             "--rootdir", str(tmp_path), str(case)], capture_output=True, text=True,
            cwd=REPO, env={**base, **extra, "PYTHONPATH": str(REPO)}, timeout=120)
    assert runs["dev"].returncode == 0 and "no widget on this machine" in runs["dev"].stdout
    for name in ("ci", "ci-script"):
        assert runs[name].returncode == 1, runs[name].stdout
        assert "no widget on this machine" in runs[name].stdout
