"""One operator at a time, in Chromium: a keyboard page drives, a dashboard tab watches,
takes control with its button (the keyboard page is told, its keys stop moving the arm),
and the keyboard page takes it back (the dashboard tab is told). A tab that releases the
seat leaves it free: the next key claims it without a take-over."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.slow


def test_dashboard_takes_control_from_the_keyboard_page_and_back(teleop_app: Any,
                                                                  browser: Any) -> None:
    app = teleop_app
    context = browser.new_context(viewport={"width": 1280, "height": 1000})
    keys, dash = context.new_page(), context.new_page()
    try:
        keys.goto(f"http://127.0.0.1:{app.xr_port}/keyboard")
        keys.get_by_text("ee=").wait_for(timeout=10_000)
        start = app.status()["ee_pos"]
        for _ in range(3):
            keys.keyboard.press("w")
        s = app.wait_for(lambda s: s["ee_pos"][0] - start[0] > 0.025, timeout=10.0,
                         what="the keyboard page's first keys to move the arm")
        operator = s["control"]["operator"]
        assert operator.startswith("keyboard"), s["control"]
        keys.get_by_text("You control the robot.").wait_for(timeout=5_000)

        dash.goto(app.dashboard_url)
        dash.get_by_text("controls the robot").first.wait_for(timeout=30_000)
        assert dash.get_by_text(operator, exact=False).count() >= 1
        dash.get_by_role("button", name="Take control").click()
        keys.get_by_text("Control taken by dashboard").wait_for(timeout=5_000)
        s = app.wait_for(lambda s: (s["control"]["operator"] or "").startswith("dashboard"),
                         timeout=5.0, what="the dashboard tab to hold the seat")

        # The keyboard page is watching now: its keys are counted and do not move the arm.
        held = np.array(s["ee_pos"])
        ignored = s["control"]["ignored_inputs"]
        for _ in range(5):
            keys.keyboard.press("w")
        app.wait_for(lambda s: s["control"]["ignored_inputs"] >= ignored + 5, timeout=5.0,
                     what="the watcher's five keys to be counted as ignored")
        time.sleep(0.5)
        np.testing.assert_allclose(app.status()["ee_pos"], held, atol=2e-3)

        keys.get_by_role("button", name="Take control").click()
        dash.get_by_text("took control of the robot").first.wait_for(timeout=5_000)
        keys.get_by_text("You control the robot.").wait_for(timeout=5_000)
        keys.keyboard.press("w")
        s = app.wait_for(lambda s: s["ee_pos"][0] - held[0] > 0.007, timeout=5.0,
                         what="the keyboard page to drive again after taking control back")

        dash.get_by_role("button", name="Take control").click()
        app.wait_for(lambda s: (s["control"]["operator"] or "").startswith("dashboard"),
                     timeout=5.0, what="the dashboard tab to take the seat again")
        dash.get_by_role("button", name="Release control").click()
        dash.get_by_text("Nobody controls the robot").wait_for(timeout=5_000)
        assert app.status()["control"]["operator"] is None
        held = np.array(app.status()["ee_pos"])
        keys.keyboard.press("w")
        app.wait_for(lambda s: s["ee_pos"][0] - held[0] > 0.007
                     and (s["control"]["operator"] or "").startswith("keyboard"),
                     timeout=5.0, what="a key to claim the released seat and move the arm")
    finally:
        context.close()
