"""The Jobs panel's pure parts: the command each launch builds, the result summaries."""

from __future__ import annotations

from pathlib import Path

import pytest

from robograsp.errors import RoboGraspError
from teleop_app.dashboard.jobs_panel import build_command, summarize
from teleop_app.jobs.manager import Job

FORM = {"policy": "dp", "preset": "quick", "data": "recordings", "task": "pick_cup",
        "checkpoint": "runs/a", "extra": "", "out_dir": Path("/tmp/jobs")}


def test_build_command() -> None:
    assert build_command("train", **{**FORM, "extra": "--steps 5"}) == [
        "train", "--policy", "dp", "--data", "recordings", "--preset", "quick", "--steps", "5"]
    assert build_command("eval", **FORM) == ["eval", "--checkpoint", "runs/a", "--task",
                                             "pick_cup"]
    assert build_command("detector label", **FORM) == ["detector", "label", "recordings",
                                                       "--weights", "runs/a"]
    assert build_command("reproduce", **FORM)[:4] == ["reproduce", "--preset", "quick", "--out"]
    with pytest.raises(RoboGraspError, match="extra options"):
        build_command("train", **{**FORM, "extra": "--steps '5"})


def test_summaries() -> None:
    job = Job(id="a", command=[], kind="eval", state="done",
              result={"tsr": 0.5, "gsr": 0.75})
    assert summarize(job) == "TSR 50.0% · GSR 75.0%"
    job = Job(id="b", command=[], kind="detector train", state="done",
              result={"map50": 0.9, "map50_95": 0.6})
    assert summarize(job).startswith("mAP50 0.900")
    assert summarize(Job(id="c", command=[], kind="train", state="failed", error="exit 2")) \
        == "failed: exit 2"
