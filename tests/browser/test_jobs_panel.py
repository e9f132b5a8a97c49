"""The dashboard's Jobs panel in headless Chromium: launch a quick training job with its
button, watch it reach 100 % and appear among the finished runs; cancel a second one and
check its process is gone. The jobs are real `robograsp train` subprocesses."""

from __future__ import annotations

import time
from typing import Any

import pytest

from robograsp.collect import CollectConfig, collect
from teleop_app.jobs.manager import group_alive

pytestmark = pytest.mark.slow


def _wait(predicate: Any, timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.2)


@pytest.mark.parametrize("teleop_app", ["loopback", "lan-token"], indirect=True)
def test_train_and_cancel_from_the_jobs_panel(teleop_app: Any, browser: Any) -> None:
    app = teleop_app.app
    collect(CollectConfig(task="pick_big", episodes=2, out=teleop_app.out, seed=3),
            progress=False)
    panel = app.dashboard.jobs_panel
    assert panel.data.value == str(app.cfg.out)  # the recordings folder by default
    context = browser.new_context(viewport={"width": 1280, "height": 1400})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    try:
        page.goto(teleop_app.dashboard_url)
        page.get_by_text("Jobs", exact=True).first.click()  # the folder starts collapsed
        launch = page.get_by_role("button", name="Launch job")
        launch.wait_for(state="visible", timeout=30_000)
        # A job to its end once, on loopback; behind the token the same panel only has to
        # start and cancel one (what differs there is the page's connection, not the jobs).
        finish = not app.cfg.token
        if finish:
            panel.extra.value = "--steps 20 --threads 1"
            page.wait_for_timeout(300)  # the value reaches the page before the click
            launch.click()
            job = _wait(lambda: app.jobs.list() and app.jobs.list()[0], 10,
                        "a job to be queued")
            assert job.command[:6] == ["train", "--policy", "robograsp", "--data",
                                       str(app.cfg.out), "--preset"]
            done = _wait(lambda: (j := app.jobs.get(job.id)).state in ("done", "failed") and j,
                         240, "the quick training job to finish")
            assert done.state == "done" and done.progress == 1.0, app.jobs.log_tail(job.id)
            # The panel refreshes at 2 Hz; a loaded machine has taken over 10 s to show it.
            page.get_by_text("done 100%").first.wait_for(state="visible", timeout=30_000)
            page.get_by_role("cell", name=job.id).wait_for(state="visible", timeout=10_000)
            page.get_by_text("loss", exact=False).first.wait_for(timeout=5_000)

        panel.extra.value = "--steps 100000 --threads 1"
        page.wait_for_timeout(300)
        launch.click()
        second = _wait(lambda: len(app.jobs.list()) == 1 + finish and app.jobs.list()[0], 10,
                       "a second job")
        assert second.command[:6] == ["train", "--policy", "robograsp", "--data",
                                      str(app.cfg.out), "--preset"]
        running = _wait(lambda: (j := app.jobs.get(second.id)).state == "running"
                        and j.progress > 0 and j, 120, "the second job to train")
        page.get_by_role("button", name="Cancel job").click()
        _wait(lambda: app.jobs.get(second.id).state == "cancelled", 20, "the cancel")
        assert not group_alive(running.pid)
        page.get_by_role("cell", name=second.id).wait_for(state="visible", timeout=10_000)
    finally:
        context.close()
    assert not errors, f"errors on the dashboard page: {errors}"
