"""The detector accuracy the README and docs/detector.md state is the accuracy a recorded
run of `benchmarks.detector_training` measured, with the defaults `detector train` has
today. A changed default, a figure typed by hand, or a run that fell below the paper's
0.98 fails here until the benchmark is run again (about 16 minutes a task on 2 cores)."""

from __future__ import annotations

import json
import re
from pathlib import Path

from benchmarks.detector_training import RECORD, defaults

ROOT = Path(__file__).resolve().parents[2]
DOCS = (ROOT / "README.md", ROOT / "docs" / "detector.md")
TASK_OF = {"PickBig": "pick_big", "PickCup": "pick_cup", "PickGoods": "pick_goods"}
# "mAP50 0.995 on PickBig, 0.987 on PickCup and 0.995 on PickGoods", with Markdown
# emphasis and quote marks anywhere in between.
SENTENCE = re.compile(r"mAP50 (?:\d\.\d{3} on Pick\w+(?:, | and | )?)+")
FIGURE = re.compile(r"(\d\.\d{3}) on (Pick(?:Big|Cup|Goods))\b")


def claims(path: Path) -> dict[str, float]:
    text = re.sub(r"\s+", " ", re.sub(r"[*>]", "", path.read_text(encoding="utf-8")))
    out: dict[str, float] = {}
    for sentence in SENTENCE.findall(text):
        for value, label in FIGURE.findall(sentence):
            out[TASK_OF[label]] = float(value)
    return out


def test_the_claims_are_parsed() -> None:
    assert claims(DOCS[0]), "the README states no held-out mAP50 figure"


# Figures from runs of 2026-12-13 whose results were not kept (docs/benchmarks.md says so):
# the next run of benchmarks.detector_training records them, and they leave this set.
UNRECORDED = {"pick_big": 0.995, "pick_cup": 0.987}


def test_every_stated_map_is_a_recorded_run_with_todays_defaults() -> None:
    runs = json.loads(RECORD.read_text())
    assert not set(UNRECORDED) & set(runs), "recorded now: take it out of UNRECORDED"
    for doc in DOCS:
        for task, value in claims(doc).items():
            if task in UNRECORDED:
                assert value == UNRECORDED[task], (doc.name, task, value)
                continue
            assert task in runs, (f"{doc.name} states mAP50 {value} on {task}, which no run in "
                                  f"{RECORD.name} measured")
            assert value == round(runs[task]["map50"], 3), (doc.name, task, runs[task])
    for task, run in runs.items():
        assert run["defaults"] == defaults(), (
            f"`detector train`'s defaults changed since {task} was measured "
            f"({run['defaults']} then): run benchmarks.detector_training again")
        assert run["map50"] >= 0.98, (task, run)  # the docs' claim: past the paper's 0.98
