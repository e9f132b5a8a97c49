"""Real parts a test needs (Chromium, Playwright, IWER, a tmpfs mount): skipped with the
reason on a developer machine, a failure in CI, where a quietly skipped test would hide a
broken feature. CI is `CI=true` (set by the CI runner) or ROBOGRASP_REQUIRE_BROWSER=1
(set by .ci/run)."""

from __future__ import annotations

import os

import pytest


def in_ci() -> bool:
    return os.environ.get("CI") == "true" or os.environ.get("ROBOGRASP_REQUIRE_BROWSER") == "1"


def missing(reason: str) -> None:
    """Skip here (pytest -ra lists the reason at the end); fail in CI."""
    if in_ci():
        pytest.fail(f"{reason} (required in CI: a skipped test here would hide a broken "
                    "feature)", pytrace=False)
    pytest.skip(reason)
