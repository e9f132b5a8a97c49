"""The claims docs/results/variants/training_steps/README.md makes, checked against the eval
reports committed beside it: a claim that one model beats another carries a test. The
reports are read through `robograsp compare` (the tool the README's tables came from), so
an edited report, a changed statistic or a README figure that no longer follows from its
files fails here. JSON only: no torch, no rollouts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from robograsp.evaluation.compare import ALL, Report, compare

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results" / "variants" / "training_steps"


def _pooled(a: str, b: str, *more: tuple[str, str]):  # type: ignore[no-untyped-def]
    c = compare(Report.load(RESULTS / a), Report.load(RESULTS / b),
                [(Report.load(RESULTS / x), Report.load(RESULTS / y)) for x, y in more])
    return c, next(r for r in c.rows if r.target == ALL)


@pytest.mark.parametrize("name", sorted(p.name for p in RESULTS.glob("*.json")))
def test_every_committed_report_is_held_out_and_the_deployed_pipeline(name: str) -> None:
    """Never the demos' placements; RoboGrasp read the live detector's box or the drawn
    prompt, never the simulator's ground-truth box; DP read no box."""
    data = json.loads((RESULTS / name).read_text())
    assert data["placements"] == "held-out", name
    expected = {"dp": {"none"}, "robograsp": {"detector", "prompt"}}[data["policy"]]
    assert data["box_source"] in expected, (name, data["box_source"])
    assert not data["errors"], name


def test_3000_steps_beat_1000_on_pick_goods_shuffled_for_each_seed_and_pooled() -> None:
    for seed, (k1000, k3000) in ((0, (28, 49)), (1, (25, 61))):
        c, row = _pooled(f"robograsp_1000steps_seed{seed}_held-out.json",
                         f"robograsp_3000steps_seed{seed}_held-out.json")
        assert c.paired and c.a.task == "pick_goods_shuffled"
        assert (row.a, row.a_n, row.b, row.b_n) == (k1000, 80, k3000, 80)
        assert row.to_json(True)["paired"]["mcnemar_p"] < 0.05
    c, row = _pooled("robograsp_1000steps_seed0_held-out.json",
                     "robograsp_3000steps_seed0_held-out.json",
                     ("robograsp_1000steps_seed1_held-out.json",
                      "robograsp_3000steps_seed1_held-out.json"))
    assert c.paired and (row.a, row.b, row.a_n) == (53, 110, 160)
    assert (row.only_a, row.only_b) == (8, 65)
    assert row.to_json(True)["paired"]["mcnemar_p"] < 1e-10


def test_robograsp_beats_dp_on_pick_big_confusers_at_3000_steps() -> None:
    c, row = _pooled("pick_big_confusers_dp_3000steps_seed0_held-out.json",
                     "pick_big_confusers_robograsp_3000steps_seed0_held-out.json")
    assert c.paired and c.a.task == "pick_big_confusers"  # the same 80 placements
    assert (row.a, row.b, row.a_n) == (22, 40, 80)
    assert (row.only_a, row.only_b) == (6, 24)
    assert row.to_json(True)["paired"]["mcnemar_p"] < 0.05
