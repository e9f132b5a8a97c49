"""Headless Chromium for the tests that drive real pages (tests/browser, tests/security).

One Chromium per test session, shared by every folder: the root conftest registers the
`browser` fixture from here (two session fixtures would start two Playwright drivers on
one thread, which Playwright refuses).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.required import missing

CHROMIUM = Path("/usr/bin/chromium")
# Playwright waits 30 s by default for an element or a navigation. On a 2-core machine
# under load (a load average of 12) a dashboard click once waited longer than that for the
# page to settle; a broken page still fails, a minute later.
PAGE_TIMEOUT_MS = 60_000
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking"]


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    try:
        from playwright import sync_api
    except ImportError:
        missing("playwright (python) is not installed")
    if not CHROMIUM.exists():
        missing(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        real_new_context = b.new_context

        def new_context(*args: Any, **kwargs: Any) -> Any:
            context = real_new_context(*args, **kwargs)
            context.set_default_timeout(PAGE_TIMEOUT_MS)
            return context

        b.new_context = new_context  # every test's pages get the longer default
        try:
            yield b
        finally:
            b.close()


