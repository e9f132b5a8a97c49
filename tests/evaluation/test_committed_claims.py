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


PBC = "pick_big_confusers_{}_3000steps_seed{}_held-out{}.json"


def _pbc(a: str, b: str, seeds: tuple[int, ...] = (0, 1)):  # type: ignore[no-untyped-def]
    """a, b: "dp", "robograsp" or "robograsp_w2" (box guidance 2), paired seed by seed."""
    def name(model: str, seed: int) -> str:
        policy, _, w = model.partition("_")
        return PBC.format(policy, seed, f"_{w}" if w else "")
    pairs = [(name(a, s), name(b, s)) for s in seeds]
    return _pooled(*pairs[0], *pairs[1:])


def test_pick_big_confusers_reports_say_how_they_sampled() -> None:
    """All nine on evaluation seed 1000's 80 placements; only the w2 ones with guidance."""
    for seed in (0, 1, 2):
        for policy, suffix, guidance in (("dp", "", 1.0), ("robograsp", "", 1.0),
                                         ("robograsp", "_w2", 2.0)):
            data = json.loads((RESULTS / PBC.format(policy, seed, suffix)).read_text())
            assert (data["task"], data["seed"], data["episodes"]) == (
                "pick_big_confusers", 1000, 80)
            assert data["box_guidance"] == guidance
            assert data["checkpoint"].endswith(f"/{policy}/seed{seed}")


def test_pick_big_confusers_as_trained_robograsp_and_dp_are_level_over_two_seeds() -> None:
    """Seed 0 alone had RoboGrasp well ahead; seed 1 has DP ahead, and pooled it is no win."""
    for seed, (dp, rg) in ((0, (22, 40)), (1, (54, 48))):
        c, row = _pbc("dp", "robograsp", (seed,))
        assert c.paired and (row.a, row.b, row.a_n) == (dp, rg, 80)
    _, row = _pbc("dp", "robograsp", (0,))
    assert row.to_json(True)["paired"]["mcnemar_p"] < 0.05
    c, row = _pbc("dp", "robograsp")
    assert c.paired and (row.a, row.b, row.a_n, row.only_a, row.only_b) == (76, 88, 160, 15, 27)
    assert row.to_json(True)["paired"]["mcnemar_p"] > 0.05


def test_pick_big_confusers_the_training_seed_alone_moves_dp() -> None:
    c, row = _pooled(PBC.format("dp", 0, ""), PBC.format("dp", 1, ""))
    assert c.paired and (row.a, row.b, row.only_a, row.only_b) == (22, 54, 2, 34)
    assert row.to_json(True)["paired"]["mcnemar_p"] < 1e-6


def test_pick_big_confusers_box_guidance_lifts_robograsp_past_dp() -> None:
    for seed in (0, 1):
        _, row = _pbc("robograsp", "robograsp_w2", (seed,))
        assert row.only_a == 0 and row.to_json(True)["paired"]["mcnemar_p"] < 0.01
    c, row = _pbc("robograsp", "robograsp_w2")
    assert c.paired and (row.a, row.b, row.only_a, row.only_b) == (88, 112, 0, 24)
    assert row.to_json(True)["paired"]["mcnemar_p"] < 1e-6
    c, row = _pbc("dp", "robograsp_w2")
    assert c.paired and (row.a, row.b, row.a_n, row.only_a, row.only_b) == (76, 112, 160, 8, 44)
    assert row.to_json(True)["paired"]["mcnemar_p"] < 1e-6
    _, row = _pbc("dp", "robograsp_w2", (1,))  # seed 1 alone: level
    assert (row.a, row.b) == (54, 58) and row.to_json(True)["paired"]["mcnemar_p"] > 0.05


def test_pick_big_confusers_third_seed_dp_s_seed_1_was_the_outlier() -> None:
    _, row = _pooled(PBC.format("dp", 0, ""), PBC.format("dp", 2, ""))
    assert (row.a, row.b, row.only_a, row.only_b) == (22, 19, 11, 8)
    assert row.to_json(True)["paired"]["mcnemar_p"] > 0.05  # seeds 0 and 2 level
    _, row = _pooled(PBC.format("dp", 1, ""), PBC.format("dp", 2, ""))
    assert (row.a, row.b, row.only_a, row.only_b) == (54, 19, 35, 0)
    assert row.to_json(True)["paired"]["mcnemar_p"] < 1e-6


def test_pick_big_confusers_over_three_seeds_robograsp_beats_dp() -> None:
    """As trained: level over seeds 0-1, ahead with seed 2 added (pooled pairs); guided:
    ahead in every seed."""
    seeds = (0, 1, 2)
    c, row = _pbc("dp", "robograsp", seeds)
    assert c.paired and (row.a, row.b, row.a_n, row.only_a, row.only_b) == (95, 120, 240, 19, 44)
    assert row.to_json(True)["paired"]["mcnemar_p"] < 0.01
    c, row = _pbc("robograsp", "robograsp_w2", seeds)
    assert c.paired and (row.a, row.b, row.only_a, row.only_b) == (120, 160, 0, 40)
    assert row.to_json(True)["paired"]["mcnemar_p"] < 1e-9
    c, row = _pbc("dp", "robograsp_w2", seeds)
    assert c.paired and (row.a, row.b, row.a_n, row.only_a, row.only_b) == (95, 160, 240, 9, 74)
    assert row.to_json(True)["paired"]["mcnemar_p"] < 1e-9
    for seed in seeds:  # the guided policy ahead of DP in each seed on its own
        _, row = _pbc("dp", "robograsp_w2", (seed,))
        assert row.b > row.a, seed
